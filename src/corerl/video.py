"""mp4 writing for policy videos."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_mp4(path: Path, frames: list[np.ndarray], fps: int = 30) -> Path:
    """Encode uint8 ``[H, W, 3]`` frames (H, W multiples of 16) as H.264 mp4 at ``path``."""
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimwrite(path, frames, fps=fps, codec="libx264", quality=7, macro_block_size=16)
    return path
