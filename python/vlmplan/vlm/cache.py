"""A response cache for VLM queries: an embedded SQLite file, so a rerun pays for nothing twice.

Keys are :func:`key_for` hashes of everything that decides an answer (model, prompting method,
prompt, image bytes, sampling parameters); the API key and the server's address are not part of
a key. Every :meth:`ResponseCache.put` is committed at once (SQLite in WAL mode), so a run killed
at any moment loses no answer it had already received, and a rerun on the same file resumes.

One connection is shared under a lock, so a cache may be used from several threads and from an
event loop (each call is a short local transaction).
"""

from __future__ import annotations

import functools
import hashlib
import json
import sqlite3
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

#: Version of the key encoding; bump it when :func:`key_for` changes so old entries stop matching.
KEY_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS responses (
    key TEXT PRIMARY KEY,
    model TEXT NOT NULL,
    text TEXT NOT NULL,
    prompt_tokens INTEGER NOT NULL,
    completion_tokens INTEGER NOT NULL,
    created REAL NOT NULL,
    finish_reason TEXT
)
"""
#: Stored for a token count the server did not report (the columns predate unknown counts).
_UNKNOWN = -1


@functools.lru_cache(maxsize=128)
def image_digest(data: bytes) -> str:
    """sha256 (hex) of an image's bytes; remembered for the last images seen (the items of an image
    set send the same images)."""
    return hashlib.sha256(data).hexdigest()


def key_for(model: str, method: str, prompt: str, images: Sequence[bytes], params: Mapping[str, Any]) -> str:
    """The cache key (hex sha256) of one query: a canonical JSON encoding of the model, the
    prompting ``method`` label, the prompt, the sha256 of each image (order matters) and
    ``params`` (sorted keys; values must be JSON-encodable)."""
    doc = {
        "v": KEY_VERSION,
        "model": str(model),
        "method": str(method),
        "prompt": str(prompt),
        "images": [image_digest(b) for b in images],
        "params": params,
    }
    blob = json.dumps(doc, sort_keys=True, ensure_ascii=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode("ascii")).hexdigest()


@dataclass(frozen=True)
class CachedResponse:
    """One stored answer (token counts None when the server did not report them)."""

    model: str
    text: str
    prompt_tokens: int | None
    completion_tokens: int | None
    created: float
    finish_reason: str | None = None


def _count(v: Any) -> int | None:
    return None if v is None or v < 0 else int(v)


class ResponseCache:
    """SQLite-backed store of VLM answers at ``path`` (created with its directory if missing).

    Use as a context manager or call :meth:`close`. ``put`` accepts a
    :class:`vlmplan.vlm.client.Completion` or anything with ``model``, ``text``,
    ``prompt_tokens`` and ``completion_tokens`` attributes.
    """

    def __init__(self, path: str | PathLike[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        # isolation_level=None: autocommit; each statement is its own committed transaction.
        self._conn: sqlite3.Connection | None = sqlite3.connect(
            str(self.path), check_same_thread=False, isolation_level=None, timeout=30.0
        )
        try:
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=NORMAL")
            self._conn.execute(_SCHEMA)
            columns = {row[1] for row in self._conn.execute("PRAGMA table_info(responses)")}
            if "finish_reason" not in columns:  # a cache written before finish reasons were kept
                self._conn.execute("ALTER TABLE responses ADD COLUMN finish_reason TEXT")
        except BaseException:
            self._conn.close()
            self._conn = None
            raise

    def __repr__(self) -> str:
        return f"ResponseCache({str(self.path)!r})"

    def _connection(self) -> sqlite3.Connection:
        if self._conn is None:
            raise ValueError("the response cache is closed")
        return self._conn

    def get(self, key: str) -> CachedResponse | None:
        """The stored answer for ``key``, or None (also for an empty answer an older version
        stored: it is asked again)."""
        with self._lock:
            row = (
                self._connection()
                .execute(
                    "SELECT model, text, prompt_tokens, completion_tokens, created, finish_reason"
                    " FROM responses WHERE key = ?",
                    (key,),
                )
                .fetchone()
            )
        if row is None:
            return None
        model, text, pt, ct, created, finish = row
        if not str(text).strip():  # an empty answer is an error, not an answer (older caches kept some)
            return None
        return CachedResponse(model, text, _count(pt), _count(ct), created, finish)

    def put(self, key: str, completion: Any) -> None:
        """Store (or replace) the answer for ``key``; committed before this returns."""
        with self._lock:
            self._connection().execute(
                "INSERT OR REPLACE INTO responses"
                " (key, model, text, prompt_tokens, completion_tokens, created, finish_reason)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (
                    key,
                    str(completion.model),
                    str(completion.text),
                    _UNKNOWN if completion.prompt_tokens is None else int(completion.prompt_tokens),
                    _UNKNOWN if completion.completion_tokens is None else int(completion.completion_tokens),
                    time.time(),
                    getattr(completion, "finish_reason", None),
                ),
            )

    def __contains__(self, key: object) -> bool:
        with self._lock:
            row = self._connection().execute("SELECT text FROM responses WHERE key = ?", (key,)).fetchone()
        return row is not None and bool(str(row[0]).strip())  # as :meth:`get`: an empty answer is none

    def __len__(self) -> int:
        with self._lock:
            return int(self._connection().execute("SELECT COUNT(*) FROM responses").fetchone()[0])

    def close(self) -> None:
        """Close the database (idempotent)."""
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def __enter__(self) -> ResponseCache:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
