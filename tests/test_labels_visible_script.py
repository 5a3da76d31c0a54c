"""docs/evidence/labels-visible.py, the labels' table of docs/results.md, on hand-made trial folders."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "evidence" / "labels-visible.py"


def _trial(folder: Path, seed: int, confusion: list, truth: dict | None) -> None:
    folder.mkdir(parents=True)
    summary = {"task": "metaworld/drawer-open", "method": "core", "seed": seed, "labels_against_truth": truth}
    (folder / "summary.json").write_text(json.dumps(summary))
    pairs = sum(map(sum, confusion))
    (folder / "labels-visible.json").write_text(
        json.dumps({"pairs": pairs, "confusion": confusion, "kappa": 0.1 * seed})
    )


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=60)


def test_a_row_per_task_and_method_with_the_seeds_spread(tmp_path):
    truth = {"correct_pct": 30.0, "incorrect_pct": 40.0, "no_preference_pct": 30.0}
    _trial(tmp_path / "a_core_s0", 0, [[10, 46, 0], [1, 49, 1], [0, 61, 12]], truth)  # 180 pairs, 156 look alike
    _trial(tmp_path / "a_core_s1", 1, [[5, 0, 0], [0, 5, 0], [0, 0, 10]], None)  # 20 pairs, 5 alike, none preferred
    (tmp_path / "unfinished").mkdir()
    (tmp_path / "unfinished" / "labels-visible.json").write_text("{}")  # no summary.json: left out
    done = _run(str(tmp_path))
    assert done.returncode == 0, done.stderr
    row = done.stdout.splitlines()[2]
    # alike 156/180 = 86.7 and 5/20 = 25.0; given a preference 107/156 = 68.6 and 0/5; differing as seen 22/24, 15/15
    assert row == (
        "| drawer-open | core | 0,1 | 100 | 30.0 ± 0.0 | 40.0 ± 0.0 | 30.0 ± 0.0 | 55.8 ± 30.8 | 34.3 ± 34.3 "
        "| 95.8 ± 4.2 | 0.05 ± 0.05 |"
    )


def test_nothing_to_read_is_exit_2(tmp_path):
    assert _run().returncode == 2
    done = _run(str(tmp_path))
    assert done.returncode == 2 and "no trial with labels-visible.json" in done.stderr
