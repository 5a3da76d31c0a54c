"""The two reward modules inside the training loop (Algorithm 1): when they run, what they relabel.

:class:`FormalRewardModule` owns the reward-program search (F_c before training, F_p every M steps) and the
``formal`` reward column; :class:`ResidualRewardModule` owns query sessions every N steps, the preference store,
the image reward ensemble and the ``residual`` column. Each is a trainer plugin: it registers a per-step reward
source, hooks, and its state for checkpoints. Methods in ``corerl.methods`` compose them.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import torch

from corerl.errors import ConfigError
from corerl.methods.base import Hook, Method
from corerl.preferences import PreferenceStore
from corerl.rewards.formal import FormalRewardSearch, fp_scorer, policy_feedback, targets
from corerl.rewards.program import RewardProgram, SandboxLimits
from corerl.rewards.proposers import PROPOSERS, LLMProposer, OfflineProposer, PolicyFeedback
from corerl.segments import UniformSampler

if TYPE_CHECKING:
    from corerl.train import Trainer


def _program_source(trainer: Trainer, program_ref: list[RewardProgram | None], clip: float):
    """Reward source ``indices -> formal reward`` from the program currently in ``program_ref[0]``."""

    def source(idx: np.ndarray) -> np.ndarray:
        program = program_ref[0]
        if program is None:
            return np.zeros(len(idx))
        buf = trainer.buffer
        obs = buf.next_obs[idx].cpu().numpy()
        total, _ = program(obs, buf.action[idx].cpu().numpy(), targets(trainer.spec, obs))
        return np.clip(total, -clip, clip)

    return source


class _SharedFeedback:
    """The run's one preference store, teacher and sampler, shared by the FRM and the RRM of a method."""

    def __init__(self, trainer: Trainer, segment: int | None = None, teacher=None, images_per_query: int = 0) -> None:
        from corerl.feedback.teachers import make_teacher

        cfg = trainer.config
        self.store = PreferenceStore(trainer.run_dir / "preferences.sqlite")
        if teacher is None:
            task = trainer.render_task if cfg.teacher.teacher == "vlm" else None
            teacher = make_teacher(cfg.teacher, cfg.seed + 17, task, trainer.run_dir)
            images_per_query = 2 * cfg.teacher.frames_per_clip
        self.teacher = teacher
        self.images_per_query = images_per_query  # what the labeler is shown per query (paper Table 3's images)
        self.sampler = UniformSampler(segment or cfg.rrm.segment, np.random.default_rng(cfg.seed + 23))
        self.failed = 0
        self.collected = 0  # labels this run's sessions obtained (new or found in the store): the budget's count

    def query(self, trainer: Trainer, count: int) -> dict[str, float]:
        """One query session: sample ``count`` pairs, reuse stored labels by query id, ask for the rest."""
        pairs = self.sampler.sample(trainer.buffer, count)
        new = [p for p in pairs if p.query_id not in self.store]
        labels = self.teacher.label(new) if new else []
        for pair, label in zip(new, labels, strict=True):
            if label is None:
                self.failed += 1
            else:
                self.store.add(pair, label, trainer.step)
        reused = len(pairs) - len(new)
        self.collected += reused + sum(lab is not None for lab in labels)
        return {"labels": len(self.store), "new": len(pairs) - reused, "reused": reused, "failed": self.failed}

    def state_dict(self) -> dict:
        return {
            "rng": self.sampler.rng.bit_generator.state,
            "failed": self.failed,
            "collected": self.collected,
            "teacher": getattr(self.teacher, "state_dict", dict)(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.sampler.rng.bit_generator.state = state["rng"]
        self.failed = state["failed"]
        self.collected = state["collected"]
        if hasattr(self.teacher, "load_state_dict"):
            self.teacher.load_state_dict(state["teacher"])

    def summary(self) -> dict:
        usage = getattr(self.teacher, "usage", dict)()
        return {
            "teacher": self.teacher.name,
            "teacher_offline": self.teacher.offline,
            **self.store.counts(),
            "failed_queries": self.failed,
            "images_sent": usage.get("images_sent", 0),
            "images_queried": len(self.store) * self.images_per_query,
            "vlm_requests": usage.get("requests", 0),
            "vlm_cache_hits": usage.get("cache_hits", 0),
            "vlm_tokens": usage.get("tokens", 0),
            "vlm_cost_usd": usage.get("cost_usd", 0.0),
        }


def shared_feedback(trainer: Trainer, **kwargs) -> _SharedFeedback:
    """The trainer's preference store/teacher/sampler, created on first use (``kwargs`` as :class:`_SharedFeedback`)."""
    if "feedback" not in trainer.plugins:
        trainer.plugins["feedback"] = _SharedFeedback(trainer, **kwargs)
    return trainer.plugins["feedback"]


class FormalRewardModule:
    """FRM in training: the initial F_c search, F_p searches every M steps, the clipped ``formal`` column.

    The code-generating baselines are this module too: Eureka and Text2Reward run ``fc_iterations`` task-completion
    searches before training, each refined by a ``reflection`` on the best candidate's short training, and no
    preference searches.

    Args:
        trainer: The run.
        refinements: Preference searches after the initial one (paper: searches - 1 = 4; FRM^i ablations: i).
        style: Prompt style of an LLM proposer (``core``, ``eureka``, ``text2reward``).
        fc_iterations: Task-completion searches before training (CoRe: 1).
        candidate_steps: Env steps of each candidate's short training (None = ``init_steps / candidates``).
        reflection: ``fn(trainer, program, child_trainer) -> PolicyFeedback`` for the next F_c search
            (None = per-component statistics of the child's last episodes, Eureka's reward reflection).
        clip: The formal reward is clipped to [-clip, clip] (None = ``frm.clip``).
    """

    def __init__(
        self,
        trainer: Trainer,
        refinements: int | None = None,
        style: str = "core",
        fc_iterations: int = 1,
        candidate_steps: int | None = None,
        reflection=None,
        clip: float | None = None,
    ) -> None:
        cfg = trainer.config.frm
        if cfg.proposer not in PROPOSERS:
            raise ConfigError(f"unknown proposer {cfg.proposer!r}; valid proposers: {', '.join(PROPOSERS)}")
        self.trainer = trainer
        self.cfg = cfg
        self.refinements = cfg.searches - 1 if refinements is None else refinements
        self.fc_iterations = fc_iterations
        self.candidate_steps = candidate_steps
        self.reflection = reflection or statistics_reflection
        self.client = None
        if cfg.proposer == "llm":
            from corerl.feedback.client import ChatClient

            self.client = ChatClient(
                cfg.provider, trainer.run_dir / "query_cache.sqlite", trainer.run_dir / "formal" / "requests.jsonl"
            )
            proposer = LLMProposer(self.client, style)
        else:
            proposer = OfflineProposer(trainer.config.seed + 31)
        limits = SandboxLimits(cpu_s=cfg.cpu_s, wall_s=cfg.cpu_s * 1.5 + 5, memory_mb=cfg.memory_mb)
        self.search = FormalRewardSearch(trainer.spec, proposer, cfg.candidates, trainer.run_dir / "formal", limits)
        self._program: list[RewardProgram | None] = [None]
        trainer.reward_sources["formal"] = _program_source(trainer, self._program, cfg.clip if clip is None else clip)
        trainer.plugins["formal"] = self
        self.init_steps_used = 0

    def hooks(self) -> list[Hook]:
        """F_p searches every M steps (as many as ``refinements``)."""
        if self.refinements <= 0:
            return []
        return [Hook("formal", self.cfg.update_every, self.cfg.update_every, self._refine)]

    def before_training(self) -> None:
        """Initial formal reward by task completion (F_c): each candidate trains a fresh SAC briefly."""
        if self.search.best is not None:
            return
        if self.cfg.init_steps <= 0 and self.candidate_steps is None:  # no budget: the first valid candidate
            self.search.search(lambda program: 0.0, score_name="fc")
            self._program[0] = self.search.best_program
            return
        per_candidate = self.candidate_steps or max(1, self.cfg.init_steps // self.cfg.candidates)
        scores: dict[str, float] = {}  # program id -> F_c
        children: dict[str, Trainer] = {}  # the short trainings of this search (and the incumbent's)

        def completion(program: RewardProgram) -> float:
            if program.id in scores:  # the incumbent of an earlier search keeps its score (no retraining)
                return scores[program.id]
            success, progress, child = task_completion(self.trainer, program, per_candidate, len(scores) + 1)
            self.init_steps_used += per_candidate
            scores[program.id] = success + 1e-3 * progress  # ties in success (common in short runs): more progress
            children[program.id] = child
            return scores[program.id]

        feedback = None
        for iteration in range(self.fc_iterations):
            best = self.search.search(completion, feedback, score_name="fc")
            self.trainer.log.scalars(iteration, {"formal/fc": best.fc or 0.0})
            for stale in [k for k in children if k != best.id]:
                del children[stale]
            if iteration + 1 < self.fc_iterations:
                reflection = self.reflection(self.trainer, self.search.best_program, children[best.id])
                feedback = replace(reflection, failures=self.search.failures())
        self._program[0] = self.search.best_program

    def _refine(self, trainer: Trainer, step: int) -> dict[str, float]:
        if self.search.iterations > self.refinements:
            return {}
        feedback_store = shared_feedback(trainer)
        items = feedback_store.store.items(upto=step)
        if not items:
            return {}
        recent = trainer.recent_indices(self.cfg.feedback_episodes)
        obs = trainer.buffer.next_obs[recent].cpu().numpy()
        feedback = policy_feedback(
            self.search.best_program,
            trainer.spec,
            obs,
            trainer.buffer.action[recent].cpu().numpy(),
            trainer.recent_success(self.cfg.feedback_episodes),
            self.cfg.feedback_episodes,
            self.search.failures(),
        )
        best = self.search.search(fp_scorer(trainer.spec, items), feedback)
        self._program[0] = self.search.best_program
        trainer.relabel("formal")
        return {"fp": best.fp or 0.0, "iteration": float(self.search.iterations)}

    def state_dict(self) -> dict:
        return {"search": self.search.state_dict(), "init_steps_used": self.init_steps_used}

    def load_state_dict(self, state: dict) -> None:
        self.search.load_state_dict(state["search"])
        self.init_steps_used = state["init_steps_used"]
        self._program[0] = self.search.best_program

    def summary(self) -> dict:
        best = self.search.best
        out = {
            "proposer": self.search.proposer.name,
            "proposer_offline": self.cfg.proposer == "offline",
            "formal_searches": self.search.iterations,
            "formal_best": None if best is None else best.id,
            "formal_best_fp": None if best is None else best.fp,
            "formal_init_steps": self.init_steps_used,
        }
        if self.client is not None:
            u = self.client.usage
            out.update(
                llm_model=self.client.model,
                llm_tokens=u.prompt_tokens + u.completion_tokens,
                llm_cost_usd=round(u.cost_usd, 6),
            )
        return out


def statistics_reflection(trainer: Trainer, program: RewardProgram, child: Trainer) -> PolicyFeedback:
    """Eureka-style reward reflection: per-component (max, mean, min) and the success of the child's training."""
    episodes = trainer.config.frm.feedback_episodes
    recent = child.recent_indices(episodes)
    return policy_feedback(
        program,
        trainer.spec,
        child.buffer.next_obs[recent].cpu().numpy(),
        child.buffer.action[recent].cpu().numpy(),
        child.eval_history[-1][1] if child.eval_history else 0.0,
        episodes,
        [],
    )


def task_completion(trainer: Trainer, program: RewardProgram, steps: int, index: int) -> tuple[float, float, Trainer]:
    """F_c: train a fresh SAC on ``program`` (clipped) for ``steps`` steps; (eval success, eval progress, the run)."""
    from corerl.train import Trainer as _Trainer

    cfg = trainer.config
    child = dataclasses.replace(
        cfg,
        steps=steps,
        random_steps=min(cfg.random_steps, steps // 2),
        eval_every=steps,
        checkpoint_every=steps,
        eval_episodes=cfg.frm.init_eval_episodes,
        video=False,
        tensorboard=False,
        progress_bar=False,
        seed=cfg.seed * 1000 + index,
    )
    probe = Method("fc-probe", "", "F_c probe", {"formal": 1.0})
    run = _Trainer(child, trainer.run_dir / "formal" / "fc" / f"{index}_{program.id}", method=probe)
    ref = [program]
    run.reward_sources["formal"] = _program_source(run, ref, cfg.frm.clip)
    summary = run.run()
    return float(summary["final_eval_success"]), float(run.last_eval_progress), run


class ResidualRewardModule:
    """RRM in training: every N steps a query session, reward learning on the store, relabel of ``residual``.

    The baselines that learn a reward from pairwise labels (RL-VLM-F, PrefVLM) are this module with their own
    settings, labeler and first query step.

    Args:
        trainer: The run.
        kl_weight: alpha (None = the config's; 0 for ``rrm-no-imp``).
        train: Whether to learn the residual reward (False: only collect labels, e.g. for F_p in ``frm``).
        clip: The reward is clipped to [-clip, clip] (None = the config's).
        config: Reward-learning settings (None = ``trainer.config.rrm``).
        teacher: The labeler and the images it is shown per query (None = the run's teacher, video level).
        first_query: Step of the first session (None = N; PEBBLE methods: the end of pre-training).
        label_filter: Passed to :class:`~corerl.rewards.residual.ResidualRewardModel` (RIME for PrefVLM).
    """

    def __init__(
        self,
        trainer: Trainer,
        kl_weight: float | None = None,
        train: bool = True,
        clip: float | None = None,
        config=None,
        teacher: tuple | None = None,
        first_query: int | None = None,
        label_filter=None,
    ) -> None:
        from corerl.rewards.residual import ResidualRewardModel

        cfg = config or trainer.config.rrm
        self.trainer, self.cfg, self.train = trainer, cfg, train
        labeler, images = teacher if teacher is not None else (None, 0)
        self.feedback = shared_feedback(trainer, segment=cfg.segment, teacher=labeler, images_per_query=images)
        self.clip = cfg.clip if clip is None else clip
        self.first_query = first_query or cfg.query_every
        self.label_filter = label_filter
        self.model = None
        if train:
            self.model = ResidualRewardModel(
                cfg.members,
                trainer.config.frame_size,
                cfg.architecture,
                cfg.kl_weight if kl_weight is None else kl_weight,
                cfg.lr,
                cfg.batch_size,
                cfg.max_epochs,
                cfg.early_stop_accuracy,
                trainer.device,
                trainer.config.seed + 41,
                input_dim=trainer.spec.observation_dim + trainer.spec.action_dim,
                label_filter=label_filter,
            )
            trainer.reward_sources["residual"] = self._source
        trainer.plugins["residual"] = self
        self.sessions = 0

    def _source(self, idx: np.ndarray) -> np.ndarray:
        if self.model is None or self.model.updates == 0:
            return np.zeros(len(idx))
        return (
            self.model.reward(model_inputs(self.trainer, idx, self.cfg.architecture))
            .clamp_(-self.clip, self.clip)
            .cpu()
            .numpy()
        )

    def hooks(self) -> list[Hook]:
        """Query + reward learning + relabel every N steps until the feedback budget is spent."""
        return [Hook("residual", self.cfg.query_every, self.first_query, self._session)]

    def _session(self, trainer: Trainer, step: int) -> dict[str, float]:
        store = self.feedback.store
        left = self.cfg.max_feedback - self.feedback.collected
        if left <= 0:
            return {}
        metrics = self.feedback.query(trainer, min(self.cfg.queries_per_session, left))
        self.sessions += 1
        if self.model is not None:
            metrics.update({f"reward_{k}": v for k, v in self.model.train(store.items(upto=step)).items()})
            trainer.relabel("residual")
        return metrics

    def state_dict(self) -> dict:
        state = {"model": None if self.model is None else self.model.state_dict(), "sessions": self.sessions}
        if self.label_filter is not None:
            state["label_filter"] = self.label_filter.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        if self.model is not None:
            self.model.load_state_dict(state["model"])
        self.sessions = state["sessions"]
        if self.label_filter is not None:
            self.label_filter.load_state_dict(state["label_filter"])

    def summary(self) -> dict:
        out = {"query_sessions": self.sessions, **({"kl_weight": self.model.kl_weight} if self.model else {})}
        if self.model is not None and self.model.filter_stats:
            out.update({f"filter_{k}": v for k, v in self.model.filter_stats.items()})
        return out


def model_inputs(trainer: Trainer, idx: np.ndarray, architecture: str) -> torch.Tensor:
    """What a reward model reads for buffer rows ``idx``: frames, or (next observation, action) rows for ``mlp``."""
    buf = trainer.buffer
    rows = torch.as_tensor(idx, device=trainer.device)
    if architecture == "mlp":
        return torch.cat([buf.next_obs[rows], buf.action[rows]], dim=-1)
    return buf.frames[rows]


class RatingRewardModule:
    """ERL-VLM in training: every N steps a rating session on single frames, rating-loss training, relabel.

    Args:
        trainer: The run (``config.erlvlm`` for the schedule and model, ``config.rating`` for the loss).
        rater: The labeler (``rate(segments[, query_ids])``) and the images it is shown per rating.
        first_query: Step of the first session (the end of PEBBLE pre-training).
    """

    def __init__(self, trainer: Trainer, rater, first_query: int) -> None:
        from corerl.preferences import RatingStore
        from corerl.rewards.rating import RatingRewardModel

        cfg, rating = trainer.config.erlvlm, trainer.config.rating
        self.trainer, self.cfg, self.rating = trainer, cfg, rating
        self.rater = rater
        self.store = RatingStore(trainer.run_dir / "preferences.sqlite")
        self.sampler = UniformSampler(cfg.segment, np.random.default_rng(trainer.config.seed + 23))
        self.first_query = max(first_query, 1)
        self.model = RatingRewardModel(
            rating.classes,
            rating.loss,
            rating.temperature,
            rating.class_weights,
            rating.stratified,
            members=cfg.members,
            frame_size=trainer.config.frame_size,
            architecture=cfg.architecture,
            lr=cfg.lr,
            batch_size=cfg.batch_size,
            max_epochs=cfg.max_epochs,
            early_stop_accuracy=cfg.early_stop_accuracy,
            device=trainer.device,
            seed=trainer.config.seed + 41,
            input_dim=trainer.spec.observation_dim + trainer.spec.action_dim,
        )
        self.sessions, self.failed, self.collected = 0, 0, 0
        trainer.reward_sources["residual"] = self._source
        trainer.plugins["feedback"] = self

    def _source(self, idx: np.ndarray) -> np.ndarray:
        if self.model.updates == 0:
            return np.zeros(len(idx))
        inputs = model_inputs(self.trainer, idx, self.cfg.architecture)
        return self.model.reward(inputs).clamp_(-self.cfg.clip, self.cfg.clip).cpu().numpy()

    def hooks(self) -> list[Hook]:
        """Rating session + training + relabel every N steps until the budget is spent."""
        return [Hook("rating", self.cfg.query_every, self.first_query, self._session)]

    def _session(self, trainer: Trainer, step: int) -> dict[str, float]:
        left = self.cfg.max_feedback - self.collected
        if left <= 0:
            return {}
        queries = self.sampler.sample_segments(trainer.buffer, min(self.cfg.queries_per_session, left))
        new = [(seg, qid) for seg, qid in queries if qid not in self.store]
        if new:
            segments, ids = [seg for seg, _ in new], [qid for _, qid in new]
            ratings = self.rater.rate(segments, ids)
        else:
            ratings = []
        for (segment, qid), rating in zip(new, ratings, strict=True):
            if rating is None:
                self.failed += 1
            else:
                self.store.add(qid, segment, rating, self.rater.name, step)
        self.collected += len(queries) - len(new) + sum(r is not None for r in ratings)
        self.sessions += 1
        metrics = {"labels": float(len(self.store)), "failed": float(self.failed)}
        metrics.update({f"reward_{k}": v for k, v in self.model.train(self.store.items(upto=step)).items()})
        trainer.relabel("residual")
        return metrics

    def __len__(self) -> int:
        return len(self.store)

    def state_dict(self) -> dict:
        return {
            "model": self.model.state_dict(),
            "rng": self.sampler.rng.bit_generator.state,
            "sessions": self.sessions,
            "failed": self.failed,
            "collected": self.collected,
            "rater": self.rater.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.sampler.rng.bit_generator.state = state["rng"]
        self.sessions, self.failed, self.collected = state["sessions"], state["failed"], state["collected"]
        self.rater.load_state_dict(state["rater"])

    def summary(self) -> dict:
        usage = self.rater.usage()
        return {
            "teacher": self.rater.name,
            "teacher_offline": self.rater.offline,
            **self.store.counts(self.rating.classes),
            "failed_queries": self.failed,
            "query_sessions": self.sessions,
            "images_sent": usage.get("images_sent", 0),
            "images_queried": len(self.store),
            "vlm_requests": usage.get("requests", 0),
            "vlm_cache_hits": usage.get("cache_hits", 0),
            "vlm_tokens": usage.get("tokens", 0),
            "vlm_cost_usd": usage.get("cost_usd", 0.0),
        }


def plugin_summaries(trainer: Trainer) -> dict:
    """Every plugin's summary, merged (written into ``summary.json``)."""
    out: dict = {}
    for plugin in trainer.plugins.values():
        out.update(plugin.summary())
    return json.loads(json.dumps(out, default=float))
