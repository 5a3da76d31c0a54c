"""The preference store D: every label (sigma^0, sigma^1, y, W^0, W^1, source, query id), persisted as it arrives.

sqlite in the run folder; a row is committed before the label is used, so a killed run loses none and a resumed
run finds them by query id instead of asking again. A query session's labels are committed in one transaction
together with the session's record (the labeler's state after it answered), so that a resumed run replaying the
session restores that state instead of asking again: its later labels are then the same as an unbroken run's.
Incomparable labels (y = 0.5) are stored too: F_p and the statistics use them, residual-reward training skips them.

A stored segment holds what the method saw (observations, actions, frames, simulator states) and, apart from it,
the ground truth an analysis compares answers with: ``progress`` where :mod:`corerl.truth` filled it in before the
pair was stored (an analysis's store: ``corerl teacher-stats --out``) or the trainer recorded it through the truth
channel (``truth``; a run's own store, for its summary's ``labels_against_truth``), and ``env_reward`` in both,
for ``corerl agreement --against scripted``.
Reading hands ground truth back only when asked (``items(truth=True)``, for analyses): the pairs a method's
modules read carry ``progress=None`` and ``env_reward=None``. Files of corerl 0.2.0, which stored ``env_reward``
with every segment as if it were part of it, load the same way.
"""

from __future__ import annotations

import dataclasses
import io
import json
import sqlite3
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from corerl import checkpoint
from corerl.types import Preference, Segment, SegmentPair

if TYPE_CHECKING:
    from corerl.truth import GroundTruth

_TRUTH = ("progress", "env_reward")  # ground truth: stored for analyses, never handed to a method


def _pack(segment: Segment) -> bytes:
    arrays = {"obs": segment.obs, "action": segment.action, "meta": np.array([segment.start, segment.episode])}
    for name in ("progress", "env_reward", "frames", "sim_states", "episode_state"):  # ground truth only if filled
        value = getattr(segment, name)
        if value is not None:
            arrays[name] = value
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _unpack(blob: bytes, truth: bool = False) -> Segment:
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        start, episode = (int(v) for v in data["meta"])
        return Segment(
            start,
            episode,
            data["obs"],
            data["action"],
            data.get("progress", None) if truth else None,
            data.get("env_reward", None) if truth else None,
            data.get("frames", None),
            data.get("sim_states", None),
            data.get("episode_state", None),
        )


def _without_truth(segment: Segment) -> Segment:
    if segment.progress is None and segment.env_reward is None:
        return segment
    return dataclasses.replace(segment, progress=None, env_reward=None)


def _weights(blob: bytes | None) -> np.ndarray | None:
    return None if blob is None else np.frombuffer(blob, dtype=np.float64).copy()


class _Store:
    """One sqlite table of labels keyed by query id, committed row by row (WAL), with an in-memory cache."""

    table = ""
    columns = ""

    def __init__(self, path: Path | str, truth: GroundTruth | None = None) -> None:
        self.path = Path(path)
        self._truth = truth
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute(
            f"CREATE TABLE IF NOT EXISTS {self.table} (seq INTEGER PRIMARY KEY AUTOINCREMENT, query_id TEXT UNIQUE, "
            f"{self.columns}, step INTEGER)"
        )
        self._db.execute("CREATE TABLE IF NOT EXISTS sessions (key TEXT PRIMARY KEY, step INTEGER, state BLOB)")
        self._cache: list | None = None

    @contextmanager
    def _transaction(self):
        self._db.execute("BEGIN")
        try:
            yield
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def _add_session(self, key: str, step: int, state: dict) -> None:
        blob = io.BytesIO()
        torch.save(checkpoint.encode(state), blob)
        self._db.execute("INSERT INTO sessions (key, step, state) VALUES (?,?,?)", (key, step, blob.getvalue()))

    def session(self, key: str) -> dict | None:
        """The record of the query session ``key`` (what its module saved with the labels), or None."""
        row = self._db.execute("SELECT state FROM sessions WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        return checkpoint.decode(torch.load(io.BytesIO(row[0]), weights_only=True))

    def __len__(self) -> int:
        return self._db.execute(f"SELECT COUNT(*) FROM {self.table}").fetchone()[0]

    def __contains__(self, query_id: str) -> bool:
        return self._db.execute(f"SELECT 1 FROM {self.table} WHERE query_id = ?", (query_id,)).fetchone() is not None

    def close(self) -> None:
        """Close the database."""
        self._db.close()

    def _pack(self, segment: Segment) -> bytes:
        """The stored blob: what the method saw, and its ground truth for analyses (recorded through ``truth``)."""
        if self._truth is not None:
            segment = self._truth.segment(segment)  # its progress and env reward
        return _pack(segment)

    @staticmethod
    def _bare(pair: SegmentPair) -> SegmentPair:
        return SegmentPair(_without_truth(pair.first), _without_truth(pair.second), pair.query_id)


class PreferenceStore(_Store):
    """Append-only store of labelled pairs.

    Args:
        path: sqlite file (created).
        truth: The run's ground-truth channel (the trainer's store): each stored segment's ``progress`` and
            ``env_reward`` are recorded through it, for analyses (never read back by the run's modules).
    """

    table = "labels"
    columns = "y REAL, source TEXT, w0 BLOB, w1 BLOB, scores TEXT, first BLOB, second BLOB"

    def add(self, pair: SegmentPair, preference: Preference, step: int = 0) -> None:
        """Persist one label (committed before this returns)."""
        self._insert(pair, preference, step)

    def add_session(self, key: str, labels: list[tuple[SegmentPair, Preference]], step: int, state: dict) -> None:
        """Persist a query session's labels and its record ``state`` in one transaction (all or nothing)."""
        with self._transaction():
            for pair, preference in labels:
                self._insert(pair, preference, step, cache=False)
            self._add_session(key, step, state)
        if self._cache is not None:
            self._cache += [(self._bare(pair), preference, step) for pair, preference in labels]

    def _insert(self, pair: SegmentPair, preference: Preference, step: int, cache: bool = True) -> None:
        w0 = None if preference.w0 is None else np.asarray(preference.w0, np.float64).tobytes()
        w1 = None if preference.w1 is None else np.asarray(preference.w1, np.float64).tobytes()
        self._db.execute(
            "INSERT INTO labels (query_id, y, source, w0, w1, scores, first, second, step) VALUES (?,?,?,?,?,?,?,?,?)",
            (
                pair.query_id,
                preference.y,
                preference.source,
                w0,
                w1,
                json.dumps(preference.scores),
                self._pack(pair.first),
                self._pack(pair.second),
                step,
            ),
        )
        if cache and self._cache is not None:
            self._cache.append((self._bare(pair), preference, step))

    def get(self, query_id: str) -> Preference | None:
        """The stored label of ``query_id``, if any."""
        row = self._db.execute(
            "SELECT y, w0, w1, source, scores FROM labels WHERE query_id = ?", (query_id,)
        ).fetchone()
        if row is None:
            return None
        scores = json.loads(row[4])
        return Preference(
            row[0],
            _weights(row[1]),
            _weights(row[2]),
            row[3],
            None if scores is None else (tuple(scores[0]), tuple(scores[1])),
        )

    def items(self, upto: int | None = None, truth: bool = False) -> list[tuple[SegmentPair, Preference]]:
        """Labelled pairs in arrival order (loaded once, then kept in memory), without ground truth.

        ``upto``: only labels obtained at training steps <= upto (a resumed run that replays a session must not
        train on labels its killed predecessor obtained later). ``truth``: for analyses only, the segments with the
        ground truth stored with them (``progress``, ``env_reward``; None where none was), read afresh.
        """
        if truth:
            return [(pair, pref) for pair, pref, step in self._load(True) if upto is None or step <= upto]
        if self._cache is None:
            self._cache = self._load(False)
        return [(pair, pref) for pair, pref, step in self._cache if upto is None or step <= upto]

    def _load(self, truth: bool) -> list[tuple[SegmentPair, Preference, int]]:
        rows = self._db.execute(
            "SELECT query_id, y, w0, w1, source, scores, first, second, step FROM labels ORDER BY seq"
        ).fetchall()
        out = []
        for qid, y, w0, w1, source, scores, first, second, step in rows:
            scores = json.loads(scores)
            pref = Preference(
                y,
                _weights(w0),
                _weights(w1),
                source,
                None if scores is None else (tuple(scores[0]), tuple(scores[1])),
            )
            out.append((SegmentPair(_unpack(first, truth), _unpack(second, truth), qid), pref, step))
        return out

    def counts(self) -> dict[str, int]:
        """Labels by kind: total, comparable, no_preference."""
        total = len(self)
        no_pref = self._db.execute("SELECT COUNT(*) FROM labels WHERE y = 0.5").fetchone()[0]
        return {"labels": total, "comparable": total - no_pref, "no_preference": no_pref}


class RatingStore(_Store):
    """Append-only store of absolute ratings of single segments (ERL-VLM), persisted as they arrive.

    Args:
        path: sqlite file (created; may be the preference store's file, the tables differ).
    """

    table = "ratings"
    columns = "rating INTEGER, source TEXT, segment BLOB"

    def add(self, query_id: str, segment: Segment, rating: int, source: str, step: int = 0) -> None:
        """Persist one rating (committed before this returns)."""
        self._insert(query_id, segment, rating, source, step)
        if self._cache is not None:
            self._cache.append((_without_truth(segment), int(rating), step))

    def add_session(self, key: str, ratings: list[tuple[str, Segment, int, str]], step: int, state: dict) -> None:
        """Persist a rating session's ``(query_id, segment, rating, source)`` and its record in one transaction."""
        with self._transaction():
            for query_id, segment, rating, source in ratings:
                self._insert(query_id, segment, rating, source, step)
            self._add_session(key, step, state)
        if self._cache is not None:
            self._cache += [(_without_truth(segment), int(rating), step) for _, segment, rating, _ in ratings]

    def _insert(self, query_id: str, segment: Segment, rating: int, source: str, step: int) -> None:
        self._db.execute(
            "INSERT INTO ratings (query_id, rating, source, segment, step) VALUES (?,?,?,?,?)",
            (query_id, int(rating), source, self._pack(segment), step),
        )

    def items(self, upto: int | None = None) -> list[tuple[Segment, int]]:
        """``(segment, rating)`` in arrival order, without ground truth; ``upto`` as :meth:`PreferenceStore.items`."""
        if self._cache is None:
            rows = self._db.execute("SELECT segment, rating, step FROM ratings ORDER BY seq").fetchall()
            self._cache = [(_unpack(blob), int(rating), int(step)) for blob, rating, step in rows]
        return [(seg, rating) for seg, rating, step in self._cache if upto is None or step <= upto]

    def counts(self, classes: int) -> dict[str, int]:
        """Ratings in all and per class."""
        per = dict(self._db.execute("SELECT rating, COUNT(*) FROM ratings GROUP BY rating").fetchall())
        return {"labels": len(self), **{f"rating_{c}": int(per.get(c, 0)) for c in range(classes)}}
