"""A scorer backed by a VLM served over HTTP: takes the images its query method needs from the
:class:`~vlmplan.scoring.Shown` it is given (resized to an image-token budget if one is set),
sends the method's requests and combines the answers — the same interface as the offline scorers
(:mod:`vlmplan.scoring`), plus an asynchronous one for many items at once.

This is the one place that turns query-method requests into client queries; ``vlmplan eval``,
:func:`vlmplan.select` and the ``openai`` scorer of :func:`vlmplan.scoring.get_scorer` all use it.

* :meth:`VLMScorer.answer_async` → :class:`Scored`: the answer, every request's :class:`Call`
  record, and — when a request failed — the error instead of an answer. It is awaited on the
  event loop of the scorer's client; any number of items may be awaited at once, and the client's
  ``concurrency`` bounds the requests in flight across all of them.
* :meth:`VLMScorer.answer` (the scorer interface) runs it to completion and **raises** the
  :class:`~vlmplan.errors.VLMError` of a failed request: an error is never an answer.
* An answer the server cut off at ``max_tokens`` (``finish_reason`` ``"length"``, any answer of the
  method's final step) is *truncated*: it chooses nothing (``best`` None, not understood, whatever
  it had said so far), and :attr:`Scored.truncated` says so.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import io
import os
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SettingsError, VLMError
from ..records import Call, ErrorInfo
from ..scoring import Answer, Shown
from .batch import BatchPending
from .cache import ResponseCache
from .client import AsyncVLMClient, ClientConfig, Completion, Query, VLMClient
from .methods import METHOD_LAYOUTS, QueryMethod, Request, load_template, run_method_async, trail_features
from .tokens import QWEN_MIN_PIXELS, resize_to_budget

#: The ``max_pixels`` a Qwen2.5-VL server's image processor uses when it is not configured
#: otherwise (``vllm serve`` without ``--mm-processor-kwargs``): 16384 tokens of 28x28 pixels.
SERVER_MAX_PIXELS = 16384 * 28 * 28
SERVER_MIN_PIXELS = QWEN_MIN_PIXELS
#: Resized images kept per scorer (items of one image set share their images).
_IMAGE_CACHE = 512


def budget_png(
    png: bytes,
    budget: tuple[str, int] | None,
    max_pixels: int | None = None,
    min_pixels: int | None = None,
) -> bytes:
    """``png`` resized to ``budget = (token family, max image tokens)`` (the same bytes when the
    budget is None or the image already fits). For Qwen the tokens are predicted with the server's
    ``max_pixels``/``min_pixels`` (default :data:`SERVER_MAX_PIXELS`, :data:`SERVER_MIN_PIXELS`)."""
    if budget is None:
        return png
    from PIL import Image

    from .tokens import _family, size_for_budget

    kw: dict[str, int] = {}
    if _family(budget[0]) == "qwen2.5-vl":
        kw = {"max_pixels": max_pixels or SERVER_MAX_PIXELS, "min_pixels": min_pixels or SERVER_MIN_PIXELS}
    with Image.open(io.BytesIO(png)) as im:
        if size_for_budget(budget[0], im.width, im.height, budget[1], **kw) == im.size:
            return png
        small = resize_to_budget(im.convert("RGB"), budget[0], budget[1], **kw)
    buf = io.BytesIO()
    small.save(buf, format="PNG")
    return buf.getvalue()


#: The message of a truncated answer (:attr:`Scored.truncated`).
TRUNCATED = "the answer was cut off at max_tokens (finish_reason length): it chooses nothing"


@dataclass(frozen=True)
class Scored:
    """One item's outcome: ``answer`` (None when a request failed: then ``error`` says why),
    ``calls`` (every request, in the order sent), the answer's ``hallucination`` and
    ``parse_failure`` flags (over every trail's answer for ``multi``), and ``truncated``: an answer
    of the final step was cut off at ``max_tokens`` (then ``answer`` chooses nothing)."""

    answer: Answer | None
    calls: tuple[Call, ...]
    error: ErrorInfo | None = None
    hallucination: bool = False
    parse_failure: bool = False
    texts: tuple[str, ...] = ()
    exception: BaseException | None = dataclasses.field(default=None, compare=False, repr=False)
    truncated: bool = False


def _call(request: Request, res: Completion | BaseException) -> Call:
    if isinstance(res, Completion):
        return Call(
            role=request.role,
            colour=request.colour,
            attempts=res.attempts,
            cached=res.cached,
            shared=res.shared,
            prompt_tokens=res.prompt_tokens,
            completion_tokens=res.completion_tokens,
            finish_reason=res.finish_reason,
            latency_s=res.latency_s,
            started_at=res.started_at or None,
            ended_at=res.ended_at or None,
            model=res.model,
        )
    return Call(
        role=request.role, colour=request.colour, attempts=int(getattr(res, "attempts", 0)), error=ErrorInfo.of(res)
    )


class _Failed(Exception):
    def __init__(self, error: BaseException) -> None:
        super().__init__(str(error))
        self.error = error


class VLMScorer:
    """``VLMScorer(client, method="single")``; ``client`` is a :class:`VLMClient` or an
    :class:`AsyncVLMClient` (not closed by the scorer unless the scorer made it:
    :meth:`from_options`), or anything with ``async complete(query) -> Completion`` (a
    :class:`~vlmplan.vlm.batch.BatchBackend`). ``max_image_tokens`` resizes every image to that many
    image tokens of ``token_family`` first (``max_pixels``/``min_pixels``: the server's image
    processor limits, see :func:`budget_png`); ``json_schema`` asks for JSON that admits only the
    colours shown (``response_format``)."""

    def __init__(
        self,
        client: Any = None,
        method: str = "single",
        *,
        templates_dir: str | Path | None = None,
        max_image_tokens: int | None = None,
        token_family: str = "qwen2.5-vl",
        max_pixels: int | None = None,
        min_pixels: int | None = None,
        json_schema: bool = False,
    ) -> None:
        self.client, self.method = client, QueryMethod(method, templates_dir)
        self.name = f"vlm:{method}"
        self.budget = (token_family, int(max_image_tokens)) if max_image_tokens else None
        for name, v in (("max_pixels", max_pixels), ("min_pixels", min_pixels)):
            if v is not None and int(v) < 1:
                raise SettingsError(f"{name} must be a positive number of pixels, got {v}")
        if max_pixels is not None and min_pixels is not None and min_pixels > max_pixels:
            raise SettingsError(f"min_pixels ({min_pixels}) is larger than max_pixels ({max_pixels})")
        self.max_pixels, self.min_pixels = max_pixels, min_pixels
        self.json_schema = bool(json_schema)
        self.last_texts: list[str] = []
        self._owned: list[Any] = []
        self._config: ClientConfig | None = None
        self._cache: ResponseCache | None = None
        self._own_async: AsyncVLMClient | None = None
        self._own_loop: asyncio.AbstractEventLoop | None = None
        self._images: OrderedDict[tuple[bytes, str], bytes] = OrderedDict()
        self._contexts: OrderedDict[tuple, tuple[Any, list[Any], list[Any]]] = OrderedDict()
        self._prep: concurrent.futures.ThreadPoolExecutor | None = None
        for name in self.templates():  # a missing template is an error now, not at the first item
            load_template(name, templates_dir)

    @classmethod
    def from_options(
        cls,
        *,
        base_url: str | None = None,
        model: str | None = None,
        method: str = "single",
        api_key_env: str = "OPENAI_API_KEY",
        cache: str | Path | None = None,
        concurrency: int = 16,
        timeout: float = 60.0,
        max_retries: int | None = None,
        max_tokens: int | None = None,
        temperature: float | None = None,
        seed: int | None = None,
        max_image_tokens: int | None = None,
        token_family: str = "qwen2.5-vl",
        max_pixels: int | None = None,
        min_pixels: int | None = None,
        json_schema: bool = False,
        templates_dir: str | Path | None = None,
        health_check: bool = True,
        read_batch: Sequence[str | Path] = (),
        write_batch: str | Path | None = None,
        max_response_bytes: int | None = None,
    ) -> VLMScorer:
        """A scorer with its own client (and SQLite answer cache at ``cache``), closed by
        :meth:`close` / :meth:`aclose`. The client is made on first use: :meth:`answer` makes a
        :class:`VLMClient` (its own thread), :meth:`answer_async` an :class:`AsyncVLMClient` on the
        loop that awaits it. ``health_check`` checks the server first (synchronously).

        ``read_batch`` (batch output files) and ``write_batch`` (a request file) make it answer from
        batch files instead of HTTP (:class:`~vlmplan.vlm.batch.BatchBackend`; no server needed).
        ``max_response_bytes``: the largest response body read (default 8 MiB; a larger one is a
        ``bad_response`` error)."""
        batch = bool(read_batch) or write_batch is not None
        base_url = base_url or os.environ.get("OPENAI_BASE_URL") or None
        if batch and not base_url:
            base_url = "batch://files"
        if not base_url or not model:
            raise SettingsError(
                "the openai scorer needs --base-url and --model (base_url=, model=; "
                "the URL may come from $OPENAI_BASE_URL)"
            )
        extra = {
            k: v
            for k, v in (
                ("max_retries", max_retries),
                ("max_tokens", max_tokens),
                ("temperature", temperature),
                ("max_response_bytes", max_response_bytes),
            )
            if v is not None
        }
        config = ClientConfig(
            base_url=base_url,
            model=model,
            api_key_env=api_key_env,
            concurrency=concurrency,
            timeout=timeout,
            seed=seed,
            **extra,  # type: ignore[arg-type]
        )
        scorer = cls(
            None,
            method,
            templates_dir=templates_dir,
            max_image_tokens=max_image_tokens,
            token_family=token_family,
            max_pixels=max_pixels,
            min_pixels=min_pixels,
            json_schema=json_schema,
        )
        scorer._config = config
        if cache is not None:
            scorer._cache = ResponseCache(cache)
        if batch:
            from .batch import BatchBackend

            try:
                backend = BatchBackend(config, scorer._cache, read=read_batch, write=write_batch)
            except BaseException:
                scorer.close()
                raise
            scorer.client = backend
            scorer._owned.append(backend)
            return scorer
        if health_check:
            try:
                scorer.health()
            except BaseException:
                scorer.close()
                raise
        return scorer

    # ------------------------------------------------------------------ what it sends
    @property
    def config(self) -> ClientConfig | None:
        """The client configuration (of the client given, or of :meth:`from_options`)."""
        if self._config is not None:
            return self._config
        return getattr(self.client, "config", None)

    @property
    def cache(self) -> ResponseCache | None:
        return self._cache if self._config is not None else getattr(self.client, "cache", None)

    @property
    def backend(self) -> Any:
        """The client or batch backend given (or made for a synchronous call); None until then."""
        return self._own_async if self._own_async is not None else self.client

    @property
    def batch(self) -> bool:
        """Whether queries are answered from batch files (no HTTP)."""
        from .batch import BatchBackend

        return isinstance(self.client, BatchBackend)

    def templates(self) -> list[str]:
        """The template files the method reads (names without ``.txt``)."""
        name = self.method.name
        return {"context": ["context", "context_rate"]}.get(name, [name])

    @property
    def layout(self) -> str:
        """The image layout the method shows."""
        return METHOD_LAYOUTS[self.method.name]

    def _prepared(self, png: bytes) -> bytes:
        """``png`` under the image budget, from a small LRU (items of one set share images)."""
        if self.budget is None:
            return png
        key = (png, f"{self.budget}/{self.max_pixels}/{self.min_pixels}")
        hit = self._images.get(key)
        if hit is None:
            hit = budget_png(png, self.budget, self.max_pixels, self.min_pixels)
            self._images[key] = hit
            if len(self._images) > _IMAGE_CACHE:
                self._images.popitem(last=False)
        else:
            self._images.move_to_end(key)
        return hit

    def _query(self, r: Request, colours: Sequence[str]) -> Query:
        json_colours: Sequence[str] | None = None
        if self.json_schema and r.role == "rate":
            json_colours = [r.colour] if r.colour is not None else list(colours)
        return Query(r.prompt, images=list(r.images), json_colours=json_colours)

    def queries(self, shown: Any, instruction: str) -> tuple[dict[str, Any], Any]:
        """The images (layout → bytes) and geometry features the method shows for an item."""
        layout = self.layout
        pngs = [self._prepared(p) for p in shown.png(layout)]
        images = {layout: pngs if layout == "multi" else pngs[0]}
        features = None
        if self.method.name == "geometry":
            problem, candidates = shown.problem, shown.candidates
            features = trail_features(
                problem, candidates, shown.colours, instruction, contexts=self._contexts_of(problem, candidates)
            )
        return images, features

    def _contexts_of(self, problem: Any, candidates: Sequence[Any]) -> list[Any]:
        """The candidates' trail contexts, once per image set (the items of a set share them)."""
        from ..preferences import context

        key = (id(problem), tuple(id(c) for c in candidates))
        hit = self._contexts.get(key)
        if hit is None or hit[0] is not problem:  # the entry holds its problem, so ids are not reused
            hit = (problem, list(candidates), [context(problem, c) for c in candidates])
            self._contexts[key] = hit
            if len(self._contexts) > 32:
                self._contexts.popitem(last=False)
        return hit[2]

    # ------------------------------------------------------------------ clients
    def loop_backend(self) -> Any:
        """What answers this scorer's queries on the running loop (its client, made here if the scorer
        makes its own)."""
        loop = asyncio.get_running_loop()
        c = self.client
        if isinstance(c, VLMClient):
            if loop is not c.loop:
                raise SettingsError(
                    "answer_async of a scorer over a VLMClient runs on that client's loop "
                    "(client.run(...)); give the scorer an AsyncVLMClient to await it on yours"
                )
            return c.async_client
        if c is not None:
            return c
        if self._config is None:
            raise SettingsError("this VLMScorer has no client")
        if self._own_async is None:
            self._own_async = AsyncVLMClient(self._config, cache=self._cache)
            self._own_loop = loop
        elif self._own_loop is not loop:
            raise SettingsError("this scorer's client was made on another event loop; use one scorer per loop")
        return self._own_async

    def _sync_client(self) -> VLMClient:
        if isinstance(self.client, VLMClient):
            return self.client
        if self.client is not None:
            raise SettingsError("answer() needs a VLMClient; with an AsyncVLMClient, await answer_async()")
        if self._config is None:
            raise SettingsError("this VLMScorer has no client")
        sync = VLMClient(self._config, cache=self._cache)
        self.client = sync
        self._owned.append(sync)
        return sync

    def health(self) -> list[str]:
        """The server's models (:meth:`AsyncVLMClient.health`), checked synchronously."""
        return self._sync_client().health()

    async def health_async(self) -> list[str]:
        backend = self.loop_backend()
        if not hasattr(backend, "health"):
            return []
        return await backend.health()

    async def _complete(self, query: Query) -> Completion:
        return await self.loop_backend().complete(query)

    # ------------------------------------------------------------------ answering
    async def answer_async(self, shown: Any, instruction: str) -> Scored:
        """One item's :class:`Scored` outcome. ``shown`` is a :class:`~vlmplan.scoring.Shown`,
        or any object with its ``colours`` and ``png(layout)`` (and, for ``geometry``, its
        ``problem`` and ``candidates``). Every request of a step goes out at once; when one fails
        the others still finish (their answers are cached, so a rerun does not pay for them
        again) and the item is an error. :class:`~vlmplan.vlm.batch.BatchPending` propagates."""
        if self.method.name == "geometry":
            # the features (an image set's stored trails, their clearances) take milliseconds:
            # off the event loop, on one thread (the scorer's caches see one writer), so the
            # requests in flight are not held up
            if self._prep is None:
                self._prep = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="vlmplan-geometry")
            loop = asyncio.get_running_loop()
            images, features = await loop.run_in_executor(self._prep, self.queries, shown, instruction)
        else:
            images, features = self.queries(shown, instruction)
        colours = tuple(shown.colours)
        calls: list[Call] = []
        all_texts: list[str] = []
        finish: list[str | None] = []  # the finish reasons of the last step's answers

        async def send(requests: list[Request]) -> list[str]:
            results = await asyncio.gather(
                *(self._complete(self._query(r, colours)) for r in requests), return_exceptions=True
            )
            texts, failed, pending = [], None, None
            for r, res in zip(requests, results):
                if isinstance(res, Completion):
                    calls.append(_call(r, res))
                    texts.append(res.text)
                elif isinstance(res, VLMError):
                    calls.append(_call(r, res))
                    failed = failed or res
                elif isinstance(res, asyncio.CancelledError):
                    raise res
                elif isinstance(res, BatchPending):
                    pending = pending or res
                else:
                    raise res
            if failed is not None:
                raise _Failed(failed)
            if pending is not None:
                raise pending
            all_texts.extend(texts)
            finish[:] = [res.finish_reason for res in results if isinstance(res, Completion)]
            return texts

        try:
            answer, requests, texts = await run_method_async(
                self.method, instruction, colours, images, send, features=features
            )
        except _Failed as f:
            return Scored(None, tuple(calls), ErrorInfo.of(f.error), texts=tuple(all_texts), exception=f.error)
        hallucination, parse_failure = self.method.flags(colours, requests, texts)
        truncated = "length" in finish
        if truncated:  # a cut-off answer is not a full one: whatever it said so far is no choice
            answer = dataclasses.replace(answer, best=None, understood=False, message=TRUNCATED)
        answered = [c for c in calls if c.error is None]
        answer = dataclasses.replace(
            answer,
            raw=texts[-1] if texts else "",
            prompt_tokens=sum(c.prompt_tokens or 0 for c in answered),
            completion_tokens=sum(c.completion_tokens or 0 for c in answered),
            requests=sum(c.attempts for c in calls),
        )
        return Scored(answer, tuple(calls), None, hallucination, parse_failure, tuple(all_texts), truncated=truncated)

    def answer(self, shown: Shown, instruction: str) -> Answer:
        """The scorer interface: the answer to one instruction; a failed request raises its
        :class:`~vlmplan.errors.VLMError` (an error is never an answer)."""
        client = self._sync_client()
        scored = client.run(self.answer_async(shown, instruction))
        if scored.answer is None:
            assert scored.exception is not None
            raise scored.exception
        self.last_texts = list(scored.texts)
        return scored.answer

    # ------------------------------------------------------------------ closing
    async def aclose(self) -> None:
        """Closes the asynchronous client this scorer made (call on its loop)."""
        own, self._own_async = self._own_async, None
        if own is not None:
            await own.aclose()

    def close(self) -> None:
        """Closes the clients and cache this scorer made (none when it was given a client). An
        asynchronous client it made must be closed with :meth:`aclose` on its loop first."""
        prep, self._prep = self._prep, None
        if prep is not None:
            prep.shutdown(wait=True)
        owned, self._owned = self._owned, []
        for thing in owned:
            thing.close()
        if self._config is not None and any(self.client is thing for thing in owned):
            self.client = None
        cache, self._cache = self._cache, None
        if cache is not None:
            cache.close()

    def __enter__(self) -> VLMScorer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
