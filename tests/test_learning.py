"""Long learning checks (``make test-all``).

Each pins the one seed whose measured run reached the level: they prove that a measured run is reproduced, not that
most seeds learn (docs/results.md has every seed). Evidence about learning is a multi-seed table.
"""

import json
from pathlib import Path

import pytest

from corerl.config import apply_overrides, preset
from corerl.trainer import Trainer


def _best_success_within_200k(method: str, run_dir, seed: int, start: str = "near") -> float:
    """Best evaluation success (10 episodes every 10k steps) of a 200k-step run, stopping at the first >= 80 %.

    One torch thread, as in the measured runs: with a fixed seed and thread count a run is deterministic on a
    given CPU, so the test repeats the run whose curve the README shows. ``start`` is the start state it was
    measured with.
    """
    config = apply_overrides(
        preset("metaworld"),
        {
            "task": "metaworld/drawer-open",
            "method": method,
            "seed": seed,
            "torch_threads": 1,
            "steps": 200_000,
            "eval_every": 10_000,
            "video": False,
            "progress_bar": False,
            "scene": {"start": start},
            "sac": {"hidden_layers": 2},  # measured before the metaworld preset took 3 (docs/results.md)
        },
    )
    trainer = Trainer(config, run_dir)
    for until in range(10_000, 200_001, 10_000):
        trainer.run(until=until)
        if trainer.eval_history and trainer.eval_history[-1][1] >= 0.8:
            break
    return max(success for _, success, _ in trainer.eval_history)


@pytest.mark.slow
def test_env_dense_seed2_reproduces_its_measured_drawer_open_success(tmp_path):
    """Pinned seed (reproducibility, not learning): env-dense seed 2 reached 90 % at 100k from MetaWorld's start.

    Measured before the paper's start state became the default (2026-12-16), so it runs with MetaWorld's own.
    """
    # Seed 2 reached 90 % at 100k. Seeds 0 and 1 were still at 0 % when stopped at 93k and 138k: under MetaWorld's
    # caging reward some seeds settle under the handle first (docs/results.md).
    assert _best_success_within_200k("env-dense", tmp_path / "run", seed=2, start="metaworld") >= 0.8


EVIDENCE = Path(__file__).resolve().parents[1] / "docs" / "evidence" / "sweep-100k"


@pytest.mark.slow
def test_core_seed1_reproduces_its_measured_button_press_curve(tmp_path):
    """Pinned seed (reproducibility, not learning): CoRe seed 1 of the 100k sweep, button-press, to 50k steps.

    The run is rebuilt from the archived trial's own ``config.json`` (the honest teacher, the offline proposer, the
    paper's start state), so the test repeats exactly what the sweep ran. Its evaluation success at 10k ... 50k was
    0 / 50 / 40 / 70 / 100 % (docs/results.md has all 3 seeds; seed 0 ended at 70 %). F_c's 4 candidates of 19,000
    steps each run first, so this takes about 50 minutes on one core (48 min 47 s measured, 2026-12-18).
    """
    from corerl.config import from_dict

    trial = EVIDENCE / "metaworld-button-press_core_s1"
    config = from_dict(json.loads((trial / "config.json").read_text()))
    config = apply_overrides(config, {"checkpoint_every": 50_000, "video": False, "progress_bar": False})
    measured = json.loads((trial / "summary.json").read_text())["eval_curve"][:5]

    trainer = Trainer(config, tmp_path / "run")
    trainer.run(until=50_000)

    assert (
        [(step, success) for step, success, _ in trainer.eval_history]
        == [(point["step"], point["success"]) for point in measured]
        == [(10_000, 0.0), (20_000, 0.5), (30_000, 0.4), (40_000, 0.7), (50_000, 1.0)]
    )


@pytest.mark.slow
def test_corerl_sac_seed2_reproduces_reaching_80pct_on_drawer_open_beside_sb3(tmp_path):
    """Pinned seed (reproducibility, not learning; one seed, both learners): corerl's SAC seed 2 reaches 80 % within
    200k steps, and no less than SB3's best less 0.1 (SB3's seed 2 stayed at 0 % to 100k, docs/results.md). Which
    learner learns better is `corerl bench learning` over seeds, not this test."""
    pytest.importorskip("stable_baselines3")  # `make test-all` installs the bench extra
    from corerl.bench import bench_learning

    result = bench_learning(steps=200_000, seed=2, out=str(tmp_path / "bench"), hidden_layers=2)  # as measured
    ours, theirs = result["corerl"], result["sb3"]
    assert (
        [c["step"] for c in ours["curve"]]
        == [c["step"] for c in theirs["curve"]]
        == list(range(10_000, 200_001, 10_000))
    )
    assert ours["best_success"] >= max(0.8, theirs["best_success"] - 0.1)
