"""ERL-VLM's rating module inside training: rating sessions on single frames, rating-loss training, relabel."""

from __future__ import annotations

import numpy as np

from corerl.errors import CheckpointError
from corerl.interface import Event, Every, RewardModule, RunContext
from corerl.modules.feedback import labeler_summary, model_inputs
from corerl.segments import UniformSampler


class RatingRewardModule(RewardModule):
    """ERL-VLM in training: every N steps a rating session on single frames, rating-loss training, relabel.

    Args:
        ctx: The module's context (``ctx.config`` is ERL-VLM's ``ResidualConfig``).
        rating: The rating loss settings (``RatingConfig``).
        rater: The labeler (``rate(segments, query_ids)``); one image is shown per rating.
        first_query: Step of the first session (the end of PEBBLE pre-training).
    """

    name = "rating"

    def __init__(self, ctx: RunContext, rating, rater, first_query: int) -> None:
        from corerl.preferences import RatingStore
        from corerl.rewards.rating import RatingRewardModel

        cfg = ctx.config
        self.ctx, self.cfg, self.rating = ctx, cfg, rating
        self.rater = rater
        self.store = RatingStore(ctx.run_dir / "preferences.sqlite")
        self.sampler = UniformSampler(cfg.segment, ctx.rng)
        self.first_query = max(first_query, 1)
        self.model = RatingRewardModel(
            rating.classes,
            rating.loss,
            rating.temperature,
            rating.class_weights,
            rating.stratified,
            members=cfg.members,
            frame_size=ctx.info.frame_size,
            architecture=cfg.architecture,
            lr=cfg.lr,
            batch_size=cfg.batch_size,
            max_epochs=cfg.max_epochs,
            early_stop_accuracy=cfg.early_stop_accuracy,
            augment_shift=cfg.augment_shift,
            weight_decay=cfg.weight_decay,
            device=ctx.device,
            seed=ctx.info.seed + 41,
            input_dim=ctx.spec.observation_dim + ctx.spec.action_dim,
        )
        self.sessions, self.failed, self.collected = 0, 0, 0

    def sources(self):
        return {"residual": self._source}

    def _source(self, idx: np.ndarray) -> np.ndarray:
        if self.model.updates == 0:
            return np.zeros(len(idx))
        inputs = model_inputs(self.ctx.buffer, idx, self.cfg.architecture)
        return self.model.reward(inputs).clamp_(-self.cfg.clip, self.cfg.clip).cpu().numpy()

    def schedule(self) -> list[Event]:
        """Rating session + training + relabel every N steps until the budget is spent."""
        return [Every(self.cfg.query_every, self.first_query)]

    def on_event(self, event: Event) -> dict[str, float]:
        left = self.cfg.max_feedback - self.collected
        if left <= 0:
            return {}
        step, key = self.ctx.step, f"{self.name}/{self.sessions}"
        queries = self.sampler.sample_segments(self.ctx.buffer, min(self.cfg.queries_per_session, left))
        record = self.store.session(key)
        if record is None:  # a new session (a replayed one restores the rater's state instead of asking again)
            new = [(seg, qid) for seg, qid in queries if qid not in self.store]
            ratings = self.rater.rate([seg for seg, _ in new], [qid for _, qid in new]) if new else []
            answered = [
                (qid, seg, r, self.rater.name) for (seg, qid), r in zip(new, ratings, strict=True) if r is not None
            ]
            self.failed += len(new) - len(answered)
            self.collected += len(queries) - len(new) + len(answered)
            record = {"rater": self.rater.state_dict(), "failed": self.failed, "collected": self.collected}
            self.store.add_session(key, answered, step, record)
        elif any(qid not in self.store for _, qid in queries):
            raise CheckpointError(f"{self.store.path} does not match the checkpoint: session {key} holds other ones")
        else:
            self.rater.load_state_dict(record["rater"])
            self.failed, self.collected = record["failed"], record["collected"]
        self.sessions += 1
        metrics = {"labels": float(len(self.store)), "failed": float(self.failed)}
        metrics.update({f"reward_{k}": v for k, v in self.model.train(self.store.items(upto=step)).items()})
        self.ctx.request_relabel("residual")
        return metrics

    def row(self) -> dict[str, float]:
        return {"labels": len(self.store)}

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
        counts = self.store.counts(self.rating.classes)
        return labeler_summary(self.rater, counts, self.failed, self.sessions, len(self.store))
