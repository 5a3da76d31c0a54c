"""What the report says beyond the IQM (rliable's other two views): the probability that one method's run beats
another's, and the performance profile (the fraction of runs above each success level)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from corerl.analysis.figures import save_figure
from corerl.analysis.stats import performance_profile, probability_of_improvement, task_improvement

REFERENCE = "CoRe"
"""The method (its paper row) every other row is compared with in ``P(X > Y)``."""
SUCCESS_LEVELS = np.linspace(0.0, 100.0, 101)
"""The success levels (%) of the performance profile."""
LATE_EVALUATIONS = 3
"""How many of a run's last evaluations :func:`late_table` averages (80k, 90k and 100k in a 100k sweep)."""
MIN_RUNS = 3
"""The fewest runs (seeds) each of two rows needs on every task they share before the report says what ``P(R > X)``
says of the paper's ordering: a minimum, not a guarantee. With one run each the bootstrap interval is always the point
[p, p], which excludes 0.5 whenever the two runs differ; three runs each that all separate still give [1, 1]."""


def _success_strata(groups, row: str, tasks: list[str]) -> list[np.ndarray]:
    cells = {(g.row, g.task): g for g in groups}
    return [cells[(row, t)].scores() if (row, t) in cells else np.array([]) for t in tasks]


def success_tasks(groups) -> list[str]:
    """The tasks of the groups whose runs are scored by success (MetaWorld), in the groups' order."""
    return list(dict.fromkeys(g.task for g in groups if g.metric == "success"))


def improvement_table(groups, reference: str = REFERENCE) -> list[str]:
    """Markdown lines: ``P(R > X)`` with its 95 % CI for each row ``R`` of method ``reference`` (one per setting
    that splits it) and every row ``X`` of another method, over the success-metric tasks both ran; no lines when
    ``reference`` has no such run or no other row shares a task with it."""
    tasks = success_tasks(groups)
    out: list[str] = []
    found = p_rows(groups, reference)
    for mine in dict.fromkeys(r for r, *_ in found):
        lines = []
        for _, row, p, low, high, verdict in (f for f in found if f[0] == mine):
            per_task = [
                f"{t.split('/')[-1]} {float(task_improvement(np.asarray(a, float), np.asarray(b, float))):.2f}"
                for t, a, b in zip(
                    tasks, _success_strata(groups, mine, tasks), _success_strata(groups, row, tasks), strict=True
                )
                if len(a) and len(b)
            ]
            lines.append(f"| {row} | {p:.2f} [{low:.2f}, {high:.2f}] | {verdict} | {', '.join(per_task)} |")
        out += [
            "",
            f"**Probability of improvement** P({mine} > X): per task, the chance that a random {mine} run's "
            "final success exceeds a random run of X (ties count one half), averaged over the tasks both ran; 95 % "
            "stratified-bootstrap CI (rliable's `probability_of_improvement`). The paper reports CoRe above each X: "
            "*holds* when the CI lies above 0.5, *reversed* when below, *tied* when every bootstrap sample "
            "is exactly 0.5 (e.g. every pair of runs equal), *not resolved* when the CI holds 0.5, *too few runs* when "
            f"either has fewer than {MIN_RUNS} on a task both ran (whatever the CI); then each task's P",
            "",
            f"| X | P({mine} > X) [95% CI] | {mine} > X | per task |",
            "|---|---|---|---|",
            *lines,
        ]
    return out


def fewest_runs(groups, reference: str, row: str, tasks: list[str] | None = None) -> int:
    """The smallest number of runs either row has on a task (of the success-metric tasks, or ``tasks``) both ran;
    0 when they share none."""
    tasks = success_tasks(groups) if tasks is None else tasks
    return _fewest(_success_strata(groups, reference, tasks), _success_strata(groups, row, tasks))


def _fewest(a: list[np.ndarray], b: list[np.ndarray]) -> int:
    return min((min(len(x), len(y)) for x, y in zip(a, b, strict=True) if len(x) and len(y)), default=0)


def ordering(low: float, high: float, runs: int | None = None) -> str:
    """What a CI of ``P(R > X)`` says of the claim R > X: ``too few runs`` when ``runs`` (the fewest either row has
    on a task both ran, :func:`fewest_runs`) is below :data:`MIN_RUNS`, else ``holds`` (above 0.5), ``reversed``
    (below), ``tied`` (exactly 0.5 in every bootstrap sample, as when every pair of runs is equal, e.g. all at 0 %)
    or ``not resolved`` (it holds 0.5)."""
    if runs is not None and runs < MIN_RUNS:
        return "too few runs"
    if low == high == 0.5:
        return "tied"
    if low > 0.5:
        return "holds"
    if high < 0.5:
        return "reversed"
    return "not resolved"


def late_score(run: dict, metric: str) -> float | None:
    """The mean of a run's last :data:`LATE_EVALUATIONS` evaluations (success % or episode reward), None when it has
    fewer."""
    curve = run["summary"].get("eval_curve") or []
    if len(curve) < LATE_EVALUATIONS:
        return None
    return float(
        np.mean([p["return"] if metric == "return" else 100 * p["success"] for p in curve[-LATE_EVALUATIONS:]])
    )


def _late_cells(groups) -> dict[tuple[str, str], np.ndarray]:
    """Per (row, task): the :func:`late_score` of each run that has one (cells without any left out)."""
    late = {
        (g.row, g.task): np.array([v for r in g.runs if (v := late_score(r, g.metric)) is not None]) for g in groups
    }
    return {key: values for key, values in late.items() if len(values)}


def p_rows(groups, reference: str = REFERENCE, late: bool = False) -> list[tuple[str, str, float, float, float, str]]:
    """``(R, X, P(R > X), low, high, verdict)`` for each row R of method ``reference`` and each other row X that
    shares a success-metric task with it, by the final evaluation or (``late``) by :func:`late_score`."""
    tasks = success_tasks(groups)
    cells = _late_cells(groups) if late else {(g.row, g.task): g.scores() for g in groups}
    rows = list(dict.fromkeys(row for row, task in cells if task in tasks))
    ours = [r for r in rows if any(g.row == r and g.method == reference for g in groups)]
    out = []
    for mine in ours:
        for row in (r for r in rows if r not in ours):
            a = [cells.get((mine, t), np.array([])) for t in tasks]
            b = [cells.get((row, t), np.array([])) for t in tasks]
            if fewest := _fewest(a, b):
                p, low, high = probability_of_improvement(a, b)
                out.append((mine, row, p, low, high, ordering(low, high, fewest)))
    return out


def late_table(groups, reference: str = REFERENCE) -> list[str]:
    """Markdown lines: per row and task, the mean ± std over seeds of each run's last :data:`LATE_EVALUATIONS`
    evaluations (one 10-episode evaluation is a noisy final), and for each row of ``reference``, ``P(R > X)`` by
    that score over the success-metric tasks both ran, with its CI and verdict; no lines when no run has as many
    evaluations."""
    late = _late_cells(groups)
    if not late:
        return []
    tasks = list(dict.fromkeys(task for _, task in late))
    rows = list(dict.fromkeys(row for row, _ in late))
    out = [
        "",
        f"**The last {LATE_EVALUATIONS} evaluations** (each run's mean over its last {LATE_EVALUATIONS}, less noisy "
        f"than its final one): mean ± std over seeds (n), then P({reference} > X) by it over the MetaWorld tasks both "
        "ran [95 % CI] and its verdict as above",
        "",
        "| method | " + " | ".join(t.split("/")[-1] for t in tasks) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    for row in rows:
        cells = [late.get((row, t)) for t in tasks]
        out.append(
            f"| {row} | "
            + " | ".join("-" if v is None else f"{v.mean():.1f} ± {v.std():.1f} ({len(v)})" for v in cells)
            + " |"
        )
    found = p_rows(groups, reference, late=True)
    for mine in dict.fromkeys(r for r, *_ in found):
        lines = [f"{x} {p:.2f} [{low:.2f}, {high:.2f}] {verdict}" for r, x, p, low, high, verdict in found if r == mine]
        out += ["", f"P({mine} > X) by the last {LATE_EVALUATIONS}: " + "; ".join(lines)]
    return out


def improvement_plot(groups, path: Path, reference: str = REFERENCE) -> Path | None:
    """``P(R > X)`` with its 95 % CI for each row R of ``reference`` and each other row X (rliable's plot of the
    probability of improvement), by the final evaluation and by the last :data:`LATE_EVALUATIONS`; None (no file)
    when there is no such pair."""
    final, late = p_rows(groups, reference), {(r, x): rest for r, x, *rest in p_rows(groups, reference, late=True)}
    if not final:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axis = plt.subplots(figsize=(7.0, 1.2 + 0.45 * len(final)))
    for y, (mine, row, p, low, high, verdict) in enumerate(final):
        axis.errorbar(p, y + 0.12, xerr=[[p - low], [high - p]], fmt="o", color="C0", capsize=3)
        if (mine, row) in late:
            q, q_low, q_high, _ = late[(mine, row)]
            axis.errorbar(q, y - 0.12, xerr=[[q - q_low], [q_high - q]], fmt="s", mfc="none", color="C1", capsize=3)
        axis.annotate(verdict, (1.02, y), xycoords=("axes fraction", "data"), va="center", fontsize=7)
    axis.errorbar([], [], fmt="o", color="C0", label="final evaluation")
    axis.errorbar([], [], fmt="s", mfc="none", color="C1", label=f"last {LATE_EVALUATIONS} evaluations")
    axis.axvline(0.5, color="grey", linestyle="--", linewidth=1)
    axis.set_yticks(range(len(final)), [f"P({mine} > {row})" for mine, row, *_ in final], fontsize=8)
    axis.set_xlim(-0.02, 1.02)
    axis.set_ylim(-0.6, len(final) - 0.4)
    axis.invert_yaxis()
    axis.set_xlabel("probability of improvement [95 % CI]; verdict (right) by the final evaluation", fontsize=8)
    axis.grid(alpha=0.3, axis="x")
    axis.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False)
    fig.tight_layout()
    fig.subplots_adjust(right=0.84)
    return save_figure(fig, path)


def profile_plot(groups, path: Path) -> Path | None:
    """Performance profiles of the rows over the success-metric tasks (each task weighs the same), with 95 %
    stratified-bootstrap bands; None (no file) when no run has a success metric."""
    tasks = success_tasks(groups)
    rows = list(dict.fromkeys(g.row for g in groups if g.task in tasks))
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axis = plt.subplots(figsize=(6.5, 4.25))
    for row in rows:
        strata = _success_strata(groups, row, tasks)
        point, low, high = performance_profile(strata, SUCCESS_LEVELS)
        n, k = sum(len(s) for s in strata), sum(1 for s in strata if len(s))
        line = axis.step(SUCCESS_LEVELS, point, where="post", label=f"{row} ({n} runs, {k} tasks)")[0]
        axis.fill_between(SUCCESS_LEVELS, low, high, step="post", alpha=0.15, color=line.get_color())
    axis.set_xlabel("final evaluation success τ (%)")
    axis.set_ylabel("fraction of runs with success > τ")
    axis.set_ylim(-0.02, 1.02)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    axis.set_title(f"performance profile: {', '.join(t.split('/')[-1] for t in tasks)}", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def label_truth_table(groups) -> list[str]:
    """Markdown lines: the shares of a row's stored labels that agree with ground truth, disagree, or say no
    preference (paper Fig. 5), and the importance scores' Spearman rho with progress, per task, as mean over the
    runs whose ``summary.json`` has ``labels_against_truth`` (corerl 0.2 on); no lines when none has. The incorrect
    share is split into the worse segment preferred and a preference where true progress ties, from the runs'
    ``labels-truth.json`` (``corerl agreement --against truth``) where they have one."""
    from corerl.analysis.measures import truth_split

    cells: dict[tuple[str, str], tuple[list[dict], list[dict]]] = {}
    for g in groups:
        found = [r["summary"]["labels_against_truth"] for r in g.runs if r["summary"].get("labels_against_truth")]
        if found:
            cells[(g.row, g.task)] = found, [s for s in map(truth_split, g.runs) if s is not None]
    if not cells:
        return []
    out = [
        "",
        "**Labels against ground truth** (paper Fig. 5: correct / incorrect / no preference %, against mean true "
        "progress over each segment; the scores' Spearman ρ with progress); mean over runs (n); the incorrect split "
        "into the worse segment preferred and a preference where true progress ties, from `corerl agreement "
        "--against truth` (its runs' count where fewer)",
        "",
        "| method | task | correct % | incorrect % | the worse segment % | a preference on a tie % | no preference % "
        "| ρ | labels a run | n |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (row, task), (found, split) in cells.items():

        def mean(key: str, found=found) -> float:
            values = [float(s[key]) for s in found if s.get(key) is not None and s[key] == s[key]]
            return float(np.mean(values)) if values else float("nan")

        def part(key: str, split=split, found=found) -> str:
            if not split:
                return "-"
            return f"{np.mean([s[key] for s in split]):.1f}" + ("" if len(split) == len(found) else f" ({len(split)})")

        rho = mean("score_spearman")
        out.append(
            f"| {row} | {task.split('/')[-1]} | {mean('correct_pct'):.1f} | {mean('incorrect_pct'):.1f} "
            f"| {part('wrong_order')} | {part('tie_decided')} | {mean('no_preference_pct'):.1f} "
            f"| {'-' if np.isnan(rho) else f'{rho:.2f}'} | {mean('pairs'):.0f} | {len(found)} |"
        )
    return out
