"""Long learning checks (``make test-all``)."""

import pytest

from corerl.config import apply_overrides, preset
from corerl.train import Trainer


def _best_success_within_200k(method: str, run_dir) -> float:
    config = apply_overrides(
        preset("metaworld"),
        {
            "task": "metaworld/drawer-open",
            "method": method,
            "steps": 200_000,
            "eval_every": 10_000,
            "video": False,
            "progress_bar": False,
        },
    )
    trainer = Trainer(config, run_dir)
    for until in range(10_000, 200_001, 10_000):
        trainer.run(until=until)
        if trainer.eval_history and trainer.eval_history[-1][1] >= 0.8:
            break
    return max(success for _, success, _ in trainer.eval_history)


@pytest.mark.slow
def test_env_dense_sac_solves_drawer_open_within_200k_steps(tmp_path):
    assert _best_success_within_200k("env-dense", tmp_path / "run") >= 0.8


@pytest.mark.slow
def test_core_with_offline_stand_ins_solves_drawer_open_within_200k_steps(tmp_path):
    assert _best_success_within_200k("core", tmp_path / "run") >= 0.8
