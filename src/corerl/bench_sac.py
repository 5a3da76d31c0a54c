"""``corerl bench sac``: steady-state SAC steps per second of corerl, Stable-Baselines3 and SBX, side by side.

Every learner runs ``env-dense`` SAC on the same task with the paper's settings (2 x 256 ReLU MLPs, batch 512,
lr 3e-4, gamma 0.99, tau 0.005, initial temperature 0.1, one update per env step) in a fresh process pinned to
``threads`` cores (CPU affinity, and torch / XLA threads to match). The clock starts after the random steps and a
warm-up (the first updates, JIT compilation included), which is reported on its own; the rate is env steps with an
update each per second, what bounds a run. Differences that remain are listed in ``DIFFERENCES``.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

RANDOM_STEPS = 1_000
"""Uniform-action steps before the first update (every learner)."""
WARMUP_STEPS = 500
"""Steps with updates before the clock starts (allocations, JIT compilation, caches)."""
DIFFERENCES = (
    "target critics: corerl and SB3 every 2 updates (the paper), SBX every update (it has no such setting)",
    "temperature lr: corerl 1e-4 (PEBBLE), SB3 and SBX 3e-4 (their lr; neither has a separate one)",
)


def _pin(threads: int) -> None:
    cores = sorted(os.sched_getaffinity(0))[:threads]
    os.sched_setaffinity(0, cores)
    os.environ["XLA_FLAGS"] = f"--xla_cpu_multi_thread_eigen={'true' if threads > 1 else 'false'}"
    os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = str(threads)


def _corerl(task: str, steps: int, threads: int, precision: str, update: str) -> dict:
    _pin(threads)
    import tempfile

    from corerl.config import apply_overrides, preset
    from corerl.tasks import task_spec
    from corerl.trainer import Trainer

    episode = task_spec(task).episode_length
    start = RANDOM_STEPS + WARMUP_STEPS
    overrides = {
        "task": task,
        "method": "env-dense",
        "steps": start + steps + episode,  # the run does not end inside the window (no summary or plot in it)
        "random_steps": RANDOM_STEPS,
        "torch_threads": threads,
        "video": False,
        "tensorboard": False,
        "progress_bar": False,
        "eval_every": 10**9,
        "checkpoint_every": 10**9,
        "sac": {"precision": precision, "update": update},
    }
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(apply_overrides(preset("metaworld"), overrides), tmp)
        t0 = time.perf_counter()
        trainer.run(until=start)  # runs on to the end of its episode
        warm, first = time.perf_counter() - t0, trainer.step
        t1 = time.perf_counter()
        trainer.run(until=first + steps)
        return {"steps": trainer.step - first, "seconds": time.perf_counter() - t1, "warmup_s": warm}


def _sb3_family(task: str, steps: int, threads: int, learner: str) -> dict:
    _pin(threads)
    import torch

    from corerl.baselines_sb3 import gym_env

    torch.set_num_threads(threads)
    settings = dict(
        learning_rate=3e-4, buffer_size=RANDOM_STEPS + WARMUP_STEPS + steps, learning_starts=RANDOM_STEPS,
        batch_size=512, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1, ent_coef="auto_0.1",
        policy_kwargs={"net_arch": [256, 256]}, seed=0, verbose=0,
    )  # fmt: skip
    if learner == "sb3":
        from stable_baselines3 import SAC

        model = SAC("MlpPolicy", gym_env(task, 0), target_update_interval=2, device="cpu", **settings)
    else:
        from sbx import SAC

        model = SAC("MlpPolicy", gym_env(task, 0), **settings)
    t0 = time.perf_counter()
    model.learn(RANDOM_STEPS + WARMUP_STEPS)
    warm = time.perf_counter() - t0
    t1 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return {"steps": steps, "seconds": time.perf_counter() - t1, "warmup_s": warm}


def _missing(learner: str) -> str | None:
    import importlib.util

    module = {"sb3": "stable_baselines3", "sbx": "sbx"}.get(learner)
    if module is None or importlib.util.find_spec(module) is not None:
        return None
    return f"not installed: pip install -e '.[bench]' ({'sbx-rl' if learner == 'sbx' else 'stable-baselines3'})"


def _run(fn, *args) -> dict:
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def bench_sac(task: str = "metaworld/sweep-into", steps: int = 2_000, threads: tuple[int, ...] = (1, 2)) -> dict:
    """One row per learner, precision and thread count (``threads`` back to back), with ratios to SBX and SB3.

    Rows: corerl float32 (the fused update; ``autograd_updates_per_s`` gives the autograd reference path on the
    same run), corerl bfloat16 where the CPU has AMX tiles, SB3 and SBX (optional ``bench`` extras; a missing one
    is a row that says so).
    """
    from corerl.machine import cpu_has_amx

    rows: list[dict] = []
    for n in threads:
        for learner, precision in (
            ("corerl", "float32"),
            ("corerl", "bfloat16"),
            ("sb3", "float32"),
            ("sbx", "float32"),
        ):
            row: dict = {"learner": learner, "precision": precision, "threads": n, "updates_per_s": None}
            if learner == "corerl" and precision == "bfloat16" and not cpu_has_amx():
                rows.append(row | {"note": "skipped: this CPU has no AMX bf16 tiles"})
                continue
            missing = _missing(learner)
            if missing:
                rows.append(row | {"note": missing})
                continue
            if learner == "corerl":
                measured = _run(_corerl, task, steps, n, precision, "fused")
                if precision == "float32":
                    reference = _run(_corerl, task, steps, n, precision, "autograd")
                    row["autograd_updates_per_s"] = round(reference["steps"] / reference["seconds"], 1)
            else:
                measured = _run(_sb3_family, task, steps, n, learner)
            row["updates_per_s"] = round(measured["steps"] / measured["seconds"], 1)
            row["warmup_s"] = round(measured["warmup_s"], 1)
            rows.append(row)
    for row in rows:
        for peer in ("sbx", "sb3"):
            base = next((r for r in rows if r["learner"] == peer and r["threads"] == row["threads"]), None)
            if row["updates_per_s"] and base and base["updates_per_s"]:
                row[f"vs_{peer}"] = round(row["updates_per_s"] / base["updates_per_s"], 2)
    return {
        "task": task,
        "timed_steps": steps,
        "random_steps": RANDOM_STEPS,
        "warmup_steps": WARMUP_STEPS,
        "differences": list(DIFFERENCES),
        "rows": rows,
    }


def format_sac(result: dict) -> str:
    """The rows as a table, with the settings and the differences that remain."""
    lines = [
        f"corerl bench sac: {result['task']}, env steps with one update each per second, {result['timed_steps']} "
        f"timed steps after {result['random_steps']} random and {result['warmup_steps']} warm-up steps",
        f"{'learner':8s} {'precision':9s} {'threads':>7s} {'updates/s':>9s} {'warm-up s':>9s} {'vs SBX':>6s} "
        f"{'vs SB3':>6s}  note",
    ]
    for r in result["rows"]:
        rate = "-" if r["updates_per_s"] is None else f"{r['updates_per_s']:.1f}"
        note = r.get("note", "")
        if "autograd_updates_per_s" in r:
            note = f"autograd path: {r['autograd_updates_per_s']:.1f}/s"
        lines.append(
            f"{r['learner']:8s} {r['precision']:9s} {r['threads']:>7d} {rate:>9s} {r.get('warmup_s', '-')!s:>9s} "
            f"{r.get('vs_sbx', '-')!s:>6s} {r.get('vs_sb3', '-')!s:>6s}  {note}"
        )
    lines += [f"difference: {d}" for d in result["differences"]]
    if "machine" in result:
        m = result["machine"]
        lines.append(f"machine: {m['cpu']}, {m['cpus']} cores, AMX {'yes' if m['amx'] else 'no'}, torch {m['torch']}")
    return "\n".join(lines)


def json_rows(result: dict) -> str:
    """``--json``: the rows as a JSON list of ``{learner, precision, threads, updates_per_s, ...}``."""
    return json.dumps(result["rows"], indent=2)
