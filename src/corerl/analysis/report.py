"""``corerl report``: the paper's tables and learning curves from run folders or a sweep folder.

Runs are grouped by task, method and the settings the method reads: runs whose configs differ in anything but the
seed (and the bookkeeping of :data:`corerl.sweep.grid.BOOKKEEPING`) are never pooled, and the report names what
differs. Every cell names its n.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from corerl.analysis.comparisons import (
    REFERENCE,
    improvement_table,
    label_truth_table,
    late_table,
    p_rows,
    success_tasks,
)
from corerl.analysis.costs import fc_table, machines_table, wall_split_table
from corerl.analysis.figures import save_figure
from corerl.analysis.measures import labels_visible_table, reward_quality_table
from corerl.analysis.paper import paper_table
from corerl.analysis.parts import reward_parts_table
from corerl.analysis.stats import iqm, stratified_bootstrap_ci
from corerl.errors import CheckpointError

_SECTIONS_ALWAYS = ("sac", "scene")


def load_runs(run_dirs: list[Path]) -> list[dict]:
    """Summary, metrics rows and config of every finished run folder given (folders holding runs are searched)."""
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
            config_path = run / "config.json"
            config = _with_defaults(json.loads(config_path.read_text())) if config_path.exists() else {}
            runs.append({"dir": run, "summary": summary, "rows": rows, "config": config})
    return runs


def _with_defaults(config: dict) -> dict:
    """A run's config as a resumed run reads it: settings added since it ran at their defaults (``sac.update``: at
    autograd, what runs before it took; see ``corerl.config.validation.LEGACY_DEFAULTS``)."""
    from corerl.config import from_dict, to_json

    try:
        return json.loads(to_json(from_dict(config)))
    except Exception:  # a config this version cannot read: compared as stored
        return config


def unfinished(run_dirs: list[Path]) -> list[str]:
    """Trials of the sweep folders among ``run_dirs`` that are not done (with their state), for the report's note.
    A trial with no folder is queued in a live sweep, and in an archive (which holds only finished trials) may as
    well be running elsewhere: it is named as having no folder."""
    from corerl.sweep.runner import MANIFEST, trial_state

    notes = []
    for root in map(Path, run_dirs):
        if not (root / MANIFEST).exists():
            continue
        for trial in json.loads((root / MANIFEST).read_text())["trials"]:
            folder = root / trial["name"]
            if not folder.exists():
                notes.append(f"{trial['name']} (no folder)")
                continue
            state, step = trial_state(folder, 0)
            if state != "done":
                notes.append(f"{trial['name']} ({state}{f' at step {step:,}' if step else ''})")
    return notes


def _learning_settings(config: dict, method: str) -> dict:
    """The part of a run's config that can change what it learns: top-level settings but the bookkeeping, and the
    sections the method reads."""
    from corerl.config import METHOD_SECTIONS
    from corerl.sweep.grid import BOOKKEEPING

    sections = set(_SECTIONS_ALWAYS) | set(METHOD_SECTIONS.get(method, ()))
    out = {}
    for key, value in config.items():
        if isinstance(value, dict):
            if key in sections:
                out[key] = value
        elif key not in BOOKKEEPING and key not in ("task", "method"):
            out[key] = value
    return out


def _flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        out.update(_flat(value, f"{prefix}{key}.") if isinstance(value, dict) else {prefix + key: value})
    return out


def check_by(runs: list[dict], text: str) -> tuple[str, ...]:
    """``--by``'s comma-separated dotted settings; ConfigError for one that no run has."""
    from corerl.errors import ConfigError

    by = tuple(k.strip() for k in text.split(",") if k.strip())
    known = set().union(*(_flat(r["config"]) for r in runs))
    for key in by:
        if key not in known:
            raise ConfigError(f"report --by {key}: no run has this setting (dotted names, e.g. sac.update)")
    return by


@dataclass
class Group:
    """Runs of one task and one method with the same learning settings (they differ only in the seed)."""

    task: str
    method: str
    label: str
    runs: list[dict] = field(default_factory=list)

    @property
    def row(self) -> str:
        """The table row: the paper's row name, and the differing settings when a method has several groups."""
        return f"{self.method} ({self.label})" if self.label else self.method

    @property
    def metric(self) -> str:
        return self.runs[0]["summary"].get("metric", "success")

    def scores(self) -> np.ndarray:
        """Final evaluation success in % (MetaWorld) or mean episode return (the deformable tasks), per run."""
        key = "final_eval_return" if self.metric == "return" else "final_eval_success"
        scale = 1.0 if self.metric == "return" else 100.0
        return np.array([scale * float(r["summary"][key]) for r in self.runs])

    def mean(self, key: str) -> float:
        return float(np.mean([float(r["summary"].get(key) or 0) for r in self.runs]))


def group_runs(runs: list[dict], by: tuple[str, ...] = ()) -> tuple[list[Group], list[str]]:
    """Groups of runs that may be pooled, and one note per method whose runs of one task differ in settings.

    A method's rows are labelled by the settings that differ between its runs of the same task (settings that differ
    only from task to task, such as a preset per task family, name no row). ``by``: settings (dotted, e.g.
    ``sac.update`` or ``torch_threads``) that split rows even where they are pooled by default.
    """
    by_cell: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for run in runs:
        by_cell[(run["summary"].get("paper_row") or run["summary"]["method"], run["summary"]["task"])].append(run)

    from corerl.sweep import grid

    def settings(run: dict) -> dict:
        learning = _flat(_learning_settings(run["config"], run["summary"]["method"]))
        kept = {k: v for k, v in learning.items() if k not in grid.SAME_LEARNING}
        return kept | {k: _flat(run["config"]).get(k) for k in by}

    flats = {id(r): settings(r) for r in runs}
    differing: dict[str, dict[str, set]] = defaultdict(dict)
    for (row, _), members in by_cell.items():
        for key in sorted(set().union(*(flats[id(r)] for r in members))):
            values = {json.dumps(flats[id(r)].get(key)) for r in members}
            if len(values) > 1:
                differing[row].setdefault(key, set()).update(values)
    notes = []
    for row, keys in differing.items():
        shown = "; ".join(f"{key} ({', '.join(sorted(values))})" for key, values in keys.items())
        notes.append(f"{row}: runs of one task differ in {shown}; each setting is its own row, never pooled")
    groups: dict[tuple, Group] = {}
    for (row, task), members in by_cell.items():
        for run in members:
            label = ", ".join(f"{k}={json.dumps(flats[id(run)].get(k))}" for k in differing.get(row, {}))
            groups.setdefault((task, row, label), Group(task, row, label)).runs.append(run)
    return list(groups.values()), notes


def _cells(groups: list[Group]) -> tuple[list[str], list[str], dict[tuple[str, str], Group]]:
    tasks = list(dict.fromkeys(g.task for g in groups))
    rows = list(dict.fromkeys(g.row for g in groups))
    return tasks, rows, {(g.row, g.task): g for g in groups}


def _ci_text(values: np.ndarray, strata: list[np.ndarray] | None = None) -> str:
    low, high = stratified_bootstrap_ci(strata if strata is not None else [values])
    return f"{iqm(values):.1f} [{low:.1f}, {high:.1f}]"


def _line(row: str, tasks: list[str], cells: dict, text) -> list[str]:
    """A table line: the row name, then ``text(group)`` per task, ``-`` where the row has no run of the task."""
    return [row] + [text(cells[(row, task)]) if (row, task) in cells else "-" for task in tasks]


def _pooled_strata(row: str, cells: dict, tasks: list[str]) -> list[np.ndarray] | None:
    """The row's final scores per task of ``tasks`` (the strata of an IQM over them), None unless it ran every one."""
    strata = [cells[(row, t)].scores() for t in tasks if (row, t) in cells]
    return strata if len(strata) == len(tasks) else None


def _score_text(g: Group) -> str:
    s = g.scores()
    return f"{s.mean():.1f} ± {s.std():.1f} (n={len(s)}); IQM {_ci_text(s)}"


def _progress_text(g: Group) -> str:
    values = [r["summary"]["eval_curve"][-1].get("progress") for r in g.runs if r["summary"].get("eval_curve")]
    values = np.array([v for v in values if v is not None], dtype=float)
    return f"{values.mean():.2f} ± {values.std():.2f} (n={len(values)})" if len(values) else "-"


def _steps_text(g: Group) -> str:
    steps = [r["summary"].get("steps_to_80pct_success") for r in g.runs]
    reached = [s for s in steps if s is not None]
    return f"{np.mean(reached):,.0f} ({len(reached)}/{len(steps)})" if reached else f"- (0/{len(steps)})"


def glance_table(groups: list[Group]) -> list[str]:
    """Markdown lines: the report in one table, tasks as rows and the report's rows (methods, CoRe's first) as
    columns: final evaluation mean ± std over seeds (n), the IQM over the success-metric tasks with its CI for the
    rows that ran every one, and for each CoRe row ``P(CoRe > X)`` over the success-metric tasks both ran, with its
    CI, what it says of the paper's ordering, and how many tasks it covers where that is not all of them."""
    tasks, rows, cells = _cells(groups)
    success = success_tasks(groups)
    ours = [row for row in rows if any(g.row == row and g.method == REFERENCE for g in groups)]
    rows = ours + [row for row in rows if row not in ours]

    def cell(g: Group) -> str:
        s = g.scores()
        return f"{s.mean():.1f} ± {s.std():.1f} ({len(s)})"

    found = {(mine, row): rest for mine, row, *rest in p_rows(groups)}

    def p_text(reference: str, row: str) -> str:
        if (reference, row) not in found:
            return "-"
        p, low, high, verdict = found[(reference, row)]
        both = sum((reference, t) in cells and (row, t) in cells for t in success)
        covers = "" if both == len(success) else f" ({both} of {len(success)} tasks)"
        return f"{p:.2f} [{low:.2f}, {high:.2f}] {verdict}{covers}"

    caption = (
        "**At a glance**: final evaluation success % (MetaWorld; episode reward on the deformable tasks), mean ± std "
        "over seeds (n)"
    )
    if len(success) > 1:
        caption += "; the IQM over the MetaWorld tasks [95 % stratified-bootstrap CI], for rows that ran every one"
    if ours and success:
        caption += (
            f"; P({REFERENCE} > X) over the MetaWorld tasks both ran [95 % CI] and what it says of the paper's "
            f"{REFERENCE} > X (the tables below say how)"
        )
    out = [caption, "", "| task | " + " | ".join(rows) + " |", "|---|" + "---|" * len(rows)]
    for task in tasks:
        line = [cell(cells[(row, task)]) if (row, task) in cells else "-" for row in rows]
        out.append(f"| {task.split('/')[-1]} | " + " | ".join(line) + " |")
    if len(success) > 1:
        pooled = [_pooled_strata(row, cells, success) for row in rows]
        iqms = ["-" if strata is None else _ci_text(np.concatenate(strata), strata) for strata in pooled]
        out.append("| MetaWorld IQM | " + " | ".join(iqms) + " |")
    if success:
        out += [
            f"| P({reference} > X) | " + " | ".join(p_text(reference, row) for row in rows) + " |" for reference in ours
        ]
    return out + [""]


def tables(groups: list[Group]) -> str:
    """Markdown: Table 1 (mean ± std and IQM with 95 % CI per task), final task progress, steps to 80 %, Table 3
    and Table 4, then one row per run."""
    tasks, rows, cells = _cells(groups)
    short = [t.split("/")[-1] for t in tasks]
    success = success_tasks(groups)
    aggregate = len(success) > 1
    head = "| method | " + " | ".join(short) + (" | MetaWorld IQM [95% CI] |" if aggregate else " |")
    bar = "|---|" + "---|" * (len(tasks) + aggregate)
    out = [
        *glance_table(groups),
        "**Final evaluation: success % (MetaWorld), episode reward (deformable tasks)**; mean ± std over seeds "
        "(n = seeds), then IQM [95 % stratified-bootstrap CI]",
        "",
        head,
        bar,
    ]
    for row in rows:
        line = _line(row, tasks, cells, _score_text)
        if aggregate:
            strata = _pooled_strata(row, cells, success)
            n = sum(len(s) for s in strata or [])
            line.append(
                "- (not every task)" if strata is None else f"{_ci_text(np.concatenate(strata), strata)} (n={n})"
            )
        out.append("| " + " | ".join(line) + " |")
    out += improvement_table(groups)
    out += late_table(groups)
    out += paper_table(groups)
    out += [
        "",
        "**Final evaluation: task progress** (ground truth, 0 to 1: mean over the evaluation's episodes of the "
        "progress at their end, as the task's analyses define it; a measure for the reader, which no method sees); "
        "mean ± std over seeds",
        "",
        "| method | " + " | ".join(short) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    out += ["| " + " | ".join(_line(row, tasks, cells, _progress_text)) + " |" for row in rows]
    out += ["", "**Steps to 80 % success** (mean over the runs that reached it; reached / n)", ""]
    out += ["| method | " + " | ".join(short) + " |", "|---|" + "---|" * len(tasks)]
    for row in rows:
        line = _line(row, tasks, cells, _steps_text)
        out.append("| " + " | ".join(line) + " |")
    out += [
        "",
        "**Feedback and cost** (Tables 3 and 4; mean per run over all of a row's runs)",
        "",
        "| method | n | labels | images | tokens | $ | hours | F_c search env steps | env steps in all |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        members = [r for g in groups if g.row == row for r in g.runs]

        def mean(key: str, default: str | None = None, runs=members) -> float:
            return float(np.mean([float(r["summary"].get(key, r["summary"].get(default or key)) or 0) for r in runs]))

        out.append(
            f"| {row} | {len(members)} | {mean('labels'):.0f} | {mean('images_queried', 'images_sent'):.0f} | "
            f"{mean('tokens'):.0f} | {mean('cost_usd'):.4f} | {mean('wall_hours'):.3f} | "
            f"{mean('fc_env_steps', 'formal_init_steps'):,.0f} | {mean('env_steps_total', 'steps'):,.0f} |"
        )
    out += label_truth_table(groups)
    out += labels_visible_table(groups)
    out += reward_quality_table(groups)
    out += reward_parts_table(groups)
    out += fc_table(groups)
    out += wall_split_table(groups)
    out += machines_table(groups)
    return "\n".join(out + ["", *per_run_table(groups)])


def per_run_table(groups: list[Group]) -> list[str]:
    """Markdown lines: one row per run (task, then the tables' row order, then seed) with its whole evaluation
    curve, its best evaluation, its final task progress, its labels and its hours."""
    out = [
        "**Per run**: every evaluation in order (success % on MetaWorld, episode reward on the deformable tasks), "
        "the best of them, the final task progress (ground truth), labels and hours",
        "",
        "| task | method | seed | evaluations at | per evaluation | best | final progress | labels | hours |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    tasks, rows, cells = _cells(groups)
    for task in tasks:
        for row in rows:
            if (row, task) not in cells:
                continue
            group = cells[(row, task)]
            number = "{:.1f}" if group.metric == "return" else "{:.0f}"
            for run in sorted(group.runs, key=lambda r: r["summary"]["seed"]):
                summary = run["summary"]
                curve = summary.get("eval_curve") or []
                values = [p["return"] if group.metric == "return" else 100 * p["success"] for p in curve]
                shown = "/".join(number.format(v) for v in values) or "-"
                best = number.format(max(values)) if values else "-"
                progress = curve[-1].get("progress") if curve else None
                out.append(
                    f"| {task.split('/')[-1]} | {row} | {summary['seed']} | {_eval_steps([p['step'] for p in curve])} "
                    f"| {shown} | {best} | {'-' if progress is None else f'{progress:.2f}'} "
                    f"| {summary.get('labels') or 0} | {float(summary.get('wall_hours') or 0):.2f} |"
                )
    return out


def _eval_steps(steps: list[int]) -> str:
    """``10,000 to 100,000 every 10,000`` for evenly spaced evaluations, else the steps listed."""
    if not steps:
        return "-"
    gaps = {b - a for a, b in zip(steps, steps[1:], strict=False)}
    if len(steps) > 2 and len(gaps) == 1:
        return f"{steps[0]:,} to {steps[-1]:,} every {gaps.pop():,}"
    return ", ".join(f"{s:,}" for s in steps)


def table(runs: list[dict], by: tuple[str, ...] = ()) -> str:
    """The report's markdown for ``runs``: tables, notes on settings that differ, and the stand-ins used."""
    groups, notes = group_runs(runs, by)
    text = tables(groups)
    if notes:
        text += "\n\n" + "\n".join(f"Note: {n}" for n in notes)
    stand_ins = sorted({x for r in runs for x in r["summary"].get("offline_stand_ins", [])})
    if stand_ins:
        text += f"\n\nOffline stand-ins were used for: {', '.join(stand_ins)} (not a real LLM/VLM)."
    return text


def write_csv(runs: list[dict], path: Path, by: tuple[str, ...] = ()) -> Path:
    """One CSV row per (task, method, settings) group: n, seeds, mean, std, IQM and its CI, steps to 80 %, costs."""
    groups, _ = group_runs(runs, by)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["task", "method", "settings", "metric", "n", "seeds", "mean", "std", "iqm", "iqm_ci_low", "iqm_ci_high"]
            + ["steps_to_80pct_mean", "reached_80pct", "labels", "images", "tokens", "cost_usd", "wall_hours"]
            + ["final_progress_mean", "final_progress_std", "final_return_mean", "final_return_std"]
        )
        for g in groups:
            s = g.scores()
            low, high = stratified_bootstrap_ci([s])
            steps = [r["summary"].get("steps_to_80pct_success") for r in g.runs]
            reached = [x for x in steps if x is not None]
            writer.writerow(
                [g.task, g.method, g.label, g.metric, len(s), " ".join(str(r["summary"]["seed"]) for r in g.runs)]
                + [f"{s.mean():.4f}", f"{s.std():.4f}", f"{iqm(s):.4f}", f"{low:.4f}", f"{high:.4f}"]
                + [f"{np.mean(reached):.0f}" if reached else "", len(reached), f"{g.mean('labels'):.1f}"]
                + [f"{g.mean('images_queried'):.1f}", f"{g.mean('tokens'):.1f}", f"{g.mean('cost_usd'):.6f}"]
                + [f"{g.mean('wall_hours'):.4f}"]
                + _mean_std(
                    [r["summary"]["eval_curve"][-1].get("progress") for r in g.runs if r["summary"].get("eval_curve")]
                )
                + _mean_std([r["summary"].get("final_eval_return") for r in g.runs])
            )
    return path


def _mean_std(values: list) -> list[str]:
    kept = np.array([v for v in values if v is not None], dtype=float)
    return [f"{kept.mean():.4f}", f"{kept.std():.4f}"] if len(kept) else ["", ""]


def plot(runs: list[dict], path: Path, by: tuple[str, ...] = ()) -> Path:
    """Per task: eval success (mean ± std band over seeds per row) and, below it where a row has them, the formal
    and residual episode returns (no panel for a task whose methods have neither, no row when no task has)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups, _ = group_runs(runs, by)
    tasks = list(dict.fromkeys(g.task for g in groups))
    with_parts = {g.task for g in groups if _components(g)}
    rows = 2 if with_parts else 1
    fig, axes = plt.subplots(rows, len(tasks), figsize=(5.5 * len(tasks), 7.5 if rows == 2 else 4.25), squeeze=False)
    for col, task in enumerate(tasks):
        top, bottom = axes[0][col], axes[-1][col] if rows == 2 else None
        if bottom is not None and task not in with_parts:
            fig.delaxes(bottom)
            bottom = None
        for g in (g for g in groups if g.task == task):
            scale, name = (1.0, "reward") if g.metric == "return" else (100.0, "success")
            key = "return" if g.metric == "return" else "success"
            curves = [[(c["step"], scale * c[key]) for c in r["summary"]["eval_curve"]] for r in g.runs]
            steps = sorted({s for c in curves for s, _ in c})
            values = np.array([[dict(c).get(s, np.nan) for s in steps] for c in curves])
            mean, std = np.nanmean(values, 0), np.nanstd(values, 0)
            line = top.plot(steps, mean, marker="o", ms=3, label=f"{g.row} {name} (n={len(g.runs)})")[0]
            if len(g.runs) > 1:
                top.fill_between(steps, mean - std, mean + std, alpha=0.2, color=line.get_color())
            progress = [
                [(c["step"], 100 * c["progress"]) for c in r["summary"]["eval_curve"] if "progress" in c]
                for r in g.runs
            ]
            if any(progress) and g.metric != "return":
                values = np.array([[dict(c).get(s, np.nan) for s in steps] for c in progress])
                top.plot(
                    steps,
                    np.nanmean(values, 0),
                    ls="--",
                    color=line.get_color(),
                    lw=1,
                    label=f"{g.row} true progress at episode end",
                )
            if bottom is not None:
                _component_curves(bottom, g)
        top.set_title(task)
        top.set_ylabel("eval success / progress (%)" if top.lines and groups[0].metric != "return" else "eval")
        if all(g.metric != "return" for g in groups if g.task == task):
            top.set_ylim(-5, 105)
        top.grid(alpha=0.3)
        top.legend(fontsize=8)
        (bottom or top).set_xlabel("env steps")
        if bottom is not None:
            bottom.set_ylabel("episode reward (as collected), first seed")
            bottom.grid(alpha=0.3)
            bottom.legend(fontsize=7)
    stand_ins = sorted({x for r in runs for x in r["summary"].get("offline_stand_ins", [])})
    if stand_ins:
        fig.suptitle(f"offline stand-ins used for: {', '.join(stand_ins)}; bands: ± std over seeds", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def _components(group: Group) -> list[str]:
    """The reward components (formal, residual) whose episode returns the group's first run logged."""
    rows = group.runs[0]["rows"]
    return [k for k in ("formal", "residual") if any(x.get(f"{k}_return") for x in rows)]


def _component_curves(axis, group: Group) -> None:
    """The first run's formal and residual episode returns (and their sum, when the method has both)."""
    run, parts = group.runs[0], _components(group)
    if not parts:
        return
    x = [int(row["step"]) for row in run["rows"]]
    values = {k: np.array([float(row[f"{k}_return"] or 0) for row in run["rows"]]) for k in parts}
    for k in parts:
        axis.plot(x, values[k], label=f"{group.row}: {k}", lw=1)
    if len(parts) == 2:
        axis.plot(x, values["formal"] + values["residual"], label=f"{group.row}: sum", lw=1.5)
