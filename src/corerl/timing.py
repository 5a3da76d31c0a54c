"""Where a run's wall time goes (``summary.json``'s ``wall_split_s``)."""

from __future__ import annotations

import contextlib
import time


class WallSplit:
    """Where a run's wall time goes: seconds per part of the loop, nested parts not counted twice.

    Parts: ``env`` (physics steps), ``render`` (frames and simulator states stored per step), ``reward`` (module
    rewards of new transitions), ``update`` (SAC), ``<module> events`` (query sessions, reward learning and
    refinements), ``relabel``, ``evaluation``, ``checkpoint`` (writing the run's state) and ``initial search`` (the
    task-completion search before training, F_c's candidate trainings included). Kept in checkpoints, so a resumed
    run's split covers the whole run.
    """

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._open: list[list] = []

    @contextlib.contextmanager
    def __call__(self, part: str):
        frame = [part, time.perf_counter(), 0.0]  # part, start, time of the parts nested in it
        self._open.append(frame)
        try:
            yield
        finally:
            self._open.pop()
            total = time.perf_counter() - frame[1]
            self.seconds[part] = self.seconds.get(part, 0.0) + total - frame[2]
            if self._open:
                self._open[-1][2] += total

    def split(self, wall_s: float) -> dict[str, float]:
        """Seconds per part, largest first, and ``other`` (the rest of ``wall_s``: logging, checkpoints, ...)."""
        parts = dict(sorted(self.seconds.items(), key=lambda kv: -kv[1]))
        parts["other"] = max(wall_s - sum(parts.values()), 0.0)
        return {k: round(v, 2) for k, v in parts.items()}

    def state_dict(self) -> dict:
        """The seconds so far, the open parts' time up to now included (a checkpoint inside the initial search)."""
        seconds = dict(self.seconds)
        now, inner = time.perf_counter(), 0.0
        for part, start, nested in reversed(self._open):
            total = now - start
            seconds[part] = seconds.get(part, 0.0) + total - nested - inner
            inner = total
        return seconds

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
        self.seconds = {k: float(v) for k, v in state.items()}
