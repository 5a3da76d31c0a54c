import copy
import dataclasses
import io

import numpy as np
import pytest
import torch

from corerl.config import SACConfig
from corerl.rl.buffer import ReplayBuffer
from corerl.rl.networks import EnsembleMLP, TanhGaussianActor
from corerl.rl.sac import SAC

CPU = torch.device("cpu")


def _buffer(capacity=10, names=("env_dense", "formal")):
    return ReplayBuffer(capacity, 3, 2, names, CPU, torch.Generator().manual_seed(0))


def _fill(buf, n):
    for i in range(n):
        buf.add(np.full(3, i), np.zeros(2), np.full(3, i + 1), False, {"env_dense": float(i), "formal": 0.0}, 0)


def test_relabel_covers_the_wrapped_ring():
    buf = _buffer(capacity=10)
    _fill(buf, 25)  # wrapped twice; slots hold transitions 20..24 then 15..19
    assert buf.size == 10 and buf.pos == 5
    buf.relabel("formal", lambda idx: buf.obs[idx, 0] * 2.0)
    formal = buf.rewards[:, buf.reward_index("formal")]
    np.testing.assert_array_equal(formal.numpy(), buf.obs[:, 0].numpy() * 2.0)
    assert set(buf.obs[:, 0].tolist()) == set(range(15, 25))


def test_sample_sums_weighted_components():
    buf = _buffer()
    _fill(buf, 10)
    buf.relabel("formal", lambda idx: torch.ones(len(idx)))
    batch = buf.sample(64, torch.tensor([1.0, 0.5]))
    np.testing.assert_allclose(batch.reward.numpy(), batch.obs[:, 0].numpy() + 0.5)
    assert batch.obs.shape == (64, 3) and batch.not_done.shape == (64,)
    with pytest.raises(KeyError, match="stored: env_dense, formal"):
        buf.reward_index("residual")


def test_buffer_state_round_trip():
    buf = _buffer(capacity=8)
    _fill(buf, 11)
    other = _buffer(capacity=8)
    other.load_state_dict(buf.state_dict())
    assert (other.pos, other.size) == (buf.pos, buf.size)
    assert torch.equal(other.rewards, buf.rewards) and torch.equal(other.next_obs, buf.next_obs)


def test_a_saved_buffer_holds_only_its_filled_part():
    frames = (48, 48, 3)
    buf = ReplayBuffer(10_000, 3, 2, ("env_dense",), CPU, torch.Generator().manual_seed(0), frame_shape=frames)
    for i in range(100):
        frame = np.full(frames, i, dtype=np.uint8)
        buf.add(np.zeros(3), np.zeros(2), np.zeros(3), False, {"env_dense": 0.0}, 0, frame=frame)
    out = io.BytesIO()
    torch.save(buf.state_dict(), out)
    per_step = 48 * 48 * 3 + 4 * (3 + 3 + 2 + 1 + 1) + 8 + 4  # frame, floats, episode, progress
    assert out.tell() < 100 * per_step + 50_000  # not the 10,000-step capacity (69 MB of frames)
    other = ReplayBuffer(10_000, 3, 2, ("env_dense",), CPU, torch.Generator().manual_seed(0), frame_shape=frames)
    other.load_state_dict(torch.load(io.BytesIO(out.getvalue()), weights_only=False))
    assert other.size == 100 and int(other.frames[99, 0, 0, 0]) == 99 and int(other.frames[100].sum()) == 0


def test_ensemble_matches_a_loop_over_members():
    net = EnsembleMLP(3, 5, 2, hidden_layers=2, hidden_units=16)
    x = torch.randn(7, 5)
    out = net(x)
    assert out.shape == (3, 7, 2)
    for m in range(3):
        h = x
        for i, layer in enumerate(net.layers):
            h = h @ layer.weight[m] + layer.bias[m]
            h = torch.relu(h) if i < len(net.layers) - 1 else h
        torch.testing.assert_close(out[m], h)


def _sac(**kw):
    return SAC(6, 2, SACConfig(hidden_units=32, batch_size=16, **kw), CPU, torch.Generator().manual_seed(0))


def _batch(sac, n=16):
    buf = ReplayBuffer(64, 6, 2, ("env_dense",), CPU, torch.Generator().manual_seed(1))
    rng = np.random.default_rng(0)
    for _ in range(64):
        buf.add(rng.normal(size=6), rng.uniform(-1, 1, 2), rng.normal(size=6), False, {"env_dense": 1.0}, 0)
    return buf.sample(n, torch.ones(1))


def _batch_with_terminals(n=16, every=3):
    """A sampled batch in which the transitions stored with ``i % every == 0`` ended their episode (terminated)."""
    buf = ReplayBuffer(64, 6, 2, ("env_dense",), CPU, torch.Generator().manual_seed(1))
    rng = np.random.default_rng(0)
    terminated = np.arange(64) % every == 0
    for i in range(64):
        reward = {"env_dense": float(rng.normal())}
        buf.add(rng.normal(size=6), rng.uniform(-1, 1, 2), rng.normal(size=6), bool(terminated[i]), reward, 0)
    batch = buf.sample(n, torch.ones(1))
    return batch, torch.as_tensor(terminated)[batch.index]


def _update_noise(sac, batch):
    """The two noise draws SAC.update makes (next actions, then current actions), from a copy of its generator."""
    generator = torch.Generator().manual_seed(0)
    generator.set_state(sac.generator.get_state())
    return [torch.randn(batch.action.shape, generator=generator) for _ in range(2)]


def _expected_losses(sac, batch, gamma, use_not_done=True):
    """The SAC losses written out from copies of the networks, before SAC.update touches them.

    Returns ``(critic_loss, actor_loss, critic_grads, actor_grads)``.
    """
    actor, critic, target = (copy.deepcopy(m) for m in (sac.actor, sac.critic, sac.critic_target))
    alpha = float(sac.log_alpha.exp())
    next_noise, noise = _update_noise(sac, batch)
    with torch.no_grad():
        next_action, next_log_prob = actor.sample(batch.next_obs, next_noise)
        q1_next, q2_next = target(batch.next_obs, next_action)
        not_done = batch.not_done if use_not_done else torch.ones_like(batch.not_done)
        y = batch.reward + gamma * not_done * (torch.minimum(q1_next, q2_next) - alpha * next_log_prob)
    q1, q2 = critic(batch.obs, batch.action)
    critic_loss = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
    critic_grads = torch.autograd.grad(critic_loss, list(critic.parameters()))
    action, log_prob = actor.sample(batch.obs, noise)
    q1_pi, q2_pi = critic(batch.obs, action)
    actor_loss = (alpha * log_prob - torch.minimum(q1_pi, q2_pi)).mean()
    actor_grads = torch.autograd.grad(actor_loss, list(actor.parameters()))
    return float(critic_loss), float(actor_loss), critic_grads, actor_grads


def _first_adam_step(grad, lr):
    return -lr * grad / (grad.abs() + 1e-8)  # Adam's bias-corrected first step


def test_update_trains_the_actor_on_its_loss_and_the_critics_on_theirs_only():
    sac = _sac(precision="float32")
    batch, _ = _batch_with_terminals()
    critic_loss, actor_loss, critic_grads, actor_grads = _expected_losses(sac, batch, sac.config.gamma)
    actor0 = [p.detach().clone() for p in sac.actor.parameters()]
    critic0 = [p.detach().clone() for p in sac.critic.parameters()]
    out = sac.update(batch)
    assert float(out["actor_loss"]) == pytest.approx(actor_loss, rel=1e-5, abs=1e-6)
    assert float(out["critic_loss"]) == pytest.approx(critic_loss, rel=1e-5, abs=1e-6)
    lr = sac.config.lr
    for before, after, grad in zip(actor0, sac.actor.parameters(), actor_grads, strict=True):
        torch.testing.assert_close(after.detach() - before, _first_adam_step(grad, lr), atol=lr * 1e-3, rtol=0)
    # the critics moved by their own loss's gradient alone: the actor loss (through the critics) did not train them
    for before, after, grad in zip(critic0, sac.critic.parameters(), critic_grads, strict=True):
        torch.testing.assert_close(after.detach() - before, _first_adam_step(grad, lr), atol=lr * 1e-3, rtol=0)


def test_targets_follow_the_critics_by_tau_every_second_step():
    """Polyak targets: untouched after update 1, ``target + tau * (critic - target)`` after update 2 (with
    ``target_update_every`` 2), from the critics as they are after that update."""
    sac = _sac(tau=0.25)
    batch = _batch(sac)
    target0 = [p.clone() for p in sac.critic_target.parameters()]
    out = sac.update(batch)
    assert all(isinstance(v, torch.Tensor) and v.dim() == 0 for v in out.values())
    assert all(torch.equal(a, b) for a, b in zip(target0, sac.critic_target.parameters(), strict=True))
    sac.update(batch)
    for before, after, critic in zip(target0, sac.critic_target.parameters(), sac.critic.parameters(), strict=True):
        torch.testing.assert_close(after, before + 0.25 * (critic.detach() - before), rtol=0, atol=1e-6)


@pytest.mark.parametrize("update", ["fused", "autograd"])
def test_the_temperature_steps_towards_an_entropy_of_minus_the_action_size(update):
    """The update uses and reports ``exp(log_alpha)`` from before it; its first Adam step moves ``log_alpha`` by
    ``alpha_lr`` towards an entropy of -2 (SAC's target for a 2-d action): down when the policy's entropy is above
    it, up when below. The policy's spread is pinned (log_std bounds equal) on either side of -2."""
    seen = {}
    for log_std in (-2.0, -2.9):
        sac = _sac(init_temperature=0.3, log_std_min=log_std, log_std_max=log_std, update=update)
        out = sac.update(_batch(sac))
        assert float(out["alpha"]) == pytest.approx(0.3)
        entropy, step = float(out["entropy"]), float(sac.log_alpha) - np.log(0.3)
        seen[entropy > -2.0] = step
        assert step == pytest.approx(-sac.config.alpha_lr if entropy > -2.0 else sac.config.alpha_lr, abs=1e-7)
    assert set(seen) == {True, False}  # one policy above the target entropy, one below


def test_critic_target_discounts_by_gamma_and_stops_at_termination():
    sac = _sac(gamma=0.5, precision="float32")
    batch, terminated = _batch_with_terminals()
    assert 0 < int(terminated.sum()) < len(terminated)  # both kinds in the batch
    torch.testing.assert_close(batch.not_done, (~terminated).float())  # only termination zeroes not_done
    expected, _, _, _ = _expected_losses(sac, batch, gamma=0.5)
    wrong_gamma, _, _, _ = _expected_losses(sac, batch, gamma=0.99)
    no_termination, _, _, _ = _expected_losses(sac, batch, gamma=0.5, use_not_done=False)
    reported = float(sac.update(batch)["critic_loss"])
    assert reported == pytest.approx(expected, rel=1e-5, abs=1e-6)
    # the check can tell: the default gamma, or bootstrapping past a termination, give other losses
    assert abs(wrong_gamma - expected) > 1e-3 and abs(no_termination - expected) > 1e-3


def test_tanh_gaussian_log_prob_matches_torch_distributions():
    sac = _sac()
    obs, noise = torch.randn(5, 6), torch.randn(5, 2)
    action, log_prob = sac.actor.sample(obs, noise)
    mean, log_std = sac.actor._mean_log_std(obs)
    base = torch.distributions.Normal(mean, log_std.exp())
    pre = mean + log_std.exp() * noise
    expected = (base.log_prob(pre) - torch.log1p(-torch.tanh(pre).pow(2) + 1e-12)).sum(-1)
    torch.testing.assert_close(log_prob, expected, atol=1e-4, rtol=1e-4)
    assert torch.all(action.abs() < 1)


def test_precision_choice_maps_to_an_autocast_dtype(monkeypatch):
    from corerl.rl import sac as sac_module

    assert sac_module.autocast_dtype("float32", CPU) is None
    assert sac_module.autocast_dtype("bfloat16", CPU) is torch.bfloat16
    monkeypatch.setattr(sac_module, "cpu_has_amx", lambda: False)
    assert sac_module.autocast_dtype("auto", CPU) is None
    monkeypatch.setattr(sac_module, "cpu_has_amx", lambda: True)
    assert sac_module.autocast_dtype("auto", CPU) is torch.bfloat16


def test_bfloat16_update_keeps_float32_outputs_and_tracks_the_float32_update():
    fp32, bf16 = _sac(), _sac(precision="bfloat16")
    bf16.actor.load_state_dict(fp32.actor.state_dict())
    bf16.critic.load_state_dict(fp32.critic.state_dict())
    bf16.critic_target.load_state_dict(fp32.critic_target.state_dict())
    batch = _batch(fp32)
    seen = {"critic": [], "actor": []}
    for name, layers in (("critic", bf16.critic.net.layers), ("actor", bf16.actor.net[::2])):
        for layer in layers:
            layer.register_forward_hook(lambda m, i, o, name=name: seen[name].append(o.dtype))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        q = bf16.critic(batch.obs, batch.action)
        mean, log_std = bf16.actor._mean_log_std(batch.obs)
    assert q.dtype == mean.dtype == log_std.dtype == torch.float32
    # input and output layers in full precision, the hidden-to-hidden matmul in bf16
    assert seen["critic"] == seen["actor"] == [torch.float32, torch.bfloat16, torch.float32]
    q32 = fp32.critic(batch.obs, batch.action)
    assert (q - q32).abs().max() < 0.02 * q32.abs().max() + 1e-3
    before = [p.clone() for p in fp32.critic.parameters()]
    out32, out16 = fp32.update(batch), bf16.update(batch)
    assert all(v.dtype == torch.float32 and torch.isfinite(v) for v in out16.values())
    assert all(p.dtype == torch.float32 for p in bf16.critic.parameters())
    for b, p32, p16 in zip(before, fp32.critic.parameters(), bf16.critic.parameters(), strict=True):
        step32, step16 = p32 - b, p16 - b
        # Adam's first step is lr * sign(grad) where the gradient is clear; bf16 must move the same way
        agree = (torch.sign(step32) == torch.sign(step16)).float().mean()
        assert agree > 0.9
    assert float(out16["critic_loss"]) == pytest.approx(float(out32["critic_loss"]), rel=0.05)


@pytest.mark.parametrize("layers, units", [(2, 64), (3, 48)])
def test_fused_gradients_equal_autograd_on_the_same_batch_and_noise(layers, units):
    """The hand-derived float32 step (corerl.rl.fused) against autograd through the same networks."""
    fused = SAC(6, 2, SACConfig(hidden_layers=layers, hidden_units=units), CPU, torch.Generator().manual_seed(0))
    fused.log_alpha.data.fill_(-1.0)  # alpha 0.37: the entropy terms weigh in the gradients
    reference = copy.deepcopy(fused)
    batch, _ = _batch_with_terminals(n=32)
    noise = _update_noise(fused, batch)
    stats = fused._fused.gradients(batch, *noise)

    alpha = reference.log_alpha.exp().detach()
    with torch.no_grad():
        next_action, next_log_prob = reference.actor.sample(batch.next_obs, noise[0])
        next_q = reference.critic_target(batch.next_obs, next_action).min(0).values - alpha * next_log_prob
        target = batch.reward + reference.config.gamma * batch.not_done * next_q
    critic_loss = (reference.critic(batch.obs, batch.action) - target).pow(2).mean(-1).sum()
    action, log_prob = reference.actor.sample(batch.obs, noise[1])
    actor_loss = (alpha * log_prob - reference.critic(batch.obs, action, detach=True).min(0).values).mean()
    alpha_loss = (reference.log_alpha.exp() * (-log_prob.detach() - reference.target_entropy)).mean()
    (critic_loss + actor_loss + alpha_loss).backward()

    assert float(stats["critic_loss"]) == pytest.approx(float(critic_loss), rel=1e-5)
    assert float(stats["actor_loss"]) == pytest.approx(float(actor_loss), rel=1e-5, abs=1e-6)
    for name in ("actor", "critic"):
        pairs = zip(getattr(fused, name).parameters(), getattr(reference, name).parameters(), strict=True)
        for ours, theirs in pairs:
            assert theirs.grad.abs().max() > 0
            torch.testing.assert_close(ours.grad, theirs.grad, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(fused.log_alpha.grad, reference.log_alpha.grad, rtol=1e-5, atol=1e-7)
    assert all(p.grad is None for p in fused.critic_target.parameters())


def test_fused_and_autograd_updates_stay_together_over_many_steps():
    runs = {"fused": _sac()}
    runs["autograd"] = copy.deepcopy(runs["fused"])
    runs["autograd"].config = dataclasses.replace(runs["autograd"].config, update="autograd")
    batch = _batch(runs["fused"])
    for _ in range(50):
        out = {p: sac.update(batch) for p, sac in runs.items()}
    assert float(out["fused"]["critic_loss"]) == pytest.approx(float(out["autograd"]["critic_loss"]), rel=1e-3)
    for ours, theirs in zip(runs["fused"].actor.parameters(), runs["autograd"].actor.parameters(), strict=True):
        torch.testing.assert_close(ours, theirs, rtol=1e-3, atol=1e-5)


def test_float32_updates_take_the_fused_path_and_bfloat16_the_autograd_one(monkeypatch):
    calls = []
    monkeypatch.setattr(SAC, "reference_update", lambda self, batch: calls.append(self.config.precision) or {})
    for precision in ("float32", "bfloat16"):
        sac = _sac(precision=precision)
        sac.update(_batch(sac))
    assert calls == ["bfloat16"]


def test_the_wall_split_counts_nested_parts_once():
    import time

    from corerl.timing import WallSplit

    split = WallSplit()
    with split("events"):
        time.sleep(0.02)
        with split("relabel"):
            time.sleep(0.03)
    parts = split.split(wall_s=0.1)
    assert parts["relabel"] == pytest.approx(0.03, abs=0.01) and parts["events"] == pytest.approx(0.02, abs=0.01)
    assert sum(parts.values()) == pytest.approx(0.1, abs=0.011)  # "other" is the rest of the wall time
    restored = WallSplit()
    restored.load_state_dict(split.state_dict())
    assert restored.split(0.1) == parts


def test_a_checkpoint_inside_open_parts_keeps_their_time_so_far(monkeypatch):
    import corerl.timing
    from corerl.timing import WallSplit

    clock = [0.0]
    monkeypatch.setattr(corerl.timing.time, "perf_counter", lambda: clock[0])
    split = WallSplit()
    with split("initial search"):
        clock[0] = 2.0
        with split("update"):
            clock[0] = 3.0
        clock[0] = 4.0
        with split("update"):
            clock[0] = 4.5
            state = split.state_dict()  # killed here: 4.5 s of search, 1.5 of them updates
    assert state == {"initial search": 3.0, "update": 1.5}
    assert split.state_dict() == {"initial search": 3.0, "update": 1.5}  # the live split is unchanged by saving


def test_adam_step_equals_the_optimisers_own_steps():
    from corerl.rl.fused import adam_step

    torch.manual_seed(0)
    nets = [torch.nn.Linear(5, 3), torch.nn.Linear(3, 2)]
    copies = copy.deepcopy(nets)
    optims = [
        torch.optim.Adam(nets[0].parameters(), lr=3e-4, fused=True),
        torch.optim.Adam(nets[1].parameters(), lr=1e-4, fused=True),
    ]
    reference = [
        torch.optim.Adam(copies[0].parameters(), lr=3e-4, fused=True),
        torch.optim.Adam(copies[1].parameters(), lr=1e-4, fused=True),
    ]
    for _ in range(4):
        grads = [torch.randn_like(p) for net in nets for p in net.parameters()]
        for p, q, g in zip(
            [p for n in nets for p in n.parameters()], [q for n in copies for q in n.parameters()], grads, strict=True
        ):
            p.grad, q.grad = g.clone(), g.clone()
        adam_step(optims)
        for optim in reference:
            optim.step()
    for net, ref in zip(nets, copies, strict=True):
        for p, q in zip(net.parameters(), ref.parameters(), strict=True):
            assert torch.equal(p, q)
    assert optims[0].state_dict()["state"][0]["step"] == 4  # the optimiser's own state moved on


def test_acting_draws_the_action_sample_would_with_the_same_noise():
    actor = TanhGaussianActor(6, 3, 2, 32, -5.0, 2.0)
    obs, noise = torch.randn(7, 6), torch.randn(7, 3)
    expected, _ = actor.sample(obs, noise)
    torch.testing.assert_close(actor.action(obs, noise), expected, rtol=0, atol=0)
    assert actor.action(obs, noise).abs().max() < 1.0
