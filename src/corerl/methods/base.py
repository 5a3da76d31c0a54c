"""What a method is: which reward components SAC optimises, and the reward modules that produce them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from corerl.config import TrainConfig
    from corerl.interface import RewardModule, RunContext


class MethodSetup(Protocol):
    """What a method's ``build`` receives from the trainer to compose its modules.

    ``teacher`` and ``critic`` build the labelers of the run: an offline stand-in among them is handed the
    ground-truth progress of what it is asked about (:mod:`corerl.truth`); the modules only see their answers.
    """

    config: TrainConfig

    def context(self, name: str, config: Any) -> RunContext:
        """The context of module ``name`` with its own config section and random stream."""

    def teacher(self, kind: str) -> Any:
        """The run's labeler of ``kind``: ``video`` (CoRe), ``image`` (RL-VLM-F), ``rating`` (ERL-VLM) or
        ``similarity`` (PrefVLM), as ``config.teacher`` (and ``config.rating`` / ``config.similarity``) say."""

    def critic(self) -> Any:
        """Text2Reward's offline critic (a stand-in for the person who watches the policy)."""


@dataclass(frozen=True)
class Method:
    """A row of the paper's tables: the reward SAC trains on, and the modules that produce it.

    Attributes:
        name: Registry name (``env-dense``, ``core``, ...).
        paper_row: The row label in the paper's tables.
        description: One line for ``corerl methods``.
        reward_weights: Reward components stored in the buffer and their weights in the SAC reward.
        needs_frames: Whether per-step frames must be rendered and stored (image reward models).
        build: Composes the method's reward modules, in the order their events run at a shared step.
        needs_sim_states: Whether per-step simulator states are stored (full-size re-rendering for a labeler);
            None = as ``needs_frames``.
    """

    name: str
    paper_row: str
    description: str
    reward_weights: dict[str, float]
    needs_frames: bool = False
    build: Callable[[MethodSetup], list[RewardModule]] = field(default=lambda setup: [])
    needs_sim_states: bool | None = None
