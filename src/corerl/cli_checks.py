"""Checks the ``corerl`` commands run on their arguments before any work: each failure is one ConfigError line."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

from corerl.config import METHOD_SECTIONS, TrainConfig
from corerl.errors import ConfigError


def number_list(text: str, option: str, kind: type = float, low: float = 0.0, open_low: bool = False) -> list:
    """``text`` as comma-separated numbers of ``kind``, each >= ``low`` (> with ``open_low``); ConfigError else."""
    bound = ("integers " if kind is int else "numbers ") + (f"> {low:g}" if open_low else f">= {low:g}")
    try:
        values = [kind(part) for part in text.split(",")]
    except ValueError:
        raise ConfigError(f"{option} must be comma-separated {bound}, got {text!r}") from None
    for value in values:
        if not math.isfinite(value) or value < low or (open_low and value == low):
            raise ConfigError(f"{option} must be comma-separated {bound}, got {text!r}")
    return values


def name_list(text: str, option: str) -> list[str]:
    """``text`` as comma-separated names, at least one and none repeated; ConfigError else."""
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise ConfigError(f"{option} needs at least one name")
    if len(set(names)) != len(names):
        raise ConfigError(f"{option} repeats a name: {text}")
    return names


def check_out(out: Path) -> None:
    """One line before any work unless ``out`` is or can become a folder we can write."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder")
    existing = out
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(f"--out {out}: {existing} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".corerl-write-probe-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ConfigError(f"--out {out} is not writable ({err.strerror or err} in {existing})") from None


def check_endpoints(config: TrainConfig) -> None:
    """One cheap request to each real LLM/VLM endpoint the run will query (not in replay mode), before any work."""
    from corerl.feedback.client import check_reachable

    used = METHOD_SECTIONS.get(config.method)
    for section, provider, real in (
        ("teacher", config.teacher.provider, config.teacher.teacher == "vlm"),
        ("frm", config.frm.provider, config.frm.proposer == "llm"),
    ):
        if real and (used is None or section in used) and provider.cache != "replay":
            check_reachable(provider, f"{section}.provider")
