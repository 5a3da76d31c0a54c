"""The two reward modules inside the training loop (Algorithm 1): when they run, what they relabel.

:class:`FormalRewardModule` owns the reward-program search (F_c before training, F_p every M steps) and the
``formal`` reward column; :class:`ResidualRewardModule` owns query sessions every N steps, the preference store,
the image reward ensemble and the ``residual`` column. Each is a trainer plugin: it registers a per-step reward
source, hooks, and its state for checkpoints. Methods in ``corerl.methods`` compose them.
"""

from __future__ import annotations

import dataclasses
import json
from typing import TYPE_CHECKING

import numpy as np
import torch

from corerl.errors import ConfigError
from corerl.methods.base import Hook, Method
from corerl.preferences import PreferenceStore
from corerl.rewards.formal import FormalRewardSearch, fp_scorer, policy_feedback, targets
from corerl.rewards.program import RewardProgram, SandboxLimits
from corerl.rewards.proposers import PROPOSERS, LLMProposer, OfflineProposer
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

    def __init__(self, trainer: Trainer) -> None:
        from corerl.feedback.teachers import make_teacher

        cfg = trainer.config
        self.store = PreferenceStore(trainer.run_dir / "preferences.sqlite")
        task = trainer.render_task if cfg.teacher.teacher == "vlm" else None
        self.teacher = make_teacher(cfg.teacher, cfg.seed + 17, task, trainer.run_dir)
        self.sampler = UniformSampler(cfg.rrm.segment, np.random.default_rng(cfg.seed + 23))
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
            "vlm_requests": usage.get("requests", 0),
            "vlm_cache_hits": usage.get("cache_hits", 0),
            "vlm_tokens": usage.get("tokens", 0),
            "vlm_cost_usd": usage.get("cost_usd", 0.0),
        }


def shared_feedback(trainer: Trainer) -> _SharedFeedback:
    """The trainer's preference store/teacher/sampler, created on first use."""
    if "feedback" not in trainer.plugins:
        trainer.plugins["feedback"] = _SharedFeedback(trainer)
    return trainer.plugins["feedback"]


class FormalRewardModule:
    """FRM in training: the initial F_c search, F_p searches every M steps, the clipped ``formal`` column.

    Args:
        trainer: The run.
        refinements: Preference searches after the initial one (paper: searches - 1 = 4; FRM^i ablations: i).
    """

    def __init__(self, trainer: Trainer, refinements: int | None = None) -> None:
        cfg = trainer.config.frm
        if cfg.proposer not in PROPOSERS:
            raise ConfigError(f"unknown proposer {cfg.proposer!r}; valid proposers: {', '.join(PROPOSERS)}")
        self.trainer = trainer
        self.cfg = cfg
        self.refinements = cfg.searches - 1 if refinements is None else refinements
        self.client = None
        if cfg.proposer == "llm":
            from corerl.feedback.client import ChatClient

            self.client = ChatClient(
                cfg.provider, trainer.run_dir / "query_cache.sqlite", trainer.run_dir / "formal" / "requests.jsonl"
            )
            proposer = LLMProposer(self.client)
        else:
            proposer = OfflineProposer(trainer.config.seed + 31)
        limits = SandboxLimits(cpu_s=cfg.cpu_s, wall_s=cfg.cpu_s * 1.5 + 5, memory_mb=cfg.memory_mb)
        self.search = FormalRewardSearch(trainer.spec, proposer, cfg.candidates, trainer.run_dir / "formal", limits)
        self._program: list[RewardProgram | None] = [None]
        trainer.reward_sources["formal"] = _program_source(trainer, self._program, cfg.clip)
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
        if self.cfg.init_steps <= 0:  # no budget: the first valid candidate
            self.search.search(lambda program: 0.0, score_name="fc")
            self._program[0] = self.search.best_program
            return
        per_candidate = max(1, self.cfg.init_steps // self.cfg.candidates)
        counter = [0]

        def completion(program: RewardProgram) -> float:
            counter[0] += 1
            success, progress = task_completion(self.trainer, program, per_candidate, counter[0])
            self.init_steps_used += per_candidate
            return success + 1e-3 * progress  # ties in success (common in a short run) go to more progress

        best = self.search.search(completion, score_name="fc")
        self._program[0] = self.search.best_program
        self.trainer.log.scalars(0, {"formal/fc": best.fc or 0.0})

    def _refine(self, trainer: Trainer, step: int) -> dict[str, float]:
        if self.search.iterations > self.refinements:
            return {}
        feedback_store = shared_feedback(trainer)
        items = feedback_store.store.items()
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


def task_completion(trainer: Trainer, program: RewardProgram, steps: int, index: int) -> tuple[float, float]:
    """F_c: train a fresh SAC on ``program`` (clipped) for ``steps`` steps; (eval success, eval progress)."""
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
    return float(summary["final_eval_success"]), float(run.last_eval_progress)


class ResidualRewardModule:
    """RRM in training: every N steps a query session, reward learning on the store, relabel of ``residual``.

    Args:
        trainer: The run.
        kl_weight: alpha (None = the config's; 0 for ``rrm-no-imp``).
        train: Whether to learn the residual reward (False: only collect labels, e.g. for F_p in ``frm``).
    """

    def __init__(
        self, trainer: Trainer, kl_weight: float | None = None, train: bool = True, clip: float | None = None
    ) -> None:
        from corerl.rewards.residual import ResidualRewardModel

        cfg = trainer.config.rrm
        self.trainer, self.cfg, self.train = trainer, cfg, train
        self.feedback = shared_feedback(trainer)
        self.clip = cfg.clip if clip is None else clip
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
            )
            trainer.reward_sources["residual"] = self._source
        trainer.plugins["residual"] = self
        self.sessions = 0

    def _source(self, idx: np.ndarray) -> np.ndarray:
        if self.model is None or self.model.updates == 0:
            return np.zeros(len(idx))
        frames = self.trainer.buffer.frames[torch.as_tensor(idx, device=self.trainer.device)]
        return self.model.reward(frames).clamp_(-self.clip, self.clip).cpu().numpy()

    def hooks(self) -> list[Hook]:
        """Query + reward learning + relabel every N steps until the feedback budget is spent."""
        return [Hook("residual", self.cfg.query_every, self.cfg.query_every, self._session)]

    def _session(self, trainer: Trainer, step: int) -> dict[str, float]:
        store = self.feedback.store
        left = self.cfg.max_feedback - self.feedback.collected
        if left <= 0:
            return {}
        metrics = self.feedback.query(trainer, min(self.cfg.queries_per_session, left))
        self.sessions += 1
        if self.model is not None:
            metrics.update({f"reward_{k}": v for k, v in self.model.train(store.items()).items()})
            trainer.relabel("residual")
        return metrics

    def state_dict(self) -> dict:
        return {"model": None if self.model is None else self.model.state_dict(), "sessions": self.sessions}

    def load_state_dict(self, state: dict) -> None:
        if self.model is not None:
            self.model.load_state_dict(state["model"])
        self.sessions = state["sessions"]

    def summary(self) -> dict:
        return {"query_sessions": self.sessions, **({"kl_weight": self.model.kl_weight} if self.model else {})}


def plugin_summaries(trainer: Trainer) -> dict:
    """Every plugin's summary, merged (written into ``summary.json``)."""
    out: dict = {}
    for plugin in trainer.plugins.values():
        out.update(plugin.summary())
    return json.loads(json.dumps(out, default=float))
