"""Agreement of two label sources on the same segment pairs: Cohen's kappa and the confusion table.

Source A is the labels stored in a folder's ``preferences.sqlite``; source B is an offline teacher (``simulated``,
``scripted``) labelling the same stored pairs, ``visible`` (the simulated VLM without its perception noise: what the
shown frames show), ``truth`` (the ground-truth order by mean progress, for an analysis: the paper's Fig. 5), or the
labels of another folder's store matched by query id.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from corerl.errors import ConfigError
from corerl.types import NO_PREFERENCE, PREFER_FIRST, PREFER_SECOND, Preference, SegmentPair

CLASSES = (PREFER_FIRST, NO_PREFERENCE, PREFER_SECOND)
"""The label values in table order."""
CLASS_NAMES = ["first", "no preference", "second"]
"""Their names, as the rows and columns of the confusion table."""
TEACHER_SEED_OFFSET = 17
"""The offline teacher of ``--against`` labels with the run's seed plus this (a seed the run's own teacher lacks)."""
STORE = "preferences.sqlite"


def confusion(a: Sequence[float], b: Sequence[float], classes: Sequence[float] = CLASSES) -> np.ndarray:
    """Counts of label pairs: row ``i``, column ``j`` = items labelled ``classes[i]`` by A and ``classes[j]`` by B."""
    if len(a) != len(b):
        raise ValueError(f"the two label lists differ in length ({len(a)} and {len(b)})")
    index = {float(c): i for i, c in enumerate(classes)}
    table = np.zeros((len(classes), len(classes)), dtype=np.int64)
    for x, y in zip(a, b, strict=True):
        if float(x) not in index or float(y) not in index:
            raise ValueError(f"label {x if float(x) not in index else y!r} is not one of {tuple(classes)}")
        table[index[float(x)], index[float(y)]] += 1
    return table


def cohen_kappa(a: Sequence[float], b: Sequence[float], classes: Sequence[float] = CLASSES) -> float:
    """Cohen's kappa ``(p_o - p_e) / (1 - p_e)`` of two raters' labels of the same items.

    ``p_o`` is the share of identical labels, ``p_e`` the share expected by chance from each rater's label
    frequencies. When both raters give one and the same class to every item (``p_e = 1``) kappa is 1; it is nan
    for no items.
    """
    table = confusion(a, b, classes)
    n = table.sum()
    if n == 0:
        return float("nan")
    p_o = np.trace(table) / n
    p_e = float(table.sum(axis=1) @ table.sum(axis=0)) / n**2
    if np.isclose(p_e, 1.0):
        return 1.0 if np.isclose(p_o, 1.0) else float("nan")
    return float((p_o - p_e) / (1.0 - p_e))


def _read(folder: Path, what: str) -> list[tuple[SegmentPair, Preference]]:
    from corerl.preferences import PreferenceStore

    if not (folder / STORE).is_file():
        raise ConfigError(f"{what} {folder} holds no {STORE}")
    store = PreferenceStore(folder / STORE)
    try:
        return store.items(truth=True)  # the scripted teacher reads the env reward recorded with each pair
    finally:
        store.close()


TRUTH_SOURCE = "ground truth (mean progress)"


def _true_preference(pair: SegmentPair) -> Preference | None:
    """The ground-truth label of a stored pair (:func:`~corerl.feedback.teachers.true_label`), None without the
    progress recorded with both segments."""
    from corerl.feedback.teachers import true_label

    if pair.first.progress is None or pair.second.progress is None:
        return None
    return Preference(true_label(pair), None, None, TRUTH_SOURCE)


def _sources(items: list[tuple[SegmentPair, Preference]]) -> list[str]:
    return sorted({pref.source for _, pref in items})


def _teacher_labels(
    run_dir: Path, against: str, task: str | None, pairs: list[SegmentPair]
) -> tuple[str, list[Preference | None]]:
    """The offline teacher ``against``, built from the run's teacher config, labelling ``pairs`` (at image level,
    one frame per image, for an ``rl-vlm-f`` run, as its own labeler); ``visible`` is the simulated VLM with its
    perception noise at zero (its threshold, confusions and frames as configured)."""
    from corerl.config import TeacherConfig
    from corerl.feedback.baseline_teachers import image_teacher
    from corerl.feedback.teachers import make_teacher

    build = make_teacher
    if (run_dir / "config.json").exists():
        from corerl.trainer import load_run_config

        config = load_run_config(run_dir)
        teacher_config, seed, task = config.teacher, config.seed, task or config.task
        build = image_teacher if config.method == "rl-vlm-f" else make_teacher
    else:
        teacher_config, seed = TeacherConfig(), 0
    visible = against == "visible"
    if visible:
        teacher_config, against = dataclasses.replace(teacher_config, noise_scale=0.0), "simulated"
    if against == "simulated":
        from corerl.tasks import task_names

        if task is None:
            raise ConfigError(
                f"{run_dir} has no config.json, so its task is unknown: give --task for --against simulated"
            )
        if task not in task_names():
            raise ConfigError(f"unknown task {task!r}; valid tasks: {', '.join(task_names())}")
    teacher = build(dataclasses.replace(teacher_config, teacher=against), seed + TEACHER_SEED_OFFSET, task_name=task)
    name = f"{teacher.name} without noise" if visible else teacher.name
    return name, teacher.label(pairs)


def agreement(run_dir: Path | str, against: str, source: str | None = None, task: str | None = None) -> dict[str, Any]:
    """Compare the labels stored in ``run_dir`` (source A) with ``against`` (source B) on the same pairs.

    Args:
        run_dir: A run or analysis folder holding ``preferences.sqlite``.
        against: ``simulated`` or ``scripted`` (that offline teacher, built from the run's teacher config or the
            defaults, with the run's seed + 17, labels the stored pairs), ``visible`` (the simulated VLM without
            perception noise: a preference only where the shown frames differ visibly), ``truth`` (the segment with
            the higher mean true progress recorded with it, no preference on a tie; pairs recorded without progress
            are left out), or another folder holding ``preferences.sqlite`` (its labels matched by query id).
        source: Only the stored labels of this source (needed when the store holds several).
        task: Task of the simulated teacher (default: the run's; required for a folder without ``config.json``).

    Returns:
        ``pairs``, ``source_a``, ``source_b``, ``kappa``, ``agreement_pct`` (share of identical labels, in %),
        ``confusion`` (rows A, columns B, in the order of ``classes``), ``classes`` and ``left_out`` (pairs that B
        did not label, and pairs only in A or only in B).
    """
    run_dir = Path(run_dir)
    items = _read(run_dir, "RUN_DIR")
    sources = _sources(items)
    if source is not None:
        items = [(pair, pref) for pair, pref in items if pref.source == source]
        if not items:
            found = ", ".join(sources) if sources else "none"
            raise ConfigError(f"{run_dir / STORE} holds no labels of source {source!r} (its sources: {found})")
    elif not items:
        raise ConfigError(f"{run_dir / STORE} holds no labels")
    elif len(sources) > 1:
        raise ConfigError(
            f"{run_dir / STORE} holds labels of several sources; pick one with --source: {', '.join(sources)}"
        )
    source_a = source or sources[0]
    left_out = {"unlabelled_by_b": 0, "only_in_a": 0, "only_in_b": 0}
    if against in ("truth", "simulated", "scripted", "visible"):
        if against == "truth":
            source_b, labels = TRUTH_SOURCE, [_true_preference(pair) for pair, _ in items]
        else:
            source_b, labels = _teacher_labels(run_dir, against, task, [pair for pair, _ in items])
        left_out["unlabelled_by_b"] = sum(label is None for label in labels)
    elif (Path(against) / STORE).is_file():
        other = {pair.query_id: pref for pair, pref in _read(Path(against), "--against")}
        ids = {pair.query_id for pair, _ in items}
        left_out["only_in_a"] = len(ids - other.keys())
        left_out["only_in_b"] = len(other.keys() - ids)
        labels = [other.get(pair.query_id) for pair, _ in items]
        source_b = "+".join(sorted({pref.source for pref in labels if pref is not None})) or "none"
    else:
        raise ConfigError(
            f"--against must be simulated, scripted, visible, truth or a folder holding {STORE}; {against!r} is none"
        )
    kept = [(pref.y, label.y) for (_, pref), label in zip(items, labels, strict=True) if label is not None]
    if not kept:
        raise ConfigError(f"{run_dir} and {against}: no pair labelled by both")
    a, b = [x for x, _ in kept], [y for _, y in kept]
    return {
        "pairs": len(kept),
        "source_a": source_a,
        "source_b": source_b,
        "against": str(against),
        "kappa": cohen_kappa(a, b),
        "agreement_pct": 100.0 * float(np.mean(np.equal(a, b))),
        "confusion": confusion(a, b).tolist(),
        "classes": list(CLASS_NAMES),
        "left_out": left_out,
    }


def format_agreement(result: dict[str, Any]) -> str:
    """The header line and the confusion table (rows: source A, columns: source B) of :func:`agreement`'s dict."""
    lines = [
        f"agreement: {result['pairs']} pairs, {result['source_a']} vs {result['source_b']}: "
        f"Cohen's kappa {result['kappa']:.3f}, identical {result['agreement_pct']:.1f} %"
    ]
    names = result["classes"]
    corner = "A \\ B"
    width = max(len(corner), *map(len, names))
    lines.append(corner.ljust(width) + "".join(f"  {name}" for name in names))
    for name, row in zip(names, result["confusion"], strict=True):
        lines.append(
            name.ljust(width) + "".join(f"  {count:>{len(col)}}" for count, col in zip(row, names, strict=True))
        )
    if result["against"] == "visible":
        shares = visible_shares(result)
        share = "" if np.isnan(shares["alike_preferred"]) else f" ({shares['alike_preferred']:.1f} %)"
        lines.append(
            f"pairs whose shown frames look alike (B: no preference): {shares['alike_pairs']}, given a preference by "
            f"A: {shares['alike_preferred_pairs']}{share}"
        )
    if result["against"] == "truth":
        shares = truth_shares(result)
        lines.append(
            f"correct {shares['correct']:.1f} %, incorrect {shares['wrong_order'] + shares['tie_decided']:.1f} % "
            f"(the worse segment {shares['wrong_order']:.1f} %, a preference where progress ties "
            f"{shares['tie_decided']:.1f} %), no preference {shares['no_preference']:.1f} %; "
            f"pairs whose progress ties: {shares['tied']:.1f} %"
        )
    dropped = {k: v for k, v in result["left_out"].items() if v}
    if dropped:
        lines.append("left out: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in dropped.items()))
    return "\n".join(lines)


def truth_shares(result: dict[str, Any]) -> dict[str, float]:
    """From :func:`agreement`'s result against ``truth``, % of the pairs: ``correct`` (the truly better segment
    preferred), ``wrong_order`` (the truly worse one), ``tie_decided`` (a preference where true progress ties),
    ``no_preference``, and ``tied`` (the pairs whose true progress ties, whatever the label). ``wrong_order`` +
    ``tie_decided`` is Fig. 5's incorrect share."""
    t = result["confusion"]  # rows: stored labels, columns: ground truth; order first, no preference, second
    n = result["pairs"]
    return {
        "correct": 100.0 * (t[0][0] + t[2][2]) / n,
        "wrong_order": 100.0 * (t[0][2] + t[2][0]) / n,
        "tie_decided": 100.0 * (t[0][1] + t[2][1]) / n,
        "no_preference": 100.0 * sum(t[1]) / n,
        "tied": 100.0 * sum(row[1] for row in t) / n,
    }


def visible_shares(result: dict[str, Any]) -> dict[str, Any]:
    """From :func:`agreement`'s result against ``visible``: ``alike`` (% of the pairs whose shown frames look alike,
    ``alike_pairs`` of them), ``alike_preferred`` (% of those the stored label prefers a clip anyway,
    ``alike_preferred_pairs``), ``as_seen`` (% of the other pairs answered as they look; NaN where none) and
    ``kappa``."""
    table = result["confusion"]  # rows: stored labels, columns: the frames; order first, no preference, second
    alike = sum(row[1] for row in table)
    preferred = table[0][1] + table[2][1]
    differ = result["pairs"] - alike
    return {
        "alike": 100.0 * alike / result["pairs"],
        "alike_pairs": alike,
        "alike_preferred": 100.0 * preferred / alike if alike else float("nan"),
        "alike_preferred_pairs": preferred,
        "as_seen": 100.0 * (table[0][0] + table[2][2]) / differ if differ else float("nan"),
        "kappa": float(result["kappa"]),
    }
