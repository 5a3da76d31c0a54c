"""Reward quality against ground truth: Spearman rho of a learned reward with progress along expert trajectories
(the paper's Fig. 6 number)."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
from scipy.stats import spearmanr

from corerl.analysis.figures import save_figure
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


def seed_spread(rhos: list[float]) -> dict:
    """``rho_mean`` and ``rho_std`` (``np.std``) over the runs whose rho is defined, ``n`` of them, and ``undefined``:
    the runs whose reward was constant along every trajectory (NaN: no rank order to compare)."""
    values = np.asarray(rhos, dtype=np.float64)
    finite = values[np.isfinite(values)]
    mean, std = (float(finite.mean()), float(finite.std())) if len(finite) else (float("nan"), float("nan"))
    return {"rho_mean": mean, "rho_std": std, "n": len(finite), "undefined": len(values) - len(finite)}


HELD_OUT_SEED = 10_000_019
"""Seed of the expert trajectories that ``corerl reward-quality`` measures on (no run trains or evaluates on it)."""


def normalised_curve(reward: np.ndarray, progress: np.ndarray, bins: int) -> np.ndarray:
    """Mean min-max-normalised reward per progress bin of one trajectory (NaN where a bin is empty)."""
    span = np.ptp(reward)
    r = (reward - reward.min()) / span if span > 0 else np.zeros_like(reward)
    which = np.minimum((np.clip(progress, 0, 1) * bins).astype(int), bins - 1)
    out = np.full(bins, np.nan)
    for b in np.unique(which):
        out[b] = r[which == b].mean()
    return out


def reward_quality(run_dirs: list, episodes: int = 10, seed: int = HELD_OUT_SEED, bins: int = 20) -> list[dict]:
    """Fig. 6 for run folders: each run's learned reward (:func:`~corerl.analysis.learned.load_learned_reward`)
    along held-out successful expert trajectories of its task; Spearman rho with progress per component.

    Runs with the visual disturbance are evaluated on disturbed frames and form rows of their own (``CoRe
    (disturbance)``). Returns one row per (task, method, component, start state) with ``rho_mean``, ``rho_std``
    (over the runs' seeds whose rho is defined), ``n`` (those runs), ``undefined`` (runs whose reward was constant
    along every trajectory), ``rhos`` (per run, NaN where undefined), ``seeds`` and ``curve`` (normalised reward per
    progress bin, mean over trajectories, per run).
    """
    from corerl.analysis.learned import load_learned_reward
    from corerl.rollouts import collect
    from corerl.trainer import load_run_config

    tests: dict[tuple, ReplayBuffer] = {}
    rows: dict[tuple, dict] = {}
    for run_dir in run_dirs:
        config = load_run_config(run_dir)
        scene = config.scene
        key = (config.task, config.frame_size, scene.start, scene.disturbance)
        if key not in tests:  # the trajectories are rendered as the run's frames were (its start, its disturbance)
            tests[key] = collect(
                config.task, episodes, seed, frame_size=config.frame_size, expert_share=(1.0, 1.0), scene=scene
            )
        test = tests[key]
        learned = load_learned_reward(run_dir, test)
        method = learned.paper_row + (" (disturbance)" if scene.disturbance else "")
        parts = dict(learned.components)
        if len(parts) > 1:
            parts["total"] = learned.total
        for component, fn in parts.items():
            row = rows.setdefault(
                (learned.task, method, component, scene.start),
                {"task": learned.task, "method": method, "component": component, "rhos": [], "seeds": []},
            )
            row["rhos"].append(reward_progress_spearman(fn, test))
            row["seeds"].append(learned.seed)
            row["trajectories"] = len(expert_trajectories(test))
            curves = [
                normalised_curve(np.asarray(fn(i), float), test.progress[i], bins) for i in expert_trajectories(test)
            ]
            with warnings.catch_warnings():  # a bin no trajectory reached stays NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(curves, axis=0) if curves else np.full(bins, np.nan)
            row.setdefault("curves", []).append(mean)
    out = []
    for row in rows.values():
        out.append(row | seed_spread(row["rhos"]))
    return out


def plot_reward_quality(rows: list[dict], path) -> object:
    """Normalised reward against normalised progress per task (one line per method and component, a band over
    seeds), as the paper's Fig. 6."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4.2), squeeze=False)
    for axis, task in zip(axes[0], tasks, strict=True):
        for row in (r for r in rows if r["task"] == task):
            curves = np.array(row["curves"])
            if np.isnan(curves).all():
                continue  # a reward constant along every trajectory (rho -): nothing to draw
            x = (np.arange(curves.shape[1]) + 0.5) / curves.shape[1]
            with warnings.catch_warnings():  # a bin no seed reached is NaN, as it should be
                warnings.simplefilter("ignore", RuntimeWarning)
                mean, std = np.nanmean(curves, 0), np.nanstd(curves, 0)
            label = f"{row['method']} {row['component']} (rho {row['rho_mean']:.2f}, n={row['n']})"
            line = axis.plot(x, mean, label=label)[0]
            if len(curves) > 1:
                axis.fill_between(x, mean - std, mean + std, alpha=0.2, color=line.get_color())
        axis.plot([0, 1], [0, 1], ls=":", color="grey", lw=1, label="ideal (monotone in progress)")
        axis.set_title(f"{task}: reward along expert trajectories")
        axis.set_xlabel("true progress (normalised)")
        axis.set_ylabel("reward (normalised per trajectory)")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    fig.tight_layout()

    return save_figure(fig, path)
