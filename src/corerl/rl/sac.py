"""Soft Actor-Critic with fused twin critics, one backward pass and no host synchronisation per update."""

from __future__ import annotations

import contextlib
import copy

import torch

from corerl.config import SACConfig
from corerl.machine import cpu_has_amx
from corerl.rl.buffer import Batch
from corerl.rl.fused import FusedUpdate, adam_step
from corerl.rl.networks import TanhGaussianActor, TwinCritic


def _adam(params, lr: float) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, betas=(0.9, 0.999), fused=True)
    except (RuntimeError, TypeError):  # fused kernels missing for this device/build
        return torch.optim.Adam(params, lr=lr, betas=(0.9, 0.999), foreach=True)


def autocast_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of ``SACConfig.precision`` on ``device``, or None for plain float32."""
    if precision == "float32":
        return None
    if precision == "auto":
        fast = cpu_has_amx() if device.type == "cpu" else device.type == "cuda" and torch.cuda.is_bf16_supported()
        return torch.bfloat16 if fast else None
    return torch.bfloat16


class SAC:
    """SAC agent (Haarnoja et al.) with learned temperature, target entropy ``-|A|``.

    Args:
        obs_dim: Observation size.
        act_dim: Action size (actions in [-1, 1]).
        config: Hyper-parameters.
        device: torch device of all parameters.
        generator: Source of the policy's sampling noise (part of the run's seeded state).
    """

    def __init__(
        self, obs_dim: int, act_dim: int, config: SACConfig, device: torch.device, generator: torch.Generator
    ) -> None:
        self.config = config
        self.device = device
        self.generator = generator
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.actor = TanhGaussianActor(
            obs_dim, act_dim, config.hidden_layers, config.hidden_units, config.log_std_min, config.log_std_max
        ).to(device)
        self.critic = TwinCritic(obs_dim, act_dim, config.hidden_layers, config.hidden_units).to(device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor(
            float(torch.tensor(config.init_temperature).log()), device=device, requires_grad=True
        )
        self.target_entropy = -float(act_dim)
        self.actor_optim = _adam(self.actor.parameters(), config.lr)
        self.critic_optim = _adam(self.critic.parameters(), config.lr)
        self.alpha_optim = _adam([self.log_alpha], config.alpha_lr)
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        self.updates = 0
        self.autocast_dtype = autocast_dtype(config.precision, device)
        self._fused = FusedUpdate(self)

    def _autocast(self) -> contextlib.AbstractContextManager:
        if self.autocast_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.autocast_dtype)

    def reset_critic(self, seed: int) -> None:
        """Fresh critics initialised from ``seed``, their targets and optimiser (PEBBLE, after pre-training)."""
        cfg = self.config
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.critic = TwinCritic(self.obs_dim, self.act_dim, cfg.hidden_layers, cfg.hidden_units).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.critic_optim = _adam(self.critic.parameters(), cfg.lr)
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())

    def _noise(self, shape: tuple[int, ...]) -> torch.Tensor:
        return torch.randn(shape, generator=self.generator, device=self.device)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Action(s) for observation(s) ``[..., obs_dim]``."""
        if deterministic:
            return self.actor.deterministic(obs)
        return self.actor.action(obs, self._noise((*obs.shape[:-1], self.act_dim)))

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """One gradient step on critics, actor and temperature. Returns detached scalar tensors (no sync).

        In float32 with ``sac.update fused`` (the default) the gradients are hand-derived (:mod:`corerl.rl.fused`);
        otherwise autograd computes them (:meth:`reference_update`). Both draw the same noise in the same order.
        """
        if self.autocast_dtype is not None or self.config.update != "fused":
            return self.reference_update(batch)
        noise_next, noise = self._noise(batch.action.shape), self._noise(batch.action.shape)
        stats = self._fused.gradients(batch, noise_next, noise)
        with self._fused.part("adam"):
            adam_step([self.critic_optim, self.actor_optim, self.alpha_optim])
        with self._fused.part("target update"):
            self._after_step()
        return {k: stats[k] for k in ("critic_loss", "actor_loss", "alpha", "entropy", "q")}

    def _after_step(self) -> None:
        self.updates += 1
        if self.updates % self.config.target_update_every == 0:
            with torch.no_grad():
                torch._foreach_lerp_(self._target_params, self._critic_params, self.config.tau)

    def reference_update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """:meth:`update` through autograd (the reference the fused path is tested against; bfloat16 autocast)."""
        cfg = self.config
        alpha = self.log_alpha.exp().detach()
        with self._autocast():
            with torch.no_grad():
                next_action, next_log_prob = self.actor.sample(batch.next_obs, self._noise(batch.action.shape))
                next_q = self.critic_target(batch.next_obs, next_action).min(0).values - alpha * next_log_prob
                target_q = batch.reward + cfg.gamma * batch.not_done * next_q
            q = self.critic(batch.obs, batch.action)
            critic_loss = (q - target_q).pow(2).mean(-1).sum()

            action, log_prob = self.actor.sample(batch.obs, self._noise(batch.action.shape))
            q_pi = self.critic(batch.obs, action, detach=True).min(0).values
            actor_loss = (alpha * log_prob - q_pi).mean()
            alpha_loss = (self.log_alpha.exp() * (-log_prob.detach() - self.target_entropy)).mean()

        for optim in (self.critic_optim, self.actor_optim, self.alpha_optim):
            optim.zero_grad(set_to_none=True)
        (critic_loss + actor_loss + alpha_loss).backward()
        for optim in (self.critic_optim, self.actor_optim, self.alpha_optim):
            optim.step()

        self._after_step()
        return {
            "critic_loss": critic_loss.detach(),
            "actor_loss": actor_loss.detach(),
            "alpha": alpha,
            "entropy": -log_prob.detach().mean(),
            "q": q.detach().mean(),
        }

    def state_dict(self) -> dict:
        """Everything needed to continue training exactly."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_optim": self.actor_optim.state_dict(),
            "critic_optim": self.critic_optim.state_dict(),
            "alpha_optim": self.alpha_optim.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_optim.load_state_dict(state["actor_optim"])
        self.critic_optim.load_state_dict(state["critic_optim"])
        self.alpha_optim.load_state_dict(state["alpha_optim"])
        self.updates = state["updates"]
