"""What reward models read of the buffer: frames, or (next observation, action) rows for state models."""

from __future__ import annotations

import numpy as np
import torch

from corerl.interface import BufferView


def model_inputs(buffer: BufferView, idx: np.ndarray, architecture: str) -> torch.Tensor:
    """Reward-model input of buffer rows ``idx``: frames, or (next observation, action) rows for ``mlp``."""
    if architecture == "mlp":
        return torch.cat([buffer.next_obs(idx), buffer.action(idx)], dim=-1)
    return buffer.frames(idx)


def labeler_summary(teacher, counts: dict, failed: int, sessions: int, images_queried: int) -> dict:
    """``summary.json`` values of a module that asks a labeler: who it was, what it answered, what it cost."""
    usage = getattr(teacher, "usage", dict)()
    return {
        "teacher": teacher.name,
        "teacher_offline": teacher.offline,
        **counts,
        "failed_queries": failed,
        "query_sessions": sessions,
        "images_sent": usage.get("images_sent", 0),
        "images_queried": images_queried,
        "vlm_requests": usage.get("requests", 0),
        "vlm_cache_hits": usage.get("cache_hits", 0),
        "vlm_tokens": usage.get("tokens", 0),
        "vlm_cost_usd": usage.get("cost_usd", 0.0),
    }
