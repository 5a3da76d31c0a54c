"""The one explicit channel of ground truth: task progress and the environment's own reward.

Ground truth exists so that offline teachers can simulate a labeler and analyses can measure. It never reaches a
method's decision: reward modules see the buffer through :class:`~corerl.interface.BufferView`, which has no
progress and refuses the environment reward columns to every method but the ones whose reward they are
(``env-dense``, ``env-sparse``), and the segments they sample carry ``progress=None`` and ``env_reward=None``. The
trainer owns one :class:`GroundTruth` and hands it only to the offline stand-ins it builds (:func:`with_truth`), to
logs and to its preference store, which records each stored segment's progress and env reward for analyses (the
summary's ``labels_against_truth``, ``corerl agreement``) and hands neither back to a module. An offline stand-in
still uses only what its real counterpart would receive: the scripted teacher (B-Pref's simulated labeler) reads
``env_reward``, the simulated VLM and rater read the shown frames and neither.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from corerl.rl.buffer import ReplayBuffer
from corerl.types import Segment, SegmentPair


@dataclass(frozen=True)
class CandidateTruth:
    """Ground truth of a short candidate training (for the offline Text2Reward critic).

    Attributes:
        final_eval_progress: Mean progress at the end of its last evaluation's episodes.
        best_progress: Highest progress of any of its training steps.
    """

    final_eval_progress: float
    best_progress: float


class GroundTruth:
    """Progress and environment reward of the buffer's transitions, and the run's candidate trainings' progress.

    Args:
        buffer: The buffer whose ``progress`` and ``env_dense`` columns this channel reads.
    """

    def __init__(self, buffer: ReplayBuffer) -> None:
        self._buffer = buffer
        self._candidates: dict[str, CandidateTruth] = {}

    def segment(self, segment: Segment) -> Segment:
        """``segment`` with the progress and the env (dense) reward of its steps filled in (it must still be in the
        buffer)."""
        if segment.progress is not None and segment.env_reward is not None:
            return segment
        idx = np.arange(segment.start, segment.start + len(segment))
        if np.any(self._buffer.episode[idx] != segment.episode):
            raise ValueError(f"segment at {segment.start} of episode {segment.episode} is no longer in the buffer")
        dense = self._buffer.rewards[:, self._buffer.reward_index("env_dense")]
        return dataclasses.replace(
            segment,
            progress=self._buffer.progress[idx].astype(np.float64),
            env_reward=dense[torch.as_tensor(idx, device=dense.device)].cpu().numpy().astype(np.float64),
        )

    def pair(self, pair: SegmentPair) -> SegmentPair:
        """``pair`` with both segments' ground truth filled in."""
        return SegmentPair(self.segment(pair.first), self.segment(pair.second), pair.query_id)

    def record_candidate(self, key: str, truth: CandidateTruth) -> None:
        """Remember a candidate training's ground truth under ``key`` (its folder)."""
        self._candidates[key] = truth

    def candidate(self, key: str) -> CandidateTruth:
        """The ground truth recorded for candidate ``key``."""
        return self._candidates[key]


class _WithTruth:
    """An offline labeler that is handed the ground truth of the segments it is asked about."""

    def __init__(self, teacher, truth: GroundTruth) -> None:
        self._teacher, self._truth = teacher, truth

    def label(self, pairs: Sequence[SegmentPair]):
        return self._teacher.label([self._truth.pair(p) for p in pairs])

    def rate(self, segments: Sequence[Segment], query_ids: Sequence[str] | None = None):
        return self._teacher.rate([self._truth.segment(s) for s in segments], query_ids)

    def __getattr__(self, name: str):
        return getattr(self._teacher, name)


def with_truth(teacher, truth: GroundTruth):
    """``teacher`` itself if it is a real labeler; an offline stand-in gets the ground truth of what it is asked."""
    return _WithTruth(teacher, truth) if getattr(teacher, "offline", False) else teacher
