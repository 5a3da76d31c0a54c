"""The loop's invariants in a real Trainer: SAC never samples a transition whose rewards are still pending, and a
relabel covers the whole ring once it has wrapped."""

import numpy as np
import torch

from corerl.config import apply_overrides, preset
from corerl.trainer import Trainer


def _smoke(**kw):
    return apply_overrides(preset("smoke"), {"task": "metaworld/drawer-open", **kw})


def test_sac_never_samples_a_transition_whose_rewards_are_pending(tmp_path):
    trainer = Trainer(_smoke(method="rrm", steps=700, reward_batch=50), tmp_path / "r")
    computed: set[int] = set()
    source = trainer.sources["residual"]

    def recording_source(idx):
        computed.update(int(i) for i in idx)
        return source(idx)

    trainer.sources["residual"] = recording_source
    sampled, sample = [], trainer.buffer.sample

    def recording_sample(*args, **kwargs):
        batch = sample(*args, **kwargs)
        sampled.append({int(i) for i in batch.index} - computed)
        return batch

    trainer.buffer.sample = recording_sample
    trainer.run()
    assert len(sampled) == 500 and trainer.buffer.size == 700  # one update per step after the 200 random ones
    assert all(not missing for missing in sampled)  # every sampled row had its residual reward computed
    assert len(computed) == 700


def test_relabel_covers_the_wrapped_ring(tmp_path):
    # the scripted (oracle) teacher: random actions rarely move anything the simulated VLM could see, and this
    # test needs a trained (non-zero) residual reward
    config = _smoke(method="rrm", steps=1000, buffer_capacity=300, teacher={"teacher": "scripted"})
    trainer = Trainer(config, tmp_path / "r")
    summary = trainer.run()
    buf = trainer.buffer
    assert buf.size == buf.capacity == 300 and buf.pos == 1000 % 300  # the ring wrapped three times
    assert summary["query_sessions"] == 3  # sessions at 250, 500 and 750, each followed by a relabel
    column = buf.rewards[:, buf.reward_index("residual")]
    expected = torch.as_tensor(trainer.sources["residual"](np.arange(300)), dtype=column.dtype)
    assert column.abs().sum() > 0 and torch.allclose(column, expected, atol=1e-6)
    episodes = buf.episode[:300]
    assert episodes.min() == 1 and episodes.max() == 1  # rows of steps 701-1000: the second episode only
