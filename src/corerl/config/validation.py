"""Reading and checking configs: field docs and specs from the types, overrides, validation, JSON."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import math
import re
import textwrap
import typing
from dataclasses import dataclass
from functools import cache
from typing import Annotated, Any, Literal

from corerl.config.sections import (
    Pattern,
    ProviderConfig,
    Range,
    SACConfig,
    SimilarityConfig,
    TrainConfig,
)
from corerl.errors import ConfigError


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


@dataclass(frozen=True)
class FieldSpec:
    """What a config field accepts, read off its type: the Python type, choices, range and pattern."""

    kind: type
    choices: tuple | None = None
    range: Range | None = None
    pattern: Pattern | None = None

    def describe(self) -> str:
        """The accepted values in words (``one of a, b``, ``> 0``, ...), or '' for any value of the kind."""
        if self.choices is not None:
            return "one of " + ", ".join(map(str, self.choices))
        if self.range is not None:
            return str(self.range)
        return self.pattern.meaning if self.pattern is not None else ""


@cache
def field_specs(cls: type) -> dict[str, FieldSpec]:
    """:class:`FieldSpec` of every field of config dataclass ``cls`` (nested sections: ``kind`` is their class)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    specs = {}
    for f in dataclasses.fields(cls):
        hint, meta = hints[f.name], ()
        if typing.get_origin(hint) is Annotated:
            hint, meta = hint.__origin__, hint.__metadata__
        choices = None
        if typing.get_origin(hint) is Literal:
            choices = typing.get_args(hint)
            hint = type(choices[0])
        specs[f.name] = FieldSpec(
            hint,
            choices,
            next((m for m in meta if isinstance(m, Range)), None),
            next((m for m in meta if isinstance(m, Pattern)), None),
        )
    return specs


def flag(path: str) -> str:
    """The CLI flag of a dotted field path: ``rrm.query_every`` -> ``--rrm.query-every``."""
    return "--" + path.replace("_", "-")


_KIND_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _typed(value: Any, spec: FieldSpec, path: str) -> Any:
    """``value`` checked against ``spec.kind`` (an int is taken for a float field); ConfigError otherwise."""
    kind = spec.kind
    ok = isinstance(value, kind) and (kind is bool or not isinstance(value, bool))
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value, ok = float(value), True
    if not ok:
        raise ConfigError(f"{flag(path)} must be {_KIND_NAMES.get(kind, kind.__name__)}, got {value!r}")
    return value


def apply_overrides(config: Any, overrides: dict[str, Any], prefix: str = "") -> Any:
    """A validated copy of dataclass ``config`` with nested ``overrides`` applied.

    ``prefix`` is the dotted path of ``config`` in a :class:`TrainConfig` (``"teacher."``), for error messages.

    Raises:
        ConfigError: One line naming the flag of an unknown key, a value of the wrong type, choice or range.
    """
    return validate(_apply(config, overrides, prefix), prefix)


def _apply(config: Any, overrides: Any, prefix: str) -> Any:
    if dataclasses.is_dataclass(overrides) and isinstance(overrides, type(config)):
        overrides = dataclasses.asdict(overrides)
    if not isinstance(overrides, dict):
        where = f"{flag(prefix[:-1])} is a section and" if prefix else "a config"
        raise ConfigError(f"{where} must be a mapping of settings, got {overrides!r}")
    specs = field_specs(type(config))
    changes = {}
    for key, value in overrides.items():
        if key not in specs:
            raise ConfigError(
                f"unknown setting {flag(prefix + str(key))} ({type(config).__name__}); valid: {', '.join(specs)}"
            )
        current = getattr(config, key)
        if dataclasses.is_dataclass(current):
            changes[key] = _apply(current, value, f"{prefix}{key}.")
        else:
            changes[key] = _typed(value, specs[key], prefix + key)
    return dataclasses.replace(config, **changes)


def validate(config: Any, prefix: str = "") -> Any:
    """Check every field of dataclass ``config`` (and of its sections): type, choice, range, pattern, relations.

    Returns ``config``. Raises :class:`ConfigError` with one line naming the bad field's flag.
    """
    for name, spec in field_specs(type(config)).items():
        value, path = getattr(config, name), prefix + name
        if dataclasses.is_dataclass(spec.kind):
            if not isinstance(value, spec.kind):
                raise ConfigError(f"{flag(path)} must be a {spec.kind.__name__} section, got {value!r}")
            validate(value, path + ".")
            continue
        _typed(value, spec, path)
        if spec.choices is not None and value not in spec.choices:
            raise ConfigError(f"{flag(path)}: unknown value {value!r}; valid: {', '.join(map(str, spec.choices))}")
        if spec.kind is float and not math.isfinite(value):
            raise ConfigError(f"{flag(path)} must be a finite number, got {value}")
        if spec.range is not None and value not in spec.range:
            raise ConfigError(f"{flag(path)} must be {spec.range}, got {value}")
        if spec.pattern is not None and not re.fullmatch(spec.pattern.regex, value):
            raise ConfigError(f"{flag(path)} must be {spec.pattern.meaning}, got {value!r}")
    _relations(config, prefix)
    return config


def _relations(config: Any, prefix: str) -> None:
    """Checks that involve two fields of one section."""
    if isinstance(config, SACConfig) and not config.log_std_min < config.log_std_max:
        raise ConfigError(
            f"{flag(prefix + 'log_std_min')} ({config.log_std_min}) must be below "
            f"{flag(prefix + 'log_std_max')} ({config.log_std_max})"
        )
    if isinstance(config, SimilarityConfig) and config.scorer == "checkpoint" and not config.checkpoint:
        raise ConfigError(f"{flag(prefix + 'scorer')} checkpoint needs {flag(prefix + 'checkpoint')} (a model folder)")
    if isinstance(config, ProviderConfig) and config.max_backoff_s < config.backoff_s:
        raise ConfigError(f"{flag(prefix + 'max_backoff_s')} must be >= {flag(prefix + 'backoff_s')}")


def to_json(config: Any) -> str:
    """The resolved config as JSON text."""
    return json.dumps(dataclasses.asdict(config), indent=2, sort_keys=True)


LEGACY_DEFAULTS = {
    ("sac", "update"): "autograd",
    ("teacher", "image_noise_scale"): 1.0,
    ("teacher", "image_threshold_scale"): 1.0,
}
"""What a stored config that predates a setting ran with, where that differs from today's default: before
``sac.update`` existed, every run took the autograd update; before the image level's multipliers, the image-level
simulated VLM had the video level's noise and threshold."""


def _before_0_2(data: dict[str, Any]) -> dict[str, Any]:
    """A config written before 0.2, read as it ran: ``frm.init_steps`` was each F_c candidate's budget (or the
    whole search's, with ``init_steps_per = total``) scored by evaluation success, refinement had no step limit, and
    CoRe clipped both rewards to 0.5 and summed them from step N on, with no warm-up and no critic reset; ``rrm`` and
    ``rrm-no-imp`` did not clip their residual (rrm.clip was CoRe's)."""
    frm = dict(data["frm"])
    steps, per = frm.pop("init_steps"), frm.pop("init_steps_per", "candidate")
    frm.update(
        candidate_steps=steps if per == "candidate" else max(1, steps // frm.get("candidates", 4)),
        candidate_fraction=0.1 if steps else 0.0,
        candidate_score="eval",
        refine_until=0,
    )
    out = {"core": {"fusion": "clip", "warmup_steps": 0, "reset_update": 0}, **data, "frm": frm}
    if data.get("method") in ("rrm", "rrm-no-imp") and isinstance(data.get("rrm"), dict):
        out["rrm"] = {**data["rrm"], "clip": 1.0}  # the residual-only ablations ignored rrm.clip then
    return out


def from_dict(data: dict[str, Any]) -> TrainConfig:
    """Rebuild a :class:`TrainConfig` from :func:`to_json`'s output (types, choices and ranges checked).

    A setting added since the config was written takes its default, or its :data:`LEGACY_DEFAULTS` value; a config
    written before 0.2 is read as it ran (:func:`_before_0_2`).
    """
    if isinstance(data.get("frm"), dict) and "init_steps" in data["frm"]:
        data = _before_0_2(data)
    for (section, key), value in LEGACY_DEFAULTS.items():
        stored = data.get(section)
        if isinstance(stored, dict) and key not in stored:
            data = {**data, section: {**stored, key: value}}
    return apply_overrides(TrainConfig(), data)
