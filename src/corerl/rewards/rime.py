"""RIME's denoising of preference labels (Cheng et al., ICML 2024), as PrefVLM uses it on VLM-derived labels.

Before each reward update every label's cross-entropy ``KL_i = -ln P_psi(y_i)`` under the current ensemble is
compared with a trust threshold

    tau = -ln(m) + alpha * m + min(beta_t * v, 3)

where ``m`` is a running (EMA, rate 0.1) maximum and ``v`` the running variance of the KL values of the labels
trusted so far, and ``beta_t`` falls linearly from ``beta_init`` to ``beta_min`` over ``decay_updates`` updates.
Labels under the threshold are trusted; labels with ``KL > -ln(flip_tau)`` (the model is confident the label is
wrong) are flipped for this update; the rest are left out of it. The stored labels never change.
"""

from __future__ import annotations

import math

import torch


class RimeFilter:
    """Trust/flip selection of labels, with the running KL statistics it keeps between updates.

    Args:
        alpha: Weight of the running max in the threshold (RIME: 0.5).
        beta_init: Initial weight of the variance term (RIME: 3).
        beta_min: Final weight of the variance term (RIME: 1).
        decay_updates: Updates over which beta decays.
        flip_tau: Labels with KL above ``-ln(flip_tau)`` are flipped (RIME: 0.001).
    """

    def __init__(
        self,
        alpha: float = 0.5,
        beta_init: float = 3.0,
        beta_min: float = 1.0,
        decay_updates: int = 30,
        flip_tau: float = 0.001,
    ) -> None:
        self.alpha, self.beta_init, self.beta_min = alpha, beta_init, beta_min
        self.decay_updates = max(decay_updates, 1)
        self.flip_threshold = -math.log(flip_tau)
        self.max, self.var, self.mean, self.count, self.updates = 0.0, 1.0, 0.0, 0, 0

    def beta(self) -> float:
        """The variance weight at the current update."""
        slope = (self.beta_init - self.beta_min) / self.decay_updates
        return max(self.beta_min, self.beta_init - slope * self.updates)

    def threshold(self) -> float:
        """The current trust threshold tau."""
        return -math.log(self.max + 1e-8) + self.alpha * self.max + min(self.beta() * self.var, 3.0)

    def __call__(self, p_second: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(indices used for training, labels with the flips applied) for labels ``y`` in {0, 1}."""
        p_label = torch.where(y == 1, p_second, 1 - p_second).clamp_min(1e-12)
        kl = -torch.log(p_label)
        trusted = kl < self.threshold()
        flipped = kl > self.flip_threshold
        self._update(kl[trusted].double().cpu())
        self.updates += 1
        keep = torch.nonzero(trusted | flipped).squeeze(-1)
        return keep, torch.where(flipped, 1 - y, y)

    def _update(self, kl: torch.Tensor) -> None:
        n = len(kl)
        if n == 0:
            return
        batch_mean, batch_var = float(kl.mean()), float(kl.var(unbiased=False))
        delta = batch_mean - self.mean
        total = self.count + n
        self.var = (self.var * self.count + batch_var * n + delta * delta * self.count * n / total) / total
        self.mean += 0.1 * delta
        self.max += 0.1 * (float(kl.max()) - self.max)
        self.count = total

    def state_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("max", "var", "mean", "count", "updates")}

    def load_state_dict(self, state: dict) -> None:
        for key, value in state.items():
            setattr(self, key, value)
