"""The learning check of the faster fused update: its runs beside the old update's, 5k-step blocks per seed.

Run from this folder after `bash run.sh` (or on the archived runs here): `python compare.py`.
"""

import csv
import json
from pathlib import Path

HERE = Path(__file__).parent


def blocks(run: Path, size: int = 5_000) -> list[float]:
    """Mean training-episode return in each ``size``-step block."""
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    out: dict[int, list[float]] = {}
    for row in rows:
        out.setdefault((int(row["step"]) - 1) // size, []).append(float(row["return"]))
    return [sum(v) / len(v) for _, v in sorted(out.items())]


print("| run | train return per 5k block | eval return at 5k, 10k, ... | eval success | final eval success |")
print("|---|---|---|---|---|")
for run in sorted(p for p in HERE.iterdir() if (p / "summary.json").exists()):
    summary = json.loads((run / "summary.json").read_text())
    curve = summary["eval_curve"]
    train = ", ".join(f"{b:.0f}" for b in blocks(run))
    returns = ", ".join(f"{c['return']:.0f}" for c in curve)
    successes = ", ".join(f"{c['success']:.1f}" for c in curve)
    print(f"| {run.name} | {train} | {returns} | {successes} | {summary['final_eval_success']:.1f} |")
