"""mp4 writing for policy videos."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_mp4(path: Path, frames: list[np.ndarray], fps: int = 30, macro_block_size: int = 16) -> Path:
    """Encode uint8 ``[H, W, 3]`` frames as H.264 mp4 (yuv420p, plays in every browser) at ``path``.

    H and W should be multiples of ``macro_block_size`` (frames are resized up to the next multiple otherwise);
    2 keeps any even size, such as the VLM's 300 px.
    """
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimwrite(path, frames, fps=fps, codec="libx264", quality=7, macro_block_size=macro_block_size)
    return path
