"""Fig. 6 from run folders: a run's learned reward rebuilt from its checkpoint, rho along expert trajectories."""

import hashlib
import re

import numpy as np
import pytest

from corerl.analysis.learned import load_learned_reward
from corerl.cli import main
from corerl.config import apply_overrides, preset, to_json
from corerl.errors import ConfigError
from corerl.trainer import Trainer


def _digest(folder):
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Finished smoke runs of CoRe and env-dense on drawer-open, and CoRe's trainer.

    The scripted teacher labels CoRe's pairs: at 600 steps the simulated VLM sees nothing started and prefers
    nothing, which would leave the residual reward at zero and this test without a reward to compare.
    """
    root = tmp_path_factory.mktemp("rq")
    trainers = {}
    for method in ("core", "env-dense"):
        config = apply_overrides(preset("smoke"), {"method": method, "steps": 600, "teacher": {"teacher": "scripted"}})
        trainers[method] = Trainer(config, root / method)
        trainers[method].run()
    return root, trainers


def test_the_rebuilt_reward_is_the_one_sac_trained_on(runs):
    root, trainers = runs
    trainer = trainers["core"]
    learned = load_learned_reward(root / "core", trainer.buffer)
    assert set(learned.components) == {"formal", "residual"} and learned.step == 600
    idx = np.arange(0, trainer.buffer.size, 7)
    for name in ("formal", "residual"):
        expected = trainer.sources[name](idx)
        assert np.ptp(expected) > 0, name  # a real, varying reward, not zeros
        np.testing.assert_allclose(learned.components[name](idx), expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(
        learned.total(idx), trainer.sources["formal"](idx) + trainer.sources["residual"](idx), rtol=1e-5, atol=1e-6
    )


def test_reward_quality_prints_one_rho_per_method_and_component_and_writes_the_plot(runs, tmp_path, capsys):
    root, _ = runs
    before = _digest(root)
    assert main(["reward-quality", str(root), "--episodes", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = {
        (m, c): float(rho)
        for m, c, rho in re.findall(r"\| drawer-open \| ([\w ]+) \| (\w+) \| (-?\d\.\d+) ± \d\.\d+ \| 1 \|", out)
    }
    assert set(rows) == {("CoRe", "formal"), ("CoRe", "residual"), ("CoRe", "total"), ("Env Dense", "env_dense")}
    assert rows[("Env Dense", "env_dense")] > 0.5  # MetaWorld's dense reward rises along a solving expert
    assert all(-1.0 <= v <= 1.0 for v in rows.values())
    assert (tmp_path / "reward_quality.png").stat().st_size > 10_000
    assert _digest(root) == before  # nothing in the run folders was written


def test_a_fixed_reward_is_refused_in_one_line(tmp_path):
    config = apply_overrides(preset("smoke"), {"method": "clip-score", "steps": 1})
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "config.json").write_text(to_json(config))
    with pytest.raises(ConfigError, match="not a learned one"):
        load_learned_reward(tmp_path / "r", None)
