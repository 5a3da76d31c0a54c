"""docs/evidence/rrm-study.sh, the rho studies' driver: its folders and flags, with a stand-in for corerl."""

import os
import stat
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).parents[1] / "docs" / "evidence" / "rrm-study.sh"

FAKE_CORERL = """#!/usr/bin/env bash
# records its arguments beside itself and writes one result where --out points, as `corerl rrm --out` does
echo "$*" >> "$(dirname "$0")/calls"
while [ $# -gt 0 ]; do [ "$1" = --out ] && out=$2; shift; done
printf '{"alpha": 5.0, "tau": 1.0, "result": {"spearman": 0.5}}\\n' >> "$out/rrm_results.jsonl"
"""


def _fake(tmp_path: Path) -> Path:
    fake = tmp_path / "corerl"
    fake.write_text(FAKE_CORERL)
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    return fake


def _run(tmp_path: Path, *args: str, tasks: str = "drawer-open") -> subprocess.CompletedProcess:
    env = os.environ | {"CORERL": str(_fake(tmp_path)), "TASKS": tasks}
    return subprocess.run(["bash", str(SCRIPT), *args], env=env, capture_output=True, text=True, timeout=60)


def test_init_trains_two_more_models_on_each_seeds_labels(tmp_path):
    done = _run(tmp_path, "init", str(tmp_path / "out"))
    assert done.returncode == 0, done.stderr
    folders = sorted(p.name for p in (tmp_path / "out" / "init" / "drawer-open").iterdir())
    assert folders == ["s0-m100", "s0-m200", "s1-m100", "s1-m200", "s2-m100", "s2-m200"]
    calls = sorted((tmp_path / "calls").read_text().splitlines())
    assert len(calls) == 6
    assert all("--labels 300" in c and "--kl-weights 5" in c for c in calls)
    assert (
        sum(
            f"--seed 1 --out {tmp_path}/out/init/drawer-open/s1-m200 --kl-weights 5 --model-seed 200" in c
            for c in calls
        )
        == 1
    )
    assert done.stdout.count('"spearman": 0.5') == 6


def test_levers_keep_one_folder_per_seed_and_no_model_seed(tmp_path):
    done = _run(tmp_path, "levers", str(tmp_path / "out"))
    calls = (tmp_path / "calls").read_text().splitlines()
    assert not any("--model-seed" in c for c in calls)
    seeds = sorted(p.name for p in (tmp_path / "out" / "shift-4" / "drawer-open").iterdir() if p.is_dir())
    assert seeds == ["s0", "s1", "s2"] and len(calls) == 6 * 3 + 6  # 6 levers x 3 seeds, then 6 tables
    assert done.returncode == 0, done.stderr


def test_an_unknown_mode_is_one_line_and_exit_code_2(tmp_path):
    done = _run(tmp_path, "bogus")
    assert done.returncode == 2 and done.stderr.strip().count("\n") == 0 and "bogus" in done.stderr
