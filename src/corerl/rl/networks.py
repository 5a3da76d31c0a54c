"""Actor and fused critic-ensemble networks for SAC."""

from __future__ import annotations

import math

import torch
from torch import nn


def full_precision(layer: nn.Module, x: torch.Tensor, *args) -> torch.Tensor:
    """``layer(x, *args)`` in float32 even inside an autocast region.

    Used for the input layer (a position near 0.9 m has a resolution of 4 mm in bf16) and the output layer (a
    Q-value near 500 has a resolution of 2), so that only the hidden-to-hidden matmuls, most of the FLOPs, run in bf16.
    """
    if torch.is_autocast_enabled(x.device.type):
        with torch.autocast(x.device.type, enabled=False):
            return layer(x.float(), *args)
    return layer(x, *args)


class EnsembleLinear(nn.Module):
    """``members`` independent linear layers evaluated in one batched matmul: ``[E, B, in] -> [E, B, out]``."""

    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(members, 1, out_features))
        for member in range(members):  # nn.Linear's default init, per member
            nn.init.kaiming_uniform_(self.weight.data[member].T, a=math.sqrt(5))
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor, detach: bool = False) -> torch.Tensor:
        w, b = (self.weight.detach(), self.bias.detach()) if detach else (self.weight, self.bias)
        return torch.baddbmm(b, x, w)


class EnsembleMLP(nn.Module):
    """An ensemble of MLPs with ReLU hidden layers, all members in one forward pass."""

    def __init__(self, members: int, in_features: int, out_features: int, hidden_layers: int, hidden_units: int):
        super().__init__()
        sizes = [in_features] + [hidden_units] * hidden_layers + [out_features]
        self.members = members
        self.layers = nn.ModuleList(EnsembleLinear(members, a, b) for a, b in zip(sizes, sizes[1:], strict=False))

    def forward(self, x: torch.Tensor, detach: bool = False) -> torch.Tensor:
        """``x``: ``[B, in]`` (shared by all members) or ``[E, B, in]``. Returns ``[E, B, out]``.

        With ``detach`` the parameters take no gradient (the actor's loss must not train the critics).
        """
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.members, -1, -1)
        x = torch.relu(full_precision(self.layers[0], x, detach))
        for layer in self.layers[1:-1]:
            x = torch.relu(layer(x, detach))
        return full_precision(self.layers[-1], x, detach)


class TwinCritic(nn.Module):
    """Two Q-functions fused into one :class:`EnsembleMLP`: ``Q(s, a) -> [2, B]``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_layers: int, hidden_units: int) -> None:
        super().__init__()
        self.net = EnsembleMLP(2, obs_dim + act_dim, 1, hidden_layers, hidden_units)

    def forward(self, obs: torch.Tensor, act: torch.Tensor, detach: bool = False) -> torch.Tensor:
        return self.net(torch.cat([obs, act], dim=-1), detach).squeeze(-1)


class TanhGaussianActor(nn.Module):
    """Squashed Gaussian policy, written out by hand (no ``torch.distributions`` objects on the hot path)."""

    def __init__(
        self, obs_dim: int, act_dim: int, hidden_layers: int, hidden_units: int, log_std_min: float, log_std_max: float
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        size = obs_dim
        for _ in range(hidden_layers):
            layers += [nn.Linear(size, hidden_units), nn.ReLU()]
            size = hidden_units
        layers.append(nn.Linear(size, 2 * act_dim))
        self.net = nn.Sequential(*layers)
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max

    def _mean_log_std(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        hidden = full_precision(self.net[0], obs)
        for i in range(1, len(self.net) - 1):  # (slicing a Sequential builds a new module on every call)
            hidden = self.net[i](hidden)
        mean, log_std = full_precision(self.net[-1], hidden).chunk(2, dim=-1)
        log_std = torch.tanh(log_std)  # squash into [min, max] as BPref/PEBBLE
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (log_std + 1)
        return mean, log_std

    def sample(self, obs: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised action and its log-probability, given standard-normal ``noise`` of action shape."""
        mean, log_std = self._mean_log_std(obs)
        pre_tanh = mean + log_std.exp() * noise
        action = torch.tanh(pre_tanh)
        # log N(pre_tanh) - log|d tanh| with the numerically stable softplus form
        log_prob = -0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        log_prob = log_prob - 2.0 * (math.log(2.0) - pre_tanh - nn.functional.softplus(-2.0 * pre_tanh))
        return action, log_prob.sum(-1)

    def action(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """:meth:`sample`'s action without its log-probability (acting needs no more)."""
        mean, log_std = self._mean_log_std(obs)
        return torch.tanh(mean + log_std.exp() * noise)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """The mean action, squashed."""
        mean, _ = self._mean_log_std(obs)
        return torch.tanh(mean)
