"""CLIP Score (Rocamonde et al. 2023): the reward of a step is the similarity of its frame to the task text.

With unit embeddings x (frame), g (task description) and b (a baseline prompt), the goal-baseline regularised
reward is ``1 - 1/2 |(alpha P + (1 - alpha) I)(x - g)|^2`` with P the projection on the direction g - b; alpha = 0
gives ``1 - 1/2 |x - g|^2 = cos(x, g)``, the plain CLIP score. Frames are re-rendered from the saved simulator
states at the encoder's resolution (the arm hidden, as for every image reward here), in reward batches.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from corerl.train import Trainer


def clip_reward(images: torch.Tensor, goal: torch.Tensor, baseline: torch.Tensor, alpha: float) -> torch.Tensor:
    """Regularised CLIP reward ``[N]`` of unit image embeddings ``[N, D]`` for unit goal and baseline ``[D]``."""
    diff = images - goal
    if alpha:
        direction = goal - baseline
        direction = direction / direction.norm().clamp_min(1e-8)
        along = (diff @ direction).unsqueeze(-1) * direction
        diff = alpha * along + (1 - alpha) * diff
    return 1 - 0.5 * diff.pow(2).sum(-1)


class ClipScoreModule:
    """Trainer plugin: the ``clip`` reward column from a local CLIP checkpoint (``config.clip_score``)."""

    def __init__(self, trainer: Trainer) -> None:
        from corerl.feedback.embeddings import ClipEmbedder

        cfg = trainer.config.clip_score
        self.trainer, self.cfg = trainer, cfg
        self.embedder = ClipEmbedder(cfg.checkpoint, "--clip-score.checkpoint", trainer.config.device)
        self.goal = self.embedder.text_embedding(trainer.spec.description)
        self.baseline = self.embedder.text_embedding(cfg.baseline_text)
        self.frames_scored = 0
        trainer.reward_sources["clip"] = self._source
        trainer.plugins["clip_score"] = self

    def _source(self, idx: np.ndarray) -> np.ndarray:
        buf, task = self.trainer.buffer, self.trainer.render_task
        frames = np.stack(
            [
                task.render_state(buf.sim_states[i], buf.episode_states.get(int(buf.episode[i])), self.cfg.image_size)
                for i in idx
            ]
        )
        self.frames_scored += len(frames)
        images = self.embedder.image_embeddings(frames)
        return clip_reward(images, self.goal, self.baseline, self.cfg.baseline_weight).cpu().numpy()

    def state_dict(self) -> dict:
        return {"frames_scored": self.frames_scored}

    def load_state_dict(self, state: dict) -> None:
        self.frames_scored = state["frames_scored"]

    def summary(self) -> dict:
        return {"clip_model": self.embedder.name, "clip_frames_scored": self.frames_scored}
