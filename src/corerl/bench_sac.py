"""``corerl bench sac``: steady-state SAC steps per second of corerl, Stable-Baselines3 and SBX, side by side.

Every learner runs ``env-dense`` SAC on the same task with the paper's settings (2 x 256 ReLU MLPs, batch 512,
lr 3e-4, gamma 0.99, tau 0.005, initial temperature 0.1, one update per env step) in a fresh process pinned to
``threads`` cores (CPU affinity, and torch / XLA threads to match). The clock starts after the random steps and a
warm-up (the first updates, JIT compilation included), which is reported on its own; the rate is env steps with an
update each per second, what bounds a run. Each learner is measured several times, the learners taking turns, and
a row reports the median with its range. Differences that remain are listed in ``DIFFERENCES``.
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


def default_layers(hidden_layers: int | None) -> int:
    """``hidden_layers``, or the ``metaworld`` preset's SAC depth when None: what every bench learner is built with."""
    from corerl.config import preset

    return hidden_layers or preset("metaworld").sac.hidden_layers


def _pin(threads: int) -> None:
    cores = sorted(os.sched_getaffinity(0))[:threads]
    os.sched_setaffinity(0, cores)
    os.environ["XLA_FLAGS"] = f"--xla_cpu_multi_thread_eigen={'true' if threads > 1 else 'false'}"
    os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = str(threads)


def env_dense_trainer(task: str, steps: int, threads: int, folder: str, sac: dict | None = None):
    """A :class:`~corerl.trainer.Trainer` of ``env-dense`` SAC with the paper's settings and nothing else to do (no
    evaluation, checkpoint, video or logging beside metrics.csv) whose run does not end inside ``steps``."""
    from corerl.config import apply_overrides, preset
    from corerl.tasks import task_spec
    from corerl.trainer import Trainer

    overrides = {
        "task": task,
        "method": "env-dense",
        "steps": steps + task_spec(task).episode_length,  # (no summary or plot inside the window)
        "random_steps": RANDOM_STEPS,
        "torch_threads": threads,
        "video": False,
        "tensorboard": False,
        "progress_bar": False,
        "eval_every": 10**9,
        "checkpoint_every": 10**9,
        "sac": sac or {},
    }
    return Trainer(apply_overrides(preset("metaworld"), overrides), folder)


def _corerl(task: str, steps: int, threads: int, precision: str, update: str, layers: int) -> dict:
    _pin(threads)
    import tempfile

    start = RANDOM_STEPS + WARMUP_STEPS
    sac = {"precision": precision, "update": update, "hidden_layers": layers}
    with tempfile.TemporaryDirectory() as tmp:
        trainer = env_dense_trainer(task, start + steps, threads, tmp, sac)
        t0 = time.perf_counter()
        trainer.run(until=start)  # runs on to the end of its episode
        warm, first = time.perf_counter() - t0, trainer.step
        t1 = time.perf_counter()
        trainer.run(until=first + steps)
        return {"steps": trainer.step - first, "seconds": time.perf_counter() - t1, "warmup_s": warm}


def _sb3_family(task: str, steps: int, threads: int, learner: str, layers: int) -> dict:
    _pin(threads)
    import torch

    from corerl.baselines_sb3 import gym_env, sac_settings

    torch.set_num_threads(threads)
    settings = sac_settings(RANDOM_STEPS + WARMUP_STEPS + steps, RANDOM_STEPS, layers, seed=0)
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


LEARNERS = ("corerl", "corerl-autograd", "sb3", "sbx")
"""What ``bench sac`` can measure: corerl's fused float32 update, its autograd reference path, SB3 and SBX."""


def _measure(learner: str, task: str, steps: int, threads: int, precision: str, layers: int) -> dict:
    if learner == "corerl":
        return _run(_corerl, task, steps, threads, precision, "fused", layers)
    if learner == "corerl-autograd":
        return _run(_corerl, task, steps, threads, precision, "autograd", layers)
    return _run(_sb3_family, task, steps, threads, learner, layers)


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


def bench_sac(
    task: str = "metaworld/sweep-into",
    steps: int = 2_000,
    threads: tuple[int, ...] = (1, 2),
    repeats: int = 3,
    learners: tuple[str, ...] = LEARNERS,
    hidden_layers: int | None = None,
) -> dict:
    """One row per learner, precision and thread count, each learner measured ``repeats`` times, every learner with
    ``hidden_layers`` × 256 networks (default: the ``metaworld`` preset's).

    The learners of a thread count take turns (the order rotates from one repeat to the next), each measurement
    in a fresh process, so that a slow minute of a shared machine falls on all of them. A row reports the median
    rate, its range and spread, its ratios to SBX and SB3 by the medians, and ``paired_vs_sbx``: the median of
    the ratios within a repeat (learners measured minutes apart), the figure least moved by the machine's drift.
    corerl bfloat16 is a row where the CPU has AMX tiles; a missing optional learner is a row that says so.
    """
    from corerl.machine import cpu_has_amx, cpu_name

    unknown = sorted(set(learners) - set(LEARNERS))
    if unknown:
        raise ValueError(f"unknown learners {unknown}; choose from {', '.join(LEARNERS)}")
    kinds = [(name, "float32") for name in learners]
    if "corerl" in learners:
        kinds.insert(learners.index("corerl") + 1, ("corerl", "bfloat16"))
    cpu = cpu_name()
    layers = default_layers(hidden_layers)
    rows: list[dict] = []
    for n in threads:
        runs: dict[tuple[str, str], list[dict]] = {}
        notes: dict[tuple[str, str], str] = {}
        for kind in kinds:
            learner, precision = kind
            if precision == "bfloat16" and not cpu_has_amx():
                notes[kind] = "skipped: this CPU has no AMX bf16 tiles"
            elif _missing(learner):
                notes[kind] = _missing(learner)
        measured = [k for k in kinds if k not in notes]
        for r in range(repeats):
            shift = r % max(len(measured), 1)
            for learner, precision in measured[shift:] + measured[:shift]:
                runs.setdefault((learner, precision), []).append(
                    _measure(learner, task, steps, n, precision, layers) | {"repeat": r}
                )
        for kind in kinds:
            learner, precision = kind
            row: dict = {"learner": learner, "precision": precision, "threads": n, "cpu": cpu, "updates_per_s": None}
            if kind in notes:
                rows.append(row | {"note": notes[kind]})
                continue
            rates = [round(m["steps"] / m["seconds"], 1) for m in runs[kind]]
            median = _median(rates)
            row |= {
                "updates_per_s": round(median, 1),
                "runs_per_s": rates,
                "range": [min(rates), max(rates)],
                "spread_pct": round(100 * (max(rates) - min(rates)) / median, 1),
                "warmup_s": round(_median([m["warmup_s"] for m in runs[kind]]), 1),
            }
            rows.append(row)
        sbx = runs.get(("sbx", "float32"))
        for row in rows:
            if row["threads"] == n and row.get("runs_per_s") and sbx and row["learner"] != "sbx":
                paired = [mine / (m["steps"] / m["seconds"]) for mine, m in zip(row["runs_per_s"], sbx, strict=True)]
                row["paired_vs_sbx"] = round(_median(paired), 2)
    for row in rows:
        for peer in ("sbx", "sb3"):
            base = next((r for r in rows if r["learner"] == peer and r["threads"] == row["threads"]), None)
            if row["updates_per_s"] and base and base["updates_per_s"]:
                row[f"vs_{peer}"] = round(row["updates_per_s"] / base["updates_per_s"], 2)
    return {
        "task": task,
        "cpu": cpu,
        "timed_steps": steps,
        "random_steps": RANDOM_STEPS,
        "warmup_steps": WARMUP_STEPS,
        "repeats": repeats,
        "hidden_layers": layers,
        "differences": list(DIFFERENCES),
        "rows": rows,
    }


def format_sac(result: dict) -> str:
    """The rows as a table (medians, with range and spread), with the settings and the differences that remain."""
    lines = [
        f"corerl bench sac: {result['task']}, env steps with one update each per second, {result['timed_steps']} "
        f"timed steps after {result['random_steps']} random and {result['warmup_steps']} warm-up steps, "
        f"median of {result.get('repeats', 1)} alternating runs per learner, {result.get('hidden_layers', 2)} "
        f"hidden layers of 256 for every learner, on {result.get('cpu', 'this CPU')}",
        f"{'learner':15s} {'precision':9s} {'threads':>7s} {'updates/s':>9s} {'range':>11s} {'spread':>6s} "
        f"{'warm-up s':>9s} {'vs SBX':>6s} {'paired':>6s} {'vs SB3':>6s}  note",
    ]
    for r in result["rows"]:
        rate = "-" if r["updates_per_s"] is None else f"{r['updates_per_s']:.1f}"
        span = f"{r['range'][0]:.1f}-{r['range'][1]:.1f}" if "range" in r else "-"
        spread = f"{r['spread_pct']:.0f}%" if "spread_pct" in r else "-"
        lines.append(
            f"{r['learner']:15s} {r['precision']:9s} {r['threads']:>7d} {rate:>9s} {span:>11s} {spread:>6s} "
            f"{r.get('warmup_s', '-')!s:>9s} {r.get('vs_sbx', '-')!s:>6s} {r.get('paired_vs_sbx', '-')!s:>6s} "
            f"{r.get('vs_sb3', '-')!s:>6s}  {r.get('note', '')}"
        )
    lines += [f"difference: {d}" for d in result["differences"]]
    if "machine" in result:
        m = result["machine"]
        lines.append(f"machine: {m['cpu']}, {m['cpus']} cores, AMX {'yes' if m['amx'] else 'no'}, torch {m['torch']}")
    return "\n".join(lines)


def json_rows(result: dict) -> str:
    """``--json``: the rows as a JSON list of ``{learner, precision, threads, cpu, updates_per_s, range, ...}``."""
    return json.dumps(result["rows"], indent=2)
