"""``corerl heatmap`` (the paper's Fig. 7): each learned reward over the positions of the task's object.

The first object is placed at every point of a grid over its x-y reset range (MetaWorld's own reset places it, so
the rest of the scene follows the task's rules), with the other placements at the middle of their ranges and the
hand at MetaWorld's start, so that only the object moves. Each state is rendered as the reward model sees it (the
run's frame size, the arm hidden) and scored by each run's learned reward at its last checkpoint
(:func:`~corerl.analysis.learned.load_learned_reward`); maps are averaged over the runs (seeds) of a method.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from corerl.analysis.figures import save_figure
from corerl.errors import ConfigError
from corerl.rl.buffer import ReplayBuffer


def object_grid(task_name: str, frame_size: int, resolution: int = 15, seed: int = 0):
    """A buffer with one transition per grid point (observation, zero action, frame), and the grid.

    Returns ``(buffer, xs, ys, valid, goal_xy)``: ``xs``, ``ys`` and the goal are in the observation's frame (the
    object's observed position, ``first_obj_pos``); ``valid[j, i]`` is False where the task refused the placement
    (``buffer`` index of point (j, i) is ``j * resolution + i``; refused points hold a copy of the first state).
    """
    from corerl.tasks import make_task

    if not task_name.startswith("metaworld/"):
        raise ConfigError(f"--task {task_name}: heat maps place a MetaWorld object; this task has none to place")
    task = make_task(task_name, seed, "metaworld")
    spec = task.spec
    low, high = task.object_range()
    xs, ys = np.linspace(low[0], high[0], resolution), np.linspace(low[1], high[1], resolution)
    buffer = ReplayBuffer(
        resolution * resolution,
        spec.observation_dim,
        spec.action_dim,
        spec.env_reward_names,
        torch.device("cpu"),
        torch.Generator().manual_seed(seed),
        frame_shape=(frame_size, frame_size, 3),
    )
    valid = np.zeros((resolution, resolution), dtype=bool)
    first, goal, shifts = None, None, []
    zero = np.zeros(spec.action_dim, dtype=np.float32)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            obs = task.reset_with_object_at((x, y))
            valid[j, i] = obs is not None
            if obs is None:
                obs, frame = first if first is not None else (np.zeros(spec.observation_dim, np.float32), None)
                frame = np.zeros((frame_size, frame_size, 3), np.uint8) if frame is None else frame
            else:
                frame = task.render(frame_size, hide_robot=True)
                first = first or (obs, frame)
                goal = obs[36:38].copy()
                shifts.append(obs[4:6] - (x, y))  # the observed object position vs the placement (a handle's offset)
            buffer.add(obs, zero, obs, False, dict.fromkeys(spec.env_reward_names, 0.0), j * resolution + i, frame)
    shift = np.mean(shifts, axis=0) if shifts else np.zeros(2)
    return buffer, xs + shift[0], ys + shift[1], valid, goal


def heatmaps(run_dirs: list[Path], task: str | None = None, resolution: int = 15) -> list[dict]:
    """One map per (task, method): the reward SAC trained on (and each component) over the object grid, the mean
    over the method's runs. ``task`` keeps only the runs of that task."""
    from corerl.analysis.learned import load_learned_reward
    from corerl.trainer import load_run_config

    grids: dict[tuple[str, int], tuple] = {}
    maps: dict[tuple[str, str], dict] = defaultdict(dict)
    for run_dir in run_dirs:
        config = load_run_config(run_dir)
        if task is not None and config.task != task:
            continue
        key = (config.task, config.frame_size)
        if key not in grids:
            grids[key] = object_grid(config.task, config.frame_size, resolution)
        buffer, xs, ys, valid, goal = grids[key]
        with load_learned_reward(run_dir, buffer) as learned:
            if all(name in buffer.reward_names for name in learned.components):
                continue  # an environment reward (env-dense): nothing learned to map
            reward = learned.total(np.arange(buffer.size)).reshape(resolution, resolution)
        entry = maps[(config.task, learned.paper_row)]
        entry.update(task=config.task, method=learned.paper_row, xs=xs, ys=ys, valid=valid, goal=goal)
        entry.setdefault("runs", []).append(reward)
        entry.setdefault("seeds", []).append(learned.seed)
    if not maps:
        where = f"of {task} " if task else ""
        raise ConfigError(f"no run {where}with a learned reward among the given folders")
    out = []
    for entry in maps.values():
        mean = np.mean(entry["runs"], axis=0)
        mean[~entry["valid"]] = np.nan
        out.append(entry | {"mean": mean, "n": len(entry["runs"])})
    return out


def plot_heatmaps(maps: list[dict], out: Path) -> list[Path]:
    """One PNG per (task, method) in ``out``; the methods of a task share one colour scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for task in dict.fromkeys(m["task"] for m in maps):
        group = [m for m in maps if m["task"] == task]
        low = min(np.nanmin(m["mean"]) for m in group)
        high = max(np.nanmax(m["mean"]) for m in group)
        for m in group:
            fig, axis = plt.subplots(figsize=(4.6, 4))
            extent = (m["xs"][0], m["xs"][-1], m["ys"][0], m["ys"][-1])
            image = axis.imshow(
                m["mean"], origin="lower", extent=extent, vmin=low, vmax=high, cmap="viridis", aspect="auto"
            )
            goal = m["goal"]
            inside = goal is not None and extent[0] <= goal[0] <= extent[1] and extent[2] <= goal[1] <= extent[3]
            if inside:
                axis.plot(*goal, marker="*", ms=14, color="red", mec="white", label="goal")
                axis.legend(fontsize=7, loc="upper right")
            elif goal is not None:
                axis.text(
                    0.02,
                    0.02,
                    f"goal at ({goal[0]:.2f}, {goal[1]:.2f}), off the map",
                    transform=axis.transAxes,
                    fontsize=7,
                    color="white",
                )
            axis.set_title(f"{task.split('/')[-1]}: {m['method']} (n={m['n']})", fontsize=10)
            axis.set_xlabel("object x (m, as observed)")
            axis.set_ylabel("object y (m, as observed)")
            fig.colorbar(image, ax=axis, label="learned reward (as trained)")
            fig.tight_layout()
            name = f"heatmap_{task.split('/')[-1]}_{m['method'].lower().replace(' ', '-').replace('/', '')}.png"
            paths.append(save_figure(fig, out / name))
    return paths
