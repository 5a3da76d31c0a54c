"""A sweep's grid: tasks x methods x seeds x config overrides, resolved into one checked config per trial."""

from __future__ import annotations

import dataclasses
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from corerl.config import TrainConfig, apply_overrides, field_specs, flag, from_dict, preset, to_json
from corerl.errors import ConfigError
from corerl.run_checks import check_run

BOOKKEEPING = (
    "seed", "torch_threads", "device", "progress_bar", "tensorboard", "checkpoint_every", "retain_freed_memory",
)  # fmt: skip
"""Top-level settings that choose where and how a run is computed, not what it learns: ``corerl report`` pools runs
that differ only in these (the seed is what it pools over; the others leave the learning as it is)."""
SAME_LEARNING = ("sac.update",)
"""Settings that choose how the same computation is carried out: ``sac.update`` (the fused update computes the
autograd path's gradients; ``tests/test_rl.py`` checks one step to 1e-4 and 50 steps to 1e-3, and
``docs/results.md`` has both paths' 30k-step curves). ``corerl report`` pools runs that differ in them, and a sweep
continues a trial started with another value (with the value it started with)."""


@dataclass(frozen=True)
class Grid:
    """What a sweep runs: every combination of tasks, methods, seeds and the values of each ``--set`` field.

    Fields:
        tasks: Task names (``corerl tasks``).
        methods: Method names (``corerl methods``).
        seeds: Seeds, the outermost loop of the run order (seed 0 of every cell runs first).
        preset: Named settings every trial starts from.
        overrides: Dotted field path -> the values it takes (one value: the same setting for every trial).
    """

    tasks: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    preset: str = "metaworld"
    overrides: dict[str, tuple[Any, ...]] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready form (the manifest's ``grid``)."""
        return {
            "tasks": list(self.tasks),
            "methods": list(self.methods),
            "seeds": list(self.seeds),
            "preset": self.preset,
            "overrides": {k: list(v) for k, v in self.overrides.items()},
        }


@dataclass(frozen=True)
class Trial:
    """One run of a sweep: its folder name (its coordinates) and its resolved, checked config."""

    name: str
    config: TrainConfig
    coordinates: dict[str, Any]


def field_spec(path: str):
    """The :class:`~corerl.config.FieldSpec` of dotted ``path`` in :class:`TrainConfig`; ConfigError if none."""
    cls, parts = TrainConfig, path.split(".")
    for i, part in enumerate(parts):
        specs = field_specs(cls)
        if part not in specs:
            where = ".".join(parts[:i]) or "the top level"
            raise ConfigError(f"--set {path}: no setting {part!r} in {where}; valid: {', '.join(specs)}")
        spec = specs[part]
        if dataclasses.is_dataclass(spec.kind):
            if i == len(parts) - 1:
                raise ConfigError(f"--set {path} is a section; name one of its settings ({path}.NAME)")
            cls = spec.kind
        elif i < len(parts) - 1:
            raise ConfigError(f"--set {path}: {'.'.join(parts[: i + 1])} is a setting, not a section")
    return spec


def _parse_value(text: str, spec, path: str) -> Any:
    kind = spec.kind
    if kind is bool:
        lowered = text.strip().lower()
        if lowered in ("true", "1", "yes", "on"):
            return True
        if lowered in ("false", "0", "no", "off"):
            return False
        raise ConfigError(f"--set {path}: {text!r} is not true or false")
    try:
        return kind(text.strip()) if kind in (int, float) else text
    except ValueError:
        raise ConfigError(f"--set {path}: {text!r} is not {'an integer' if kind is int else 'a number'}") from None


def parse_set(items: list[str]) -> dict[str, tuple[Any, ...]]:
    """``["rrm.kl_weight=0,5", "steps=2000"]`` -> ``{"rrm.kl_weight": (0.0, 5.0), "steps": (2000,)}``, typed by
    the field (dashes in names read as underscores); ConfigError on an unknown field or an unreadable value."""
    out: dict[str, tuple[Any, ...]] = {}
    for item in items:
        path, sep, values = item.partition("=")
        path = path.strip().replace("-", "_")
        if not sep or not path or not values.strip():
            raise ConfigError(f"--set takes FIELD=VALUE[,VALUE...], got {item!r}")
        if path in ("task", "method"):
            raise ConfigError(f"--set {path}: give {path}s with --{path}s")
        if path in out:
            raise ConfigError(f"--set {path} is given twice")
        spec = field_spec(path)
        parsed = tuple(_parse_value(v, spec, path) for v in values.split(","))
        if len(set(parsed)) != len(parsed):
            raise ConfigError(f"--set {path} repeats a value: {values}")
        out[path] = parsed
    return out


def _nested(flat: dict[str, Any]) -> dict:
    tree: dict = {}
    for path, value in flat.items():
        node = tree
        *parents, leaf = path.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def _shown(value: Any) -> str:
    return json.dumps(value) if isinstance(value, bool) else f"{value:g}" if isinstance(value, float) else str(value)


def trials(grid: Grid, defaults: dict[str, Any] | None = None) -> list[Trial]:
    """Every trial of ``grid``, seed-major (seed 0 of every task, method and setting first), each config checked
    as ``corerl train`` checks it.

    ``defaults`` (dotted path -> value) are set on every trial unless the grid sets that path (the sweep's
    bookkeeping: torch threads, no progress bar). Raises ConfigError, naming the trial, before any work.
    """
    if not (grid.tasks and grid.methods and grid.seeds):
        raise ConfigError("a sweep needs at least one task, one method and one seed")
    base = preset(grid.preset)
    varied = [path for path, values in grid.overrides.items() if len(values) > 1]
    combos = list(itertools.product(*(grid.overrides[p] for p in varied))) or [()]
    fixed = {p: v[0] for p, v in grid.overrides.items() if len(v) == 1}
    out, names = [], set()
    for seed in grid.seeds:
        for task in grid.tasks:
            for method in grid.methods:
                for combo in combos:
                    chosen = dict(zip(varied, combo, strict=True))
                    flat = {**(defaults or {}), **fixed, **chosen, "task": task, "method": method, "seed": seed}
                    label = "".join(f"_{p}={_shown(v)}" for p, v in chosen.items())
                    name = f"{task.replace('/', '-')}_{method}{label}_s{seed}"
                    try:
                        config = check_run(apply_overrides(base, _nested(flat)), list(flat))
                    except ConfigError as err:
                        raise ConfigError(f"trial {name}: {err}") from None
                    if name in names:
                        raise ConfigError(f"two trials are both named {name}")
                    names.add(name)
                    out.append(Trial(name, config, {"task": task, "method": method, "seed": seed, **chosen}))
    return out


def config_differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted paths whose values differ between two config dicts (``dataclasses.asdict`` form)."""
    diffs = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            diffs += config_differences(x, y, f"{prefix}{key}.")
        elif x != y:
            diffs.append(prefix + key)
    return diffs


def _read_by(path: str, method: str) -> bool:
    """Whether the dotted setting ``path`` can change what ``method`` learns: a top-level setting, or one of a
    section that every method reads (``sac``, ``scene``) or that this one does (``corerl.config.METHOD_SECTIONS``)."""
    from corerl.config import METHOD_SECTIONS

    section, _, rest = path.partition(".")
    return not rest or section in ("sac", "scene", *METHOD_SECTIONS.get(method, ()))


def check_existing(trial: Trial, run_dir: Path) -> None:
    """ConfigError unless ``run_dir`` is empty or holds a run of ``trial``'s config (a rerun continues it, with its
    own stored config): equal in every setting the method reads, but those of :data:`SAME_LEARNING`."""
    path = run_dir / "config.json"
    if not path.exists():
        return
    # read as a run is resumed: a setting added to corerl since the run started takes its default
    stored = json.loads(to_json(from_dict(json.loads(path.read_text()))))
    wanted = json.loads(to_json(trial.config))
    method = trial.config.method
    diffs = [d for d in config_differences(stored, wanted) if d not in SAME_LEARNING and _read_by(d, method)]
    if diffs:
        shown = ", ".join(f"{flag(d)}" for d in diffs[:4]) + (" ..." if len(diffs) > 4 else "")
        raise ConfigError(
            f"{run_dir} holds a run with other settings ({shown} differ); the same --out continues only the same "
            "sweep: use another --out"
        )
