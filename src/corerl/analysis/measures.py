"""Report sections from what a run folder may hold beside its summary, measured while its checkpoint and label
database existed: ``reward_quality.json`` (``corerl reward-quality``'s records, paper Fig. 6),
``labels-visible.json`` (``corerl agreement --against visible --json``) and ``labels-truth.json`` (``--against
truth``). A group whose runs hold none adds no line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from corerl.analysis.agreement import truth_shares, visible_shares
from corerl.analysis.reward_quality import MEASURES, aggregate, load_measures, merge_measures, rho_texts
from corerl.errors import ConfigError

VISIBLE = "labels-visible.json"
"""The file ``corerl agreement RUN --against visible --json`` is written to, in a run's (archived) folder."""
TRUTH = "labels-truth.json"
"""The file ``corerl agreement RUN --against truth --json`` is written to, in a run's (archived) folder."""


def _agreement_file(run: dict, name: str, shares):
    """``shares`` of the agreement result in the run folder's file ``name``; None without one."""
    path = Path(run["dir"]) / name
    if not path.exists():
        return None
    try:
        return shares(json.loads(path.read_text()))
    except (ValueError, KeyError, TypeError, ZeroDivisionError) as error:
        raise ConfigError(f"{path}: not an agreement result ({type(error).__name__}: {error})") from None


def truth_split(run: dict) -> dict[str, float] | None:
    """:func:`~corerl.analysis.agreement.truth_shares` of the run's ``labels-truth.json``; None without one."""
    return _agreement_file(run, TRUTH, truth_shares)


def _run_records(run: dict) -> list[dict]:
    path = Path(run["dir"]) / MEASURES
    if not path.exists():
        return []
    return [r for r in load_measures(path) if r["run"] == Path(run["dir"]).name]


def reward_quality_table(groups) -> list[str]:
    """Markdown lines: per row, task and reward component, Spearman rho of the learned reward with true progress
    along held-out expert trajectories (mean ± std over the runs whose rho is defined, then each seed's), read from
    the runs' ``reward_quality.json``; ``measured`` counts the row's runs that have one."""
    lines, settings = [], set()
    for g in groups:
        per_run = {id(run): _run_records(run) for run in g.runs}
        records = [r for found in per_run.values() for r in found]
        if not records:
            continue
        try:
            merge_measures([], records)
        except ConfigError as error:
            lines.append(f"| {g.row} | {g.task.split('/')[-1]} | - | {error} | - | - | - |")
            continue
        settings |= {r["episodes"] for r in records}
        measured = f"{sum(bool(found) for found in per_run.values())}/{len(g.runs)}"
        for row in aggregate(records):
            rho, each = rho_texts(row)
            lines.append(
                f"| {g.row} | {g.task.split('/')[-1]} | {row['component']} | {rho} (n={row['n']}) | {measured} "
                f"| {each} | {row['trajectories']} |"
            )
    if not lines:
        return []
    held_out = " or ".join(str(e) for e in sorted(settings))
    return [
        "",
        "**Reward quality** (paper Fig. 6: Spearman ρ of each learned reward with true progress along held-out "
        f"successful expert trajectories of {held_out} expert episodes per task; `corerl reward-quality` records in "
        "the run folders); mean ± std over the runs whose ρ is defined (n), the runs measured of the row's, each "
        "seed's, and the trajectories (the episodes the expert solved)",
        "",
        "| method | task | component | ρ | measured | per seed | trajectories |",
        "|---|---|---|---|---|---|---|",
        *lines,
    ]


def labels_visible_table(groups) -> list[str]:
    """Markdown lines: per row and task, the stored labels against the stand-in without perception noise (what
    the shown frames show), mean over the runs with ``labels-visible.json`` (n)."""
    lines = []
    for g in groups:
        found = [s for s in (_agreement_file(run, VISIBLE, visible_shares) for run in g.runs) if s is not None]
        if not found:
            continue

        def mean(key: str, found=found) -> str:
            values = [s[key] for s in found if not np.isnan(s[key])]
            return f"{np.mean(values):.{2 if key == 'kappa' else 1}f}" if values else "-"

        cells = " | ".join(mean(k) for k in ("alike", "alike_preferred", "as_seen", "kappa"))
        lines.append(f"| {g.row} | {g.task.split('/')[-1]} | {cells} | {len(found)} |")
    if not lines:
        return []
    return [
        "",
        "**Labels against what their frames show** (`corerl agreement --against visible`: the simulated VLM "
        "without perception noise labels the stored pairs again): the pairs whose shown frames look alike, how many "
        "of them the labels prefer a clip anyway (the perception noise's answers), how many of the other pairs were "
        "answered as they look, and Cohen's κ; mean over runs (n)",
        "",
        "| method | task | frames alike % | alike, a clip preferred % | differing, answered as seen % | κ | n |",
        "|---|---|---|---|---|---|---|",
        *lines,
    ]
