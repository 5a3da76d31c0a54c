"""Label quality against ground truth: the paper's Fig. 5 (correct / incorrect / no preference, weight rho)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.stats import spearmanr

from corerl.feedback.teachers import true_label
from corerl.types import NO_PREFERENCE, Preference, SegmentPair, frame_positions


def label_stats(pairs: Sequence[SegmentPair], labels: Sequence[Preference | None]) -> dict:
    """Shares of correct, incorrect and no-preference answers, failures, and the score-progress Spearman rho.

    A decision on a pair whose true progress is tied counts as incorrect. rho pools every scored frame
    (the frames shown to the teacher) against its true progress.
    """
    counts = {"correct": 0, "incorrect": 0, "no_preference": 0, "failed": 0}
    scores, progress = [], []
    for pair, label in zip(pairs, labels, strict=True):
        if label is None:
            counts["failed"] += 1
            continue
        if label.y == NO_PREFERENCE:
            counts["no_preference"] += 1
        elif label.y == true_label(pair):
            counts["correct"] += 1
        else:
            counts["incorrect"] += 1
        if label.scores is not None:
            for segment, s in zip((pair.first, pair.second), label.scores, strict=True):
                scores.extend(s)
                progress.extend(segment.progress[frame_positions(len(segment), len(s))])
    answered = max(1, len(pairs) - counts["failed"])
    out = {f"{k}_pct": 100.0 * v / answered for k, v in counts.items() if k != "failed"}
    out["pairs"] = len(pairs)
    out["failed"] = counts["failed"]
    defined = len(scores) > 2 and np.ptp(scores) > 0 and np.ptp(progress) > 0  # a constant side has no rank order
    out["score_spearman"] = float(spearmanr(scores, progress).statistic) if defined else float("nan")
    return out


def stored_label_stats(store) -> dict | None:
    """:func:`label_stats` of a run's stored labels whose segments carry their recorded progress (the trainer records
    it through the truth channel), or None when none do; ``pairs`` counts those compared."""
    items = [(p, pref) for p, pref in store.items(truth=True) if p.first.progress is not None]
    items = [(p, pref) for p, pref in items if p.second.progress is not None]
    if not items:
        return None
    stats = label_stats([p for p, _ in items], [pref for _, pref in items])
    # rho is NaN without scores (e.g. the scripted teacher): None, as JSON has no NaN
    return {k: (None if v != v else round(v, 4)) if isinstance(v, float) else v for k, v in stats.items()}
