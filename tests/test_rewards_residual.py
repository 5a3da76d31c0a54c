"""RRM: Bradley-Terry sign, the KL term by hand, CNN shapes and tanh range, training separates good from bad;
the importance temperature (weights, KL logits, training, flag)."""

import math
import sqlite3

import numpy as np
import pytest
import torch

from corerl.preferences import PreferenceStore
from corerl.rewards.residual import EnsembleCNN, ResidualRewardModel, preference_loss
from corerl.types import Preference, Segment, SegmentPair, importance_weights


def test_bradley_terry_label_one_means_second_preferred():
    rewards = torch.tensor([[[[0.1, 0.2], [0.5, 0.6]]]])  # E=1, B=1, sides, L=2: sums 0.3 and 1.1
    w, has_w = torch.zeros(1, 1, 2, 2), torch.zeros(1, 1)
    for y, expected in ((1.0, math.log(1 + math.exp(0.3 - 1.1))), (0.0, math.log(1 + math.exp(1.1 - 0.3)))):
        loss, ce, acc = preference_loss(rewards, torch.tensor([[y]]), w, has_w, kl_weight=5.0)
        assert ce.item() == pytest.approx(expected, rel=1e-6)
        assert loss.item() == pytest.approx(expected, rel=1e-6)  # no weights: no KL
        assert acc.item() == (1.0 if y == 1.0 else 0.0)


def test_kl_term_value_and_gradient_by_hand():
    r = torch.tensor([[[[0.0, 1.0], [0.5, 0.5]]]], requires_grad=True)
    w = torch.tensor([[[[0.25, 0.75], [0.5, 0.5]]]])
    y = torch.tensor([[1.0]])
    loss, ce, _ = preference_loss(r, y, w, torch.ones(1, 1), kl_weight=2.0)
    q0 = np.exp([0.0, 1.0]) / np.exp([0.0, 1.0]).sum()
    kl0 = 0.25 * math.log(0.25 / q0[0]) + 0.75 * math.log(0.75 / q0[1])
    kl1 = 0.0  # uniform rewards, uniform weights
    assert loss.item() == pytest.approx(ce.item() + 2.0 * (kl0 + kl1), rel=1e-6)
    loss.backward()
    # d KL(w || softmax r) / d r = softmax(r) - w ; d CE / d r_t = (p_side - y_side) for every step of a side
    p1 = 1 / (1 + math.exp(1.0 - 1.0))  # sums are 1.0 and 1.0
    expected0 = 2.0 * (q0 - np.array([0.25, 0.75])) + (1 - p1 - 0.0)
    expected1 = 2.0 * np.zeros(2) + (p1 - 1.0)
    np.testing.assert_allclose(r.grad[0, 0, 0].numpy(), expected0, rtol=1e-5)
    np.testing.assert_allclose(r.grad[0, 0, 1].numpy(), expected1, rtol=1e-5)


def test_cnn_shapes_and_range():
    net = EnsembleCNN(3, 48)
    frames = torch.randint(0, 256, (3, 7, 48, 48, 3), dtype=torch.uint8)
    out = net(frames)
    assert out.shape == (3, 7) and out.abs().max() <= 1
    with pytest.raises(ValueError):
        EnsembleCNN(3, 8)


def _segment(brightness: float, length: int = 4) -> Segment:
    frames = np.full((length, 48, 48, 3), int(255 * brightness), np.uint8)
    frames[:, :, : int(48 * brightness)] = 255  # a bright bar whose width grows with "progress"
    progress = np.full(length, brightness)
    return Segment(
        0, 0, np.zeros((length, 39), np.float32), np.zeros((length, 4), np.float32), progress, progress.copy(), frames
    )


def test_training_learns_to_prefer_more_progress():
    rng = np.random.default_rng(0)
    items = []
    for i in range(64):
        a, b = rng.uniform(0, 1, 2)
        items.append((SegmentPair(_segment(a), _segment(b), str(i)), Preference(float(b > a), None, None, "t")))
    items.append((SegmentPair(_segment(0.5), _segment(0.5), "tie"), Preference(0.5, None, None, "t")))  # skipped
    model = ResidualRewardModel(members=2, frame_size=48, batch_size=16, max_epochs=60, seed=0, lr=1e-3)
    stats = model.train(items)
    assert stats["pairs"] == 64 and stats["accuracy"] > 0.9
    low, high = model.reward(np.stack([_segment(0.1).frames[0], _segment(0.9).frames[0]]))
    assert high > low


def test_store_persists_every_label_and_survives_reopen(tmp_path):
    store = PreferenceStore(tmp_path / "p.sqlite")
    pair = SegmentPair(_segment(0.2), _segment(0.8), "q1")
    store.add(pair, Preference(1.0, np.full(4, 0.25), np.full(4, 0.25), "simulated", ((0.1,) * 3, (0.2,) * 3)))
    store.add(SegmentPair(_segment(0.3), _segment(0.3), "q2"), Preference(0.5, None, None, "scripted"))
    # another connection (another process after a kill) sees both rows at once
    rows = sqlite3.connect(tmp_path / "p.sqlite").execute("SELECT query_id, y FROM labels ORDER BY seq").fetchall()
    assert rows == [("q1", 1.0), ("q2", 0.5)]
    again = PreferenceStore(tmp_path / "p.sqlite")
    (p1, l1), (p2, l2) = again.items()
    assert p1.query_id == "q1" and np.array_equal(p1.second.frames, pair.second.frames)
    assert l1.w0 == pytest.approx(np.full(4, 0.25)) and l2.w0 is None and not l2.comparable
    assert "q1" in again and again.counts() == {"labels": 2, "comparable": 1, "no_preference": 1}
    with pytest.raises(sqlite3.IntegrityError):  # a query id is labelled once
        again.add(pair, Preference(0.0, None, None, "x"))


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def test_importance_weights_temperature_is_softmax_of_scaled_interpolated_scores():
    dense = np.array([0.0, 0.25, 0.5, 0.75, 1.0])  # [0, 0.5, 1] interpolated over 5 steps
    expected = np.exp(dense / 0.1) / np.exp(dense / 0.1).sum()
    np.testing.assert_allclose(importance_weights([0.0, 0.5, 1.0], 5, temperature=0.1), expected, rtol=1e-12)
    assert np.array_equal(importance_weights([0.0, 0.5, 1.0], 5), importance_weights([0.0, 0.5, 1.0], 5, 1.0))
    with pytest.raises(ValueError):
        importance_weights([0.0, 1.0], 5, temperature=0.0)


def test_smaller_temperature_makes_weights_more_peaked():
    scores = [0.1, 0.3, 0.2, 0.9]
    peaks = [importance_weights(scores, 20, temperature=tau).max() for tau in (1.0, 0.1, 0.03)]
    assert peaks[0] < peaks[1] < peaks[2]
    assert peaks[0] < 0.1 and peaks[2] > 0.5  # tau 1: close to uniform (1/20); tau 0.03: most mass near the 0.9


def test_preference_loss_temperature_one_is_the_old_loss_and_tau_scales_the_kl_logits():
    r = torch.tensor([[[[0.1, -0.3, 0.4], [0.2, 0.0, -0.1]], [[0.5, 0.1, 0.3], [-0.2, 0.6, 0.0]]]])  # E1 B2 2 L3
    w = torch.tensor([[[[0.2, 0.3, 0.5], [0.6, 0.3, 0.1]], [[0.1, 0.1, 0.8], [1 / 3, 1 / 3, 1 / 3]]]])
    y, has_w, alpha = torch.tensor([[1.0, 0.0]]), torch.tensor([[1.0, 1.0]]), 2.0
    old = preference_loss(r, y, w, has_w, alpha)
    for new, before in zip(preference_loss(r, y, w, has_w, alpha, temperature=1.0), old, strict=True):
        assert torch.equal(new, before)  # bit for bit
    rn, wn, yn = r[0].numpy().astype(np.float64), w[0].numpy().astype(np.float64), y[0].numpy()
    sums = rn.sum(-1)  # [B, 2]
    ce = -np.log(_softmax(sums)[np.arange(2), yn.astype(int)])
    for tau in (1.0, 0.1):
        q = _softmax(rn / tau)
        kl = (wn * np.log(wn / q)).sum(-1).sum(-1)  # KL(W || softmax(R / tau)) of both sides, per pair
        loss, ce_t, _ = preference_loss(r, y, w, has_w, alpha, temperature=tau)
        assert ce_t.item() == pytest.approx(ce.mean(), rel=1e-6)  # the CE does not see tau
        assert loss.item() == pytest.approx((ce + alpha * kl).mean(), rel=1e-5)
    assert old[0].item() == pytest.approx((ce + alpha * (wn * np.log(wn / _softmax(rn))).sum((-1, -2))).mean())


def _scored(y: float, s0, s1, length: int = 4, stored=None) -> Preference:
    w0, w1 = stored if stored is not None else (importance_weights(s0, length), importance_weights(s1, length))
    return Preference(y, w0, w1, "t", (tuple(s0), tuple(s1)))


def test_training_temperature_recomputes_weights_from_scores_and_keeps_unscored_weights():
    s0, s1 = (0.0, 0.2, 1.0), (0.9, 0.1, 0.4)
    uniform = (np.full(4, 0.25), np.full(4, 0.25))
    stored = np.array([0.1, 0.2, 0.3, 0.4])
    pair = SegmentPair(_segment(0.2), _segment(0.8), "q")
    items = [
        (pair, _scored(1.0, s0, s1)),
        (pair, _scored(1.0, s0, s1, stored=uniform)),  # stored weights that the scores would not give at tau 1
        (pair, Preference(0.0, stored, stored[::-1].copy(), "t")),  # weights, no scores
        (pair, Preference(1.0, None, None, "t")),  # no weights: no KL
    ]
    at_one = ResidualRewardModel(members=1, frame_size=48)._weights(items, 4)
    w, has_w = ResidualRewardModel(members=1, frame_size=48, importance_temperature=0.1)._weights(items, 4)
    assert has_w.tolist() == [1.0, 1.0, 1.0, 0.0] and at_one[1].tolist() == has_w.tolist()
    np.testing.assert_allclose(at_one[0][1].numpy(), np.full((2, 4), 0.25))  # tau 1: the stored weights
    for i in (0, 1):  # tau 0.1: softmax(interp(scores) / 0.1), whatever was stored
        np.testing.assert_allclose(w[i, 0].numpy(), importance_weights(s0, 4, 0.1), rtol=1e-6)
        np.testing.assert_allclose(w[i, 1].numpy(), importance_weights(s1, 4, 0.1), rtol=1e-6)
    np.testing.assert_allclose(w[2].numpy(), np.stack([stored, stored[::-1]]), rtol=1e-6)  # no scores: kept
    assert w[3].abs().sum() == 0
    with pytest.raises(ValueError):
        ResidualRewardModel(members=1, frame_size=48, importance_temperature=0.0)


def test_temperature_one_trains_bit_for_bit_as_before():
    rng = np.random.default_rng(1)
    items = []
    for i in range(12):
        a, b = rng.uniform(0, 1, 2)
        pref = _scored(float(b > a), rng.uniform(0, 1, 3), rng.uniform(0, 1, 3))
        items.append((SegmentPair(_segment(a), _segment(b), str(i)), pref))
    runs = [
        ResidualRewardModel(members=2, frame_size=48, batch_size=4, max_epochs=2, seed=3, **extra)
        for extra in ({}, {"importance_temperature": 1.0})
    ]
    stats = [m.train(items) for m in runs]
    assert stats[0] == stats[1]
    for a, b in zip(runs[0].net.state_dict().values(), runs[1].net.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    sharper = ResidualRewardModel(
        members=2, frame_size=48, batch_size=4, max_epochs=2, seed=3, importance_temperature=0.1
    )
    sharper.train(items)
    before, after = runs[0].net.state_dict().values(), sharper.net.state_dict().values()
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))  # tau 0.1 trains otherwise


def test_importance_temperature_is_a_validated_rrm_flag():
    from corerl.cli import resolve_train_config
    from corerl.cli_parser import build_parser
    from corerl.config import ResidualConfig, apply_overrides
    from corerl.errors import ConfigError

    args = build_parser().parse_args(["train", "--rrm.importance-temperature", "0.1"])
    assert resolve_train_config(args)[0].rrm.importance_temperature == 0.1
    assert ResidualConfig().importance_temperature == 1.0
    with pytest.raises(ConfigError, match="--rrm.importance-temperature must be > 0"):
        apply_overrides(ResidualConfig(), {"importance_temperature": 0.0}, "rrm.")
