"""A person as the teacher: each query session is shown on the local labeling page and waits for its answers.

A person sees what the VLM would be sent: the task description, the start and goal images, and the clips
re-rendered from the saved simulator states at the VLM's resolution (robot hidden), with the frames the VLM would
be shown marked for optional per-frame completion scores, which become importance weights as a VLM's do. Each
answer is committed as it is given (:class:`~corerl.feedback.human.answers.HumanAnswers`), so a closed browser, a
reload or a killed and resumed run loses none and asks no pair twice.
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from corerl.config import HumanConfig
from corerl.errors import ConfigError, RunPaused
from corerl.feedback.human.answers import HumanAnswers
from corerl.feedback.human.server import Item, LabelingPage
from corerl.feedback.parse import RATING_NAMES
from corerl.types import (
    NO_PREFERENCE,
    PREFER_FIRST,
    PREFER_SECOND,
    Preference,
    Segment,
    SegmentPair,
    frame_positions,
    importance_weights,
)

_Y = {"left": PREFER_FIRST, "right": PREFER_SECOND, "equal": NO_PREFERENCE}


class HumanTeacher:
    """Labels pairs (``label``) or rates segments (``rate``) through a person on the labeling page.

    Args:
        config: Where the page is served and how long a session waits.
        task: A task instance used to re-render saved states (its spec gives the description and VLM size).
        folder: The run folder: answers go to its ``preferences.sqlite``, clips to ``human/media/``.
        level: ``video`` (two clips, per-frame sliders), ``image`` (two single frames) or ``rating`` (one frame).
        frames_per_clip: Frames a VLM would be shown per clip (video level).
        classes: Rating classes (rating level).
        start: The task's start state (for its start and goal images).
        out: Where the page's address and each session's count are printed.
    """

    offline = False

    def __init__(
        self,
        config: HumanConfig,
        task,
        folder: Path,
        level: str = "video",
        frames_per_clip: int = 3,
        classes: int | None = None,
        start: str = "near",
        out: TextIO | None = None,
    ) -> None:
        if level not in ("video", "image", "rating"):
            raise ConfigError(f"human teacher: unknown level {level!r}")
        self.config, self.task, self.spec = config, task, task.spec
        self.level, self.frames, self.classes, self.start = level, frames_per_clip, classes, start
        self.folder = Path(folder)
        self.media = self.folder / "human" / "media"
        self.answers = HumanAnswers(self.folder / "preferences.sqlite")
        self.out = out or sys.stdout
        self.name = "human"
        self.page: LabelingPage | None = None
        self.sessions = 0

    # -- the teacher interface ---------------------------------------------------------------------------------
    def label(self, pairs: Sequence[SegmentPair]) -> list[Preference | None]:
        """A person's label for every pair; None where they skipped it (or the session timed out with skip)."""
        kind = "pair" if self.level == "video" else "image"
        self._ask([p.query_id for p in pairs], lambda i: self._pair_item(pairs[i], kind))
        return [self._preference(p, self.answers.get(p.query_id)) for p in pairs]

    def rate(self, segments: Sequence[Segment], query_ids: Sequence[str]) -> list[int | None]:
        """A person's rating class of every segment's last frame; None where they skipped it."""
        self._ask(list(query_ids), lambda i: self._rating_item(segments[i], query_ids[i]))
        out: list[int | None] = []
        for qid in query_ids:
            answer = self.answers.get(qid)
            out.append(None if answer is None or answer["choice"] == "skip" else int(answer["rating"]))
        return out

    def state_dict(self) -> dict:
        """Nothing: the answers are in the run's ``preferences.sqlite``."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        """Nothing to restore."""

    def usage(self) -> dict:
        """Nothing is sent anywhere; ``answers`` counts what the person answered in this run folder."""
        return {"images_sent": 0, "tokens": 0, "cost_usd": 0.0, "answers": len(self.answers)}

    def close(self) -> None:
        """Stop serving the page, once an open page has been told that the run is done (up to 3 s)."""
        if self.page is not None:
            self.page.close_session("done")
            self.page.wait_shown(timeout=3.0)  # the page asks every second
            self.page.shutdown()
            self.page = None

    # -- sessions ----------------------------------------------------------------------------------------------
    def _ask(self, query_ids: list[str], item) -> None:
        pending = [i for i, qid in enumerate(query_ids) if qid not in self.answers]
        if not pending:
            return
        page = self._page()
        self.sessions += 1
        page.open_session(self.sessions, [item(i) for i in pending])
        print(f"human teacher: session {self.sessions}: {len(pending)} to answer at {page.url}", file=self.out)
        self.out.flush()
        if page.wait(self.config.timeout or None):
            page.close_session("waiting")
            return
        left = sum(qid not in self.answers for qid in query_ids)
        if self.config.on_timeout == "skip":
            page.close_session("waiting")
            print(f"human teacher: session {self.sessions} timed out: {left} left unanswered, skipped", file=self.out)
            return
        page.close_session("paused")
        raise RunPaused(
            f"the labeling session timed out after {self.config.timeout:g} s with {left} of {len(query_ids)} "
            f"unanswered; the answers given are kept in {self.answers.path}, and resuming the run asks only the rest"
        )

    def _page(self) -> LabelingPage:
        if self.page is None:
            from corerl.tasks import goal_images

            self.media.mkdir(parents=True, exist_ok=True)
            start, goal = goal_images(self.spec.name, self.spec.vlm_image_size, start=self.start)
            _write_png(self.media / "start.png", start)
            _write_png(self.media / "goal.png", goal)
            info = {
                "task": self.spec.name,
                "title": self.spec.title,
                "description": self.spec.description,
                "level": self.level,
                "frames_per_clip": self.frames if self.level == "video" else 0,
                "ratings": list(RATING_NAMES[self.classes]) if self.level == "rating" and self.classes else [],
                "start": "start.png",
                "goal": "goal.png",
            }
            self.page = LabelingPage(self.config.host, self.config.port, self.answers, self.media, info)
            print(f"human teacher: the labeling page is at {self.page.url}", file=self.out)
        return self.page

    def _frames(self, segment: Segment, steps) -> list[np.ndarray]:
        if segment.sim_states is None:
            raise ConfigError("the human teacher needs the segments' simulator states (a method that stores frames)")
        size = self.spec.vlm_image_size
        return [self.task.render_state(segment.sim_states[i], segment.episode_state, size) for i in steps]

    def _pair_item(self, pair: SegmentPair, kind: str) -> Item:
        stem = _stem(pair.query_id)
        media, frames = {}, {}
        for side, segment in (("a", pair.first), ("b", pair.second)):
            if kind == "image":
                media[side] = _write_png(
                    self.media / f"{stem}_{side}.png", self._frames(segment, frame_positions(len(segment), 1))[0]
                ).name
                continue
            clip = self._frames(segment, range(len(segment)))
            media[side] = _write_clip(self.media / f"{stem}_{side}.mp4", clip).name
            shown = frame_positions(len(segment), self.frames)
            frames[side] = [_write_png(self.media / f"{stem}_{side}{k}.png", clip[i]).name for k, i in enumerate(shown)]
        return Item(pair.query_id, kind, media, frames)

    def _rating_item(self, segment: Segment, query_id: str) -> Item:
        path = _write_png(
            self.media / f"{_stem(query_id)}_a.png", self._frames(segment, frame_positions(len(segment), 1))[0]
        )
        return Item(query_id, "rating", {"a": path.name})

    def _preference(self, pair: SegmentPair, answer: dict | None) -> Preference | None:
        if answer is None or answer["choice"] == "skip":
            return None
        scores = answer.get("scores")
        if scores is None:
            return Preference(_Y[answer["choice"]], None, None, self.name)
        s0, s1 = (tuple(float(v) for v in s) for s in scores)
        w0, w1 = importance_weights(s0, len(pair.first)), importance_weights(s1, len(pair.second))
        return Preference(_Y[answer["choice"]], w0, w1, self.name, scores=(s0, s1))


def _stem(query_id: str) -> str:
    return hashlib.sha1(query_id.encode()).hexdigest()[:16]


def _write_png(path: Path, image: np.ndarray) -> Path:
    import imageio.v2 as imageio

    imageio.imwrite(path, np.ascontiguousarray(image))
    return path


def _write_clip(path: Path, frames: list[np.ndarray]) -> Path:
    from corerl.video import write_mp4

    return write_mp4(path, frames, fps=8, macro_block_size=2)
