"""Sweeps: a grid of tasks x methods x seeds x settings, one ordinary run folder per trial, on Ray or locally.

``corerl sweep`` is the command; :func:`run_sweep` is the same in Python. Rerunning a sweep skips finished trials
and continues started ones from their checkpoints (exactly, as ``corerl train --resume``).
"""

from corerl.sweep.grid import BOOKKEEPING, Grid, Trial, parse_set, trials
from corerl.sweep.runner import MANIFEST, Resources, plan_sweep, run_sweep, trial_state

__all__ = [
    "BOOKKEEPING",
    "MANIFEST",
    "Grid",
    "Resources",
    "Trial",
    "parse_set",
    "plan_sweep",
    "run_sweep",
    "trial_state",
    "trials",
]
