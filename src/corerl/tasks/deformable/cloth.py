"""Fold Cloth: a flexcomp cloth folded diagonally by a picker holding its corner (SoftGym ClothFoldDiagonal)."""

from __future__ import annotations

import math

import numpy as np

from corerl.tasks.base import ObservationSlice, RewardInfo, StepResult, TaskSpec
from corerl.tasks.deformable.base import VISUAL, MujocoTask, points
from corerl.tasks.render import ROBOT_GEOM_GROUP, CameraSpec

_CLOTH_N = 15
_CLOTH_SIZE = 0.28
_CLOTH_REACH = 0.3  # metres from the cloth's centre that an action of +-1 reaches
_CLOTH_MOVES = 3


class FoldCloth(MujocoTask):
    """A square cloth; a picker holds its top-left corner; fold it along the diagonal onto the bottom-right corner."""

    def __init__(self, name: str, seed: int) -> None:
        self.spec = SPEC
        super().__init__(seed)

    def _xml(self) -> str:
        spacing = _CLOTH_SIZE / (_CLOTH_N - 1)
        return f"""<mujoco>
  <option timestep="0.005" solver="CG" iterations="50" integrator="implicitfast"/>{VISUAL}
  <worldbody>
    <geom name="table" type="plane" size="1 1 0.01" rgba="0.85 0.85 0.8 1" friction="1"/>
    <flexcomp name="cloth" type="grid" dim="2" count="{_CLOTH_N} {_CLOTH_N} 1" spacing="{spacing} {spacing} 0.05"
              pos="0 0 0.005" radius="0.002" mass="0.05" rgba="0.95 0.75 0.2 1">
      <edge equality="true" solref="0.01 1"/>
      <contact internal="false" selfcollide="none" friction="1"/>
    </flexcomp>
    <body name="picker" mocap="true" pos="0 0 0.005"><geom type="sphere" size="0.01" contype="0" conaffinity="0"
          group="{ROBOT_GEOM_GROUP}" rgba="0.1 0.3 0.9 1"/></body>
  </worldbody>
  <equality><connect name="grasp" body1="picker" body2="cloth_{_CLOTH_N - 1}" anchor="0 0 0"/></equality>
</mujoco>"""

    def _configure(self) -> None:
        self.model.eq_data[0, :6] = 0  # the compile-time anchor would yank the corner: hold it where the picker is
        n = _CLOTH_N
        self._corner_tl, self._corner_br = n - 1, (n - 1) * n  # vertex index = ix * n + iy
        idx = np.round(np.linspace(0, n - 1, 6)).astype(int)
        self._tracked = (idx[:, None] * n + idx[None, :]).ravel()
        self._qpos0 = self.data.qpos.copy()

    def _vertices(self) -> np.ndarray:
        return np.array(self.data.flexvert_xpos).reshape(-1, 3)

    def _observation(self) -> np.ndarray:
        points = self._vertices()[self._tracked]
        return np.concatenate([self.data.mocap_pos[0], points.ravel()]).astype(np.float32)

    def _goal_positions(self, flat: np.ndarray) -> np.ndarray:
        """Diagonal fold: vertices on the top-left side of the TR-BL diagonal mirrored across it, lying on top."""
        tr, bl = flat[_CLOTH_N * _CLOTH_N - 1, :2], flat[0, :2]
        tl = flat[self._corner_tl, :2]
        d = (tr - bl) / np.linalg.norm(tr - bl)
        rel = flat[:, :2] - bl
        along = rel @ d
        foot = bl + along[:, None] * d
        mirrored = 2 * foot - flat[:, :2]
        side = np.sign((flat[:, :2] - foot) @ (tl - bl - ((tl - bl) @ d) * d))
        goal = flat.copy()
        upper = side > 0
        goal[upper, :2] = mirrored[upper]
        goal[upper, 2] = flat[upper, 2] + 0.004
        return goal

    def corner_error(self) -> float:
        """Distance between the held top-left corner and the bottom-right corner (the real-world-style metric)."""
        v = self._vertices()
        return float(np.linalg.norm(v[self._corner_tl] - v[self._corner_br]))

    def _distance(self) -> float:
        v = self._vertices()[self._tracked]
        return float(np.linalg.norm(v - self._goal[self._tracked], axis=1).mean())

    def reset(self) -> np.ndarray:
        mujoco, m, d = self._mujoco, self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self._qpos0
        mujoco.mj_forward(m, d)
        angle = self.rng.uniform(-0.3, 0.3)  # a small random rotation and shift of the flat cloth
        c, s = math.cos(angle), math.sin(angle)
        shift = self.rng.uniform(-0.03, 0.03, 2)
        q = d.qpos.reshape(-1, 3)
        xy = q[:, :2].copy()
        q[:, 0] = c * xy[:, 0] - s * xy[:, 1] + shift[0]
        q[:, 1] = s * xy[:, 0] + c * xy[:, 1] + shift[1]
        mujoco.mj_forward(m, d)
        d.mocap_pos[0] = self._vertices()[self._corner_tl]
        for _ in range(40):
            mujoco.mj_step(m, d)
        self._sync()
        self._goal = self._goal_positions(self._vertices())
        self._start_distance = self._distance()
        self.t = 0
        self._needs_reset = False
        return self._observation()

    def _carry(self, target: np.ndarray) -> None:
        """Lift the held corner 6 cm, carry it at 0.5 m/s to ``target``, lower it, let the cloth settle."""
        mujoco, m, d = self._mujoco, self.model, self.data
        dt = m.opt.timestep
        start = d.mocap_pos[0].copy()
        lift = 0.06
        path = [start + [0, 0, lift], np.array([target[0], target[1], start[2] + lift]), np.array([*target, 0.005])]
        here = start
        for waypoint in path:
            steps = max(1, int(np.linalg.norm(waypoint - here) / (0.5 * dt)))
            for k in range(1, steps + 1):
                d.mocap_pos[0] = here + (waypoint - here) * k / steps
                mujoco.mj_step(m, d)
            here = waypoint
        for _ in range(60):
            mujoco.mj_step(m, d)

    def step(self, action: np.ndarray) -> StepResult:
        self._check_step()
        target = np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[:2], -1, 1) * _CLOTH_REACH
        self._carry(target)
        self._sync()
        distance = self._distance()
        success = self.corner_error() <= 0.03
        span = max(self._start_distance - 0.01, 1e-6)
        progress = 1.0 if success else float(np.clip((self._start_distance - distance) / span, 0, 0.999))
        return self._result(-distance, success, progress)

    def expert_action(self, obs: np.ndarray) -> np.ndarray:
        """Carry the corner a third of the way to the bottom-right corner per move (so progress rises each move)."""
        v = self._vertices()
        goal = v[self._corner_br, :2]
        here = obs[:2].astype(np.float64)
        remaining = _CLOTH_MOVES - self.t
        target = here + (goal - here) / max(remaining, 1)
        return np.clip(target / _CLOTH_REACH, -1, 1).astype(np.float32)


SPEC = TaskSpec(
    name="deformable/fold-cloth",
    title="Fold Cloth",
    description="to fold the cloth diagonally from the top left corner to the bottom right corner",
    reward_info=RewardInfo(
        observation=(
            ObservationSlice("picker_pos", 0, 3, "3D position of the picker holding the top-left corner"),
            *points("particle", 36, "cloth particle (a 6x6 grid, row-major from the bottom-left corner)", 3),
        ),
        action=("target_x", "target_y"),
        action_meaning=(
            "The action is the 2D table position, scaled to [-1, 1], to which the picker carries the top-left "
            "corner (lift, move, lower)."
        ),
        target_meaning="the position of the bottom-right corner, where the top-left corner must end up",
        target=ObservationSlice("target_pos", 3 + 3 * 30, 3 + 3 * 31, "bottom-right corner particle"),
    ),
    observation_dim=111,
    action_dim=2,
    episode_length=_CLOTH_MOVES,
    camera=CameraSpec((0.0, 0.0, 0.0), 0.75, 90.0, -89.0),
    vlm_image_size=360,
    metric="return",
)
