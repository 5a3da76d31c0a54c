"""``corerl report``'s table beside the paper: each cell with Table 1's or 2's value, the row means and CoRe − X,
worked out by hand from the paper's numbers."""

import json
from pathlib import Path

import pytest

from corerl.cli import main
from corerl.config import apply_overrides, preset, to_json


def _run(folder: Path, task: str, method: str, row: str, seed: int, success: float, **settings) -> None:
    folder.mkdir(parents=True)
    config = apply_overrides(preset("metaworld"), {"task": task, "method": method, "seed": seed, **settings})
    (folder / "config.json").write_text(to_json(config))
    (folder / "metrics.csv").write_text("step,episode\n500,1\n")
    curve = [{"step": 100_000, "success": success, "return": 1.0, "progress": 0.5}]
    summary = {"task": task, "method": method, "paper_row": row, "seed": seed, "metric": "success", "steps": 100_000}
    summary |= {"final_eval_success": success, "final_eval_return": 1.0, "eval_curve": curve}
    (folder / "summary.json").write_text(json.dumps(summary))


def _paper_rows(out: str) -> list[str]:
    block = out.split("**Beside the paper**")[1].split("\n\n")[1]
    return block.splitlines()[2:]


def test_each_cell_stands_beside_the_papers_value_for_its_row_and_task(tmp_path, capsys):
    drawer, button, sweep = "metaworld/drawer-open", "metaworld/button-press", "metaworld/sweep-into"
    for seed, success in enumerate((1.0, 0.8, 0.6)):
        _run(tmp_path / f"core_d{seed}", drawer, "core", "CoRe", seed, success)
        _run(tmp_path / f"core_b{seed}", button, "core", "CoRe", seed, 1.0)
        _run(tmp_path / f"dense_b{seed}", button, "env-dense", "Env Dense", seed, 0.5)
    _run(tmp_path / "frm_d", drawer, "frm", "FRM", 0, 0.4)  # 5 searches: FRM^4
    _run(tmp_path / "frm1_d", drawer, "frm", "FRM", 0, 0.2, frm={"searches": 2})  # FRM^1: not in the paper
    _run(tmp_path / "rrm_b", button, "rrm", "RRM", 0, 0.1)
    _run(tmp_path / "rrm_d", drawer, "rrm", "RRM", 0, 0.3)
    _run(tmp_path / "sparse_s", sweep, "env-sparse", "Env Sparse", 0, 0.3)  # CoRe never ran sweep-into
    assert main(["report", str(tmp_path)]) == 0
    rows = _paper_rows(capsys.readouterr().out)  # columns in the order the runs are found: button, drawer, sweep
    # Table 1: CoRe 100 on drawer-open and button-press; Env Dense 100 on button-press; Table 2: FRM^4 drawer 100,
    # RRM sweep-into 94.0
    assert rows[0] == "| CoRe | CoRe | 100.0 (3) / 100.0 | 80.0 (3) / 100.0 | - | 90.0 / 100.0 | - |"
    assert "| Env Dense | Env Dense | 50.0 (3) / 100.0 | - | - | 50.0 / 100.0 | +50.0 / +0.0 |" in rows
    frm = [r for r in rows if r.startswith("| FRM")]
    assert len(frm) == 2  # the two settings are two rows, each with its own paper row
    assert any(r.endswith("| FRM^4 | - | 40.0 (1) / 100.0 | - | 40.0 / 100.0 | +40.0 / +0.0 |") for r in frm)
    assert any(r.endswith("| - | - | 20.0 (1) / - | - | 20.0 / - | +60.0 / - |") for r in frm)
    # RRM: button-press 8.7, drawer-open 88.7; CoRe − RRM: ours 90 - 20, the paper's 100 - 48.7
    assert "| RRM | RRM | 10.0 (1) / 8.7 | 30.0 (1) / 88.7 | - | 20.0 / 48.7 | +70.0 / +51.3 |" in rows
    assert "| Env Sparse | Env Sparse | - | - | 30.0 (1) / 60.0 | 30.0 / 60.0 | - |" in rows  # no task shared
    assert len(rows) == 6


def test_the_papers_rows_average_to_the_means_its_text_gives():
    """Section 5.2's 7-task averages (Text2Reward's 74.2 is 74.29 by its table; Env Dense's 99.3 is the text's
    "Human")."""
    import numpy as np

    from corerl.analysis.paper import PAPER_SUCCESS

    text = {"CoRe": 99.0, "Env Sparse": 69.6, "CLIP Score": 4.8, "Eureka": 75.5, "Text2Reward": 74.2, "RL-VLM-F": 56.8}
    text |= {"PrefVLM": 18.6, "ERL-VLM": 37.0, "Env Dense": 99.3}
    for row, mean in text.items():
        assert np.mean(list(PAPER_SUCCESS[row].values())) == pytest.approx(mean, abs=0.1), row
    # Table 2's rows, by two cells each that no other row shares
    assert (PAPER_SUCCESS["FRM^0"]["metaworld/button-press"], PAPER_SUCCESS["FRM^2"]["metaworld/dial-turn"]) == (
        17.3,
        79.3,
    )
    assert (PAPER_SUCCESS["FRM^4"]["metaworld/peg-insert"], PAPER_SUCCESS["RRM w/o imp"]["metaworld/dial-turn"]) == (
        88.0,
        33.5,
    )
    assert PAPER_SUCCESS["RRM"]["metaworld/hammer"] == 49.3 and len(PAPER_SUCCESS) == 14


def test_a_deformable_task_and_a_row_the_paper_lacks_have_no_paper_value(tmp_path, capsys):
    _run(tmp_path / "fused", "metaworld/soccer", "frm-fused", "FRM (CoRe's fusion)", 0, 0.5)
    _run(tmp_path / "core", "metaworld/soccer", "core", "CoRe", 0, 0.7)
    cloth = tmp_path / "cloth"
    _run(cloth, "deformable/fold-cloth", "core", "CoRe", 0, 0.0)
    summary = json.loads((cloth / "summary.json").read_text())
    (cloth / "summary.json").write_text(json.dumps(summary | {"metric": "return", "final_eval_return": -0.2}))
    assert main(["report", str(tmp_path)]) == 0
    rows = _paper_rows(capsys.readouterr().out)
    assert rows == [
        "| CoRe | CoRe | 70.0 (1) / 100.0 | 70.0 / 100.0 | - |",
        "| FRM (CoRe's fusion) | - | 50.0 (1) / - | 50.0 / - | +20.0 / - |",
    ]  # fold-cloth is no column: the MuJoCo port's rewards are not SoftGym's


def test_a_rows_paper_row_is_each_cells_own_and_counts_the_searches_that_ran(tmp_path, capsys):
    # one FRM row (its settings differ only between tasks): 3 searches set on soccer (FRM^2); on hammer 1 set but
    # 5 ran by its summary (FRM^4: what ran wins over what was set)
    _run(tmp_path / "frm_soccer", "metaworld/soccer", "frm", "FRM", 0, 0.5, frm={"searches": 3})
    _run(tmp_path / "frm_hammer", "metaworld/hammer", "frm", "FRM", 0, 0.5, frm={"searches": 1})
    summary = json.loads((tmp_path / "frm_hammer" / "summary.json").read_text())
    (tmp_path / "frm_hammer" / "summary.json").write_text(json.dumps(summary | {"formal_searches": 5}))
    assert main(["report", str(tmp_path)]) == 0
    rows = _paper_rows(capsys.readouterr().out)  # hammer's column first (its folder is found first)
    assert rows == ["| FRM | FRM^2, FRM^4 | 50.0 (1) / 54.0 | 50.0 (1) / 100.0 | 50.0 / 77.0 | - |"]
