"""An OpenAI-compatible chat-completions client (``POST /v1/chat/completions``), the API that vLLM,
SGLang, Ollama, LM Studio and OpenAI serve.

* :class:`AsyncVLMClient` — one pooled ``httpx.AsyncClient``; :meth:`~AsyncVLMClient.complete_many`
  keeps up to ``concurrency`` queries in flight. The transport is httpx-aiohttp's
  ``AiohttpTransport`` when that package is installed (httpx's own async transport loses most of
  its throughput at high concurrency), else httpx's default; pass ``transport=`` to override.
  Proxies are not read from the environment (pass a transport that uses one).
* :class:`VLMClient` — the same, synchronously, for scripts (an event loop in a private thread).
* Requests use the configured temperature (0 by default) and ``max_tokens``; images go as base64
  data URLs (PNG or JPEG, detected from their bytes); :attr:`Query.json_colours` adds a
  ``response_format`` JSON schema that only admits the colours shown (vLLM and OpenAI honour it).
* Retries: 408, 409, 429, 5xx, timeouts and connection errors (a body cut off mid-way included)
  are retried up to ``max_retries`` times with capped exponential backoff and full jitter; a
  ``retry-after-ms`` header (milliseconds, as OpenAI sends it) or else a ``Retry-After`` header
  (seconds or an HTTP date) replaces the backoff, capped at ``backoff_cap``. Other 4xx and bad
  response bodies are not retried. ``timeout`` bounds each attempt as a whole.
* Errors: :meth:`AsyncVLMClient.complete` *raises* a :class:`VLMError` once retries are spent (its
  ``kind``, ``status`` and ``attempts`` say what happened); :meth:`AsyncVLMClient.complete_many`
  never raises for a single query — its result list holds the :class:`VLMError` instance in that
  query's place (like ``asyncio.gather(return_exceptions=True)``).
* Identical queries in flight at once are sent once: the later ones wait for the first one's answer
  (``Completion.shared``), so an answer several items need (``context``'s description of an image
  set) is paid for once.
* A response without ``usage`` gives ``prompt_tokens``/``completion_tokens`` of None (unknown), not 0;
  so does a count that is not one (NaN, infinite, negative, fractional, a string): the answer is kept.
* Bad bodies are :class:`VLMBadResponse` errors (not retried), never answers and never crashes: not
  JSON (malformed, truncated, nested too deep, bad gzip/deflate bytes), not a chat completion, an
  empty or whitespace-only answer (so it is not cached and a rerun asks again), or a body larger
  than ``max_response_bytes`` (default :data:`DEFAULT_MAX_RESPONSE_BYTES`, 8 MiB, counted after
  decompression; reading stops there).
* ``base_url`` is checked when the configuration is made: it must be an ``http(s)://`` URL with a
  host and a port in 1..65535 (:class:`~vlmplan.errors.SettingsError` otherwise).
* The API key is read from the environment variable ``api_key_env`` when the client is built and is
  sent as ``Authorization: Bearer``; it is never logged, shown in a repr, or part of a cache key.
"""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import email.utils
import functools
import json
import logging
import math
import os
import random
import re
import threading
import time
from collections.abc import Callable, Coroutine, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import httpx

from ..errors import (
    SettingsError,
    VLMBadResponse,
    VLMConnectionError,
    VLMError,
    VLMHTTPError,
    VLMQueryError,
    VLMTimeout,
)
from .cache import ResponseCache, key_for

logger = logging.getLogger(__name__)

#: Defaults of :class:`ClientConfig`.
DEFAULT_API_KEY_ENV = "OPENAI_API_KEY"
DEFAULT_TIMEOUT_S = 60.0
DEFAULT_MAX_RETRIES = 5
DEFAULT_BACKOFF_BASE_S = 0.5
DEFAULT_BACKOFF_CAP_S = 20.0
DEFAULT_CONCURRENCY = 16
DEFAULT_MAX_TOKENS = 512
DEFAULT_TEMPERATURE = 0.0
#: The largest response body read (bytes, after decompression); a larger one is a bad response.
DEFAULT_MAX_RESPONSE_BYTES = 8 * 1024 * 1024
#: Timeout of :meth:`AsyncVLMClient.health` (one attempt, no retries).
HEALTH_TIMEOUT_S = 10.0
#: HTTP statuses that are retried (besides every 5xx).
RETRY_STATUSES = frozenset({408, 409, 429})
#: The ``method`` part of cache keys for plain chat completions.
DEFAULT_METHOD = "chat"

_JSON_HEADERS = {"Content-Type": "application/json"}
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"
_BODY_EXCERPT = 300


# ---------------------------------------------------------------------------------- data types


@dataclass(frozen=True)
class ClientConfig:
    """Where and how to query. ``api_key_env`` names the environment variable holding the key
    (unset or empty: no ``Authorization`` header, as local servers need none)."""

    base_url: str
    model: str
    api_key_env: str = DEFAULT_API_KEY_ENV
    timeout: float = DEFAULT_TIMEOUT_S
    max_retries: int = DEFAULT_MAX_RETRIES
    backoff_base: float = DEFAULT_BACKOFF_BASE_S
    backoff_cap: float = DEFAULT_BACKOFF_CAP_S
    concurrency: int = DEFAULT_CONCURRENCY
    max_tokens: int = DEFAULT_MAX_TOKENS
    temperature: float = DEFAULT_TEMPERATURE
    #: Sent as the request's ``seed`` when set (servers that support it sample reproducibly).
    seed: int | None = None
    #: The largest response body read (bytes, after decompression): a larger one is a
    #: :class:`VLMBadResponse` (a runaway answer must not exhaust memory).
    max_response_bytes: int = DEFAULT_MAX_RESPONSE_BYTES

    def __post_init__(self) -> None:
        if not self.base_url:
            raise SettingsError("base_url is empty")
        _check_base_url(self.base_url, self.api_root)
        if not self.model:
            raise SettingsError("model is empty")
        if not (self.timeout > 0 and math.isfinite(self.timeout)):
            raise SettingsError(f"timeout must be a positive number of seconds, got {self.timeout}")
        if self.max_retries < 0:
            raise SettingsError(f"max_retries must be >= 0, got {self.max_retries}")
        if self.backoff_base < 0 or self.backoff_cap < 0:
            raise SettingsError("backoff_base and backoff_cap must be >= 0")
        if self.concurrency < 1:
            raise SettingsError(f"concurrency must be >= 1, got {self.concurrency}")
        if self.max_tokens < 1:
            raise SettingsError(f"max_tokens must be >= 1, got {self.max_tokens}")
        if not (self.temperature >= 0 and math.isfinite(self.temperature)):
            raise SettingsError(f"temperature must be a number >= 0, got {self.temperature}")
        if isinstance(self.max_response_bytes, bool) or not (
            isinstance(self.max_response_bytes, int) and self.max_response_bytes >= 1
        ):
            raise SettingsError(f"max_response_bytes must be a positive integer, got {self.max_response_bytes!r}")

    @property
    def api_root(self) -> str:
        """``base_url`` without a trailing ``/`` or ``/v1``; paths are joined as ``/v1/...``."""
        root = self.base_url.rstrip("/")
        return root[:-3] if root.endswith("/v1") else root

    @property
    def host(self) -> str:
        """The server's ``host[:port]`` (no scheme, path, user or password), for run manifests."""
        return httpx.URL(self.api_root).netloc.decode("ascii", "replace").rpartition("@")[2]


#: URL schemes ``base_url`` may have (``batch``: the placeholder of a run over batch files).
_URL_SCHEMES = ("http", "https", "batch")


def _check_base_url(base_url: str, api_root: str) -> None:
    """A :class:`SettingsError` naming ``base_url`` unless it is a URL requests can be sent to."""
    try:
        url = httpx.URL(api_root)
    except (httpx.InvalidURL, ValueError, TypeError) as e:
        raise SettingsError(f"base_url {base_url!r} is not a valid URL ({e})") from None
    if url.scheme not in _URL_SCHEMES:
        raise SettingsError(
            f"base_url {base_url!r} must start with http:// or https:// (e.g. http://127.0.0.1:8000/v1)"
        )
    if not url.host:
        raise SettingsError(f"base_url {base_url!r} has no host (e.g. http://127.0.0.1:8000/v1)")
    if url.port is not None and not 1 <= url.port <= 65535:
        raise SettingsError(f"base_url {base_url!r} has port {url.port}; a port is 1..65535")


def image_mime(data: bytes) -> str:
    """``image/png`` or ``image/jpeg`` from the leading bytes; :class:`VLMQueryError` otherwise."""
    if data.startswith(_PNG_MAGIC):
        return "image/png"
    if data.startswith(_JPEG_MAGIC):
        return "image/jpeg"
    raise VLMQueryError(f"an image must be PNG or JPEG bytes (starts with {bytes(data[:8])!r})")


def colour_schema(colours: Sequence[str]) -> dict[str, Any]:
    """The JSON schema of an answer that scores ``colours`` and names one of them as best."""
    cs = [str(c) for c in colours]
    return {
        "type": "object",
        "properties": {
            "scores": {"type": "object", "properties": {c: {"type": "number"} for c in cs}},
            "best": {"enum": cs},
        },
        "required": ["best"],
    }


@functools.lru_cache(maxsize=64)
def data_url(data: bytes) -> str:
    """An image as a base64 ``data:`` URL; remembered for the last images seen (the items of an
    image set send the same images)."""
    return f"data:{image_mime(data)};base64,{base64.b64encode(data).decode('ascii')}"


@dataclass(frozen=True)
class Query:
    """One chat request: a user ``prompt`` with ``images`` (PNG or JPEG bytes, in order), an
    optional ``system`` prompt, and ``json_colours`` to constrain the answer to JSON naming one of
    those colours. ``method`` labels the prompting method in the cache key only."""

    prompt: str
    images: Sequence[bytes] = ()
    system: str | None = None
    json_colours: Sequence[str] | None = None
    method: str = DEFAULT_METHOD

    def __post_init__(self) -> None:
        object.__setattr__(self, "images", tuple(bytes(b) for b in self.images))
        for b in self.images:
            image_mime(b)
        if self.json_colours is not None:
            cs = tuple(str(c) for c in self.json_colours)
            if not cs:
                raise VLMQueryError("json_colours is empty")
            object.__setattr__(self, "json_colours", cs)

    def messages(self) -> list[dict[str, Any]]:
        """The OpenAI ``messages`` list."""
        out: list[dict[str, Any]] = []
        if self.system is not None:
            out.append({"role": "system", "content": self.system})
        content: list[dict[str, Any]] = [{"type": "text", "text": self.prompt}]
        for b in self.images:
            content.append({"type": "image_url", "image_url": {"url": data_url(b)}})
        out.append({"role": "user", "content": content})
        return out

    def response_format(self) -> dict[str, Any] | None:
        if self.json_colours is None:
            return None
        return {
            "type": "json_schema",
            "json_schema": {"name": "colour_scores", "schema": colour_schema(self.json_colours), "strict": False},
        }


@dataclass(frozen=True)
class Completion:
    """A model's answer. ``latency_s`` is the wall time of the successful attempt (0 from the
    cache); ``attempts`` counts the HTTP attempts made (0 from the cache or when ``shared``: the
    answer of an identical query in flight at the same time). Tokens are None when the server sent
    no ``usage``. ``started_at``/``ended_at`` are Unix times of the first attempt's start and the
    answer's arrival (0 from the cache)."""

    text: str
    prompt_tokens: int | None
    completion_tokens: int | None
    latency_s: float
    attempts: int
    cached: bool
    model: str
    finish_reason: str | None = None
    shared: bool = False
    started_at: float = 0.0
    ended_at: float = 0.0

    @classmethod
    def from_cache(cls, hit: Any) -> Completion:
        """The answer a cache entry holds (no attempt made, nothing billed)."""
        return cls(
            text=hit.text,
            prompt_tokens=hit.prompt_tokens,
            completion_tokens=hit.completion_tokens,
            latency_s=0.0,
            attempts=0,
            cached=True,
            model=hit.model,
            finish_reason=hit.finish_reason,
        )

    @property
    def billed(self) -> bool:
        """Whether this answer was paid for by this request (not a cache hit, not shared)."""
        return not self.cached and not self.shared

    @property
    def retries(self) -> int:
        return max(0, self.attempts - 1)


@dataclass
class Usage:
    """Running totals of one client. Tokens count answers received from the server (not cache
    hits, not shared answers); ``requests`` counts HTTP attempts, ``retries`` the attempts after a
    first one, ``usage_unknown`` answers without ``usage``; ``in_flight`` is the number of HTTP
    attempts under way now."""

    prompt_tokens: int = 0
    completion_tokens: int = 0
    requests: int = 0
    retries: int = 0
    cache_hits: int = 0
    shared: int = 0
    completed: int = 0
    failed: int = 0
    usage_unknown: int = 0
    in_flight: int = 0


Result = Completion | VLMError
T = TypeVar("T")


def default_transport(base_url: str | None = None) -> httpx.AsyncBaseTransport:
    """httpx-aiohttp's ``AiohttpTransport`` if installed, else ``httpx.AsyncHTTPTransport``. For a
    plain ``http://`` ``base_url`` the certificate store is not loaded (no TLS is spoken there; it
    costs tens of milliseconds at start)."""
    limits = httpx.Limits(max_connections=None, max_keepalive_connections=None)
    verify = not (base_url or "").lower().startswith("http://")
    try:
        from httpx_aiohttp import AiohttpTransport
    except ImportError:
        return httpx.AsyncHTTPTransport(limits=limits, trust_env=False, verify=verify)
    return AiohttpTransport(limits=limits, trust_env=False, verify=verify)


def retry_after_seconds(value: str | None, now: float | None = None) -> float | None:
    """A ``Retry-After`` header value (delta seconds or an HTTP date) in seconds from now, or None
    when absent or unreadable. Never negative."""
    if value is None:
        return None
    value = value.strip()
    try:
        secs = float(value)
    except ValueError:
        try:
            when = email.utils.parsedate_to_datetime(value)
        except (TypeError, ValueError, IndexError):
            return None
        if when is None:
            return None
        secs = when.timestamp() - (time.time() if now is None else now)
    if not math.isfinite(secs):
        return None
    return max(0.0, secs)


def retry_delay(headers: Any) -> float | None:
    """The delay a response asks for before a retry: ``retry-after-ms`` (milliseconds, OpenAI's
    header) if readable, else ``Retry-After``; None when neither says."""
    ms = headers.get("retry-after-ms")
    if ms is not None:
        try:
            v = float(ms) / 1000.0
        except ValueError:
            v = math.nan
        if math.isfinite(v):
            return max(0.0, v)
    return retry_after_seconds(headers.get("Retry-After"))


_SSL_REPR = re.compile(r"\s*ssl:<[^>]*>")


def _too_large(limit: int, detail: str) -> str:
    return f"the response body is larger than max_response_bytes ({limit} bytes; {detail})"


def _transport_message(e: BaseException) -> str:
    """A connection error as one short line (aiohttp's messages carry an SSLContext repr)."""
    text = _SSL_REPR.sub("", str(e)).strip() or type(e).__name__
    return f"{type(e).__name__}: {text}"


def request_body(config: ClientConfig, query: Query) -> dict[str, Any]:
    """The JSON body of ``query`` under ``config`` (what goes to ``/v1/chat/completions``, and
    the ``body`` of a Batch API line)."""
    body: dict[str, Any] = {
        "model": config.model,
        "messages": query.messages(),
        "temperature": config.temperature,
        "max_tokens": config.max_tokens,
    }
    if config.seed is not None:
        body["seed"] = int(config.seed)
    rf = query.response_format()
    if rf is not None:
        body["response_format"] = rf
    return body


def query_params(config: ClientConfig, query: Query) -> dict[str, Any]:
    """The parameters besides model, prompt and images that decide an answer (cache keys)."""
    params: dict[str, Any] = {
        "system": query.system,
        "json_colours": list(query.json_colours) if query.json_colours else None,
        "temperature": config.temperature,
        "max_tokens": config.max_tokens,
    }
    if config.seed is not None:  # absent when unset: keys of runs without a seed stay as they were
        params["seed"] = int(config.seed)
    return params


def cache_key(config: ClientConfig, query: Query) -> str:
    """The :func:`~vlmplan.vlm.cache.key_for` key of ``query`` under ``config``."""
    return key_for(config.model, query.method, query.prompt, query.images, query_params(config, query))


def _token_count(v: Any) -> int | None:
    """A ``usage`` count as the server sent it, or None (unknown) when it is not a count: absent,
    not a number, NaN or infinite, negative or fractional."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    if isinstance(v, float) and not (math.isfinite(v) and v.is_integer()):
        return None
    return int(v) if v >= 0 else None


def parse_completion(raw: bytes | Any, default_model: str, latency_s: float = 0.0) -> Completion:
    """A chat-completion body (bytes, or the parsed JSON object) as a :class:`Completion`
    (``attempts`` 0, to be filled in); :class:`VLMBadResponse` when it is not one, or when its
    answer is empty (whitespace only): an empty answer is an error, not an answer."""
    if isinstance(raw, (bytes, bytearray)):
        try:
            doc = json.loads(raw)
        except (ValueError, RecursionError) as e:
            why = "nested too deep" if isinstance(e, RecursionError) else "malformed or truncated"
            raise VLMBadResponse(
                f"the response body is not JSON ({why}): {bytes(raw[:_BODY_EXCERPT]).decode('utf-8', 'replace')!r}"
            ) from e
    else:
        doc = raw
    try:
        choices = doc["choices"]
        if not choices:
            raise VLMBadResponse("the response has no choices")
        choice = choices[0]
        text = choice["message"]["content"]
        if not isinstance(text, str):
            raise VLMBadResponse(f"the message content is not a string: {str(text)[:_BODY_EXCERPT]!r}")
        usage = doc.get("usage")
        pt = ct = None
        if isinstance(usage, dict):
            pt = _token_count(usage.get("prompt_tokens"))
            ct = _token_count(usage.get("completion_tokens"))
        finish = choice.get("finish_reason")
        model = str(doc.get("model") or default_model)
        if not text.strip():
            hint = " (max_tokens was spent before any answer)" if finish == "length" else ""
            raise VLMBadResponse(f"the answer is empty: {text[:40]!r}, finish_reason {finish!r}{hint}")
    except VLMBadResponse:
        raise
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, RecursionError) as e:
        excerpt = raw[:_BODY_EXCERPT] if isinstance(raw, (bytes, bytearray)) else str(raw)[:_BODY_EXCERPT]
        raise VLMBadResponse(f"not a chat completion: {excerpt!r}") from e
    return Completion(
        text=text,
        prompt_tokens=pt,
        completion_tokens=ct,
        latency_s=latency_s,
        attempts=0,
        cached=False,
        model=model,
        finish_reason=str(finish) if finish is not None else None,
    )


# ------------------------------------------------------------------------------------- client


class AsyncVLMClient:
    """An asynchronous OpenAI-compatible client; use ``async with``.

    ``cache``: a :class:`ResponseCache` (not closed by the client). ``transport``: an
    ``httpx.AsyncBaseTransport`` (default: :func:`default_transport`). ``rng``: the jitter source
    (a seeded :class:`random.Random` makes backoff reproducible).
    """

    def __init__(
        self,
        config: ClientConfig,
        cache: ResponseCache | None = None,
        transport: httpx.AsyncBaseTransport | None = None,
        rng: random.Random | None = None,
    ) -> None:
        self.config = config
        self.cache = cache
        self.usage = Usage()
        self._rng = rng if rng is not None else random.Random()
        key = os.environ.get(config.api_key_env) if config.api_key_env else None
        headers = {"Accept": "application/json"}
        if key:
            headers["Authorization"] = f"Bearer {key}"
        del key
        self._http = httpx.AsyncClient(
            base_url=config.api_root,
            headers=headers,
            transport=transport if transport is not None else default_transport(config.base_url),
            timeout=httpx.Timeout(config.timeout),
            trust_env=False,
        )
        self._closed = False
        # an absolute URL object: httpx does not parse and merge the path again for every request
        self._chat_url = httpx.URL(f"{config.api_root}/v1/chat/completions")
        self._pending: dict[str, asyncio.Future[Completion]] = {}
        self._slots: asyncio.Semaphore | None = None

    def __repr__(self) -> str:
        c = self.config
        return (
            f"AsyncVLMClient(base_url={c.base_url!r}, model={c.model!r}, "
            f"api_key_env={c.api_key_env!r}, cache={self.cache!r})"
        )

    @property
    def has_api_key(self) -> bool:
        """Whether an API key was found in the environment."""
        return "Authorization" in self._http.headers

    async def aclose(self) -> None:
        if not self._closed:
            self._closed = True
            await self._http.aclose()

    async def __aenter__(self) -> AsyncVLMClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    # ---------------------------------------------------------------- health
    async def health(self) -> list[str]:
        """Check that the server answers ``GET /v1/models`` and serves the configured model;
        return the served model ids. Raises :class:`VLMError` (or a subclass) with a clear
        message otherwise. One attempt, at most :data:`HEALTH_TIMEOUT_S`."""
        url = f"{self.config.api_root}/v1/models"
        timeout = min(self.config.timeout, HEALTH_TIMEOUT_S)
        try:
            resp = await asyncio.wait_for(self._http.get("/v1/models", timeout=timeout), timeout)
        except (asyncio.TimeoutError, httpx.TimeoutException) as e:
            raise VLMTimeout(f"health check: {url} did not answer within {timeout:g} s") from e
        except httpx.TransportError as e:
            raise VLMConnectionError(f"health check: cannot reach {url}: {_transport_message(e)}") from e
        except httpx.DecodingError as e:
            raise VLMBadResponse(f"health check: GET {url}: the body cannot be decoded: {e}") from e
        except httpx.HTTPError as e:
            raise VLMConnectionError(f"health check: GET {url} failed: {_transport_message(e)}") from e
        if resp.status_code != 200:
            hint = ""
            if resp.status_code in (401, 403):
                hint = f" (is the API key in ${self.config.api_key_env} right?)" if self.config.api_key_env else ""
            elif resp.status_code == 404:
                hint = " (a gateway without /v1/models? pass --no-health-check)"
            raise VLMHTTPError(
                f"health check: GET {url} answered HTTP {resp.status_code}{hint}: {resp.text[:_BODY_EXCERPT]!r}",
                resp.status_code,
            )
        try:
            ids = [str(m["id"]) for m in resp.json()["data"]]
        except (ValueError, KeyError, TypeError, RecursionError) as e:
            raise VLMBadResponse(
                f"health check: GET {url} is not an OpenAI model list: {resp.text[:_BODY_EXCERPT]!r}"
            ) from e
        if self.config.model not in ids:
            raise VLMError(f"health check: {url} does not serve model {self.config.model!r}; it serves {ids}")
        return ids

    # ---------------------------------------------------------------- requests
    def cache_key(self, query: Query) -> str:
        """The :func:`~vlmplan.vlm.cache.key_for` key of ``query`` under this configuration."""
        return cache_key(self.config, query)

    def request_body(self, query: Query) -> dict[str, Any]:
        """The JSON body sent for ``query``."""
        return request_body(self.config, query)

    def _backoff(self, retry: int, retry_after: float | None) -> float:
        cap = self.config.backoff_cap
        if retry_after is not None:
            return min(cap, retry_after)
        return self._rng.uniform(0.0, min(cap, self.config.backoff_base * (2.0**retry)))

    async def _attempt(self, body: bytes) -> Completion:
        """One HTTP attempt; raises a VLMError. ``attempts`` is filled in by the caller."""
        t0 = time.perf_counter()
        timeout = self.config.timeout
        limit = self.config.max_response_bytes

        async def go() -> tuple[httpx.Response, bytes]:
            async with self._http.stream("POST", self._chat_url, content=body, headers=_JSON_HEADERS) as r:
                failed = r.status_code >= 300  # only an excerpt of an error's body is needed
                cap = min(limit, 4 * _BODY_EXCERPT) if failed else limit
                declared = r.headers.get("content-length", "")
                if not failed and declared.isdigit() and int(declared) > limit:
                    raise VLMBadResponse(_too_large(limit, f"Content-Length {declared}"))
                chunks, size = [], 0
                async for chunk in r.aiter_bytes():  # decoded: a gzip bomb is capped too
                    chunks.append(chunk)
                    size += len(chunk)
                    if size > cap:
                        if failed:
                            break
                        raise VLMBadResponse(_too_large(limit, "reading stopped there"))
                return r, b"".join(chunks)

        self.usage.in_flight += 1
        try:
            resp, raw = await asyncio.wait_for(go(), timeout)
        except (asyncio.TimeoutError, httpx.TimeoutException) as e:
            raise VLMTimeout(f"no complete answer within {timeout:g} s") from e
        except httpx.TransportError as e:
            raise VLMConnectionError(f"connection failed: {_transport_message(e)}") from e
        except httpx.DecodingError as e:  # bad gzip/deflate/brotli bytes: the body is unreadable
            raise VLMBadResponse(f"the response body cannot be decoded (its Content-Encoding): {e}") from e
        except httpx.HTTPError as e:
            raise VLMConnectionError(f"request failed: {_transport_message(e)}") from e
        finally:
            self.usage.in_flight -= 1
        latency = time.perf_counter() - t0
        if resp.status_code >= 300:
            err = VLMHTTPError(
                f"HTTP {resp.status_code} from {resp.request.url}: {raw[:_BODY_EXCERPT].decode('utf-8', 'replace')!r}",
                resp.status_code,
            )
            err.retry_after = retry_delay(resp.headers)  # type: ignore[attr-defined]
            raise err
        return parse_completion(raw, self.config.model, latency)

    @staticmethod
    def _retryable(err: VLMError) -> bool:
        if isinstance(err, VLMHTTPError):
            status = err.status or 0
            return status in RETRY_STATUSES or 500 <= status < 600
        if isinstance(err, (VLMBadResponse, VLMQueryError)):
            return False
        return True  # timeouts and connection errors

    async def complete(self, query: Query) -> Completion:
        """Answer ``query`` (from the cache if it holds it; from an identical query already in
        flight if there is one); raises :class:`VLMError` once the retries are spent (its
        ``attempts`` says how many were made). At most ``concurrency`` queries are sent at once
        (:attr:`slots`), however many callers there are."""
        if self._closed:
            raise VLMError("the client is closed")
        key = self.cache_key(query)
        if self.cache is not None:
            hit = self.cache.get(key)
            if hit is not None:
                self.usage.cache_hits += 1
                self.usage.completed += 1
                return Completion.from_cache(hit)
        while (pending := self._pending.get(key)) is not None:
            try:
                done = await asyncio.shield(pending)  # a failure of the first is this one's too
            except asyncio.CancelledError:
                task = asyncio.current_task()
                cancelling = getattr(task, "cancelling", None)
                if pending.cancelled() and cancelling is not None and not cancelling():
                    continue  # the first sender was cancelled, not this one: send it ourselves
                raise
            self.usage.shared += 1
            self.usage.completed += 1
            return dataclasses.replace(done, attempts=0, shared=True, latency_s=0.0)
        fut: asyncio.Future[Completion] = asyncio.get_running_loop().create_future()
        self._pending[key] = fut
        try:
            body = json.dumps(self.request_body(query), separators=(",", ":")).encode("utf-8")  # before a slot
            async with self.slots:
                done = await self._send(body)
            if self.cache is not None:  # stored before the answer is returned: a kill loses nothing
                self.cache.put(key, done)
        except VLMError as e:
            fut.set_exception(e)
            fut.exception()  # retrieved here: waiters get it too, and no "never retrieved" warning
            raise
        except BaseException:
            fut.cancel()
            raise
        else:
            fut.set_result(done)
            return done
        finally:
            del self._pending[key]

    async def _send(self, body: bytes) -> Completion:
        attempts = 0
        started = time.time()
        while True:
            attempts += 1
            self.usage.requests += 1
            if attempts > 1:
                self.usage.retries += 1
            try:
                done = await self._attempt(body)
            except VLMError as err:
                err.attempts = attempts
                if attempts > self.config.max_retries or not self._retryable(err):
                    self.usage.failed += 1
                    raise
                delay = self._backoff(attempts - 1, getattr(err, "retry_after", None))
                logger.info("VLM attempt %d failed (%s); retrying in %.2f s", attempts, err, delay)
                await asyncio.sleep(delay)
                continue
            done = dataclasses.replace(done, attempts=attempts, started_at=started, ended_at=time.time())
            if done.prompt_tokens is None or done.completion_tokens is None:
                self.usage.usage_unknown += 1
            self.usage.prompt_tokens += done.prompt_tokens or 0
            self.usage.completion_tokens += done.completion_tokens or 0
            self.usage.completed += 1
            return done

    async def complete_many(
        self, queries: Sequence[Query], on_result: Callable[[int, Result], Any] | None = None
    ) -> list[Result]:
        """Answer ``queries`` with up to ``concurrency`` in flight; results in input order. A
        query that fails is *returned* as its :class:`VLMError` (the batch never raises for one
        query). ``on_result(index, result)`` is called as each finishes (an exception it raises
        does propagate and cancels the rest)."""
        results: list[Result | None] = [None] * len(queries)

        async def one(i: int, q: Query) -> None:
            try:
                r: Result = await self.complete(q)
            except VLMError as err:
                r = err
            results[i] = r
            if on_result is not None:
                on_result(i, r)

        tasks = [asyncio.ensure_future(one(i, q)) for i, q in enumerate(queries)]
        try:
            await asyncio.gather(*tasks)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        return results  # type: ignore[return-value]

    @property
    def slots(self) -> asyncio.Semaphore:
        """The client's in-flight limit (``concurrency``): every query sent (retries and their
        backoff included) holds one, whoever calls :meth:`complete`; cache hits and answers shared
        with an identical query in flight take none."""
        if self._slots is None:
            self._slots = asyncio.Semaphore(self.config.concurrency)
        return self._slots


class VLMClient:
    """A synchronous wrapper of :class:`AsyncVLMClient` for scripts: an event loop runs in a
    private daemon thread and keeps one pooled connection set across calls. Use ``with`` or call
    :meth:`close`."""

    def __init__(
        self,
        config: ClientConfig,
        cache: ResponseCache | None = None,
        transport: httpx.AsyncBaseTransport | None = None,
        rng: random.Random | None = None,
    ) -> None:
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="vlmplan-vlm-client", daemon=True)
        self._thread.start()
        self._closed = False

        async def make() -> AsyncVLMClient:
            return AsyncVLMClient(config, cache=cache, transport=transport, rng=rng)

        try:
            self._client = self._run(make())
        except BaseException:
            self._stop_loop()
            raise

    def __repr__(self) -> str:
        return "VLMClient(" + repr(self._client)[len("AsyncVLMClient(") :]

    @property
    def config(self) -> ClientConfig:
        return self._client.config

    @property
    def usage(self) -> Usage:
        return self._client.usage

    @property
    def async_client(self) -> AsyncVLMClient:
        """The asynchronous client; only to be used on :attr:`loop` (through :meth:`run`)."""
        return self._client

    @property
    def loop(self) -> asyncio.AbstractEventLoop:
        """The event loop of the client's thread."""
        return self._loop

    def run(self, coro: Coroutine[Any, Any, T]) -> T:
        """Runs a coroutine on the client's loop and waits for it. Ctrl-C (KeyboardInterrupt)
        cancels it, waits for it to unwind, and is raised again."""
        fut = asyncio.run_coroutine_threadsafe(coro, self._loop)
        try:
            return fut.result()
        except KeyboardInterrupt:
            fut.cancel()
            try:
                fut.result(timeout=10.0)
            except BaseException:  # cancelled, as asked: the interrupt is what matters
                pass
            raise

    _run = run

    def health(self) -> list[str]:
        return self._run(self._client.health())

    def complete(self, query: Query) -> Completion:
        return self._run(self._client.complete(query))

    def complete_many(
        self, queries: Sequence[Query], on_result: Callable[[int, Result], Any] | None = None
    ) -> list[Result]:
        """As :meth:`AsyncVLMClient.complete_many`; ``on_result`` runs in the client's thread."""
        return self._run(self._client.complete_many(queries, on_result))

    def _stop_loop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join()
        self._loop.run_until_complete(self._loop.shutdown_asyncgens())
        self._loop.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._run(self._client.aclose())
        finally:
            self._stop_loop()

    def __enter__(self) -> VLMClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = [
    "ClientConfig",
    "Query",
    "Completion",
    "Usage",
    "Result",
    "AsyncVLMClient",
    "VLMClient",
    "VLMError",
    "VLMQueryError",
    "VLMConnectionError",
    "VLMHTTPError",
    "VLMTimeout",
    "VLMBadResponse",
    "colour_schema",
    "image_mime",
    "retry_after_seconds",
    "retry_delay",
    "request_body",
    "query_params",
    "cache_key",
    "parse_completion",
    "default_transport",
    "RETRY_STATUSES",
    "HEALTH_TIMEOUT_S",
]
