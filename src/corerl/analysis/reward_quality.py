"""Reward quality against ground truth: Spearman rho of a learned reward with progress along expert trajectories
(the paper's Fig. 6 number)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.stats import spearmanr

from corerl.rl.buffer import ReplayBuffer


def expert_trajectories(buffer: ReplayBuffer, settle_steps: int = 10) -> list[np.ndarray]:
    """Index arrays of the successful episodes in ``buffer``, cut ``settle_steps`` after the first solved step.

    Episodes the scripted expert failed are left out: along them progress is not a ground truth to rank against.
    """
    out = []
    episodes = buffer.episode[: buffer.size]
    for episode in np.unique(episodes):
        idx = np.flatnonzero(episodes == episode)
        solved = np.flatnonzero(buffer.progress[idx] >= 1.0)
        if len(solved):
            out.append(idx[: solved[0] + settle_steps + 1])
    return out


def reward_progress_spearman(reward: Callable[[np.ndarray], np.ndarray], buffer: ReplayBuffer) -> float:
    """Mean over trajectories of Spearman rho between ``reward(indices)`` and true progress."""
    rhos = []
    for idx in expert_trajectories(buffer):
        r, p = reward(idx), buffer.progress[idx]
        if np.ptp(p) > 0 and np.ptp(r) > 0:
            rhos.append(spearmanr(r, p).statistic)
    return float(np.mean(rhos)) if rhos else float("nan")
