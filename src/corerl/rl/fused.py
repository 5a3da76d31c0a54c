"""SAC's float32 gradient step with hand-derived gradients: no autograd graph, fewer and larger matmuls.

The same losses as :meth:`corerl.rl.sac.SAC.reference_update` (``tests/test_rl.py`` checks one step against it, to
float tolerance), computed differently:

- the actor runs once over ``[next_obs; obs]`` (the target's next actions and the actor loss's actions share its
  weights), and the critics run once over ``[(obs, action); (obs, actor's action)]``: one matmul of 2B rows per layer
  instead of two of B;
- the backward pass is written out: weight gradients only from the rows whose loss trains those weights (the
  critic loss's rows for the critics, the actor loss's rows for the actor), input gradients only where a loss needs
  them (the critic's action columns for the actor loss), ReLU masks from the saved activations;
- gradients go straight into the parameters' ``.grad`` buffers, which the (fused) Adam optimisers then step.

Derivatives used for the squashed Gaussian, with ``pre = mean + std * noise`` and ``a = tanh(pre)``:
``d log_prob / d pre = 2 a`` (the ``-2 (log 2 - pre - softplus(-2 pre))`` term), ``d log_prob / d log_std = -1``
directly and ``std * noise`` through ``pre``, and ``d log_std / d raw = (max - min) / 2 * (1 - tanh(raw)^2)``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

_threshold_backward_out = torch.ops.aten.threshold_backward.grad_input


def _grads(module: nn.Module) -> None:
    for p in module.parameters():
        if p.grad is None:
            p.grad = torch.zeros_like(p)


class FusedUpdate:
    """The gradients of one SAC step, written into the parameters' ``.grad`` (float32, any device).

    Args:
        sac: The agent (:class:`~corerl.rl.sac.SAC`) whose actor, critics and temperature it differentiates.
    """

    def __init__(self, sac) -> None:
        self.sac = sac
        self.ws = _Workspace()

    def gradients(self, batch, noise_next: torch.Tensor, noise: torch.Tensor) -> dict[str, torch.Tensor]:
        """Fill every ``.grad`` of actor, critics and ``log_alpha``; returns the losses and statistics."""
        sac, cfg, ws = self.sac, self.sac.config, self.ws
        actor, critic = sac.actor, sac.critic
        for module in (actor, critic):
            _grads(module)
        if sac.log_alpha.grad is None:
            sac.log_alpha.grad = torch.zeros_like(sac.log_alpha)
        b = batch.obs.shape[0]
        alpha = sac.log_alpha.detach().exp()

        with torch.no_grad():
            # actor over [next_obs; obs]: the target's next actions, then the actor loss's actions
            linears = [m for m in actor.net if isinstance(m, nn.Linear)]
            acts = _mlp_forward(torch.cat([batch.next_obs, batch.obs]), linears, ws, "actor")
            out = acts[-1]
            mean, raw = out[:, : sac.act_dim], out[:, sac.act_dim :]
            t = torch.tanh(raw)
            half_range = 0.5 * (actor.log_std_max - actor.log_std_min)
            log_std = actor.log_std_min + half_range * (t + 1)
            std = log_std.exp()
            eps = torch.cat([noise_next, noise])
            pre = mean + std * eps
            action = torch.tanh(pre)
            log_prob_terms = -0.5 * eps.square() - log_std - 0.5 * math.log(2 * math.pi)
            log_prob_terms -= 2.0 * (math.log(2.0) - pre - nn.functional.softplus(-2.0 * pre))
            log_prob = log_prob_terms.sum(-1)
            next_action, next_log_prob = action[:b], log_prob[:b]
            pi_action, pi_log_prob = action[b:], log_prob[b:]

            # target
            target_layers = list(sac.critic_target.net.layers)
            next_q = _ensemble_forward(torch.cat([batch.next_obs, next_action], -1), target_layers, ws, "target")[
                -1
            ].squeeze(-1)
            target_q = batch.reward + cfg.gamma * batch.not_done * (next_q.min(0).values - alpha * next_log_prob)

            # critics over [(obs, action); (obs, pi_action)]
            layers = list(critic.net.layers)
            x = torch.cat([torch.cat([batch.obs, batch.action], -1), torch.cat([batch.obs, pi_action], -1)])
            c_acts = _ensemble_forward(x, layers, ws, "critic")
            q_all = c_acts[-1].squeeze(-1)  # [E, 2B]
            q, q_pi_members = q_all[:, :b], q_all[:, b:]
            q_pi, chosen = q_pi_members.min(0)
            critic_loss = (q - target_q).square().mean(-1).sum()
            actor_loss = (alpha * pi_log_prob - q_pi).mean()
            entropy_gap = (-pi_log_prob - sac.target_entropy).mean()  # d alpha_loss / d log_alpha = alpha * this
            alpha_loss = alpha * entropy_gap

            # d/d q_all: the critic loss on the first B rows, -1/B on the chosen member of the actor loss's rows
            dq = torch.zeros_like(q_all)
            dq[:, :b] = (2.0 / b) * (q - target_q)
            dq[:, b:].scatter_(0, chosen.unsqueeze(0), -1.0 / b)
            d_action = _ensemble_backward(c_acts, layers, dq.unsqueeze(-1), b, sac.obs_dim, ws)  # [B, act]

            # through the squashed Gaussian of the actor loss's rows
            a, p_std, p_eps, p_t = pi_action, std[b:], eps[b:], t[b:]
            g_pre = d_action * (1 - a.square()) + (2.0 * alpha / b) * a
            g_mean = g_pre
            g_log_std = g_pre * p_std * p_eps - alpha / b
            g_raw = g_log_std * half_range * (1 - p_t.square())
            _mlp_backward([h[b:] for h in acts], linears, torch.cat([g_mean, g_raw], -1), ws)

            sac.log_alpha.grad.copy_(alpha * entropy_gap)
        return {
            "critic_loss": critic_loss,
            "actor_loss": actor_loss,
            "alpha_loss": alpha_loss,
            "alpha": alpha,
            "entropy": -pi_log_prob.mean(),
            "q": q.mean(),
        }


class _Workspace:
    """Output buffers of the large intermediate tensors, kept from one update to the next.

    Allocating them afresh each update costs a few thousand page faults per update (the allocator hands the
    memory back to the system between updates), several milliseconds on a CPU.
    """

    def __init__(self) -> None:
        self._buffers: dict[str, torch.Tensor] = {}

    def __call__(self, name: str, shape: tuple[int, ...], like: torch.Tensor) -> torch.Tensor:
        buf = self._buffers.get(name)
        if buf is None or buf.shape != shape or buf.dtype != like.dtype or buf.device != like.device:
            buf = self._buffers[name] = torch.empty(shape, dtype=like.dtype, device=like.device)
        return buf


def _mlp_forward(x: torch.Tensor, linears: list[nn.Linear], ws: _Workspace, tag: str) -> list[torch.Tensor]:
    """Inputs of every layer and the output: ``[x, relu(h1), ..., out]``."""
    acts = [x]
    for i, layer in enumerate(linears):
        h = torch.addmm(layer.bias, acts[-1], layer.weight.t(), out=ws(f"{tag}{i}", (len(x), layer.out_features), x))
        acts.append(h.relu_() if i < len(linears) - 1 else h)
    return acts


def _mlp_backward(acts: list[torch.Tensor], linears: list[nn.Linear], d: torch.Tensor, ws: _Workspace) -> None:
    """Weight and bias gradients of ``linears`` for output gradient ``d`` (rows of ``acts``); no input gradient."""
    for i in range(len(linears) - 1, -1, -1):
        layer = linears[i]
        torch.mm(d.t(), acts[i], out=layer.weight.grad)
        torch.sum(d, 0, out=layer.bias.grad)
        if i:
            up = torch.mm(d, layer.weight, out=ws(f"actor_up{i}", (len(d), layer.in_features), d))
            d = _threshold_backward_out(up, acts[i], 0, grad_input=ws(f"actor_d{i}", up.shape, d))


def _ensemble_forward(x: torch.Tensor, layers, ws: _Workspace, tag: str) -> list[torch.Tensor]:
    """``x`` ``[N, in]`` shared by the members; returns ``[x, relu(h1), ..., out]``, each ``[E, N, *]``."""
    members = layers[0].weight.shape[0]
    acts = [x.unsqueeze(0).expand(members, -1, -1)]
    for i, layer in enumerate(layers):
        shape = (members, len(x), layer.weight.shape[2])
        h = torch.baddbmm(layer.bias, acts[-1], layer.weight, out=ws(f"{tag}{i}", shape, x))
        acts.append(h.relu_() if i < len(layers) - 1 else h)
    return acts


def _ensemble_backward(acts, layers, d: torch.Tensor, rows: int, obs_dim: int, ws: _Workspace) -> torch.Tensor:
    """Weight gradients from the first ``rows`` rows, and the gradient of the later rows' action inputs.

    ``d``: ``[E, N, 1]``, the gradient of the output. Returns ``[N - rows, act_dim]``, summed over members.
    """
    for i in range(len(layers) - 1, -1, -1):
        layer = layers[i]
        torch.bmm(acts[i][:, :rows].transpose(1, 2), d[:, :rows], out=layer.weight.grad)
        torch.sum(d[:, :rows], 1, keepdim=True, out=layer.bias.grad)
        if i:
            shape = (d.shape[0], d.shape[1], layer.weight.shape[1])
            if d.shape[2] == 1:  # the output layer: an outer product, not a matmul
                up = torch.mul(d, layer.weight.transpose(1, 2), out=ws(f"critic_up{i}", shape, d))
            else:
                up = torch.bmm(d, layer.weight.transpose(1, 2), out=ws(f"critic_up{i}", shape, d))
            d = _threshold_backward_out(up, acts[i], 0, grad_input=ws(f"critic_d{i}", shape, d))
    return torch.bmm(d[:, rows:], layers[0].weight[:, obs_dim:].transpose(1, 2)).sum(0)


def adam_step(optimizers: list[torch.optim.Optimizer]) -> None:
    """``step()`` of fused Adam optimisers, those with equal settings in one kernel call and without the
    optimiser's per-call bookkeeping; the same arithmetic and state (``torch.optim.Adam(fused=True)``'s kernel).

    An optimiser not yet stepped (no state), or one that is not a plain fused Adam, takes its own ``step()``.
    """
    batches: dict[tuple, list[list[torch.Tensor]]] = {}
    for optim in optimizers:
        group = optim.param_groups[0] if len(optim.param_groups) == 1 else None
        params = [] if group is None else [p for p in group["params"] if p.grad is not None]
        plain = group is not None and group.get("fused") and not group["amsgrad"] and not group["maximize"]
        plain = plain and not group.get("decoupled_weight_decay")
        states = [optim.state.get(p) for p in params]
        if not plain or not params or not all(s and "exp_avg" in s for s in states):
            optim.step()
            continue
        key = (float(group["lr"]), *group["betas"], group["weight_decay"], group["eps"])
        lists = batches.setdefault(key, [[], [], [], [], []])
        for p, state in zip(params, states, strict=True):
            values = (p, p.grad, state["exp_avg"], state["exp_avg_sq"], state["step"])
            for out, value in zip(lists, values, strict=True):
                out.append(value)
    for (lr, beta1, beta2, weight_decay, eps), (params, grads, avgs, sqs, steps) in batches.items():
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(
            params, grads, avgs, sqs, [], steps, amsgrad=False, lr=lr, beta1=beta1, beta2=beta2,
            weight_decay=weight_decay, eps=eps, maximize=False, grad_scale=None, found_inf=None,
        )  # fmt: skip
