"""Reward quality against ground truth: Spearman rho of a learned reward with progress along expert trajectories
(the paper's Fig. 6 number)."""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.stats import spearmanr

from corerl.analysis.figures import save_figure
from corerl.rl.buffer import ReplayBuffer

if TYPE_CHECKING:
    from corerl.analysis.learned import LearnedReward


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


MEASURES = "reward_quality.json"
"""The file ``corerl reward-quality`` writes beside its plot: one record per run and component, read back in place
of rebuilding a run (an archive keeps no checkpoint; these records keep what Fig. 6 needs of it)."""

_SETTINGS = ("episodes", "held_out_seed", "bins")


def measure(run_dirs: list, episodes: int = 10, seed: int = HELD_OUT_SEED, bins: int = 20) -> list[dict]:
    """One record per run folder and reward component: the run's learned reward
    (:func:`~corerl.analysis.learned.load_learned_reward`) along held-out successful expert trajectories of its task.

    Runs with the visual disturbance are evaluated on disturbed frames and named ``CoRe (disturbance)``. Each record
    holds ``run`` (the folder's name), ``task``, ``method`` (the paper's row), ``component``, ``start``, ``seed``,
    ``step`` (the checkpoint's), ``rho`` (NaN: the reward was constant along every trajectory), ``curve``
    (normalised reward per progress bin, mean over trajectories), ``trajectories`` and the settings ``episodes``,
    ``held_out_seed`` and ``bins``.
    """
    from corerl.analysis.learned import load_learned_reward
    from corerl.rollouts import collect
    from corerl.trainer import load_run_config

    tests: dict[tuple, ReplayBuffer] = {}
    records = []
    for run_dir in map(Path, run_dirs):
        config = load_run_config(run_dir)
        scene = config.scene
        key = (config.task, config.frame_size, scene.start, scene.disturbance)
        if key not in tests:  # the trajectories are rendered as the run's frames were (its start, its disturbance)
            tests[key] = collect(
                config.task, episodes, seed, frame_size=config.frame_size, expert_share=(1.0, 1.0), scene=scene
            )
        test = tests[key]
        with load_learned_reward(run_dir, test) as learned:
            records += _records(learned, test, run_dir.name, scene, episodes, seed, bins)
    return records


def _records(
    learned: LearnedReward, test: ReplayBuffer, run: str, scene, episodes: int, seed: int, bins: int
) -> list[dict]:
    """:func:`measure`'s records of one rebuilt run."""
    out = []
    parts = dict(learned.components)
    if len(parts) > 1:
        parts["total"] = learned.total
    trajectories = expert_trajectories(test)
    for component, fn in parts.items():
        curves = [normalised_curve(np.asarray(fn(i), float), test.progress[i], bins) for i in trajectories]
        with warnings.catch_warnings():  # a bin no trajectory reached stays NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            curve = np.nanmean(curves, axis=0) if curves else np.full(bins, np.nan)
        out.append({
            "run": run, "task": learned.task,
            "method": learned.paper_row + (" (disturbance)" if scene.disturbance else ""),
            "component": component, "start": scene.start, "seed": learned.seed, "step": learned.step,
            "rho": reward_progress_spearman(fn, test), "curve": curve, "trajectories": len(trajectories),
            "episodes": episodes, "held_out_seed": seed, "bins": bins,
        })  # fmt: skip
    return out


def aggregate(records: list[dict]) -> list[dict]:
    """Rows of Fig. 6 from :func:`measure`'s records: one per (task, method, component, start state), with ``rhos``,
    ``seeds`` and ``curves`` per run, ``trajectories``, and :func:`seed_spread`'s ``rho_mean``, ``rho_std``, ``n``
    and ``undefined``."""
    rows: dict[tuple, dict] = {}
    for r in records:
        row = rows.setdefault(
            (r["task"], r["method"], r["component"], r["start"]),
            {"task": r["task"], "method": r["method"], "component": r["component"], "rhos": [], "seeds": []},
        )
        row["rhos"].append(r["rho"])
        row["seeds"].append(r["seed"])
        row.setdefault("curves", []).append(np.asarray(r["curve"], dtype=np.float64))
        row["trajectories"] = r["trajectories"]
    return [row | seed_spread(row["rhos"]) for row in rows.values()]


def reward_quality(run_dirs: list, episodes: int = 10, seed: int = HELD_OUT_SEED, bins: int = 20) -> list[dict]:
    """Fig. 6 for run folders: :func:`aggregate` of :func:`measure`."""
    return aggregate(measure(run_dirs, episodes, seed, bins))


def rho_texts(row: dict) -> tuple[str, str]:
    """An :func:`aggregate` row's ρ as printed: ``mean ± std`` (``-`` where no run's ρ is defined) and each seed's
    (``s0 0.69, s1 -``)."""
    each = ", ".join(
        f"s{s} {'-' if np.isnan(v) else f'{v:.2f}'}" for s, v in zip(row["seeds"], row["rhos"], strict=True)
    )
    rho = "-" if np.isnan(row["rho_mean"]) else f"{row['rho_mean']:.3f} ± {row['rho_std']:.3f}"
    return rho, each


def _finite_or_none(values) -> list:
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(values, dtype=np.float64).ravel()]


def save_measures(records: list[dict], folder: Path) -> Path:
    """Write ``records`` to ``folder/reward_quality.json`` (strict JSON: NaN as null) with what measured them; the
    file is written whole or not at all (a temporary file renamed)."""
    from corerl.provenance import provenance

    rows = [
        {k: v for k, v in r.items() if k != "source"}
        | {"rho": _finite_or_none([r["rho"]])[0], "curve": _finite_or_none(r["curve"])}
        for r in records
    ]
    path = Path(folder) / MEASURES
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{MEASURES}.partial")
    partial.write_text(json.dumps({"format": 1, "provenance": provenance(), "records": rows}, indent=1) + "\n")
    partial.replace(path)
    return path


_REQUIRED = {"run", "task", "method", "component", "start", "seed", "step", "rho", "curve", "trajectories", *_SETTINGS}


def load_measures(path: Path) -> list[dict]:
    """The records of a ``reward_quality.json`` (each with ``source``: the file); ConfigError (one line) for a file
    that is not one."""
    from corerl.errors import ConfigError

    try:
        data = json.loads(Path(path).read_text())
        if data.get("format") != 1:
            raise ValueError(f"format {data.get('format')!r}, not 1")
        records = data["records"]
        for r in records:
            missing = _REQUIRED - set(r)
            if missing:
                raise KeyError(sorted(missing)[0])
            r["rho"] = float("nan") if r["rho"] is None else float(r["rho"])
            r["curve"] = np.array([np.nan if v is None else v for v in r["curve"]], dtype=np.float64)
            r["source"] = str(path)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise ConfigError(f"{path}: not a reward-quality record file ({type(error).__name__}: {error})") from None
    return records


def measure_sources(paths: list) -> tuple[list[Path], list[Path]]:
    """The run folders with a checkpoint, and the ``reward_quality.json`` files, among ``paths`` or under them.

    A file is read where it stands in for runs: given itself, or under a path that holds no run with a checkpoint
    (an archive); under a path that holds such runs they are rebuilt and its files are not read. CheckpointError
    (one line) for a path holding neither.
    """
    from corerl.analysis.learned import run_folders
    from corerl.errors import CheckpointError

    runs: list[Path] = []
    files: list[Path] = []
    for root in map(Path, paths):
        if root.is_file():
            files.append(root)
            continue
        try:
            runs += run_folders([root])
        except CheckpointError:
            found = sorted(root.rglob(MEASURES)) if root.is_dir() else []
            if not found:
                raise CheckpointError(f"{root} holds no run with a checkpoint and no {MEASURES}") from None
            files += found
    return list(dict.fromkeys(r.resolve() for r in runs)), list(dict.fromkeys(f.resolve() for f in files))


def merge_measures(measured: list[dict], saved: list[dict]) -> list[dict]:
    """``measured`` (just now) and ``saved`` records as one list: every measured record, and each saved one whose run
    and component were not measured now, once. ConfigError (one line) where two saved records of one run and
    component differ in step or rho, or the records' settings differ."""
    from corerl.errors import ConfigError

    def key(r: dict) -> tuple:
        return (r["run"], r["task"], r["method"], r["component"], r["seed"], r["start"])

    fresh = {key(r) for r in measured}
    kept: dict[tuple, dict] = {}
    for r in saved:
        k = key(r)
        if k in fresh:
            continue
        if k in kept:
            other = kept[k]
            if other["step"] != r["step"] or not np.isclose(other["rho"], r["rho"], equal_nan=True):
                raise ConfigError(
                    f"run {r['run']} ({r['component']}): {other['source']} and {r['source']} hold different records "
                    f"(step {other['step']} and {r['step']}); give one of them"
                )
            continue
        kept[k] = r
    out = list(measured) + list(kept.values())
    settings = {tuple(r[s] for s in _SETTINGS) for r in out}
    if len(settings) > 1:
        named = ", ".join(sorted("/".join(map(str, s)) for s in settings))
        raise ConfigError(f"the records were measured with different {'/'.join(_SETTINGS)}: {named}")
    if not out:
        raise ConfigError("no run and no record to report")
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
