"""sqlite query cache: identical requests (model, parameters, messages with image bytes) are answered from disk."""

from __future__ import annotations

import hashlib
import json
import sqlite3
import threading
from pathlib import Path

from corerl.errors import ConfigError

CACHE_MODES = ("use", "replay", "off")


def request_key(model: str, messages: list[dict], params: dict) -> str:
    """Hash of everything that determines an answer (image bytes are inside the data URLs)."""
    blob = json.dumps({"model": model, "messages": messages, "params": params}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


class QueryCache:
    """Stores ``key -> {"texts": [...], "usage": {...}}``; safe to share between runs and threads.

    Args:
        path: sqlite file (created).
        mode: ``use`` reads and writes, ``replay`` only reads, ``off`` neither.
    """

    def __init__(self, path: Path | str, mode: str = "use") -> None:
        if mode not in CACHE_MODES:
            raise ConfigError(f"cache mode must be one of {', '.join(CACHE_MODES)}, got {mode!r}")
        self.mode = mode
        self.path = Path(path)
        self.hits = 0
        self.misses = 0
        self._lock = threading.Lock()
        self._db: sqlite3.Connection | None = None
        if mode != "off":
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("CREATE TABLE IF NOT EXISTS answers (key TEXT PRIMARY KEY, model TEXT, answer TEXT)")

    def get(self, key: str) -> dict | None:
        """The cached answer, or None (counted as a hit or a miss)."""
        if self._db is None:
            return None
        with self._lock:
            row = self._db.execute("SELECT answer FROM answers WHERE key = ?", (key,)).fetchone()
            if row is None:
                self.misses += 1
                return None
            self.hits += 1
            return json.loads(row[0])

    def put(self, key: str, model: str, answer: dict) -> None:
        """Store an answer (no-op in replay and off modes)."""
        if self._db is None or self.mode != "use":
            return
        with self._lock:
            self._db.execute("INSERT OR REPLACE INTO answers VALUES (?, ?, ?)", (key, model, json.dumps(answer)))

    def close(self) -> None:
        """Close the database."""
        if self._db is not None:
            self._db.close()
            self._db = None
