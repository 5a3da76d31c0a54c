"""``corerl bench``: measurements run side by side with their baseline in one command, reported as ratios.

- ``relabel``: a typical 3-component formal-reward program over N transitions, batched in the sandbox vs the
  per-transition loop (timed on a slice, extrapolated), the paper's relabel of the whole buffer.
- ``render``: per-frame cost of the fast renderer (shadows, reflections, MSAA off) vs MuJoCo's defaults.
- ``reward-model``: the residual CNN ensemble's training pass and a relabel chunk's scoring with glibc's default
  allocator vs corerl's retained memory (fresh processes, taking turns); members in sequence vs one grouped
  convolution.
- ``memory``: peak RSS of a ``core`` run configured for 500k MetaWorld steps with every buffer filled.
- ``frames``: a short ``core`` run storing 48 px frames (corerl) vs 300 px (the authors' code): time and memory.
- ``lockstep``: F_c's candidates' networks as one batched ensemble vs one after the other, forward and backward.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time

import numpy as np

TYPICAL_PROGRAM = """
import numpy as np
def reward_function(observation, action, target_pos):
    hand_pos = observation[0:3]
    obj_pos = observation[4:7]
    reach_temperature = 0.1
    place_temperature = 0.2
    reach = 0.3 * np.exp(-np.linalg.norm(hand_pos - obj_pos) / reach_temperature)
    place = 0.6 * np.exp(-np.linalg.norm(obj_pos - target_pos) / place_temperature)
    effort = -0.1 * np.sum(np.square(action)) / 4
    total = reach + place + effort
    return total, {"reach": reach, "place": place, "effort": effort}
"""


def bench_relabel(transitions: int = 500_000, loop_sample: int = 20_000) -> dict:
    """Seconds to relabel ``transitions`` with the sandboxed batch path vs a per-transition loop."""
    from corerl.rewards import compile_reward_program

    rng = np.random.default_rng(0)
    obs = rng.normal(0, 0.3, (transitions, 39)).astype(np.float32)
    act = rng.uniform(-1, 1, (transitions, 4)).astype(np.float32)
    program = compile_reward_program(TYPICAL_PROGRAM)
    program(obs[:64], act[:64], obs[:64, 36:39])  # decides the mode once
    start = time.perf_counter()
    total, _ = program(obs, act, obs[:, 36:39])
    batched = time.perf_counter() - start
    scope: dict = {"np": np}
    exec(TYPICAL_PROGRAM, scope)  # trusted benchmark code: the baseline loop runs in-process, without IPC
    fn = scope["reward_function"]
    loop_sample = min(loop_sample, transitions)
    o, a = obs[:loop_sample].astype(np.float64), act[:loop_sample].astype(np.float64)
    start = time.perf_counter()
    ref = np.array([fn(o[i], a[i], o[i, 36:39])[0] for i in range(loop_sample)])
    loop = (time.perf_counter() - start) * transitions / loop_sample
    assert np.allclose(ref, total[:loop_sample], rtol=1e-6)
    program.close()
    return {
        "transitions": transitions,
        "mode": program.mode,
        "batched_s": round(batched, 3),
        "loop_s_extrapolated": round(loop, 1),
        "speedup": round(loop / batched, 1),
    }


def _plain_scene(task):
    """The task's model and data with MuJoCo's default visual quality (shadows, 4x multisampling), same state."""
    import mujoco

    if hasattr(task, "env"):  # MetaWorld: a second instance, untouched by the fast renderer's settings
        return task.env.model, task.env.data
    from corerl.tasks.deformable.base import VISUAL

    model = mujoco.MjModel.from_xml_string(task._xml().replace(VISUAL, ""))
    data = mujoco.MjData(model)
    return model, data


def bench_render(task_name: str = "metaworld/sweep-into", frames: int = 100) -> dict:
    """ms per frame at the VLM size and 48 px: the fast renderer vs a plain ``mujoco.Renderer`` with MuJoCo's
    default quality; plus the task's env step time under random actions."""
    import mujoco

    import corerl  # noqa: F401  (GL backend)
    from corerl.tasks import make_task

    fast_task, plain_task = make_task(task_name, 0), make_task(task_name, 0)
    fast_task.reset()
    plain_task.reset()
    model, data = _plain_scene(plain_task)
    if not hasattr(plain_task, "env"):
        data.qpos[:], data.mocap_pos[:] = fast_task.data.qpos, fast_task.data.mocap_pos
        mujoco.mj_forward(model, data)
    camera = mujoco.MjvCamera()
    spec = plain_task.spec.camera
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:], camera.distance, camera.azimuth, camera.elevation = (
        spec.lookat,
        spec.distance,
        spec.azimuth,
        spec.elevation,
    )
    out: dict = {"task": task_name}
    for size in (fast_task.spec.vlm_image_size, 48):
        fast_task.render(size)
        start = time.perf_counter()
        for _ in range(frames):
            fast_task.render(size)
        out[f"fast_{size}px_ms"] = round(1000 * (time.perf_counter() - start) / frames, 2)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), size)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), size)
        plain = mujoco.Renderer(model, height=size, width=size)
        plain.update_scene(data, camera)
        plain.render()
        start = time.perf_counter()
        for _ in range(frames):
            plain.update_scene(data, camera)
            plain.render()
        out[f"mujoco_default_{size}px_ms"] = round(1000 * (time.perf_counter() - start) / frames, 2)
        plain.close()
        out[f"speedup_{size}px"] = round(out[f"mujoco_default_{size}px_ms"] / out[f"fast_{size}px_ms"], 1)
    rng = np.random.default_rng(0)
    fast_task.reset()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < 3.0:
        if fast_task.step(rng.uniform(-1, 1, fast_task.spec.action_dim)).truncated:
            fast_task.reset()
        steps += 1
    out["env_step_ms_random_actions"] = round(1000 * (time.perf_counter() - start) / steps, 2)
    return out


def cnn_flops(net, size: int) -> tuple[int, int]:
    """``(forward, first layer)`` FLOPs (2 per multiply-add) of one frame of ``size`` px through one member ``net``
    of the residual CNN, from its convolutions' and linear layer's output shapes."""
    import torch
    from torch import nn

    flops: list[int] = []

    def count(layer, _, out):
        if isinstance(layer, nn.Conv2d):
            per_output = layer.in_channels // layer.groups * layer.kernel_size[0] * layer.kernel_size[1]
            flops.append(2 * out.numel() * per_output)
        elif isinstance(layer, nn.Linear):
            flops.append(2 * layer.in_features * layer.out_features)

    hooks = [m.register_forward_hook(count) for m in net if isinstance(m, nn.Conv2d | nn.Linear)]
    with torch.no_grad():
        net(torch.zeros(1, 3, size, size))
    for hook in hooks:
        hook.remove()
    return sum(flops), flops[0]


def _reward_model_child(frames: int, size: int, threads: int, retain: bool) -> dict:
    """In a fresh process: ms of one reward-model training pass (forward + backward of 3 members on ``frames``
    frames each; sequential members and one grouped convolution) and of scoring ``4 * frames`` frames with the
    ensemble (a relabel's chunk), with glibc's default allocator or with :func:`retain_freed_memory`."""
    import torch
    from torch import nn

    from corerl.machine import retain_freed_memory
    from corerl.rewards.residual import EnsembleCNN, ResidualRewardModel

    retained = retain_freed_memory() if retain else False
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    seq = EnsembleCNN(3, size)
    grouped = nn.Sequential(
        nn.Conv2d(9, 48, 5, 3, groups=3), nn.ReLU(), nn.Conv2d(48, 96, 3, 2, groups=3), nn.ReLU(),
        nn.Conv2d(96, 192, 3, 2, groups=3), nn.ReLU(), nn.Conv2d(192, 384, 3, 2, groups=3), nn.ReLU(),
    )  # fmt: skip
    scorer = ResidualRewardModel(3, size)
    x = torch.randint(0, 256, (3, frames, size, size, 3), dtype=torch.uint8)
    shown = torch.randint(0, 256, (4 * frames, size, size, 3), dtype=torch.uint8)

    def run_grouped():
        inp = x.permute(1, 0, 4, 2, 3).reshape(frames, 9, size, size).float() / 255
        grouped(inp).sum().backward()

    runs = {
        "train_ms": lambda: seq(x).sum().backward(),
        "grouped_train_ms": run_grouped,
        "score_ms": lambda: scorer.reward(shown),
    }
    from corerl.bench_profile import matmul_gflops

    rate = matmul_gflops(200)  # before the passes and after them: the VM's speed drifts
    out: dict = {"retained": retained}
    for name, fn in runs.items():
        fn()
        start = time.perf_counter()
        for _ in range(3):
            fn()
        out[name] = round(1000 * (time.perf_counter() - start) / 3, 1)
    forward, first = cnn_flops(seq.nets[0], size)
    # training: forward, weight gradients (as many FLOPs) and input gradients (no frame gradient for the first layer)
    out["train_gflop"] = 3 * frames * (3 * forward - first) / 1e9
    out["score_gflop"] = 3 * 4 * frames * forward / 1e9
    out["matmul_gflop_per_s"] = round(max(rate, matmul_gflops(200)), 1)
    return out


def bench_reward_model(frames: int = 1280, size: int = 48, threads: int = 2, repeats: int = 2) -> dict:
    """The 3-member CNN's training pass and a relabel chunk's scoring, ms, with glibc's default allocator and with
    corerl's (:func:`~corerl.machine.retain_freed_memory`, which every training process applies), each in fresh
    processes taking turns ``repeats`` times (the fastest of each kept); and sequential members vs one grouped
    convolution."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    best: dict[str, dict] = {}
    for _ in range(repeats):
        for name, retain in (("glibc_default", False), ("retained", True)):
            with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
                row = pool.submit(_reward_model_child, frames, size, threads, retain).result()
            kept = best.setdefault(name, row)
            for key, value in row.items():
                if key.endswith("_ms"):
                    kept[key] = min(kept[key], value)
            kept["matmul_gflop_per_s"] = max(kept["matmul_gflop_per_s"], row["matmul_gflop_per_s"])
    forward_mflop = best["retained"]["score_gflop"] * 1e3 / (3 * 4 * frames)  # scoring: forward passes only
    for kept in best.values():  # the fastest pass's rate
        for part in ("train", "score"):
            kept[f"{part}_gflop_per_s"] = round(kept[f"{part}_gflop"] / kept[f"{part}_ms"] * 1000, 1)
            kept[f"{part}_gflop"] = round(kept[f"{part}_gflop"], 3)
    default, retained = best["glibc_default"], best["retained"]
    return {
        "frames": frames,
        "size": size,
        "threads": threads,
        **{name: best[name] for name in best},
        "train_speedup": round(default["train_ms"] / retained["train_ms"], 2),
        "score_speedup": round(default["score_ms"] / retained["score_ms"], 2),
        "grouped_vs_sequential": round(retained["grouped_train_ms"] / retained["train_ms"], 2),
        "forward_mflop_per_frame": round(forward_mflop, 3),
        "note": "*_gflop_per_s: the pass's convolution and linear FLOPs over its fastest time; matmul_gflop_per_s: the "
        "highest median rate of a 1024 x 256 x 256 float32 matmul, measured before and after the passes in the same "
        "processes at the same threads",
    }


def _lockstep_networks(agents: int, rows: int, obs_dim: int, act_dim: int) -> list:
    """``agents`` SAC agents' critics (``2 * agents`` members) and actors (``agents``) as two ensembles, each with
    its inputs: ``[(critic, x), (actor, x)]``."""
    import torch

    from corerl.rl.networks import EnsembleMLP

    critic = EnsembleMLP(2 * agents, obs_dim + act_dim, 1, 2, 256)
    actor = EnsembleMLP(agents, obs_dim, 2 * act_dim, 2, 256)
    return [(critic, torch.randn(2 * agents, rows, obs_dim + act_dim)), (actor, torch.randn(agents, rows, obs_dim))]


def bench_lockstep(
    candidates: int = 4, rows: int = 1024, obs_dim: int = 39, act_dim: int = 4, threads: int = 1, turns: int = 30
) -> dict:
    """Would training F_c's candidates in lockstep make a candidate's step cheaper? ms of the networks' forward and
    backward for ``candidates`` SAC agents (2 critics and an actor each, the paper's 2 × 256 hidden layers, ``rows``
    rows per member, each member its own input): every agent's networks as one ensemble (``2K`` critic members,
    ``K`` actor members, one batched call per layer) vs ``K`` agents one after the other (the critic pair batched,
    as a run's update does; the actor a one-member ensemble, a batched call where a run's actor makes a plain one).
    Paired turns in this process, ``threads`` torch threads; the median of the paired ratios."""
    import torch

    torch.set_num_threads(threads)
    torch.manual_seed(0)

    def step(pairs: list) -> None:
        for net, x in pairs:
            net(x).square().sum().backward()

    together = _lockstep_networks(candidates, rows, obs_dim, act_dim)
    apart = [_lockstep_networks(1, rows, obs_dim, act_dim) for _ in range(candidates)]
    runs = {"lockstep": lambda: step(together), "sequential": lambda: [step(p) for p in apart]}
    times: dict[str, list[float]] = {name: [] for name in runs}
    for turn in range(turns + 2):
        for name in list(runs)[:: 1 if turn % 2 else -1]:  # the order alternates
            start = time.perf_counter()
            runs[name]()
            if turn >= 2:  # two warm-up turns
                times[name].append(1000 * (time.perf_counter() - start))
    ratios = [a / b for a, b in zip(times["lockstep"], times["sequential"], strict=True)]
    quartiles = np.percentile(ratios, [25, 50, 75])
    return {
        "candidates": candidates,
        "rows": rows,
        "threads": threads,
        "paired_turns": len(ratios),
        **{f"{name}_ms": round(float(np.median(t)), 2) for name, t in times.items()},
        "lockstep_over_sequential": round(float(quartiles[1]), 3),
        "ratio_iqr": [round(float(q), 3) for q in (quartiles[0], quartiles[2])],
    }


def _memory_child(steps: int) -> None:
    import torch

    from corerl.config import apply_overrides, preset
    from corerl.trainer import Trainer

    config = apply_overrides(
        preset("metaworld"),
        {
            "task": "metaworld/drawer-open",
            "method": "core",
            "steps": steps,
            "video": False,
            "tensorboard": False,
            "progress_bar": False,
        },
    )
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, tmp)
        buf = trainer.buffer
        with torch.no_grad():  # fill every preallocated buffer as a finished run would have
            for name in ("obs", "next_obs", "action", "rewards", "not_done"):
                getattr(buf, name).fill_(0.5)
            buf.frames.fill_(128)
        buf.sim_states.fill(0.5)
        buf.progress.fill(0.5)
        buf.size = buf.capacity
        buf.episode[:] = np.arange(buf.capacity) // 500
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        residual = trainer.modules["residual"]
        residual.model.updates = 1  # relabel the full buffer with the (untrained) ensemble, as after a session
        start = time.perf_counter()
        trainer.relabel("residual")
        relabel_s = time.perf_counter() - start
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        print(
            json.dumps(
                {
                    "steps": steps,
                    "frame_size": config.frame_size,
                    "frames_gb": buf.frames.numel() / 2**30,
                    "rss_after_fill_gb": round(before, 2),
                    "peak_rss_gb": round(peak, 2),
                    "full_residual_relabel_s": round(relabel_s, 1),
                }
            )
        )


def bench_memory(steps: int = 500_000) -> dict:
    """Peak RSS of a ``core`` run whose buffers are sized for ``steps`` and filled (in a fresh process)."""
    done = subprocess.run(
        [sys.executable, "-c", f"from corerl.bench import _memory_child; _memory_child({steps})"],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def _corerl_steps_per_s(
    task: str, method: str, steps: int, threads: int, preset_name: str = "metaworld", extra: dict | None = None
) -> tuple[float, float]:
    import tempfile

    from corerl.config import apply_overrides, preset
    from corerl.trainer import Trainer

    overrides = {
        "task": task,
        "method": method,
        "steps": steps,
        "torch_threads": threads,
        "video": False,
        "tensorboard": False,
        "progress_bar": False,
        "eval_every": 10 * steps,
        "checkpoint_every": 10 * steps,
        "eval_episodes": 1,
        **(extra or {}),
    }
    config = apply_overrides(preset(preset_name), overrides)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, tmp)
        start = time.perf_counter()
        trainer.run()
        wall = time.perf_counter() - start
    return steps / wall, wall


def bench_layout(task: str = "metaworld/drawer-open", steps: int = 4000, cores: int = 2) -> dict:
    """Summed steps/s of ``cores`` concurrent single-thread runs vs one run with ``cores`` torch threads.

    The two layouts a sweep on a ``cores``-core machine can choose (``corerl sweep --cpus-per-trial 1`` or
    ``cores``): ``env-dense`` with the paper's SAC settings, the first ``random_steps`` included, back to back.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(cores, mp_context=multiprocessing.get_context("spawn")) as pool:
        start = time.perf_counter()
        parallel = list(
            pool.map(_corerl_steps_per_s, [task] * cores, ["env-dense"] * cores, [steps] * cores, [1] * cores)
        )
        parallel_wall = time.perf_counter() - start
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        single, single_wall = pool.submit(_corerl_steps_per_s, task, "env-dense", steps, cores).result()
    summed = cores * steps / parallel_wall
    return {
        "task": task,
        "steps_per_run": steps,
        f"{cores}_runs_x_1_thread_steps_per_s_summed": round(summed, 1),
        "per_run_steps_per_s": [round(r[0], 1) for r in parallel],
        f"1_run_x_{cores}_threads_steps_per_s": round(single, 1),
        "ratio_parallel_over_single": round(summed / single, 2),
        "single_wall_s": round(single_wall, 1),
    }


def bench_overhead(task: str = "metaworld/drawer-open", steps: int = 6000, threads: int = 2) -> dict:
    """Wall time of ``core`` (offline stand-ins, the authors' schedule) vs ``env-dense`` at equal steps, the F_c
    search excluded (``--frm.candidate-fraction 0``) and the warm-up shortened to 1,000 steps so that the window
    holds the switch (first session, relabel, critic reset) and one more session: what CoRe adds per step."""
    extra = {"frm": {"candidate_fraction": 0.0}, "core": {"warmup_steps": 1_000}}
    _, core_wall = _corerl_steps_per_s(task, "core", steps, threads, extra=extra)
    _, dense_wall = _corerl_steps_per_s(task, "env-dense", steps, threads)
    return {
        "task": task,
        "steps": steps,
        "threads": threads,
        "core_s": round(core_wall, 1),
        "env_dense_s": round(dense_wall, 1),
        "ratio": round(core_wall / dense_wall, 2),
        "note": "authors' schedule (N=4000, M=25000), warm-up 1,000 steps: sessions at 2,000 and 6,000; F_c excluded",
    }


def _frames_child(task: str, size: int, steps: int, threads: int) -> dict:
    """One short ``core`` run storing ``size``-pixel frames, in this (fresh) process: its wall split and peak RSS."""
    import tempfile

    from corerl.config import apply_overrides, preset
    from corerl.trainer import Trainer

    config = apply_overrides(
        preset("metaworld"),
        {
            "task": task,
            "method": "core",
            "steps": steps,
            "frame_size": size,
            "torch_threads": threads,
            "video": False,
            "tensorboard": False,
            "progress_bar": False,
            "eval_every": 10 * steps,
            "checkpoint_every": 10 * steps,
            "eval_episodes": 1,
            "random_steps": steps // 4,
            "core": {"warmup_steps": steps // 4},
            "frm": {"candidate_fraction": 0.0},
            "rrm": {"query_every": steps // 4},
        },
    )
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, tmp)
        start = time.perf_counter()
        summary = trainer.run()
        wall = time.perf_counter() - start
    return {
        "frame_size": size,
        "wall_s": round(wall, 1),
        "split_s": {k: round(v, 1) for k, v in summary["wall_split_s"].items()},
        "frame_bytes_per_step": size * size * 3,
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "labels": summary["labels"],
    }


def bench_frames(task: str = "metaworld/drawer-open", steps: int = 4000, sizes=(48, 300), threads: int = 2) -> dict:
    """The stored frame's side, corerl's 48 px vs the authors' 300 px: the same short ``core`` run at each size (one
    fresh process each; random steps and the warm-up a quarter of the run each, then sessions every quarter), its wall
    time and split,
    its peak memory, and what a 500k run's frames (and the authors' 200k-transition buffer) would hold."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    runs = []
    for size in sizes:
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            runs.append(pool.submit(_frames_child, task, size, steps, threads).result())
    base = runs[0]
    for run in runs:
        run["wall_ratio"] = round(run["wall_s"] / base["wall_s"], 2)
        run["frames_gb_500k_steps"] = round(run["frame_bytes_per_step"] * 500_000 / 1e9, 1)
        run["frames_gb_200k_buffer"] = round(run["frame_bytes_per_step"] * 200_000 / 1e9, 1)
    return {"task": task, "steps": steps, "threads": threads, "runs": runs}


def bench_learning(
    task: str = "metaworld/drawer-open",
    steps: int = 200_000,
    seed: int = 0,
    eval_every: int = 10_000,
    episodes: int = 10,
    out: str = "runs/bench-learning",
    hidden_layers: int | None = None,
) -> dict:
    """Did speed cost learning? ``env-dense`` SAC learning curves of corerl and Stable-Baselines3, side by side.

    Same task, seed, steps, network (``hidden_layers`` × 256, default the ``metaworld`` preset's), paper settings
    and evaluation (``episodes`` deterministic episodes every ``eval_every``
    steps on the trainer's evaluation env stream). The two learners run at once in two processes with one torch
    thread each, so each has a core. Writes ``out/corerl/`` (a run folder), ``out/sb3.jsonl``,
    ``out/learning.png`` and ``out/learning.json``.
    """
    from pathlib import Path

    from corerl.bench_sac import default_layers
    from corerl.errors import ConfigError
    from corerl.summary import steps_to_reach

    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise ConfigError("bench learning needs Stable-Baselines3: pip install -e '.[bench]'") from None
    root = Path(out)
    if (root / "corerl").exists():
        raise ConfigError(f"{root} already holds a learning benchmark; pass another --out")
    root.mkdir(parents=True, exist_ok=True)
    sb3_log = root / "sb3.jsonl"
    sb3_log.unlink(missing_ok=True)
    layers = default_layers(hidden_layers)
    ours = [sys.executable, "-m", "corerl", "train", "--task", task, "--method", "env-dense", "--preset", "metaworld"]
    ours += ["--sac.hidden-layers", str(layers)]
    ours += ["--steps", str(steps), "--seed", str(seed), "--eval-every", str(eval_every)]
    ours += ["--eval-episodes", str(episodes), "--torch-threads", "1", "--no-video", "--no-progress-bar"]
    ours += ["--out", str(root / "corerl")]
    theirs = [sys.executable, "-m", "corerl.baselines_sb3", task, str(steps), str(seed), str(eval_every)]
    theirs += [str(episodes), str(sb3_log), "1", str(layers)]
    start = time.perf_counter()
    procs = [subprocess.Popen(cmd, stdout=subprocess.DEVNULL) for cmd in (ours, theirs)]
    codes = [p.wait() for p in procs]
    wall = time.perf_counter() - start
    if any(codes):
        raise RuntimeError(f"bench learning: a learner failed (exit codes corerl {codes[0]}, sb3 {codes[1]})")
    summary = json.loads((root / "corerl" / "summary.json").read_text())
    curves = {
        "corerl": [(c["step"], c["success"], c["return"]) for c in summary["eval_curve"]],
        "sb3": [
            (r["step"], r["eval_success"], r["eval_return"]) for r in map(json.loads, sb3_log.read_text().splitlines())
        ],
    }
    result: dict = {"task": task, "steps": steps, "seed": seed, "eval_episodes": episodes, "hidden_layers": layers}
    result["wall_s"] = round(wall, 1)
    for name, curve in curves.items():
        result[name] = {
            "best_success": max(s for _, s, _ in curve),
            "final_success": curve[-1][1],
            "steps_to_80pct_success": steps_to_reach(curve, 0.8),
            "final_return": round(curve[-1][2], 1),
            "curve": [{"step": t, "success": s, "return": round(r, 1)} for t, s, r in curve],
        }
    result["plot"] = str(_plot_learning(curves, task, seed, root / "learning.png"))
    (root / "learning.json").write_text(json.dumps(result, indent=2))
    return result


def _plot_learning(curves: dict, task: str, seed: int, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from corerl.analysis.figures import save_figure

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for name, curve in curves.items():
        steps = [t / 1000 for t, _, _ in curve]
        left.plot(steps, [100 * s for _, s, _ in curve], marker="o", ms=3, label=name)
        right.plot(steps, [r for _, _, r in curve], marker="o", ms=3, label=name)
    left.set(xlabel="env steps (k)", ylabel="eval success (%)", ylim=(-3, 103), title=f"{task}, seed {seed}")
    right.set(xlabel="env steps (k)", ylabel="eval return (dense env reward)", title="env-dense SAC, paper settings")
    for ax in (left, right):
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    return save_figure(fig, path)
