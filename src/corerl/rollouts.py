"""Rollouts outside training: the scripted expert mixed with random actions, for the stand-alone analyses."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from corerl.config import SceneConfig
from corerl.rl.buffer import ReplayBuffer
from corerl.tasks import make_task


def collect(
    task_name: str,
    episodes: int,
    seed: int,
    frame_size: int | None = None,
    sim_states: bool = False,
    expert_share: tuple[float, float] = (0.0, 1.0),
    episode_length: int | None = None,
    scene: SceneConfig | None = None,
) -> ReplayBuffer:
    """Episodes in which each step takes the scripted expert's action with probability ``p`` else a random one.

    ``p`` is drawn per episode uniformly from ``expert_share``, so the buffer spans failing to solving episodes.

    Args:
        task_name: Task to roll out.
        episodes: Number of episodes.
        seed: Seeds the task and the mixing.
        frame_size: Store frames at this side (reward-model resolution), or None.
        sim_states: Store simulator states (for full-size re-rendering).
        expert_share: Range of the per-episode probability of an expert action.
        episode_length: Cut episodes shorter than the task's (None = the task's length).
        scene: Start state and visual disturbance (None: the defaults, the paper's start, no disturbance).
    """
    scene = scene or SceneConfig()
    task = make_task(task_name, seed, scene.start, scene.disturbance)
    spec = task.spec
    length = episode_length or spec.episode_length
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(
        episodes * length,
        spec.observation_dim,
        spec.action_dim,
        spec.env_reward_names,
        torch.device("cpu"),
        torch.Generator().manual_seed(seed),
        frame_shape=None if frame_size is None else (frame_size, frame_size, 3),
        sim_state_dim=len(task.sim_state()) if sim_states else None,
    )
    for episode in range(episodes):
        obs = task.reset()
        if sim_states:
            buffer.add_episode_state(episode, task.episode_state())
        share = rng.uniform(*expert_share)
        for _ in range(length):
            if rng.uniform() < share:
                action = np.clip(task.expert_action(obs), -1, 1).astype(np.float32)
            else:
                action = rng.uniform(-1, 1, spec.action_dim).astype(np.float32)
            result = task.step(action)
            buffer.add(
                obs,
                action,
                result.observation,
                result.terminated,
                result.rewards,
                episode,
                task.render(frame_size) if frame_size else None,
                task.sim_state() if sim_states else None,
                result.progress,
            )
            obs = result.observation
            if result.terminated:
                break
    return buffer


@dataclass
class Episodes:
    """What :func:`run_episodes` measured: per-episode success (at any step), dense return and final progress
    (ground truth, for logs and analyses), and the first episode's frames when a video was asked for."""

    successes: list[bool]
    returns: list[float]
    progress: list[float]
    frames: list[np.ndarray]


def run_episodes(act: Callable[[np.ndarray], np.ndarray], task, episodes: int, video_size: int | None = None):
    """Roll ``act`` (observation -> action) out for ``episodes`` episodes of ``task``; an :class:`Episodes`.

    With ``video_size`` the first episode's frames (robot visible) are kept.
    """
    out = Episodes([], [], [], [])
    for episode in range(episodes):
        obs, done, solved, total = task.reset(), False, False, 0.0
        while not done:
            result = task.step(act(obs))
            if video_size is not None and episode == 0:
                out.frames.append(task.render(video_size, hide_robot=False))
            obs, done = result.observation, result.terminated or result.truncated
            solved |= result.success
            total += result.rewards["env_dense"]
        out.successes.append(bool(solved))
        out.returns.append(float(total))
        out.progress.append(float(result.progress))
    return out
