"""What a method's ``build`` gets from its run (:class:`~corerl.methods.base.MethodSetup`): the modules' contexts
and the run's labelers, each offline stand-in among them handed the ground truth of what it is asked about."""

from __future__ import annotations

from typing import TYPE_CHECKING

from corerl.errors import ConfigError
from corerl.interface import RunContext
from corerl.truth import with_truth

if TYPE_CHECKING:
    from corerl.trainer import Trainer


class RunSetup:
    """What a method's ``build`` gets (:class:`~corerl.methods.base.MethodSetup`): contexts and labelers."""

    def __init__(self, trainer: Trainer) -> None:
        self.config = trainer.config
        self._trainer = trainer

    def context(self, name: str, config) -> RunContext:
        return self._trainer.context(name, config)

    def teacher(self, kind: str):
        from corerl.feedback import baseline_teachers as bt
        from corerl.feedback.teachers import make_teacher

        cfg, trainer = self.config, self._trainer
        seed, run_dir = cfg.seed + 17, trainer.run_dir
        if kind == "similarity":
            task = trainer.renderer() if cfg.similarity.scorer == "checkpoint" else None
            labeler = bt.similarity_teacher(cfg.similarity, seed, task, task_name=cfg.task)
        else:
            task = trainer.renderer() if cfg.teacher.teacher in ("vlm", "human") else None
            human = cfg.human
            if kind == "video":
                labeler = make_teacher(cfg.teacher, seed, task, run_dir, task_name=cfg.task, human=human)
            elif kind == "image":
                labeler = bt.image_teacher(cfg.teacher, seed, task, run_dir, task_name=cfg.task, human=human)
            elif kind == "rating":
                labeler = bt.rating_teacher(cfg.teacher, cfg.rating, seed, task, run_dir, cfg.task, human)
            else:
                raise ConfigError(f"unknown labeler kind {kind!r}; valid: video, image, rating, similarity")
        trainer.labelers.append(labeler)
        return with_truth(labeler, trainer.truth)

    def critic(self):
        from corerl.rewards.text_feedback import OfflineCritic

        return OfflineCritic(self._trainer.truth)
