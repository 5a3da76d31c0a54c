"""Fast headless offscreen rendering of MuJoCo scenes.

Shadows, reflections, skybox and multisampling are off: on a CPU (EGL on llvmpipe) they dominate the cost of a
frame. The backend is chosen once per process: ``MUJOCO_GL`` if set, else EGL, then OSMesa.
Frames are returned upright (row 0 is the top of the image), uint8 ``[H, W, 3]``.
"""

from __future__ import annotations

import atexit
import ctypes.util
import os
import weakref
from dataclasses import dataclass

import numpy as np

from corerl.errors import RenderError

_BACKENDS = (("egl", "EGL"), ("osmesa", "OSMesa"))
#: Geom group that holds the robot's geoms; it is switched off when the robot is hidden.
ROBOT_GEOM_GROUP = 5


def select_gl_backend() -> str:
    """Choose the MuJoCo GL backend (must run before ``mujoco`` is first imported) and return its name.

    ``MUJOCO_GL`` wins when set; otherwise EGL when ``libEGL`` is present, else OSMesa.
    """
    if "MUJOCO_GL" not in os.environ:
        for backend, library in _BACKENDS:
            if ctypes.util.find_library(library):
                os.environ["MUJOCO_GL"] = backend
                os.environ.setdefault("PYOPENGL_PLATFORM", backend)
                break
        else:
            raise RenderError(
                "no offscreen OpenGL library found: install EGL (libegl1 libgl1-mesa-dri) or OSMesa (libosmesa6)"
            )
    return os.environ["MUJOCO_GL"]


@dataclass(frozen=True)
class CameraSpec:
    """A free camera aimed at the task's objects (added where MetaWorld has no suitable camera).

    Attributes:
        lookat: World point the camera looks at, metres.
        distance: Distance from the camera to ``lookat``, metres.
        azimuth: Horizontal angle, degrees (90 looks along +y, i.e. from the robot towards the table's far side).
        elevation: Vertical angle, degrees; negative looks down.
    """

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float


_LIVE_RENDERERS: weakref.WeakSet = weakref.WeakSet()
_EXIT_HOOK = []  # non-empty once the exit hook is registered


def _close_renderers() -> None:
    # Closing GL contexts during interpreter teardown raises noisy EGL errors; close them while EGL is alive.
    for renderer in list(_LIVE_RENDERERS):
        renderer.close()


class SceneRenderer:
    """Renders one MuJoCo model at one size with the fast settings.

    One instance owns one GL context; create one per (model, size) and keep it for the process lifetime.
    """

    def __init__(self, model, width: int, height: int) -> None:
        import mujoco

        self._mujoco = mujoco
        model.vis.quality.shadowsize = 0
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        if not _EXIT_HOOK:
            atexit.register(_close_renderers)  # registered after mujoco's own EGL teardown, so it runs first
            _EXIT_HOOK.append(True)
        _LIVE_RENDERERS.add(self)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._options = {}
        for hide_robot in (False, True):
            opt = mujoco.MjvOption()
            opt.sitegroup[:] = 0  # sites are markers, not objects: never drawn
            opt.geomgroup[ROBOT_GEOM_GROUP] = 0 if hide_robot else 1
            self._options[hide_robot] = opt

    def close(self) -> None:
        """Release the GL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def render(self, data, camera: CameraSpec, hide_robot: bool, decorate=None) -> np.ndarray:
        """Render ``data`` from ``camera``; returns a new upright uint8 array ``[H, W, 3]``.

        ``decorate(scene)`` may add visual-only geoms to the scene before it is drawn (the visual disturbance).
        """
        cam = self._camera
        cam.lookat[:] = camera.lookat
        cam.distance = camera.distance
        cam.azimuth = camera.azimuth
        cam.elevation = camera.elevation
        self._renderer.update_scene(data, cam, self._options[hide_robot])
        flags = self._renderer.scene.flags
        rnd = self._mujoco.mjtRndFlag
        flags[rnd.mjRND_SHADOW] = 0
        flags[rnd.mjRND_REFLECTION] = 0
        flags[rnd.mjRND_SKYBOX] = 0
        if decorate is not None:
            decorate(self._renderer.scene)
        return self._renderer.render()


def sim_state_of(data) -> np.ndarray:
    """Per-step simulator state that re-renders a step exactly: qpos, qvel, mocap positions and orientations."""
    return np.concatenate([data.qpos, data.qvel, data.mocap_pos.ravel(), data.mocap_quat.ravel()])


def load_sim_state(model, data, state: np.ndarray) -> None:
    """Write :func:`sim_state_of`'s vector into ``data`` and recompute its kinematics."""
    import mujoco

    nq, nv, nm = model.nq, model.nv, model.nmocap
    data.qpos[:] = state[:nq]
    data.qvel[:] = state[nq : nq + nv]
    data.mocap_pos[:] = state[nq + nv : nq + nv + 3 * nm].reshape(nm, 3)
    data.mocap_quat[:] = state[nq + nv + 3 * nm :].reshape(nm, 4)
    mujoco.mj_forward(model, data)
