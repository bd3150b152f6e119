"""A scriptable OpenAI-compatible test server (speaking vLLM's JSON) on 127.0.0.1, for the VLM
client tests. Not a test module.

The server runs an aiohttp.web application on its own event loop in a background thread, on an
OS-assigned port. Each ``POST /v1/chat/completions`` takes the next behaviour from
:attr:`VLMTestServer.script` (a list consumed in order; when it is empty :attr:`default` is used):

* :class:`Ok` — a chat completion with ``text`` and the given usage (``usage=False``: none), after
  ``delay`` seconds;
* :class:`Status` — an HTTP error status, with an optional ``Retry-After`` header (and any others);
* :class:`Raw` — a 200 with an arbitrary body (malformed JSON, truncated JSON, no choices...) and
  any headers (``Content-Encoding: gzip`` over bytes that are not gzip...);
* :class:`Drop` — a 200 whose body is cut off: the connection closes before Content-Length bytes.

:attr:`VLMTestServer.respond`, when set, decides instead: ``respond(n, body)`` (``n`` counts chat
requests from 1, ``body`` is the parsed JSON) returns the behaviour — e.g. an outage after the
tenth request. It records every request (headers and JSON body), the largest number of chat
requests in flight at once and the time-weighted mean (:meth:`VLMTestServer.mean_in_flight`).
``GET /v1/models`` lists :attr:`model` (``models_status`` makes it answer that status instead).

``python tests/vlm_server.py`` measures client throughput (200 requests, 64 in flight, 100 ms
server latency) with httpx's default transport and httpx-aiohttp's, the server in a subprocess.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from aiohttp import web

HOST = "127.0.0.1"


@dataclass
class Ok:
    text: str = "The color with the highest score is red."
    prompt_tokens: int = 100
    completion_tokens: int = 10
    delay: float = 0.0
    usage: bool = True
    finish_reason: str = "stop"


@dataclass
class Status:
    status: int
    retry_after: str | None = None
    body: str = '{"error": {"message": "scripted error"}}'
    delay: float = 0.0
    headers: dict[str, str] | None = None


@dataclass
class Raw:
    body: bytes
    status: int = 200
    delay: float = 0.0
    headers: dict[str, str] | None = None


@dataclass
class Drop:
    """Send headers announcing a body of ``claimed`` bytes, write ``sent``, close."""

    sent: bytes = b'{"id": "chatcmpl-1", "object": "chat.com'
    claimed: int = 4096
    delay: float = 0.0


Behaviour = Ok | Status | Raw | Drop


@dataclass
class Recorded:
    headers: dict[str, str]
    body: Any
    time: float


@dataclass
class VLMTestServer:
    """Start with ``with VLMTestServer() as srv:``; ``srv.base_url`` is ``http://127.0.0.1:PORT/v1``.

    ``latency`` is added to every chat response (on top of a behaviour's ``delay``). A delay is
    interrupted when the server stops, so a test never waits for a sleeping handler."""

    model: str = "test-vlm"
    latency: float = 0.0
    script: list[Behaviour] = field(default_factory=list)
    default: Behaviour = field(default_factory=Ok)
    record: bool = True
    respond: Callable[[int, Any], Behaviour] | None = None
    models_status: int = 200

    def __post_init__(self) -> None:
        self.requests: list[Recorded] = []
        self.in_flight = 0
        self.max_in_flight = 0
        self.chat_count = 0
        self.port = 0
        self._area = 0.0  # integral of in_flight over time
        self._t_first: float | None = None
        self._t_change = 0.0
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._runner: web.AppRunner | None = None
        self._stop: asyncio.Event | None = None

    @property
    def base_url(self) -> str:
        return f"http://{HOST}:{self.port}/v1"

    def push(self, *behaviours: Behaviour) -> None:
        with self._lock:
            self.script.extend(behaviours)

    def reset_stats(self) -> None:
        with self._lock:
            self.requests.clear()
            self.max_in_flight = self.in_flight
            self.chat_count = 0
            self._area, self._t_first = 0.0, None

    def mean_in_flight(self) -> float:
        """Chat requests in flight, averaged over the time from the first request's arrival to the
        last change (0 before any request)."""
        with self._lock:
            if self._t_first is None or self._t_change <= self._t_first:
                return 0.0
            return self._area / (self._t_change - self._t_first)

    def span(self) -> float:
        """Seconds from the first chat request's arrival to the last response (0 before any)."""
        with self._lock:
            return 0.0 if self._t_first is None else self._t_change - self._t_first

    def _change(self, delta: int) -> None:  # under the lock
        now = time.monotonic()
        if self._t_first is None:
            self._t_first = now
        else:
            self._area += self.in_flight * (now - self._t_change)
        self._t_change = now
        self.in_flight += delta
        self.max_in_flight = max(self.max_in_flight, self.in_flight)

    # -------------------------------------------------------------- handlers
    async def _sleep(self, seconds: float) -> None:
        if seconds > 0:
            assert self._stop is not None
            try:
                await asyncio.wait_for(self._stop.wait(), seconds)
            except asyncio.TimeoutError:
                pass

    async def _models(self, request: web.Request) -> web.Response:
        if self.models_status != 200:
            return web.json_response({"error": {"message": "scripted"}}, status=self.models_status)
        return web.json_response(
            {"object": "list", "data": [{"id": self.model, "object": "model", "created": 0, "owned_by": "vllm"}]}
        )

    async def _chat(self, request: web.Request) -> web.StreamResponse:
        raw = await request.read()
        body = None
        if self.record or self.respond is not None:
            try:
                body = json.loads(raw)
            except ValueError:
                body = None
        with self._lock:
            self._change(+1)
            self.chat_count += 1
            n = self.chat_count
            if self.record:
                self.requests.append(Recorded(dict(request.headers), body, time.monotonic()))
            if self.respond is not None:
                beh = self.respond(n, body)
            else:
                beh = self.script.pop(0) if self.script else self.default
        try:
            await self._sleep(self.latency + beh.delay)
            if isinstance(beh, Ok):
                doc = {
                    "id": f"chatcmpl-{n}",
                    "object": "chat.completion",
                    "created": int(time.time()),
                    "model": self.model,
                    "choices": [
                        {
                            "index": 0,
                            "message": {"role": "assistant", "content": beh.text, "tool_calls": []},
                            "logprobs": None,
                            "finish_reason": beh.finish_reason,
                            "stop_reason": None,
                        }
                    ],
                    "usage": {
                        "prompt_tokens": beh.prompt_tokens,
                        "completion_tokens": beh.completion_tokens,
                        "total_tokens": beh.prompt_tokens + beh.completion_tokens,
                    },
                    "prompt_logprobs": None,
                }
                if not beh.usage:
                    del doc["usage"]
                return web.json_response(doc)
            if isinstance(beh, Status):
                headers = dict(beh.headers or {})
                if beh.retry_after is not None:
                    headers["Retry-After"] = beh.retry_after
                return web.Response(status=beh.status, text=beh.body, headers=headers, content_type="application/json")
            if isinstance(beh, Raw):
                return web.Response(
                    status=beh.status, body=beh.body, content_type="application/json", headers=beh.headers
                )
            if isinstance(beh, Drop):
                resp = web.StreamResponse(
                    status=200, headers={"Content-Type": "application/json", "Content-Length": str(beh.claimed)}
                )
                await resp.prepare(request)
                await resp.write(beh.sent)
                assert request.transport is not None
                request.transport.close()
                return resp
            raise AssertionError(f"unknown behaviour {beh!r}")
        finally:
            with self._lock:
                self._change(-1)

    # -------------------------------------------------------------- lifecycle
    def _serve(self, ready: threading.Event, errors: list[BaseException]) -> None:
        loop = self._loop
        assert loop is not None
        asyncio.set_event_loop(loop)

        async def start() -> None:
            self._stop = asyncio.Event()
            app = web.Application()
            app.router.add_get("/v1/models", self._models)
            app.router.add_post("/v1/chat/completions", self._chat)
            self._runner = web.AppRunner(app, access_log=None, handle_signals=False, shutdown_timeout=1.0)
            await self._runner.setup()
            site = web.TCPSite(self._runner, HOST, 0, backlog=1024)
            await site.start()
            self.port = self._runner.addresses[0][1]

        try:
            loop.run_until_complete(start())
        except BaseException as e:  # pragma: no cover - reported to start()
            errors.append(e)
            ready.set()
            loop.close()
            return
        ready.set()
        loop.run_forever()
        loop.run_until_complete(loop.shutdown_asyncgens())
        loop.close()

    def start(self) -> VLMTestServer:
        self._loop = asyncio.new_event_loop()
        ready = threading.Event()
        errors: list[BaseException] = []
        self._thread = threading.Thread(target=self._serve, args=(ready, errors), name="vlm-test-server", daemon=True)
        self._thread.start()
        if not ready.wait(10.0):
            raise RuntimeError("the test server did not start within 10 s")
        if errors:
            self._thread.join()
            raise errors[0]
        return self

    def stop(self) -> None:
        loop, thread = self._loop, self._thread
        if loop is None or thread is None:
            return

        async def shutdown() -> None:
            assert self._stop is not None and self._runner is not None
            self._stop.set()
            await self._runner.cleanup()

        asyncio.run_coroutine_threadsafe(shutdown(), loop).result(10.0)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(10.0)
        self._loop = self._thread = None

    def __enter__(self) -> VLMTestServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# ------------------------------------------------------------------------ throughput measurement


def _serve_forever(latency: float) -> None:  # pragma: no cover - the benchmark's subprocess
    srv = VLMTestServer(latency=latency, record=False).start()
    print(srv.port, flush=True)
    sys.stdin.read()  # until the parent closes our stdin
    print(srv.max_in_flight, flush=True)
    srv.stop()


def _measure(base_url: str, transport_name: str, n: int, concurrency: int) -> float:
    import httpx

    from vlmplan.vlm.client import AsyncVLMClient, ClientConfig, Query

    async def run() -> float:
        if transport_name == "httpx":
            transport = httpx.AsyncHTTPTransport(
                limits=httpx.Limits(max_connections=None, max_keepalive_connections=None)
            )
        else:
            from httpx_aiohttp import AiohttpTransport

            transport = AiohttpTransport(limits=httpx.Limits(max_connections=None, max_keepalive_connections=None))
        cfg = ClientConfig(
            base_url=base_url, model="test-vlm", concurrency=concurrency, max_retries=0, timeout=30.0, api_key_env=""
        )
        async with AsyncVLMClient(cfg, transport=transport) as client:
            await client.complete_many([Query(f"warm {i}") for i in range(concurrency)])
            t0 = time.perf_counter()
            res = await client.complete_many([Query(f"q {i}") for i in range(n)])
            dt = time.perf_counter() - t0
        bad = [r for r in res if not hasattr(r, "text")]
        assert not bad, bad[:3]
        return n / dt

    return asyncio.run(run())


def main() -> None:  # pragma: no cover - manual measurement
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--serve", type=float, metavar="LATENCY", help=argparse.SUPPRESS)
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--concurrency", type=int, default=64)
    ap.add_argument("--latency", type=float, default=0.1)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    if a.serve is not None:
        _serve_forever(a.serve)
        return
    proc = subprocess.Popen(
        [sys.executable, __file__, "--serve", str(a.latency)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdin is not None
        port = int(proc.stdout.readline())
        url = f"http://{HOST}:{port}/v1"
        waves = -(-a.n // a.concurrency)
        print(
            f"{a.n} requests, {a.concurrency} in flight, {a.latency * 1000:.0f} ms latency; "
            f"ideal {a.concurrency / a.latency:.0f} req/s steady state, "
            f"{a.n / (waves * a.latency):.0f} req/s in {waves} whole waves"
        )
        for name in ("httpx", "aiohttp"):
            rates = [_measure(url, name, a.n, a.concurrency) for _ in range(a.repeat)]
            print(
                f"  {name:8s} " + "  ".join(f"{r:6.0f}" for r in rates) + " req/s"
                f"  (best {max(rates):.0f}, {100 * max(rates) / (a.concurrency / a.latency):.0f}%"
                f" of ideal)"
            )
        proc.stdin.close()
        print(f"  server saw at most {proc.stdout.readline().strip()} in flight")
    finally:
        proc.wait(10.0)


if __name__ == "__main__":
    main()
