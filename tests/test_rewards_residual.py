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
    # frames at 11 levels spread over the range (not the training pairs): their rewards rank with the brightness
    from scipy.stats import spearmanr

    levels = np.linspace(0.03, 0.97, 11)
    rewards = model.reward(np.stack([_segment(level).frames[0] for level in levels]))
    assert spearmanr(levels, rewards).statistic > 0.9 and rewards[-1] > rewards[0]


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


def test_the_store_hands_a_method_no_ground_truth_and_old_files_still_load(tmp_path):
    """Stored pairs read back without progress and env reward (what a method's modules get); an analysis asks for
    the ground truth stored with them; a 0.2.0 file, which packed env_reward into every segment, loads the same."""
    import io

    from corerl import preferences

    bare = _segment(0.4)
    bare = Segment(bare.start, bare.episode, bare.obs, bare.action, None, None, bare.frames)
    store = PreferenceStore(tmp_path / "p.sqlite")
    store.add(SegmentPair(_segment(0.2), _segment(0.8), "truth"), Preference(1.0, None, None, "s"))  # an analysis's
    store.add(SegmentPair(bare, bare, "run"), Preference(0.5, None, None, "s"))  # a run's, nothing recorded
    for pair, _ in store.items() + PreferenceStore(tmp_path / "p.sqlite").items():
        assert pair.first.progress is None and pair.first.env_reward is None and pair.second.env_reward is None
    (truth, _), (run, _) = PreferenceStore(tmp_path / "p.sqlite").items(truth=True)
    assert truth.second.progress == pytest.approx(np.full(4, 0.8)) and truth.second.env_reward is not None
    assert run.first.progress is None and run.first.env_reward is None

    def old_pack(segment):  # preferences._pack of corerl 0.2.0: env_reward with every segment
        buf = io.BytesIO()
        meta = np.array([segment.start, segment.episode])
        np.savez(buf, obs=segment.obs, action=segment.action, env_reward=np.full(4, 7.0), meta=meta)
        return buf.getvalue()

    old = tmp_path / "old.sqlite"
    PreferenceStore(old).close()
    with sqlite3.connect(old) as db:
        db.execute(
            "INSERT INTO labels (query_id, y, source, w0, w1, scores, first, second, step) VALUES (?,?,?,?,?,?,?,?,?)",
            ("q", 1.0, "scripted", None, None, "null", old_pack(bare), old_pack(bare), 0),
        )
    ((pair, label),) = PreferenceStore(old).items()
    assert label.y == 1.0 and pair.first.obs.shape == (4, 39) and pair.first.env_reward is None
    ((pair, _),) = PreferenceStore(old).items(truth=True)  # `corerl agreement --against scripted` still reads it
    assert pair.first.env_reward == pytest.approx(np.full(4, 7.0)) and pair.first.progress is None
    assert preferences._unpack(old_pack(bare)).env_reward is None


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


# --- the reward learner's regularisers (issue 18, item 6): augmentation, weight decay, label smoothing ---


def test_random_shift_is_pad_replicate_then_crop_at_offsets_within_pad():
    from corerl.rewards.residual import random_shift

    h, w = 6, 5
    code = (np.arange(h)[:, None] * 10 + np.arange(w)[None, :]).astype(np.uint8)  # every pixel its own value
    frames = np.repeat(np.repeat(code[None, :, :, None], 3, axis=-1), 40, axis=0)  # [40, H, W, 3]
    out = random_shift(torch.as_tensor(frames), 2, np.random.default_rng(0)).numpy()
    assert out.shape == frames.shape and out.dtype == np.uint8
    padded = np.pad(code, 2, mode="edge")
    crops = {(dy, dx): padded[2 + dy : 2 + dy + h, 2 + dx : 2 + dx + w] for dy in range(-2, 3) for dx in range(-2, 3)}
    seen = set()
    for frame in out:
        assert (frame[..., 0] == frame[..., 2]).all()  # channels move together
        match = [k for k, crop in crops.items() if np.array_equal(frame[..., 0], crop)]
        assert len(match) == 1, "each output is one pad-and-crop of its frame"
        seen.add(match[0])
    assert len(seen) >= 10  # 40 draws over 25 offsets: the offsets vary
    same = torch.as_tensor(frames)
    assert random_shift(same, 0, np.random.default_rng(0)) is same


def test_label_smoothing_target_by_hand():
    rewards = torch.tensor([[[[0.1, 0.2], [0.5, 0.6]]]])  # sums 0.3 and 1.1
    w, has_w = torch.zeros(1, 1, 2, 2), torch.zeros(1, 1)
    p1 = 1 / (1 + math.exp(0.3 - 1.1))
    for eps in (0.0, 0.1, 0.4):
        _, ce, acc = preference_loss(rewards, torch.tensor([[1.0]]), w, has_w, 5.0, label_smoothing=eps)
        expected = -((1 - eps / 2) * math.log(p1) + (eps / 2) * math.log(1 - p1))
        assert ce.item() == pytest.approx(expected, rel=1e-6)
        assert acc.item() == 1.0


def _regulariser_items(count: int = 12):
    rng = np.random.default_rng(1)
    items = []
    for i in range(count):
        a, b = rng.uniform(0, 1, 2)
        pref = _scored(float(b > a), rng.uniform(0, 1, 3), rng.uniform(0, 1, 3))
        items.append((SegmentPair(_segment(a), _segment(b), str(i)), pref))
    return items


def test_regularisers_off_train_bit_for_bit_as_the_paper_and_each_one_changes_training():
    items = _regulariser_items()
    base = dict(members=2, frame_size=48, batch_size=4, max_epochs=2, seed=3)
    off = dict(augment_shift=0, weight_decay=0.0, label_smoothing=0.0)
    paper, explicit = ResidualRewardModel(**base), ResidualRewardModel(**base, **off)
    assert paper.train(items) == explicit.train(items)
    for a, b in zip(paper.net.state_dict().values(), explicit.net.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert type(paper.optim) is torch.optim.Adam
    for extra in ({"augment_shift": 2}, {"weight_decay": 0.1}, {"label_smoothing": 0.2}):
        other = ResidualRewardModel(**base, **extra)
        other.train(items)
        pairs = zip(paper.net.state_dict().values(), other.net.state_dict().values(), strict=True)
        assert any(not torch.equal(a, b) for a, b in pairs), extra
    decayed = ResidualRewardModel(**base, weight_decay=0.1)
    assert type(decayed.optim) is torch.optim.AdamW and decayed.optim.param_groups[0]["weight_decay"] == 0.1
    with pytest.raises(ValueError):
        ResidualRewardModel(**base, augment_shift=-1)


def test_weight_decay_shrinks_the_weights():
    model = ResidualRewardModel(members=1, frame_size=48, lr=1e-3, weight_decay=0.5)
    before = [p.detach().clone() for p in model.net.parameters()]
    for p in model.net.parameters():
        p.grad = torch.zeros_like(p)
    model.optim.step()  # no gradient: only the decoupled decay acts, p <- p (1 - lr wd)
    for old, p in zip(before, model.net.parameters(), strict=True):
        torch.testing.assert_close(p.detach(), old * (1 - 1e-3 * 0.5))
    items = _regulariser_items(24)
    base = dict(members=1, frame_size=48, batch_size=8, max_epochs=20, seed=0, lr=1e-3)
    norms = []
    for wd in (0.0, 10.0):
        trained = ResidualRewardModel(**base, weight_decay=wd)
        trained.train(items)
        norms.append(sum(float(p.norm() ** 2) for p in trained.net.parameters()))
    assert norms[1] < 0.95 * norms[0]


def test_augmented_training_resumes_exactly_from_the_state_dict():
    items = _regulariser_items()
    base = dict(members=2, frame_size=48, batch_size=4, max_epochs=2, seed=5, augment_shift=3)
    straight = ResidualRewardModel(**base)
    straight.train(items)
    straight.train(items)
    first = ResidualRewardModel(**base)
    first.train(items)
    state = first.state_dict()
    resumed = ResidualRewardModel(**{**base, "seed": 99})
    resumed.load_state_dict(state)
    resumed.train(items)
    for a, b in zip(straight.net.state_dict().values(), resumed.net.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_regulariser_flags_reach_the_config_and_are_validated():
    from corerl.cli import resolve_train_config
    from corerl.cli_parser import build_parser
    from corerl.config import ResidualConfig, apply_overrides
    from corerl.errors import ConfigError

    argv = ["train", "--rrm.augment-shift", "2", "--rrm.weight-decay", "0.01", "--rrm.label-smoothing", "0.1"]
    rrm = resolve_train_config(build_parser().parse_args(argv))[0].rrm
    assert (rrm.augment_shift, rrm.weight_decay, rrm.label_smoothing) == (2, 0.01, 0.1)
    assert (ResidualConfig().augment_shift, ResidualConfig().weight_decay, ResidualConfig().label_smoothing) == (
        0,
        0.0,
        0.0,
    )
    with pytest.raises(ConfigError, match="--rrm.label-smoothing"):
        apply_overrides(ResidualConfig(), {"label_smoothing": 1.5}, "rrm.")


def test_rating_model_takes_the_shift_and_the_decay():
    from corerl.rewards.rating import RatingRewardModel

    items = [(_segment(b), int(b > 0.5)) for b in np.linspace(0.05, 0.95, 16)]
    base = dict(members=2, frame_size=48, batch_size=4, max_epochs=2, seed=2)
    plain, shifted = RatingRewardModel(**base), RatingRewardModel(**base, augment_shift=2)
    decayed = RatingRewardModel(**base, weight_decay=0.1)
    for model in (plain, shifted, decayed):
        model.train(items)
    assert type(decayed.optim) is torch.optim.AdamW
    for other in (shifted, decayed):
        pairs = zip(plain.net.state_dict().values(), other.net.state_dict().values(), strict=True)
        assert any(not torch.equal(a, b) for a, b in pairs)
