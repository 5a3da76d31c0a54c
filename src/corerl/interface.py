"""The narrow interface between the training loop (Algorithm 1) and the reward modules.

A :class:`RewardModule` fills reward components of the replay buffer with sources ``fn(indices) -> rewards``,
declares when it runs as typed events (:class:`Every`, :class:`Once`, :class:`BeforeTraining`), and saves its
state through ``state_dict``. It sees the run only through its :class:`RunContext`: a read-only
:class:`BufferView`, the task spec, its own config section and random stream, the run folder and logger, the
shared preference store, relabel requests and short candidate trainings. Ground truth is not among them: task
progress, and the environment's own reward (:data:`ENV_REWARDS`) unless the method's reward *is* that reward
(``env-dense``, ``env-sparse``), reach offline teachers and analyses through :mod:`corerl.truth` only.

The trainer depends on this module alone; methods compose modules; modules use ``rewards`` and ``feedback``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from corerl.errors import GroundTruthError

if TYPE_CHECKING:
    from corerl.preferences import PreferenceStore
    from corerl.rl.buffer import Batch, ReplayBuffer
    from corerl.tasks.base import TaskSpec


# -- schedule ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Every:
    """Runs after env step ``start``, ``start + n``, ``start + 2n``, ... (``start`` defaults to ``n``), up to step
    ``until`` (None: to the end)."""

    n: int
    start: int | None = None
    until: int | None = None

    def __post_init__(self) -> None:
        if self.n <= 0:
            raise ValueError(f"Every(n) needs n > 0, got {self.n}")

    def due(self, step: int) -> bool:
        """Whether the event fires after env step ``step``."""
        first = self.n if self.start is None else self.start
        within = self.until is None or step <= self.until
        return within and step >= first and (step - first) % self.n == 0


@dataclass(frozen=True)
class Once:
    """Runs once, after env step ``at``."""

    at: int

    def due(self, step: int) -> bool:
        """Whether the event fires after env step ``step``."""
        return step == self.at


@dataclass(frozen=True)
class BeforeTraining:
    """Runs once before the first env step (e.g. the initial formal-reward search by task completion)."""

    def due(self, step: int) -> bool:
        """Never due during the loop: the trainer runs it before the loop starts."""
        return False


Event = Every | Once | BeforeTraining
RewardSource = Callable[[np.ndarray], np.ndarray]
"""``fn(buffer indices [N]) -> rewards [N]`` of one reward component, from the module's current model."""
BatchTransform = Callable[["Batch", int], "torch.Tensor | None"]
"""``fn(batch, step) -> reward [B]`` replacing the sampled reward, or None to keep it (PEBBLE's state entropy)."""


class RewardModule(ABC):
    """A part of Algorithm 1 that produces reward components (formal, residual, ...) or reshapes SAC's reward.

    Subclasses set :attr:`name` (unique within a run: the checkpoint key and the log prefix) and override what they
    need; the defaults do nothing.
    """

    name: str = ""
    batch_transform: BatchTransform | None = None

    def sources(self) -> Mapping[str, RewardSource]:
        """The reward components this module fills, each with its source (new transitions and relabels)."""
        return {}

    def schedule(self) -> Sequence[Event]:
        """When :meth:`on_event` runs."""
        return ()

    def on_event(self, event: Event) -> dict[str, float]:
        """Run the scheduled step ``event`` (the current step is ``ctx.step``); returns metrics to log."""
        return {}

    def row(self) -> dict[str, float]:
        """Values added to every episode row of ``metrics.csv`` (e.g. ``labels`` so far)."""
        return {}

    @abstractmethod
    def state_dict(self) -> dict:
        """Everything needed to continue exactly: tensors, and JSON-able values (see ``docs/checkpoint.md``)."""

    @abstractmethod
    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""

    def summary(self) -> dict:
        """Values merged into ``summary.json``."""
        return {}


# -- what a module sees ------------------------------------------------------------------------------------------
ENV_REWARDS = ("env_dense", "env_sparse")
"""The environment's own reward columns of the buffer: ground truth, like progress. Only a method whose reward they
are (``env-dense``, ``env-sparse``: named in its ``reward_weights``) reads them through its :class:`BufferView`."""


def readable_env_rewards(reward_weights: Mapping[str, float]) -> tuple[str, ...]:
    """The environment reward columns a method may read: those its own reward is made of."""
    return tuple(name for name in ENV_REWARDS if name in reward_weights)


class BufferView:
    """Read-only view of the replay buffer: rows by index (copies), never ground-truth progress, and the
    environment's own reward (:data:`ENV_REWARDS`) only where its holder may read it.

    Args:
        buffer: The trainer's buffer (kept private).
        env_rewards: The environment reward columns the holder may read (:func:`readable_env_rewards` of its
            method; none by default). Reading another one raises :class:`~corerl.errors.GroundTruthError`.
    """

    def __init__(self, buffer: ReplayBuffer, env_rewards: Sequence[str] = ()) -> None:
        self._buffer = buffer
        unknown = set(env_rewards) - set(ENV_REWARDS)
        if unknown:
            raise ValueError(f"not environment reward columns: {', '.join(sorted(unknown))}")
        self._env_rewards = tuple(env_rewards)

    @property
    def env_rewards(self) -> tuple[str, ...]:
        """The environment reward columns this view may read (empty for every method but env-dense/env-sparse)."""
        return self._env_rewards

    @property
    def size(self) -> int:
        """Transitions stored."""
        return self._buffer.size

    @property
    def capacity(self) -> int:
        """Ring capacity."""
        return self._buffer.capacity

    @property
    def device(self) -> torch.device:
        """Where the tensors live."""
        return self._buffer.device

    @property
    def reward_names(self) -> tuple[str, ...]:
        """Stored reward components, in column order."""
        return self._buffer.reward_names

    @property
    def has_frames(self) -> bool:
        """Whether a frame is stored per step."""
        return self._buffer.frames is not None

    @property
    def has_sim_states(self) -> bool:
        """Whether a simulator state is stored per step."""
        return self._buffer.sim_states is not None

    @property
    def episode(self) -> np.ndarray:
        """Episode id of each stored transition ``[size]`` (a read-only array)."""
        view = self._buffer.episode[: self._buffer.size].view()
        view.flags.writeable = False
        return view

    @property
    def episode_states(self) -> Mapping[int, np.ndarray]:
        """Per-episode model states (object/goal placement) of the stored episodes."""
        return MappingProxyType(self._buffer.episode_states)

    def _rows(self, tensor: torch.Tensor, idx) -> torch.Tensor:
        if isinstance(idx, slice):
            return tensor[idx].clone()
        return tensor[torch.as_tensor(idx, device=self._buffer.device)]

    def obs(self, idx) -> torch.Tensor:
        """Observations before the action of rows ``idx`` (array of indices or a slice)."""
        return self._rows(self._buffer.obs, idx)

    def next_obs(self, idx) -> torch.Tensor:
        """Observations after the action of rows ``idx`` (what rewards read)."""
        return self._rows(self._buffer.next_obs, idx)

    def action(self, idx) -> torch.Tensor:
        """Actions of rows ``idx``."""
        return self._rows(self._buffer.action, idx)

    def frames(self, idx) -> torch.Tensor:
        """uint8 frames ``[N, h, w, 3]`` of rows ``idx`` (at reward-model resolution)."""
        if self._buffer.frames is None:
            raise KeyError("this run stores no frames")
        return self._rows(self._buffer.frames, idx)

    def rewards(self, idx, name: str) -> torch.Tensor:
        """Reward component ``name`` of rows ``idx`` (an environment reward column only where :attr:`env_rewards`
        names it)."""
        if name in ENV_REWARDS and name not in self._env_rewards:
            raise GroundTruthError(
                f"reward component {name!r} is the environment's own reward, ground truth that only a method whose "
                f"reward it is (env-dense, env-sparse) may read; an offline stand-in gets it through corerl.truth"
            )
        return self._rows(self._buffer.rewards[:, self._buffer.reward_index(name)], idx)

    def sim_states(self, idx) -> np.ndarray:
        """Simulator states of rows ``idx`` (float64)."""
        if self._buffer.sim_states is None:
            raise KeyError("this run stores no simulator states")
        return self._buffer.sim_states[idx].copy()

    def stored_obs(self) -> torch.Tensor:
        """Observations of every stored transition ``[size, D]`` without a copy (PEBBLE's k-NN pool): read only."""
        return self._buffer.obs[: self._buffer.size]


class Renderer(Protocol):
    """Re-renders saved states at any size (the frames a VLM or an image encoder is shown)."""

    def render_state(
        self, sim_state: np.ndarray, episode_state: np.ndarray, size: int, hide_robot: bool = True
    ) -> np.ndarray: ...


@dataclass(frozen=True)
class CandidateRun:
    """The outcome of a short training on a candidate reward (F_c), as a module may see it.

    Attributes:
        folder: The child run's folder.
        success: Evaluation success rate at its end.
        train_success: Mean task success over all of its training episodes (the authors' F_c score).
        buffer: Read-only view of its replay buffer.
        recent_indices: ``fn(episodes)``: buffer indices of its last training episodes.
        write_video: ``fn(path, size) -> path``: one evaluation episode of its policy as an mp4 (arm visible).
    """

    folder: Path
    success: float
    train_success: float
    buffer: BufferView
    recent_indices: Callable[[int], np.ndarray]
    write_video: Callable[[Path, int], Path]


@dataclass(frozen=True)
class RunInfo:
    """Run-level settings a module may read.

    Attributes:
        seed: The run seed (modules derive their parts' seeds from it).
        steps: Env steps of the run.
        random_steps: Uniform-random steps before SAC acts.
        frame_size: Side of stored frames (reward-model resolution).
        video_size: Side of video frames.
        device: Torch device of the buffer and the models.
    """

    seed: int
    steps: int
    random_steps: int
    frame_size: int
    video_size: int
    device: torch.device


class RunHooks(Protocol):
    """What the trainer provides behind a context (implemented in :mod:`corerl.trainer`)."""

    step: int
    episode: int

    def recent_success(self, episodes: int) -> float: ...
    def recent_indices(self, episodes: int) -> np.ndarray: ...
    def log_scalars(self, step: int, values: dict[str, float]) -> None: ...
    def request_relabel(self, component: str) -> None: ...
    def request_critic_reset(self, updates: int) -> None: ...
    def set_reward_weights(self, weights: Mapping[str, float]) -> None: ...
    def checkpoint(self) -> None: ...
    def preferences(self) -> PreferenceStore: ...
    def renderer(self) -> Renderer: ...
    def train_candidate(
        self,
        build: Callable[[RunContext], RewardModule],
        component: str,
        steps: int,
        eval_episodes: int,
        index: int,
        folder: Path,
        shared_seed: bool = False,
    ) -> CandidateRun: ...


class RunContext:
    """Everything a reward module may see of its run.

    Args:
        name: The module's name.
        config: The module's own config section (e.g. ``FormalConfig``).
        info: Run-level settings.
        spec: The task spec (no ground-truth progress).
        buffer: Read-only buffer view.
        run_dir: The run folder.
        rng: The module's own random stream.
        hooks: The trainer's side (kept private).
    """

    def __init__(
        self,
        name: str,
        config: Any,
        info: RunInfo,
        spec: TaskSpec,
        buffer: BufferView,
        run_dir: Path,
        rng: np.random.Generator,
        hooks: RunHooks,
    ) -> None:
        self.name, self.config, self.info, self.spec = name, config, info, spec
        self.buffer, self.run_dir, self.rng = buffer, Path(run_dir), rng
        self._hooks = hooks

    @property
    def step(self) -> int:
        """Env steps taken so far."""
        return self._hooks.step

    @property
    def episode(self) -> int:
        """Training episodes finished so far."""
        return self._hooks.episode

    @property
    def device(self) -> torch.device:
        """Torch device of the run."""
        return self.info.device

    @property
    def preferences(self) -> PreferenceStore:
        """The run's shared preference store (created on first use)."""
        return self._hooks.preferences()

    @property
    def renderer(self) -> Renderer:
        """Re-renders saved simulator states (full-size frames for a labeler or an encoder)."""
        return self._hooks.renderer()

    def recent_indices(self, episodes: int) -> np.ndarray:
        """Buffer indices of the last ``episodes`` training episodes."""
        return self._hooks.recent_indices(episodes)

    def recent_success(self, episodes: int) -> float:
        """The environment's task success rate over the last ``episodes`` training episodes."""
        return self._hooks.recent_success(episodes)

    def log(self, values: dict[str, float], step: int | None = None) -> None:
        """Log scalars under ``<name>/`` at ``step`` (default: the current step)."""
        self._hooks.log_scalars(self.step if step is None else step, {f"{self.name}/{k}": v for k, v in values.items()})

    def request_relabel(self, component: str) -> None:
        """Recompute ``component`` over the whole buffer from its source once the current event returns."""
        self._hooks.request_relabel(component)

    def request_critic_reset(self, updates: int) -> None:
        """Re-initialise SAC's critics once the current event returns, then take ``updates`` gradient steps."""
        self._hooks.request_critic_reset(updates)

    def set_reward_weights(self, weights: Mapping[str, float]) -> None:
        """Set the weights of the named components in the reward SAC trains on, once the current event returns.

        The weights apply when a minibatch is sampled, so every stored row, old and new, is trained under them from
        then on (a component the method does not weight cannot be named)."""
        self._hooks.set_reward_weights(weights)

    def checkpoint(self) -> None:
        """Save the run's checkpoint now, this module's state included (e.g. after each candidate of a search)."""
        self._hooks.checkpoint()

    def train_candidate(
        self,
        build: Callable[[RunContext], RewardModule],
        component: str,
        steps: int,
        eval_episodes: int,
        index: int,
        folder: Path,
        shared_seed: bool = False,
    ) -> CandidateRun:
        """Train a fresh SAC for ``steps`` steps on reward ``component``, filled by the module ``build(child_ctx)``.

        This is F_c's short training of a candidate reward. ``index`` numbers the run's candidates (it seeds the
        child, unless ``shared_seed``: then every candidate gets the same seed); the child run lives in ``folder``
        and is evaluated on ``eval_episodes`` episodes at its end.
        """
        return self._hooks.train_candidate(build, component, steps, eval_episodes, index, folder, shared_seed)
