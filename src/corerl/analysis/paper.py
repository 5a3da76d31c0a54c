"""The paper's MetaWorld numbers (Tables 1 and 2: final success %, 500k steps, GPT-4.1 mini and Gemini 2.0 Flash,
the mean of 3 runs), and the report's table that sets a sweep's cells beside them.

The deformable columns are left out: corerl's MuJoCo ports score episodes on scales of their own, not SoftGym's.
"""

from __future__ import annotations

import numpy as np

PAPER_STEPS = 500_000
"""The training steps behind every MetaWorld value below (the paper's appendix, Train Steps)."""

_TASKS = ("soccer", "sweep-into", "drawer-open", "button-press", "dial-turn", "hammer", "peg-insert")
_ROWS = {
    # Table 1 (main results)
    "Env Sparse": (100.0, 60.0, 100.0, 66.7, 100.0, 60.7, 0.0),
    "Env Dense": (100.0, 98.0, 100.0, 100.0, 100.0, 97.3, 100.0),
    "CLIP Score": (1.3, 0.0, 0.0, 20.7, 0.0, 11.3, 0.0),
    "Eureka": (100.0, 86.0, 100.0, 66.7, 76.0, 33.3, 66.7),
    "Text2Reward": (96.7, 96.0, 96.0, 88.0, 78.0, 32.0, 33.3),
    "RL-VLM-F": (80.0, 58.0, 100.0, 0.0, 72.0, 72.7, 14.7),
    "PrefVLM": (1.3, 6.7, 64.0, 54.0, 2.7, 1.3, 0.0),
    "ERL-VLM": (80.7, 24.0, 100.0, 33.3, 2.7, 9.3, 9.3),
    "CoRe": (100.0, 97.3, 100.0, 100.0, 98.0, 98.0, 100.0),
    # Table 2 (ablations): FRM^I refines I times after its first search
    "FRM^0": (100.0, 36.0, 100.0, 17.3, 34.7, 34.4, 50.0),
    "FRM^2": (100.0, 93.3, 100.0, 34.7, 79.3, 37.3, 65.3),
    "FRM^4": (100.0, 93.3, 100.0, 59.3, 89.0, 54.0, 88.0),
    "RRM w/o imp": (100.0, 75.3, 71.3, 3.3, 33.5, 12.7, 0.0),
    "RRM": (100.0, 94.0, 88.7, 8.7, 36.0, 49.3, 36.0),
}
PAPER_SUCCESS: dict[str, dict[str, float]] = {
    row: dict(zip((f"metaworld/{t}" for t in _TASKS), values, strict=True)) for row, values in _ROWS.items()
}
"""Final success % per paper row and task (``metaworld/<task>``)."""

_BY_METHOD = {
    "core": "CoRe",
    "rrm": "RRM",
    "rrm-no-imp": "RRM w/o imp",
    "env-dense": "Env Dense",
    "env-sparse": "Env Sparse",
    "clip-score": "CLIP Score",
    "eureka": "Eureka",
    "text2reward": "Text2Reward",
    "rl-vlm-f": "RL-VLM-F",
    "prefvlm": "PrefVLM",
    "erl-vlm": "ERL-VLM",
}


def paper_row(run: dict) -> str | None:
    """The paper row a run (its ``summary`` and ``config``) reproduces, None where the paper has none
    (``frm-fused``, or ``frm`` with a number of refinements the paper did not run). ``frm`` is FRM^I for the I
    refinements it ran (``summary.json``'s ``formal_searches`` less one; the config's ``frm.searches`` where an older
    summary lacks it; None where neither says)."""
    method = run["summary"]["method"]
    if method == "frm":
        searches = run["summary"].get("formal_searches") or run["config"].get("frm", {}).get("searches")
        row = None if searches is None else f"FRM^{int(searches) - 1}"
        return row if row in PAPER_SUCCESS else None
    return _BY_METHOD.get(method)


def paper_table(groups) -> list[str]:
    """Markdown lines: each MetaWorld cell's final success (mean, n) beside the paper's value for the same row and
    task; the mean over the tasks a row ran, ours and the paper's; and for each row X that is not CoRe, the first
    CoRe row's mean less X's over the tasks both ran, ours and the paper's (the size of the paper's CoRe > X on these
    tasks: 0 where it ties, negative where X is above). No lines without such a cell."""
    tasks = [t for t in dict.fromkeys(g.task for g in groups) if t in PAPER_SUCCESS["CoRe"]]
    cells = {(g.row, g.task): g for g in groups if g.task in tasks}
    rows = list(dict.fromkeys(row for row, _ in cells))
    if not rows:
        return []
    theirs = {key: paper_row(g.runs[0]) for key, g in cells.items()}  # per cell: a row's settings may vary by task
    core = next((row for (row, _task), name in theirs.items() if name == "CoRe"), None)
    steps = sorted({int(r["summary"].get("steps", 0)) for g in cells.values() for r in g.runs})

    def means(row: str, among: list[str]) -> tuple[float, float | None]:
        ours = float(np.mean([cells[(row, t)].scores().mean() for t in among]))
        known = [theirs[(row, t)] for t in among]
        paper = (
            None if None in known else float(np.mean([PAPER_SUCCESS[k][t] for k, t in zip(known, among, strict=True)]))
        )
        return ours, paper

    def text(ours: float, paper: float | None, sign: str = "") -> str:
        return f"{ours:{sign}.1f} / " + ("-" if paper is None else f"{paper:{sign}.1f}")

    out = [
        "",
        f"**Beside the paper** (Tables 1 and 2: final success % at {PAPER_STEPS:,} steps, a real LLM and VLM, the "
        f"mean of 3 runs); here runs of {', '.join(f'{s:,}' for s in steps)} steps: ours mean (n) / the paper's, "
        f"the mean over the tasks the row ran, and {core or 'CoRe'}'s mean less the row's over the tasks both ran "
        "(the last number is the paper's CoRe > X on these tasks: 0 where it ties, negative where X is above)",
        "",
        "| method | paper row | " + " | ".join(t.split("/")[-1] for t in tasks) + " | mean of its tasks | CoRe − X |",
        "|---|---|" + "---|" * (len(tasks) + 2),
    ]
    for row in rows:
        ran = [t for t in tasks if (row, t) in cells]
        line = []
        for task in tasks:
            if (row, task) not in cells:
                line.append("-")
                continue
            scores, known = cells[(row, task)].scores(), theirs[(row, task)]
            line.append(
                f"{scores.mean():.1f} ({len(scores)}) / "
                + ("-" if known is None else f"{PAPER_SUCCESS[known][task]:.1f}")
            )
        both = [t for t in ran if core is not None and (core, t) in cells]
        named = {theirs[(row, t)] for t in ran}
        gap = "-"
        if "CoRe" not in named and both:
            (mine, mine_paper), (x, x_paper) = means(core, both), means(row, both)
            gap = text(mine - x, None if None in (mine_paper, x_paper) else mine_paper - x_paper, "+")
        label = ", ".join(sorted(n or "-" for n in named))
        out.append(f"| {row} | {label} | " + " | ".join(line) + f" | {text(*means(row, ran))} | {gap} |")
    return out
