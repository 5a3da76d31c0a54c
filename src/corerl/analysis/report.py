"""``corerl report``: a paper-style table (methods x tasks, mean +- std over seeds) and learning-curve plots."""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from corerl.errors import CheckpointError


def load_runs(run_dirs: list[Path]) -> list[dict]:
    """Summary plus metrics rows of every finished run folder given (folders holding runs are searched)."""
    runs = []
    for root in run_dirs:
        root = Path(root)
        found = (
            [root]
            if (root / "summary.json").exists()
            else sorted(p.parent for p in root.rglob("summary.json") if "fc" not in p.parts)
        )
        if not found:
            raise CheckpointError(f"{root} holds no finished run (no summary.json)")
        for run in found:
            summary = json.loads((run / "summary.json").read_text())
            with (run / "metrics.csv").open(newline="") as f:
                rows = list(csv.DictReader(f))
            runs.append({"dir": run, "summary": summary, "rows": rows})
    return runs


def _metric(summary: dict) -> tuple[str, float]:
    if summary.get("metric", "success") == "return":
        return "return", summary["final_eval_return"]
    return "success %", 100.0 * summary["final_eval_success"]


def table(runs: list[dict]) -> str:
    """Markdown table: one row per method, one column per task, mean +- std of the final metric over seeds."""
    cells: dict[tuple[str, str], list[float]] = defaultdict(list)
    extra: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    tasks, methods = [], []
    for run in runs:
        s = run["summary"]
        task, method = s["task"], s.get("paper_row") or s["method"]
        tasks += [task] if task not in tasks else []
        methods += [method] if method not in methods else []
        cells[(method, task)].append(_metric(s)[1])
        for key in ("labels", "tokens", "cost_usd", "wall_hours"):
            extra[method][key].append(float(s.get(key) or 0))
        extra[method]["env_steps"].append(float(s.get("env_steps_total", s["steps"])))  # candidate trainings too
        # images the labeler was shown (paper Table 3); runs of older versions only recorded images sent to an API
        extra[method]["images"].append(float(s.get("images_queried", s.get("images_sent")) or 0))
    short = [t.split("/")[-1] for t in tasks]
    head = "| method | " + " | ".join(short) + " | labels | images | tokens | $ | hours | env steps |"
    lines = [head, "|" + "---|" * (len(tasks) + 7)]
    for method in methods:
        row = [method]
        for task in tasks:
            values = cells.get((method, task))
            row.append("-" if not values else f"{np.mean(values):.1f} ± {np.std(values):.1f} (n={len(values)})")
        e = extra[method]
        row += [
            f"{np.mean(e['labels']):.0f}",
            f"{np.mean(e['images']):.0f}",
            f"{np.mean(e['tokens']):.0f}",
            f"{np.mean(e['cost_usd']):.4f}",
            f"{np.mean(e['wall_hours']):.3f}",
            f"{np.mean(e['env_steps']):.0f}",
        ]
        lines.append("| " + " | ".join(row) + " |")
    stand_ins = sorted({x for r in runs for x in r["summary"].get("offline_stand_ins", [])})
    if stand_ins:
        lines.append("")
        lines.append(f"Offline stand-ins were used for: {', '.join(stand_ins)} (not a real LLM/VLM).")
    return "\n".join(lines)


def plot(runs: list[dict], path: Path) -> Path:
    """Per task: eval success (mean +- std over seeds per method) and, per run, formal/residual episode returns."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["summary"]["task"] for r in runs))
    fig, axes = plt.subplots(2, len(tasks), figsize=(5.5 * len(tasks), 7.5), squeeze=False)
    for col, task in enumerate(tasks):
        top, bottom = axes[0][col], axes[1][col]
        by_method: dict[str, list[dict]] = defaultdict(list)
        for run in runs:
            if run["summary"]["task"] == task:
                by_method[run["summary"].get("paper_row") or run["summary"]["method"]].append(run)
        for method, group in by_method.items():
            curves = [[(c["step"], 100 * c["success"]) for c in r["summary"]["eval_curve"]] for r in group]
            steps = sorted({s for c in curves for s, _ in c})
            values = np.array([[dict(c).get(s, np.nan) for s in steps] for c in curves])
            mean, std = np.nanmean(values, 0), np.nanstd(values, 0)
            line = top.plot(steps, mean, marker="o", ms=3, label=f"{method} success (n={len(group)})")[0]
            if len(group) > 1:
                top.fill_between(steps, mean - std, mean + std, alpha=0.2, color=line.get_color())
            progress = [
                [(c["step"], 100 * c["progress"]) for c in r["summary"]["eval_curve"] if "progress" in c] for r in group
            ]
            if any(progress):
                values = np.array([[dict(c).get(s, np.nan) for s in steps] for c in progress])
                top.plot(
                    steps,
                    np.nanmean(values, 0),
                    ls="--",
                    color=line.get_color(),
                    lw=1,
                    label=f"{method} true progress at episode end",
                )
            for r in group[:1]:
                parts = [k for k in ("formal", "residual") if any(x.get(f"{k}_return") for x in r["rows"])]
                if parts:  # only the components the method has; the sum only when it has both
                    x = [int(row["step"]) for row in r["rows"]]
                    values = {k: np.array([float(row[f"{k}_return"] or 0) for row in r["rows"]]) for k in parts}
                    for k in parts:
                        bottom.plot(x, values[k], label=f"{method}: {k}", lw=1)
                    if len(parts) == 2:
                        bottom.plot(x, values["formal"] + values["residual"], label=f"{method}: sum", lw=1.5)
        top.set_title(task)
        top.set_ylabel("eval success / progress (%)")
        top.set_ylim(-5, 105)
        top.grid(alpha=0.3)
        top.legend(fontsize=8)
        bottom.set_xlabel("env steps")
        bottom.set_ylabel("episode reward (as collected)")
        bottom.grid(alpha=0.3)
        if bottom.lines:
            bottom.legend(fontsize=7)
    stand_ins = sorted({x for r in runs for x in r["summary"].get("offline_stand_ins", [])})
    if stand_ins:
        fig.suptitle(f"offline stand-ins used for: {', '.join(stand_ins)}", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
