"""Straighten Rope: a cable held at both ends by pickers, pulled straight (SoftGym RopeFlatten)."""

from __future__ import annotations

import math

import numpy as np

from corerl.tasks.base import ObservationSlice, RewardInfo, StepResult, TaskSpec
from corerl.tasks.deformable.base import VISUAL, MujocoTask, body_pos, points
from corerl.tasks.render import ROBOT_GEOM_GROUP, CameraSpec

ROPE_LENGTH = 0.5
_ROPE_SEGMENTS = 20
_ROPE_SUBSTEPS = 8  # picker increments per env step
_ROPE_PHYSICS = 2  # physics steps (5 ms) per increment
_ROPE_MAX_MOVE = 0.03  # metres per picker per env step at |action| = 1


class StraightenRope(MujocoTask):
    """A rope lying crumpled on a table, both ends held by pickers; pull it straight (SoftGym RopeFlatten)."""

    def __init__(self, name: str, seed: int) -> None:
        self.spec = SPEC
        super().__init__(seed)

    def _xml(self) -> str:
        n = _ROPE_SEGMENTS + 1
        half = ROPE_LENGTH / 2
        pickers = "".join(
            f'<body name="picker{i}" mocap="true" pos="{x} 0 0.01"><geom type="sphere" size="0.015" contype="0" '
            f'conaffinity="0" group="{ROBOT_GEOM_GROUP}" rgba="0.9 0.9 0.1 1"/></body>'
            for i, x in ((0, -half), (1, half))
        )
        return f"""<mujoco>
  <extension><plugin plugin="mujoco.elasticity.cable"/></extension>
  <option timestep="0.005" solver="CG" iterations="50" integrator="implicitfast"/>{VISUAL}
  <worldbody>
    <geom name="table" type="plane" size="1 1 0.01" rgba="0.85 0.85 0.8 1"/>
    <composite prefix="r" type="cable" curve="s" count="{n} 1 1" size="{ROPE_LENGTH}" offset="{-half} 0 0.01"
               initial="free">
      <plugin plugin="mujoco.elasticity.cable">
        <config key="twist" value="3e-3"/><config key="bend" value="3e-3"/><config key="vmax" value="0"/>
      </plugin>
      <joint kind="main" damping="0.005" armature="1e-4"/>
      <geom type="capsule" size=".008" rgba=".1 .3 .85 1" friction="0.6"/>
    </composite>
    {pickers}
  </worldbody>
  <equality>
    <connect body1="picker0" body2="rB_first" anchor="0 0 0"/>
    <connect body1="picker1" body2="rB_last" anchor="0 0 0"/>
  </equality>
</mujoco>"""

    def _configure(self) -> None:
        m = self.model
        # the cable's root free joint gets no armature or damping: its first capsule spins up and goes NaN
        m.dof_armature[3:6] = 1e-4
        m.dof_damping[3:6] = 0.005
        names = ["rB_first", *[f"rB_{i}" for i in range(1, _ROPE_SEGMENTS - 1)], "rB_last"]
        self._bodies = names
        self._tracked = [names[i] for i in np.round(np.linspace(0, len(names) - 1, 10)).astype(int)]
        self._qpos0 = self.data.qpos.copy()

    def _observation(self) -> np.ndarray:
        points = body_pos(self, self._tracked)
        return np.concatenate([points.ravel(), self.data.mocap_pos.ravel()]).astype(np.float32)

    def end_to_end(self) -> float:
        """Distance between the rope's two end points (the first segment's start, the last segment's tip)."""
        ids = [self._mujoco.mj_name2id(self.model, self._mujoco.mjtObj.mjOBJ_BODY, n) for n in self._bodies[::19]]
        first = self.data.xpos[ids[0]]
        tip = self.data.xpos[ids[1]] + self.data.xmat[ids[1]].reshape(3, 3)[:, 0] * (ROPE_LENGTH / _ROPE_SEGMENTS)
        return float(np.linalg.norm(tip - first))

    def _move_pickers(self, targets: np.ndarray, substeps: int, physics: int) -> None:
        mujoco, m, d = self._mujoco, self.model, self.data
        start = d.mocap_pos.copy()
        for k in range(1, substeps + 1):
            step = start + (targets - start) * k / substeps
            step[:, 2] = np.clip(step[:, 2], 0.01, 0.3)
            if np.linalg.norm(step[1] - step[0]) > ROPE_LENGTH:  # would stretch the rope: revert (SoftGym)
                break
            d.mocap_pos[:] = step
            for _ in range(physics):
                mujoco.mj_step(m, d)

    def reset(self) -> np.ndarray:
        mujoco, m, d = self._mujoco, self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self._qpos0
        half = ROPE_LENGTH / 2
        d.mocap_pos[:] = [[-half, 0, 0.01], [half, 0, 0.01]]
        mujoco.mj_forward(m, d)
        # crumple: carry both ends along random paths towards each other, then let it settle
        for _ in range(3):
            centre = self.rng.uniform(-0.08, 0.08, 2)
            gap = self.rng.uniform(0.08, 0.3)
            angle = self.rng.uniform(0, 2 * math.pi)
            u = np.array([math.cos(angle), math.sin(angle)])
            targets = np.array([[*(centre - u * gap / 2), 0.03], [*(centre + u * gap / 2), 0.03]])
            self._move_pickers(targets, 40, 2)
        lowered = d.mocap_pos.copy()
        lowered[:, 2] = 0.01
        self._move_pickers(lowered, 10, 2)
        for _ in range(100):
            mujoco.mj_step(m, d)
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        self._start = self.end_to_end() / ROPE_LENGTH
        self.t = 0
        self._needs_reset = False
        return self._observation()

    def step(self, action: np.ndarray) -> StepResult:
        self._check_step()
        delta = np.clip(np.asarray(action, dtype=np.float64), -1, 1).reshape(2, 3) * _ROPE_MAX_MOVE
        self._move_pickers(self.data.mocap_pos + delta, _ROPE_SUBSTEPS, _ROPE_PHYSICS)
        self._sync()
        e2e = self.end_to_end()
        straight = e2e / ROPE_LENGTH
        success = straight >= 0.9
        span = max(0.9 - self._start, 1e-6)
        progress = 1.0 if success else float(np.clip((straight - self._start) / span, 0.0, 0.999))
        return self._result(min(e2e, 1.1 * ROPE_LENGTH), success, progress)

    def expert_action(self, obs: np.ndarray) -> np.ndarray:
        """Pull the ends apart along the line between them (kept low), to 95 % of the rest length, at 1/4 speed."""
        p0, p1 = obs[30:33].astype(np.float64), obs[33:36].astype(np.float64)
        centre, axis = (p0 + p1) / 2, p1 - p0
        axis[2] = 0
        norm = np.linalg.norm(axis)
        u = axis / norm if norm > 1e-6 else np.array([1.0, 0, 0])
        half = 0.475 * ROPE_LENGTH
        goal = np.stack([centre - u * half, centre + u * half])
        goal[:, 2] = 0.02
        move = np.clip((goal - np.stack([p0, p1])) / _ROPE_MAX_MOVE, -0.25, 0.25)  # slowly: progress rises visibly
        return move.ravel().astype(np.float32)


SPEC = TaskSpec(
    name="deformable/straighten-rope",
    title="Straighten Rope",
    description="to straighten the blue rope",
    reward_info=RewardInfo(
        observation=(
            *points("rope_point", 10, "rope point (evenly spaced from one end to the other)"),
            ObservationSlice("picker0_pos", 30, 33, "3D position of the picker holding the first end"),
            ObservationSlice("picker1_pos", 33, 36, "3D position of the picker holding the last end"),
        ),
        action=("dx0", "dy0", "dz0", "dx1", "dy1", "dz1"),
        action_meaning=(
            "The action is the 3D displacement of each picker, scaled to [-1, 1]; a move that would stretch the "
            "rope past its length is not carried out."
        ),
        target_meaning=f"none (the rope is straight when its ends are {ROPE_LENGTH} m apart)",
        target=None,
    ),
    observation_dim=36,
    action_dim=6,
    episode_length=40,
    camera=CameraSpec((0.0, 0.0, 0.0), 0.9, 90.0, -89.0),
    vlm_image_size=240,
    metric="return",
)
