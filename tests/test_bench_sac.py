"""``corerl bench sac``'s bookkeeping: turns, medians, ranges and paired ratios (no learner is run)."""

from __future__ import annotations

import pytest

from corerl import bench_sac


class _Calls(list):
    """The learners measured, in order; ``layers``: the depth each was given."""

    def __init__(self):
        super().__init__()
        self.layers: list[int] = []


@pytest.fixture
def fake_measure(monkeypatch):
    """Each call returns the next rate of its learner; the calls are recorded in order."""
    rates = {"corerl": [30.0, 40.0, 35.0], "sbx": [25.0, 20.0, 30.0], "sb3": [10.0, 12.0, 11.0]}
    calls = _Calls()

    def measure(learner, task, steps, threads, precision="float32", layers=2):
        calls.append(learner)
        calls.layers.append(layers)
        rate = rates[learner][sum(c == learner for c in calls) - 1]
        return {"steps": 100, "seconds": 100 / rate, "warmup_s": 1.0}

    monkeypatch.setattr(bench_sac, "_measure", measure)
    monkeypatch.setattr(bench_sac, "_missing", lambda learner: None)
    monkeypatch.setattr("corerl.machine.cpu_has_amx", lambda: False)
    monkeypatch.setattr("corerl.machine.cpu_name", lambda: "Test CPU (avx2)")
    return calls


def test_learners_take_turns_and_rows_report_medians_ranges_and_paired_ratios(fake_measure):
    result = bench_sac.bench_sac(steps=100, threads=(1,), repeats=3, learners=("corerl", "sbx", "sb3"))
    assert fake_measure == ["corerl", "sbx", "sb3", "sbx", "sb3", "corerl", "sb3", "corerl", "sbx"]
    rows = {(r["learner"], r["precision"]): r for r in result["rows"]}
    corerl = rows["corerl", "float32"]
    assert corerl["updates_per_s"] == 35.0 and corerl["range"] == [30.0, 40.0]
    assert corerl["spread_pct"] == pytest.approx(100 * 10 / 35, abs=0.1)
    assert corerl["vs_sbx"] == pytest.approx(35 / 25, abs=0.01) and corerl["vs_sb3"] == pytest.approx(35 / 11, abs=0.01)
    assert corerl["paired_vs_sbx"] == pytest.approx(sorted([30 / 25, 40 / 20, 35 / 30])[1], abs=0.01)
    assert corerl["cpu"] == "Test CPU (avx2)" and result["cpu"] == "Test CPU (avx2)"
    assert rows["corerl", "bfloat16"]["updates_per_s"] is None and "AMX" in rows["corerl", "bfloat16"]["note"]
    text = bench_sac.format_sac(result)
    assert "median of 3 alternating runs per learner, 3 hidden layers of 256 for every learner, on Test CPU" in text
    assert "30.0-40.0" in text
    assert set(fake_measure.layers) == {3} and result["hidden_layers"] == 3  # the metaworld preset's, every learner


def test_every_learner_gets_the_hidden_layers_asked_for(fake_measure):
    result = bench_sac.bench_sac(steps=100, threads=(1,), repeats=1, learners=("corerl", "sbx"), hidden_layers=2)
    assert fake_measure.layers == [2, 2] and result["hidden_layers"] == 2


def test_an_unknown_learner_is_refused_before_anything_runs(fake_measure):
    with pytest.raises(ValueError, match="unknown learners"):
        bench_sac.bench_sac(learners=("corerl", "tianshou"))
    assert fake_measure == []


def test_update_flops_of_the_paper_networks_counted_by_hand():
    from corerl.bench_profile import update_flops

    # obs 39, act 4, 2 x 256, batch 512, 2 critics
    actor_macs = 39 * 256 + 256 * 256 + 256 * 8  # 77,568 a row
    critic_macs = 43 * 256 + 256 * 256 + 256  # 76,800 a row
    critic_above_first = 256 * 256 + 256  # 65,792 a row
    flops = update_flops(39, 4, 2, 256, 512)
    assert flops["actor forward"] == 2 * 1024 * actor_macs
    assert flops["target forward"] == 2 * 2 * 512 * critic_macs
    assert flops["critic forward"] == 2 * 2 * (512 * 39 * 256 + 1024 * 4 * 256 + 1024 * critic_above_first)
    backward = 2 * 512 * critic_macs + 2 * 512 * critic_above_first + 512 * critic_above_first + 512 * 4 * 256
    assert flops["critic backward"] == 2 * backward
    assert flops["actor backward"] == 2 * (512 * actor_macs + 512 * (256 * 256 + 256 * 8))
    assert 1.11e9 < sum(flops.values()) < 1.13e9  # 1.21 GFLOP before the critics skipped work (0.2.x)


def test_a_clock_on_the_fused_update_times_every_part_and_none_costs_nothing_extra(monkeypatch):
    import time

    import torch

    from corerl.config import SACConfig
    from corerl.rl.buffer import Batch
    from corerl.rl.sac import SAC
    from corerl.timing import WallSplit

    sac = SAC(5, 2, SACConfig(hidden_units=16, batch_size=8), torch.device("cpu"), torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(1)
    batch = Batch(torch.randn(8, 5, generator=g), torch.rand(8, 2, generator=g), torch.randn(8, generator=g),
                  torch.randn(8, 5, generator=g), torch.ones(8), torch.arange(8))  # fmt: skip
    reads, perf_counter = [], time.perf_counter
    monkeypatch.setattr(time, "perf_counter", lambda: reads.append(1) or perf_counter())
    sac.update(batch)
    assert sac._fused.clock is None and reads == []  # no clock: not one read of the timer
    sac._fused.clock = split = WallSplit()
    sac.update(batch)
    assert len(reads) >= 2 * 7  # a start and an end per timed part
    expected = {"actor forward", "target forward", "critic forward", "critic backward", "actor backward", "adam"}
    assert set(split.seconds) == expected | {"target update"}
    assert all(v > 0 for v in split.seconds.values())


def test_the_profile_times_every_part_of_a_short_run_and_accounts_for_its_wall_time(monkeypatch):
    from corerl import bench_profile

    for module in (bench_sac, bench_profile):
        monkeypatch.setattr(module, "RANDOM_STEPS", 40)
        monkeypatch.setattr(module, "WARMUP_STEPS", 10)
    monkeypatch.setattr(bench_profile, "_pin", lambda threads: None)
    monkeypatch.setattr(bench_profile, "matmul_gflops", lambda: 50.0)
    result = bench_profile._profile("metaworld/drawer-open", 30, 1, {"hidden_units": 64, "batch_size": 64})
    parts = {r["part"]: r for r in result["rows"]}
    expected = {"env step (physics, reward)", "env: observation building", "acting", "sampling the batch", "adam"}
    assert expected | set(bench_profile.UPDATE_PARTS) <= set(parts)
    assert result["steps"] >= 30 and all(r["ms_per_step"] >= 0 for r in result["rows"])
    assert sum(r["share"] for r in result["rows"]) == pytest.approx(1.0, abs=0.01)  # the loop takes the rest
    critic = parts["critic forward"]
    assert critic["ms_at_matmul_rate"] == pytest.approx(critic["mflop"] / 50.0, abs=2e-3)
    assert critic["matmul_share"] == pytest.approx(critic["ms_at_matmul_rate"] / critic["ms_per_step"], abs=0.006)
    assert "critic backward" in bench_profile.format_profile(result | {"cpu": "Test CPU (avx2)"})
