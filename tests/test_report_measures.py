"""``corerl report``'s sections from files beside a run's summary: reward_quality.json and labels-visible.json."""

import json
from pathlib import Path

from corerl.analysis.reward_quality import save_measures
from corerl.cli import main


def _run(folder: Path, seed: int) -> None:
    folder.mkdir(parents=True)
    (folder / "metrics.csv").write_text("step,episode\n500,1\n")
    curve = [{"step": 500, "success": 0.5, "return": 1.0, "progress": 0.5}]
    summary = {"task": "metaworld/drawer-open", "method": "rrm", "paper_row": "RRM", "seed": seed, "metric": "success"}
    summary |= {"steps": 500, "final_eval_success": 0.5, "final_eval_return": 1.0, "eval_curve": curve, "labels": 10}
    (folder / "summary.json").write_text(json.dumps(summary))


def _records(folder: Path, seed: int, rho: float) -> None:
    record = {"run": folder.name, "task": "metaworld/drawer-open", "method": "RRM", "component": "residual",
              "start": "paper", "seed": seed, "step": 500, "rho": rho, "curve": [0.1] * 20, "trajectories": 9,
              "episodes": 10, "held_out_seed": 1, "bins": 20}  # fmt: skip
    save_measures([record], folder)


def test_the_report_tables_the_runs_reward_quality_and_labels_against_their_frames(tmp_path, capsys):
    for seed in range(3):
        _run(tmp_path / f"rrm_s{seed}", seed)
    _records(tmp_path / "rrm_s0", 0, 0.6)
    _records(tmp_path / "rrm_s1", 1, float("nan"))  # a residual constant along every trajectory: no rho
    _records(tmp_path / "rrm_s2", 2, 0.8)
    # stored labels (rows) against the frames (columns: first, no preference, second)
    visible = {"pairs": 20, "kappa": 0.2, "confusion": [[2, 6, 0], [0, 4, 0], [1, 2, 5]]}
    (tmp_path / "rrm_s0" / "labels-visible.json").write_text(json.dumps(visible))
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    # alike: 6 + 4 + 2 = 12 of 20; a clip preferred on 8 of those 12; of the 8 others 7 as seen
    assert "| RRM | drawer-open | 60.0 | 66.7 | 87.5 | 0.20 | 1 |" in out
    # rho over the two defined runs: mean 0.7, std 0.1; all three runs measured
    assert "| RRM | drawer-open | residual | 0.700 ± 0.100 (n=2) | 3/3 | s0 0.60, s1 -, s2 0.80 | 9 |" in out
    assert "trajectories of 10 expert episodes per task" in out
    assert "Reward quality" in (tmp_path / "r" / "report.md").read_text()


def test_runs_without_those_files_add_no_section_and_a_broken_file_is_one_line(tmp_path, capsys):
    _run(tmp_path / "rrm_s0", 0)
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "Reward quality" not in out and "Labels against what their frames show" not in out
    (tmp_path / "rrm_s0" / "labels-visible.json").write_text('{"pairs": 3}')
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "labels-visible.json: not an agreement result (KeyError" in err and len(err.strip().splitlines()) == 1


def test_records_measured_differently_within_a_row_are_named_not_pooled(tmp_path, capsys):
    for seed in range(2):
        _run(tmp_path / f"rrm_s{seed}", seed)
        _records(tmp_path / f"rrm_s{seed}", seed, 0.5)
    path = tmp_path / "rrm_s1" / "reward_quality.json"
    data = json.loads(path.read_text())
    data["records"][0]["episodes"] = 3
    path.write_text(json.dumps(data))
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 0
    assert "measured with different episodes/held_out_seed/bins" in capsys.readouterr().out
