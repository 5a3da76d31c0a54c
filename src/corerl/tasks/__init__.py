"""Task registry: ``metaworld/<name>``, ``deformable/<name>`` (MuJoCo ports), ``softgym/<name>`` (where installed)."""

from __future__ import annotations

from corerl.errors import ConfigError
from corerl.tasks import deformable, metaworld, softgym
from corerl.tasks.base import StepResult, Task, TaskSpec

__all__ = [
    "StepResult",
    "Task",
    "TaskSpec",
    "environment_source",
    "goal_images",
    "make_task",
    "task_names",
    "task_spec",
]


def task_names() -> tuple[str, ...]:
    """Names of all registered tasks (``softgym/*`` only where SoftGym imports)."""
    return metaworld.NAMES + deformable.NAMES + (softgym.NAMES if softgym.available() else ())


def _family(name: str):
    if name in softgym.NAMES and not softgym.available():
        raise ConfigError(f"task {name!r} is unavailable here: {softgym.unavailable_reason()}")
    if name not in task_names():
        raise ConfigError(f"unknown task {name!r}; valid tasks: {', '.join(task_names())}")
    return {"metaworld": metaworld, "deformable": deformable, "softgym": softgym}[name.split("/", 1)[0]]


def _check(name: str) -> None:
    _family(name)


def task_spec(name: str) -> TaskSpec:
    """The :class:`TaskSpec` of a task; :class:`ConfigError` naming the valid tasks if unknown."""
    return _family(name).spec(name)


def environment_source(name: str) -> str:
    """The environment code a code-generating baseline (Eureka) may read: observation code, no reward."""
    return _family(name).environment_source(name)


def make_task(name: str, seed: int, start: str = "near", disturbance: bool = False) -> Task:
    """A new environment instance of task ``name`` whose episodes are drawn from ``seed``.

    ``start`` is the MetaWorld start state (``near``: the paper's, ``metaworld``: MetaWorld's own); ``disturbance``
    adds the randomly moving red cube to every frame (:mod:`corerl.tasks.disturbance`). The deformable tasks have
    one start and no disturbance.
    """
    family = _family(name)
    if family is metaworld:
        return metaworld.MetaWorldTask(name, seed, start, disturbance)
    if disturbance:
        raise ConfigError(f"--scene.disturbance: {name} has no visual disturbance (MetaWorld tasks only)")
    return family.make(name, seed)


def goal_images(name: str, size: int, seed: int = 0, settle_steps: int = 5, max_tries: int = 20, start: str = "near"):
    """Start image I_s and goal image I_g of the paper, from the task's scripted expert.

    The goal image is the last frame of the first successful expert rollout (``settle_steps`` after success);
    the start image is the first frame of the same episode. Both hide the robot.

    Returns:
        ``(start, goal)``, uint8 ``[size, size, 3]`` each.
    """
    task = make_task(name, seed, start)
    for _ in range(max_tries):
        obs = task.reset()
        start = task.render(size)
        solved_at = None
        for step in range(task.spec.episode_length):
            result = task.step(task.expert_action(obs))
            obs = result.observation
            if result.success and solved_at is None:
                solved_at = step
            if solved_at is not None and (step - solved_at >= settle_steps or result.truncated):
                return start, task.render(size)
    raise RuntimeError(f"the scripted expert of {name} did not succeed in {max_tries} episodes")
