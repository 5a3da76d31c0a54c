"""ERL-VLM's rating module inside training: rating sessions on single frames, rating-loss training, relabel."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from corerl.methods.base import Hook
from corerl.modules.feedback import model_inputs
from corerl.segments import UniformSampler

if TYPE_CHECKING:
    from corerl.train import Trainer


class RatingRewardModule:
    """ERL-VLM in training: every N steps a rating session on single frames, rating-loss training, relabel.

    Args:
        trainer: The run (``config.erlvlm`` for the schedule and model, ``config.rating`` for the loss).
        rater: The labeler (``rate(segments[, query_ids])``) and the images it is shown per rating.
        first_query: Step of the first session (the end of PEBBLE pre-training).
    """

    def __init__(self, trainer: Trainer, rater, first_query: int) -> None:
        from corerl.preferences import RatingStore
        from corerl.rewards.rating import RatingRewardModel

        cfg, rating = trainer.config.erlvlm, trainer.config.rating
        self.trainer, self.cfg, self.rating = trainer, cfg, rating
        self.rater = rater
        self.store = RatingStore(trainer.run_dir / "preferences.sqlite")
        self.sampler = UniformSampler(cfg.segment, np.random.default_rng(trainer.config.seed + 23))
        self.first_query = max(first_query, 1)
        self.model = RatingRewardModel(
            rating.classes,
            rating.loss,
            rating.temperature,
            rating.class_weights,
            rating.stratified,
            members=cfg.members,
            frame_size=trainer.config.frame_size,
            architecture=cfg.architecture,
            lr=cfg.lr,
            batch_size=cfg.batch_size,
            max_epochs=cfg.max_epochs,
            early_stop_accuracy=cfg.early_stop_accuracy,
            device=trainer.device,
            seed=trainer.config.seed + 41,
            input_dim=trainer.spec.observation_dim + trainer.spec.action_dim,
        )
        self.sessions, self.failed, self.collected = 0, 0, 0
        trainer.reward_sources["residual"] = self._source
        trainer.plugins["feedback"] = self

    def _source(self, idx: np.ndarray) -> np.ndarray:
        if self.model.updates == 0:
            return np.zeros(len(idx))
        inputs = model_inputs(self.trainer, idx, self.cfg.architecture)
        return self.model.reward(inputs).clamp_(-self.cfg.clip, self.cfg.clip).cpu().numpy()

    def hooks(self) -> list[Hook]:
        """Rating session + training + relabel every N steps until the budget is spent."""
        return [Hook("rating", self.cfg.query_every, self.first_query, self._session)]

    def _session(self, trainer: Trainer, step: int) -> dict[str, float]:
        left = self.cfg.max_feedback - self.collected
        if left <= 0:
            return {}
        queries = self.sampler.sample_segments(trainer.buffer, min(self.cfg.queries_per_session, left))
        new = [(seg, qid) for seg, qid in queries if qid not in self.store]
        if new:
            segments, ids = [seg for seg, _ in new], [qid for _, qid in new]
            ratings = self.rater.rate(segments, ids)
        else:
            ratings = []
        for (segment, qid), rating in zip(new, ratings, strict=True):
            if rating is None:
                self.failed += 1
            else:
                self.store.add(qid, segment, rating, self.rater.name, step)
        self.collected += len(queries) - len(new) + sum(r is not None for r in ratings)
        self.sessions += 1
        metrics = {"labels": float(len(self.store)), "failed": float(self.failed)}
        metrics.update({f"reward_{k}": v for k, v in self.model.train(self.store.items(upto=step)).items()})
        trainer.relabel("residual")
        return metrics

    def __len__(self) -> int:
        return len(self.store)

    def state_dict(self) -> dict:
        return {
            "model": self.model.state_dict(),
            "rng": self.sampler.rng.bit_generator.state,
            "sessions": self.sessions,
            "failed": self.failed,
            "collected": self.collected,
            "rater": self.rater.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.sampler.rng.bit_generator.state = state["rng"]
        self.sessions, self.failed, self.collected = state["sessions"], state["failed"], state["collected"]
        self.rater.load_state_dict(state["rater"])

    def summary(self) -> dict:
        usage = self.rater.usage()
        return {
            "teacher": self.rater.name,
            "teacher_offline": self.rater.offline,
            **self.store.counts(self.rating.classes),
            "failed_queries": self.failed,
            "query_sessions": self.sessions,
            "images_sent": usage.get("images_sent", 0),
            "images_queried": len(self.store),
            "vlm_requests": usage.get("requests", 0),
            "vlm_cache_hits": usage.get("cache_hits", 0),
            "vlm_tokens": usage.get("tokens", 0),
            "vlm_cost_usd": usage.get("cost_usd", 0.0),
        }
