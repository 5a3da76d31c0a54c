"""A gymnasium ``Env`` over a corerl task: for gymnasium's checker and for reference learners (SB3)."""

from __future__ import annotations

import numpy as np

from corerl.tasks import make_task


def gym_env(task_name: str, seed: int):
    """The task as a gymnasium ``Env`` (dense env reward; the time limit is truncation, never termination).

    ``reset(seed=s)`` starts the task's episode stream afresh from seed ``s``, so seeded resets repeat.
    """
    import gymnasium as gym

    class TaskEnv(gym.Env):
        metadata = {"render_modes": ["rgb_array"]}

        def __init__(self) -> None:
            self.task = make_task(task_name, seed)
            spec = self.task.spec
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (spec.observation_dim,), np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (spec.action_dim,), np.float32)
            self.last_success = False

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if seed is not None:
                self.task = make_task(task_name, seed)
            self.last_success = False
            return self.task.reset().astype(np.float32), {}

        def step(self, action):
            result = self.task.step(np.asarray(action, dtype=np.float32))
            self.last_success |= result.success
            info = {"success": result.success, "progress": result.progress}
            return (
                result.observation.astype(np.float32),
                result.rewards["env_dense"],
                result.terminated,
                result.truncated,
                info,
            )

    return TaskEnv()
