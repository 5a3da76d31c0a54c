"""Data types of preference learning: segments sigma, pairs (sigma^0, sigma^1) and preferences (y, W^0, W^1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: ``y`` of a preference for sigma^0, for sigma^1, and of "no preference" (the paper's (0.5, 0.5) label).
PREFER_FIRST, PREFER_SECOND, NO_PREFERENCE = 0.0, 1.0, 0.5


@dataclass(frozen=True, eq=False)
class Segment:
    """A trajectory segment sigma: ``L`` consecutive steps of one episode, copied out of the replay buffer.

    Attributes:
        start: Replay-buffer index of the first step (for audit; the data below is a copy).
        episode: Episode the steps belong to.
        obs: State observations ``[L, D]`` (float32), the observation *after* each step's action.
        action: Actions ``[L, A]``.
        progress: Ground-truth task progress of each step ``[L]``, or None: filled in only by
            :mod:`corerl.truth`, for offline teachers and analyses (never in what a method samples).
        env_reward: The benchmark's dense reward of each step ``[L]`` (the scripted teacher's signal), or None:
            ground truth like ``progress``, filled in only by :mod:`corerl.truth`.
        frames: Per-step frames at reward-model resolution ``[L, h, w, 3]`` uint8, or None.
        sim_states: Per-step simulator states ``[L, S]`` for exact full-size re-rendering, or None.
        episode_state: The episode's model state (object/goal placement), or None.
    """

    start: int
    episode: int
    obs: np.ndarray
    action: np.ndarray
    progress: np.ndarray | None
    env_reward: np.ndarray | None
    frames: np.ndarray | None = None
    sim_states: np.ndarray | None = None
    episode_state: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.obs)


@dataclass(frozen=True, eq=False)
class SegmentPair:
    """Two segments to compare, with the id under which the query and its label are stored."""

    first: Segment
    second: Segment
    query_id: str


@dataclass(frozen=True, eq=False)
class Preference:
    """A label (sigma^0, sigma^1, y, W^0, W^1).

    Attributes:
        y: 0 = sigma^0 preferred, 1 = sigma^1 preferred, 0.5 = no preference ("incomparable").
        w0: Importance weights over sigma^0's steps (sum 1), or None when the teacher gives none.
        w1: Importance weights over sigma^1's steps (sum 1), or None.
        source: The teacher that gave it (``simulated-vlm-video``, ``scripted``, ``vlm:<model>``).
        scores: The teacher's raw per-frame completion scores of both clips (before interpolation), or None.
    """

    y: float
    w0: np.ndarray | None
    w1: np.ndarray | None
    source: str
    scores: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    def __post_init__(self) -> None:
        if self.y not in (PREFER_FIRST, PREFER_SECOND, NO_PREFERENCE):
            raise ValueError(f"preference y must be 0, 1 or 0.5, got {self.y}")
        for w in (self.w0, self.w1):
            if w is not None and (np.any(w < 0) or not np.isclose(w.sum(), 1.0, atol=1e-5)):
                raise ValueError("importance weights must be non-negative and sum to 1")

    @property
    def comparable(self) -> bool:
        """False for the "no preference" label (kept for F_p and statistics, excluded from residual training)."""
        return self.y != NO_PREFERENCE


def importance_weights(
    scores: np.ndarray | list[float] | tuple[float, ...], length: int, temperature: float = 1.0
) -> np.ndarray:
    """Per-frame completion scores -> importance weights over ``length`` steps (paper: interpolate, softmax).

    The ``n`` scores sit at the steps that were shown (:func:`frame_positions`: evenly spaced over ``0 ..
    length-1``, rounded to whole steps); they are linearly interpolated to every step and softmax-normalised:
    ``softmax(interp(scores) / temperature)`` (``temperature`` 1 = the paper; smaller is more peaked).
    """
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 1 or len(scores) == 0:
        raise ValueError("scores must be a non-empty 1-d sequence")
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    if len(scores) == 1:
        dense = np.full(length, scores[0])
    else:
        dense = np.interp(np.arange(length), frame_positions(length, len(scores)), scores)
    if temperature != 1.0:
        dense = dense / temperature
    e = np.exp(dense - dense.max())
    return e / e.sum()


def frame_positions(length: int, frames: int) -> np.ndarray:
    """Indices of the ``frames`` evenly spaced steps of a ``length``-step segment that are shown to a VLM.

    One frame is the segment's last step: the image that RL-VLM-F's labeler renders (the state a segment reached).
    """
    if frames == 1:
        return np.array([length - 1], dtype=np.int64)
    return np.round(np.linspace(0, length - 1, frames)).astype(np.int64)
