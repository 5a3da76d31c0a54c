"""``corerl report``'s first table: tasks × methods, the IQM over tasks and P(CoRe > X), computed by hand here."""

import json
import re
from pathlib import Path

from corerl.cli import main
from corerl.config import apply_overrides, preset, to_json


def _run(folder: Path, task: str, method: str, row: str, seed: int, success: float) -> None:
    folder.mkdir(parents=True)
    (folder / "metrics.csv").write_text("step,episode\n500,1\n")
    curve = [{"step": 500, "success": success, "return": 1.0, "progress": 0.5}]
    summary = {"task": task, "method": method, "paper_row": row, "seed": seed, "metric": "success", "steps": 500}
    summary |= {"final_eval_success": success, "final_eval_return": 1.0, "eval_curve": curve}
    (folder / "summary.json").write_text(json.dumps(summary))


def _glance(out: str) -> list[str]:
    lines = out.splitlines()
    assert lines[0].startswith("**At a glance**")
    return lines[2 : lines.index("", 2)]


def test_the_first_table_holds_each_cell_the_iqm_over_tasks_and_p_core_over_each(tmp_path, capsys):
    a, b = "metaworld/drawer-open", "metaworld/button-press"
    for seed, (dense, core) in enumerate([(0.0, 1.0), (0.2, 0.8), (0.4, 0.6)]):  # env-dense listed first
        _run(tmp_path / f"a_dense_{seed}", a, "env-dense", "Env Dense", seed, dense)
        _run(tmp_path / f"a_core_{seed}", a, "core", "CoRe", seed, core)
        _run(tmp_path / f"a_frm_{seed}", a, "frm", "FRM", seed, 0.7)
        _run(tmp_path / f"b_dense_{seed}", b, "env-dense", "Env Dense", seed, 0.5)
    for seed in range(2):
        _run(tmp_path / f"b_core_{seed}", b, "core", "CoRe", seed, 0.5)
    assert main(["report", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    head, bar, *rows = _glance(out)
    assert head.split(" | ")[1:] == ["CoRe", "Env Dense", "FRM |"]  # CoRe's column first
    assert rows[:2] == [
        "| drawer-open | 80.0 ± 16.3 (3) | 20.0 ± 16.3 (3) | 70.0 ± 0.0 (3) |",  # population std: sqrt(800 / 3)
        "| button-press | 50.0 ± 0.0 (2) | 50.0 ± 0.0 (3) | - |",
    ]
    # IQM: the middle half of the pooled runs (25 % trimmed off each end): CoRe 50, 50, 60, 80, 100 -> 50, 60, 80
    iqm = re.fullmatch(
        r"\| MetaWorld IQM \| ([\d.]+) \[[\d.]+, [\d.]+\] \| ([\d.]+) \[[\d.]+, [\d.]+\] \| - \|", rows[2]
    )
    assert iqm and (float(iqm.group(1)), float(iqm.group(2))) == (63.3, 40.0)
    # P(CoRe > Env Dense): drawer-open 9/9 pairs in every resample (60 > 40), button-press all ties 0.5: mean 0.75;
    # an interval above 0.5, but CoRe has 2 runs on button-press: no verdict.
    # P(CoRe > FRM): drawer-open only, 6 of 9 pairs; a resample of CoRe's runs can be all 60 % or all 100 %.
    p = re.fullmatch(
        r"\| P\(CoRe > X\) \| - \| 0\.75 \[0\.75, 0\.75\] too few runs \| 0\.67 \[([\d.]+), ([\d.]+)\] (.+) \|",
        rows[3],
    )
    assert p and float(p.group(1)) < 0.5 < float(p.group(2)) and p.group(3) == "not resolved (1 of 2 tasks)"
    assert len(rows) == 4
    assert "| Env Dense | 0.75 [0.75, 0.75] | too few runs | drawer-open 1.00, button-press 0.50 |" in out  # P table


def test_a_deformable_task_is_a_row_of_rewards_outside_the_iqm_and_p_and_a_split_core_gets_a_p_row_each(
    tmp_path, capsys
):
    a, b = "metaworld/drawer-open", "metaworld/button-press"
    for seed in range(2):
        _run(tmp_path / f"a_dense_{seed}", a, "env-dense", "Env Dense", seed, 0.0)
        _run(tmp_path / f"b_dense_{seed}", b, "env-dense", "Env Dense", seed, 0.0)
        _run(tmp_path / f"a_core_{seed}", a, "core", "CoRe", seed, 1.0)
        _run(tmp_path / f"b_core_{seed}", b, "core", "CoRe", seed, 1.0)
    assert main(["report", str(tmp_path)]) == 0
    plain = _glance(capsys.readouterr().out)
    for seed, reward in enumerate((900.0, 700.0)):  # far above every success %, were it pooled with them
        folder = tmp_path / f"cloth_core_{seed}"
        _run(folder, "deformable/fold-cloth", "core", "CoRe", seed, 0.0)
        summary = json.loads((folder / "summary.json").read_text())
        summary |= {"metric": "return", "final_eval_return": reward}
        (folder / "summary.json").write_text(json.dumps(summary))
    assert main(["report", str(tmp_path)]) == 0
    head, bar, *rows = _glance(capsys.readouterr().out)
    assert "| fold-cloth | 800.0 ± 100.0 (2) | - |" in rows
    assert [r for r in rows if not r.startswith("| fold-cloth")] == plain[2:]  # the IQM and P rows unchanged
    assert "| MetaWorld IQM | 100.0 [100.0, 100.0] | 0.0 [0.0, 0.0] |" in rows
    assert "| P(CoRe > X) | - | 1.00 [1.00, 1.00] too few runs |" in rows  # 2 runs a cell
    # CoRe split in two rows by a setting: each gets its own P row, and neither is compared with the other
    for name, task, kl_weight in [
        ("a_core_0", a, 0.0),
        ("a_core_1", a, 5.0),
        ("b_core_0", b, 5.0),
        ("b_core_1", b, 5.0),
        ("cloth_core_0", "deformable/fold-cloth", 5.0),
        ("cloth_core_1", "deformable/fold-cloth", 5.0),
    ]:
        config = apply_overrides(preset("metaworld"), {"task": task, "method": "core", "rrm": {"kl_weight": kl_weight}})
        (tmp_path / name / "config.json").write_text(to_json(config))
    assert main(["report", str(tmp_path)]) == 0
    head, bar, *rows = _glance(capsys.readouterr().out)
    assert head.split(" | ")[1:3] == ["CoRe (rrm.kl_weight=0.0)", "CoRe (rrm.kl_weight=5.0)"]
    p_rows = [r for r in rows if r.startswith("| P(")]
    assert [r.split(" | ")[0] for r in p_rows] == [
        "| P(CoRe (rrm.kl_weight=0.0) > X)",
        "| P(CoRe (rrm.kl_weight=5.0) > X)",
    ]
    assert all(r.split(" | ")[1:3] == ["-", "-"] for r in p_rows), p_rows  # not compared with each other
    assert p_rows[0].endswith("| 1.00 [1.00, 1.00] too few runs (1 of 2 tasks) |")  # drawer-open only, 1 run
