"""CLIP Score (Rocamonde et al. 2023): the reward of a step is the similarity of its frame to the task text.

With unit embeddings x (frame), g (task description) and b (a baseline prompt), the goal-baseline regularised
reward is ``1 - 1/2 |(alpha P + (1 - alpha) I)(x - g)|^2`` with P the projection on the direction g - b; alpha = 0
gives ``1 - 1/2 |x - g|^2 = cos(x, g)``, the plain CLIP score. Frames are re-rendered from the saved simulator
states at the encoder's resolution (the arm hidden, as for every image reward here), in reward batches.
"""

from __future__ import annotations

import numpy as np
import torch

from corerl.interface import RewardModule, RunContext


def clip_reward(images: torch.Tensor, goal: torch.Tensor, baseline: torch.Tensor, alpha: float) -> torch.Tensor:
    """Regularised CLIP reward ``[N]`` of unit image embeddings ``[N, D]`` for unit goal and baseline ``[D]``."""
    diff = images - goal
    if alpha:
        direction = goal - baseline
        direction = direction / direction.norm().clamp_min(1e-8)
        along = (diff @ direction).unsqueeze(-1) * direction
        diff = alpha * along + (1 - alpha) * diff
    return 1 - 0.5 * diff.pow(2).sum(-1)


class ClipScoreModule(RewardModule):
    """The ``clip`` reward column from a local CLIP checkpoint (``ctx.config`` is a ``ClipScoreConfig``)."""

    name = "clip_score"

    def __init__(self, ctx: RunContext) -> None:
        from corerl.feedback.embeddings import ClipEmbedder

        cfg = ctx.config
        self.ctx, self.cfg = ctx, cfg
        self.embedder = ClipEmbedder(cfg.checkpoint, "--clip-score.checkpoint", str(ctx.device))
        self.goal = self.embedder.text_embedding(ctx.spec.description)
        self.baseline = self.embedder.text_embedding(cfg.baseline_text)
        self.frames_scored = 0

    def sources(self):
        return {"clip": self.source}

    def source(self, idx: np.ndarray) -> np.ndarray:
        """CLIP reward of buffer rows ``idx``, from frames re-rendered at the encoder's resolution."""
        buf, renderer = self.ctx.buffer, self.ctx.renderer
        episodes, states = buf.episode, buf.episode_states
        sims = buf.sim_states(idx)
        frames = np.stack(
            [
                renderer.render_state(sim, states.get(int(episodes[i])), self.cfg.image_size)
                for i, sim in zip(idx, sims, strict=True)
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
