"""Batch files: the OpenAI Batch API's JSONL formats, which vLLM's offline runner reads and
writes too (``python -m vllm.entrypoints.openai.run_batch -i requests.jsonl -o output.jsonl``).

* A request line: ``{"custom_id", "method": "POST", "url": "/v1/chat/completions", "body"}``;
  ``body`` is exactly what :class:`~vlmplan.vlm.client.AsyncVLMClient` would POST, and
  ``custom_id`` is ``"vlmplan-"`` + the query's cache key (:func:`~vlmplan.vlm.client.cache_key`),
  so an answer finds its query again whatever order the output comes back in (a request several
  items need is written once).
* An output line: ``{"id", "custom_id", "response": {"status_code", "request_id", "body"},
  "error"}`` (a ``response`` that is the chat completion itself is read too); a non-200 status or
  an ``error`` is a failed request (an item error), never an answer.

:class:`BatchBackend` answers queries from batch outputs (and the response cache), and writes every
query it cannot answer to a request file (raising :class:`BatchPending` for it), so
``vlmplan eval --write-batch`` and ``--read-batch`` run the same code as an HTTP run.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import SettingsError, VLMError, VLMHTTPError
from .cache import ResponseCache
from .client import ClientConfig, Completion, Query, cache_key, parse_completion, request_body

#: The endpoint every request line names.
BATCH_URL = "/v1/chat/completions"
CUSTOM_ID_PREFIX = "vlmplan-"


class BatchPending(Exception):
    """A query with no answer yet: written to the request file (``written``), or missing from
    the batch outputs read (``written`` False)."""

    def __init__(self, custom_id: str, written: bool) -> None:
        super().__init__(custom_id)
        self.custom_id, self.written = custom_id, written


def custom_id(config: ClientConfig, query: Query) -> str:
    return CUSTOM_ID_PREFIX + cache_key(config, query)


def request_line(config: ClientConfig, query: Query) -> dict[str, Any]:
    """One Batch API request line for ``query``."""
    return {
        "custom_id": custom_id(config, query),
        "method": "POST",
        "url": BATCH_URL,
        "body": request_body(config, query),
    }


def _output_result(d: Any, where: str, default_model: str) -> tuple[str, Completion | VLMError]:
    if not isinstance(d, dict) or not isinstance(d.get("custom_id"), str):
        raise SettingsError(f"{where}: not a batch output line (no custom_id)")
    cid = d["custom_id"]
    err = d.get("error")
    resp = d.get("response")
    if err:
        msg = err.get("message") if isinstance(err, dict) else str(err)
        code = err.get("code") if isinstance(err, dict) else None
        status = resp.get("status_code") if isinstance(resp, dict) else None
        text = f"the batch reported an error{f' ({code})' if code else ''}: {msg}"
        return cid, VLMHTTPError(text, int(status)) if isinstance(status, int) else VLMError(text)
    if not isinstance(resp, dict):
        return cid, VLMError("the batch output line has neither a response nor an error")
    if "choices" in resp and "body" not in resp:  # a runner that writes the completion itself
        resp = {"status_code": 200, "body": resp}
    status = resp.get("status_code")
    body = resp.get("body")
    if status != 200:
        return cid, VLMHTTPError(
            f"HTTP {status} in the batch output: {json.dumps(body)[:300]}",
            int(status) if isinstance(status, int) else 0,
        )
    try:
        return cid, parse_completion(body, default_model)
    except VLMError as e:
        return cid, e


def read_batch_outputs(paths: Sequence[str | Path], default_model: str) -> dict[str, Completion | VLMError]:
    """Results by ``custom_id`` of batch output files (a later file's line replaces an earlier
    one's). A file that cannot be read or a line that is not an output line is a
    :class:`SettingsError` naming it."""
    out: dict[str, Completion | VLMError] = {}
    for path in paths:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as e:
            raise SettingsError(f"cannot read batch output {p}: {e.strerror}") from None
        for n, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
            except json.JSONDecodeError as e:
                raise SettingsError(f"{p} line {n}: not valid JSON ({e.msg})") from None
            cid, res = _output_result(d, f"{p} line {n}", default_model)
            out[cid] = res
    return out


class BatchBackend:
    """Answers queries from batch outputs (``read``), then the response cache; writes every other
    query once to the request file ``write`` and raises :class:`BatchPending` for it (without
    ``write``: :class:`BatchPending` with ``written`` False). Answers read are put in the cache.
    Counters: ``written``, ``answered``, ``failed``, ``cache_hits``, ``missing``."""

    def __init__(
        self,
        config: ClientConfig,
        cache: ResponseCache | None = None,
        read: Sequence[str | Path] = (),
        write: str | Path | None = None,
    ) -> None:
        self.config, self.cache = config, cache
        self.results = read_batch_outputs(read, config.model)
        self.write_path = Path(write) if write is not None else None
        self._fh: Any = None
        self._written: set[str] = set()
        self.written = self.answered = self.failed = self.cache_hits = self.missing = 0
        if self.write_path is not None:
            try:
                self._fh = open(self.write_path, "w", encoding="utf-8")
            except OSError as e:
                raise SettingsError(f"cannot write batch requests {self.write_path}: {e.strerror}") from None

    def cache_key(self, query: Query) -> str:
        return cache_key(self.config, query)

    async def complete(self, query: Query) -> Completion:
        key = cache_key(self.config, query)
        cid = CUSTOM_ID_PREFIX + key
        res = self.results.get(cid)
        if isinstance(res, VLMError):
            self.failed += 1
            res.attempts = max(res.attempts, 1)
            raise res
        if res is not None:
            self.answered += 1
            done = Completion(
                text=res.text,
                prompt_tokens=res.prompt_tokens,
                completion_tokens=res.completion_tokens,
                latency_s=0.0,
                attempts=1,
                cached=False,
                model=res.model,
                finish_reason=res.finish_reason,
            )
            if self.cache is not None and key not in self.cache:
                self.cache.put(key, done)
            return done
        if self.cache is not None:
            hit = self.cache.get(key)
            if hit is not None:
                self.cache_hits += 1
                return Completion.from_cache(hit)
        if self._fh is None:
            self.missing += 1
            raise BatchPending(cid, written=False)
        if cid not in self._written:
            self._written.add(cid)
            self._fh.write(json.dumps(request_line(self.config, query), separators=(",", ":")) + "\n")
            self.written += 1
        raise BatchPending(cid, written=True)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    async def aclose(self) -> None:
        self.close()


__all__ = [
    "BATCH_URL",
    "BatchBackend",
    "BatchPending",
    "custom_id",
    "read_batch_outputs",
    "request_line",
]
