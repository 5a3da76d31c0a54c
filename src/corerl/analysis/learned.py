"""A run's learned reward as it stood at its last checkpoint, rebuilt over other transitions (Fig. 6, heat maps).

The run's method builds its reward modules again, as in training, but over a buffer of the caller's transitions
(held-out expert trajectories, a grid of object positions) and in a scratch folder; each module then loads its
state from the run's checkpoint. The components are the modules' own reward sources, so the clipping and the
combination are exactly what SAC trained on. Nothing in the run folder is written, no labeler is built, and no
candidate is trained.
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from corerl.errors import CheckpointError, ConfigError
from corerl.interface import BufferView, RunContext, RunInfo
from corerl.rl.buffer import ReplayBuffer


class _NoLabeler:
    """Stands in for a run's labeler: a rebuilt reward is only evaluated, never asked to learn."""

    name, offline = "none", True

    def label(self, pairs):
        raise RuntimeError("a rebuilt reward asks no labels")

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass

    def usage(self) -> dict:
        return {}


class _ReadOnlyRun:
    """The hooks a rebuilt module's context reaches (:class:`~corerl.interface.RunHooks`): all inert."""

    step = episode = 0

    def __init__(self, config, spec, buffer: ReplayBuffer, folder: Path) -> None:
        self.config, self.spec, self.buffer, self.folder = config, spec, buffer, folder
        self._store = None

    def context(self, name: str, section) -> RunContext:
        cfg = self.config
        info = RunInfo(cfg.seed, cfg.steps, cfg.random_steps, cfg.frame_size, cfg.video_size, torch.device("cpu"))
        rng = np.random.default_rng([cfg.seed, zlib.crc32(name.encode())])
        return RunContext(name, section, info, self.spec, BufferView(self.buffer), self.folder, rng, self)

    def recent_success(self, episodes: int) -> float:
        return 0.0

    def recent_indices(self, episodes: int) -> np.ndarray:
        return np.arange(0)

    def log_scalars(self, step: int, values: dict) -> None:
        pass

    def request_relabel(self, component: str) -> None:
        pass

    def request_critic_reset(self, updates: int) -> None:
        pass

    def set_reward_weights(self, weights) -> None:
        pass

    def checkpoint(self) -> None:
        pass

    def preferences(self):
        from corerl.preferences import PreferenceStore

        if self._store is None:
            self._store = PreferenceStore(self.folder / "preferences.sqlite")
        return self._store

    def renderer(self):
        from corerl.tasks import make_task

        scene = self.config.scene
        return make_task(self.config.task, self.config.seed, scene.start, scene.disturbance)

    def train_candidate(self, *args, **kwargs):
        raise RuntimeError("a rebuilt reward trains no candidate")


class _Setup:
    def __init__(self, host: _ReadOnlyRun) -> None:
        self.config, self._host = host.config, host

    def context(self, name: str, section) -> RunContext:
        return self._host.context(name, section)

    def teacher(self, kind: str):
        return _NoLabeler()

    def critic(self):
        return None


@dataclass
class LearnedReward:
    """A run's reward components over a buffer: ``components[name](indices) -> rewards`` (clipped, as trained),
    ``weights`` of their sum SAC trained on, and the run's method, task, seed and step.

    A scratch folder it made for the rebuilt modules is removed by :meth:`close` (or on leaving a ``with`` block, or
    when the object is collected): the components are not to be called after that."""

    method: str
    paper_row: str
    task: str
    seed: int
    step: int
    components: dict[str, Callable[[np.ndarray], np.ndarray]]
    weights: dict[str, float]
    scratch: Path | None = field(default=None, repr=False)  # removed on close; None: the caller's, kept

    def __post_init__(self) -> None:
        self._cleanup = weakref.finalize(self, shutil.rmtree, str(self.scratch), True) if self.scratch else None

    def close(self) -> None:
        """Remove the scratch folder this object made (nothing when the caller gave one)."""
        if self._cleanup is not None:
            self._cleanup()

    def __enter__(self) -> LearnedReward:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def total(self, idx: np.ndarray) -> np.ndarray:
        """The reward SAC trained on: the weighted sum of the components."""
        out = np.zeros(len(idx))
        for name, fn in self.components.items():
            out += self.weights.get(name, 0.0) * np.asarray(fn(idx), dtype=np.float64)
        return out


def run_folders(paths: list[Path]) -> list[Path]:
    """The run folders among ``paths`` (a folder with ``config.json`` and a checkpoint) or under them, finished or
    not (F_c candidate runs inside a run are left out); CheckpointError for a path holding none."""
    from corerl.trainer import CHECKPOINT

    out = []
    for root in map(Path, paths):
        if (root / "config.json").exists():
            found = [root]
        else:
            found = sorted(p.parent for p in root.rglob("config.json") if "fc" not in p.relative_to(root).parts)
        found = [f for f in found if (f / CHECKPOINT).exists()]
        if not found:
            raise CheckpointError(f"{root} holds no run with a checkpoint")
        out += found
    return out


def load_learned_reward(run_dir: Path, buffer: ReplayBuffer, scratch: Path | None = None) -> LearnedReward:
    """The learned reward of the run in ``run_dir`` at its last checkpoint, evaluated over ``buffer``'s transitions.

    ``buffer`` must hold what the method's rewards read (frames at the run's ``frame_size`` for image rewards).
    Environment rewards come from the buffer's own columns. Raises ConfigError for a method whose reward cannot be
    rebuilt here (CLIP score: its frames are rendered at full size during training). Without ``scratch`` the modules
    are rebuilt in a temporary folder that the returned object removes when closed (use it in a ``with`` block).
    """
    from corerl import checkpoint
    from corerl.methods import get_method
    from corerl.tasks import task_spec
    from corerl.trainer import CHECKPOINT, load_run_config

    run_dir = Path(run_dir)
    config = load_run_config(run_dir)
    method = get_method(config.method)
    if config.method == "clip-score":
        raise ConfigError(f"{run_dir}: the CLIP-score reward is a fixed model, not a learned one; nothing to rebuild")
    path = run_dir / CHECKPOINT
    if not path.exists():
        raise CheckpointError(f"{run_dir} holds no checkpoint ({CHECKPOINT})")
    saved = checkpoint.load(path, mmap=True)
    if buffer.frames is None and method.needs_frames:
        raise ConfigError(f"{run_dir}: {config.method} reads frames; the buffer has none")
    owned = None if scratch else Path(tempfile.mkdtemp(prefix="corerl-reward-"))
    host = _ReadOnlyRun(config, task_spec(config.task), buffer, Path(scratch or owned))
    components: dict[str, Callable] = {}
    try:
        for module in method.build(_Setup(host)):
            module.load_state_dict(saved["modules"][module.name])
            components.update(module.sources())
        for name in method.reward_weights:
            if name not in components and name in buffer.reward_names:
                column = buffer.reward_names.index(name)
                components[name] = lambda idx, c=column: buffer.rewards[idx, c].numpy()
        return LearnedReward(
            config.method,
            method.paper_row,
            config.task,
            config.seed,
            int(saved["step"]),
            components,
            {**method.reward_weights, **saved.get("reward_weights", {})},  # as trained at the checkpoint
            owned,
        )
    except BaseException:
        if owned:
            shutil.rmtree(owned, ignore_errors=True)
        raise
