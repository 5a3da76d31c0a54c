"""Long learning checks (``make test-all``)."""

import pytest

from corerl.config import apply_overrides, preset
from corerl.train import Trainer


@pytest.mark.slow
def test_env_dense_sac_solves_drawer_open_within_200k_steps(tmp_path):
    config = apply_overrides(
        preset("metaworld"),
        {
            "task": "metaworld/drawer-open",
            "method": "env-dense",
            "steps": 200_000,
            "eval_every": 10_000,
            "video": False,
            "progress_bar": False,
        },
    )
    trainer = Trainer(config, tmp_path / "run")
    for until in range(10_000, 200_001, 10_000):
        trainer.run(until=until)
        if trainer.eval_history and trainer.eval_history[-1][1] >= 0.8:
            break
    best = max(success for _, success, _ in trainer.eval_history)
    assert best >= 0.8, trainer.eval_history


@pytest.mark.slow
def test_core_with_offline_stand_ins_solves_drawer_open_within_200k_steps(tmp_path):
    config = apply_overrides(
        preset("metaworld"),
        {
            "task": "metaworld/drawer-open",
            "method": "core",
            "steps": 200_000,
            "eval_every": 10_000,
            "video": False,
            "progress_bar": False,
        },
    )
    trainer = Trainer(config, tmp_path / "run")
    for until in range(10_000, 200_001, 10_000):
        trainer.run(until=until)
        if trainer.eval_history and trainer.eval_history[-1][1] >= 0.8:
            break
    best = max(success for _, success, _ in trainer.eval_history)
    assert best >= 0.8, trainer.eval_history
