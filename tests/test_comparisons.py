"""rliable's probability of improvement and performance profile, against counts worked out by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from corerl.analysis.stats import performance_profile, probability_of_improvement


def test_probability_of_improvement_is_the_per_task_pair_count_averaged_over_tasks():
    # task 1: X [100, 0, 100] vs Y [0, 0, 0] -> 6 wins, 3 ties of 9 pairs = 7.5 / 9; task 2: X always loses -> 0
    p, low, high = probability_of_improvement([[100, 0, 100], [0, 0, 0]], [[0, 0, 0], [100, 100, 100]])
    assert p == pytest.approx((7.5 / 9 + 0.0) / 2)
    assert 0.0 <= low <= p <= high <= 0.5  # task 2 is 0 in every replicate, task 1 at most 1
    assert probability_of_improvement([[1, 1]], [[1, 1]]) == (0.5, 0.5, 0.5)  # all ties
    assert probability_of_improvement([[3, 4]], [[1, 2]]) == (1.0, 1.0, 1.0)
    # a task where either method has no run is left out (not counted as a loss)
    assert probability_of_improvement([[3], []], [[1], [9]])[0] == 1.0
    assert np.isnan(probability_of_improvement([[]], [[1]])[0])


def test_an_interval_decides_the_papers_ordering_only_when_it_excludes_one_half():
    from corerl.analysis.comparisons import ordering

    assert ordering(0.51, 0.9) == "holds"
    assert ordering(0.1, 0.49) == "reversed"
    assert [ordering(0.5, 0.9), ordering(0.2, 0.5), ordering(0.3, 0.7)] == ["not resolved"] * 3
    assert ordering(0.5, 0.5) == "tied"
    # a verdict needs 3 runs a cell: one run each gives [p, p], an interval that excludes 0.5 by construction
    assert [ordering(1.0, 1.0, 1), ordering(0.6, 0.9, 2), ordering(0.5, 0.5, 0)] == ["too few runs"] * 3
    assert ordering(0.6, 0.9, 3) == "holds"


def test_the_fewest_runs_counts_only_the_tasks_both_rows_ran(tmp_path):
    from corerl.analysis.comparisons import fewest_runs
    from corerl.analysis.report import group_runs, load_runs

    def load_groups(folders):
        return group_runs(load_runs(folders))[0]

    for seed in range(3):
        _finished_run(tmp_path / f"a_core_{seed}", "metaworld/drawer-open", "core", "CoRe", seed, 1.0)
        _finished_run(tmp_path / f"a_frm_{seed}", "metaworld/drawer-open", "frm", "FRM", seed, 0.0)
    _finished_run(tmp_path / "b_core_0", "metaworld/button-press", "core", "CoRe", 0, 1.0)  # FRM never ran it
    groups = load_groups([tmp_path])
    assert fewest_runs(groups, "CoRe", "FRM") == 3
    _finished_run(tmp_path / "b_frm_0", "metaworld/button-press", "frm", "FRM", 0, 0.0)
    _finished_run(tmp_path / "b_frm_1", "metaworld/button-press", "frm", "FRM", 1, 0.0)
    assert fewest_runs(load_groups([tmp_path]), "CoRe", "FRM") == 1  # button-press: CoRe 1, FRM 2
    assert fewest_runs(groups, "CoRe", "RRM") == 0


def test_probability_of_improvement_is_antisymmetric_and_its_interval_covers_the_truth():
    rng = np.random.default_rng(0)
    x = [rng.normal(1.0, 1.0, 50), rng.normal(1.0, 1.0, 50)]
    y = [rng.normal(0.0, 1.0, 50), rng.normal(0.0, 1.0, 50)]
    p_xy, low, high = probability_of_improvement(x, y)
    assert p_xy + probability_of_improvement(y, x)[0] == pytest.approx(1.0)
    true = 0.760  # P(N(1,1) > N(0,1)) = Phi(1 / sqrt 2)
    assert low < true < high < low + 0.2  # 100 runs a method: an interval about 0.12 wide
    narrow = probability_of_improvement([v[:5] for v in x], [v[:5] for v in y])
    assert narrow[2] - narrow[1] > high - low  # fewer runs, a wider interval


def test_performance_profile_is_the_fraction_of_runs_above_each_level_with_each_task_weighing_the_same():
    taus = [0, 49, 99, 100]
    point, low, high = performance_profile([[0, 50, 100], [100, 100, 100]], taus, reps=500)
    np.testing.assert_allclose(point, [(2 / 3 + 1) / 2, (2 / 3 + 1) / 2, (1 / 3 + 1) / 2, 0.0])
    assert low[-1] == 0.0 and high[-1] == 0.0  # no run is above 100 % in any replicate
    assert np.all(low <= point) and np.all(point <= high) and np.all(high <= 1.0)
    assert low[0] >= 0.5  # the second task is above every level below 100 in every replicate


def _finished_run(folder, task: str, method: str, row: str, seed: int, success: float) -> None:
    from corerl.config import apply_overrides, preset, to_json

    folder.mkdir(parents=True)
    config = apply_overrides(preset("smoke"), {"task": task, "method": method, "seed": seed})
    (folder / "config.json").write_text(to_json(config))
    (folder / "metrics.csv").write_text("step,episode,return\n1000,2,1.0\n")
    curve = [{"step": 1000, "success": success, "return": 1.0, "progress": success}]
    summary = {"task": task, "method": method, "paper_row": row, "seed": seed, "metric": "success", "steps": 1000}
    summary |= {"final_eval_success": success, "final_eval_return": 1.0, "eval_curve": curve}
    (folder / "summary.json").write_text(json.dumps(summary))


def test_the_report_gives_p_core_over_each_other_method_and_writes_a_performance_profile(tmp_path, capsys):
    from corerl.cli import main

    finals = {"core": ("CoRe", [1.0, 1.0, 0.7]), "env-dense": ("Env Dense", [1.0, 1.0, 0.9]), "frm": ("FRM", [0.0] * 3)}
    for method, (row, values) in finals.items():
        for seed, success in enumerate(values):
            _finished_run(tmp_path / f"{method}_s{seed}", "metaworld/button-press", method, row, seed, success)
    assert main(["report", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    # CoRe [100, 100, 70] vs Env Dense [100, 100, 90]: per CoRe run 2/3, 2/3, 0 -> 4/9
    assert f"| Env Dense | {4 / 9:.2f} [" in out
    assert "| FRM | 1.00 [1.00, 1.00] | holds | button-press 1.00 |" in out
    assert f"| Env Dense | {4 / 9:.2f} [0.00, " in out and "| not resolved | button-press 0.44 |" in out
    assert "| CoRe |" not in out.split("P(CoRe > X) [95% CI]")[1].split("\n\n")[0]  # not compared with itself
    assert (tmp_path / "report-profile.png").stat().st_size > 10_000
    assert (tmp_path / "report-improvement.png").stat().st_size > 10_000  # P(CoRe > X) by both scores, as a plot
    assert "P(CoRe > X)" in (tmp_path / "report.md").read_text()
    from corerl.analysis.comparisons import improvement_plot, p_rows
    from corerl.analysis.report import group_runs, load_runs

    groups = group_runs(load_runs([tmp_path]))[0]
    found = {x: (p, verdict) for _, x, p, _, _, verdict in p_rows(groups)}
    assert found["FRM"] == (1.0, "holds") and found["Env Dense"][0] == pytest.approx(4 / 9)
    only_core = [g for g in groups if g.row == "CoRe"]
    assert p_rows(only_core) == [] and improvement_plot(only_core, tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


def test_the_report_gives_each_rows_labels_against_ground_truth(tmp_path, capsys):
    from corerl.cli import main

    shares = [(60.0, 10.0, 30.0, 0.5), (40.0, 20.0, 40.0, None)]  # two seeds, one without scores (rho None)
    for seed, (correct, incorrect, none, rho) in enumerate(shares):
        folder = tmp_path / f"core_s{seed}"
        _finished_run(folder, "metaworld/drawer-open", "core", "CoRe", seed, 1.0)
        summary = json.loads((folder / "summary.json").read_text())
        summary["labels_against_truth"] = {
            "correct_pct": correct, "incorrect_pct": incorrect, "no_preference_pct": none,
            "score_spearman": rho, "pairs": 400 + 20 * seed, "failed": 0,
        }  # fmt: skip
        (folder / "summary.json").write_text(json.dumps(summary))
    _finished_run(tmp_path / "dense_s0", "metaworld/drawer-open", "env-dense", "Env Dense", 0, 1.0)  # no labels
    assert main(["report", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| CoRe | drawer-open | 50.0 | 15.0 | - | - | 35.0 | 0.50 | 410 | 2 |" in out
    assert "| Env Dense | drawer-open |" not in out.split("Labels against ground truth")[1]
    # seed 0's labels against truth (corerl agreement --against truth --json): the incorrect 10 % is 4 + 6
    # (rows: stored first / none / second; columns: truth first / tie / second; 50 pairs)
    truth = {"pairs": 50, "confusion": [[15, 2, 1], [5, 5, 5], [1, 1, 15]], "against": "truth", "kappa": 0.5}
    (tmp_path / "core_s0" / "labels-truth.json").write_text(json.dumps(truth))
    assert main(["report", str(tmp_path)]) == 0
    assert "| CoRe | drawer-open | 50.0 | 15.0 | 4.0 (1) | 6.0 (1) | 35.0 | 0.50 | 410 | 2 |" in capsys.readouterr().out
    (tmp_path / "core_s1" / "labels-truth.json").write_text(
        json.dumps({**truth, "confusion": [[5, 5, 5], [5, 5, 5], [5, 5, 10]]})
    )
    assert main(["report", str(tmp_path)]) == 0  # seed 1: 10 of 50 the worse segment, 10 a tie decided
    assert "| CoRe | drawer-open | 50.0 | 15.0 | 12.0 | 13.0 | 35.0 | 0.50 | 410 | 2 |" in capsys.readouterr().out
    (tmp_path / "core_s1" / "labels-truth.json").write_text('{"pairs": 3}')
    assert main(["report", str(tmp_path)]) == 2
    assert "labels-truth.json: not an agreement result (KeyError" in capsys.readouterr().err


def test_the_last_three_evaluations_table_averages_each_runs_tail_and_compares_by_it(tmp_path, capsys):
    from corerl.cli import main

    def run(name: str, method: str, row: str, seed: int, curve: list[float]) -> None:
        folder = tmp_path / name
        _finished_run(folder, "metaworld/drawer-open", method, row, seed, curve[-1])
        summary = json.loads((folder / "summary.json").read_text())
        points = [{"step": 1000 * (i + 1), "success": s, "return": 1.0, "progress": s} for i, s in enumerate(curve)]
        (folder / "summary.json").write_text(json.dumps(summary | {"eval_curve": points}))

    # CoRe ends high once and low before: tails 1.0/0.2/0.3 -> 50.0, 0.0/0.0/0.9 -> 30.0, 0.6/0.6/0.6 -> 60.0
    for seed, curve in enumerate([[0.0, 1.0, 0.2, 0.3], [0.5, 0.0, 0.0, 0.9], [0.1, 0.6, 0.6, 0.6]]):
        run(f"core_{seed}", "core", "CoRe", seed, curve)
    for seed in range(3):  # FRM's tail is 70 % in every run
        run(f"frm_{seed}", "frm", "FRM", seed, [0.0, 0.7, 0.7, 0.7])
    run("short", "rrm", "RRM", 0, [0.0, 1.0])  # two evaluations: no tail, no row
    assert main(["report", str(tmp_path)]) == 0
    out = capsys.readouterr().out.split("**The last 3 evaluations**")[1].split("**Beside the paper**")[0]
    assert "| CoRe | 46.7 ± 12.5 (3) |" in out  # mean of 50, 30, 60; population std sqrt(466.7 / 3) = 12.47
    assert "| FRM | 70.0 ± 0.0 (3) |" in out and "| RRM |" not in out
    # every CoRe tail (50, 30, 60) is below every FRM tail (70): P = 0 in every resample
    assert "P(CoRe > X) by the last 3: FRM 0.00 [0.00, 0.00] reversed" in out
