"""Named presets of :class:`~corerl.config.sections.TrainConfig` (the paper's tables, a laptop budget, tests)."""

from __future__ import annotations

from typing import Any

from corerl.config.sections import TrainConfig
from corerl.config.validation import apply_overrides
from corerl.errors import ConfigError

_RESNET = {"architecture": "resnet18", "batch_size": 8}

PRESETS: dict[str, dict[str, Any]] = {
    "metaworld": {"sac": {"hidden_layers": 3}},  # the authors' code's depth, chosen by measurement (docs/results.md)
    "quick": {
        "steps": 30_000,
        "eval_every": 5_000,
        "eval_episodes": 5,
        "checkpoint_every": 10_000,
        "core": {"warmup_steps": 2_000},
        "frm": {"candidate_steps": 1_000, "update_every": 7_500, "searches": 5},
        "rrm": {"query_every": 2_000, "max_feedback": 200},
        "pebble": {"unsup_steps": 2_000},
        "rlvlmf": {"query_every": 2_000, "max_feedback": 600},
        "erlvlm": {"query_every": 2_500, "max_feedback": 550},
        "prefvlm": {"query_every": 2_500, "max_feedback": 2_400},
        "codegen": {"candidate_steps": 500},
        "sac": {"precision": "auto"},
    },
    "cloth": {
        "steps": 15_000,
        "random_steps": 250,
        "sac": {"hidden_layers": 3, "hidden_units": 1024, "lr": 5e-4, "batch_size": 1024},
        "core": {"warmup_steps": 250},
        "frm": {"update_every": 2_500},
        "rrm": {
            "query_every": 1_000,
            "queries_per_session": 10,
            "max_feedback": 150,
            "segment": 3,
            "architecture": "resnet18",
            "batch_size": 8,
        },
        "pebble": {"unsup_steps": 250},
        "rlvlmf": {"query_every": 1_000, "queries_per_session": 50, "max_feedback": 500, **_RESNET},
        "erlvlm": {"query_every": 1_000, "queries_per_session": 50, "max_feedback": 750, **_RESNET},
        "prefvlm": {"query_every": 1_000, "queries_per_session": 120, "max_feedback": 1_790, "segment": 3},
    },
    "rope-water": {
        "steps": 100_000,
        "core": {"warmup_steps": 9_000},
        "frm": {"update_every": 25_000},
        "rrm": {
            "query_every": 5_000,
            "queries_per_session": 10,
            "max_feedback": 200,
            "segment": 3,
            "architecture": "resnet18",
            "batch_size": 8,
        },
        "rlvlmf": {"query_every": 5_000, "queries_per_session": 100, "max_feedback": 2_000, **_RESNET},
        "erlvlm": {"query_every": 5_000, "queries_per_session": 50, "max_feedback": 900, **_RESNET},
        "prefvlm": {"query_every": 5_000, "queries_per_session": 216, "max_feedback": 4_100},
    },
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
        "core": {"warmup_steps": 100, "reset_update": 5},
        "frm": {
            "candidate_steps": 200,
            "update_every": 500,
            "searches": 3,
            "candidates": 2,
            "init_eval_episodes": 1,
            "refine_until": 0,
        },
        "rrm": {"query_every": 250, "queries_per_session": 4, "max_feedback": 12, "segment": 10, "max_epochs": 2},
        "pebble": {"unsup_steps": 200, "reset_update": 5},
        "rlvlmf": {"query_every": 250, "queries_per_session": 4, "max_feedback": 12, "max_epochs": 2},
        "erlvlm": {"query_every": 250, "queries_per_session": 6, "max_feedback": 18, "max_epochs": 2},
        "prefvlm": {"query_every": 250, "queries_per_session": 8, "max_feedback": 24, "segment": 10, "max_epochs": 2},
        "codegen": {"candidate_steps": 200},
        "clip_score": {"image_size": 32},
    },
}
"""Named settings applied on top of the defaults: ``metaworld`` (paper tables), ``cloth`` and ``rope-water`` (paper
tables for the deformable tasks), ``quick`` (a 2-core laptop budget: ``make demo``'s), ``smoke`` (tests).

The baselines' label budgets are the paper's Table 3 (labels and images per task family) with the query schedules of
their public code (RL-VLM-F: 40 per 4000 steps; ERL-VLM: 50 per 5000; PrefVLM: PEBBLE's 5000-step interval);
``quick`` keeps their per-session counts and halves the intervals, as it does for CoRe."""


PRESET_DOCS: dict[str, str] = {
    "metaworld": "the paper's MetaWorld settings (500k steps), 3-layer SAC; the default",
    "quick": "a 2-core laptop budget of 30k steps (`make demo` runs 15k of them): SAC at 2 layers, formal reward 4 "
    "candidates × 1,000 steps, a refinement every 7,500; a formal-only warm-up to step 3,000, then 20 preference "
    "queries every 2,000; the baselines' query intervals halved",
    "cloth": "the paper's settings for deformable/fold-cloth: 15k steps, ResNet-18 reward models, 3-step segments",
    "rope-water": "the paper's settings for deformable/straighten-rope and pass-water: 100k steps, ResNet-18 reward "
    "models, 3-step segments",
    "smoke": "a test-sized run: 1000 steps, tiny networks, no video or TensorBoard (for tests, not for results)",
}
"""One line per preset, for ``corerl train --help``."""

METHOD_SECTIONS: dict[str, tuple[str, ...]] = {
    "core": ("core", "frm", "rrm", "teacher"),
    "frm": ("core", "frm", "rrm", "teacher"),
    "frm-fused": ("core", "frm", "rrm", "teacher"),
    "rrm": ("rrm", "teacher"),
    "rrm-no-imp": ("rrm", "teacher"),
    "clip-score": ("clip_score",),
    "eureka": ("frm", "codegen"),
    "text2reward": ("frm", "codegen"),
    "rl-vlm-f": ("pebble", "rlvlmf", "teacher"),
    "prefvlm": ("pebble", "prefvlm", "similarity"),
    "erl-vlm": ("pebble", "erlvlm", "rating", "teacher"),
    "env-dense": (),
    "env-sparse": (),
}
"""The config sections each method reads (besides ``sac`` and the top level): :func:`check_run` checks their
task-dependent limits, and the CLI checks the endpoints of those that can query one."""

RUN_SECTIONS: tuple[str, ...] = ("scene", "sac", "log")
"""The config sections every run reads, whatever its method (with the top-level settings)."""

_COMPANIONS: dict[str, tuple[str, ...]] = {"teacher": ("human",)}
"""Sections read along with another: the labeling page's (``--teacher human``) with the teacher's."""

SECTION_NEEDS: dict[str, tuple[str, str]] = {
    "teacher.provider": ("teacher.teacher", "vlm"),
    "frm.provider": ("frm.proposer", "llm"),
    "human": ("teacher.teacher", "human"),
}
"""Sections a run reads only when a setting has one value: section -> (setting, value). A run with ``--teacher vlm``
reads the VLM's endpoint, one with ``--teacher human`` the labeling page's settings."""


def method_sections(method: str) -> tuple[str, ...]:
    """Every config section a run of ``method`` reads: :data:`RUN_SECTIONS`, the method's :data:`METHOD_SECTIONS`
    and their companions (``human`` with ``teacher``); ``corerl train --method M --help`` shows these."""
    own = METHOD_SECTIONS[method]
    companions = [c for name in own for c in _COMPANIONS.get(name, ())]
    return tuple(dict.fromkeys((*RUN_SECTIONS, *own, *companions)))


def preset(name: str) -> TrainConfig:
    """The :class:`TrainConfig` of a named preset."""
    if name not in PRESETS:
        raise ConfigError(f"--preset: unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
    return apply_overrides(TrainConfig(), PRESETS[name])
