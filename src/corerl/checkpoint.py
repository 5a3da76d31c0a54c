"""The versioned checkpoint file: tensors and JSON-able values only, loadable with ``torch.load(weights_only=True)``.

Layout and versions: ``docs/checkpoint.md``. numpy arrays are stored as ``{"__ndarray__": tensor}`` and numpy
scalars as Python numbers, so that no pickled class is needed to read a checkpoint; the file is written to a
temporary name and renamed, so a kill never leaves half a checkpoint.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

from corerl.errors import CheckpointError

FORMAT_VERSION = 2
"""Format of the checkpoints this corerl writes and reads (1: the unversioned pickle of corerl 0.1)."""

_ARRAY = "__ndarray__"


def encode(value: Any) -> Any:
    """``value`` with numpy arrays and scalars replaced by what ``weights_only`` loading accepts."""
    if isinstance(value, np.ndarray):
        return {_ARRAY: torch.from_numpy(np.ascontiguousarray(value).copy())}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: encode(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(encode(v) for v in value)
    return value


def decode(value: Any) -> Any:
    """Inverse of :func:`encode` (tensors stay tensors; tagged arrays become numpy arrays again)."""
    if isinstance(value, dict):
        if set(value) == {_ARRAY}:
            return value[_ARRAY].numpy()
        return {k: decode(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(decode(v) for v in value)
    return value


def save(path: Path, state: dict) -> None:
    """Write ``state`` (with its ``format_version``) atomically to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"format_version": FORMAT_VERSION, **encode(state)}, tmp)
    os.replace(tmp, path)


def load(path: Path, device: torch.device | str = "cpu", mmap: bool = False) -> dict:
    """Read a checkpoint of this format; :class:`CheckpointError` in one line for any other.

    ``mmap`` maps the file instead of reading it: tensors that are never touched (a replay buffer, when only the
    actor or the reward modules are wanted) are never read from disk.
    """
    if not path.exists():
        raise CheckpointError(f"no checkpoint to resume at {path}")
    try:
        state = torch.load(path, map_location=device, weights_only=True, mmap=mmap)
    except (pickle.UnpicklingError, RuntimeError, EOFError) as err:
        raise CheckpointError(
            f"{path} is not a corerl checkpoint of format {FORMAT_VERSION} (an unversioned format-1 file of an older "
            f"corerl, or a damaged file: {str(err).splitlines()[0][:120]})"
        ) from None
    version = state.get("format_version") if isinstance(state, dict) else None
    if version != FORMAT_VERSION:
        raise CheckpointError(f"{path} has checkpoint format {version}; this corerl reads format {FORMAT_VERSION} only")
    return decode(state)
