"""Teachers: who labels segment pairs. A real VLM (CoRe's video-level two-stage prompt) or an offline stand-in.

Offline stand-ins (named as such in logs and ``summary.json``):

- :class:`SimulatedVLM` answers from the task's ground-truth ``progress`` of each step, never from a learned
  reward. How likely it is to answer "no preference" or to answer wrongly falls with how different the two clips
  are, measured as the rank of ``|mean progress difference|`` among all pairs it has been asked about. The curves
  are solved in closed form so that on uniformly sampled pairs the shares of correct / incorrect / no-preference
  answers equal the configured ones (paper Fig. 5: 51.5 / 15.0 / 33.5 at video level) whatever the task. Its
  per-frame completion scores come from a Gaussian copula of the true progress with Spearman rho = 0.48.
- :class:`ScriptedTeacher` is B-Pref's scripted teacher on the benchmark's dense reward (oracle, noisy beta,
  mistake epsilon, skip, equal, myopic gamma), with the thresholds scaled once (B-Pref scales them twice).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
from scipy.optimize import brentq
from scipy.special import ndtr, ndtri

from corerl.config import TEACHERS, TeacherConfig
from corerl.errors import ConfigError, ParseError, ProviderError
from corerl.feedback.templates import load_prompt
from corerl.types import NO_PREFERENCE, PREFER_FIRST, PREFER_SECOND, Preference, SegmentPair, importance_weights

#: Paper Fig. 5, image level (RL-VLM-F-style single-frame queries): correct, incorrect (no preference = rest).
IMAGE_LEVEL_RATES = (0.416, 0.156)


class Teacher(Protocol):
    """Labels pairs; ``None`` = failed or skipped (never a label), y = 0.5 = no preference."""

    name: str
    offline: bool

    def label(self, pairs: Sequence[SegmentPair]) -> list[Preference | None]: ...


def true_label(pair: SegmentPair, tie: float = 1e-6) -> float:
    """Ground-truth preference by mean progress (0, 1, or 0.5 for a tie) - what label statistics compare with."""
    diff = float(pair.second.progress.mean() - pair.first.progress.mean())
    return NO_PREFERENCE if abs(diff) <= tie else (PREFER_SECOND if diff > 0 else PREFER_FIRST)


class _RankPool:
    """Running sample of values; ``rank(x)`` in [0, 1) is x's mid-rank among them (ties share a spread of ranks)."""

    def __init__(self, capacity: int) -> None:
        self.values = np.empty(0)
        self.capacity = capacity

    def add(self, values: np.ndarray) -> None:
        self.values = np.concatenate([self.values, np.asarray(values, dtype=np.float64)])[-self.capacity :]

    def ranks(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        pool = np.sort(self.values)
        below = np.searchsorted(pool, x, side="left")
        upto = np.searchsorted(pool, x, side="right")
        return (below + rng.uniform(size=len(x)) * (upto - below)) / max(len(pool), 1)


class SimulatedVLM:
    """Offline stand-in for a VLM labeler, calibrated to the paper's measured label statistics.

    Pairs whose true progress is tied (identical-looking clips) get "no preference" first; the remaining
    no-preference and error shares go to the other pairs by closeness rank. The copula correlation is
    re-solved as its pool of progress values grows, so that tied progress values (e.g. many solved frames)
    do not pull the scores' Spearman rho below the target.

    Args:
        config: Rates (``correct``, ``incorrect``, ``score_spearman``, ...).
        seed: Seed of its random answers.
        frames_per_clip: Scores per clip (3 as in CoRe's prompt; 1 for image-level queries).
        level: ``video`` or ``image`` (only names the source).
    """

    offline = True
    tie = 1e-6

    def __init__(self, config: TeacherConfig, seed: int, frames_per_clip: int | None = None, level: str = "video"):
        self.config = config
        self.name = f"simulated-vlm-{level}"
        self.frames = frames_per_clip or config.frames_per_clip
        self.rng = np.random.default_rng(seed)
        self.no_pref = 1.0 - config.correct - config.incorrect
        if not (
            0 < self.no_pref < config.max_no_preference <= 1 and config.incorrect > 0 and 0 < config.max_error <= 1
        ):
            raise ConfigError(
                "simulated teacher: need 0 < 1 - correct - incorrect < max_no_preference <= 1 and incorrect > 0"
            )
        self._gaps = _RankPool(5000)
        self._progress = _RankPool(20000)
        self._corr_at = (0, 2 * math.sin(math.pi * config.score_spearman / 6))  # (pool size, copula r)

    # -- calibration -------------------------------------------------------------------------------------------
    def _curves(self, tie_share: float) -> tuple[float, float, float, float, float]:
        """(P(no pref | tie), no-pref max, power a, error max, power b) for the non-tied pairs."""
        cfg, t = self.config, tie_share
        tie_np = 1.0 if t <= self.no_pref else self.no_pref / t
        rest = max(1e-9, 1 - t)
        np_share = max(0.0, (self.no_pref - t * tie_np) / rest)
        inc_share = max(0.0, (cfg.incorrect - t * (1 - tie_np) / 2) / rest)
        m = max(cfg.max_no_preference, min(1.0, 1.5 * np_share))
        a = m / np_share - 1 if np_share > 0 else 0.0
        m = m if np_share > 0 else 0.0

        def excess(b: float) -> float:  # E[(1 - P_np(u)) e (1-u)^b] - target
            return cfg.max_error * (1 / (b + 1) - m / (a + b + 1)) - inc_share

        if inc_share <= 0:
            return tie_np, m, a, 0.0, 0.0
        if excess(0.0) <= 0:  # even coin flips everywhere are not enough: err everywhere at the highest rate
            return tie_np, m, a, min(1.0, inc_share / max(1e-9, 1 - np_share)), 0.0
        return tie_np, m, a, cfg.max_error, brentq(excess, 0.0, 1e4)

    def _copula_r(self) -> float:
        size, r = self._corr_at
        pool = self._progress.values
        if len(pool) < 50 or len(pool) < 1.1 * size:
            return r
        from scipy.stats import spearmanr

        rng = np.random.default_rng(0)
        u = np.clip(self._progress.ranks(pool, rng), 1e-4, 1 - 1e-4)
        z, noise = ndtri(u), rng.standard_normal(len(u))
        target = self.config.score_spearman

        def rho(r: float) -> float:
            s = np.round(np.quantile(pool, ndtr(r * z + math.sqrt(1 - r * r) * noise)), 2)
            return float(spearmanr(s, pool).statistic) - target

        lo, hi = 0.0, 0.999
        if rho(hi) < 0:
            r = hi
        else:
            for _ in range(20):
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if rho(mid) < 0 else (lo, mid)
            r = (lo + hi) / 2
        self._corr_at = (len(pool), r)
        return r

    def _scores(self, progress: np.ndarray, r: float) -> np.ndarray:
        u = np.clip(self._progress.ranks(progress, self.rng), 1e-4, 1 - 1e-4)
        c = self.config.score_clip_noise
        noise = math.sqrt(c) * self.rng.standard_normal() + math.sqrt(1 - c) * self.rng.standard_normal(len(u))
        z = r * ndtri(u) + math.sqrt(1 - r * r) * noise
        return np.round(np.quantile(self._progress.values, ndtr(z)), 2)

    def state_dict(self) -> dict:
        """Generator and calibration pools (for exact resume)."""
        return {
            "rng": self.rng.bit_generator.state,
            "gaps": self._gaps.values.copy(),
            "progress": self._progress.values.copy(),
            "corr_at": self._corr_at,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
        self.rng.bit_generator.state = state["rng"]
        self._gaps.values, self._progress.values = state["gaps"], state["progress"]
        self._corr_at = tuple(state["corr_at"])

    def usage(self) -> dict:
        """Nothing is sent anywhere."""
        return {"images_sent": 0, "tokens": 0, "cost_usd": 0.0}

    def label(self, pairs: Sequence[SegmentPair]) -> list[Preference | None]:
        """Answer every pair (the simulated VLM never fails)."""
        if not pairs:
            return []
        from corerl.types import frame_positions

        gaps = np.array([abs(p.second.progress.mean() - p.first.progress.mean()) for p in pairs])
        self._gaps.add(gaps)
        shown = [
            (
                p.first.progress[frame_positions(len(p.first), self.frames)],
                p.second.progress[frame_positions(len(p.second), self.frames)],
            )
            for p in pairs
        ]
        self._progress.add(np.concatenate([np.concatenate(s) for s in shown]))
        pool = self._gaps.values
        tie_share = float(np.mean(pool <= self.tie))
        tie_np, np_max, np_pow, err_max, err_pow = self._curves(tie_share)
        untied = _RankPool(len(pool))
        untied.add(pool[pool > self.tie])
        ranks = untied.ranks(gaps, self.rng)
        r = self._copula_r()
        out: list[Preference | None] = []
        for pair, gap, rank, (p0, p1) in zip(pairs, gaps, ranks, shown, strict=True):
            truth = true_label(pair, self.tie)
            if gap <= self.tie:
                y = NO_PREFERENCE if self.rng.uniform() < tie_np else float(self.rng.integers(2))
            elif self.rng.uniform() < np_max * (1 - rank) ** np_pow:
                y = NO_PREFERENCE
            elif self.rng.uniform() < err_max * (1 - rank) ** err_pow:
                y = 1.0 - truth
            else:
                y = truth
            s0, s1 = self._scores(p0, r), self._scores(p1, r)
            out.append(
                Preference(
                    y,
                    importance_weights(s0, len(pair.first)),
                    importance_weights(s1, len(pair.second)),
                    self.name,
                    scores=(tuple(s0), tuple(s1)),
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
    config: TeacherConfig, seed: int, task=None, run_dir: Path | None = None, frames_per_clip: int | None = None
) -> Teacher:
    """The teacher named by ``config.teacher`` (``vlm`` needs a task instance to re-render frames)."""
    if config.teacher == "simulated":
        return SimulatedVLM(config, seed, frames_per_clip)
    if config.teacher == "scripted":
        return ScriptedTeacher(config, seed)
    if config.teacher == "vlm":
        from corerl.feedback.client import ChatClient
        from corerl.tasks import goal_images

        if task is None:
            raise ConfigError("the vlm teacher needs a task instance to re-render query frames")
        run_dir = Path(run_dir or ".")
        client = ChatClient(config.provider, run_dir / "query_cache.sqlite", run_dir / "queries" / "requests.jsonl")
        start, goal = goal_images(task.spec.name, task.spec.vlm_image_size)
        return VideoVLMTeacher(
            client, task, start, goal, frames_per_clip or config.frames_per_clip, run_dir / "queries" / "labels.jsonl"
        )
    raise ConfigError(f"unknown teacher {config.teacher!r}; valid teachers: {', '.join(TEACHERS)}")
