"""Text2Reward's feedback between rounds: a person's words, or an offline critique written from statistics.

Both receive the best candidate's short training (a :class:`~corerl.interface.CandidateRun`) and return a
:class:`~corerl.rewards.proposers.PolicyFeedback` whose ``notes`` go into the next prompt; the per-component
statistics are kept too (the offline proposer mutates by them). The offline critic stands in for the person who
watches the policy, so it is given that training's ground-truth progress through :mod:`corerl.truth`.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from corerl.errors import ConfigError
from corerl.rewards.formal import policy_feedback
from corerl.rewards.proposers import PolicyFeedback

if TYPE_CHECKING:
    from corerl.interface import CandidateRun, RunContext
    from corerl.rewards.program import RewardProgram
    from corerl.truth import GroundTruth


def statistics_reflection(ctx: RunContext, program: RewardProgram, candidate: CandidateRun) -> PolicyFeedback:
    """Eureka-style reward reflection: per-component (max, mean, min) and the success of the candidate's training."""
    episodes = ctx.config.feedback_episodes
    recent = candidate.recent_indices(episodes)
    return policy_feedback(
        program,
        ctx.spec,
        candidate.buffer.next_obs(recent).cpu().numpy(),
        candidate.buffer.action(recent).cpu().numpy(),
        candidate.success,
        episodes,
        [],
    )


def critique(success: float, final_progress: float, best_progress: float, episodes: int) -> str:
    """The offline critic's text: what the policy achieved and what the reward should change."""
    text = (
        f"In {episodes} evaluation episodes the policy solved the task {round(success * episodes)} times. "
        f"The task progress at the end of an episode (0 = the start, 1 = done) averaged {final_progress:.2f}; "
        f"the best training episode reached {best_progress:.2f}. "
    )
    if best_progress < 0.2:
        return text + (
            "The robot hardly gets to the object: reward moving the gripper to the object more strongly and "
            "make that part of the reward change clearly with distance."
        )
    if success == 0:
        return text + (
            "The robot gets part of the way but never finishes: the reward for the last part of the task (the "
            "object reaching its target) is too weak compared with the reward for approaching; make it larger."
        )
    if success < 1:
        return text + "The task is solved sometimes: make the reward for completing it sharper and more consistent."
    return text + "The task is solved reliably: keep the reward's structure and only refine its scales."


class OfflineCritic:
    """Offline stand-in for the person who watches the policy: a critique from success and progress.

    Args:
        truth: The run's ground-truth channel (it holds each candidate training's progress).
    """

    offline = True

    def __init__(self, truth: GroundTruth) -> None:
        self._truth = truth

    def __call__(self, ctx: RunContext, program: RewardProgram, candidate: CandidateRun) -> PolicyFeedback:
        feedback = statistics_reflection(ctx, program, candidate)
        seen = self._truth.candidate(str(candidate.folder))
        feedback.notes = critique(
            candidate.success, seen.final_eval_progress, seen.best_progress, ctx.config.init_eval_episodes
        )
        return feedback


def human_reflection(ctx: RunContext, program: RewardProgram, candidate: CandidateRun) -> PolicyFeedback:
    """Text2Reward with a person: write the policy's rollout video, show its path, read the feedback from stdin.

    The feedback is the lines typed until an empty line (or the end of the input).
    """
    feedback = statistics_reflection(ctx, program, candidate)
    video = candidate.write_video(candidate.folder / "rollout.mp4", ctx.info.video_size)
    sys.stderr.write(
        f"\nText2Reward: the policy trained on reward {program.id} is in {video}\n"
        "Type your feedback on what it does wrong (end with an empty line):\n"
    )
    sys.stderr.flush()
    lines = []
    for line in sys.stdin:
        if not line.strip():
            break
        lines.append(line.rstrip("\n"))
    if not lines:
        raise ConfigError("no feedback text was given on the terminal (or use --codegen.feedback critique)")
    feedback.notes = "\n".join(lines)
    return feedback
