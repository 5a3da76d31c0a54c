"""The paper's three SoftGym tasks ported to MuJoCo 3.3 (CPU): Fold Cloth, Straighten Rope, Pass Water.

SoftGym runs on NVIDIA FleX (a closed CUDA library), so these are stand-ins built from MuJoCo's own deformable
models with the paper's observation and action spaces and SoftGym's metrics (``../shared/reference/deformable.md``
has the measured recipes and traps):

- ``deformable/fold-cloth``: a 15x15 flexcomp cloth (edge constraints) on a table, one picker holding its top-left
  corner; an action is a 2-d target in [-1, 1]^2 (scaled to the table) to which the corner is lifted, carried and
  lowered. Three moves per episode (SoftGym's ClothFoldDiagonal is one move; the paper's 3-step segments need at
  least three). Reward: minus the mean distance of 36 tracked particles to their diagonally folded positions.
- ``deformable/straighten-rope``: a 20-segment cable (bend and twist stiffness) held at both ends by pickers;
  the action is the 3-d displacement of each picker; a move that would stretch the rope past its rest length is
  reverted (SoftGym's check). Reward: ``min(end-to-end distance, 1.1 L)`` per step, horizon 40.
- ``deformable/pass-water``: 150 frictionless spheres in an open cup on a kinematic slide joint; the action moves
  the cup along x; reward ``-10 * spilled fraction - |target - x|`` per step (SoftGym), horizon 75, a red target
  marker on the floor.

Pickers are never drawn in the images (the paper hides them), and frames re-render exactly from saved states.
"""

from __future__ import annotations

from corerl.tasks.base import TaskSpec
from corerl.tasks.deformable import cloth, rope, water
from corerl.tasks.deformable.base import MujocoTask
from corerl.tasks.deformable.rope import ROPE_LENGTH
from corerl.tasks.deformable.water import WATER_TARGET

__all__ = ["NAMES", "ROPE_LENGTH", "WATER_TARGET", "environment_source", "make", "spec"]

_MODULES = {m.SPEC.name: m for m in (cloth, rope, water)}
_CLASSES = {"deformable/fold-cloth": cloth.FoldCloth, "deformable/straighten-rope": rope.StraightenRope,
            "deformable/pass-water": water.PassWater}  # fmt: skip
NAMES = tuple(_CLASSES)


def spec(name: str) -> TaskSpec:
    """The spec of a deformable task."""
    return _MODULES[name].SPEC


def make(name: str, seed: int) -> MujocoTask:
    """A new instance of a deformable task."""
    return _CLASSES[name](name, seed)


def environment_source(name: str) -> str:
    """The port's environment code for Eureka: its model and observation code, without the reward."""
    import inspect

    task = _CLASSES[name]
    keep = ("_xml", "reset", "_observation")
    parts = [f"class {task.__name__}:"]
    parts += [inspect.getsource(getattr(task, method)) for method in keep if method in task.__dict__]
    parts.append("# Rest of the environment definition omitted (the reward and the success check are not shown).")
    return "\n".join(parts)
