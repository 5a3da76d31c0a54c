"""The analysis commands: teacher-stats, frm, rrm, report (small budgets)."""

import json
import re

import numpy as np
import pytest

from corerl.cli import main
from corerl.config import apply_overrides, preset
from corerl.trainer import Trainer


def _shares(pairs, labels) -> list[float]:
    """Correct / incorrect / no-preference % of the answered pairs, counted here: correct when the answer prefers
    the segment of higher mean true progress (a decision on a tie is incorrect)."""
    counts = [0, 0, 0]
    answered = [(p, lab) for p, lab in zip(pairs, labels, strict=True) if lab is not None]
    for pair, label in answered:
        gap = pair.second.progress.mean() - pair.first.progress.mean()
        truth = 0.5 if abs(gap) <= 1e-6 else float(gap > 0)
        counts[2 if label.y == 0.5 else 0 if label.y == truth else 1] += 1
    return [round(100 * c / len(answered), 1) for c in counts]


def test_teacher_stats_prints_the_shares_of_the_labels_it_got(capsys, monkeypatch):
    from corerl.analysis import standalone

    real, seen = standalone.label_rollout_pairs, []
    monkeypatch.setattr(standalone, "label_rollout_pairs", lambda *a, **kw: seen.append(real(*a, **kw)) or seen[-1])
    assert main(["teacher-stats", "--task", "metaworld/drawer-open", "--pairs", "200", "--episodes", "4"]) == 0
    out = capsys.readouterr().out
    ((_, teacher, pairs, labels),) = seen
    assert len(pairs) == 200 and teacher.offline and "offline stand-in" in out
    shares = [float(x) for x in re.findall(r"(\d+\.\d) %", out)[:3]]
    assert shares == _shares(pairs, labels)


def test_teacher_stats_at_image_level_asks_rl_vlm_fs_labeler_one_frame_per_segment(capsys, monkeypatch):
    from corerl.analysis import standalone
    from corerl.config import TeacherConfig
    from corerl.feedback.teachers import SimulatedVLM

    real, seen = standalone.label_rollout_pairs, []
    monkeypatch.setattr(standalone, "label_rollout_pairs", lambda *a, **kw: seen.append(real(*a, **kw)) or seen[-1])
    argv = ["teacher-stats", "--task", "metaworld/drawer-open", "--pairs", "200", "--episodes", "4"]
    assert main([*argv, "--level", "image"]) == 0
    out = capsys.readouterr().out
    ((_, teacher, pairs, labels),) = seen
    assert teacher.name == "simulated-vlm-image" and "image level, 1-step segments" in out
    assert {len(p.first.obs) for p in pairs} == {1}
    assert "paper (Fig. 5, image level" in out and "41.6 %" in out
    video = SimulatedVLM(TeacherConfig(), 0, "metaworld/drawer-open", 1).label(pairs)
    assert [lab.y for lab in labels] != [lab.y for lab in video]  # the image level's own noise and threshold
    assert _shares(pairs, labels)[2] > _shares(pairs, video)[2]  # a still frame hides small gaps
    assert [float(x) for x in re.findall(r"(\d+\.\d) %", out)[:3]] == _shares(pairs, labels)


def test_frm_prints_every_search(capsys):
    argv = ["frm", "--task", "metaworld/sweep-into", "--labels", "60", "--iterations", "2", "--episodes", "3"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("search ") == 2 and "F_p" in out and "def reward_function" in out
    seen: dict[str, float] = {}  # every candidate's F_p so far, by id: the best is the highest (ties: the incumbent)
    for search in out.split("search ")[1:]:
        best, best_fp = re.match(r"\d+: best (\w+) F_p ([\d.]+)", search).groups()
        scored = {cid: float(fp) for cid, fp in re.findall(r"\n  (\w+) F_p ([\d.]+)", search)}
        assert scored and all(0.0 <= fp <= 1.0 for fp in scored.values())  # a share of labels predicted
        seen |= scored
        assert seen[best] == float(best_fp) == max(seen.values())


@pytest.fixture
def short_episodes(monkeypatch):
    """`collect` with 2 episodes of 100 steps per buffer (the sweep-into expert succeeds by step ~45)."""
    from corerl.analysis import standalone

    real = standalone.collect
    monkeypatch.setattr(
        standalone, "collect", lambda task, episodes, seed, **kw: real(task, 2, seed, episode_length=100, **kw)
    )


def _first_program(out: str) -> str:
    return out.split("chosen program:\n", 1)[1]


def test_frm_writes_each_tasks_own_programs_from_its_description(short_episodes, capsys):
    base = ["frm", "--labels", "20", "--iterations", "1", "--seed", "3"]
    assert main([*base, "--task", "metaworld/drawer-open"]) == 0
    out = capsys.readouterr().out
    # every first candidate on its own line with its components: the 4 variants, the reach term in 2 of them
    lines = re.findall(r"^  ([0-9a-f]{8}) F_p \d\.\d{3}  (.+)$", out, re.M)
    assert len(lines) == 4 and len({cid for cid, _ in lines}) == 4
    assert all("drawer_handle_to_target" in names for _, names in lines)
    assert sum("hand_to_drawer_handle" in names for _, names in lines) >= 2
    drawer = _first_program(out)
    assert main([*base, "--task", "metaworld/button-press"]) == 0
    button = _first_program(capsys.readouterr().out)
    assert drawer != button
    assert re.search(r'"drawer_handle_to_target\w*": ', drawer) and "hand_to_drawer_handle" in drawer
    assert main([*base, "--task", "metaworld/drawer-open", "--proposer", "offline-generic"]) == 0
    assert "drawer_handle" not in _first_program(capsys.readouterr().out)  # the earlier stand-in reads no meaning


def test_frm_on_a_task_outside_the_paper_needs_its_description(short_episodes, capsys):
    argv = ["frm", "--task", "metaworld/window-open", "--labels", "20", "--iterations", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--task.description" in err[0] and "window-open" in err[0]
    assert main([*argv, "--task.description", "to slide the window open to the left"]) == 0
    out = capsys.readouterr().out
    assert re.search(r'"window_to_target\w*": ', _first_program(out)) and "hand_to_window" in out


def test_tasks_all_lists_every_metaworld_task(capsys):
    assert main(["tasks"]) == 0
    short = capsys.readouterr().out
    assert main(["tasks", "--all"]) == 0
    every = capsys.readouterr().out
    names = re.findall(r"^(metaworld/\S+)", every, re.M)
    assert len(names) == 50 and "metaworld/window-open" not in short
    assert "metaworld/window-open" in names and "(none of its own: --task.description)" in every


def test_rrm_prints_rho_per_alpha(short_episodes, capsys):
    argv = ["rrm", "--task", "metaworld/sweep-into", "--labels", "40", "--rrm.max-epochs", "1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "alpha 5:" in out and "alpha 0:" in out
    found = re.findall(r"alpha (\d): .* trajectories (-?[\d.]+) \(train accuracy ([\d.]+)", out)
    assert sorted(a for a, _, _ in found) == ["0", "5"]
    assert all(-1.0 <= float(rho) <= 1.0 and 0.0 <= float(acc) <= 1.0 for _, rho, acc in found)
    assert out.count("after 2 training sessions") == 2  # 40 labels, a session of 20 each, as in a run
    assert "reward learner: 48 px frames, --rrm.max-epochs 1\n" in out  # only what differs from the defaults


def test_a_killed_rrm_study_continues_from_its_results_file_even_after_a_torn_line(short_episodes, tmp_path, capsys):
    import json

    argv = ["rrm", "--task", "metaworld/sweep-into", "--labels", "20", "--rrm.max-epochs", "1", "--out", str(tmp_path)]
    assert main([*argv, "--kl-weights", "5"]) == 0
    first = re.search(r"alpha 5: .*", capsys.readouterr().out).group(0)
    cache = tmp_path / "rrm_results.jsonl"
    with cache.open("a") as f:
        f.write('{"setting": "killed mid-wr')  # the study was killed while writing its next result
    assert main([*argv, "--kl-weights", "5,0"]) == 0
    assert re.search(r"alpha 5: .*", capsys.readouterr().out).group(0) == first  # read back, not trained again
    lines = cache.read_text().splitlines()
    records = [json.loads(line) for line in lines if line.endswith("}")]
    assert len(lines) == 3 and [r["alpha"] for r in records] == [5.0, 0.0]


def test_rrm_model_seed_retrains_on_the_same_labels_and_keeps_its_own_results(short_episodes, tmp_path, capsys):
    import json

    argv = ["rrm", "--task", "metaworld/sweep-into", "--labels", "20", "--kl-weights", "5", "--rrm.max-epochs", "1"]
    argv += ["--rrm.members", "1", "--out", str(tmp_path)]

    def run(*extra: str) -> tuple[str, str]:
        assert main([*argv, *extra]) == 0
        out = capsys.readouterr().out
        return out.splitlines()[0], re.search(r"rho with true progress along expert trajectories (\S+)", out).group(1)

    head, rho = run()
    same_head, same_rho = run("--model-seed", "0")  # the default model seed is --seed: the same model
    other_head, other_rho = run("--model-seed", "7")
    assert same_rho == rho and other_rho != rho
    assert head.split(" labels")[0] == other_head.split(" labels")[0]  # the same labels
    assert other_head.endswith("reward models seeded 7")
    cache = tmp_path / "rrm_results.jsonl"
    records = [json.loads(line) for line in cache.read_text().splitlines()]
    assert len(records) == 3 and len({r["setting"] for r in records}) == 3  # each kept under its own key
    assert run("--model-seed", "7")[1] == other_rho and len(cache.read_text().splitlines()) == 3  # read back
    assert main([*argv, "--temperatures", "1", "--model-seed", "7"]) == 0  # the table path passes it on too
    assert f"| 5 | 1 | {float(other_rho):.3f} ± 0.000 |" in capsys.readouterr().out
    assert main(["rrm", "--seeds", "0,1", "--model-seed", "3"]) == 2
    assert "--model-seed" in capsys.readouterr().err


def test_report_renders_table_and_png(tmp_path, capsys):
    for seed in (0, 1):
        config = apply_overrides(preset("smoke"), {"task": "metaworld/drawer-open", "seed": seed, "steps": 500})
        Trainer(config, tmp_path / "runs" / f"s{seed}").run()
    assert main(["report", str(tmp_path / "runs")]) == 0
    out = capsys.readouterr().out
    finals = [
        100 * json.loads((tmp_path / "runs" / f"s{s}" / "summary.json").read_text())["final_eval_success"]
        for s in (0, 1)
    ]
    mean, std = sum(finals) / 2, abs(finals[0] - finals[1]) / 2  # the population std of two values
    assert f"| Env Dense | {mean:.1f} ± {std:.1f} (n=2); IQM {mean:.1f} [" in out
    assert (tmp_path / "runs" / "report.png").stat().st_size > 10_000


def test_report_names_the_trials_of_a_sweep_it_cannot_show_and_why(tmp_path):
    from corerl.analysis.report import unfinished

    names = ["a_done", "b_started", "c_failed", "d_absent"]
    (tmp_path / "sweep.json").write_text(json.dumps({"trials": [{"name": n} for n in names]}))
    for name in names[:3]:
        (tmp_path / name).mkdir()
    (tmp_path / "a_done" / "summary.json").write_text("{}")
    (tmp_path / "b_started" / "metrics.csv").write_text("step,return\n500,1.0\n1000,2.0\n")
    (tmp_path / "c_failed" / "failed.json").write_text("{}")
    assert unfinished([tmp_path]) == [
        "b_started (started at step 1,000)",
        "c_failed (failed)",
        "d_absent (no folder)",
    ]
    assert unfinished([tmp_path / "a_done"]) == []  # a run folder, not a sweep


def test_bad_kl_weights_is_one_clear_error(capsys):
    assert main(["rrm", "--kl-weights", "five"]) == 2
    assert "--kl-weights" in capsys.readouterr().err


def test_rrm_grid_prints_one_row_per_alpha_and_tau(short_episodes, capsys):
    argv = ["rrm", "--task", "metaworld/sweep-into", "--labels", "20", "--kl-weights", "0,5"]
    argv += ["--temperatures", "1,0.1", "--seeds", "0,1", "--rrm.max-epochs", "1", "--rrm.members", "1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "| α | τ | ρ (mean ± std) | ρ per seed | n | train accuracy |" in out and "seeds 0,1" in out
    assert "reward learner: 48 px frames, --rrm.members 1, --rrm.max-epochs 1\n" in out
    rows = re.findall(
        r"^\| (\S+) \| (\S+) \| (-?\d\.\d{3}) ± (\d\.\d{3}) \| (-?\d\.\d{3}), (-?\d\.\d{3}) \| (\d+) "
        r"\| (\d\.\d{3}) ± \d\.\d{3} \|$",
        out,
        re.M,
    )
    assert [(a, t) for a, t, *_ in rows] == [("0", "-"), ("5", "1"), ("5", "0.1")]  # alpha 0: tau changes nothing
    for _, _, mean, std, first, second, n, _ in rows:
        values = np.array([float(first), float(second)])
        assert n == "2"
        assert abs(values.mean() - float(mean)) <= 0.0015 and abs(values.std() - float(std)) <= 0.0015


@pytest.mark.parametrize("bad", ["1,0", "", "0.1,-1", "one", "1,,0.1"])
def test_bad_temperatures_are_one_clear_error_before_any_work(bad, monkeypatch, capsys):
    from corerl.analysis import standalone

    monkeypatch.setattr(standalone, "collect", lambda *a, **k: pytest.fail("work started"))
    assert main(["rrm", "--temperatures", bad, "--seeds", "0,1"]) == 2
    err = capsys.readouterr().err
    assert "--temperatures" in err and err.count("\n") == 1
    assert main(["rrm", "--seeds", "0,x"]) == 2 and "--seeds" in capsys.readouterr().err
    assert main(["rrm", "--rrm.importance-temperature", "0"]) == 2
    assert "--rrm.importance-temperature must be > 0" in capsys.readouterr().err


def test_rrm_names_the_reward_learner_settings_that_differ_from_the_defaults():
    from corerl.cli import _residual_settings
    from corerl.config import ResidualConfig

    paper = "reward learner: 48 px frames, the default settings (the paper's)"
    assert _residual_settings(ResidualConfig(), 48) == paper
    changed = ResidualConfig(augment_shift=2, label_smoothing=0.1, importance_temperature=0.1)
    assert _residual_settings(changed, 84) == (
        "reward learner: 84 px frames, --rrm.augment-shift 2, --rrm.label-smoothing 0.1"
    )  # tau is a column of the table
