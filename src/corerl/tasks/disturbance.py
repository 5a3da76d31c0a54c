"""The visual disturbance of the paper's appendix: a red cube that moves randomly through the scene.

It is drawn into the rendered scene only (an extra geom added to MuJoCo's visual scene after the model's own), so
it can change neither the physics nor the state observation: it exists in no model, no body and no contact. Every
frame shows it (the VLM's, the reward model's, the video), at a position that is part of the step's render state,
so a re-rendered step shows it where it was.
"""

from __future__ import annotations

import numpy as np

CUBE_HALF_SIZE = 0.025
"""Half the cube's side (m)."""
CUBE_RGBA = (0.9, 0.05, 0.05, 1.0)
"""Its colour: red."""
NEARER = 0.35
"""The path's centre lies this share of the camera distance in front of the look-at point, towards the camera."""
REACH = 0.6
"""How far it moves from its centre, as a share of the half-width the camera sees at that depth (so it stays in
view), mostly above the centre; it also moves +-10 % of the camera distance in depth."""
TABLE_TOP = 0.0
"""Height of MetaWorld's table surface (m)."""
FOVY_DEG = 45.0
"""MuJoCo's default vertical field of view of a free camera."""


class Disturbance:
    """The cube's path: per episode, a random smooth motion (two sinusoids per axis), drawn from its own stream.

    The motion is laid out in the task camera's image plane, in front of the objects, so the cube stays in view.

    Args:
        seed: Seeds the paths (a stream separate from the task's, which therefore places objects as without it).
        camera: The task camera (:class:`~corerl.tasks.render.CameraSpec`).
    """

    def __init__(self, seed: int, camera) -> None:
        self.rng = np.random.default_rng([seed, 0xD157])
        az, el = np.radians(camera.azimuth), np.radians(camera.elevation)
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        right = np.array([np.sin(az), -np.cos(az), 0.0])
        up = np.cross(right, forward)
        depth = (1 - NEARER) * camera.distance  # between the camera and the objects, so that none hides it
        half = depth * np.tan(np.radians(FOVY_DEG) / 2)
        self.center = np.asarray(camera.lookat, dtype=np.float64) - NEARER * camera.distance * forward
        self.axes = np.stack([REACH * half * right, REACH * half * up, 0.1 * camera.distance * forward])
        self._params = np.zeros((4, 3))
        self.step = 0

    def new_episode(self) -> None:
        """Draw the next episode's path (frequencies in cycles per step, phases)."""
        self._params = np.stack(
            [
                self.rng.uniform(0.002, 0.01, 3),
                self.rng.uniform(0, 2 * np.pi, 3),
                self.rng.uniform(0.01, 0.03, 3),
                self.rng.uniform(0, 2 * np.pi, 3),
            ]
        )
        self.step = 0

    def advance(self) -> None:
        """One environment step."""
        self.step += 1

    def position(self) -> np.ndarray:
        """Where the cube is at the current step."""
        slow_f, slow_phase, fast_f, fast_phase = self._params
        t = self.step
        wave = 0.75 * np.sin(2 * np.pi * slow_f * t + slow_phase) + 0.25 * np.sin(2 * np.pi * fast_f * t + fast_phase)
        wave[1] = 0.3 + 0.7 * wave[1]  # more above the look-at point than below it, where the table hides it
        position = self.center + wave @ self.axes
        position[2] = max(position[2], TABLE_TOP + CUBE_HALF_SIZE)  # above the table, never inside it
        return position

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "params": self._params.copy(), "step": self.step}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self._params, self.step = np.array(state["params"]), int(state["step"])


def draw_cube(scene, position: np.ndarray) -> None:
    """Append the cube to a MuJoCo visual scene (after ``mjv_updateScene``, before rendering)."""
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        mujoco.mjtGeom.mjGEOM_BOX,
        np.full(3, CUBE_HALF_SIZE),
        np.asarray(position, dtype=np.float64),
        np.eye(3).ravel(),
        np.asarray(CUBE_RGBA, dtype=np.float32),
    )
    scene.ngeom += 1
