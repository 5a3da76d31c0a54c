"""Run configuration: one dataclass per part, paper settings as defaults, named presets.

Every field has a docstring (the string literal right below it); they are the CLI's ``--help``.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import textwrap
from dataclasses import dataclass, field
from functools import cache
from typing import Any

from corerl.errors import ConfigError


@dataclass
class SACConfig:
    """Soft Actor-Critic (paper table "Hyperparameters for policy learning")."""

    hidden_layers: int = 2
    """Hidden layers of actor and critic MLPs."""
    hidden_units: int = 256
    """Units per hidden layer."""
    lr: float = 3e-4
    """Adam learning rate of actor and critics."""
    alpha_lr: float = 1e-4
    """Adam learning rate of the log-temperature (PEBBLE/BPref value; the paper does not list one)."""
    batch_size: int = 512
    """Transitions per gradient step."""
    init_temperature: float = 0.1
    """Initial entropy temperature alpha."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target critics."""
    target_update_every: int = 2
    """Gradient steps between target-critic updates."""
    log_std_min: float = -5.0
    """Lower bound of the actor's log standard deviation."""
    log_std_max: float = 2.0
    """Upper bound of the actor's log standard deviation."""


@dataclass
class TrainConfig:
    """The training loop (Algorithm 1's outer loop) and run bookkeeping."""

    task: str = "metaworld/drawer-open"
    """Task name (see ``corerl tasks``)."""
    method: str = "env-dense"
    """Method name (see ``corerl methods``)."""
    steps: int = 500_000
    """Environment steps to train for (one SAC update per step after the random steps)."""
    seed: int = 0
    """Run seed; every random generator of the run is derived from it."""
    random_steps: int = 1_000
    """Initial steps with uniformly random actions and no updates."""
    eval_every: int = 10_000
    """Steps between evaluations (an evaluation also runs at the last step)."""
    eval_episodes: int = 10
    """Episodes per evaluation, deterministic policy, on a separately seeded environment."""
    checkpoint_every: int = 25_000
    """Steps between checkpoints (rounded up to an episode end; one is also written at the end)."""
    buffer_capacity: int = 1_000_000
    """Replay-buffer capacity in transitions (the ring buffer wraps beyond it)."""
    frame_size: int = 64
    """Side in pixels of the per-step frames stored for image reward models (used only by methods that need them)."""
    video: bool = True
    """Write an mp4 of the final policy into the run folder."""
    video_size: int = 320
    """Side in pixels of the video frames."""
    tensorboard: bool = True
    """Also log to TensorBoard (``tb/`` in the run folder)."""
    torch_threads: int = 2
    """torch CPU threads for the SAC update (the machine's core count is a good start)."""
    device: str = "cpu"
    """torch device for networks and replay buffer (``cpu`` or ``cuda``)."""
    progress_bar: bool = True
    """Show a progress bar with steps/s, ETA and the latest success rate."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC settings."""


PRESETS: dict[str, dict[str, Any]] = {
    "metaworld": {},
    "fold-cloth": {"sac": {"hidden_layers": 3, "hidden_units": 1024, "lr": 5e-4, "batch_size": 1024}},
    "demo": {"steps": 30_000, "eval_every": 5_000, "eval_episodes": 5, "checkpoint_every": 10_000},
    "smoke": {
        "steps": 1_000,
        "random_steps": 200,
        "eval_every": 500,
        "eval_episodes": 1,
        "checkpoint_every": 500,
        "video": False,
        "tensorboard": False,
        "progress_bar": False,
        "torch_threads": 1,
        "sac": {"hidden_units": 32, "batch_size": 64},
    },
}
"""Named settings applied on top of the defaults: ``metaworld`` (paper), ``fold-cloth`` (paper),
``demo`` (the README quick start), ``smoke`` (tests)."""


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Docstrings of a dataclass's fields (the string literal following each field)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def apply_overrides(config: Any, overrides: dict[str, Any]) -> Any:
    """A copy of dataclass ``config`` with nested ``overrides`` applied; unknown keys raise :class:`ConfigError`."""
    changes = {}
    names = {f.name: f for f in dataclasses.fields(config)}
    for key, value in overrides.items():
        if key not in names:
            raise ConfigError(f"unknown setting {key!r} of {type(config).__name__}; valid: {', '.join(names)}")
        current = getattr(config, key)
        changes[key] = apply_overrides(current, value) if dataclasses.is_dataclass(current) else value
    return validate(dataclasses.replace(config, **changes))


def validate(config: Any) -> Any:
    """Check value ranges; raises :class:`ConfigError` with one line naming the bad field."""
    positive = {
        "SACConfig": (
            "hidden_layers",
            "hidden_units",
            "lr",
            "alpha_lr",
            "batch_size",
            "init_temperature",
            "target_update_every",
        ),
        "TrainConfig": (
            "steps",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
            "buffer_capacity",
            "frame_size",
            "video_size",
            "torch_threads",
        ),
    }.get(type(config).__name__, ())
    for name in positive:
        if getattr(config, name) <= 0:
            raise ConfigError(f"{name} must be > 0, got {getattr(config, name)}")
    if isinstance(config, SACConfig) and not (0 < config.gamma <= 1 and 0 < config.tau <= 1):
        raise ConfigError("gamma and tau must lie in (0, 1]")
    if isinstance(config, TrainConfig) and config.random_steps < 0:
        raise ConfigError(f"random_steps must be >= 0, got {config.random_steps}")
    return config


def preset(name: str) -> TrainConfig:
    """The :class:`TrainConfig` of a named preset."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
    return apply_overrides(TrainConfig(), PRESETS[name])


def to_json(config: Any) -> str:
    """The resolved config as JSON text."""
    return json.dumps(dataclasses.asdict(config), indent=2, sort_keys=True)


def from_dict(data: dict[str, Any]) -> TrainConfig:
    """Rebuild a :class:`TrainConfig` from :func:`to_json`'s output."""
    return apply_overrides(TrainConfig(), data)
