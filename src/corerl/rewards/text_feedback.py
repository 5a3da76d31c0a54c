"""Text2Reward's feedback between rounds: a person's words, or an offline critique written from statistics.

Both receive the best candidate's short training (a child :class:`~corerl.train.Trainer`) and return a
:class:`~corerl.rewards.proposers.PolicyFeedback` whose ``notes`` go into the next prompt; the per-component
statistics are kept too (the offline proposer mutates by them).
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import numpy as np

from corerl.errors import ConfigError
from corerl.rewards.proposers import PolicyFeedback

if TYPE_CHECKING:
    from corerl.rewards.program import RewardProgram
    from corerl.train import Trainer


def _statistics(trainer: Trainer, program: RewardProgram, child: Trainer) -> PolicyFeedback:
    from corerl.modules import statistics_reflection

    return statistics_reflection(trainer, program, child)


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


def critique_reflection(trainer: Trainer, program: RewardProgram, child: Trainer) -> PolicyFeedback:
    """Offline stand-in for the person who watches the policy: a critique from success and progress."""
    feedback = _statistics(trainer, program, child)
    success = child.eval_history[-1][1] if child.eval_history else 0.0
    size = child.buffer.size
    best = float(np.max(child.buffer.progress[:size])) if size else 0.0
    feedback.notes = critique(success, child.last_eval_progress, best, trainer.config.frm.init_eval_episodes)
    return feedback


def human_reflection(trainer: Trainer, program: RewardProgram, child: Trainer) -> PolicyFeedback:
    """Text2Reward with a person: write the policy's rollout video, show its path, read the feedback from stdin.

    The feedback is the lines typed until an empty line (or the end of the input).
    """
    from corerl.video import write_mp4

    feedback = _statistics(trainer, program, child)
    child.evaluate(1, video_size=trainer.config.video_size)
    video = write_mp4(child.run_dir / "rollout.mp4", child.last_video, fps=30)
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
