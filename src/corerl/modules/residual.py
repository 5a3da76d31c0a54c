"""The Residual Reward Module inside training: query sessions every N steps, reward learning, relabel."""

from __future__ import annotations

import numpy as np

from corerl.errors import CheckpointError
from corerl.interface import Event, Every, RewardModule, RunContext
from corerl.modules.feedback import labeler_summary, model_inputs
from corerl.segments import UniformSampler


class ResidualRewardModule(RewardModule):
    """RRM in training: every N steps a query session, reward learning on the store, relabel of ``residual``.

    A session samples segment pairs uniformly (the paper's scheme), reuses a stored label by query id (a resumed
    run asks nothing twice), asks the teacher for the rest and commits each label to the shared preference store
    before it is used. The baselines that learn a reward from pairwise labels (RL-VLM-F, PrefVLM) are this module
    with their own settings, labeler and first query step.

    Args:
        ctx: The module's context (``ctx.config`` is a ``ResidualConfig``).
        teacher: The labeler (``label(pairs)``).
        images_per_query: Images the labeler is shown per query (the paper's Table 3 "images").
        kl_weight: alpha (None = the config's; 0 for ``rrm-no-imp``).
        train: Whether to learn the residual reward (False: only collect labels, e.g. for F_p in ``frm``).
        clip: The reward is clipped to [-clip, clip] (None = the config's).
        first_query: Step of the first session (None = N; PEBBLE methods: the end of pre-training).
        label_filter: Passed to :class:`~corerl.rewards.residual.ResidualRewardModel` (RIME for PrefVLM).
    """

    name = "residual"

    def __init__(
        self,
        ctx: RunContext,
        teacher,
        images_per_query: int,
        kl_weight: float | None = None,
        train: bool = True,
        clip: float | None = None,
        first_query: int | None = None,
        label_filter=None,
    ) -> None:
        from corerl.rewards.residual import ResidualRewardModel

        cfg = ctx.config
        self.ctx, self.cfg, self.train = ctx, cfg, train
        self.teacher, self.images_per_query = teacher, images_per_query
        self.sampler = UniformSampler(cfg.segment, ctx.rng)
        self.clip = cfg.clip if clip is None else clip
        self.first_query = first_query or cfg.query_every
        self.label_filter = label_filter
        self.model = None
        if train:
            self.model = ResidualRewardModel(
                cfg.members,
                ctx.info.frame_size,
                cfg.architecture,
                cfg.kl_weight if kl_weight is None else kl_weight,
                cfg.lr,
                cfg.batch_size,
                cfg.max_epochs,
                cfg.early_stop_accuracy,
                ctx.device,
                ctx.info.seed + 41,
                input_dim=ctx.spec.observation_dim + ctx.spec.action_dim,
                label_filter=label_filter,
                importance_temperature=cfg.importance_temperature,
                augment_shift=cfg.augment_shift,
                weight_decay=cfg.weight_decay,
                label_smoothing=cfg.label_smoothing,
            )
        self.sessions, self.failed = 0, 0
        self.collected = 0  # labels this run's sessions obtained (new or found in the store): the budget's count

    def sources(self):
        return {"residual": self._source} if self.train else {}

    def _source(self, idx: np.ndarray) -> np.ndarray:
        if self.model is None or self.model.updates == 0:
            return np.zeros(len(idx))
        inputs = model_inputs(self.ctx.buffer, idx, self.cfg.architecture)
        return self.model.reward(inputs).clamp_(-self.clip, self.clip).cpu().numpy()

    def schedule(self) -> list[Event]:
        """Query + reward learning + relabel every N steps until the feedback budget is spent."""
        return [Every(self.cfg.query_every, self.first_query)]

    def on_event(self, event: Event) -> dict[str, float]:
        left = self.cfg.max_feedback - self.collected
        if left <= 0:
            return {}
        metrics = self._query(min(self.cfg.queries_per_session, left))
        self.sessions += 1
        if self.model is not None:
            items = self.ctx.preferences.items(upto=self.ctx.step)
            metrics.update({f"reward_{k}": v for k, v in self.model.train(items).items()})
            self.ctx.request_relabel("residual")
        return metrics

    def _query(self, count: int) -> dict[str, float]:
        """One query session: sample ``count`` pairs, ask the teacher, commit the labels with the session's record.

        A session that a killed run already completed is found in the store by its key: its record restores the
        teacher's state and the counts instead of asking again, so every later label is an unbroken run's.
        """
        store, key = self.ctx.preferences, f"{self.name}/{self.sessions}"
        pairs = self.sampler.sample(self.ctx.buffer, count)
        record = store.session(key)
        if record is None:
            new = [p for p in pairs if p.query_id not in store]  # labels a person committed one by one
            labels = self.teacher.label(new) if new else []
            answered = [(p, lab) for p, lab in zip(new, labels, strict=True) if lab is not None]
            self.failed += len(new) - len(answered)
            self.collected += len(pairs) - len(new) + len(answered)
            metrics = {"labels": len(store) + len(answered), "new": len(new), "reused": len(pairs) - len(new)}
            metrics["failed"] = self.failed
            record = {"teacher": self._teacher_state(), "failed": self.failed, "collected": self.collected}
            store.add_session(key, answered, self.ctx.step, {**record, "metrics": metrics})
            return metrics
        if any(p.query_id not in store for p in pairs):
            raise CheckpointError(f"{store.path} does not match the checkpoint: session {key} holds other pairs")
        if record["teacher"] is not None:
            self.teacher.load_state_dict(record["teacher"])
        self.failed, self.collected = record["failed"], record["collected"]
        return record["metrics"]

    def _teacher_state(self) -> dict | None:
        return self.teacher.state_dict() if hasattr(self.teacher, "state_dict") else None

    def row(self) -> dict[str, float]:
        return {"labels": len(self.ctx.preferences)}

    def state_dict(self) -> dict:
        state = {
            "model": None if self.model is None else self.model.state_dict(),
            "sessions": self.sessions,
            "failed": self.failed,
            "collected": self.collected,
            "rng": self.sampler.rng.bit_generator.state,
            "teacher": self._teacher_state(),
        }
        if self.label_filter is not None:
            state["label_filter"] = self.label_filter.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        if self.model is not None:
            self.model.load_state_dict(state["model"])
        self.sessions, self.failed, self.collected = state["sessions"], state["failed"], state["collected"]
        self.sampler.rng.bit_generator.state = state["rng"]
        if state["teacher"] is not None:
            self.teacher.load_state_dict(state["teacher"])
        if self.label_filter is not None:
            self.label_filter.load_state_dict(state["label_filter"])

    def summary(self) -> dict:
        store = self.ctx.preferences
        out = labeler_summary(
            self.teacher, store.counts(), self.failed, self.sessions, len(store) * self.images_per_query
        )
        if self.model is not None:
            out["kl_weight"] = self.model.kl_weight
            out.update({f"filter_{k}": v for k, v in self.model.filter_stats.items()})
        return out
