"""Adapter for the real SoftGym (NVIDIA FleX) where it is installed: ``softgym/fold-cloth``, ``straighten-rope``,
``pass-water`` behind the same :class:`~corerl.tasks.base.TaskSpec` as the MuJoCo ports.

SoftGym's PyFleX needs a CUDA GPU and a compiled closed-source library; it cannot be installed on a CPU machine,
so this adapter is thin and untested here. It maps RL-VLM-F's environment names and settings (ClothFoldDiagonal,
RopeFlattenEasy, PassWater with key-point observations) onto the ports' specs; the spec's ``progress`` comes from
SoftGym's own normalized performance.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from corerl.tasks import deformable
from corerl.tasks.base import StepResult

NAMES = ("softgym/fold-cloth", "softgym/straighten-rope", "softgym/pass-water")
_ENVS = {"fold-cloth": "ClothFoldDiagonal", "straighten-rope": "RopeFlattenEasy", "pass-water": "PassWater"}


def unavailable_reason() -> str:
    """Why SoftGym cannot be used here (empty when it can)."""
    try:
        import pyflex  # noqa: F401
        import softgym  # noqa: F401
    except ImportError as err:
        return f"softgym with PyFleX is not installed ({err}); it needs an NVIDIA GPU with CUDA (use deformable/...)"
    return ""


def available() -> bool:
    """Whether ``softgym`` and ``pyflex`` import."""
    return not unavailable_reason()


def spec(name: str):
    """The port's spec under the SoftGym name."""
    port = deformable.spec(name.replace("softgym/", "deformable/"))
    return dataclasses.replace(port, name=name)


def environment_source(name: str) -> str:
    """SoftGym's environment class source (for Eureka)."""
    import inspect

    from softgym.registered_env import SOFTGYM_ENVS

    return inspect.getsource(SOFTGYM_ENVS[_ENVS[name.split("/", 1)[1]]])


class SoftGymTask:
    """A SoftGym environment behind the corerl Task interface (key-point observations, pickers hidden)."""

    def __init__(self, name: str, seed: int) -> None:
        from softgym.registered_env import SOFTGYM_ENVS, env_arg_dict

        key = _ENVS[name.split("/", 1)[1]]
        args = dict(env_arg_dict[key], observation_mode="key_point", render=True, headless=True)
        self.env = SOFTGYM_ENVS[key](**args)
        self.env.seed(seed)
        self.spec = spec(name)
        self.t = 0

    def reset(self) -> np.ndarray:
        self.t = 0
        return np.asarray(self.env.reset(), dtype=np.float32)

    def step(self, action: np.ndarray) -> StepResult:
        obs, reward, _, info = self.env.step(np.asarray(action, dtype=np.float32))
        self.t += 1
        progress = float(np.clip(info.get("normalized_performance", 0.0), 0.0, 1.0))
        return StepResult(
            np.asarray(obs, dtype=np.float32),
            {"env_dense": float(reward), "env_sparse": float(progress >= 0.9)},
            False,
            self.t >= self.spec.episode_length,
            progress >= 0.9,
            progress,
        )

    def render(self, size: int, hide_robot: bool = True) -> np.ndarray:
        import cv2

        return cv2.resize(self.env.get_image(size, size), (size, size))

    def sim_state(self) -> np.ndarray:
        import pyflex

        return np.asarray(pyflex.get_positions(), dtype=np.float64)

    def episode_state(self) -> np.ndarray:
        return np.zeros(0)

    def render_state(self, sim_state, episode_state, size, hide_robot=True):
        import pyflex

        live = pyflex.get_positions()
        pyflex.set_positions(sim_state)
        try:
            return self.render(size, hide_robot)
        finally:
            pyflex.set_positions(live)

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


def make(name: str, seed: int) -> SoftGymTask:
    """A SoftGym task instance (raises ImportError where SoftGym is missing; the registry checks first)."""
    return SoftGymTask(name, seed)
