"""Aggregate statistics of RL scores as *rliable* computes them: IQM and stratified-bootstrap confidence intervals.

Agarwal et al., "Deep RL at the Edge of the Statistical Precipice" (NeurIPS 2021). The interquartile mean (IQM)
is the mean of the middle 50 % of all runs' scores (``scipy.stats.trim_mean(x, 0.25)``: with fewer than 4 runs
nothing is trimmed and it is the mean). Its 95 % interval is the percentile interval of a stratified bootstrap:
each replicate resamples, within every task, that task's runs with replacement. Implemented here with numpy and
scipy rather than by importing rliable, which pulls pandas, statsmodels, arch and seaborn into the install.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.stats import trim_mean

BOOTSTRAP_REPS = 2_000
"""Bootstrap replicates per interval."""


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean of all the scores given (a flat list, or runs x tasks)."""
    return float(trim_mean(np.asarray(scores, dtype=np.float64).ravel(), 0.25))


def _iqm_rows(samples: np.ndarray) -> np.ndarray:
    """IQM of each row (as ``trim_mean(row, 0.25)``: ``int(0.25 * n)`` cut from each end)."""
    n = samples.shape[1]
    cut = int(0.25 * n)
    return np.sort(samples, axis=1)[:, cut : n - cut].mean(axis=1)


def stratified_bootstrap_ci(
    strata: Sequence[Sequence[float]],
    reps: int = BOOTSTRAP_REPS,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile interval of the IQM of the pooled scores, resampling each stratum (task) on its own.

    ``strata`` is one list of run scores per task (lengths may differ). One stratum: an ordinary bootstrap over
    runs. A stratum of one run contributes that run in every replicate, so one seed gives a zero-width interval.
    """
    rng = np.random.default_rng(seed)
    groups = [np.asarray(s, dtype=np.float64) for s in strata if len(s)]
    if not groups:
        return float("nan"), float("nan")
    samples = np.concatenate([g[rng.integers(0, len(g), (reps, len(g)))] for g in groups], axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(_iqm_rows(samples), [tail, 100 - tail])
    return float(low), float(high)
