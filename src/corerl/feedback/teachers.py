"""Teachers: who labels segment pairs. A real VLM (CoRe's video-level two-stage prompt) or an offline stand-in.

Offline stand-ins (named as such in logs and ``summary.json``):

- :class:`SimulatedVLM` answers from what a VLM is shown: the visible state (object and goal, never the hidden
  arm) of the frames the real labeler would send, with fixed perception noise, a per-task perceptual threshold and
  one systematic confusion per task. It never reads ground-truth progress; its shares of correct / incorrect /
  no-preference answers differ by task and by training stage, as a real VLM's do.
- :class:`ScriptedTeacher` is the oracle reference: B-Pref's scripted teacher on the benchmark's dense reward
  (noisy beta, mistake epsilon, skip, equal, myopic gamma), with the thresholds scaled once (B-Pref scales them
  twice).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from corerl.config import TEACHERS, HumanConfig, TeacherConfig
from corerl.errors import ConfigError, GroundTruthError, ParseError, ProviderError
from corerl.feedback.templates import load_prompt
from corerl.types import NO_PREFERENCE, PREFER_FIRST, PREFER_SECOND, Preference, SegmentPair, importance_weights

#: Paper Fig. 5, video level (CoRe's queries) and image level (RL-VLM-F's): correct, incorrect, no preference (%).
PAPER_RATES = {"video": (51.5, 15.0, 33.5), "image": (41.6, 15.6, 42.8)}


class Teacher(Protocol):
    """Labels pairs; ``None`` = failed or skipped (never a label), y = 0.5 = no preference."""

    name: str
    offline: bool

    def label(self, pairs: Sequence[SegmentPair]) -> list[Preference | None]: ...


def true_label(pair: SegmentPair, tie: float = 1e-6) -> float:
    """Ground-truth preference by mean progress (0, 1, or 0.5 for a tie) - what label statistics compare with."""
    diff = float(pair.second.progress.mean() - pair.first.progress.mean())
    return NO_PREFERENCE if abs(diff) <= tie else (PREFER_SECOND if diff > 0 else PREFER_FIRST)


class SimulatedVLM:
    """Offline stand-in for a VLM labeler that knows only what a VLM is shown.

    It reads the frames the real labeler would send (``frames_per_clip`` evenly spaced steps of each clip; one
    frame per image at image level) through the task's visible state (:mod:`corerl.tasks.visible`): the object
    and goal entries of each shown step's observation, never the hidden arm. Each frame's perceived completion is
    its visible quantity, misread by the task's systematic confusion, plus perception noise, on the task's fixed
    scale. The noise of a frame is a function of the frame's content and the teacher's seed, so the same frame
    always reads the same (as a VLM at temperature 0 answers an identical image identically).

    The answer follows the rules of the paper's prompt: prefer the clip whose last shown frame is closer to the
    completed state; "no preference" when both clips look equally incomplete (no shown frame past
    ``not_started``) or their last frames differ by less than the task's perceptual threshold. The per-frame
    completion scores are the perceived completions of the shown frames, rounded to ``score_step``.

    Args:
        config: Perception parameters (``noise_scale``, ``threshold_scale``, ``depth_weight``, ...).
        seed: Seed of its perception noise.
        task: Task name (its visible state).
        frames_per_clip: Frames shown per clip (3 as in CoRe's prompt; 1 for image-level queries).
        level: ``video`` or ``image`` (the image level's own noise and threshold multipliers, and its name).
    """

    offline = True

    def __init__(
        self, config: TeacherConfig, seed: int, task: str, frames_per_clip: int | None = None, level: str = "video"
    ):
        from corerl.tasks.visible import visible_state

        self.config = config
        self.name = f"simulated-vlm-{level}"
        self.frames = frames_per_clip or config.frames_per_clip
        self.seed = int(seed)
        self.view = visible_state(task)
        image = level == "image"
        self.noise_scale = config.noise_scale * (config.image_noise_scale if image else 1.0)
        self.threshold_scale = config.threshold_scale * (config.image_threshold_scale if image else 1.0)

    def perceive(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Perceived completion in [0, 1] of frames (rows of observations: only their entries in view are read),
        and the completion scores it would write for them (``score_noise`` more noise, unrounded)."""
        import zlib

        from corerl.tasks.visible import read_frames

        cfg, view = self.config, self.view
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        quantity = read_frames(view, obs, cfg.depth_weight, cfg.confusions)
        shown = view.shown(obs)  # the noise hashes only what is in view (no hidden arm or picker, no env reward)
        noise = np.empty((len(obs), 2))
        for i in range(len(obs)):
            content = np.round(np.append(shown[i], 0.0), 6).astype(np.float32)  # (the 0: MetaWorld's seeds stay)
            noise[i] = np.random.default_rng([self.seed, zlib.crc32(content.tobytes())]).standard_normal(2)
        seen = view.completion(quantity + self.noise_scale * view.noise * noise[:, 0])
        return seen, np.clip(seen + cfg.score_noise * noise[:, 1], 0.0, 1.0)

    def state_dict(self) -> dict:
        """Nothing changes while it labels (its noise is a function of what it sees)."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        """Nothing to restore."""

    def usage(self) -> dict:
        """Nothing is sent anywhere."""
        return {"images_sent": 0, "tokens": 0, "cost_usd": 0.0}

    def _answer(self, first: np.ndarray, second: np.ndarray) -> float:
        cfg = self.config
        if max(first.max(), second.max()) <= cfg.not_started:
            return NO_PREFERENCE
        gap = second[-1] - first[-1]
        if abs(gap) < self.threshold_scale * self.view.threshold or gap == 0:
            return NO_PREFERENCE
        return PREFER_SECOND if gap > 0 else PREFER_FIRST

    def label(self, pairs: Sequence[SegmentPair]) -> list[Preference | None]:
        """Answer every pair (the simulated VLM never fails)."""
        from corerl.types import frame_positions

        step = self.config.score_step
        out: list[Preference | None] = []
        for pair in pairs:
            seen, written = [], []
            for segment in (pair.first, pair.second):
                at = frame_positions(len(segment), self.frames)
                completion, scores = self.perceive(segment.obs[at])
                seen.append(completion)
                written.append(scores)
            s0, s1 = (np.round(np.round(c / step) * step, 6) for c in written)
            out.append(
                Preference(
                    self._answer(*seen),
                    importance_weights(s0, len(pair.first)),
                    importance_weights(s1, len(pair.second)),
                    self.name,
                    scores=(tuple(float(x) for x in s0), tuple(float(x) for x in s1)),
                )
            )
        return out


class SeededStandIn:
    """What every offline stand-in shares: a seeded generator saved in checkpoints, and nothing sent anywhere."""

    offline = True
    rng: np.random.Generator

    def state_dict(self) -> dict:
        """Generator state."""
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
        self.rng.bit_generator.state = state["rng"]

    def usage(self) -> dict:
        """Nothing is sent anywhere."""
        return {"images_sent": 0, "tokens": 0, "cost_usd": 0.0}


class ScriptedTeacher(SeededStandIn):
    """B-Pref's scripted teacher on the benchmark's dense reward of each step.

    It simulates a labeler from ground truth: the segments' ``env_reward``, which only :mod:`corerl.truth` fills in
    (the trainer wraps it with :func:`~corerl.truth.with_truth`, as every offline stand-in).

    Applied in B-Pref's order: skip, equal, myopic discount, rational or Bradley-Terry(beta) label, mistake.
    The margin that scales the skip/equal thresholds is the mean segment return of the batch, used once.
    """

    def __init__(self, config: TeacherConfig, seed: int) -> None:
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.name = "scripted"

    def label(self, pairs: Sequence[SegmentPair]) -> list[Preference | None]:
        """Label every pair, or None where B-Pref's skip rule drops it."""
        cfg = self.config
        if not pairs:
            return []
        if any(s.env_reward is None for p in pairs for s in (p.first, p.second)):
            raise GroundTruthError(
                "the scripted teacher labels from the env reward of each segment, ground truth that only the truth "
                "channel hands it (corerl.truth.with_truth)"
            )
        length = len(pairs[0].first)
        discount = cfg.gamma ** np.arange(length - 1, -1, -1, dtype=np.float64)
        r0 = np.array([p.first.env_reward @ discount for p in pairs])
        r1 = np.array([p.second.env_reward @ discount for p in pairs])
        margin = float(np.mean(np.concatenate([r0, r1])))
        out: list[Preference | None] = []
        for a, b in zip(r0, r1, strict=True):
            if cfg.eps_skip > 0 and max(a, b) < cfg.eps_skip * margin:
                out.append(None)
                continue
            if cfg.eps_equal > 0 and abs(a - b) < cfg.eps_equal * margin:
                out.append(Preference(NO_PREFERENCE, None, None, self.name))
                continue
            if cfg.beta > 0:
                y = float(self.rng.uniform() < 1 / (1 + math.exp(-cfg.beta * (b - a))))
            elif a == b:
                y = NO_PREFERENCE
            else:
                y = float(b > a)
            if y != NO_PREFERENCE and self.rng.uniform() < cfg.eps_mistake:
                y = 1.0 - y
            out.append(Preference(y, None, None, self.name))
        return out


class VLMLabeler:
    """What every real-VLM labeler shares: the client, a task to re-render frames, failure counts, usage.

    Args:
        client: The VLM client.
        task: A task instance used only to re-render saved states.
        log_path: JSONL file receiving one record per query (the answer or the failure).
    """

    offline = False

    def __init__(self, client, task, log_path: Path | None = None) -> None:
        self.client, self.task, self.spec, self.log_path = client, task, task.spec, log_path
        self.failures = {"request": 0, "parse": 0}
        self._checked = not client.config.check_images

    def _check_images(self) -> None:
        if not self._checked:
            self.client.check_images()
            self._checked = True

    def state_dict(self) -> dict:
        """Failure counts (answers themselves live in the query cache)."""
        return {"failures": dict(self.failures)}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
        self.failures = dict(state["failures"])

    def usage(self) -> dict:
        """Images, tokens and dollars of the client so far."""
        return client_usage(self.client)


class VideoVLMTeacher(VLMLabeler):
    """CoRe's video-level labeler (paper eq. 4) on a real VLM through :class:`~corerl.feedback.client.ChatClient`.

    Stage 1 sends the task description, start image, goal image and clips A and B (``frames_per_clip`` frames
    each, re-rendered at full size from the saved simulator states) and asks for a per-frame analysis; stage 2
    sends the analysis back and asks for the decision and per-frame completion scores. A failed request or an
    unreadable answer is counted and logged, and the pair is skipped.

    Args:
        client: The VLM client.
        task: A task instance used only to re-render saved states.
        start_image: I_s at full size.
        goal_image: I_g at full size.
        frames_per_clip: Frames per clip (paper: 3).
        log_path: JSONL file receiving one record per query (decision, scores or the failure).
    """

    def __init__(self, client, task, start_image, goal_image, frames_per_clip: int = 3, log_path: Path | None = None):
        super().__init__(client, task, log_path)
        self.start_image, self.goal_image = start_image, goal_image
        self.frames = frames_per_clip
        self.name = f"vlm:{client.model}"

    def _clip(self, segment) -> list[np.ndarray]:
        from corerl.types import frame_positions

        size = self.spec.vlm_image_size
        return [
            self.task.render_state(segment.sim_states[i], segment.episode_state, size)
            for i in frame_positions(len(segment), self.frames)
        ]

    def analysis_message(self, pair: SegmentPair) -> dict:
        """Stage-1 message: description, I_s, I_g, rules, clips A and B with a label before every frame."""
        from corerl.feedback.client import user_message

        parts: list = [
            load_prompt("video_analysis.txt").format(task_description=self.spec.description),
            self.start_image,
            "Completed state of the task:",
            self.goal_image,
            load_prompt("video_analysis_rules.txt").format(frames=self.frames),
        ]
        for clip, segment in (("A", pair.first), ("B", pair.second)):
            for k, frame in enumerate(self._clip(segment), start=1):
                parts += [f"Video clip {clip}, frame {k}:", frame]
        parts.append(load_prompt("video_analysis_questions.txt"))
        return user_message(parts)

    def label_message(self, analysis: str) -> dict:
        """Stage-2 message: the analysis and the answer format."""
        text = load_prompt("video_label.txt").format(
            task_description=self.spec.description,
            analysis=analysis,
            score_list=", ".join(f"score{k}" for k in range(1, self.frames + 1)),
        )
        return {"role": "user", "content": text}

    def _parse(self, text: str, pair: SegmentPair) -> tuple[Preference, dict]:
        from corerl.feedback.parse import parse_video_preference

        parsed = parse_video_preference(text)
        for scores in (parsed.scores_a, parsed.scores_b):
            if len(scores) != self.frames:
                raise ParseError(f"expected {self.frames} scores per clip, got {len(scores)}")
        y = {"A": PREFER_FIRST, "B": PREFER_SECOND, None: NO_PREFERENCE}[parsed.decision]
        preference = Preference(
            y,
            importance_weights(parsed.scores_a, len(pair.first)),
            importance_weights(parsed.scores_b, len(pair.second)),
            self.name,
            scores=(parsed.scores_a, parsed.scores_b),
        )
        return preference, {"decision": parsed.decision, "scores_a": parsed.scores_a, "scores_b": parsed.scores_b}

    def label(self, pairs: Sequence[SegmentPair]) -> list[Preference | None]:
        """Query both stages for every pair concurrently; failures become None (counted, logged)."""
        self._check_images()
        return two_stage_queries(
            self.client,
            pairs,
            [p.query_id for p in pairs],
            self.analysis_message,
            self.label_message,
            self._parse,
            self.failures,
            self.log_path,
        )


def client_usage(client) -> dict:
    """A VLM teacher's usage for ``summary.json``: images, tokens, dollars, requests, cache hits."""
    u = client.usage
    return {
        "images_sent": u.images_sent,
        "tokens": u.prompt_tokens + u.completion_tokens,
        "cost_usd": round(u.cost_usd, 6),
        "requests": u.requests,
        "cache_hits": u.cache_hits,
    }


def two_stage_queries(client, items, query_ids, first, second, parse, failures: dict, log_path: Path | None) -> list:
    """Ask ``first(item)`` for every item, then ``second(analysis_text)``; ``parse(answer, item)`` reads the result.

    All requests of a stage run concurrently. A failed request or an unreadable answer (:class:`ParseError`)
    gives None for that item - never a label - and is counted in ``failures`` and logged with the answer.
    """
    from corerl.feedback.client import Request

    stage1 = client.complete_many([Request([first(item)]) for item in items])
    ok = [i for i, r in enumerate(stage1) if not isinstance(r, Exception)]
    stage2 = client.complete_many([Request([second(stage1[i].texts[0])]) for i in ok])
    answers: dict[int, object] = dict(zip(ok, stage2, strict=True))
    out: list = []
    for i, item in enumerate(items):
        result = answers.get(i, stage1[i])
        record: dict = {"query_id": query_ids[i], "model": client.model}
        if isinstance(result, ProviderError):
            failures["request"] += 1
            out.append(None)
            record["failure"] = f"request: {result}"
        else:
            try:
                value, fields = parse(result.texts[0], item)
                out.append(value)
                record.update(fields)
            except ParseError as err:
                failures["parse"] += 1
                out.append(None)
                record["failure"] = f"parse: {err}"
            record["answer"] = result.texts[0]
        if log_path is not None:
            log_path.parent.mkdir(parents=True, exist_ok=True)
            with log_path.open("a") as f:
                f.write(json.dumps(record) + "\n")
    return out


def make_teacher(
    config: TeacherConfig,
    seed: int,
    task=None,
    run_dir: Path | None = None,
    frames_per_clip: int | None = None,
    task_name: str | None = None,
    human: HumanConfig | None = None,
) -> Teacher:
    """The teacher named by ``config.teacher`` (``vlm`` and ``human`` need a task instance to re-render frames;
    the simulated VLM needs the task's name, ``task_name`` or the instance's; ``human`` is the page's settings)."""
    if config.teacher == "human":
        return human_teacher(human, task, run_dir, "video", frames_per_clip or config.frames_per_clip)
    if config.teacher == "simulated":
        name = task_name or (task.spec.name if task is not None else None)
        if name is None:
            raise ConfigError("the simulated VLM needs the task it labels (task_name)")
        return SimulatedVLM(config, seed, name, frames_per_clip)
    if config.teacher == "scripted":
        return ScriptedTeacher(config, seed)
    if config.teacher == "vlm":
        from corerl.feedback.client import ChatClient
        from corerl.tasks import goal_images

        if task is None:
            raise ConfigError("the vlm teacher needs a task instance to re-render query frames")
        run_dir = Path(run_dir or ".")
        client = ChatClient(config.provider, run_dir / "query_cache.sqlite", run_dir / "queries" / "requests.jsonl")
        start, goal = goal_images(task.spec.name, task.spec.vlm_image_size, start=getattr(task, "start", "near"))
        return VideoVLMTeacher(
            client, task, start, goal, frames_per_clip or config.frames_per_clip, run_dir / "queries" / "labels.jsonl"
        )
    raise ConfigError(f"unknown teacher {config.teacher!r}; valid teachers: {', '.join(TEACHERS)}")


def human_teacher(config: HumanConfig | None, task, run_dir: Path | None, level: str, frames: int = 3, classes=None):
    """A person on the labeling page (:class:`~corerl.feedback.human.HumanTeacher`) at ``level``."""
    from corerl.feedback.human import HumanTeacher

    if task is None:
        raise ConfigError("the human teacher needs a task instance to re-render query frames")
    start = getattr(task, "start", "near")
    return HumanTeacher(config or HumanConfig(), task, Path(run_dir or "."), level, frames, classes, start)
