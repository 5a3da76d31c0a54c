"""``corerl sweep``: run a grid of trials into one folder, resumably, and show how far it is."""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from corerl.config import to_json
from corerl.errors import ConfigError
from corerl.provenance import provenance
from corerl.sweep.engines import FAILED, Engine, LocalEngine, RayEngine, interrupt_on_sigterm
from corerl.sweep.grid import Grid, Trial, check_existing, trials

MANIFEST = "sweep.json"
"""The sweep folder's manifest: the grid, every trial's name and coordinates, and each invocation's engine and
provenance record (:func:`corerl.provenance.provenance`: command, corerl version, git commit, versions, machine)."""


@dataclass(frozen=True)
class Resources:
    """How trials are placed: engine, cluster address, CPUs and GPUs per trial, concurrency cap."""

    engine: str = "ray"
    address: str | None = None
    cpus_per_trial: float = 1.0
    gpus_per_trial: float = 0.0
    max_concurrent: int | None = None


def trial_state(folder: Path, steps: int) -> tuple[str, int]:
    """``("done" | "failed" | "started" | "queued", steps done)`` of a trial folder, read off its files."""
    if (folder / "summary.json").exists():
        return "done", steps
    if (folder / FAILED).exists():
        return "failed", _last_step(folder)
    if (folder / "checkpoints").exists() or (folder / "metrics.csv").exists():
        return "started", _last_step(folder)
    return "queued", 0


def _last_step(folder: Path) -> int:
    path = folder / "metrics.csv"
    if not path.exists():
        return 0
    lines = path.read_text().strip().splitlines()
    try:
        return int(lines[-1].split(",", 1)[0]) if len(lines) > 1 else 0
    except ValueError:
        return 0


def _search_steps(folder: Path) -> int:
    """Env steps a trial's reward search has trained its candidates for so far (each candidate's run folder under
    ``formal/fc``), the work of an F_c search that the trial's own steps do not show."""
    root = folder / "formal" / "fc"
    return sum(_last_step(c) for c in root.iterdir() if c.is_dir()) if root.is_dir() else 0


def _write_manifest(out: Path, grid: Grid, plan: list[Trial], command: str, resources: Resources) -> None:
    path = out / MANIFEST
    manifest = json.loads(path.read_text()) if path.exists() else {"created": time.strftime("%Y-%m-%dT%H:%M:%S")}
    manifest["grid"] = grid.to_dict()
    manifest["trials"] = [{"name": t.name, **t.coordinates} for t in plan]
    record = provenance(command)  # command, time, corerl version, git commit and state, library versions, machine
    manifest.setdefault("invocations", []).append({**record, "engine": resources.__dict__})
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=2))
    tmp.replace(path)


def plan_sweep(grid: Grid, out: Path, resources: Resources, torch_threads: int | None = None) -> list[Trial]:
    """Every trial of ``grid`` with its config checked, and every existing trial folder in ``out`` checked to hold
    the same config (a rerun continues, never mixes). All before any work; raises ConfigError."""
    if resources.engine == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise ConfigError(
                "--engine ray needs Ray, which is not installed: pip install 'corerl[sweep]', "
                "or run the trials on this machine with --engine local"
            )
    elif resources.address:
        raise ConfigError("--address joins a Ray cluster; it needs --engine ray")
    if resources.cpus_per_trial <= 0 or resources.gpus_per_trial < 0:
        raise ConfigError("--cpus-per-trial must be > 0 and --gpus-per-trial >= 0")
    if resources.engine == "local" and resources.gpus_per_trial > 0:
        raise ConfigError("--gpus-per-trial needs --engine ray (the local engine places CPUs only)")
    defaults = {
        "progress_bar": False,
        "torch_threads": torch_threads or max(1, int(resources.cpus_per_trial)),
    }
    if resources.gpus_per_trial > 0:
        defaults["device"] = "cuda"
    plan = trials(grid, defaults)
    for trial in plan:
        check_existing(trial, out / trial.name)
    return plan


def _duration(seconds: float) -> str:
    if seconds >= 5400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.0f} min" if seconds >= 90 else f"{seconds:.0f} s"


RATE_WINDOW_S = 3600.0
"""The ETA's rate is the work done over the status lines of about the last hour (all of them, early on)."""


class _Progress:
    """The status line: trials done / running / failed / queued, steps of each running trial, ETA.

    Work is env steps: each trial's own and its reward search's (its F_c candidates' training, 40 % more for a CoRe
    trial at 100k). The ETA is the work left over the rate of about the last hour; the rate counts only work that
    moved forward (a resumed trial redoes the steps after its checkpoint, and a cleared one its search). A search yet
    to run is taken to be as long as those of the trials of its method and steps already training; while a trial
    yet to train has no such peer, whether and how long it searches is not known, and the ETA reads "≥".
    """

    def __init__(self, out: Path, plan: list[Trial], clock: Callable[[], float] = time.time) -> None:
        self.out, self.plan, self.clock = out, plan, clock
        self.seen: dict[str, tuple[str, int, int]] = {}
        self.seen = self._states()
        self.advanced = 0  # env steps trained since the start, each counted once
        self.samples: deque[tuple[float, int]] = deque([(clock(), 0)])

    def _states(self) -> dict[str, tuple[str, int, int]]:
        """Each trial's state, its own steps and its search's env steps, read off its folder (a done trial's once)."""
        return {
            t.name: self.seen[t.name]
            if self.seen.get(t.name, ("",))[0] == "done"
            else (*trial_state(self.out / t.name, t.config.steps), _search_steps(self.out / t.name))
            for t in self.plan
        }

    def _advance(self, states: dict[str, tuple[str, int, int]]) -> None:
        for name, (_, step, search) in states.items():
            _, step_then, search_then = self.seen[name]
            self.advanced += max(0, step - step_then) + max(0, search - search_then)
        self.seen = states

    def _left(self, states: dict[str, tuple[str, int, int]]) -> tuple[int, bool]:
        """Env steps left, and whether every trial's search left is counted in them."""
        searched: dict[tuple[str, int], list[int]] = {}  # a trial training past step 0 has had its whole search
        for trial in self.plan:
            _, step, search = states[trial.name]
            if step > 0:
                searched.setdefault((trial.config.method, trial.config.steps), []).append(search)
        left, counted = 0, True
        for trial in self.plan:
            state, step, search = states[trial.name]
            if state in ("done", "failed"):  # a failed trial is not run again unless asked
                continue
            left += trial.config.steps - step
            peers = searched.get((trial.config.method, trial.config.steps), []) if step == 0 else [search]
            if peers:
                left += max(0, round(sum(peers) / len(peers)) - search)
            else:
                counted = False
        return left, counted

    def line(self, running: set[str]) -> str:
        states = self._states()
        counts = {"done": 0, "failed": 0, "running": 0, "queued": 0}
        shown = []
        for trial in self.plan:
            state, step, search = states[trial.name]
            state = "running" if trial.name in running and state != "done" else state
            counts["queued" if state == "started" else state] += 1
            if state == "running":
                searching = (
                    f" (reward search: its candidates trained {search:,} env steps)" if search and not step else ""
                )
                shown.append(f"{trial.name} {step:,}/{trial.config.steps:,}{searching}")
        now = self.clock()
        self._advance(states)
        left, counted = self._left(states)
        while len(self.samples) > 1 and now - self.samples[1][0] >= RATE_WINDOW_S:
            self.samples.popleft()
        then, advanced_then = self.samples[0]
        self.samples.append((now, self.advanced))
        rate = (self.advanced - advanced_then) / (now - then) if now > then else 0.0
        eta = "-" if rate <= 0 or not left else ("" if counted else "≥ ") + _duration(left / rate)
        text = (
            f"[{time.strftime('%H:%M:%S')}] sweep {self.out}: {counts['done']}/{len(self.plan)} done, "
            f"{counts['running']} running, {counts['failed']} failed, {counts['queued']} queued; ETA {eta}"
        )
        return text + "".join(f"\n    {s}" for s in shown)


def run_sweep(
    grid: Grid,
    out: Path,
    resources: Resources,
    command: str = "",
    torch_threads: int | None = None,
    retry_failed: bool = False,
    status_every: float = 30.0,
    write: Callable[[str], None] | None = None,
    archive_to: Path | None = None,
    archive_videos: bool = False,
) -> dict[str, int]:
    """Run every trial of ``grid`` not yet done into ``out``; returns the counts ``{"done", "failed", "ran"}``.

    Finished trials are skipped, started ones continue from their checkpoints, failed ones are skipped unless
    ``retry_failed``. A trial that fails is recorded (``failed.json``) while the others go on. SIGTERM stops the
    sweep as Ctrl-C does (``KeyboardInterrupt``): the running trials are stopped, none is recorded as failed, and
    the same command resumes them. ``archive_to``: each trial is copied there as it finishes (as ``corerl archive``
    does, videos only with ``archive_videos``), with the manifest; finished trials not yet there are copied first.
    """
    write = write or (lambda text: print(text, file=sys.stderr, flush=True))
    plan = plan_sweep(grid, out, resources, torch_threads)
    keep = None if archive_to is None else _Archiver(out, Path(archive_to), archive_videos, write)
    out.mkdir(parents=True, exist_ok=True)
    _write_manifest(out, grid, plan, command, resources)
    if keep is not None:
        keep.catch_up(plan)
    todo = []
    for trial in plan:
        folder = out / trial.name
        state, _ = trial_state(folder, trial.config.steps)
        if state == "failed" and retry_failed:
            (folder / FAILED).unlink()
            state = "started"
        if state in ("started", "queued"):
            todo.append(trial)
    progress = _Progress(out, plan)
    if not todo:
        write(progress.line(set()) + "\n  nothing to run" + ("" if retry_failed else _failed_hint(out, plan)))
        return _counts(out, plan, ran=0)
    engine: Engine = (
        LocalEngine(max(1, resources.max_concurrent or int((os.cpu_count() or 1) // resources.cpus_per_trial) or 1))
        if resources.engine == "local"
        else RayEngine(resources.address, resources.cpus_per_trial, resources.gpus_per_trial, resources.max_concurrent)
    )
    write(f"sweep {out}: {len(plan)} trials, {len(todo)} to run, {engine.slots} at a time ({resources.engine})")
    running: dict = {}
    last, submitted, interrupted = 0.0, 0, False
    try:
        with interrupt_on_sigterm(KeyboardInterrupt):
            while todo or running:
                while todo and len(running) < engine.slots:
                    trial = todo.pop(0)
                    running[engine.submit(str(out / trial.name), to_json(trial.config), command)] = trial
                    submitted += 1
                for handle in engine.wait(list(running), timeout=max(0.5, min(status_every, 5.0))):
                    trial, result = running.pop(handle), engine.result(handle)
                    _finished(trial, result, out, write)
                    if keep is not None and result["status"] in ("done", "failed"):
                        keep.copy(trial.name)
                if time.time() - last >= status_every:
                    write(progress.line({t.name for t in running.values()}))
                    last = time.time()
    except KeyboardInterrupt:
        interrupted = True
        write(f"sweep {out}: interrupted; stopping {len(running)} running trials, none recorded as failed")
        raise
    finally:
        engine.shutdown(interrupted)
    write(progress.line(set()) + _failed_hint(out, plan))
    return _counts(out, plan, ran=submitted)


class _Archiver:
    """Copies finished trials of sweep ``out`` into ``target`` (without checkpoints, TensorBoard logs and label
    databases), and the manifest beside them."""

    def __init__(self, out: Path, target: Path, videos: bool, write: Callable[[str], None]) -> None:
        a, b = out.resolve(), target.resolve()
        if a == b or a in b.parents or b in a.parents:
            raise ConfigError(f"--archive {target} and the sweep folder {out} must not lie inside one another")
        if target.exists() and not target.is_dir():
            raise ConfigError(f"--archive {target} is not a folder")
        self.out, self.target, self.videos, self.write = out, target, videos, write

    def catch_up(self, plan: list[Trial]) -> None:
        for trial in plan:
            state = trial_state(self.out / trial.name, trial.config.steps)[0]
            copied = {"done": "summary.json", "failed": FAILED}.get(state)
            if copied and not (self.target / trial.name / copied).exists():
                self.copy(trial.name)

    def copy(self, name: str) -> None:
        """Archive trial ``name`` (a failed one keeps its settings, error, log and curve, as ``corerl archive``
        does); a copy that fails is one line, and the sweep goes on (a rerun copies it then)."""
        from corerl.archive import archive

        try:
            self.target.mkdir(parents=True, exist_ok=True)
            archive([self.out / name], self.target, videos=self.videos)
            shutil.copy2(self.out / MANIFEST, self.target / MANIFEST)
        except (OSError, ConfigError) as err:
            self.write(f"  trial {name} not archived: {err} (a rerun of the command copies it)")
            return
        self.write(f"  trial {name} archived in {self.target}")


def _finished(trial: Trial, result: dict, out: Path, write: Callable[[str], None]) -> None:
    if result["status"] == "done":
        write(f"  trial {trial.name} done in {_duration(result['seconds'])}")
        return
    if result["status"] == "busy":
        write(f"  trial {trial.name} not run: {result['error']} (not recorded as failed)")
        return
    if result["status"] == "interrupted":
        write(f"  trial {trial.name} {result['error']}: not recorded as failed; the same command resumes it")
        return
    folder = out / trial.name
    if not (folder / FAILED).exists():  # the worker died (killed, out of memory) before it could record it
        (folder / FAILED).write_text(json.dumps({"error": result["error"]}, indent=2))
    write(f"  trial {trial.name} failed: {result['error']}")


def _failed_hint(out: Path, plan: list[Trial]) -> str:
    failed = [t.name for t in plan if trial_state(out / t.name, t.config.steps)[0] == "failed"]
    if not failed:
        return ""
    return f"\n  failed: {', '.join(failed)} (errors in their {FAILED}; rerun with --retry-failed)"


def _counts(out: Path, plan: list[Trial], ran: int) -> dict[str, int]:
    states = [trial_state(out / t.name, t.config.steps)[0] for t in plan]
    return {"done": states.count("done"), "failed": states.count("failed"), "ran": ran, "trials": len(plan)}
