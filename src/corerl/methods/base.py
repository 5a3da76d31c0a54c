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
        every: Runs when ``step % every == 0`` ...
        start: ... and ``step >= start``.
        run: ``run(trainer, step) -> metrics``; it may relabel buffer components.
    """

    name: str
    every: int
    start: int
    run: Callable[[Trainer, int], dict[str, float]]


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
    """

    name: str
    paper_row: str
    description: str
    reward_weights: dict[str, float]
    needs_frames: bool = False
    build_hooks: Callable[[Trainer], list[Hook]] = field(default=lambda trainer: [])
