"""What a run spent, beside what it learned: the F_c search's candidates, where each row's hours went and on which
machines."""

from __future__ import annotations

import numpy as np

BASELINE = "Env Dense"
"""The row (paper name) whose hours the others are divided by: SAC on the environment's reward alone."""
WALL_PARTS = (
    "update",
    "initial search",
    "residual events",
    "relabel",
    "render",
    "env",
    "evaluation",
    "reward",
    "formal events",
    "fusion events",
    "checkpoint",
    "other",
)
"""The wall-split parts (``summary.json["wall_split_s"]``) in the order the table shows them; others follow."""


def fc_table(groups) -> list[str]:
    """Markdown lines: per run with an F_c search, each candidate's task-completion score in the order proposed (a
    rejected program has none), the chosen one (the highest, ties to the first proposed) and its id, the search's env
    steps, whether a later preference search replaced it; then whether the runs of one task and seed (several
    methods, e.g. CoRe and its formal-only ablation) chose the same program. No lines when no run searched."""
    lines, chosen_by = [], {}
    for g in groups:
        for run in sorted(g.runs, key=lambda r: r["summary"].get("seed", 0)):
            s = run["summary"]
            scores = s.get("fc_scores")
            if not scores:
                continue
            ids, values = list(scores), [float(v) for v in scores.values()]
            chosen = int(np.argmax(values))  # the first of the highest
            shown = " / ".join(f"**{100 * v:.0f}**" if i == chosen else f"{100 * v:.0f}" for i, v in enumerate(values))
            replaced = "-" if s.get("formal_best") is None else ("yes" if s["formal_best"] != ids[chosen] else "no")
            fp = s.get("formal_best_fp")
            seed = s.get("seed", "-")
            chosen_by.setdefault((g.task, seed), []).append((g.row, ids[chosen]))
            lines.append(
                f"| {g.row} | {g.task.split('/')[-1]} | {seed} | {shown} | "
                f"{int(s.get('fc_env_steps') or 0):,} | {replaced} | {'-' if fp is None else f'{fp:.3f}'} | "
                f"`{ids[chosen]}` |"
            )
    if not lines:
        return []
    score = {"train": "mean training-episode success", "eval": "final evaluation success"}
    kinds = {g.runs[0]["summary"].get("fc_score") for g in groups if g.runs[0]["summary"].get("fc_scores")}
    named = " or ".join(score.get(k, str(k)) for k in sorted(kinds, key=str))
    return [
        "",
        f"**F_c: the candidates scored by task completion** (CoRe: the initial search; Eureka, Text2Reward: every "
        f"search) (score: {named}, %, in the order proposed, the chosen one in bold: the "
        "highest, ties to the first; whether a preference search replaced it by the run's end, the final "
        "program's F_p, and the chosen program's id)",
        "",
        "| method | task | seed | candidates' scores % | F_c env steps | replaced later | final F_p | chosen |",
        "|---|---|---|---|---|---|---|---|",
        *lines,
        *_same_choice(chosen_by),
    ]


def _same_choice(chosen_by: dict) -> list[str]:
    """A line on whether the F_c searches of one task and seed, run by several methods, chose the same program (the
    same proposer and seed propose the same candidates; a sandbox time limit hit on a loaded machine can split
    them)."""
    shared = {key: runs for key, runs in chosen_by.items() if len(runs) > 1}
    if not shared:
        return []
    split = {key: runs for key, runs in shared.items() if len({pid for _, pid in runs}) > 1}
    if not split:
        return ["", f"The same program was chosen by every method for each of the {len(shared)} task-and-seed cells "
                "that several methods searched."]  # fmt: skip
    cells = "; ".join(
        f"{task.split('/')[-1]} s{seed}: " + ", ".join(f"{row} `{pid}`" for row, pid in runs)
        for (task, seed), runs in split.items()
    )
    return ["", f"**Different programs chosen for the same task and seed** ({len(split)} of {len(shared)}): {cells}."]


def wall_split_table(groups) -> list[str]:
    """Markdown lines: per row, the mean seconds a run spent in each part of the loop (``wall_split_s``), its mean
    hours and, over the tasks both ran, its hours over :data:`BASELINE`'s (the sum of the per-task means of each;
    none where a setting splits the baseline into several rows); no lines when no run has a split."""
    rows: dict[str, list] = {}
    for g in groups:
        split = [r for r in g.runs if r["summary"].get("wall_split_s")]
        if split:
            rows.setdefault(g.row, []).append((g.task, split))
    if not rows:
        return []
    seen = {part for cells in rows.values() for _, runs in cells for r in runs for part in r["summary"]["wall_split_s"]}
    parts = [p for p in WALL_PARTS if p in seen] + sorted(seen - set(WALL_PARTS))
    hours = {
        (row, task): float(np.mean([r["summary"]["wall_hours"] for r in rs]))
        for row, c in rows.items()
        for task, rs in c
    }
    baselines: dict[str, list[float]] = {}  # a task's baseline rows (several when a setting splits the baseline)
    for g in groups:
        if g.method == BASELINE and (g.row, g.task) in hours:
            baselines.setdefault(g.task, []).append(hours[(g.row, g.task)])
    base = {task: h[0] for task, h in baselines.items() if len(h) == 1}
    out = [
        "",
        f"**Where the hours went** (`wall_split_s`: mean seconds per run, over all of a row's runs; × {BASELINE}: "
        "the row's hours over its hours on the same tasks; the runs of a sweep share the machine, so read shares "
        "and ratios rather than absolute times)",
        "",
        "| method | n | " + " | ".join(parts) + f" | hours | × {BASELINE} |",
        "|---|---|" + "---|" * (len(parts) + 2),
    ]
    for row, cells in rows.items():
        runs = [r for _, rs in cells for r in rs]
        mean = {p: float(np.mean([r["summary"]["wall_split_s"].get(p, 0.0) for r in runs])) for p in parts}
        shared = [task for task, _ in cells if task in base]
        ratio = (
            f"{sum(hours[(row, t)] for t in shared) / sum(base[t] for t in shared):.2f}"
            if shared and not row.startswith(BASELINE)
            else "-"
        )
        total = float(np.mean([r["summary"]["wall_hours"] for r in runs]))
        out.append(
            f"| {row} | {len(runs)} | " + " | ".join(f"{mean[p]:,.0f}" for p in parts) + f" | {total:.2f} | {ratio} |"
        )
    return out


MACHINE_KEYS = ("cpu", "simd", "amx", "cpus", "torch")
"""The machine record's fields that name a kind of machine (``corerl.machine``); older records lack some."""


def machine_name(machine: dict) -> str:
    """A machine record (``summary.json["provenance"]["machine"]``) in words: CPU, SIMD flags, CPUs, torch."""
    flags = "+".join(machine["simd"]) or "no listed SIMD" if "simd" in machine else "SIMD not recorded"
    amx = ", AMX" if machine.get("amx") else ""
    cpu, cpus, torch = (machine.get(key, "?") for key in ("cpu", "cpus", "torch"))
    return f"{cpu} ({flags}{amx}), {cpus} CPUs, torch {torch}"


def _kinds(records: list[dict]) -> list[dict]:
    """The kinds of machine among one run's records: a record agreeing with a fuller one on every field both have
    (written by a corerl that recorded less) is the same kind."""
    kinds: list[dict] = []
    for record in sorted(records, key=lambda m: -sum(k in m for k in MACHINE_KEYS)):
        if not any(all(kind[k] == record[k] for k in MACHINE_KEYS if k in kind and k in record) for kind in kinds):
            kinds.append(record)
    return kinds


def machines_table(groups) -> list[str]:
    """Markdown lines: the kinds of machine (CPU, SIMD flags, AMX, CPUs, torch) the runs ran on, read from their
    provenance (the start and every resume), with the runs of each row on each, the runs that ran on more than one
    kind and the runs without a record. One kind for every run: a single sentence. Hours and wall splits compare
    only across runs of one kind; a run resumed on another CPU is also another computation (other matmul
    kernels), though not a worse one."""
    where: dict[str, dict[str, int]] = {}  # machine -> row -> runs that ran there
    moved, unrecorded = [], 0
    for g in groups:
        for run in g.runs:
            provenance = run["summary"].get("provenance") or {}
            records = [provenance.get("machine"), *(r.get("machine") for r in provenance.get("resumes") or [])]
            kinds = _kinds([m for m in records if m])
            if not kinds:
                unrecorded += 1
            for name in (machine_name(m) for m in kinds) if kinds else ["(no machine recorded)"]:
                rows = where.setdefault(name, {})
                rows[g.row] = rows.get(g.row, 0) + 1
            if len(kinds) > 1:
                seed = run["summary"].get("seed")
                moved.append(f"{g.task.split('/')[-1]} {g.row} s{seed}")
    if unrecorded == sum(len(g.runs) for g in groups):  # no run has a record (or there is no run)
        return []
    if len(where) == 1:
        return ["", f"**Machine**: every run ran on {next(iter(where))} (its provenance)."]
    out = [
        "",
        "**Machines** (each run's provenance: the kinds of machine it started and resumed on; hours and wall splits "
        "compare only across runs of one kind)",
        "",
        "| machine | runs there |",
        "|---|---|",
    ]
    out += [f"| {name} | " + ", ".join(f"{row} {n}" for row, n in rows.items()) + " |" for name, rows in where.items()]
    out += ["", "Runs on more than one kind of machine: " + (", ".join(sorted(moved)) if moved else "none") + "."]
    return out
