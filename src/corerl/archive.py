"""``corerl archive``: the results of finished runs, without what only resuming them needs.

A finished run keeps its checkpoints (hundreds of MB for CoRe: the replay buffer and the stored segments), its
TensorBoard logs and its label database. None of them is read by ``corerl report``. An archive copies everything
else of every finished run (``config.json``, ``metrics.csv``, ``summary.json``, ``formal/`` with its programs and
their F_c trainings' results, videos, ``trial.log``) and a sweep's ``sweep.json``, so that a sweep's results can be
kept, shared or committed, reported from the copy, and extended: rerunning the sweep's command on the copy skips
its finished trials and runs the rest.
"""

from __future__ import annotations

import shutil
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

from corerl.errors import ConfigError

#: Names, anywhere in a run folder, that only resuming (or TensorBoard) reads.
RESUME_ONLY = frozenset({"checkpoints", "tb", ".lock"})
#: The run's videos (final policy, evaluations): left out with ``videos=False``.
MEDIA = frozenset({"videos", "eval"})
#: The label and answer databases: left out unless asked for (``--labels``), then copied consistently.
DATABASES = frozenset({"preferences.sqlite", "query_cache.sqlite"})
SUMMARY, MANIFEST = "summary.json", "sweep.json"


@dataclass
class Archived:
    """What :func:`archive` copied: the finished runs, the unfinished ones it left out, and the bytes written."""

    runs: list[str] = field(default_factory=list)
    unfinished: list[str] = field(default_factory=list)
    bytes: int = 0


def archive(sources: list[Path], out: Path, labels: bool = False, videos: bool = True) -> Archived:
    """Copy the finished runs under ``sources`` (run folders, sweep folders or folders of them) into ``out``.

    A sweep folder keeps its layout (``out/sweep.json``, ``out/<trial>/``); a run folder is copied to
    ``out/<its name>``. A run already in ``out`` is replaced. ``labels`` also copies each run's label database
    (a consistent snapshot, also of a database still being written); ``videos=False`` leaves out ``videos/`` and
    ``eval/`` (an archive to commit to a repository).

    Raises:
        ConfigError: ``out`` is one of the sources or inside one, or no finished run is found.
    """
    out = out.resolve()
    done = Archived()
    for source in (Path(s).resolve() for s in sources):
        if not source.is_dir():
            raise ConfigError(f"{source} is not a folder")
        if out == source or source in out.parents:
            raise ConfigError(f"the archive {out} must lie outside {source}")
        for run in _runs(source):
            name = run.relative_to(source.parent if run == source else source).as_posix()
            if not (run / SUMMARY).exists():
                done.unfinished.append(name)
                continue
            target = out / name
            if target.exists():
                shutil.rmtree(target)
            done.bytes += _copy(run, target, labels, RESUME_ONLY if videos else RESUME_ONLY | MEDIA)
            done.runs.append(name)
        if (source / MANIFEST).exists():
            out.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source / MANIFEST, out / MANIFEST)
            done.bytes += (out / MANIFEST).stat().st_size
    if not done.runs:
        raise ConfigError(f"no finished run (no {SUMMARY}) in {', '.join(str(s) for s in sources)}")
    return done


def _runs(source: Path) -> list[Path]:
    """Run folders: the source itself, or every folder under it with a config.json (F_c trainings excluded)."""
    if (source / "config.json").exists():
        return [source]
    found = {p.parent for p in source.rglob("config.json")}
    return sorted(r for r in found if not any(a in found for a in r.parents))


def _copy(run: Path, target: Path, labels: bool, skip: frozenset[str]) -> int:
    written = 0
    for path in sorted(run.rglob("*")):
        rel = path.relative_to(run)
        if skip & set(rel.parts) or path.is_dir():
            continue
        base = path.name.removesuffix("-wal").removesuffix("-shm").removesuffix("-journal")
        if base in DATABASES:
            if not labels or base != path.name:
                continue
            written += _snapshot(path, target / rel)
            continue
        (target / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target / rel)
        written += path.stat().st_size
    return written


def _snapshot(db: Path, target: Path) -> int:
    """A consistent copy of an SQLite database (its write-ahead log included) through SQLite's backup API."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as src, sqlite3.connect(target) as dst:
        src.backup(dst)
    return target.stat().st_size
