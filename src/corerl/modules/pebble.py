"""PEBBLE's unsupervised pre-training: SAC first maximises a k-NN state-entropy reward, then its critic is reset.

Used by the VLM-feedback baselines (CLIP Score, RL-VLM-F, PrefVLM, ERL-VLM) as in the paper. During the
``unsup_steps`` after the random steps the reward of every sampled minibatch is replaced by the distance of each
state to its k-th nearest neighbour among all stored states (Liu & Abbeel's particle estimate, as PEBBLE), divided
by its running standard deviation. When pre-training ends, the first query session trains the reward model, the
critics are re-initialised, and ``reset_update`` gradient steps run on the learned reward.
"""

from __future__ import annotations

import torch

from corerl.interface import Event, Once, RewardModule, RunContext
from corerl.rl.buffer import Batch


def knn_state_entropy(obs: torch.Tensor, pool: torch.Tensor, k: int, chunk: int = 10_000) -> torch.Tensor:
    """Distance from each row of ``obs`` [B, D] to its k-th nearest neighbour in ``pool`` [N, D].

    ``obs`` rows are themselves in ``pool`` (PEBBLE samples them from it), so the nearest "neighbour" at distance 0
    is the state itself and the k-th neighbour is the (k+1)-th smallest distance.
    """
    if len(pool) <= k:
        raise ValueError(f"the k-NN entropy needs more than k={k} stored states, got {len(pool)}")
    best = None
    for start in range(0, len(pool), chunk):
        dist = torch.cdist(obs, pool[start : start + chunk])  # [B, chunk]
        best = dist if best is None else torch.cat([best, dist], dim=1)
        best = best.topk(min(k + 1, best.shape[1]), dim=1, largest=False).values
    return best[:, k]


class _RunningStd:
    """Running mean and variance over all values seen (parallel-moments update), as tensors."""

    def __init__(self, device: torch.device) -> None:
        self.mean = torch.zeros((), device=device)
        self.var = torch.ones((), device=device)
        self.count = torch.full((), 1e-4, device=device)

    def update(self, x: torch.Tensor) -> None:
        n = x.numel()
        batch_mean, batch_var = x.mean(), x.var(unbiased=False)
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta.pow(2) * self.count * n / total) / total
        self.count = total

    @property
    def std(self) -> torch.Tensor:
        return self.var.sqrt()


class UnsupervisedPretraining(RewardModule):
    """PEBBLE as a reward module: the entropy reward of minibatches during pre-training, then the critic reset.

    Args:
        ctx: The module's context (``ctx.config`` is a ``PretrainConfig``).
    """

    name = "pebble"

    def __init__(self, ctx: RunContext) -> None:
        self.ctx, self.cfg = ctx, ctx.config
        self.start = ctx.info.random_steps
        self.end = self.start + self.cfg.unsup_steps
        self.stats = _RunningStd(ctx.device)
        self.resets = 0
        self.batch_transform = self._entropy_reward

    @property
    def first_query(self) -> int:
        """Step of the first query session: the end of pre-training (at least step 1)."""
        return max(self.end, 1)

    def _entropy_reward(self, batch: Batch, step: int) -> torch.Tensor | None:
        """Entropy reward ``[B]`` of the minibatch while pre-training, else None (the stored reward is used)."""
        if not (self.start < step <= self.end):
            return None
        entropy = knn_state_entropy(batch.obs, self.ctx.buffer.stored_obs(), self.cfg.knn_k)
        if not self.cfg.normalize:
            return entropy
        self.stats.update(entropy)
        return entropy / self.stats.std.clamp_min(1e-8)

    def schedule(self) -> list[Event]:
        """The critic reset at the end of pre-training (after that step's query session has run)."""
        return [Once(self.end)] if self.cfg.unsup_steps > 0 else []

    def on_event(self, event: Event) -> dict[str, float]:
        self.ctx.request_critic_reset(self.cfg.reset_update)
        self.resets += 1
        return {"critic_reset": 1.0, "reset_updates": float(self.cfg.reset_update)}

    def state_dict(self) -> dict:
        return {"mean": self.stats.mean, "var": self.stats.var, "count": self.stats.count, "resets": self.resets}

    def load_state_dict(self, state: dict) -> None:
        self.stats.mean, self.stats.var, self.stats.count = state["mean"], state["var"], state["count"]
        self.resets = state["resets"]

    def summary(self) -> dict:
        return {"unsup_steps": self.cfg.unsup_steps, "critic_resets": self.resets}
