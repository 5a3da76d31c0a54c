"""Aggregate statistics of RL scores as *rliable* computes them: IQM, probability of improvement and performance
profiles, with stratified-bootstrap confidence intervals.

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
    low, high = np.percentile(_iqm_rows(samples), [_tail(confidence), 100 - _tail(confidence)])
    return float(low), float(high)


def _tail(confidence: float) -> float:
    return 100 * (1 - confidence) / 2


def task_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """One task's ``P(x > y)`` over the last axis of each (ties one half): ``x`` ``[..., n]``, ``y`` ``[..., m]``."""
    diff = x[..., :, None] - y[..., None, :]
    return (diff > 0).mean((-2, -1)) + 0.5 * (diff == 0).mean((-2, -1))


def probability_of_improvement(
    x_strata: Sequence[Sequence[float]],
    y_strata: Sequence[Sequence[float]],
    reps: int = BOOTSTRAP_REPS,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``P(X > Y)`` and its percentile interval, as rliable's ``probability_of_improvement``.

    Per task, the probability that a random run of X scores above a random run of Y (the Mann-Whitney U statistic
    over ``n * m``, ties counting one half), averaged over the tasks; ``x_strata[k]`` and ``y_strata[k]`` are the
    two methods' run scores on task ``k`` (tasks where either has no run are left out). The bootstrap resamples,
    within every task, X's runs and Y's runs independently.
    """
    pairs = [(np.asarray(x, float), np.asarray(y, float)) for x, y in zip(x_strata, y_strata, strict=True)]
    pairs = [(x, y) for x, y in pairs if len(x) and len(y)]
    if not pairs:
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    point = float(np.mean([task_improvement(x, y) for x, y in pairs]))
    samples = np.zeros(reps)
    for x, y in pairs:
        samples += task_improvement(
            x[rng.integers(0, len(x), (reps, len(x)))], y[rng.integers(0, len(y), (reps, len(y)))]
        )
    low, high = np.percentile(samples / len(pairs), [_tail(confidence), 100 - _tail(confidence)])
    return point, float(low), float(high)


def performance_profile(
    strata: Sequence[Sequence[float]],
    taus: Sequence[float],
    reps: int = BOOTSTRAP_REPS,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fraction of runs whose score exceeds each ``tau`` (rliable's run-score distribution), with intervals.

    Each task weighs the same (with equally many runs per task, the fraction of all runs). The interval at each
    ``tau`` is the percentile interval of a stratified bootstrap over each task's runs. Returns three ``[len(taus)]``
    arrays: the fractions, the lower and the upper bounds.
    """
    groups = [np.asarray(s, float) for s in strata if len(s)]
    tau = np.asarray(taus, float)
    if not groups:
        nan = np.full(len(tau), np.nan)
        return nan, nan, nan
    rng = np.random.default_rng(seed)
    point = np.mean([(g[:, None] > tau).mean(0) for g in groups], axis=0)
    samples = np.zeros((reps, len(tau)))
    for g in groups:
        drawn = g[rng.integers(0, len(g), (reps, len(g)))]
        samples += (drawn[:, :, None] > tau).mean(1)
    samples /= len(groups)
    low, high = np.percentile(samples, [_tail(confidence), 100 - _tail(confidence)], axis=0)
    return point, low, high
