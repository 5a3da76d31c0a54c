"""Stable-Baselines3's SAC on a corerl task with the paper's settings (the ``bench`` extra): a reference learner
for speed and for learning checks. Not used by any corerl method."""

from __future__ import annotations

import json
import time
from pathlib import Path

from corerl.tasks.gym_env import gym_env


def sac_settings(buffer_size: int, random_steps: int, hidden_layers: int, seed: int) -> dict:
    """The keyword arguments SB3's and SBX's ``SAC`` share, set like corerl's SAC (``hidden_layers`` x 256, lr 3e-4,
    batch 512, init alpha 0.1). SBX has no target-update interval; SB3's is passed apart (2, as corerl's)."""
    return dict(
        learning_rate=3e-4, buffer_size=buffer_size, learning_starts=random_steps, batch_size=512, tau=0.005,
        gamma=0.99, train_freq=1, gradient_steps=1, ent_coef="auto_0.1",
        policy_kwargs={"net_arch": [256] * hidden_layers}, seed=seed, verbose=0,
    )  # fmt: skip


def sb3_sac(env, seed: int, steps: int, random_steps: int = 1000, hidden_layers: int = 2):
    """SB3 SAC configured like corerl's SAC (:func:`sac_settings`, target every 2 updates)."""
    from stable_baselines3 import SAC

    settings = sac_settings(steps, random_steps, hidden_layers, seed)
    return SAC("MlpPolicy", env, target_update_interval=2, device="cpu", **settings)


def evaluate(model, env, episodes: int) -> tuple[float, float]:
    """Success rate and mean dense return of the deterministic policy over ``episodes`` episodes of ``env``.

    Pass one evaluation env for the whole run, seeded ``seed + EVAL_SEED_OFFSET`` as corerl's trainer seeds its own, so
    that both learners are evaluated on the same stream of episodes.
    """
    wins, returns = 0, []
    for _ in range(episodes):
        obs, _ = env.reset()
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        wins += env.last_success
        returns.append(total)
    return wins / episodes, sum(returns) / episodes


def learn(
    task_name: str,
    steps: int,
    seed: int,
    eval_every: int,
    episodes: int,
    out: Path,
    threads: int = 1,
    hidden_layers: int = 2,
):
    """Train SB3 SAC, evaluating every ``eval_every`` steps; appends one JSON line per evaluation to ``out``."""
    import torch

    torch.set_num_threads(threads)
    model = sb3_sac(gym_env(task_name, seed), seed, steps, hidden_layers=hidden_layers)
    from corerl.trainer import EVAL_SEED_OFFSET

    eval_env = gym_env(task_name, seed + EVAL_SEED_OFFSET)
    out.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    for done in range(eval_every, steps + 1, eval_every):
        model.learn(eval_every, reset_num_timesteps=False)
        success, mean_return = evaluate(model, eval_env, episodes)
        row = {"step": done, "eval_success": success, "eval_return": mean_return, "wall_s": time.perf_counter() - start}
        with out.open("a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":  # python -m corerl.baselines_sb3 TASK STEPS SEED EVAL_EVERY EPISODES OUT [THREADS [LAYERS]]
    import sys

    task, n, s, every, episodes, path, *rest = sys.argv[1:]
    extra = [int(v) for v in rest]
    learn(task, int(n), int(s), int(every), int(episodes), Path(path), *extra)
