"""The OpenAI-compatible client and the response cache, against a real HTTP server on 127.0.0.1
(tests/vlm_server.py). Nothing of ours is patched."""

from __future__ import annotations

import asyncio
import base64
import email.utils
import io
import json
import random
import time

import httpx
import pytest
from PIL import Image

from vlm_server import Drop, Ok, Raw, Status, VLMTestServer
from vlmplan.errors import VlmplanError
from vlmplan.vlm.cache import ResponseCache, key_for
from vlmplan.vlm.client import (
    AsyncVLMClient,
    ClientConfig,
    Completion,
    Query,
    VLMBadResponse,
    VLMClient,
    VLMError,
    VLMHTTPError,
    VLMTimeout,
    cache_key,
    retry_after_seconds,
)
from vlmplan.vlm.parse import parse_answer

KEY_ENV = "VLMPLAN_TEST_API_KEY"
SECRET = "sk-test-secret-1234567890"


def png_bytes() -> bytes:
    buf = io.BytesIO()
    Image.new("RGB", (4, 4), (255, 0, 0)).save(buf, format="PNG")
    return buf.getvalue()


def jpeg_bytes() -> bytes:
    buf = io.BytesIO()
    Image.new("RGB", (4, 4), (0, 0, 255)).save(buf, format="JPEG")
    return buf.getvalue()


@pytest.fixture
def server():
    with VLMTestServer() as srv:
        yield srv


def cfg(srv: VLMTestServer, **kw) -> ClientConfig:
    base = dict(
        base_url=srv.base_url,
        model=srv.model,
        api_key_env=KEY_ENV,
        timeout=2.0,
        max_retries=3,
        backoff_base=0.01,
        backoff_cap=0.5,
    )
    base.update(kw)
    return ClientConfig(**base)


def run(coro):
    return asyncio.run(coro)


async def one(config: ClientConfig, query: Query, **kw) -> Completion:
    async with AsyncVLMClient(config, rng=random.Random(0), **kw) as c:
        return await c.complete(query)


def test_success_request_body_and_api_key(server, monkeypatch):
    monkeypatch.setenv(KEY_ENV, SECRET)
    server.push(Ok(text="Red: 90\nBlue: 20\nBest: red", prompt_tokens=321, completion_tokens=12))
    png, jpg = png_bytes(), jpeg_bytes()
    q = Query("Which path?", images=[png, jpg], system="You are a judge.", json_colours=["red", "blue"])
    config = cfg(server, max_tokens=77)

    async def go():
        async with AsyncVLMClient(config) as c:
            assert SECRET not in repr(c) and SECRET not in repr(c.config)
            assert c.has_api_key
            return await c.complete(q), c.usage

    comp, usage = run(go())
    assert comp.text == "Red: 90\nBlue: 20\nBest: red"
    assert (comp.prompt_tokens, comp.completion_tokens) == (321, 12)
    assert comp.attempts == 1 and not comp.cached and comp.model == server.model
    assert comp.latency_s > 0
    assert (usage.prompt_tokens, usage.completion_tokens, usage.requests) == (321, 12, 1)

    (req,) = server.requests
    assert req.headers["Authorization"] == f"Bearer {SECRET}"
    body = req.body
    assert body["model"] == server.model
    assert body["temperature"] == 0 and body["max_tokens"] == 77
    assert body["messages"][0] == {"role": "system", "content": "You are a judge."}
    content = body["messages"][1]["content"]
    assert content[0] == {"type": "text", "text": "Which path?"}
    urls = [p["image_url"]["url"] for p in content[1:]]
    assert urls[0].startswith("data:image/png;base64,")
    assert urls[1].startswith("data:image/jpeg;base64,")
    assert base64.b64decode(urls[0].split(",", 1)[1]) == png
    assert base64.b64decode(urls[1].split(",", 1)[1]) == jpg
    schema = body["response_format"]["json_schema"]["schema"]
    assert body["response_format"]["type"] == "json_schema"
    assert schema["properties"]["best"] == {"enum": ["red", "blue"]}
    assert set(schema["properties"]["scores"]["properties"]) == {"red", "blue"}
    assert schema["required"] == ["best"]


def test_no_key_no_header_and_no_response_format(server, monkeypatch):
    monkeypatch.delenv(KEY_ENV, raising=False)
    run(one(cfg(server), Query("hi")))
    (req,) = server.requests
    assert "Authorization" not in req.headers
    assert "response_format" not in req.body
    assert req.body["messages"] == [{"role": "user", "content": [{"type": "text", "text": "hi"}]}]


def test_bad_image_rejected():
    with pytest.raises(VLMError, match="PNG or JPEG"):
        Query("x", images=[b"GIF89a...."])


def test_429_retry_after_then_success(server):
    server.push(Status(429, retry_after="0.3"), Ok(text="blue"))
    t0 = time.monotonic()
    comp = run(one(cfg(server, backoff_cap=1.0), Query("q")))
    assert comp.text == "blue" and comp.attempts == 2
    gap = server.requests[1].time - server.requests[0].time
    assert 0.28 <= gap < 1.0, gap
    assert time.monotonic() - t0 < 2.0


def test_retry_after_is_capped(server):
    server.push(Status(503, retry_after="3600"), Ok(text="green"))
    comp = run(one(cfg(server, backoff_cap=0.2), Query("q")))
    assert comp.text == "green" and comp.attempts == 2
    assert server.requests[1].time - server.requests[0].time < 1.0


def test_retry_after_http_date():
    now = time.time()
    date = email.utils.formatdate(now + 5, usegmt=True)
    assert 3.5 <= retry_after_seconds(date, now=now) <= 5.5
    assert retry_after_seconds("2") == 2.0
    assert retry_after_seconds("garbage") is None
    assert retry_after_seconds(None) is None
    assert retry_after_seconds(email.utils.formatdate(now - 100, usegmt=True)) == 0.0


def test_500_then_success(server):
    server.push(Status(500), Status(502), Ok(text="red"))
    comp = run(one(cfg(server), Query("q")))
    assert comp.text == "red" and comp.attempts == 3
    assert server.chat_count == 3


def test_retries_exhausted_raises_http_error(server):
    server.default = Status(500)
    with pytest.raises(VLMHTTPError) as ei:
        run(one(cfg(server, max_retries=2), Query("q")))
    assert ei.value.status == 500 and ei.value.attempts == 3
    assert isinstance(ei.value, VlmplanError)
    assert server.chat_count == 3


def test_400_not_retried(server):
    server.push(Status(400, body='{"error": "bad request"}'))
    with pytest.raises(VLMHTTPError) as ei:
        run(one(cfg(server), Query("q")))
    assert ei.value.status == 400 and ei.value.attempts == 1
    assert server.chat_count == 1


def test_timeout_then_success_and_exhausted(server):
    server.push(Ok(delay=1.5), Ok(text="yellow"))
    comp = run(one(cfg(server, timeout=0.3), Query("q")))
    assert comp.text == "yellow" and comp.attempts == 2

    server.push(Ok(delay=1.5), Ok(delay=1.5))
    t0 = time.monotonic()
    with pytest.raises(VLMTimeout) as ei:
        run(one(cfg(server, timeout=0.3, max_retries=1), Query("q")))
    assert ei.value.attempts == 2
    assert time.monotonic() - t0 < 1.5


@pytest.mark.parametrize(
    "body",
    [
        b"this is not json{",
        b'{"id": "chatcmpl-1", "choices": [{"ind',
        b'{"id": "x", "object": "chat.completion", "choices": []}',
        b'{"choices": [{"message": {"content": null}}]}',
    ],
)
def test_bad_bodies(server, body):
    server.push(Raw(body))
    with pytest.raises(VLMBadResponse):
        run(one(cfg(server), Query("q")))
    assert server.chat_count == 1  # not retried


def test_connection_cut_mid_body_is_retried(server):
    server.push(Drop(), Ok(text="cyan"))
    comp = run(one(cfg(server), Query("q")))
    assert comp.text == "cyan" and comp.attempts == 2


def test_hallucinated_colour(server):
    server.push(Ok(text="The best trajectory is the violet one."))
    comp = run(one(cfg(server), Query("q", json_colours=["red", "blue"])))
    assert comp.text == "The best trajectory is the violet one."
    parsed = parse_answer(comp.text, ["red", "blue"])
    assert parsed.hallucination and parsed.best is None


def test_concurrency_limit_and_batch_order(server):
    server.latency = 0.1
    queries = [Query(f"q{i}") for i in range(32)]
    server.default = Ok(text="ok", prompt_tokens=5, completion_tokens=2)
    seen: list[int] = []

    async def go():
        async with AsyncVLMClient(cfg(server, concurrency=16)) as c:
            t0 = time.perf_counter()
            res = await c.complete_many(queries, on_result=lambda i, r: seen.append(i))
            return res, time.perf_counter() - t0, c.usage

    res, dt, usage = run(go())
    assert all(isinstance(r, Completion) for r in res)
    prompts = [r.body["messages"][0]["content"][0]["text"] for r in server.requests]
    assert sorted(prompts) == sorted(q.prompt for q in queries)
    assert server.max_in_flight == 16
    assert dt < 1.0, dt
    assert sorted(seen) == list(range(32))
    assert (usage.prompt_tokens, usage.completion_tokens, usage.completed) == (160, 64, 32)


def test_batch_returns_failures_in_place(server):
    server.push(Ok(text="a"), Status(400), Ok(text="c"))
    queries = [Query("a"), Query("b"), Query("c")]

    async def go():
        async with AsyncVLMClient(cfg(server, concurrency=1)) as c:
            return await c.complete_many(queries), c.usage

    res, usage = run(go())
    assert res[0].text == "a" and res[2].text == "c"
    assert isinstance(res[1], VLMHTTPError) and res[1].status == 400
    assert (usage.completed, usage.failed) == (2, 1)


def test_health(server):
    async def go(model):
        async with AsyncVLMClient(cfg(server, model=model)) as c:
            return await c.health()

    assert run(go(server.model)) == [server.model]
    with pytest.raises(VLMError, match="does not serve model 'other'"):
        run(go("other"))


def test_health_unreachable():
    with VLMTestServer() as srv:
        url = srv.base_url
    config = ClientConfig(base_url=url, model="m", api_key_env="", timeout=1.0)

    async def go():
        async with AsyncVLMClient(config) as c:
            await c.health()

    with pytest.raises(VLMError, match="cannot reach"):
        run(go())


def test_default_httpx_transport_works(server):
    server.push(Ok(text="purple"))
    transport = httpx.AsyncHTTPTransport()
    comp = run(one(cfg(server), Query("q"), transport=transport))
    assert comp.text == "purple"


def test_sync_wrapper(server, monkeypatch):
    monkeypatch.setenv(KEY_ENV, SECRET)
    server.push(Ok(text="one"), Ok(text="two"), Ok(text="three"))
    with VLMClient(cfg(server, concurrency=2)) as c:
        assert SECRET not in repr(c)
        assert c.health() == [server.model]
        assert c.complete(Query("x")).text == "one"
        res = c.complete_many([Query("y"), Query("z")])
        assert sorted(r.text for r in res) == ["three", "two"]
        assert c.usage.completed == 3


def test_cache_hits_after_restart(server, tmp_path, monkeypatch):
    path = tmp_path / "cache" / "vlm.sqlite"
    png = png_bytes()
    queries = [Query(f"q{i}", images=[png], json_colours=["red", "blue"]) for i in range(5)]
    server.default = Ok(text="red", prompt_tokens=7, completion_tokens=3)

    async def go(cache):
        async with AsyncVLMClient(cfg(server), cache=cache) as c:
            return await c.complete_many(queries), c.usage

    monkeypatch.setenv(KEY_ENV, SECRET)
    with ResponseCache(path) as cache:
        first, _ = run(go(cache))
    assert server.chat_count == 5 and not any(r.cached for r in first)

    monkeypatch.setenv(KEY_ENV, "a-different-key")  # the key is not part of the cache key
    with ResponseCache(path) as cache:  # a fresh process would see the same file
        assert len(cache) == 5
        second, usage = run(go(cache))
    assert server.chat_count == 5  # nothing sent
    assert all(r.cached and r.text == "red" and r.attempts == 0 for r in second)
    assert (second[0].prompt_tokens, second[0].completion_tokens) == (7, 3)
    assert usage.cache_hits == 5 and usage.requests == 0
    assert SECRET.encode() not in path.read_bytes()

    # A different parameter is a different query.
    with ResponseCache(path) as cache:

        async def go2():
            async with AsyncVLMClient(cfg(server, max_tokens=99), cache=cache) as c:
                return await c.complete(queries[0])

        assert not run(go2()).cached
    assert server.chat_count == 6


def test_cache_key():
    a = key_for("m", "chat", "p", [b"img"], {"t": 0, "n": 1})
    assert a == key_for("m", "chat", "p", [b"img"], {"n": 1, "t": 0})
    assert a != key_for("m", "chat", "p", [b"img2"], {"t": 0, "n": 1})
    assert a != key_for("m2", "chat", "p", [b"img"], {"t": 0, "n": 1})
    assert a != key_for("m", "other", "p", [b"img"], {"t": 0, "n": 1})
    assert a != key_for("m", "chat", "p", [b"img"], {"t": 0, "n": 2})
    assert len(a) == 64


def _completion_body(text: str = "Best: red", usage: str = '{"prompt_tokens": 100, "completion_tokens": 10}') -> bytes:
    return (
        '{"id": "c", "object": "chat.completion", "model": "test-vlm", "choices": [{"index": 0, '
        f'"message": {{"role": "assistant", "content": {json.dumps(text)}}}, "finish_reason": "stop"}}], '
        f'"usage": {usage}}}'
    ).encode()


@pytest.mark.parametrize(
    "behaviour, message",
    [
        (Raw(b"\x1f\x8b\x08\x00garbagegarbage", headers={"Content-Encoding": "gzip"}), "cannot be decoded"),
        (Raw(b"[" * 200000 + b"]" * 200000), "nested too deep"),
        (Raw(b'{"choices": ' + b"[" * 200000 + b"]" * 200000 + b"}"), "nested too deep"),
        (Ok(text=""), "empty"),
        (Ok(text="   \n  "), "empty"),
    ],
)
def test_unreadable_bodies_and_empty_answers_are_bad_responses(server, tmp_path, behaviour, message):
    server.push(behaviour)
    with ResponseCache(tmp_path / "c.sqlite") as cache:
        with pytest.raises(VLMBadResponse, match=message):
            run(one(cfg(server), Query("q"), cache=cache))
        assert len(cache) == 0  # an error is never cached: a rerun asks again
    assert server.chat_count == 1  # not retried


def test_an_empty_answer_an_older_cache_kept_is_asked_again(server, tmp_path):
    config = cfg(server)
    q = Query("q")
    with ResponseCache(tmp_path / "c.sqlite") as cache:
        cache.put(cache_key(config, q), Completion("  ", 1, 1, 0.0, 1, False, "test-vlm"))
        assert cache.get(cache_key(config, q)) is None and cache_key(config, q) not in cache
        server.push(Ok(text="Best: blue"))
        assert run(one(config, q, cache=cache)).text == "Best: blue" and server.chat_count == 1
        assert cache.get(cache_key(config, q)).text == "Best: blue"


@pytest.mark.parametrize(
    "usage, prompt_tokens",
    [
        ('{"prompt_tokens": NaN, "completion_tokens": 10}', None),
        ('{"prompt_tokens": 1e400, "completion_tokens": 10}', None),  # infinity
        ('{"prompt_tokens": -5, "completion_tokens": 10}', None),
        ('{"prompt_tokens": 12.5, "completion_tokens": 10}', None),
        ('{"prompt_tokens": "100", "completion_tokens": 10}', None),
        ('{"prompt_tokens": 100.0, "completion_tokens": 10}', 100),
    ],
)
def test_usage_that_is_not_a_count_is_unknown_and_the_answer_is_kept(server, usage, prompt_tokens):
    server.push(Raw(_completion_body(usage=usage)))

    async def go():
        async with AsyncVLMClient(cfg(server)) as c:
            return await c.complete(Query("q")), c.usage

    comp, totals = run(go())
    assert comp.text == "Best: red" and comp.prompt_tokens == prompt_tokens and comp.completion_tokens == 10
    assert totals.usage_unknown == (prompt_tokens is None) and totals.prompt_tokens == (prompt_tokens or 0)


def test_response_bodies_are_capped(server):
    import gzip

    assert ClientConfig(base_url=server.base_url, model="m").max_response_bytes == 8 * 1024 * 1024
    small = cfg(server, max_response_bytes=4096)
    server.push(Ok(text="Best: red " + "pad " * 5000))  # Content-Length says so: not read at all
    with pytest.raises(VLMBadResponse, match="larger than max_response_bytes"):
        run(one(small, Query("q")))
    bomb = gzip.compress(_completion_body("Best: red" + " pad" * 100000))  # small on the wire, 400 kB decoded
    assert len(bomb) < 4096
    server.push(Raw(bomb, headers={"Content-Encoding": "gzip"}))
    with pytest.raises(VLMBadResponse, match="larger than max_response_bytes"):
        run(one(small, Query("q2")))
    server.push(Raw(gzip.compress(_completion_body("Best: green")), headers={"Content-Encoding": "gzip"}))
    assert run(one(small, Query("q3"))).text == "Best: green"  # within the cap: read as usual
    server.push(Status(500, body="x" * 100000), Ok(text="Best: blue"))  # an error's body: an excerpt, retried
    assert run(one(small, Query("q4"))).text == "Best: blue"
    assert server.chat_count == 5
    with pytest.raises(VlmplanError, match="max_response_bytes"):
        cfg(server, max_response_bytes=0)


@pytest.mark.parametrize(
    "url, message",
    [
        ("http://127.0.0.1:99999/v1", "port 99999"),
        ("http://[::1", "not a valid URL"),
        ("127.0.0.1:8000/v1", "http:// or https://"),
        ("ftp://127.0.0.1/v1", "http:// or https://"),
        ("http:///v1", "no host"),
    ],
)
def test_bad_base_urls_are_settings_errors(url, message):
    from vlmplan.errors import SettingsError

    with pytest.raises(SettingsError, match=message):
        ClientConfig(base_url=url, model="m")
