"""On-disk cache of LLM responses, so a run can be replayed offline bit for bit.

The key is the sha256 of the canonical JSON of (cache format version, model, API kind, messages,
sampling parameters). It does not include the endpoint URL or the API key: the same model behind
another URL (a proxy, a local mirror) shares entries, and no secret ever reaches the disk.

Storage is one SQLite file, `responses.sqlite`, in the cache directory: `cache_dir` if given, else
`$SMART_HELP_LLM_CACHE`, else `$SMART_HELP_CACHE/llm/`, else `~/.cache/smart-help-bench/llm/`.
SQLite (WAL mode, a busy timeout) keeps concurrent writers safe (`benchmark run --jobs N`), and the
file can be copied to another machine to replay a run there. The first response stored for a key
wins; later writes of the same key are ignored, so replays never drift.
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import time
from pathlib import Path
from typing import Any

CACHE_VERSION = 1
CACHE_FILE = "responses.sqlite"


def default_cache_dir() -> Path:
    if os.environ.get("SMART_HELP_LLM_CACHE"):
        return Path(os.environ["SMART_HELP_LLM_CACHE"]).expanduser()
    root = os.environ.get("SMART_HELP_CACHE") or "~/.cache/smart-help-bench"
    return Path(root).expanduser() / "llm"


def request_key(
    model: str, api: str, messages: list[dict[str, str]], params: dict[str, Any]
) -> str:
    """The cache key of one request (endpoint- and key-independent)."""
    payload = {
        "version": CACHE_VERSION,
        "model": model,
        "api": api,
        "messages": messages,
        "params": {k: v for k, v in sorted(params.items()) if v is not None},
    }
    text = json.dumps(payload, sort_keys=True, ensure_ascii=False, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


class ResponseCache:
    """Key -> response text, in `directory/responses.sqlite` (opened lazily, per process)."""

    def __init__(self, directory: str | os.PathLike[str] | None = None):
        self.directory = Path(directory).expanduser() if directory else default_cache_dir()
        self.path = self.directory / CACHE_FILE
        self._db: sqlite3.Connection | None = None

    def _conn(self) -> sqlite3.Connection:
        if self._db is None:
            try:
                self.directory.mkdir(parents=True, exist_ok=True)
                db = sqlite3.connect(self.path, timeout=60.0, isolation_level=None)
                db.execute("PRAGMA journal_mode=WAL")
                db.execute(
                    "CREATE TABLE IF NOT EXISTS responses (key TEXT PRIMARY KEY, model TEXT NOT "
                    "NULL, request TEXT NOT NULL, response TEXT NOT NULL, created REAL NOT NULL)"
                )
            except (OSError, sqlite3.OperationalError):
                if not self.path.exists():
                    raise
                # A cache copied read-only (e.g. shipped with results): replay from it as is.
                db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, isolation_level=None)
            self._db = db
        return self._db

    def get(self, key: str) -> str | None:
        if self._db is None and not self.path.exists():
            return None  # a read never creates the file (offline replays stay read-only)
        row = (
            self._conn().execute("SELECT response FROM responses WHERE key = ?", (key,)).fetchone()
        )
        return None if row is None else str(row[0])

    def put(self, key: str, model: str, request: dict[str, Any], response: str) -> None:
        self._conn().execute(
            "INSERT OR IGNORE INTO responses VALUES (?, ?, ?, ?, ?)",
            (key, model, json.dumps(request, sort_keys=True), response, time.time()),
        )

    def __len__(self) -> int:
        if self._db is None and not self.path.exists():
            return 0
        return int(self._conn().execute("SELECT COUNT(*) FROM responses").fetchone()[0])

    def close(self) -> None:
        if self._db is not None:
            self._db.close()
            self._db = None

    def __getstate__(self) -> dict[str, Any]:  # a connection cannot cross processes
        return {**self.__dict__, "_db": None}
