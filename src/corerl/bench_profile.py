"""``corerl bench profile``: where one steady-state ``env-dense`` SAC step's time goes, part by part.

The parts: the env step (MetaWorld's physics, reward and observation building, the last also on its own), acting,
storing the transition, sampling the batch, each network's forward and backward pass of the fused update, Adam,
the target update, the episode ends (logging) and the loop (the rest). Each part of the update is set beside its
matmul FLOPs: the time those FLOPs take at this CPU's own matmul rate (a 1024 x 256 x 256 float32 product measured
in the same process), so that ``matmul share`` says how much of the part is the arithmetic it cannot avoid.
"""

from __future__ import annotations

import functools
import tempfile
import time

from corerl.bench_sac import RANDOM_STEPS, WARMUP_STEPS, _pin, env_dense_trainer

UPDATE_PARTS = ("actor forward", "target forward", "critic forward", "critic backward", "actor backward")
"""The fused update's parts that hold its matmuls (``corerl.rl.fused``)."""


def update_flops(obs: int, act: int, hidden_layers: int, units: int, batch: int, members: int = 2) -> dict:
    """Matmul FLOPs of each part of one fused update (2 per multiply-add), from the networks' shapes.

    The actor runs over ``2B`` rows; the target critics over ``B``; the critics over ``2B`` with the observations'
    share of the first layer once; the critic backward takes weight gradients from the critic loss's ``B`` rows,
    input gradients through every member for those rows and through the chosen member for the actor loss's rows;
    the actor backward takes both from its ``B`` loss rows.
    """
    actor = [obs] + [units] * hidden_layers + [2 * act]
    critic = [obs + act] + [units] * hidden_layers + [1]

    def macs(sizes: list[int]) -> int:
        return sum(a * b for a, b in zip(sizes, sizes[1:], strict=False))

    def above_first(sizes: list[int]) -> int:
        return macs(sizes[1:])

    b = batch
    parts = {
        "actor forward": 2 * b * macs(actor),
        "target forward": members * b * macs(critic),
        "critic forward": members * (b * obs * units + 2 * b * act * units + 2 * b * above_first(critic)),
        "critic backward": members * b * macs(critic) + members * b * above_first(critic)
        + b * above_first(critic) + b * act * units,
        "actor backward": b * macs(actor) + b * above_first(actor),
    }  # fmt: skip
    return {k: 2.0 * v for k, v in parts.items()}


def matmul_gflops(repeats: int = 30) -> float:
    """This CPU's float32 matmul rate at the update's commonest shape (1024 x 256 x 256), median of ``repeats``."""
    import torch

    a, w = torch.randn(1024, 256), torch.randn(256, 256)
    out = torch.empty(1024, 256)
    times = []
    for i in range(repeats + 5):
        t = time.perf_counter()
        torch.mm(a, w, out=out)
        if i >= 5:
            times.append(time.perf_counter() - t)
    return 2 * 1024 * 256 * 256 / sorted(times)[len(times) // 2] / 1e9


def _timed(split, part: str, fn):
    @functools.wraps(fn)
    def run(*args, **kwargs):
        with split(part):
            return fn(*args, **kwargs)

    return run


def _profile(task: str, steps: int, threads: int, sac: dict | None = None) -> dict:
    _pin(threads)
    from corerl.timing import WallSplit

    start = RANDOM_STEPS + WARMUP_STEPS
    with tempfile.TemporaryDirectory() as tmp:
        trainer = env_dense_trainer(task, start + steps, threads, tmp, sac)
        trainer.run(until=start)
        split = WallSplit()
        trainer.sac._fused.clock = split
        hooks = [
            (trainer.task, "step", "env step (physics, reward)"),
            (trainer.sac, "act", "acting"),
            (trainer.sac, "update", "update: noise and dispatch"),
            (trainer.buffer, "add", "storing the transition"),
            (trainer.buffer, "sample", "sampling the batch"),
            (trainer, "_end_episode", "episode ends (logging)"),
        ]
        env = getattr(trainer.task, "env", None)
        if env is not None and hasattr(env, "_get_obs"):  # MetaWorld
            hooks.append((env, "_get_obs", "env: observation building"))
        for owner, name, part in hooks:
            setattr(owner, name, _timed(split, part, getattr(owner, name)))
        first, t0 = trainer.step, time.perf_counter()
        trainer.run(until=first + steps)
        wall, done = time.perf_counter() - t0, trainer.step - first
        cfg, spec = trainer.config.sac, trainer.spec
        flops = update_flops(spec.observation_dim, spec.action_dim, cfg.hidden_layers, cfg.hidden_units, cfg.batch_size)
        peak = matmul_gflops()
    seconds = split.split(wall)
    seconds["loop (the rest)"] = seconds.pop("other")
    rows = []
    for part, total in seconds.items():
        ms = 1e3 * total / done
        row = {"part": part, "ms_per_step": round(ms, 3), "share": round(total / wall, 3)}
        if part in flops:
            at_peak = flops[part] / peak / 1e6
            row |= {"mflop": round(flops[part] / 1e6, 1), "ms_at_matmul_rate": round(at_peak, 3)}
            row["matmul_share"] = round(at_peak / ms, 2) if ms else None
        rows.append(row)
    update_ms = sum(r["ms_per_step"] for r in rows if r["part"] in UPDATE_PARTS)
    at_rate = sum(r.get("ms_at_matmul_rate", 0.0) for r in rows)
    return {
        "task": task,
        "threads": threads,
        "steps": done,
        "steps_per_s": round(done / wall, 1),
        "ms_per_step": round(1e3 * wall / done, 2),
        "matmul_gflops": round(peak, 1),
        "update_mflop": round(sum(flops.values()) / 1e6, 1),
        "matmul_share_of_update_parts": round(at_rate / update_ms, 2) if update_ms else None,
        "matmul_share_of_step": round(at_rate / (1e3 * wall / done), 2),
        "rows": rows,
    }


def bench_profile(
    task: str = "metaworld/sweep-into", steps: int = 1_000, threads: int = 1, hidden_layers: int | None = None
) -> dict:
    """Profile ``steps`` steady-state steps (after the random and warm-up steps) in a fresh pinned process, SAC with
    ``hidden_layers`` × 256 networks (default: the ``metaworld`` preset's)."""
    from corerl.bench_sac import _run, default_layers
    from corerl.machine import cpu_name

    layers = default_layers(hidden_layers)
    return _run(_profile, task, steps, threads, {"hidden_layers": layers}) | {
        "cpu": cpu_name(),
        "hidden_layers": layers,
    }


def format_profile(result: dict) -> str:
    """The parts as a table, largest first, with the update's FLOPs and the matmul shares."""
    lines = [
        f"corerl bench profile: env-dense SAC ({result.get('hidden_layers', 2)} hidden layers) on {result['task']}, "
        f"{result['threads']} thread(s), "
        f"{result['steps']} steady-state steps, {result['ms_per_step']} ms a step ({result['steps_per_s']} steps/s), "
        f"on {result['cpu']}",
        f"matmul rate {result['matmul_gflops']} GFLOP/s (1024 x 256 x 256); one update {result['update_mflop']} MFLOP; "
        f"matmul share: {result['matmul_share_of_update_parts']} of the update's network parts, "
        f"{result['matmul_share_of_step']} of the step",
        f"{'part':30s} {'ms/step':>8s} {'share':>6s} {'MFLOP':>7s} {'ms at rate':>10s} {'matmul share':>12s}",
    ]
    for r in sorted(result["rows"], key=lambda r: -r["ms_per_step"]):
        lines.append(
            f"{r['part']:30s} {r['ms_per_step']:8.3f} {100 * r['share']:5.1f}% {r.get('mflop', ''):>7} "
            f"{r.get('ms_at_matmul_rate', ''):>10} {r.get('matmul_share', ''):>12}"
        )
    return "\n".join(lines)
