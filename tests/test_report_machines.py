"""``corerl report`` names the machines its runs ran on, from each run's provenance (start and resumes)."""

import json
from pathlib import Path

from corerl.cli import main

AVX2 = {"cpu": "AMD EPYC", "simd": ["avx2"], "amx": False, "cpus": 2, "torch": "2.13.0+cpu"}
AVX512 = {"cpu": "AMD EPYC", "simd": ["avx2", "avx512f"], "amx": False, "cpus": 2, "torch": "2.13.0+cpu"}
XEON = {"cpu": "Intel Xeon", "simd": ["avx2", "avx512f", "amx_bf16"], "amx": True, "cpus": 2, "torch": "2.13.0+cpu"}


def _run(folder: Path, method: str, row: str, seed: int, started: dict, *resumed: dict) -> None:
    folder.mkdir(parents=True)
    (folder / "metrics.csv").write_text("step,episode\n500,1\n")
    curve = [{"step": 500, "success": 0.5, "return": 1.0, "progress": 0.5}]
    provenance = {"machine": started, "resumes": [{"machine": m} for m in resumed]}
    summary = {"task": "metaworld/drawer-open", "method": method, "paper_row": row, "seed": seed, "metric": "success"}
    summary |= {"steps": 500, "final_eval_success": 0.5, "eval_curve": curve, "provenance": provenance}
    (folder / "summary.json").write_text(json.dumps(summary))


def _section(out: str) -> list[str]:
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("**Machine"))
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("**"))
    return [line for line in lines[start:end] if line]


def test_runs_on_two_machines_are_counted_per_row_and_a_moved_run_is_named(tmp_path, capsys):
    _run(tmp_path / "dense_s0", "env-dense", "Env Dense", 0, AVX2)
    _run(tmp_path / "dense_s1", "env-dense", "Env Dense", 1, AVX2, AVX2)  # resumed on the same kind: one machine
    _run(tmp_path / "rrm_s0", "rrm", "RRM", 0, AVX2, AVX512)  # started on one, finished on the other
    _run(tmp_path / "rrm_s1", "rrm", "RRM", 1, AVX512)
    assert main(["report", str(tmp_path)]) == 0
    assert _section(capsys.readouterr().out)[1:] == [
        "| machine | runs there |",
        "|---|---|",
        "| AMD EPYC (avx2), 2 CPUs, torch 2.13.0+cpu | Env Dense 2, RRM 1 |",
        "| AMD EPYC (avx2+avx512f), 2 CPUs, torch 2.13.0+cpu | RRM 2 |",
        "Runs on more than one kind of machine: drawer-open RRM s0.",
    ]


def test_one_machine_is_one_sentence_and_amx_is_named(tmp_path, capsys):
    _run(tmp_path / "rrm_s0", "rrm", "RRM", 0, XEON)
    _run(tmp_path / "rrm_s1", "rrm", "RRM", 1, XEON, XEON)
    assert main(["report", str(tmp_path)]) == 0
    assert _section(capsys.readouterr().out) == [
        "**Machine**: every run ran on Intel Xeon (avx2+avx512f+amx_bf16, AMX), 2 CPUs, torch 2.13.0+cpu "
        "(its provenance)."
    ]


def test_an_older_record_without_simd_flags_is_the_same_kind_and_a_run_without_provenance_is_counted(tmp_path, capsys):
    older = {k: v for k, v in AVX2.items() if k not in ("simd", "amx")}  # written before SIMD flags were recorded
    _run(tmp_path / "rrm_s0", "rrm", "RRM", 0, older, AVX2)  # resumed by a newer corerl on the same machine
    _run(tmp_path / "rrm_s1", "rrm", "RRM", 1, older)
    _run(tmp_path / "rrm_s2", "rrm", "RRM", 2, AVX512)
    summary = json.loads((tmp_path / "rrm_s2" / "summary.json").read_text())
    del summary["provenance"]
    (tmp_path / "rrm_s2" / "summary.json").write_text(json.dumps(summary))
    assert main(["report", str(tmp_path)]) == 0
    assert _section(capsys.readouterr().out)[3:] == [
        "| AMD EPYC (avx2), 2 CPUs, torch 2.13.0+cpu | RRM 1 |",
        "| AMD EPYC (SIMD not recorded), 2 CPUs, torch 2.13.0+cpu | RRM 1 |",
        "| (no machine recorded) | RRM 1 |",
        "Runs on more than one kind of machine: none.",
    ]
