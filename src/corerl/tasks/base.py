"""Task specification and the environment interface every task implements."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from corerl.tasks.render import CameraSpec


@dataclass(frozen=True)
class ObservationSlice:
    """A named part of the state observation, as the reward-info prompt describes it.

    Attributes:
        name: Variable name used in reward code (``hand_pos``, ``first_obj_pos``, ...).
        start: First index in the observation vector.
        stop: One past the last index.
        meaning: One-line description for the LLM.
    """

    name: str
    start: int
    stop: int
    meaning: str

    @property
    def slice(self) -> slice:
        """The Python slice into the observation."""
        return slice(self.start, self.stop)


@dataclass(frozen=True)
class RewardInfo:
    """Structured "reward info" of the paper: what ``observation``, ``action`` and ``target_pos`` mean.

    Attributes:
        observation: Named slices of the observation vector.
        action: Names of the action dimensions, in order.
        action_meaning: One-line description of the action space.
        target_meaning: What ``target_pos`` is in this task.
        target: Slice of the observation that holds ``target_pos`` (None when the task has no target).
        fixed_target: ``target_pos`` of a task whose target is the same in every episode (not observed).
    """

    observation: tuple[ObservationSlice, ...]
    action: tuple[str, ...]
    action_meaning: str
    target_meaning: str
    target: ObservationSlice | None
    fixed_target: tuple[float, float, float] | None = None

    def slice_of(self, name: str) -> slice:
        """Observation slice with the given name (KeyError when there is none)."""
        for part in self.observation:
            if part.name == name:
                return part.slice
        raise KeyError(name)

    def prompt(self) -> str:
        """The reward-info text given to the LLM, in the form of the paper's prompt template."""
        lines = ["# The observation is a vector; its named parts are:"]
        for part in self.observation:
            lines.append(f"#   {part.name} = observation[{part.start}:{part.stop}]  # {part.meaning}")
        lines.append(f"# {self.action_meaning}")
        lines.append(f"action = [{', '.join(self.action)}]")
        if self.target is not None:
            lines.append(f"# target_pos = observation[{self.target.start}:{self.target.stop}]: {self.target_meaning}")
        else:
            lines.append(f"# target_pos: {self.target_meaning}")
        return "\n".join(lines)


@dataclass(frozen=True)
class TaskSpec:
    """Everything the methods may know about a task (never its reward code).

    Attributes:
        name: Registry name, e.g. ``metaworld/drawer-open``.
        title: Human name, e.g. ``Drawer Open``.
        description: The paper's task description text (its appendix table).
        reward_info: Structured reward info for reward-writing prompts.
        observation_dim: Size of the state observation.
        action_dim: Size of the action (actions lie in [-1, 1]).
        episode_length: Steps per episode (time-limit truncation, never termination).
        camera: Object-focused camera for reward-model and VLM frames.
        vlm_image_size: Side of the full-size frames sent to a VLM (300 on MetaWorld, as the paper).
        metric: ``success`` (success rate is the headline number) or ``return``.
    """

    name: str
    title: str
    description: str
    reward_info: RewardInfo
    observation_dim: int
    action_dim: int
    episode_length: int
    camera: CameraSpec
    vlm_image_size: int = 300
    metric: str = "success"
    env_reward_names: tuple[str, ...] = field(default=("env_dense", "env_sparse"))


@dataclass
class StepResult:
    """What one environment step returns.

    Attributes:
        observation: Next state observation, float32 ``[observation_dim]``.
        rewards: Environment reward components by name (``env_dense``, ``env_sparse``).
        terminated: True only for a real terminal state (never for the time limit).
        truncated: True when the episode hit its time limit.
        success: The task's success flag at this step.
        progress: Ground-truth task progress in [0, 1] (1 exactly when the task is solved).
    """

    observation: np.ndarray
    rewards: dict[str, float]
    terminated: bool
    truncated: bool
    success: bool
    progress: float


class Task(Protocol):
    """One environment instance of a task."""

    spec: TaskSpec

    def reset(self) -> np.ndarray:
        """Start a new episode (object and goal positions drawn from the task's seeded generator)."""

    def step(self, action: np.ndarray) -> StepResult:
        """Apply ``action`` in [-1, 1]^A."""

    def render(self, size: int, hide_robot: bool = True) -> np.ndarray:
        """Upright uint8 frame ``[size, size, 3]`` of the current state from the task camera."""

    def sim_state(self) -> np.ndarray:
        """Per-step simulator state (float64) that, with :meth:`episode_state`, re-renders this step exactly."""

    def episode_state(self) -> np.ndarray:
        """Per-episode model state (object and goal placement) of the current episode."""

    def render_state(
        self, sim_state: np.ndarray, episode_state: np.ndarray, size: int, hide_robot: bool = True
    ) -> np.ndarray:
        """Re-render a saved state; leaves the live episode untouched."""

    def state_dict(self) -> dict:
        """Random-generator and simulator state at an episode end (for exact resume)."""

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; the next call must be :meth:`reset`."""
