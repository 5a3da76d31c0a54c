"""Replay buffer as preallocated tensors, with reward components stored separately.

Each transition keeps one column per reward component (``env_dense``, ``formal``, ``residual``, ...); SAC samples
their weighted sum, and :meth:`ReplayBuffer.relabel` rewrites one component over every stored transition, the
wrapped part of the ring included. Optionally it keeps a uint8 frame per step (at reward-model resolution) and
the simulator state per step, from which full-size frames are re-rendered exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    """A sampled minibatch; ``reward`` is the weighted sum of the components."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    not_done: torch.Tensor
    index: torch.Tensor


class ReplayBuffer:
    """Ring buffer of transitions.

    Args:
        capacity: Maximum number of transitions.
        obs_dim: Observation size.
        act_dim: Action size.
        reward_names: Reward components kept per transition, in column order.
        device: Where the tensors live (sampling happens there).
        generator: Draws minibatch indices.
        frame_shape: ``(H, W, 3)`` to store one uint8 frame per step, or None.
        sim_state_dim: Size of the per-step simulator state to store (float64, host memory), or None.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        act_dim: int,
        reward_names: tuple[str, ...],
        device: torch.device,
        generator: torch.Generator,
        frame_shape: tuple[int, int, int] | None = None,
        sim_state_dim: int | None = None,
    ) -> None:
        if len(set(reward_names)) != len(reward_names) or not reward_names:
            raise ValueError(f"reward_names must be unique and non-empty, got {reward_names}")
        self.capacity = capacity
        self.reward_names = tuple(reward_names)
        self.device = device
        self.generator = generator
        f32 = dict(dtype=torch.float32, device=device)
        self.obs = torch.zeros(capacity, obs_dim, **f32)
        self.next_obs = torch.zeros(capacity, obs_dim, **f32)
        self.action = torch.zeros(capacity, act_dim, **f32)
        self.rewards = torch.zeros(capacity, len(reward_names), **f32)
        self.not_done = torch.zeros(capacity, **f32)
        self.frames = (
            None if frame_shape is None else torch.zeros(capacity, *frame_shape, dtype=torch.uint8, device=device)
        )
        self.episode = np.zeros(capacity, dtype=np.int64)
        self.progress = np.zeros(capacity, dtype=np.float32)  # ground truth, for offline teachers and analyses
        self.sim_states = None if sim_state_dim is None else np.zeros((capacity, sim_state_dim), dtype=np.float64)
        self.episode_states: dict[int, np.ndarray] = {}
        self.pos = 0
        self.size = 0
        # on the CPU, numpy views write one transition without torch's per-call overhead
        self._host = device.type == "cpu"
        if self._host:
            self._np = {
                name: getattr(self, name).numpy() for name in ("obs", "next_obs", "action", "rewards", "not_done")
            }
            self._np_frames = None if self.frames is None else self.frames.numpy()

    def reward_index(self, name: str) -> int:
        """Column of reward component ``name``."""
        try:
            return self.reward_names.index(name)
        except ValueError:
            raise KeyError(f"no reward component {name!r}; stored: {', '.join(self.reward_names)}") from None

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        next_obs: np.ndarray,
        terminated: bool,
        rewards: dict[str, float],
        episode: int,
        frame: np.ndarray | None = None,
        sim_state: np.ndarray | None = None,
        progress: float = 0.0,
    ) -> int:
        """Store one transition; ``rewards`` must name every component. Returns its index."""
        i = self.pos
        row = [rewards[name] for name in self.reward_names]
        if self._host:
            self._np["obs"][i] = obs
            self._np["next_obs"][i] = next_obs
            self._np["action"][i] = action
            self._np["rewards"][i] = row
            self._np["not_done"][i] = 0.0 if terminated else 1.0
            if self._np_frames is not None:
                self._np_frames[i] = frame
        else:
            self.obs[i] = torch.as_tensor(obs, device=self.device)
            self.next_obs[i] = torch.as_tensor(next_obs, device=self.device)
            self.action[i] = torch.as_tensor(action, device=self.device)
            self.rewards[i] = torch.as_tensor(row, dtype=torch.float32, device=self.device)
            self.not_done[i] = 0.0 if terminated else 1.0
            if self.frames is not None:
                self.frames[i] = torch.as_tensor(frame, device=self.device)
        if self.sim_states is not None:
            self.sim_states[i] = sim_state
        self.episode[i] = episode
        self.progress[i] = progress
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return i

    def add_episode_state(self, episode: int, state: np.ndarray) -> None:
        """Remember the per-episode model state (object/goal placement) of ``episode``."""
        self.episode_states[episode] = state
        if self.size == self.capacity:  # forget episodes that no stored transition belongs to any more
            oldest = int(self.episode[self.pos])
            for stale in [e for e in self.episode_states if e < oldest]:
                del self.episode_states[stale]

    def sample(self, batch_size: int, weights: torch.Tensor, exclude_newest: int = 0) -> Batch:
        """Uniform minibatch; ``weights[k]`` scales reward component ``k`` in the summed reward.

        ``exclude_newest`` transitions (the most recent, whose rewards are still being computed) are never drawn.
        """
        if exclude_newest:
            oldest = self.pos if self.size == self.capacity else 0
            offset = torch.randint(
                0, self.size - exclude_newest, (batch_size,), generator=self.generator, device=self.device
            )
            idx = (offset + oldest) % self.capacity
        else:
            idx = torch.randint(0, self.size, (batch_size,), generator=self.generator, device=self.device)
        return Batch(
            self.obs[idx], self.action[idx], self.rewards[idx] @ weights, self.next_obs[idx], self.not_done[idx], idx
        )

    def relabel(self, name: str, fn: Callable[[torch.Tensor], torch.Tensor], chunk: int = 65_536) -> None:
        """Recompute component ``name`` for every stored transition, ``fn(indices) -> rewards``, in chunks."""
        col = self.reward_index(name)
        for start in range(0, self.size, chunk):
            idx = torch.arange(start, min(start + chunk, self.size), device=self.device)
            self.rewards[idx, col] = fn(idx).to(self.rewards.dtype)

    def state_dict(self) -> dict:
        """All stored data (only the filled part: tensors are copied, since saving a view saves all its storage)."""
        n = self.size

        def filled(t: torch.Tensor) -> torch.Tensor:
            return t[:n].to("cpu", copy=True)

        state = {
            "obs": filled(self.obs),
            "next_obs": filled(self.next_obs),
            "action": filled(self.action),
            "rewards": filled(self.rewards),
            "not_done": filled(self.not_done),
            "episode": self.episode[:n].copy(),
            "progress": self.progress[:n].copy(),
            "pos": self.pos,
            "size": n,
            "reward_names": self.reward_names,
            "episode_states": dict(self.episode_states),
        }
        if self.frames is not None:
            state["frames"] = filled(self.frames)
        if self.sim_states is not None:
            state["sim_states"] = self.sim_states[:n].copy()
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` into this (equally shaped) buffer."""
        if tuple(state["reward_names"]) != self.reward_names:
            raise ValueError(f"buffer holds {state['reward_names']}, expected {self.reward_names}")
        n = state["size"]
        with torch.no_grad():
            for name in ("obs", "next_obs", "action", "rewards", "not_done"):
                getattr(self, name)[:n] = state[name].to(self.device)
            if self.frames is not None:
                self.frames[:n] = state["frames"].to(self.device)
        self.episode[:n] = state["episode"]
        self.progress[:n] = state["progress"]
        if self.sim_states is not None:
            self.sim_states[:n] = state["sim_states"]
        self.episode_states = dict(state["episode_states"])
        self.pos, self.size = state["pos"], n
