"""SAC's float32 gradient step with hand-derived gradients: no autograd graph, fewer and larger matmuls.

The same losses as :meth:`corerl.rl.sac.SAC.reference_update` (``tests/test_rl.py`` checks one step against it, to
float tolerance), computed differently:

- the actor runs once over ``[next_obs; obs]`` (the target's next actions and the actor loss's actions share its
  weights), and the critics run once over ``[(obs, action); (obs, actor's action)]``: one matmul of 2B rows per layer
  instead of two of B;
- the observations' share of the critics' first layer is computed once for both halves of those rows;
- the backward pass is written out: weight gradients only from the rows whose loss trains those weights (the
  critic loss's rows for the critics, the actor loss's rows for the actor), input gradients only where a loss needs
  them (the critic's action columns for the actor loss, through the one critic each row's minimum chose), ReLU
  masks from the saved activations;
- the one-unit output layers (Q-values) are matrix-vector products, not width-1 matmuls;
- gradients go straight into the parameters' ``.grad`` buffers, which the (fused) Adam optimisers then step.

Derivatives used for the squashed Gaussian, with ``pre = mean + std * noise`` and ``a = tanh(pre)``:
``d log_prob / d pre = 2 a`` (the ``-2 (log 2 - pre - softplus(-2 pre))`` term), ``d log_prob / d log_std = -1``
directly and ``std * noise`` through ``pre``, and ``d log_std / d raw = (max - min) / 2 * (1 - tanh(raw)^2)``.
"""

from __future__ import annotations

import contextlib
import math

import torch
from torch import nn

_threshold_backward_out = torch.ops.aten.threshold_backward.grad_input
_UNTIMED = contextlib.nullcontext()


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
        self.clock = None
        """A :class:`~corerl.timing.WallSplit` that times each part of the step (``corerl bench profile``), or None."""

    def part(self, name: str) -> contextlib.AbstractContextManager:
        """Times ``name`` on :attr:`clock` when one is set."""
        return _UNTIMED if self.clock is None else self.clock(name)

    @torch.no_grad()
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

        with self.part("actor forward"):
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

        with self.part("target forward"):
            target_layers = list(sac.critic_target.net.layers)
            next_q = _ensemble_forward(torch.cat([batch.next_obs, next_action], -1), target_layers, ws, "target")[
                -1
            ].squeeze(-1)
            target_q = batch.reward + cfg.gamma * batch.not_done * (next_q.min(0).values - alpha * next_log_prob)

        with self.part("critic forward"):  # over [(obs, action); (obs, pi_action)]
            layers = list(critic.net.layers)
            c_acts = _critic_forward(batch.obs, torch.cat([batch.action, pi_action]), layers, ws)
            q_all = c_acts[-1].squeeze(-1)  # [E, 2B]
            q, q_pi_members = q_all[:, :b], q_all[:, b:]
            q_pi, chosen = q_pi_members.min(0)
            critic_loss = (q - target_q).square().mean(-1).sum()
            actor_loss = (alpha * pi_log_prob - q_pi).mean()
            entropy_gap = (-pi_log_prob - sac.target_entropy).mean()  # d alpha_loss / d log_alpha = alpha * this
            alpha_loss = alpha * entropy_gap

        with self.part("critic backward"):
            # d/dq: the critic loss on the first B rows; -1/B on the chosen member of each of the actor loss's rows
            d_action = _critic_backward(c_acts, layers, (2.0 / b) * (q - target_q), chosen, -1.0 / b, sac.obs_dim, ws)

        with self.part("actor backward"):  # through the squashed Gaussian of the actor loss's rows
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
            d = _threshold_backward_out(up, acts[i], 0, grad_input=up)  # in place: a smaller working set


def _ensemble_forward(
    x: torch.Tensor, layers, ws: _Workspace, tag: str, first: torch.Tensor | None = None
) -> list[torch.Tensor]:
    """``x`` ``[N, in]`` shared by the members; returns ``[x, relu(h1), ..., out]``, each ``[E, N, *]``. With
    ``first`` (``[E, N, in]``, one input per member) ``layers`` continue from it instead.

    A one-unit output layer (a Q-value) is one matrix-vector product per member: as a batched matmul with a
    width-1 right operand it runs at a tenth of the speed on a CPU.
    """
    members = layers[0].weight.shape[0]
    acts = [x.unsqueeze(0).expand(members, -1, -1) if first is None else first]
    offset = 0 if first is None else 1  # layers already applied (``first``: their output, [E, N, *])
    for i, layer in enumerate(layers):
        shape = (members, acts[0].shape[1], layer.weight.shape[2])
        out = ws(f"{tag}{i + offset}", shape, x)
        if shape[2] == 1:
            for e in range(members):
                torch.addmv(layer.bias[e, 0], acts[-1][e], layer.weight[e, :, 0], out=out[e, :, 0])
        else:
            torch.baddbmm(layer.bias, acts[-1], layer.weight, out=out)
        acts.append(out.relu_() if i < len(layers) - 1 else out)
    return acts


def _critic_forward(obs: torch.Tensor, actions: torch.Tensor, layers, ws: _Workspace) -> list[torch.Tensor]:
    """:func:`_ensemble_forward` over ``[(obs, actions[:B]); (obs, actions[B:])]``, the observations' part of the
    first layer computed once for both halves. ``acts[0]`` holds the first half's inputs only (all the backward uses).
    """
    members, b, n_obs = layers[0].weight.shape[0], len(obs), obs.shape[1]
    first = layers[0]
    x_obs = obs.unsqueeze(0).expand(members, -1, -1)
    width = first.weight.shape[2]
    h_obs = torch.baddbmm(first.bias, x_obs, first.weight[:, :n_obs], out=ws("critic_obs", (members, b, width), obs))
    h = torch.bmm(
        actions.unsqueeze(0).expand(members, -1, -1),
        first.weight[:, n_obs:],
        out=ws("critic0", (members, 2 * b, width), obs),
    )
    h.view(members, 2, b, width).add_(h_obs.unsqueeze(1)).relu_()
    x = torch.cat([obs, actions[:b]], -1).unsqueeze(0).expand(members, -1, -1)
    return [x, *_ensemble_forward(h[0], layers[1:], ws, "critic", first=h)]


def _critic_backward(acts, layers, d_q, chosen: torch.Tensor, d_chosen: float, obs_dim: int, ws: _Workspace):
    """Weight gradients of the critic loss, and the actor loss's gradient with respect to its actions.

    ``acts``: :func:`_critic_forward`'s ``[x, h1, ..., q]`` over ``2B`` rows (``x``: the first ``B``), the critic
    loss's first, then the actor loss's. ``d_q`` ``[E, B]``: the critic loss's gradient of each member's Q;
    ``chosen`` ``[B]``: the member whose Q is the minimum of each actor-loss row, ``d_chosen`` the actor loss's
    gradient of that Q. An actor-loss row is back-propagated through its chosen member only (through the other its
    gradient is 0), which leaves a quarter of the hidden layers' input-gradient FLOPs out. Returns ``[B, act_dim]``.
    """
    members, b = d_q.shape
    picks = [torch.nonzero(chosen == e).squeeze(1) for e in range(members)]  # actor-loss rows by chosen member
    d = d_q.unsqueeze(-1)  # [E, B, out] over the critic loss's rows
    d_pi: list[torch.Tensor | None] = [None] * members  # [k_e, out] over member e's actor-loss rows
    for i in range(len(layers) - 1, -1, -1):
        layer, h = layers[i], acts[i]
        if d.shape[2] == 1:  # a one-unit layer: matrix-vector products (see _ensemble_forward)
            for e in range(members):
                torch.mv(h[e, :b].t(), d[e, :, 0], out=layer.weight.grad[e, :, 0])
        else:
            torch.bmm(h[:, :b].transpose(1, 2), d, out=layer.weight.grad)
        torch.sum(d, 1, keepdim=True, out=layer.bias.grad)
        if not i:
            break
        shape = (members, b, layer.weight.shape[1])
        w_t = layer.weight.transpose(1, 2)
        up = ws(f"target{i - 1}", shape, d)  # the target forward's buffer of that shape, free by now
        if d.shape[2] == 1:  # the output layer: an outer product, not a matmul
            torch.mul(d, w_t, out=up)
        else:
            torch.bmm(d, w_t, out=up)
        d = _threshold_backward_out(up, h[:, :b], 0, grad_input=up)  # in place: a smaller working set
        picked_h, picked_up = ws(f"pick_h{i}", (b, shape[2]), d), ws(f"pick_up{i}", (b, shape[2]), d)
        start = 0  # the members' picked rows share one buffer: together they are the B actor-loss rows
        for e, rows in enumerate(picks):
            span = slice(start, start + len(rows))
            start += len(rows)
            h_e = torch.index_select(h[e, b:], 0, rows, out=picked_h[span])
            out = picked_up[span]
            if d_pi[e] is None:  # the output layer: every picked row's gradient is d_chosen
                torch.mul(w_t[e].expand(len(rows), -1), d_chosen, out=out)
            else:
                torch.mm(d_pi[e], w_t[e], out=out)  # (d_pi[e]: the layer above's buffer)
            d_pi[e] = _threshold_backward_out(out, h_e, 0, grad_input=out)
    d_action = torch.zeros(b, layers[0].weight.shape[1] - obs_dim, dtype=d_q.dtype, device=d_q.device)
    for e, rows in enumerate(picks):
        d_action.index_add_(0, rows, d_pi[e] @ layers[0].weight[e, obs_dim:].t())
    return d_action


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
