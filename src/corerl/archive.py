"""``corerl archive``: the results of finished runs, without what only resuming them needs.

A finished run keeps its checkpoints (hundreds of MB for CoRe: the replay buffer and the stored segments), its
TensorBoard logs and its label database. None of them is read by ``corerl report``. An archive copies everything
else of every finished run (``config.json``, ``metrics.csv``, ``summary.json``, ``formal/`` with its programs and
their F_c trainings' results, videos, ``trial.log``), the error record of every failed trial, and every sweep's
``sweep.json``, so that a sweep's results can be kept, shared or committed, reported from the copy, and extended:
rerunning the sweep's command on the copy skips its finished trials and runs the rest.
"""

from __future__ import annotations

import contextlib
import shutil
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

from corerl.errors import ConfigError
from corerl.sweep.engines import FAILED, LOG
from corerl.sweep.runner import MANIFEST

#: Names, anywhere in a run folder, that only resuming (or TensorBoard, or ``wandb sync``) reads.
RESUME_ONLY = frozenset({"checkpoints", "tb", "wandb", ".lock"})
#: The label and answer databases: left out unless asked for (``labels=True``), then copied consistently.
DATABASES = frozenset({"preferences.sqlite", "query_cache.sqlite"})
#: What is kept of a failed trial: its settings, its error, its log and its curve so far.
FAILED_KEPT = ("config.json", FAILED, LOG, "metrics.csv")
SUMMARY = "summary.json"


@dataclass
class Archived:
    """What :func:`archive` copied (finished and failed runs, by their names in the archive), what it left out
    (unfinished runs), and the bytes written."""

    runs: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    unfinished: list[str] = field(default_factory=list)
    bytes: int = 0


def archive(sources: list[Path], out: Path, labels: bool = False, videos: bool = True) -> Archived:
    """Copy the finished runs under ``sources`` (run folders, sweep folders or folders of them) into ``out``.

    A run folder given is copied to ``out/<its name>``; the runs under a folder given keep their paths below it,
    and so do its sweeps' ``sweep.json``. A run already in ``out`` is replaced. A failed trial keeps only its
    settings, error, log and curve (so the copy still reports it as failed). ``labels`` also copies each run's
    label and answer databases (a consistent snapshot, also of a database still being written); ``videos=False``
    leaves out every ``.mp4`` (an archive to commit to a repository).

    Everything is checked before anything is copied.

    Raises:
        ConfigError: A source is not a folder, ``out`` is not a folder, a source and ``out`` (or two sources) lie
            inside one another, two runs would land on one name, or no finished or failed run is found.
    """
    plan, done = _plan(sources, Path(out).resolve())
    for source, target, failed in plan:
        if source.name == MANIFEST:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
            done.bytes += target.stat().st_size
            continue
        staging = target.with_name(f".{target.name}.archiving")
        shutil.rmtree(staging, ignore_errors=True)
        done.bytes += _copy(source, staging, labels, videos, FAILED_KEPT if failed else None)
        if target.exists():
            shutil.rmtree(target)
        staging.rename(target)
    return done


def _plan(sources: list[Path], out: Path) -> tuple[list[tuple[Path, Path, bool]], Archived]:
    """``[(source path, target path, failed)]`` for every run and manifest, after every check."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"the archive {out} is a file, not a folder")
    roots = [Path(s).resolve() for s in sources]
    for root in roots:
        if not root.is_dir():
            raise ConfigError(f"{root} is not a folder")
        if root == out or _inside(out, root) or _inside(root, out):
            raise ConfigError(f"the archive {out} and the source {root} must not lie inside one another")
    for a in roots:
        for b in roots:
            if a != b and _inside(a, b):
                raise ConfigError(f"the source {a} lies inside the source {b}: give one of them")
    if len(set(roots)) != len(roots):
        raise ConfigError("a source is given twice")
    plan, done, targets = [], Archived(), {}
    for root in roots:
        base = root.parent if (root / "config.json").exists() else root
        for manifest in sorted(root.rglob(MANIFEST)) if base == root else []:
            plan.append((manifest, _claim(targets, out / manifest.relative_to(base), manifest), False))
        for run in _runs(root):
            name = run.relative_to(base).as_posix()
            if (run / SUMMARY).exists() or (run / FAILED).exists():
                failed = not (run / SUMMARY).exists()
                plan.append((run, _claim(targets, out / name, run), failed))
                (done.failed if failed else done.runs).append(name)
            else:
                done.unfinished.append(name)
    if not done.runs and not done.failed:
        raise ConfigError(f"no finished run (no {SUMMARY}) or failed one in {', '.join(str(s) for s in sources)}")
    return plan, done


def _inside(path: Path, folder: Path) -> bool:
    return folder in path.parents


def _claim(targets: dict[Path, Path], target: Path, source: Path) -> Path:
    if target in targets:
        raise ConfigError(f"{targets[target]} and {source} would both be archived as {target}")
    targets[target] = source
    return target


def _runs(root: Path) -> list[Path]:
    """Run folders: the root itself, or every folder under it with a config.json, never one inside another run
    (a run's F_c trainings, ``formal/fc/*``, belong to it)."""
    if (root / "config.json").exists():
        return [root]
    found = {p.parent for p in root.rglob("config.json") if not _in_fc(p.relative_to(root).parts)}
    return sorted(r for r in found if not any(a in found for a in r.parents))


def _in_fc(parts: tuple[str, ...]) -> bool:
    return any(a == "formal" and b == "fc" for a, b in zip(parts, parts[1:], strict=False))


def _copy(run: Path, target: Path, labels: bool, videos: bool, only: tuple[str, ...] | None) -> int:
    written = 0
    for path in sorted(run.rglob("*")):
        rel = path.relative_to(run)
        if path.is_dir() or RESUME_ONLY & set(rel.parts) or (not videos and path.suffix == ".mp4"):
            continue
        if only is not None and rel.as_posix() not in only:
            continue
        base = path.name.removesuffix("-wal").removesuffix("-shm").removesuffix("-journal")
        if base in DATABASES:
            if labels and base == path.name:
                written += _snapshot(path, target / rel)
            continue
        (target / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target / rel)
        written += path.stat().st_size
    target.mkdir(parents=True, exist_ok=True)
    return written


def _snapshot(db: Path, target: Path) -> int:
    """A consistent copy of an SQLite database (its write-ahead log included) through SQLite's backup API."""
    target.parent.mkdir(parents=True, exist_ok=True)
    source = sqlite3.connect(f"{db.as_uri()}?mode=ro", uri=True)
    with contextlib.closing(source), contextlib.closing(sqlite3.connect(target)) as copy:
        source.backup(copy)
    return target.stat().st_size
