"""Fig. 6 from run folders: a run's learned reward rebuilt from its checkpoint, rho along expert trajectories."""

import hashlib
import re

import numpy as np
import pytest
import torch

from corerl.analysis.learned import load_learned_reward
from corerl.cli import main
from corerl.config import apply_overrides, preset, to_json
from corerl.errors import ConfigError
from corerl.trainer import Trainer

pytestmark = pytest.mark.xdist_group("reward_quality")  # one worker runs this module, its module fixture once


def _digest(folder):
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Finished smoke runs of CoRe and env-dense on drawer-open, and CoRe's trainer.

    The scripted teacher labels CoRe's pairs: at 600 steps the simulated VLM sees nothing started and prefers
    nothing, which would leave the residual reward at zero and this test without a reward to compare.
    """
    root = tmp_path_factory.mktemp("rq")
    trainers = {}
    for method in ("core", "env-dense"):
        config = apply_overrides(preset("smoke"), {"method": method, "steps": 600, "teacher": {"teacher": "scripted"}})
        trainers[method] = Trainer(config, root / method)
        trainers[method].run()
    return root, trainers


def test_the_rebuilt_reward_is_the_one_sac_trained_on(runs):
    root, trainers = runs
    trainer = trainers["core"]
    learned = load_learned_reward(root / "core", trainer.buffer)
    assert set(learned.components) == {"formal", "residual"} and learned.step == 600
    idx = np.arange(0, trainer.buffer.size, 7)
    for name in ("formal", "residual"):
        expected = trainer.sources[name](idx)
        assert np.ptp(expected) > 0, name  # a real, varying reward, not zeros
        np.testing.assert_allclose(learned.components[name](idx), expected, rtol=1e-5, atol=1e-6)
    # what SAC trains on at step 600: the smoke warm-up ended at 200 + 100 steps, so alpha = 0.5 weighs both halves
    np.testing.assert_allclose(
        learned.total(idx), 0.5 * trainer.sources["formal"](idx) + 0.5 * trainer.sources["residual"](idx),
        rtol=1e-5, atol=1e-6,
    )  # fmt: skip


def test_a_rebuilt_reward_removes_the_scratch_folder_it_made_and_keeps_one_it_was_given(runs, tmp_path, monkeypatch,
                                                                                       capsys):  # fmt: skip
    import tempfile

    root, trainers = runs
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    learned = load_learned_reward(root / "core", trainers["core"].buffer)
    assert learned.scratch.parent == temp and learned.scratch.is_dir()
    learned.close()
    learned.close()  # twice is harmless
    assert list(temp.iterdir()) == []
    with load_learned_reward(root / "core", trainers["core"].buffer) as learned:
        assert len(list(temp.iterdir())) == 1
    assert list(temp.iterdir()) == []
    given = tmp_path / "given"
    given.mkdir()
    with load_learned_reward(root / "core", trainers["core"].buffer, scratch=given) as learned:
        assert learned.scratch is None
    assert given.is_dir()  # the caller's folder is the caller's
    assert main(["reward-quality", str(root), "--episodes", "2", "--out", str(tmp_path / "out")]) == 0
    capsys.readouterr()
    assert list(temp.iterdir()) == []  # two runs rebuilt, nothing left behind


def _expected_rhos(root, episodes: int) -> dict:
    """The rows' rho, worked out here: the scripted expert's episodes on the held-out seed (those it solved, cut 10
    steps after the first solved step), Spearman rho of each reward with true progress, mean over episodes. The
    formal reward is the run's chosen program (``formal/best.py``) clipped to +-1 (the smoke preset's frm.clip); the
    residual reward is the rebuilt model's; the total their equal-weight sum (alpha = 0.5)."""
    from scipy.stats import spearmanr

    from corerl.analysis.reward_quality import HELD_OUT_SEED
    from corerl.rewards import compile_reward_program
    from corerl.rollouts import collect
    from corerl.tasks import task_spec

    test = collect("metaworld/drawer-open", episodes, HELD_OUT_SEED, frame_size=preset("smoke").frame_size,
                   expert_share=(1.0, 1.0))  # fmt: skip
    episode, progress = test.episode[: test.size], test.progress[: test.size]
    cut = []
    for e in np.unique(episode):
        idx = np.flatnonzero(episode == e)
        solved = np.flatnonzero(progress[idx] >= 1.0)
        if len(solved):
            cut.append(idx[: solved[0] + 11])
    assert len(cut) >= 2  # the expert solves the held-out episodes
    obs = test.next_obs[: test.size].numpy().astype(np.float64)
    target = task_spec("metaworld/drawer-open").reward_info.target
    program = compile_reward_program((root / "core" / "formal" / "best.py").read_text())
    formal = np.clip(program(obs, test.action[: test.size].numpy(), obs[:, target.start : target.stop])[0], -1.0, 1.0)
    program.close()
    with load_learned_reward(root / "core", test) as learned:
        residual = learned.components["residual"](np.arange(test.size))
    rewards = {
        ("Env Dense", "env_dense"): test.rewards[: test.size, test.reward_index("env_dense")].numpy(),
        ("CoRe", "formal"): formal,
        ("CoRe", "residual"): residual,
        ("CoRe", "total"): formal + residual,
    }
    return {key: float(np.mean([spearmanr(r[i], progress[i]).statistic for i in cut])) for key, r in rewards.items()}


def test_reward_quality_prints_one_rho_per_method_and_component_and_writes_the_plot(runs, tmp_path, capsys):
    root, _ = runs
    before = _digest(root)
    assert main(["reward-quality", str(root), "--episodes", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = {
        (m, c): float(rho)
        for m, c, rho in re.findall(r"\| drawer-open \| ([\w ]+) \| (\w+) \| (-?\d\.\d+) ± \d\.\d+ \| 1 \|", out)
    }
    assert set(rows) == {("CoRe", "formal"), ("CoRe", "residual"), ("CoRe", "total"), ("Env Dense", "env_dense")}
    assert rows[("Env Dense", "env_dense")] > 0.5  # MetaWorld's dense reward rises along a solving expert
    assert rows == pytest.approx(_expected_rhos(root, episodes=3), abs=6e-4)  # printed with 3 decimals
    assert (tmp_path / "reward_quality.png").stat().st_size > 10_000
    assert _digest(root) == before  # nothing in the run folders was written


def _table(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith("| drawer-open |")]


def test_the_saved_records_report_a_run_whose_checkpoint_is_gone(runs, tmp_path, capsys):
    import json
    import shutil

    root, _ = runs
    assert main(["reward-quality", str(root / "core"), "--episodes", "2", "--out", str(tmp_path / "m")]) == 0
    rebuilt = capsys.readouterr().out
    saved = json.loads((tmp_path / "m" / "reward_quality.json").read_text())
    records = {r["component"]: r for r in saved["records"]}
    assert set(records) == {"formal", "residual", "total"} and saved["provenance"]["corerl_version"]
    assert {(r["run"], r["seed"], r["step"], r["episodes"], len(r["curve"])) for r in records.values()} == {
        ("core", 0, 600, 2, 20)
    }
    rhos = {c: float(m) for c, m in re.findall(r"\| CoRe \| (\w+) \| (-?\d\.\d+) ±", rebuilt)}
    assert rhos == pytest.approx({c: r["rho"] for c, r in records.items()}, abs=6e-4)
    # the run archived without its checkpoint: its records stand in for it, and give the same table
    archived = tmp_path / "archive" / "core"
    shutil.copytree(root / "core", archived, ignore=shutil.ignore_patterns("checkpoints"))
    shutil.copy(tmp_path / "m" / "reward_quality.json", archived)
    assert main(["reward-quality", str(tmp_path / "archive"), "--out", str(tmp_path / "again")]) == 0
    again = capsys.readouterr().out
    assert _table(again) == _table(rebuilt) and "0 run(s) rebuilt from their checkpoints, 1 read" in again
    # records and a run rebuilt now are reported together, if measured alike
    assert main(["reward-quality", str(tmp_path / "m"), str(root / "env-dense"), "--episodes", "2",
                 "--out", str(tmp_path / "both")]) == 0  # fmt: skip
    both = capsys.readouterr().out
    assert "1 run(s) rebuilt from their checkpoints, 1 read" in both and len(_table(both)) == 4
    assert main(["reward-quality", str(tmp_path / "m"), str(root / "env-dense"), "--episodes", "3"]) == 2
    assert "measured with different episodes/held_out_seed/bins: 2/" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["reward-quality", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert "holds no run with a checkpoint and no reward_quality.json" in err and len(err.strip().splitlines()) == 1
    (tmp_path / "empty" / "reward_quality.json").write_text('{"format": 1, "records": [{"run": "x"}]}')
    assert main(["reward-quality", str(tmp_path / "empty")]) == 2
    assert "not a reward-quality record file (KeyError" in capsys.readouterr().err


def test_a_run_rebuilt_now_replaces_its_saved_records_and_two_saved_ones_must_agree(runs, tmp_path, capsys):
    import json
    import shutil

    root, _ = runs
    run = tmp_path / "live" / "core"
    shutil.copytree(root / "core", run)
    assert main(["reward-quality", str(run), "--episodes", "2"]) == 0  # the records land in the run's folder
    rebuilt = capsys.readouterr().out
    saved = json.loads((run / "reward_quality.json").read_text())
    saved_records = json.loads(json.dumps(saved["records"]))
    for record in saved["records"]:
        record["rho"], record["step"] = 0.123, 300  # as if measured at an earlier checkpoint
    stale = tmp_path / "stale"
    stale.mkdir()
    (stale / "reward_quality.json").write_text(json.dumps(saved))
    # the run's own folder holds a run with a checkpoint: rebuilt, its reward_quality.json not read again
    assert main(["reward-quality", str(run), "--episodes", "2", "--out", str(tmp_path / "a")]) == 0
    again = capsys.readouterr().out
    assert "1 run(s) rebuilt from their checkpoints, 0 read" in again and _table(again) == _table(rebuilt)
    # a stale record of a run rebuilt now gives way to the new measurement
    assert main(["reward-quality", str(run), str(stale), "--episodes", "2", "--out", str(tmp_path / "b")]) == 0
    fresh = capsys.readouterr().out
    assert _table(fresh) == _table(rebuilt) and "0.123" not in fresh
    # two saved records of one run that differ: refused, naming both files
    archive = tmp_path / "archive"
    shutil.copytree(stale, archive / "x")
    shutil.copy(run / "reward_quality.json", archive / "reward_quality.json")
    assert main(["reward-quality", str(archive), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "hold different records (step 600 and 300)" in err or "hold different records (step 300 and 600)" in err
    assert str(archive / "x" / "reward_quality.json") in err
    # an archive's own summary is read, then written again in place, the same
    shutil.rmtree(archive / "x")
    assert main(["reward-quality", str(archive), "--out", str(archive)]) == 0
    in_place = capsys.readouterr().out
    assert "0 run(s) rebuilt from their checkpoints, 1 read" in in_place and _table(in_place) == _table(rebuilt)
    assert json.loads((archive / "reward_quality.json").read_text())["records"] == saved_records


def test_the_sweeps_measures_script_fills_each_archived_trial_once(runs, tmp_path):
    import json
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    root, _ = runs
    name = "metaworld-drawer-open_core_s0"
    shutil.copytree(root / "core", tmp_path / "runs" / "sweep-ablation" / name)
    (tmp_path / "archive" / name).mkdir(parents=True)
    shutil.copy(root / "core" / "summary.json", tmp_path / "archive" / name)
    script = Path(__file__).parents[1] / "docs" / "evidence" / "sweep-ablation-measures.sh"
    env = {"RUNS": str(tmp_path / "runs"), "ARCHIVE": str(tmp_path / "archive"), "EPISODES": "2",
           "PATH": "/usr/bin:/bin", "CORERL": str(Path(sys.executable).parent / "corerl")}  # fmt: skip
    done = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"{name}: reward quality" in done.stdout and f"{name}: labels against the visible frames" in done.stdout
    records = json.loads((tmp_path / "archive" / name / "reward_quality.json").read_text())["records"]
    assert {r["component"] for r in records} == {"formal", "residual", "total"} and records[0]["episodes"] == 2
    labels = json.loads((tmp_path / "archive" / name / "labels-visible.json").read_text())
    summary = json.loads((root / "core" / "summary.json").read_text())
    assert labels["against"] == "visible" and labels["pairs"] == summary["labels"]
    assert f"{name}: labels against ground truth" in done.stdout
    from corerl.analysis.agreement import truth_shares

    truth = truth_shares(json.loads((tmp_path / "archive" / name / "labels-truth.json").read_text()))
    stats = summary["labels_against_truth"]  # the run's own label statistics: the same shares
    assert truth["correct"] == pytest.approx(stats["correct_pct"], abs=1e-3)
    assert truth["wrong_order"] + truth["tie_decided"] == pytest.approx(stats["incorrect_pct"], abs=1e-3)
    again = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and again.stdout == ""  # nothing left to measure


def test_a_disturbance_run_is_measured_on_disturbed_frames_in_a_row_of_its_own(runs, tmp_path):
    import json
    import shutil

    from corerl.analysis.reward_quality import reward_quality

    root, _ = runs
    noisy = tmp_path / "core-noisy"
    shutil.copytree(root / "core", noisy)  # the same learned reward, recorded as a disturbance run
    config = json.loads((noisy / "config.json").read_text())
    config["scene"]["disturbance"] = True
    (noisy / "config.json").write_text(json.dumps(config))
    rows = {(r["method"], r["component"]): r["rho_mean"] for r in reward_quality([root / "core", noisy], episodes=2)}
    assert set(rows) == {(m, c) for m in ("CoRe", "CoRe (disturbance)") for c in ("formal", "residual", "total")}
    assert rows[("CoRe", "formal")] == rows[("CoRe (disturbance)", "formal")]  # the state is the same
    assert rows[("CoRe", "residual")] != rows[("CoRe (disturbance)", "residual")]  # the frames are not


def test_a_fixed_reward_is_refused_in_one_line(tmp_path):
    config = apply_overrides(preset("smoke"), {"method": "clip-score", "steps": 1})
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "config.json").write_text(to_json(config))
    with pytest.raises(ConfigError, match="not a learned one"):
        load_learned_reward(tmp_path / "r", None)


def test_the_object_grid_moves_only_the_object_across_its_reset_range():
    from corerl.analysis.heatmap import object_grid

    buffer, xs, ys, valid, goal = object_grid("metaworld/sweep-into", 16, resolution=4)
    assert buffer.size == 16 and buffer.frames[:16].float().std() > 0
    # MetaWorld's own reset refuses a cube within 15 cm of the hole: the middle of the far row
    assert valid[:3].all() and not valid[3, 1:3].all()
    obs = buffer.obs[:16].numpy().reshape(4, 4, -1)
    np.testing.assert_allclose(obs[0, :, 4], xs, atol=2e-3)  # the cube where it was put, in the observed frame
    np.testing.assert_allclose(obs[:3, 0, 5], ys[:3], atol=2e-3)
    kept = obs[valid]
    assert np.ptp(kept[:, 0:3], axis=0).max() < 1e-6  # the hand never moves
    assert np.ptp(kept[:, 36:39], axis=0).max() < 1e-6 and goal is not None  # nor the goal
    assert xs[-1] - xs[0] == pytest.approx(0.2, abs=1e-6)  # sweep-into's cube x range, -0.1 to 0.1


def test_heatmap_writes_a_png_per_method_for_sweep_into(tmp_path, capsys):
    config = apply_overrides(
        preset("smoke"),
        {"task": "metaworld/sweep-into", "method": "rrm", "steps": 600, "teacher": {"teacher": "scripted"}},
    )
    Trainer(config, tmp_path / "rrm").run()
    assert main(["heatmap", str(tmp_path / "rrm"), "--resolution", "5", "--out", str(tmp_path / "maps")]) == 0
    assert "metaworld/sweep-into RRM (n=1, seeds 0)" in capsys.readouterr().out
    assert (tmp_path / "maps" / "heatmap_sweep-into_rrm.png").stat().st_size > 5_000
    from corerl.analysis.heatmap import heatmaps

    (entry,) = heatmaps([tmp_path / "rrm"], resolution=5)
    assert entry["mean"].shape == (5, 5) and np.nanstd(entry["mean"]) > 0  # it varies with the cube's position


def test_a_reward_constant_along_every_trajectory_has_no_rho_and_is_not_counted_in_n():
    from corerl.analysis.reward_quality import reward_progress_spearman, seed_spread
    from corerl.rl.buffer import ReplayBuffer

    buffer = ReplayBuffer(6, 1, 1, ("env_dense",), torch.device("cpu"), torch.Generator())
    for step, progress in enumerate([0.0, 0.5, 1.0, 0.0, 0.2, 1.0]):
        buffer.add(np.zeros(1), np.zeros(1), np.zeros(1), False, {"env_dense": 0.0}, step // 3, None, None, progress)
    assert np.isnan(reward_progress_spearman(lambda idx: np.ones(len(idx)), buffer))
    assert reward_progress_spearman(lambda idx: buffer.progress[idx], buffer) == pytest.approx(1.0)
    assert reward_progress_spearman(lambda idx: -buffer.progress[idx], buffer) == pytest.approx(-1.0)
    spread = seed_spread([0.2, float("nan"), 0.6])
    assert spread["n"] == 2 and spread["undefined"] == 1
    assert spread["rho_mean"] == pytest.approx(0.4) and spread["rho_std"] == pytest.approx(0.2)
    assert np.isnan(seed_spread([float("nan")])["rho_mean"]) and seed_spread([float("nan")])["n"] == 0
