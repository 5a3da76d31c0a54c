"""Run-folder logging: metrics.csv (fixed columns), TensorBoard, and a progress bar."""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

COLUMNS = (
    "step",
    "episode",
    "return",
    "success",
    "progress",
    "formal_return",
    "residual_return",
    "labels",
    "eval_success",
    "eval_return",
    "critic_loss",
    "actor_loss",
    "alpha",
    "entropy",
    "q",
    "steps_per_s",
    "wall_s",
)
"""Columns of ``metrics.csv``: one row per training episode; the ``eval_*`` columns are filled on rows where an
evaluation ran (``success`` = the training episode solved the task at some step; ``formal_return`` and
``residual_return`` = the episode's sums of those reward components as labelled when collected, empty for methods
without them; ``labels`` = preference labels in the store)."""


class RunLog:
    """Appends metric rows to ``metrics.csv`` and, optionally, TensorBoard.

    Args:
        run_dir: The run folder.
        tensorboard: Also write TensorBoard events to ``run_dir/tb``.
        resume_step: When resuming, rows after this step (written after the last checkpoint) are dropped.
    """

    def __init__(self, run_dir: Path, tensorboard: bool, resume_step: int | None = None) -> None:
        self.path = run_dir / "metrics.csv"
        if resume_step is not None and self.path.exists():
            with self.path.open(newline="") as f:
                kept = [row for row in csv.DictReader(f) if int(row["step"]) <= resume_step]
            self._write_all(kept)
        elif not self.path.exists() or resume_step is None:
            self._write_all([])
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(run_dir / "tb"), purge_step=resume_step)

    def _write_all(self, rows: list[dict]) -> None:
        with self.path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)

    def row(self, values: dict[str, float]) -> None:
        """Append one row (missing columns stay empty) and mirror it to TensorBoard."""
        unknown = set(values) - set(COLUMNS)
        if unknown:
            raise KeyError(f"unknown metric columns {sorted(unknown)}")
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=COLUMNS).writerow(values)
        self.scalars(values["step"], {k: v for k, v in values.items() if k not in ("step", "episode")})

    def scalars(self, step: int, values: dict[str, float]) -> None:
        """Write scalars to TensorBoard only (hook metrics)."""
        if self._tb is None:
            return
        for key, value in values.items():
            if value is not None and not (isinstance(value, float) and math.isnan(value)):
                self._tb.add_scalar(key, value, step)

    def close(self) -> None:
        """Flush TensorBoard."""
        if self._tb is not None:
            self._tb.close()


class ProgressBar:
    """tqdm bar with steps/s and ETA, and the latest evaluation success in its postfix."""

    def __init__(self, total: int, initial: int, enabled: bool, label: str | None = None) -> None:
        self._bar = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(
                total=total,
                initial=initial,
                unit="step",
                desc=label,
                dynamic_ncols=True,
                file=sys.stderr,
                smoothing=0.05,
                leave=label == "train",
            )
        self._pending = 0

    def advance(self, steps: int = 1) -> None:
        """Count steps (the bar refreshes every 100)."""
        self._pending += steps
        if self._bar is not None and self._pending >= 100:
            self._bar.update(self._pending)
            self._pending = 0

    def show(self, **postfix) -> None:
        """Set the postfix (e.g. ``success=0.8``)."""
        if self._bar is not None:
            self._bar.set_postfix(postfix, refresh=False)

    def close(self) -> None:
        """Finish the bar."""
        if self._bar is not None:
            self._bar.update(self._pending)
            self._bar.close()
