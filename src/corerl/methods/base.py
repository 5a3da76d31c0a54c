"""What a method is: which reward components SAC optimises, and the hooks that produce them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from corerl.train import Trainer


@dataclass(frozen=True)
class Hook:
    """A scheduled step of Algorithm 1 (formal-reward update every M, VLM query + reward learning every N, ...).

    Attributes:
        name: Shown in logs.
        every: Runs every ``every`` steps ...
        start: ... from step ``start`` on (at ``start``, ``start + every``, ...).
        run: ``run(trainer, step) -> metrics``; it may relabel buffer components.
    """

    name: str
    every: int
    start: int
    run: Callable[[Trainer, int], dict[str, float]]

    def due(self, step: int) -> bool:
        """Whether the hook runs after env step ``step``."""
        return step >= self.start and (step - self.start) % self.every == 0


@dataclass(frozen=True)
class Method:
    """A row of the paper's tables: the reward SAC trains on, and how it is produced.

    Attributes:
        name: Registry name (``env-dense``, ``core``, ...).
        paper_row: The row label in the paper's tables.
        description: One line for ``corerl methods``.
        reward_weights: Reward components stored in the buffer and their weights in the SAC reward.
        needs_frames: Whether per-step frames must be rendered and stored (image reward models).
        build_hooks: Creates the method's scheduled hooks for a trainer.
        needs_sim_states: Whether per-step simulator states are stored (full-size re-rendering for a labeler);
            None = as ``needs_frames``.
    """

    name: str
    paper_row: str
    description: str
    reward_weights: dict[str, float]
    needs_frames: bool = False
    build_hooks: Callable[[Trainer], list[Hook]] = field(default=lambda trainer: [])
    needs_sim_states: bool | None = None
