"""A person's answers, committed one by one as they are given (a table of the run's ``preferences.sqlite``).

The query session that asked for them turns them into labels (:class:`~corerl.preferences.PreferenceStore`) when
it ends; a run killed in the middle of a session finds them here on resume and asks only the pairs left.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path


class HumanAnswers:
    """``query_id -> answer`` (a JSON object: ``choice`` and, where given, ``scores`` or ``rating``).

    Safe to use from the page's request threads and the run's thread at once.

    Args:
        path: sqlite file (the run's ``preferences.sqlite``; created if missing).
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS human_answers (query_id TEXT PRIMARY KEY, kind TEXT, answer TEXT, at REAL)"
        )

    def add(self, query_id: str, kind: str, answer: dict) -> None:
        """Commit one answer (before this returns); a second answer to the same query is refused (KeyError)."""
        with self._lock:
            try:
                self._db.execute(
                    "INSERT INTO human_answers (query_id, kind, answer, at) VALUES (?,?,?,?)",
                    (query_id, kind, json.dumps(answer), time.time()),
                )
            except sqlite3.IntegrityError as err:
                raise KeyError(f"query {query_id} is answered already") from err

    def get(self, query_id: str) -> dict | None:
        """The answer to ``query_id``, or None."""
        with self._lock:
            row = self._db.execute("SELECT answer FROM human_answers WHERE query_id = ?", (query_id,)).fetchone()
        return None if row is None else json.loads(row[0])

    def __contains__(self, query_id: str) -> bool:
        return self.get(query_id) is not None

    def __len__(self) -> int:
        with self._lock:
            return self._db.execute("SELECT COUNT(*) FROM human_answers").fetchone()[0]

    def close(self) -> None:
        """Close the database."""
        with self._lock:
            self._db.close()
