"""The labels' table of docs/results.md: each method's stored labels against ground truth and against what their
shown frames show, per task, read from archived trials.

    python docs/evidence/labels-visible.py SWEEP_OR_ARCHIVE_DIR...

For every trial folder with ``labels-visible.json`` (``corerl agreement --against visible --json``, written by
docs/evidence/sweep-ablation-measures.sh) and ``summary.json``: against truth, the shares of correct / incorrect /
no-preference labels (``labels_against_truth``: "correct" prefers the clip of higher mean true progress, which
includes the arm's hidden reach); against the stand-in without noise (``visible``), the share of pairs whose shown
frames look alike, how many of those were given a preference anyway, and how many of the pairs that differ visibly
were answered as they look. One row per task and method, mean ± std over the seeds. Reads files only; imports
nothing of corerl.
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path


def trial_row(folder: Path) -> dict:
    """One trial's shares, in %."""
    summary = json.loads((folder / "summary.json").read_text())
    visible = json.loads((folder / "labels-visible.json").read_text())
    (ff, fn, fs), (nf, nn, ns), (sf, sn, ss) = visible["confusion"]  # rows: stored labels, columns: visible
    alike, differ = fn + nn + sn, ff + nf + sf + fs + ns + ss
    truth = summary.get("labels_against_truth") or {}
    return {
        "task": summary["task"].split("/")[-1],
        "method": summary["method"],
        "seed": summary["seed"],
        "labels": visible["pairs"],
        "correct": truth.get("correct_pct"),
        "incorrect": truth.get("incorrect_pct"),
        "no_preference": truth.get("no_preference_pct"),
        "alike": 100.0 * alike / visible["pairs"],
        "alike_preferred": 100.0 * (fn + sn) / alike if alike else None,
        "differ_as_seen": 100.0 * (ff + ss) / differ if differ else None,
        "kappa": visible["kappa"],
    }


def cell(values: list, digits: int = 1) -> str:
    """Mean ± population std of the values given (None: not measured, left out)."""
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    spread = statistics.pstdev(values) if len(values) > 1 else 0.0
    return f"{statistics.fmean(values):.{digits}f} ± {spread:.{digits}f}"


def main(paths: list[str]) -> int:
    if not paths:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    folders = sorted({f.parent.resolve() for p in map(Path, paths) for f in p.glob("**/labels-visible.json")})
    rows = [trial_row(f) for f in folders if (f / "summary.json").exists()]
    if not rows:
        print(f"no trial with labels-visible.json and summary.json under {' '.join(paths)}", file=sys.stderr)
        return 2
    print("| task | method | seeds | labels | correct % | incorrect % | no pref. % | frames alike % "
          "| alike, given a preference % | differing, answered as seen % | κ vs visible |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    groups: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault((row["task"], row["method"]), []).append(row)
    for (task, method), group in sorted(groups.items()):
        seeds = ",".join(str(r["seed"]) for r in sorted(group, key=lambda r: r["seed"]))
        keys = ("correct", "incorrect", "no_preference", "alike", "alike_preferred", "differ_as_seen")
        cells = " | ".join(cell([r[k] for r in group]) for k in keys)
        kappa = cell([r["kappa"] for r in group], digits=2)
        labels = round(statistics.fmean(r["labels"] for r in group))
        print(f"| {task} | {method} | {seeds} | {labels} | {cells} | {kappa} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
