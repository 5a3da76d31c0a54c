"""How the two halves of CoRe's reward behaved in training: their size per step and how well each ranked the
training episodes by true progress (an analysis: ground truth is read here, never by a method)."""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

PARTS = ("formal", "residual")
"""The reward components whose episode sums ``metrics.csv`` logs as ``<part>_return``."""


def episode_parts(run: dict) -> dict[str, dict[str, float]] | None:
    """For one run, over its training episodes after its first critic reset (CoRe's switch; all episodes when it has
    none): per part, the mean reward per step, its std across episodes, and the Spearman rho across episodes between
    the part's episode sum and the episode's final true progress. None when the run logs no part."""
    rows = run["rows"]
    present = [p for p in PARTS if rows and f"{p}_return" in rows[0] and rows[0][f"{p}_return"] != ""]
    if not present:
        return None
    resets = run["summary"].get("critic_reset_steps") or [0]
    start = resets[0] if resets[0] >= 0 else 0
    steps = np.array([int(r["step"]) for r in rows])
    lengths = np.diff(np.concatenate([[0], steps]))
    after = steps > start
    progress = np.array([float(r["progress"]) for r in rows])[after]
    out = {}
    for part in present:
        sums = np.array([float(r[f"{part}_return"]) for r in rows])[after]
        per_step = sums / lengths[after]
        rho = spearmanr(sums, progress).statistic if np.ptp(sums) > 0 and np.ptp(progress) > 0 else float("nan")
        out[part] = {"per_step": float(per_step.mean()), "spread": float(per_step.std()), "rho": float(rho)}
    out["episodes"] = {"n": float(after.sum())}
    return out


def reward_parts_table(groups) -> list[str]:
    """Markdown lines: per row and task, each reward part's weight at the run's end, its mean reward per step and
    spread across the training episodes after the switch, and its rho with those episodes' final progress (mean
    over runs); no lines when no run logs a part."""
    lines = []
    for g in groups:
        measured = [(r, episode_parts(r)) for r in g.runs]
        measured = [(r, m) for r, m in measured if m is not None]
        if not measured:
            continue
        cells = []
        for part in PARTS:
            found = [(r, m[part]) for r, m in measured if part in m]
            if not found:
                cells.append("-")
                continue
            weight = np.mean([float(r["summary"].get("reward_weights", {}).get(part, 1.0)) for r, _ in found])
            mean = {k: float(np.mean([v[k] for _, v in found])) for k in ("per_step", "spread")}
            rhos = [v["rho"] for _, v in found if np.isfinite(v["rho"])]  # a constant part has none
            rho = f"{np.mean(rhos):.2f}" if rhos else "-"
            cells.append(f"{weight:.2f} × {mean['per_step']:+.3f} ± {mean['spread']:.3f}; ρ {rho}")
        episodes = np.mean([m["episodes"]["n"] for _, m in measured])
        lines.append(f"| {g.row} | {g.task.split('/')[-1]} | {' | '.join(cells)} | {episodes:.0f} | {len(measured)} |")
    if not lines:
        return []
    return [
        "",
        "**The reward's parts in training** (the training episodes after the first critic reset, CoRe's switch; all "
        "episodes where there is none): weight at the end × mean reward per step ± its spread across episodes, and "
        "ρ: the Spearman correlation across those episodes of the part's episode sum with the episode's final true "
        "progress (ground truth, for the reader); mean over runs (n)",
        "",
        "| method | task | formal | residual | episodes a run | n |",
        "|---|---|---|---|---|---|",
        *lines,
    ]
