"""The interface between the loop and the reward modules: no module named in the loop, no ground truth in a
module's reach, no import circle, and a versioned checkpoint that loads with ``weights_only=True``."""

import ast
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from corerl import checkpoint
from corerl.config import apply_overrides, preset
from corerl.errors import CheckpointError
from corerl.interface import BufferView, Every, Once, RunContext
from corerl.trainer import CHECKPOINT, Trainer
from corerl.truth import GroundTruth

SRC = Path(__file__).resolve().parents[1] / "src" / "corerl"


def _smoke(**kw):
    return apply_overrides(preset("smoke"), {"task": "metaworld/drawer-open", "method": "core", **kw})


def test_the_training_loop_names_no_module():
    for loop in ("trainer.py", "run_setup.py"):
        assert not re.search(r'"formal"|"residual"|"feedback"', (SRC / loop).read_text()), loop
    for folder in ("modules", "methods"):  # modules and methods never see a trainer
        for path in (SRC / folder).glob("*.py"):
            names = {n.id for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Name)}
            assert "trainer" not in names and "Trainer" not in names, path


def _imports(path: Path, package: str) -> set[str]:
    """corerl modules imported by ``path`` (lazy imports included, ``if TYPE_CHECKING:`` blocks left out)."""
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {id(n) for n in ast.walk(node)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("corerl"):
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("corerl")}
    return out


def _graph() -> dict[str, set[str]]:
    modules = {}
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC.parent).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        modules[name] = path
    graph = {}
    for name, path in modules.items():
        graph[name] = {m for m in _imports(path, name) if m in modules and m != name}
    return graph


def _reaches(graph, start, goal) -> bool:
    seen, todo = set(), list(graph[start])
    while todo:
        node = todo.pop()
        if node == goal:
            return True
        if node not in seen:
            seen.add(node)
            todo += graph.get(node, ())
    return False


def test_no_import_cycle_through_the_trainer_and_layers_point_one_way():
    graph = _graph()
    assert "corerl.methods" in graph["corerl.trainer"]  # the check sees real edges
    assert not _reaches(graph, "corerl.trainer", "corerl.trainer")
    for lower in [m for m in graph if m.startswith(("corerl.modules", "corerl.rewards", "corerl.feedback"))]:
        assert not _reaches(graph, lower, "corerl.methods"), lower
        assert not _reaches(graph, lower, "corerl.trainer"), lower
    for module in [m for m in graph if m.startswith(("corerl.rewards", "corerl.feedback"))]:
        assert not _reaches(graph, module, "corerl.modules"), module


def _public_graph(root, depth=4):
    """Every object reachable from ``root`` through public attributes (no leading underscore) and containers."""
    seen, todo, found = set(), [(root, 0)], []
    while todo:
        obj, d = todo.pop()
        if id(obj) in seen or d > depth or isinstance(obj, str | int | float | bool | type(None)):
            continue
        seen.add(id(obj))
        found.append(obj)
        children = []
        if isinstance(obj, dict):
            children = list(obj.values())
        elif isinstance(obj, list | tuple | set):
            children = list(obj)
        elif hasattr(obj, "__dict__") and not isinstance(obj, type):
            children = [v for k, v in vars(obj).items() if not k.startswith("_")]
            for name in dir(type(obj)):  # properties are public attributes too
                if not name.startswith("_") and isinstance(getattr(type(obj), name, None), property):
                    try:
                        children.append(getattr(obj, name))
                    except Exception:  # a third-party property that fails outside its own use (MetaWorld's env)
                        continue
        todo += [(c, d + 1) for c in children]
    return found


def test_a_reward_module_cannot_reach_ground_truth_progress_through_its_context(tmp_path):
    trainer = Trainer(_smoke(steps=300), tmp_path / "r")
    trainer.run(until=120)  # past the random steps: the buffer holds progress > 0 somewhere
    assert trainer.buffer.progress[: trainer.buffer.size].max() > 0
    for module in trainer.modules.values():
        ctx = module.ctx
        assert isinstance(ctx, RunContext)
        for name in ("progress", "trainer", "task", "truth"):
            assert not hasattr(ctx, name) and not hasattr(ctx.buffer, name)
        assert not any(f.name == "progress" for f in __import__("dataclasses").fields(ctx.spec))
        reachable = _public_graph(ctx)
        assert not any(isinstance(obj, GroundTruth) for obj in reachable)
        assert not any(obj is trainer or obj is trainer.buffer for obj in reachable)
        progress = trainer.buffer.progress
        assert not any(isinstance(obj, np.ndarray) and np.shares_memory(obj, progress) for obj in reachable)
    segment = trainer.modules["residual"].sampler.sample(trainer.modules["residual"].ctx.buffer, 1)[0].first
    assert segment.progress is None  # what a module samples carries no progress
    assert GroundTruth(trainer.buffer).segment(segment).progress.shape == (len(segment),)  # the channel does


def test_buffer_view_hands_out_copies():
    from corerl.rl.buffer import ReplayBuffer

    buf = ReplayBuffer(10, 3, 2, ("env_dense",), torch.device("cpu"), torch.Generator(), frame_shape=(4, 4, 3))
    for i in range(5):
        buf.add(np.full(3, i), np.zeros(2), np.full(3, i + 1), False, {"env_dense": float(i)}, 0, np.zeros((4, 4, 3)))
    view = BufferView(buf, env_rewards=("env_dense",))  # env-dense's view
    view.next_obs(np.arange(3)).fill_(-1)
    view.next_obs(slice(0, 3)).fill_(-1)
    view.frames(slice(0, 2)).fill_(9)
    assert buf.next_obs[:3, 0].tolist() == [1.0, 2.0, 3.0] and int(buf.frames.max()) == 0
    assert view.rewards(np.array([4]), "env_dense").tolist() == [4.0]
    with pytest.raises(ValueError):
        view.episode[0] = 7


def test_only_env_dense_and_env_sparse_read_the_env_reward_through_their_context(tmp_path):
    """The environment's own reward is ground truth: a module of any other method that reads ``env_dense`` through
    its context fails with a clear error; env-dense's context reads it (and trains on it)."""
    from corerl.errors import GroundTruthError

    trainer = Trainer(_smoke(steps=300), tmp_path / "core")
    trainer.run(until=120)
    for module in trainer.modules.values():
        assert module.ctx.buffer.env_rewards == ()
        for column in ("env_dense", "env_sparse"):
            with pytest.raises(GroundTruthError, match=f"{column!r} is the environment's own reward"):
                module.ctx.buffer.rewards(np.arange(3), column)
    segment = trainer.modules["residual"].sampler.sample(trainer.modules["residual"].ctx.buffer, 1)[0].first
    assert segment.env_reward is None and segment.progress is None  # what a module samples: no ground truth
    filled = trainer.truth.segment(segment)  # the truth channel fills both in, for offline teachers
    dense = trainer.buffer.rewards[segment.start : segment.start + len(segment), 0].numpy()
    assert trainer.buffer.reward_names[0] == "env_dense" and np.allclose(filled.env_reward, dense)

    dense_run = Trainer(_smoke(method="env-dense", steps=300), tmp_path / "dense")
    view = dense_run.context("probe", None).buffer
    assert view.env_rewards == ("env_dense",)
    dense_run.run(until=50)
    assert torch.equal(view.rewards(np.arange(50), "env_dense"), dense_run.buffer.rewards[:50, 0])
    with pytest.raises(GroundTruthError):  # its own reward only
        view.rewards(np.arange(3), "env_sparse")
    sparse = Trainer(_smoke(method="env-sparse", steps=300), tmp_path / "sparse")
    assert sparse.context("probe", None).buffer.env_rewards == ("env_sparse",)


def test_events_fire_on_their_steps():
    every = Every(4, start=2)
    assert [s for s in range(1, 15) if every.due(s)] == [2, 6, 10, 14]
    assert [s for s in range(1, 15) if Every(5).due(s)] == [5, 10]
    assert [s for s in range(1, 15) if Once(7).due(s)] == [7]
    with pytest.raises(ValueError):
        Every(0)


def test_checkpoint_loads_with_weights_only_and_records_its_version(tmp_path):
    trainer = Trainer(_smoke(steps=300), tmp_path / "r")
    trainer.run()
    state = torch.load(tmp_path / "r" / CHECKPOINT, weights_only=True)
    assert state["format_version"] == checkpoint.FORMAT_VERSION == 2
    assert set(state["modules"]) == {"formal", "residual", "fusion"} and state["step"] == 300
    assert state["modules"]["fusion"] == {"switched": True}  # the smoke warm-up ends at 200 + 100 steps
    assert isinstance(state["buffer"]["obs"], torch.Tensor)
    resumed = Trainer(_smoke(steps=300), tmp_path / "r", resume=True)
    assert resumed.step == 300 and resumed.modules["formal"].search.best.id == trainer.modules["formal"].search.best.id
    assert np.array_equal(resumed.buffer.episode[:300], trainer.buffer.episode[:300])  # numpy round trip
    assert resumed.rng.bit_generator.state == trainer.rng.bit_generator.state


def test_other_checkpoint_formats_fail_in_one_line_naming_the_versions(tmp_path):
    path = tmp_path / "latest.pt"
    torch.save({"format_version": 7, "step": 1}, path)
    with pytest.raises(CheckpointError, match="format 7; this corerl reads format 2 only"):
        checkpoint.load(path)
    torch.save({"step": 1, "rng": np.random.default_rng(0).random(3)}, path)  # the old, unversioned pickle
    with pytest.raises(CheckpointError, match="not a corerl checkpoint of format 2") as err:
        checkpoint.load(path)
    assert "\n" not in str(err.value)


def test_resume_of_an_old_checkpoint_exits_2_with_one_line(tmp_path, capsys):
    from corerl.cli import main

    run = tmp_path / "r"
    Trainer(_smoke(method="env-dense", steps=300), run).run()
    torch.save({"step": 1, "rng": np.random.default_rng(0).random(3)}, run / CHECKPOINT)
    capsys.readouterr()
    assert main(["train", "--resume", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "format 2" in err[0]


@pytest.mark.parametrize("method", ["core", "rl-vlm-f", "eureka", "erl-vlm", "prefvlm"])
def test_replacing_ground_truth_progress_by_noise_changes_no_decision(method, tmp_path, monkeypatch):
    """Progress reaches only logs and analyses: with it replaced by noise, the F_c choice, every label or rating and
    the trained policy are the same (the simulated VLM and rater read the shown frames, F_c reads task success)."""
    import dataclasses
    import sqlite3

    from corerl import preferences
    from corerl.tasks.metaworld import MetaWorldTask

    config = _smoke(method=method, steps=600)
    honest = Trainer(config, tmp_path / "honest")
    honest.run()
    noise = np.random.default_rng(0)
    monkeypatch.setattr(MetaWorldTask, "progress", lambda self, obs, info: float(noise.uniform()))
    noisy = Trainer(config, tmp_path / "noisy")
    noisy.run()
    assert not np.array_equal(honest.buffer.progress[:600], noisy.buffer.progress[:600])  # the noise did arrive

    def seen(value):  # a stored segment as the run's modules read it back (the recorded ground truth left out)
        if not isinstance(value, bytes) or not value.startswith(b"PK"):
            return value
        segment = preferences._unpack(value)
        return tuple(None if x is None else np.asarray(x).tobytes() for x in dataclasses.astuple(segment))

    def feedback(trainer):  # every stored answer (preferences, ratings), table by table
        path = trainer.run_dir / "preferences.sqlite"
        if not path.exists():
            return {}
        with sqlite3.connect(path) as db:
            names = [n for (n,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
            return {
                n: [tuple(map(seen, row)) for row in db.execute(f"SELECT * FROM {n} ORDER BY seq")]
                for n in names
                if n != "sessions"
            }

    answers = feedback(honest)
    assert answers == feedback(noisy)
    assert (sum(map(len, answers.values())) > 0) == (method != "eureka")  # Eureka asks no teacher
    if "formal" in honest.modules:
        a, b = honest.modules["formal"], noisy.modules["formal"]
        assert a.fc_scores == b.fc_scores and a.search.best_program.source == b.search.best_program.source
    for a, b in zip(honest.sac.actor.parameters(), noisy.sac.actor.parameters(), strict=True):
        assert torch.equal(a, b)
