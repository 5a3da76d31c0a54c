"""ERL-VLM's rating-based reward learning (after White et al.'s rating-based RL) on single frames.

For a minibatch, each member's predicted rewards are min-max normalised to [0, 1]; the class boundaries are read
off the sorted normalised predictions so that each class gets as many frames as it has labels in the batch; the
logit of class k is ``-T (r - lower_k)(r - upper_k)`` (positive inside the class's band); the loss is the mean
absolute error between the class probabilities and the one-hot rating (ERL-VLM's default) or the cross-entropy,
with inverse-frequency class weights. Minibatches are stratified by class.

Unlike ERL-VLM's code, a class absent from a minibatch gets an empty band at the lower edge (its code indexed the
sorted predictions at -1 there, i.e. the top), and a failed query is never a rating.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch.nn import functional as F

from corerl.rewards.residual import ResidualRewardModel, random_shift, segment_inputs
from corerl.types import Segment


def rating_logits(rewards: torch.Tensor, labels: torch.Tensor, classes: int, temperature: float) -> torch.Tensor:
    """Class logits ``[E, B, K]`` of predicted rewards ``[E, B]`` given the batch's ratings ``[E, B]``."""
    low = rewards.min(-1, keepdim=True).values
    high = rewards.max(-1, keepdim=True).values
    pred = (rewards - low) / (high - low + 1e-6)
    ordered = pred.detach().sort(-1).values  # [E, B]
    counts = F.one_hot(labels.long(), classes).sum(1)  # [E, K]
    upto = counts.cumsum(-1)[:, :-1]  # labels in classes <= k, for the K-1 inner boundaries
    inner = torch.where(upto > 0, ordered.gather(-1, (upto - 1).clamp_min(0)), torch.zeros_like(ordered[:, :1]))
    zeros, ones = torch.zeros_like(inner[:, :1]), torch.ones_like(inner[:, :1])
    lower = torch.cat([zeros, inner], -1).unsqueeze(1)  # [E, 1, K]
    upper = torch.cat([inner, ones], -1).unsqueeze(1)
    p = pred.unsqueeze(-1)
    return -temperature * (p - lower) * (p - upper)


def rating_loss(
    rewards: torch.Tensor,
    labels: torch.Tensor,
    classes: int,
    temperature: float = 30.0,
    class_weights: torch.Tensor | None = None,
    loss: str = "mae",
) -> tuple[torch.Tensor, torch.Tensor]:
    """(loss summed over members, accuracy per member [E]) for rewards and ratings ``[E, B]``."""
    logits = rating_logits(rewards, labels, classes, temperature)
    target = F.one_hot(labels.long(), classes).float()
    weight = torch.ones_like(rewards) if class_weights is None else class_weights[labels.long()]
    if loss == "mae":
        per_item = (torch.softmax(logits, -1) - target).abs().sum(-1)
    elif loss == "ce":
        per_item = F.cross_entropy(logits.flatten(0, 1), labels.flatten().long(), reduction="none").view_as(rewards)
    else:
        raise ValueError(f"unknown rating loss {loss!r}; valid: mae, ce")
    total = ((per_item * weight).sum(-1) / weight.sum(-1)).sum()
    accuracy = (logits.argmax(-1) == labels.long()).float().mean(-1)
    return total, accuracy


def inverse_frequency_weights(labels: np.ndarray, classes: int) -> np.ndarray:
    """ERL-VLM's class weights ``(N - n_k) / N``, scaled so the smallest is 1 (all ones if a class is empty)."""
    counts = np.bincount(labels, minlength=classes).astype(np.float64)
    if (counts == 0).any():
        return np.ones(classes)
    weights = (counts.sum() - counts) / counts.sum()
    return weights / weights.min()


def stratified_batches(labels: np.ndarray, batch_size: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Index batches that each hold every class in its share of ``labels`` (classes shuffled separately)."""
    count = max(1, int(np.ceil(len(labels) / batch_size)))
    chunks = [np.array_split(rng.permutation(np.flatnonzero(labels == c)), count) for c in np.unique(labels)]
    return [rng.permutation(np.concatenate([c[j] for c in chunks])) for j in range(count)]


class RatingRewardModel(ResidualRewardModel):
    """An image reward ensemble trained on absolute ratings of single frames (ERL-VLM).

    Args:
        classes: Rating classes (2 or 3).
        loss: ``mae`` or ``ce``.
        temperature: Logit sharpness.
        class_weights: Inverse-frequency weighting.
        stratified: Stratified minibatches (else a plain permutation per member).
        **kwargs: As :class:`~corerl.rewards.residual.ResidualRewardModel` (``kl_weight`` is unused).
    """

    def __init__(
        self,
        classes: int = 2,
        loss: str = "mae",
        temperature: float = 30.0,
        class_weights: bool = True,
        stratified: bool = True,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.classes, self.loss, self.temperature = classes, loss, temperature
        self.use_weights, self.stratified = class_weights, stratified

    def train(self, items: Sequence[tuple[Segment, int]]) -> dict[str, float]:  # type: ignore[override]
        """Fit the ensemble to ``(segment, rating)`` items (each segment's last frame is rated)."""
        usable = [(seg, r) for seg, r in items if segment_inputs(seg, self.architecture) is not None]
        if not usable:
            return {"ratings": 0}
        inputs = torch.as_tensor(
            np.stack([segment_inputs(seg, self.architecture)[-1] for seg, _ in usable]), device=self.device
        )
        labels_np = np.array([r for _, r in usable], dtype=np.int64)
        labels = torch.as_tensor(labels_np, device=self.device)
        weights = None
        if self.use_weights:
            weights = torch.as_tensor(inverse_frequency_weights(labels_np, self.classes), device=self.device).float()
        b, e = min(self.batch_size, len(usable)), self.members
        stats: dict[str, float] = {}
        for _ in range(self.max_epochs):
            if self.stratified:
                plans = [stratified_batches(labels_np, b, self.rng) for _ in range(e)]
            else:
                plans = [np.array_split(self.rng.permutation(len(usable)), max(1, len(usable) // b)) for _ in range(e)]
            loss_sum, acc_sum, steps = 0.0, torch.zeros(e), 0
            for j in range(min(len(p) for p in plans)):
                size = min(len(p[j]) for p in plans)
                idx = torch.as_tensor(np.stack([p[j][:size] for p in plans]), device=self.device)  # [E, b]
                rewards = self.net(random_shift(inputs[idx], self.augment_shift, self.rng))  # [E, b]
                loss, acc = rating_loss(rewards, labels[idx], self.classes, self.temperature, weights, self.loss)
                self.optim.zero_grad(set_to_none=True)
                loss.backward()
                self.optim.step()
                loss_sum += float(loss.detach()) / e
                acc_sum += acc.detach().cpu()
                steps += 1
            stats = {"ratings": len(usable), "loss": loss_sum / steps, "accuracy": float(acc_sum.mean() / steps)}
            if float((acc_sum / steps).min()) >= self.early_stop_accuracy:
                break
        self.updates += 1
        return stats
