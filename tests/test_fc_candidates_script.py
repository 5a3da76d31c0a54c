"""docs/evidence/fc-candidates.py, the F_c table of docs/results.md, on an archived sweep trial."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "docs" / "evidence" / "fc-candidates.py"
TRIAL = ROOT / "docs" / "evidence" / "sweep-ablation" / "metaworld-drawer-open_core_s0"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=60)


def test_each_candidate_of_the_first_search_with_its_random_phase_successes():
    out = _run(str(TRIAL)).stdout.splitlines()
    rows = [line for line in out if line.startswith("| metaworld-drawer-open_core_s0")]
    # the trial's formal/fc/1_48f57a9772d8/metrics.csv: one success, at step 500 (random_steps 1,000)
    assert rows[0] == "| metaworld-drawer-open_core_s0 | 1 | `48f57a9772d8` | 1 of 20 | 1 | 0.05 (chosen) | 0 / 3 |"
    assert [r.split(" | ")[1] for r in rows] == ["1", "2", "3", "4"]
    assert all(" | 0 of 20 | 0 | 0.00 | 0 / 3 |" in r for r in rows[1:])


def test_by_seed_puts_a_column_per_seed_and_no_arguments_is_exit_2():
    out = _run("--by-seed", str(TRIAL)).stdout.splitlines()
    assert out[0] == "| task | candidate | id | seed 0 | chosen on |"
    assert out[2] == "| drawer-open | 1 | `48f57a9772d8` | **1 [1] (0/3)** | s0 |"
    assert _run().returncode == 2
