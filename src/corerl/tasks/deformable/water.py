"""Pass Water: a cup of spheres carried along x to the red circle without spilling (SoftGym PassWater)."""

from __future__ import annotations

import math

import numpy as np

from corerl.tasks.base import ObservationSlice, RewardInfo, StepResult, TaskSpec
from corerl.tasks.deformable.base import VISUAL, MujocoTask
from corerl.tasks.render import CameraSpec

_CUP = (0.12, 0.12, 0.04)  # inner length (x), width (y), wall height, metres
_SPHERES = 150
_SPHERE_R = 0.006
_WATER_SUBSTEPS = 20  # physics steps (4 ms) per env step: 0.08 s
_WATER_MAX_SPEED = 0.75  # m/s at |action| = 1 (0.06 m per env step)
_WATER_MAX_ACCEL = 20.0  # m/s^2: the cup's velocity follows the command within this limit (abrupt moves spill)
_EXPERT_ACCEL = 1.5  # m/s^2 and ...
_EXPERT_SPEED = 0.4  # ... m/s: the scripted expert's gentle profile
WATER_TARGET = 0.6  # x of the target, metres (fixed, as in SoftGym: the 7-d state does not show it)


class PassWater(MujocoTask):
    """Carry a cup of water along x to the red target without spilling (SoftGym PassWater)."""

    def __init__(self, name: str, seed: int) -> None:
        self.spec = SPEC
        self.target = WATER_TARGET
        super().__init__(seed)

    def _xml(self) -> str:
        lx, ly, h = _CUP
        t = 0.005
        walls = [
            (0, 0, t / 2, lx / 2 + t, ly / 2 + t, t / 2),
            (-(lx / 2 + t / 2), 0, h / 2, t / 2, ly / 2 + t, h / 2),
            (lx / 2 + t / 2, 0, h / 2, t / 2, ly / 2 + t, h / 2),
            (0, -(ly / 2 + t / 2), h / 2, lx / 2, t / 2, h / 2),
            (0, ly / 2 + t / 2, h / 2, lx / 2, t / 2, h / 2),
        ]
        cup = "".join(
            f'<geom type="box" pos="{x} {y} {z}" size="{a} {b} {c}" contype="2" conaffinity="2" condim="1" '
            f'solref="0.008 1" rgba="0.6 0.8 0.95 0.6"/>'
            for x, y, z, a, b, c in walls
        )
        spheres = "".join(
            f'<body name="w{i}" pos="0 0 {0.3 + 0.02 * i}"><freejoint/><geom type="sphere" size="{_SPHERE_R}" '
            f'mass="0.001" contype="3" conaffinity="3" condim="1" solref="0.008 1" rgba="0.2 0.45 0.95 1"/></body>'
            for i in range(_SPHERES)
        )
        return f"""<mujoco>
  <option timestep="0.004" solver="CG" iterations="100"/>{VISUAL}
  <worldbody>
    <geom name="floor" type="plane" size="2 1 0.01" rgba="0.85 0.85 0.8 1" contype="1" conaffinity="1" condim="1"/>
    <geom name="target" type="cylinder" pos="{WATER_TARGET} 0 0.001" size="0.03 0.001" contype="0" conaffinity="0"
          rgba="0.9 0.05 0.05 1"/>
    <body name="cup" pos="0 0 0.002"><joint name="cup_x" type="slide" axis="1 0 0" armature="100"/>{cup}</body>
    {spheres}
  </worldbody>
</mujoco>"""

    def _configure(self) -> None:
        m = self.model
        self._sphere_q = np.array([m.jnt_qposadr[m.body_jntadr[self._body(f"w{i}")]] for i in range(_SPHERES)])

    def _body(self, name: str) -> int:
        return self._mujoco.mj_name2id(self.model, self._mujoco.mjtObj.mjOBJ_BODY, name)

    def _water(self) -> np.ndarray:
        idx = self._sphere_q[:, None] + np.arange(3)
        return self.data.qpos[idx]

    def _in_cup(self, water: np.ndarray) -> np.ndarray:
        lx, ly, h = _CUP
        cx = self.data.qpos[0]
        return (np.abs(water[:, 0] - cx) <= lx / 2) & (np.abs(water[:, 1]) <= ly / 2) & (water[:, 2] <= h + 0.02)

    def fractions(self) -> tuple[float, float]:
        """(fraction of the water in the cup, fraction spilled)."""
        inside = float(self._in_cup(self._water()).mean())
        return inside, 1.0 - inside

    def _observation(self) -> np.ndarray:
        water = self._water()
        inside = self._in_cup(water)
        height = float(np.percentile(water[inside, 2], 95) + _SPHERE_R) if inside.any() else 0.0
        return np.array([self.data.qpos[0], *_CUP, height, inside.mean(), 1 - inside.mean()], dtype=np.float32)

    def _drive(self, command: float) -> None:
        """Move the cup kinematically: its velocity follows ``command`` within the acceleration limit."""
        mujoco, m, d = self._mujoco, self.model, self.data
        dt = m.opt.timestep
        for _ in range(_WATER_SUBSTEPS):
            low, high = self._velocity - _WATER_MAX_ACCEL * dt, self._velocity + _WATER_MAX_ACCEL * dt
            self._velocity = float(np.clip(command, low, high))
            self._cup_x += self._velocity * dt
            d.qvel[0] = self._velocity
            mujoco.mj_step(m, d)
            d.qpos[0], d.qvel[0] = self._cup_x, self._velocity  # the water never pushes the cup

    def reset(self) -> np.ndarray:
        mujoco, m, d = self._mujoco, self.model, self.data
        mujoco.mj_resetData(m, d)
        lx, ly, _ = _CUP
        side = int(math.ceil(math.sqrt(_SPHERES / 4)))
        grid = np.stack(np.meshgrid(np.linspace(-lx / 2 + 0.012, lx / 2 - 0.012, side),
                                    np.linspace(-ly / 2 + 0.012, ly / 2 - 0.012, side)), -1).reshape(-1, 2)  # fmt: skip
        for i, q in enumerate(self._sphere_q):
            layer = i // len(grid)
            x, y = grid[i % len(grid)] + self.rng.uniform(-0.002, 0.002, 2)
            d.qpos[q : q + 3] = [x, y, 0.012 + layer * 2.2 * _SPHERE_R]
            d.qpos[q + 3 : q + 7] = [1, 0, 0, 0]
        self._velocity, self._cup_x = 0.0, 0.0
        mujoco.mj_forward(m, d)
        for _ in range(4):  # settle 0.32 s with the cup still
            self._drive(0.0)
        self._sync()
        self.t = 0
        self._start_distance = abs(self.target - float(d.qpos[0]))
        self._needs_reset = False
        return self._observation()

    def step(self, action: np.ndarray) -> StepResult:
        self._check_step()
        command = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1, 1)) * _WATER_MAX_SPEED
        self._drive(command)
        self._sync()
        _, out = self.fractions()
        distance = abs(self.target - float(self.data.qpos[0]))
        success = distance <= 0.05 and out <= 0.05
        moved = float(np.clip((self._start_distance - distance) / max(self._start_distance - 0.05, 1e-6), 0, 1))
        progress = 1.0 if success else min(0.999, moved * float(np.clip(1 - out / 0.2, 0, 1)))
        return self._result(-10.0 * out - distance, success, progress)

    def expert_action(self, obs: np.ndarray) -> np.ndarray:
        """Accelerate gently to a cruising speed and brake so as to stop at the target (little sloshing)."""
        gap = self.target - float(obs[0])
        dt = _WATER_SUBSTEPS * self.model.opt.timestep
        stopping = math.sqrt(2 * _EXPERT_ACCEL * abs(gap))
        speed = min(_EXPERT_SPEED, stopping, abs(self._velocity) + _EXPERT_ACCEL * dt)
        return np.array([math.copysign(speed, gap) / _WATER_MAX_SPEED], dtype=np.float32)


SPEC = TaskSpec(
    name="deformable/pass-water",
    title="Pass Water",
    description=(
        "to move the container, which holds water, to be as close to the red circle as possible without "
        "causing too many water droplets to spill"
    ),
    reward_info=RewardInfo(
        observation=(
            ObservationSlice("cup_x", 0, 1, "x position of the cup"),
            ObservationSlice("cup_size", 1, 4, "inner length, width and wall height of the cup"),
            ObservationSlice("water_height", 4, 5, "height of the water surface"),
            ObservationSlice("water_in_cup", 5, 6, "fraction of the water inside the cup"),
            ObservationSlice("water_out", 6, 7, "fraction of the water spilled"),
        ),
        action=("dx",),
        action_meaning="The action is the cup's velocity along x, scaled to [-1, 1].",
        target_meaning=f"the position of the red target on the floor, [{WATER_TARGET}, 0, 0] (fixed)",
        target=None,
        fixed_target=(WATER_TARGET, 0.0, 0.0),
    ),
    observation_dim=7,
    action_dim=1,
    episode_length=75,
    camera=CameraSpec((0.3, 0.0, 0.02), 0.9, 90.0, -50.0),
    vlm_image_size=360,
    metric="return",
)
