"""RRM: Bradley-Terry sign, the KL term by hand, CNN shapes and tanh range, training separates good from bad."""

import math
import sqlite3

import numpy as np
import pytest
import torch

from corerl.preferences import PreferenceStore
from corerl.rewards.residual import EnsembleCNN, ResidualRewardModel, preference_loss
from corerl.types import Preference, Segment, SegmentPair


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
