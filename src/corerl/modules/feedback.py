"""The run's shared feedback state (one preference store, teacher and sampler) and what reward models read."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from corerl.preferences import PreferenceStore
from corerl.segments import UniformSampler

if TYPE_CHECKING:
    from corerl.train import Trainer


class _SharedFeedback:
    """The run's one preference store, teacher and sampler, shared by the FRM and the RRM of a method."""

    def __init__(self, trainer: Trainer, segment: int | None = None, teacher=None, images_per_query: int = 0) -> None:
        from corerl.feedback.teachers import make_teacher

        cfg = trainer.config
        self.store = PreferenceStore(trainer.run_dir / "preferences.sqlite")
        if teacher is None:
            task = trainer.render_task if cfg.teacher.teacher == "vlm" else None
            teacher = make_teacher(cfg.teacher, cfg.seed + 17, task, trainer.run_dir)
            images_per_query = 2 * cfg.teacher.frames_per_clip
        self.teacher = teacher
        self.images_per_query = images_per_query  # what the labeler is shown per query (paper Table 3's images)
        self.sampler = UniformSampler(segment or cfg.rrm.segment, np.random.default_rng(cfg.seed + 23))
        self.failed = 0
        self.collected = 0  # labels this run's sessions obtained (new or found in the store): the budget's count

    def query(self, trainer: Trainer, count: int) -> dict[str, float]:
        """One query session: sample ``count`` pairs, reuse stored labels by query id, ask for the rest."""
        pairs = self.sampler.sample(trainer.buffer, count)
        new = [p for p in pairs if p.query_id not in self.store]
        labels = self.teacher.label(new) if new else []
        for pair, label in zip(new, labels, strict=True):
            if label is None:
                self.failed += 1
            else:
                self.store.add(pair, label, trainer.step)
        reused = len(pairs) - len(new)
        self.collected += reused + sum(lab is not None for lab in labels)
        return {"labels": len(self.store), "new": len(pairs) - reused, "reused": reused, "failed": self.failed}

    def state_dict(self) -> dict:
        return {
            "rng": self.sampler.rng.bit_generator.state,
            "failed": self.failed,
            "collected": self.collected,
            "teacher": getattr(self.teacher, "state_dict", dict)(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.sampler.rng.bit_generator.state = state["rng"]
        self.failed = state["failed"]
        self.collected = state["collected"]
        if hasattr(self.teacher, "load_state_dict"):
            self.teacher.load_state_dict(state["teacher"])

    def summary(self) -> dict:
        usage = getattr(self.teacher, "usage", dict)()
        return {
            "teacher": self.teacher.name,
            "teacher_offline": self.teacher.offline,
            **self.store.counts(),
            "failed_queries": self.failed,
            "images_sent": usage.get("images_sent", 0),
            "images_queried": len(self.store) * self.images_per_query,
            "vlm_requests": usage.get("requests", 0),
            "vlm_cache_hits": usage.get("cache_hits", 0),
            "vlm_tokens": usage.get("tokens", 0),
            "vlm_cost_usd": usage.get("cost_usd", 0.0),
        }


def shared_feedback(trainer: Trainer, **kwargs) -> _SharedFeedback:
    """The trainer's preference store/teacher/sampler, created on first use (``kwargs`` as :class:`_SharedFeedback`)."""
    if "feedback" not in trainer.plugins:
        trainer.plugins["feedback"] = _SharedFeedback(trainer, **kwargs)
    return trainer.plugins["feedback"]


def model_inputs(trainer: Trainer, idx: np.ndarray, architecture: str) -> torch.Tensor:
    """What a reward model reads for buffer rows ``idx``: frames, or (next observation, action) rows for ``mlp``."""
    buf = trainer.buffer
    rows = torch.as_tensor(idx, device=trainer.device)
    if architecture == "mlp":
        return torch.cat([buf.next_obs[rows], buf.action[rows]], dim=-1)
    return buf.frames[rows]
