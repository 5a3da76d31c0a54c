"""The Formal Reward Module inside training: F_c searches before training, F_p searches every M steps."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict, replace

import numpy as np

from corerl.errors import ConfigError, RewardProgramError
from corerl.interface import BeforeTraining, CandidateRun, Event, Every, RewardModule, RunContext
from corerl.rewards.formal import FormalRewardSearch, fp_scorer, policy_feedback, targets
from corerl.rewards.offline_writer import offline_proposer
from corerl.rewards.program import RewardProgram, SandboxLimits
from corerl.rewards.proposers import PROPOSERS, LLMProposer, PolicyFeedback
from corerl.rewards.text_feedback import statistics_reflection

_log = logging.getLogger(__name__)

Reflection = Callable[[RunContext, RewardProgram, CandidateRun], PolicyFeedback]
"""``fn(ctx, program, candidate) -> feedback`` on the best candidate's short training, for the next F_c search."""


def program_source(ctx: RunContext, program_ref: list[RewardProgram | None], clip: float):
    """Reward source ``indices -> formal reward`` from the program currently in ``program_ref[0]``, clipped.

    A call that fails is tried once more on a fresh worker (a worker killed from outside, or a wall-clock limit
    hit on a loaded machine, should not end a long run); a program that fails twice on the same batch ends it.
    """

    def source(idx: np.ndarray) -> np.ndarray:
        program = program_ref[0]
        if program is None:
            return np.zeros(len(idx))
        obs = ctx.buffer.next_obs(idx).cpu().numpy()
        args = (obs, ctx.buffer.action(idx).cpu().numpy(), targets(ctx.spec, obs))
        try:
            total, _ = program(*args)
        except RewardProgramError as err:
            _log.warning("formal reward: %s; retrying once on a fresh worker", err)
            total, _ = program(*args)
        return np.clip(total, -clip, clip)

    return source


class CandidateReward(RewardModule):
    """The ``formal`` column of a candidate's short training: one fixed program, clipped."""

    name = "formal"

    def __init__(self, ctx: RunContext, program: RewardProgram, clip: float) -> None:
        self._source = program_source(ctx, [program], clip)

    def sources(self):
        return {"formal": self._source}

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class FormalRewardModule(RewardModule):
    """FRM in training: the initial F_c search, F_p searches every M steps, the clipped ``formal`` column.

    The code-generating baselines are this module too: Eureka and Text2Reward run ``fc_iterations`` task-completion
    searches before training, each refined by a ``reflection`` on the best candidate's short training, and no
    preference searches.

    Args:
        ctx: The module's context (``ctx.config`` is a ``FormalConfig``).
        refinements: Preference searches after the initial one (paper: searches - 1 = 4; FRM^i ablations: i).
        style: Prompt style of an LLM proposer (``core``, ``eureka``, ``text2reward``).
        fc_iterations: Task-completion searches before training (CoRe: 1).
        candidate_steps: Env steps of each candidate's short training (None = ``frm.candidate_steps``, or
            ``frm.candidate_fraction`` of the run's steps).
        reflection: Feedback for the next F_c search (None = :func:`statistics_reflection`, Eureka's reward
            reflection).
        clip: The formal reward is clipped to [-clip, clip] (None = ``frm.clip``).
        candidate_score: What scores an F_c candidate, ``train`` or ``eval`` (None = ``frm.candidate_score``).
    """

    name = "formal"

    def __init__(
        self,
        ctx: RunContext,
        refinements: int | None = None,
        style: str = "core",
        fc_iterations: int = 1,
        candidate_steps: int | None = None,
        reflection: Reflection | None = None,
        clip: float | None = None,
        candidate_score: str | None = None,
    ) -> None:
        cfg = ctx.config
        self.clip = cfg.clip if clip is None else clip
        if cfg.proposer not in PROPOSERS:
            raise ConfigError(f"unknown proposer {cfg.proposer!r}; valid proposers: {', '.join(PROPOSERS)}")
        self.ctx, self.cfg = ctx, cfg
        self.refinements = cfg.searches - 1 if refinements is None else refinements
        self.fc_iterations = fc_iterations
        self.candidate_steps = candidate_steps
        self.candidate_score = candidate_score or cfg.candidate_score
        self.reflection = reflection or statistics_reflection
        self.client = None
        if cfg.proposer == "llm":
            from corerl.feedback.client import ChatClient

            self.client = ChatClient(
                cfg.provider, ctx.run_dir / "query_cache.sqlite", ctx.run_dir / "formal" / "requests.jsonl"
            )
            proposer = LLMProposer(self.client, style, clip=self.clip)
        else:
            proposer = offline_proposer(cfg.proposer, ctx.info.seed + 31, self.clip)
        limits = SandboxLimits(cpu_s=cfg.cpu_s, wall_s=cfg.cpu_s * 1.5 + 5, memory_mb=cfg.memory_mb)
        self.search = FormalRewardSearch(ctx.spec, proposer, cfg.candidates, ctx.run_dir / "formal", limits)
        self._program: list[RewardProgram | None] = [None]
        self._source = program_source(ctx, self._program, self.clip)
        self.fc_env_steps = 0  # env steps of the candidates' short trainings
        self.fc_scores: dict[str, float] = {}  # program id -> F_c
        self.fc_index: dict[str, int] = {}  # program id -> its number among the candidates (seeds its training)
        self.fc_feedback: dict | None = None  # the reflection on the last F_c search, for the next one

    def sources(self):
        return {"formal": self._source}

    def schedule(self) -> list[Event]:
        """The initial F_c search, then F_p searches every M steps up to ``refine_until`` (as many as
        ``refinements``)."""
        events: list[Event] = [BeforeTraining()]
        if self.refinements > 0:
            events.append(Every(self.cfg.update_every, until=self.cfg.refine_until or None))
        return events

    def on_event(self, event: Event) -> dict[str, float]:
        if isinstance(event, BeforeTraining):
            return self._initial_search()
        return self._refine()

    def _initial_search(self) -> dict[str, float]:
        """Initial formal reward by task completion (F_c): each candidate trains a fresh SAC briefly.

        F_c is the mean task success over the candidate's training episodes (``train``, the authors' code) or its
        policy's evaluation success at the end (``eval``); ties go to the incumbent, then to the candidate proposed
        first (no other signal: the paper and Eureka score by task success alone). The first search's candidates are
        the handed-in programs if there are any; a single one, or a search without a training budget, is chosen
        without training (F_c not measured). The run is checkpointed after every candidate and every search, so a
        killed search resumes where it stopped.
        """
        first = self._handed_in() if self.search.iterations == 0 else None
        untrained = first is not None and len(first.sources) == 1
        if untrained or self._candidate_steps() <= 0:  # nothing to compare, or no budget: the first valid one
            if self.search.iterations == 0:
                self.search.search(lambda program: None, score_name="fc", proposer=first)
            self._program[0] = self.search.best_program
            return {}
        runs: dict[str, CandidateRun] = {}  # the short trainings held in memory (this process's)

        def completion(program: RewardProgram) -> float:
            if program.id not in self.fc_scores:  # the incumbent of an earlier search keeps its score
                self.fc_index[program.id] = len(self.fc_index) + 1
                run = runs[program.id] = self._train(program)
                self.fc_env_steps += self._candidate_steps()
                self.fc_scores[program.id] = run.train_success if self.candidate_score == "train" else run.success
            return self.fc_scores[program.id]

        while self.search.iterations < self.fc_iterations:
            feedback = None if self.fc_feedback is None else PolicyFeedback(**self.fc_feedback)
            proposer, first = first, None  # the handed-in programs write the first search only
            best = self.search.search(
                completion, feedback, score_name="fc", on_scored=self.ctx.checkpoint, proposer=proposer
            )
            self.ctx.log({"fc": best.fc or 0.0}, step=self.search.iterations - 1)
            if self.search.iterations < self.fc_iterations:
                if best.id not in runs:  # trained before a resume: the same short training again, not counted
                    runs[best.id] = self._train(self.search.best_program)
                reflection = self.reflection(self.ctx, self.search.best_program, runs[best.id])
                self.fc_feedback = asdict(replace(reflection, failures=self.search.failures()))
            runs = {k: v for k, v in runs.items() if k == best.id}
            self.ctx.checkpoint()
        self._program[0] = self.search.best_program
        return {}

    def _handed_in(self):
        """The programs of ``frm.initial_programs`` (read when the first search starts, and copied into the run
        folder), or None."""
        if not self.cfg.initial_programs:
            return None
        from corerl.rewards.handed_in import HandedInPrograms

        copies = self.ctx.run_dir / "formal" / "initial"
        if copies.is_dir():  # a resumed run reads what it started with
            return HandedInPrograms(sorted(copies.glob("*.py"), key=lambda p: int(p.name.partition("_")[0])))
        programs = HandedInPrograms(self.cfg.initial_programs)
        programs.copy_to(copies)
        return programs

    def _candidate_steps(self) -> int:
        """Env steps of each F_c candidate's training (0: none)."""
        if self.candidate_steps is not None:
            return self.candidate_steps
        if self.cfg.candidate_steps > 0:
            return self.cfg.candidate_steps
        return int(self.cfg.candidate_fraction * self.ctx.info.steps)

    def _train(self, program: RewardProgram) -> CandidateRun:
        index = self.fc_index[program.id]
        return self.ctx.train_candidate(
            lambda child: CandidateReward(child, program, self.clip),
            "formal",
            self._candidate_steps(),
            self.cfg.init_eval_episodes,
            index,
            self.ctx.run_dir / "formal" / "fc" / f"{index}_{program.id}",
            shared_seed=self.cfg.candidate_seeds == "shared",
        )

    def _refine(self) -> dict[str, float]:
        if self.search.iterations > self.refinements:
            return {}
        ctx = self.ctx
        items = ctx.preferences.items(upto=ctx.step)
        if not items:
            return {}
        recent = ctx.recent_indices(self.cfg.feedback_episodes)
        obs = ctx.buffer.next_obs(recent).cpu().numpy()
        feedback = policy_feedback(
            self.search.best_program,
            ctx.spec,
            obs,
            ctx.buffer.action(recent).cpu().numpy(),
            ctx.recent_success(self.cfg.feedback_episodes),
            self.cfg.feedback_episodes,
            self.search.failures(),
        )
        incumbent = self.search.best_program
        best = self.search.search(fp_scorer(ctx.spec, items, self.cfg.fp_rule), feedback)
        replaced = self.search.best_program is not incumbent
        if replaced:  # a candidate with a strictly higher F_p: the whole formal column follows it
            self._program[0] = self.search.best_program
            ctx.request_relabel("formal")
        return {"fp": best.fp or 0.0, "iteration": float(self.search.iterations), "replaced": float(replaced)}

    def state_dict(self) -> dict:
        return {
            "search": self.search.state_dict(),
            "fc_env_steps": self.fc_env_steps,
            "fc_scores": self.fc_scores,
            "fc_index": self.fc_index,
            "fc_feedback": self.fc_feedback,
        }

    def load_state_dict(self, state: dict) -> None:
        self.search.load_state_dict(state["search"])
        self.fc_env_steps = state.get("fc_env_steps", state.get("init_steps_used", 0))  # before 0.2: the old key
        self.fc_scores, self.fc_index = dict(state["fc_scores"]), dict(state["fc_index"])
        self.fc_feedback = state["fc_feedback"]
        self._program[0] = self.search.best_program

    def summary(self) -> dict:
        best = self.search.best
        out = {
            "proposer": self.search.proposer.name,
            "proposer_offline": self.cfg.proposer != "llm",
            "formal_searches": self.search.iterations,
            "formal_best": None if best is None else best.id,
            "formal_best_fp": None if best is None else best.fp,
            "fc_env_steps": self.fc_env_steps,
            "fc_candidate_steps": self._candidate_steps(),
            "fc_score": self.candidate_score,
            "fc_scores": dict(self.fc_scores),
        }
        if self.client is not None:
            u = self.client.usage
            out.update(
                llm_model=self.client.model,
                llm_tokens=u.prompt_tokens + u.completion_tokens,
                llm_cost_usd=round(u.cost_usd, 6),
            )
        return out


def codegen_reward(setup, style: str, reflection: Reflection | None = None) -> FormalRewardModule:
    """Eureka / Text2Reward: ``frm.searches`` task-completion searches before training, no preference searches."""
    cfg = setup.config
    return FormalRewardModule(
        setup.context("formal", cfg.frm),
        refinements=0,
        style=style,
        fc_iterations=cfg.frm.searches,
        candidate_steps=cfg.codegen.candidate_steps,
        reflection=reflection,
        clip=cfg.codegen.clip,
        candidate_score="eval",  # Eureka's task score: the trained policy's success
    )
