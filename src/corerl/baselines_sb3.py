"""Stable-Baselines3's SAC on a corerl task with the paper's settings (the ``bench`` extra): a reference learner
for speed and for learning checks. Not used by any corerl method."""

from __future__ import annotations

import json
import time
from pathlib import Path

from corerl.tasks.gym_env import gym_env


def sb3_sac(env, seed: int, steps: int, random_steps: int = 1000):
    """SB3 SAC configured like corerl's SAC (2x256, lr 3e-4, batch 512, init alpha 0.1, target every 2)."""
    from stable_baselines3 import SAC

    return SAC(
        "MlpPolicy", env, learning_rate=3e-4, buffer_size=steps, learning_starts=random_steps, batch_size=512,
        tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1, ent_coef="auto_0.1", target_update_interval=2,
        policy_kwargs={"net_arch": [256, 256]}, seed=seed, device="cpu", verbose=0,
    )  # fmt: skip


def evaluate(model, task_name: str, seed: int, episodes: int) -> float:
    """Deterministic success rate on a separately seeded environment."""
    env = gym_env(task_name, seed + 1_000_003)
    wins = 0
    for _ in range(episodes):
        obs, _ = env.reset()
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        wins += env.last_success
    return wins / episodes


def learn(task_name: str, steps: int, seed: int, eval_every: int, episodes: int, out: Path, threads: int = 1):
    """Train SB3 SAC, evaluating every ``eval_every`` steps; writes ``out`` (JSON lines)."""
    import torch

    torch.set_num_threads(threads)
    model = sb3_sac(gym_env(task_name, seed), seed, steps)
    out.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    for done in range(eval_every, steps + 1, eval_every):
        model.learn(eval_every, reset_num_timesteps=False)
        success = evaluate(model, task_name, seed, episodes)
        with out.open("a") as f:
            f.write(json.dumps({"step": done, "eval_success": success, "wall_s": time.perf_counter() - start}) + "\n")
