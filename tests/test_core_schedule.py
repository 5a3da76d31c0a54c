"""CoRe on the authors' schedule, in a live trainer: the formal-only warm-up, the first query session and the critic
reset at random + warm-up steps, the fused reward on every row, the F_c budget and score, strict refinement."""

import csv
import json

import numpy as np
import pytest
import torch

from corerl.config import apply_overrides, preset
from corerl.rewards.formal import preference_accuracy, segment_returns
from corerl.rewards.program import compile_reward_program
from corerl.trainer import Trainer

RANDOM, WARMUP = 200, 100  # the smoke preset's random steps and warm-up: the switch is at step 300

CONSTANT = """import numpy as np


def reward_function(observation, action, target_pos):
    total = {value}
    return total, {{"constant": total}}
"""


def _core(tmp_path, **kw):
    smoke = preset("smoke")
    assert (smoke.random_steps, smoke.core.warmup_steps, smoke.rrm.query_every) == (RANDOM, WARMUP, 250)
    return apply_overrides(smoke, {"task": "metaworld/drawer-open", "method": "core", **kw})


def _constant_program(tmp_path, value: float):
    path = tmp_path / f"constant_{value}.py"
    path.write_text(CONSTANT.format(value=value))
    return path


class _Recorder:
    """Wraps the trainer's SAC update, critic reset and teacher: what was trained on, when, and when asked."""

    def __init__(self, trainer: Trainer) -> None:
        self.updates: list[tuple[int, torch.Tensor, torch.Tensor]] = []  # (step, reward trained, stored rows)
        self.resets: list[tuple] = []  # (step, critic before, critic after, a new optimiser)
        self.queries: list[int] = []
        sac, teacher = trainer.sac, trainer.modules["residual"].teacher
        update, reset, label = sac.update, sac.reset_critic, teacher.label

        def recorded_update(batch):
            self.updates.append((trainer.step, batch.reward.clone(), trainer.buffer.rewards[batch.index].clone()))
            return update(batch)

        def recorded_reset(seed):
            before, optimiser = [p.detach().clone() for p in sac.critic.parameters()], sac.critic_optim
            reset(seed)
            after = [p.detach().clone() for p in sac.critic.parameters()]
            self.resets.append((trainer.step, before, after, sac.critic_optim is not optimiser))

        def recorded_label(pairs):
            self.queries.append(trainer.step)
            return label(pairs)

        sac.update, sac.reset_critic, teacher.label = recorded_update, recorded_reset, recorded_label


@pytest.mark.parametrize(("value", "warmup", "after"), [(1.0, 1.0, 0.5), (0.8, 0.8, 0.4), (3.0, 1.0, 0.5)])
def test_warmup_switch_reset_and_the_fused_reward_of_a_constant_program(tmp_path, value, warmup, after):
    program = _constant_program(tmp_path, value)
    config = _core(  # no refinement; the scripted teacher prefers (the simulated VLM sees no drawer move here)
        tmp_path, steps=600, teacher={"teacher": "scripted"}, frm={"initial_programs": str(program), "searches": 1}
    )
    trainer = Trainer(config, tmp_path / "run")
    seen = _Recorder(trainer)
    summary = trainer.run()

    switch = RANDOM + WARMUP
    assert seen.queries == [switch, switch + 250]  # nothing asked before the warm-up ends, then every N = 250
    assert summary["critic_reset_steps"] == [switch] and [r[0] for r in seen.resets] == [switch]
    ((_, before, fresh, fresh_optimiser),) = seen.resets
    assert all(not torch.equal(a, b) for a, b in zip(before, fresh, strict=True))  # re-initialised
    assert fresh_optimiser
    per_step = {}
    for step, _, _ in seen.updates:
        per_step[step] = per_step.get(step, 0) + 1
    assert per_step[switch] == 1 + config.core.reset_update  # the step's own update, then the reset's
    assert set(per_step.values()) - {1} == {1 + config.core.reset_update}
    assert min(per_step) == RANDOM + 1

    formal, residual = trainer.buffer.reward_index("formal"), trainer.buffer.reward_index("residual")
    stored = trainer.buffer.rewards[: trainer.buffer.size]
    assert torch.all(stored[:, formal] == min(value, 1.0))  # the program's output, clipped to [-1, 1]
    at_switch = 0
    for step, reward, rows in seen.updates:
        at_switch += step == switch
        warming = step < switch or (step == switch and at_switch == 1)
        expected = rows[:, formal] * (1.0 if warming else 0.5) + rows[:, residual] * (0.0 if warming else 0.5)
        assert torch.allclose(reward, expected, atol=1e-6)
        if step < switch:  # no residual reward model yet
            assert torch.all(rows[:, residual] == 0)
        elif step == switch and not warming:  # the reset's updates train on the residual just learned
            assert rows[:, residual].abs().max() > 0
        formal_part = (rows[:, formal] * (1.0 if warming else 0.5)).unique()
        assert formal_part.tolist() == pytest.approx([warmup if warming else after])
    # every row, old and new, under the final weights
    weights = summary["reward_weights"]
    assert weights == {"formal": 0.5, "residual": 0.5}
    assert (stored[:, formal] * weights["formal"]).unique().tolist() == pytest.approx([after])
    assert summary["fc_env_steps"] == 0 and summary["fc_score"] == "train"  # a single program: no F_c training
    assert (tmp_path / "run" / "formal" / "initial" / f"1_{program.name}").read_text() == program.read_text()


@pytest.mark.parametrize(("method", "after", "resets"), [("frm", 0.8, []), ("frm-fused", 0.4, [RANDOM + WARMUP])])
def test_frm_fused_is_core_without_the_residual_and_frm_keeps_one_weight(tmp_path, method, after, resets):
    """frm-fused trains the formal reward at weight 1 in the warm-up and 1 - alpha = 0.5 after it, with the
    critic reset at the switch; frm trains it at weight 1 throughout, with no reset."""
    program = _constant_program(tmp_path, 0.8)
    config = _core(tmp_path, method=method, steps=500, frm={"initial_programs": str(program), "searches": 1})
    trainer = Trainer(config, tmp_path / "run")
    trained, update = [], trainer.sac.update

    def recorded(batch):
        trained.append((trainer.step, batch.reward.unique().tolist()))
        return update(batch)

    trainer.sac.update = recorded
    summary = trainer.run()
    assert "residual" not in trainer.buffer.reward_names and summary["critic_reset_steps"] == resets
    assert summary["reward_weights"] == {"formal": after / 0.8}
    switch = RANDOM + WARMUP
    before = {v for step, values in trained if step < switch for v in values}
    late = {v for step, values in trained if step > switch for v in values}
    assert sorted(before) == pytest.approx([0.8]) and sorted(late) == pytest.approx([after])


def test_clip_fusion_is_the_old_sum_without_warmup_or_reset(tmp_path):
    program = _constant_program(tmp_path, 0.8)
    config = _core(
        tmp_path,
        steps=400,
        core={"fusion": "clip", "warmup_steps": 0},
        frm={"initial_programs": str(program), "searches": 1},
    )
    trainer = Trainer(config, tmp_path / "run")
    seen = _Recorder(trainer)
    summary = trainer.run()
    assert seen.queries == [250]  # the first session at N, as before 0.2
    assert seen.resets == [] and summary["critic_resets"] == 0
    formal = trainer.buffer.reward_index("formal")
    assert torch.all(trainer.buffer.rewards[: trainer.buffer.size, formal] == 0.5)  # 0.8 clipped to term_clip
    assert summary["reward_weights"] == {"formal": 1.0, "residual": 1.0}


def test_fc_candidates_train_a_tenth_of_the_run_scored_by_their_training_success(tmp_path):
    config = _core(tmp_path, steps=1000, frm={"candidate_steps": 0, "refine_until": 0})
    assert config.frm.candidate_fraction == 0.1
    trainer = Trainer(config, tmp_path / "run")
    summary = trainer.run(until=1)  # the F_c search runs before the first step
    formal = trainer.modules["formal"]
    assert formal._candidate_steps() == 100
    folders = sorted((tmp_path / "run" / "formal" / "fc").iterdir())
    assert len(folders) == config.frm.candidates == 2
    lines = [json.loads(x) for x in (tmp_path / "run" / "formal" / "search.jsonl").read_text().splitlines()]
    scored = [line for line in lines if line.get("fc") is not None and "status" in line]
    for folder in folders:
        child = json.loads((folder / "summary.json").read_text())
        assert child["steps"] == 100
        rows = list(csv.DictReader((folder / "metrics.csv").open()))
        mean_success = np.mean([float(r["success"]) for r in rows])
        program_id = folder.name.split("_", 1)[1]
        assert formal.fc_scores[program_id] == pytest.approx(mean_success)
        assert [c["fc"] for c in scored if c["id"] == program_id] == [pytest.approx(mean_success)]
    best = max(scored, key=lambda c: c["fc"])  # max keeps the first of equal scores: the first proposed
    assert formal.search.best.id == best["id"]
    assert summary == {}  # not finished
    assert formal.fc_env_steps == 2 * 100


def test_refinement_keeps_the_incumbent_unless_strictly_better_and_relabels_only_then(tmp_path):
    """An F_p search whose candidates only tie the incumbent changes nothing; a strictly better one replaces it
    and the whole formal column is recomputed from it on the stored observations."""
    reach = (
        "import numpy as np\n\n\ndef reward_function(observation, action, target_pos):\n"
        "    reach = -np.linalg.norm(observation[0:3] - observation[4:7])\n"
        "    return reach, {'reach': reach}\n"
    )
    constant = _constant_program(tmp_path, 0.3)  # F_p 0 on strict labels: every pair is a tie
    config = _core(tmp_path, steps=1000, teacher={"teacher": "scripted"}, frm={"initial_programs": str(constant)})
    trainer = Trainer(config, tmp_path / "run")
    relabelled = []
    relabel = trainer.relabel
    trainer.relabel = lambda component: (relabelled.append((trainer.step, component)), relabel(component))[1]

    newest = []  # the episodes a refinement's policy feedback reads with a one-episode window

    def propose(task, best, feedback, k):  # the first refinement: copies of the incumbent; the second: reach
        newest.append(set(trainer.buffer.episode[trainer.recent_indices(1)].tolist()))
        assert trainer.recent_success(1) == float(trainer._ending.success)  # the same episode's success
        return [best] * k if trainer.step == config.frm.update_every else [reach] * k

    trainer.modules["formal"].search.proposer.propose = propose
    summary = trainer.run()
    # the labels against ground truth, recomputed here from the buffer's progress of each stored segment
    verdicts = []
    for pair, pref in trainer.preferences().items():
        means = [trainer.buffer.progress[s.start : s.start + len(s)].mean() for s in (pair.first, pair.second)]
        truth = 0.5 if abs(means[1] - means[0]) <= 1e-6 else float(means[1] > means[0])
        verdicts.append("no_preference" if pref.y == 0.5 else "correct" if pref.y == truth else "incorrect")
    shares = summary["labels_against_truth"]
    assert shares["pairs"] == len(verdicts) == summary["labels"] > 0
    for verdict in ("correct", "incorrect", "no_preference"):
        assert shares[f"{verdict}_pct"] == pytest.approx(100 * verdicts.count(verdict) / len(verdicts), abs=1e-3)
    lines = [json.loads(x) for x in (tmp_path / "run" / "formal" / "search.jsonl").read_text().splitlines()]
    chosen = [line["best"] for line in lines if "status" not in line]
    assert len(chosen) == 3 and chosen[1] == chosen[0] != chosen[2]  # a tie keeps the incumbent; better wins
    assert [step for step, component in relabelled if component == "formal"] == [1000]
    assert newest == [{0}, {1}]  # the 500-step episode that just ended, not the one before it too
    items = trainer.preferences().items(upto=1000)
    pairs, y = [p for p, _ in items], np.array([pref.y for _, pref in items])
    program = compile_reward_program(reach)
    try:
        assert preference_accuracy(*segment_returns(program, trainer.spec, pairs), y) > 0.0
        n = trainer.buffer.size
        obs, act = trainer.buffer.next_obs[:n].numpy(), trainer.buffer.action[:n].numpy()
        expected = -np.linalg.norm(obs[:, 0:3] - obs[:, 4:7], axis=1)  # the program, computed here
        column = trainer.buffer.rewards[:n, trainer.buffer.reward_index("formal")].numpy()
        assert np.allclose(column, np.clip(expected, -1, 1), atol=1e-5)
        assert act.shape == (n, 4)
    finally:
        program.close()


def test_fc_searches_exactly_the_programs_handed_in(tmp_path):
    a, b = _constant_program(tmp_path, 0.2), tmp_path / "reach.py"
    b.write_text(
        "import numpy as np\n\n\ndef reward_function(observation, action, target_pos):\n"
        "    reach = -np.linalg.norm(observation[0:3] - observation[4:7])\n"
        "    return reach, {'reach': reach}\n"
    )
    config = _core(tmp_path, steps=1000, frm={"initial_programs": f"{a},{b}", "candidates": 4})
    trainer = Trainer(config, tmp_path / "run")
    trainer.run(until=1)
    lines = [json.loads(x) for x in (tmp_path / "run" / "formal" / "search.jsonl").read_text().splitlines()]
    first = [line for line in lines if line.get("iteration") == 0 and "status" in line]
    sources = [(tmp_path / "run" / "formal" / c["file"]).read_text() for c in first]
    assert sources == [a.read_text(), b.read_text()]  # those two, in order, though 4 candidates are configured
    assert len(list((tmp_path / "run" / "formal" / "fc").iterdir())) == 2
    assert trainer.modules["formal"].fc_env_steps == 2 * 200


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "cannot read"),
        ("import os\n\ndef reward_function(observation, action, target_pos):\n    return 0.0, {}\n", "import"),
    ],
)
def test_a_bad_handed_in_program_is_refused_in_one_line_before_any_work(tmp_path, capsys, content, message):
    from corerl.cli import main

    path = tmp_path / "program.py"
    if content is not None:
        path.write_text(content)
    code = main(
        ["train", "--preset", "smoke", "--task", "metaworld/drawer-open", "--method", "core",
         "--frm.initial-programs", str(path), "--out", str(tmp_path / "run")]
    )  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--frm.initial-programs" in err[0] and message in err[0]
    assert not (tmp_path / "run").exists()


def _written_by_0_1(**changes) -> dict:
    """A config.json as corerl 0.1 wrote it: frm.init_steps (and init_steps_per), no core section, rrm.clip 0.5."""
    import json

    from corerl.config import TrainConfig, to_json

    data = json.loads(to_json(TrainConfig()))
    data.pop("core")
    frm = {k: v for k, v in data["frm"].items() if not k.startswith("candidate_") and k != "refine_until"}
    data.update(frm={**frm, "init_steps": 19_000, "clip": 0.5}, rrm={**data["rrm"], "clip": 0.5})
    for key, value in changes.items():
        section, _, field = key.partition(".")
        data[section] = {**data[section], field: value} if field else value
    return data


@pytest.mark.parametrize(
    "changes, candidate_steps, fraction",
    [({}, 19_000, 0.1), ({"frm.init_steps_per": "total"}, 4_750, 0.1), ({"frm.init_steps": 0}, 0, 0.0)],
)
def test_a_config_written_by_0_1_reads_as_it_ran(changes, candidate_steps, fraction):
    from corerl.config import from_dict

    config = from_dict(_written_by_0_1(**changes))
    assert (config.frm.candidate_steps, config.frm.candidate_fraction) == (candidate_steps, fraction)
    assert config.frm.candidate_score == "eval" and config.frm.refine_until == 0 and config.frm.clip == 0.5
    assert (config.core.fusion, config.core.warmup_steps, config.core.reset_update) == ("clip", 0, 0)
    assert config.rrm.clip == 0.5  # CoRe's residual clip then
    for method in ("rrm", "rrm-no-imp"):  # the residual-only ablations did not clip then
        assert from_dict(_written_by_0_1(method=method)).rrm.clip == 1.0
    assert from_dict(_written_by_0_1(method="frm")).rrm.clip == 0.5


def test_frm_fused_with_refinements_asks_labels_on_cores_schedule_and_trains_half_the_formal_reward(tmp_path):
    """With refinements on, frm-fused still trains no residual: labels are asked from the switch on (for F_p only),
    the preference searches run every frm.update_every steps, and after the switch every update trains 0.5 x the
    stored formal column, whatever program a search installed."""
    config = _core(tmp_path, method="frm-fused", teacher={"teacher": "scripted"})
    assert (config.steps, config.frm.searches, config.frm.update_every) == (1_000, 3, 500)
    trainer = Trainer(config, tmp_path / "run")
    seen = _Recorder(trainer)
    summary = trainer.run()
    switch = RANDOM + WARMUP
    assert seen.queries == [switch, switch + 250, switch + 500]  # 4 pairs each, max_feedback 12
    assert [r[0] for r in seen.resets] == [switch] and summary["formal_searches"] == 3
    assert "residual" not in trainer.buffer.reward_names
    formal = trainer.buffer.reward_index("formal")
    after = [(reward, rows) for step, reward, rows in seen.updates if step > switch]
    assert after and all(torch.allclose(r, 0.5 * rows[:, formal], atol=1e-6) for r, rows in after)
    before = [(reward, rows) for step, reward, rows in seen.updates if step < switch]
    assert all(torch.equal(r, rows[:, formal]) for r, rows in before)
