"""The Residual Reward Module inside training: query sessions every N steps, reward learning, relabel."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from corerl.methods.base import Hook
from corerl.modules.feedback import model_inputs, shared_feedback

if TYPE_CHECKING:
    from corerl.train import Trainer


class ResidualRewardModule:
    """RRM in training: every N steps a query session, reward learning on the store, relabel of ``residual``.

    The baselines that learn a reward from pairwise labels (RL-VLM-F, PrefVLM) are this module with their own
    settings, labeler and first query step.

    Args:
        trainer: The run.
        kl_weight: alpha (None = the config's; 0 for ``rrm-no-imp``).
        train: Whether to learn the residual reward (False: only collect labels, e.g. for F_p in ``frm``).
        clip: The reward is clipped to [-clip, clip] (None = the config's).
        config: Reward-learning settings (None = ``trainer.config.rrm``).
        teacher: The labeler and the images it is shown per query (None = the run's teacher, video level).
        first_query: Step of the first session (None = N; PEBBLE methods: the end of pre-training).
        label_filter: Passed to :class:`~corerl.rewards.residual.ResidualRewardModel` (RIME for PrefVLM).
    """

    def __init__(
        self,
        trainer: Trainer,
        kl_weight: float | None = None,
        train: bool = True,
        clip: float | None = None,
        config=None,
        teacher: tuple | None = None,
        first_query: int | None = None,
        label_filter=None,
    ) -> None:
        from corerl.rewards.residual import ResidualRewardModel

        cfg = config or trainer.config.rrm
        self.trainer, self.cfg, self.train = trainer, cfg, train
        labeler, images = teacher if teacher is not None else (None, 0)
        self.feedback = shared_feedback(trainer, segment=cfg.segment, teacher=labeler, images_per_query=images)
        self.clip = cfg.clip if clip is None else clip
        self.first_query = first_query or cfg.query_every
        self.label_filter = label_filter
        self.model = None
        if train:
            self.model = ResidualRewardModel(
                cfg.members,
                trainer.config.frame_size,
                cfg.architecture,
                cfg.kl_weight if kl_weight is None else kl_weight,
                cfg.lr,
                cfg.batch_size,
                cfg.max_epochs,
                cfg.early_stop_accuracy,
                trainer.device,
                trainer.config.seed + 41,
                input_dim=trainer.spec.observation_dim + trainer.spec.action_dim,
                label_filter=label_filter,
            )
            trainer.reward_sources["residual"] = self._source
        trainer.plugins["residual"] = self
        self.sessions = 0

    def _source(self, idx: np.ndarray) -> np.ndarray:
        if self.model is None or self.model.updates == 0:
            return np.zeros(len(idx))
        return (
            self.model.reward(model_inputs(self.trainer, idx, self.cfg.architecture))
            .clamp_(-self.clip, self.clip)
            .cpu()
            .numpy()
        )

    def hooks(self) -> list[Hook]:
        """Query + reward learning + relabel every N steps until the feedback budget is spent."""
        return [Hook("residual", self.cfg.query_every, self.first_query, self._session)]

    def _session(self, trainer: Trainer, step: int) -> dict[str, float]:
        store = self.feedback.store
        left = self.cfg.max_feedback - self.feedback.collected
        if left <= 0:
            return {}
        metrics = self.feedback.query(trainer, min(self.cfg.queries_per_session, left))
        self.sessions += 1
        if self.model is not None:
            metrics.update({f"reward_{k}": v for k, v in self.model.train(store.items(upto=step)).items()})
            trainer.relabel("residual")
        return metrics

    def state_dict(self) -> dict:
        state = {"model": None if self.model is None else self.model.state_dict(), "sessions": self.sessions}
        if self.label_filter is not None:
            state["label_filter"] = self.label_filter.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        if self.model is not None:
            self.model.load_state_dict(state["model"])
        self.sessions = state["sessions"]
        if self.label_filter is not None:
            self.label_filter.load_state_dict(state["label_filter"])

    def summary(self) -> dict:
        out = {"query_sessions": self.sessions, **({"kl_weight": self.model.kl_weight} if self.model else {})}
        if self.model is not None and self.model.filter_stats:
            out.update({f"filter_{k}": v for k, v in self.model.filter_stats.items()})
        return out
