"""A scorer backed by a VLM served over HTTP: renders the layout its query method needs for the
shown candidates (in the given colour order), sends the method's requests through a
:class:`~vlmplan.vlm.client.VLMClient` and combines the answers — the same interface as the
offline scorers (:mod:`vlmplan.scoring`)."""

from __future__ import annotations

import io
from typing import Any, Sequence

from ..planning import Candidate, Problem
from ..scoring import Answer
from .client import Query
from .methods import METHOD_LAYOUTS, QueryMethod, run_method


def _png(img: Any) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


class VLMScorer:
    """``VLMScorer(client, method="single")``; ``client`` is a :class:`VLMClient`."""

    def __init__(self, client: Any, method: str = "single", *, width: int = 640, height: int = 480) -> None:
        self.client, self.method = client, QueryMethod(method)
        self.name = f"vlm:{method}"
        self.width, self.height = width, height
        self.last_texts: list[str] = []

    def answer(self, problem: Problem, shown: Sequence[Candidate], colours: Sequence[str], instruction: str) -> Answer:
        from ..render import Renderer

        layout = METHOD_LAYOUTS[self.method.name]
        with Renderer(problem) as r:
            palette = dict(r.trail_colors(len(colours)))
            named = [(c, palette[c]) if c in palette else c for c in colours]
            if layout == "gallery":
                imgs = r.render(list(shown), "gallery", colors=named)
            else:
                imgs = r.render(list(shown), layout, colors=named, width=self.width, height=self.height)
        images = {layout: [_png(i) for i in imgs] if layout == "multi" else _png(imgs[0])}
        features = None
        if self.method.name == "geometry":
            from ..evaluate import _features

            features = _features(problem, shown, colours, instruction)

        def send(requests: list) -> list[str]:
            results = self.client.complete_many([Query(q.prompt, images=list(q.images)) for q in requests])
            texts = ["" if isinstance(x, Exception) else x.text for x in results]
            self.last_texts.extend(texts)
            return texts

        answer, _ = run_method(self.method, instruction, colours, images, send, features=features)
        return answer
