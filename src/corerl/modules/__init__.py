"""The reward modules inside the training loop (Algorithm 1): when they run, what they relabel.

:class:`FormalRewardModule` (``formal.py``) owns the reward-program search (F_c before training, F_p every M steps)
and the ``formal`` reward column; :class:`ResidualRewardModule` (``residual.py``) owns query sessions every N steps,
the preference store, the reward ensemble and the ``residual`` column; ERL-VLM's :class:`RatingRewardModule`
(``rating.py``) does the same with ratings. Each is a trainer plugin: it registers a per-step reward source, hooks,
and its state for checkpoints. Methods in ``corerl.methods`` compose them; ``feedback.py`` holds the shared store.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

from corerl.modules.feedback import model_inputs, shared_feedback
from corerl.modules.formal import FormalRewardModule, codegen_reward, statistics_reflection, task_completion
from corerl.modules.rating import RatingRewardModule
from corerl.modules.residual import ResidualRewardModule

if TYPE_CHECKING:
    from corerl.train import Trainer

__all__ = [
    "FormalRewardModule",
    "RatingRewardModule",
    "ResidualRewardModule",
    "codegen_reward",
    "model_inputs",
    "plugin_summaries",
    "shared_feedback",
    "statistics_reflection",
    "task_completion",
]


def plugin_summaries(trainer: Trainer) -> dict:
    """Every plugin's summary, merged (written into ``summary.json``)."""
    out: dict = {}
    for plugin in trainer.plugins.values():
        out.update(plugin.summary())
    return json.loads(json.dumps(out, default=float))
