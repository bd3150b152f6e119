"""A scorer backed by a VLM served over HTTP: takes the images its query method needs from the
:class:`~vlmplan.scoring.Shown` it is given (resized to an image-token budget if one is set),
sends the method's requests through a :class:`~vlmplan.vlm.client.VLMClient` and combines the
answers — the same interface as the offline scorers (:mod:`vlmplan.scoring`).

This is the one place that turns query-method requests into client queries; ``vlmplan eval``,
:func:`vlmplan.select` and the ``openai`` scorer of :func:`vlmplan.scoring.get_scorer` all use it.
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import SettingsError
from ..scoring import Answer, Shown
from .client import ClientConfig, Query, VLMClient
from .methods import METHOD_LAYOUTS, QueryMethod, Request, run_method, trail_features
from .tokens import resize_to_budget


def budget_png(png: bytes, budget: tuple[str, int] | None) -> bytes:
    """``png`` resized to ``budget = (token family, max image tokens)`` (the same bytes when the
    budget is None)."""
    if budget is None:
        return png
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        small = resize_to_budget(im.convert("RGB"), budget[0], budget[1])
    buf = io.BytesIO()
    small.save(buf, format="PNG")
    return buf.getvalue()


class VLMScorer:
    """``VLMScorer(client, method="single")``; ``client`` is a :class:`VLMClient` (not closed by
    the scorer unless the scorer made it: :meth:`from_options`). ``max_image_tokens`` resizes
    every image to that many image tokens of ``token_family`` first."""

    def __init__(
        self,
        client: Any,
        method: str = "single",
        *,
        templates_dir: str | Path | None = None,
        max_image_tokens: int | None = None,
        token_family: str = "qwen2.5-vl",
    ) -> None:
        self.client, self.method = client, QueryMethod(method, templates_dir)
        self.name = f"vlm:{method}"
        self.budget = (token_family, int(max_image_tokens)) if max_image_tokens else None
        self.last_texts: list[str] = []
        self._owned: list[Any] = []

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
        max_image_tokens: int | None = None,
        token_family: str = "qwen2.5-vl",
        templates_dir: str | Path | None = None,
        health_check: bool = True,
    ) -> VLMScorer:
        """A scorer with its own client (and SQLite answer cache at ``cache``), closed by
        :meth:`close`; the server's health is checked first unless ``health_check`` is False."""
        if not base_url or not model:
            raise SettingsError("the openai scorer needs --base-url and --model (base_url=, model=)")
        from .cache import ResponseCache

        cache_db = ResponseCache(cache) if cache is not None else None
        try:
            client = VLMClient(
                ClientConfig(
                    base_url=base_url, model=model, api_key_env=api_key_env, concurrency=concurrency, timeout=timeout
                ),
                cache=cache_db,
            )
        except BaseException:
            if cache_db is not None:
                cache_db.close()
            raise
        scorer = cls(
            client, method, templates_dir=templates_dir, max_image_tokens=max_image_tokens, token_family=token_family
        )
        scorer._owned = [client] + ([cache_db] if cache_db is not None else [])
        try:
            if health_check:
                client.health()
        except BaseException:
            scorer.close()
            raise
        return scorer

    def close(self) -> None:
        """Closes the client and cache this scorer made (none when it was given a client)."""
        owned, self._owned = self._owned, []
        for thing in owned:
            thing.close()

    def __enter__(self) -> VLMScorer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def answer(self, shown: Shown, instruction: str) -> Answer:
        layout = METHOD_LAYOUTS[self.method.name]
        pngs = [budget_png(p, self.budget) for p in shown.png(layout)]
        images = {layout: pngs if layout == "multi" else pngs[0]}
        features = None
        if self.method.name == "geometry":
            features = trail_features(shown.problem, shown.candidates, shown.colours, instruction)
        usage: dict[str, Any] = {"prompt_tokens": 0, "completion_tokens": 0, "requests": 0}
        texts: list[str] = []

        def send(requests: Sequence[Request]) -> list[str]:
            results = self.client.complete_many([Query(r.prompt, images=list(r.images)) for r in requests])
            out = []
            for res in results:
                if isinstance(res, Exception):
                    out.append("")
                    continue
                usage["prompt_tokens"] += res.prompt_tokens or 0
                usage["completion_tokens"] += res.completion_tokens or 0
                usage["requests"] += 0 if res.cached else 1
                out.append(res.text)
            texts.extend(out)
            return out

        answer, _ = run_method(self.method, instruction, shown.colours, images, send, features=features)
        self.last_texts = texts
        return dataclasses.replace(answer, raw=texts[-1] if texts else "", **usage)
