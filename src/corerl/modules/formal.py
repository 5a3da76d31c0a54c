"""The Formal Reward Module inside training: F_c searches before training, F_p searches every M steps."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from corerl.errors import ConfigError, RewardProgramError
from corerl.methods.base import Hook, Method
from corerl.modules.feedback import shared_feedback
from corerl.rewards.formal import FormalRewardSearch, fp_scorer, policy_feedback, targets
from corerl.rewards.program import RewardProgram, SandboxLimits
from corerl.rewards.proposers import PROPOSERS, LLMProposer, OfflineProposer, PolicyFeedback

if TYPE_CHECKING:
    from corerl.train import Trainer

_log = logging.getLogger(__name__)


def _program_source(trainer: Trainer, program_ref: list[RewardProgram | None], clip: float):
    """Reward source ``indices -> formal reward`` from the program currently in ``program_ref[0]``.

    A call that fails is tried once more on a fresh worker (a worker killed from outside, or a wall-clock limit
    hit on a loaded machine, should not end a long run); a program that fails twice on the same batch ends it.
    """

    def source(idx: np.ndarray) -> np.ndarray:
        program = program_ref[0]
        if program is None:
            return np.zeros(len(idx))
        buf = trainer.buffer
        obs = buf.next_obs[idx].cpu().numpy()
        args = (obs, buf.action[idx].cpu().numpy(), targets(trainer.spec, obs))
        try:
            total, _ = program(*args)
        except RewardProgramError as err:
            _log.warning("formal reward: %s; retrying once on a fresh worker", err)
            total, _ = program(*args)
        return np.clip(total, -clip, clip)

    return source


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
        clip = cfg.clip if clip is None else clip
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
            proposer = OfflineProposer(trainer.config.seed + 31, max_reward=clip)
        limits = SandboxLimits(cpu_s=cfg.cpu_s, wall_s=cfg.cpu_s * 1.5 + 5, memory_mb=cfg.memory_mb)
        self.search = FormalRewardSearch(trainer.spec, proposer, cfg.candidates, trainer.run_dir / "formal", limits)
        self._program: list[RewardProgram | None] = [None]
        trainer.reward_sources["formal"] = _program_source(trainer, self._program, clip)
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


def codegen_reward(trainer: Trainer, style: str, reflection=None) -> FormalRewardModule:
    """Eureka / Text2Reward: ``frm.searches`` task-completion searches before training, no preference searches."""
    cfg = trainer.config
    return FormalRewardModule(
        trainer,
        refinements=0,
        style=style,
        fc_iterations=cfg.frm.searches,
        candidate_steps=cfg.codegen.candidate_steps,
        reflection=reflection,
        clip=cfg.codegen.clip,
    )
