"""Residual Reward Module: an ensemble of image reward models learned from preferences (paper eqs. 4-5).

Loss per member: Bradley-Terry cross-entropy on summed segment rewards (PEBBLE; label 1 = sigma^1 preferred)
plus alpha * [KL(W^0 || softmax(R^0)) + KL(W^1 || softmax(R^1))] with R^i the member's per-frame rewards over
the segment and W^i the teacher's importance weights. No-preference labels are skipped; pairs without weights
(e.g. from the scripted teacher) contribute only the cross-entropy.

An importance temperature tau != 1 (``--rrm.importance-temperature``) is applied at training time: W^i is recomputed
from the label's raw per-frame scores as softmax(interp(scores) / tau) and the KL compares it with
softmax(R^i / tau). Stored labels are not changed; a label with weights but no scores keeps its stored weights.

The MetaWorld model is RL-VLM-F's 4-layer CNN. All frames of a batch (both segments of every pair) go through each
member in one call, and every member sees its own minibatch order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from corerl.types import Preference, SegmentPair, importance_weights


class EnsembleCNN(nn.Module):
    """E copies of RL-VLM-F's CNN (conv 3-16 k5 s3, 16-32 k3 s2, 32-64 k3 s2, 64-128 k3 s2, ReLU, linear, tanh).

    ``forward(frames[E, N, H, W, 3] uint8) -> rewards[E, N]``; member e scores its own N frames. The members run
    one after another in channels-last layout: on the CPU this measured 1.9x faster than one grouped convolution
    over all members (``corerl bench`` notes in the README).
    """

    def __init__(self, members: int, frame_size: int) -> None:
        super().__init__()
        self.members = members
        side = frame_size
        for k, s in ((5, 3), (3, 2), (3, 2), (3, 2)):
            side = (side - k) // s + 1
        if side < 1:
            raise ValueError(f"frame_size {frame_size} is too small for the CNN")
        self.features = 128 * side * side
        self.nets = nn.ModuleList()
        for _ in range(members):
            net = nn.Sequential(
                nn.Conv2d(3, 16, 5, stride=3), nn.ReLU(), nn.Conv2d(16, 32, 3, stride=2), nn.ReLU(),
                nn.Conv2d(32, 64, 3, stride=2), nn.ReLU(), nn.Conv2d(64, 128, 3, stride=2), nn.ReLU(),
                nn.Flatten(), nn.Linear(self.features, 1),
            )  # fmt: skip
            for layer in net:  # RL-VLM-F: uniform +-1/sqrt(fan_in), zero bias; last layer +-1e-3
                if isinstance(layer, nn.Conv2d):
                    bound = 1 / math.sqrt(layer.weight[0].numel())
                    nn.init.uniform_(layer.weight, -bound, bound)
                    nn.init.zeros_(layer.bias)
            nn.init.uniform_(net[-1].weight, -1e-3, 1e-3)
            nn.init.zeros_(net[-1].bias)
            self.nets.append(net.to(memory_format=torch.channels_last))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        shared = frames.stride(0) == 0  # the same frames for every member (scoring): converted once
        x = (frames[:1] if shared else frames).permute(0, 1, 4, 2, 3).float().div_(255.0)  # channels-last views
        return torch.stack([torch.tanh(net(x[0 if shared else i]).squeeze(-1)) for i, net in enumerate(self.nets)])


class _Block(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + (x if self.down is None else self.down(x)))


class ResNet18(nn.Module):
    """torchvision's ResNet-18 layout (untrained, 1 output) with tanh, written out (torchvision is not a dependency)."""

    def __init__(self) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, 64, 7, 2, 3, bias=False), nn.BatchNorm2d(64), nn.ReLU(), nn.MaxPool2d(3, 2, 1)
        )
        layers, cin = [], 64
        for cout, stride in ((64, 1), (128, 2), (256, 2), (512, 2)):
            layers += [_Block(cin, cout, stride), _Block(cout, cout, 1)]
            cin = cout
        self.layers = nn.Sequential(*layers)
        self.fc = nn.Linear(512, 1)

    def forward(self, x):
        x = self.layers(self.stem(x))
        return torch.tanh(self.fc(torch.flatten(F.adaptive_avg_pool2d(x, 1), 1))).squeeze(-1)


class EnsembleResNet(nn.Module):
    """E ResNet-18 members (deformable tasks); ``forward(frames[E, N, H, W, 3]) -> [E, N]``."""

    def __init__(self, members: int, frame_size: int) -> None:
        super().__init__()
        self.members = members
        self.nets = nn.ModuleList([ResNet18() for _ in range(members)])

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        x = frames.permute(0, 1, 4, 2, 3).float().div(255.0)
        return torch.stack([net(x[i]) for i, net in enumerate(self.nets)])


class EnsembleStateMLP(nn.Module):
    """PEBBLE's state-action reward MLP (3 hidden layers of 256, tanh output), E members in one batched pass.

    ``forward(x[E, N, D] float) -> [E, N]``, D = observation + action size.
    """

    def __init__(self, members: int, input_dim: int, hidden_layers: int = 3, hidden_units: int = 256) -> None:
        super().__init__()
        from corerl.rl.networks import EnsembleMLP

        self.members = members
        self.net = EnsembleMLP(members, input_dim, 1, hidden_layers, hidden_units)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(x.float()).squeeze(-1))


def segment_inputs(segment, architecture: str) -> np.ndarray | None:
    """What a reward model of ``architecture`` reads from a segment: frames, or (observation, action) rows."""
    if architecture == "mlp":
        return np.concatenate([segment.obs, segment.action], axis=-1).astype(np.float32)
    return segment.frames


def random_shift(frames: torch.Tensor, pad: int, rng: np.random.Generator) -> torch.Tensor:
    """DrQ's random shift: each frame ``[..., H, W, C]`` moves by up to ``pad`` pixels in each direction, its edge
    pixels repeated (as pad-replicate-then-crop); the offsets come from ``rng``. ``pad = 0`` returns ``frames``."""
    if pad == 0:
        return frames
    *lead, h, w, c = frames.shape
    flat = frames.reshape(-1, h, w, c)
    n = flat.shape[0]
    dy, dx = (torch.as_tensor(rng.integers(-pad, pad + 1, n), device=frames.device) for _ in range(2))
    rows = (torch.arange(h, device=frames.device)[None, :] + dy[:, None]).clamp_(0, h - 1)  # [N, H]
    cols = (torch.arange(w, device=frames.device)[None, :] + dx[:, None]).clamp_(0, w - 1)  # [N, W]
    out = flat[torch.arange(n, device=frames.device)[:, None, None], rows[:, :, None], cols[:, None, :]]
    return out.reshape(*lead, h, w, c)


def preference_loss(
    rewards: torch.Tensor,
    y: torch.Tensor,
    w: torch.Tensor,
    has_w: torch.Tensor,
    kl_weight: float,
    temperature: float = 1.0,
    label_smoothing: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """CE + alpha * KL for a batch.

    Args:
        rewards: ``[E, B, 2, L]`` per-frame rewards of both segments.
        y: ``[E, B]`` labels in {0, 1}.
        w: ``[E, B, 2, L]`` importance weights (rows sum to 1; ignored where ``has_w`` is False).
        has_w: ``[E, B]`` whether the pair has weights.
        kl_weight: alpha.
        temperature: tau: the KL term is KL(W || softmax(R / tau)) (1 = the paper; the CE is unchanged).
        label_smoothing: eps: the CE's target is (1 - eps) y + eps / 2 (0 = the paper; accuracy uses y).

    Returns:
        (total loss summed over members, CE per member [E], accuracy per member [E]).
    """
    returns = rewards.sum(-1)  # [E, B, 2]
    smoothing = {"label_smoothing": label_smoothing} if label_smoothing else {}
    ce = F.cross_entropy(returns.flatten(0, 1), y.flatten().long(), reduction="none", **smoothing).view_as(y)
    log_q = F.log_softmax(rewards if temperature == 1.0 else rewards / temperature, dim=-1)
    kl = (torch.xlogy(w, w) - w * log_q).sum(-1).sum(-1)  # [E, B], KL(W || softmax R) of both sides
    kl = kl * has_w
    loss = (ce + kl_weight * kl).mean(-1)
    accuracy = ((returns[..., 1] > returns[..., 0]).float() == y).float().mean(-1)
    return loss.sum(), ce.mean(-1), accuracy


class ResidualRewardModel:
    """The residual reward r_psi: an ensemble trained on a preference store, evaluated on frames.

    Args:
        members: Ensemble size (paper: 3).
        frame_size: Side of the frames the model consumes.
        architecture: ``cnn`` (MetaWorld), ``resnet18`` (deformable tasks) or ``mlp`` (state-action, PEBBLE).
        kl_weight: alpha of eq. 5 (0 = the ``rrm-no-imp`` ablation).
        importance_temperature: tau of the KL term (1 = the paper): pairs' weights are recomputed from their raw
            scores as softmax(interp(scores) / tau) and the member's rewards enter it as softmax(R / tau); a label
            with weights but no scores keeps its stored weights.
        lr: Adam learning rate.
        batch_size: Pairs per member per step.
        max_epochs: Epochs per update at most.
        early_stop_accuracy: Stop an update once every member's epoch accuracy reaches this (PEBBLE: 0.97).
        device: torch device.
        seed: Seeds initialisation and minibatch orders.
        input_dim: Observation + action size (``mlp`` only).
        label_filter: Optional ``fn(p_second [P], y [P]) -> (kept indices, labels)`` applied before each update
            (PrefVLM's RIME filter); ``p_second`` is the ensemble's probability that sigma^1 is preferred.
        augment_shift: Random shift of every training frame by up to this many pixels (0 = off, the paper);
            image architectures only.
        weight_decay: AdamW's decoupled weight decay (0 = Adam, the paper).
        label_smoothing: eps of the preference CE (0 = the paper).
    """

    def __init__(
        self,
        members: int = 3,
        frame_size: int = 64,
        architecture: str = "cnn",
        kl_weight: float = 5.0,
        lr: float = 3e-4,
        batch_size: int = 32,
        max_epochs: int = 50,
        early_stop_accuracy: float = 0.97,
        device: str | torch.device = "cpu",
        seed: int = 0,
        input_dim: int | None = None,
        label_filter=None,
        importance_temperature: float = 1.0,
        augment_shift: int = 0,
        weight_decay: float = 0.0,
        label_smoothing: float = 0.0,
    ) -> None:
        if not importance_temperature > 0:
            raise ValueError(f"importance_temperature must be > 0, got {importance_temperature}")
        if augment_shift < 0 or weight_decay < 0 or not 0 <= label_smoothing <= 1:
            raise ValueError(
                f"need augment_shift >= 0, weight_decay >= 0 and 0 <= label_smoothing <= 1, got {augment_shift}, "
                f"{weight_decay}, {label_smoothing}"
            )
        torch.manual_seed(seed)
        self.device = torch.device(device)
        self.architecture = architecture
        if architecture == "mlp":
            if input_dim is None:
                raise ValueError("the mlp reward model needs input_dim")
            self.net = EnsembleStateMLP(members, input_dim).to(self.device)
        else:
            self.net = {"cnn": EnsembleCNN, "resnet18": EnsembleResNet}[architecture](members, frame_size).to(
                self.device
            )
        self.label_filter = label_filter
        self.filter_stats: dict[str, float] = {}
        self.members = members
        self.kl_weight = kl_weight
        self.importance_temperature = importance_temperature
        self.batch_size = batch_size
        self.max_epochs = max_epochs
        self.early_stop_accuracy = early_stop_accuracy
        self.augment_shift = augment_shift if architecture != "mlp" else 0
        self.label_smoothing = label_smoothing
        if weight_decay > 0:
            self.optim = torch.optim.AdamW(self.net.parameters(), lr=lr, weight_decay=weight_decay)
        else:
            self.optim = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.rng = np.random.default_rng(seed)
        self.updates = 0

    @torch.no_grad()
    def reward(self, frames: np.ndarray | torch.Tensor, chunk: int = 4096) -> torch.Tensor:
        """Ensemble-mean reward of inputs (frames ``[N, H, W, 3]`` uint8 or rows ``[N, D]``), in chunks; ``[N]``."""
        frames = torch.as_tensor(frames, device=self.device)
        out = []
        self.net.eval()
        for start in range(0, len(frames), chunk):
            part = frames[start : start + chunk]
            out.append(self.net(part.unsqueeze(0).expand(self.members, *part.shape)).mean(0))
        self.net.train()
        return torch.cat(out) if out else torch.zeros(0, device=self.device)

    def train(self, items: Sequence[tuple[SegmentPair, Preference]]) -> dict[str, float]:
        """Train on the comparable labels of ``items``; returns the last epoch's mean CE and accuracy."""
        arch = self.architecture
        usable = [(p, pref) for p, pref in items if pref.comparable and segment_inputs(p.first, arch) is not None]
        if not usable:
            return {"pairs": 0}
        frames = torch.as_tensor(
            np.stack([np.stack([segment_inputs(p.first, arch), segment_inputs(p.second, arch)]) for p, _ in usable]),
            device=self.device,
        )  # [P, 2, L, H, W, 3] frames or [P, 2, L, D] rows
        length = frames.shape[2]
        y = torch.tensor([pref.y for _, pref in usable], device=self.device)
        if self.label_filter is not None and self.updates > 0:
            keep, y_used = self.label_filter(self.prob_second(frames), y)
            self.filter_stats = {"kept": float(len(keep)), "flipped": float((y_used[keep] != y[keep]).sum())}
            frames, y = frames[keep], y_used[keep]
            usable = [usable[i] for i in keep.tolist()]
            if not usable:
                return {"pairs": 0}
        w, has_w = self._weights(usable, length)
        count, e, b = len(usable), self.members, min(self.batch_size, len(usable))
        stats = {}
        for _ in range(self.max_epochs):
            orders = torch.as_tensor(np.stack([self.rng.permutation(count) for _ in range(e)]), device=self.device)
            ce_sum, acc_sum, steps = torch.zeros(e), torch.zeros(e), 0
            for start in range(0, count, b):
                idx = orders[:, start : start + b]  # [E, b] every member its own pairs
                batch = random_shift(frames[idx], self.augment_shift, self.rng)  # [E, b, 2, L, H, W, 3]
                eb = batch.shape[1]
                rewards = self.net(batch.reshape(e, eb * 2 * length, *batch.shape[4:])).view(e, eb, 2, length)
                loss, ce, acc = preference_loss(
                    rewards, y[idx], w[idx], has_w[idx], self.kl_weight, self.importance_temperature,
                    self.label_smoothing,
                )  # fmt: skip
                self.optim.zero_grad(set_to_none=True)
                loss.backward()
                self.optim.step()
                ce_sum += ce.detach().cpu() * eb
                acc_sum += acc.detach().cpu() * eb
                steps += eb
            stats = {"pairs": count, "ce": float(ce_sum.mean() / steps), "accuracy": float(acc_sum.mean() / steps)}
            if float((acc_sum / steps).min()) >= self.early_stop_accuracy:
                break
        self.updates += 1
        return stats

    def _weights(
        self, usable: Sequence[tuple[SegmentPair, Preference]], length: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Importance weights ``[P, 2, L]`` of the pairs and whether each has them ``[P]``.

        A pair has weights when its label stores W^0 and W^1. At tau = 1 they are the stored ones; otherwise they
        are recomputed from the label's raw scores as softmax(interp(scores) / tau), or, for a label without
        scores, the stored ones unchanged.
        """
        tau = self.importance_temperature
        w = torch.zeros(len(usable), 2, length, device=self.device)
        has_w = torch.zeros(len(usable), device=self.device)
        for i, (_, pref) in enumerate(usable):
            if pref.w0 is None or pref.w1 is None:
                continue
            w0, w1 = pref.w0, pref.w1
            if tau != 1.0 and pref.scores is not None:
                w0, w1 = (importance_weights(s, length, tau) for s in pref.scores)
            w[i, 0], w[i, 1] = torch.as_tensor(w0), torch.as_tensor(w1)
            has_w[i] = 1.0
        return w, has_w

    @torch.no_grad()
    def prob_second(self, inputs: torch.Tensor, chunk: int = 256) -> torch.Tensor:
        """Ensemble-mean Bradley-Terry probability that sigma^1 is preferred, for pairs ``[P, 2, L, ...]``."""
        out = []
        self.net.eval()
        for start in range(0, len(inputs), chunk):
            part = inputs[start : start + chunk]
            p, length = part.shape[0], part.shape[2]
            flat = part.reshape(p * 2 * length, *part.shape[3:])
            rewards = self.net(flat.unsqueeze(0).expand(self.members, *flat.shape)).view(self.members, p, 2, length)
            out.append(torch.softmax(rewards.sum(-1), dim=-1)[..., 1].mean(0))
        self.net.train()
        return torch.cat(out)

    def state_dict(self) -> dict:
        """Weights, optimiser and generator state."""
        return {
            "net": self.net.state_dict(),
            "optim": self.optim.state_dict(),
            "rng": self.rng.bit_generator.state,
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
        self.net.load_state_dict(state["net"])
        self.optim.load_state_dict(state["optim"])
        self.rng.bit_generator.state = state["rng"]
        self.updates = state["updates"]
