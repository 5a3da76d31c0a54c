"""Shared mechanics of the MuJoCo deformable tasks: MJCF model, seeded resets, fast frames, exact states."""

from __future__ import annotations

import numpy as np

from corerl.tasks.base import ObservationSlice, StepResult, TaskSpec
from corerl.tasks.render import SceneRenderer, load_sim_state, sim_state_of

VISUAL = """
  <visual>
    <quality shadowsize="0" offsamples="0" numslices="8" numstacks="4"/>
    <global offwidth="360" offheight="360"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5"/>
  </visual>"""


class MujocoTask:
    """Shared mechanics: an MJCF model, seeded resets, fast frames with the pickers hidden, exact state save/load."""

    spec: TaskSpec

    def __init__(self, seed: int) -> None:
        import mujoco

        self._mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_string(self._xml())
        self.data = mujoco.MjData(self.model)
        self.rng = np.random.default_rng(seed)
        self._renderers: dict[int, SceneRenderer] = {}
        self._render_data = None
        self._needs_reset = True
        self.t = 0
        self._configure()

    # -- per task ------------------------------------------------------------------------------------------------
    def _xml(self) -> str:
        raise NotImplementedError

    def _configure(self) -> None:
        """Model fixes applied after compilation."""

    def _episode_params(self) -> np.ndarray:
        """Per-episode parameters stored in the model (e.g. the target marker), restored for re-rendering."""
        return np.zeros(0)

    def _set_episode_params(self, params: np.ndarray) -> None:
        pass

    # -- the Task interface --------------------------------------------------------------------------------------
    def sim_state(self) -> np.ndarray:
        return sim_state_of(self.data)

    def episode_state(self) -> np.ndarray:
        return self._episode_params().astype(np.float64)

    def _renderer(self, size: int) -> SceneRenderer:
        if size not in self._renderers:
            self._renderers[size] = SceneRenderer(self.model, size, size)
        return self._renderers[size]

    def render(self, size: int, hide_robot: bool = True) -> np.ndarray:
        return self._renderer(size).render(self.data, self.spec.camera, hide_robot)

    def render_state(
        self, sim_state: np.ndarray, episode_state: np.ndarray, size: int, hide_robot: bool = True
    ) -> np.ndarray:
        mujoco, m = self._mujoco, self.model
        if self._render_data is None:
            self._render_data = mujoco.MjData(m)
        d = self._render_data
        live = self._episode_params()
        self._set_episode_params(episode_state)
        try:
            load_sim_state(m, d, sim_state)
            return self._renderer(size).render(d, self.spec.camera, hide_robot)
        finally:
            self._set_episode_params(live)

    def state_dict(self) -> dict:
        mujoco, m, d = self._mujoco, self.model, self.data
        physics = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(m, d, physics, mujoco.mjtState.mjSTATE_INTEGRATION)
        return {"rng": self.rng.bit_generator.state, "physics": physics, "episode": self._episode_params()}

    def load_state_dict(self, state: dict) -> None:
        mujoco = self._mujoco
        self.rng.bit_generator.state = state["rng"]
        self._set_episode_params(state["episode"])
        mujoco.mj_setState(self.model, self.data, state["physics"], mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)
        self._needs_reset = True

    def _result(self, reward: float, success: bool, progress: float) -> StepResult:
        self.t += 1
        truncated = self.t >= self.spec.episode_length
        self._needs_reset = truncated
        obs = self._observation()
        if not np.all(np.isfinite(obs)):
            raise FloatingPointError(f"{self.spec.name}: the simulation diverged (non-finite state)")
        return StepResult(
            observation=obs,
            rewards={"env_dense": float(reward), "env_sparse": float(success)},
            terminated=False,
            truncated=truncated,
            success=bool(success),
            progress=float(progress),
        )

    def _sync(self) -> None:
        """Kinematics of the current state (after ``mj_step`` they still describe the state before it)."""
        self._mujoco.mj_forward(self.model, self.data)

    def _check_step(self) -> None:
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (the episode ended)")

    def _observation(self) -> np.ndarray:
        raise NotImplementedError


def body_pos(task: MujocoTask, names: list[str]) -> np.ndarray:
    ids = [task._mujoco.mj_name2id(task.model, task._mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    return task.data.xpos[ids].copy()


def points(prefix: str, count: int, meaning: str, start: int = 0) -> tuple[ObservationSlice, ...]:
    return tuple(
        ObservationSlice(f"{prefix}{i}_pos", start + 3 * i, start + 3 * i + 3, f"3D position of {meaning} {i}")
        for i in range(count)
    )
