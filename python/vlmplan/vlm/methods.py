"""Query methods: which images and prompts a VLM gets for one instruction, and how its answers
become one :class:`~vlmplan.scoring.Answer`.

- ``single`` — one image with all trails and the study's prompt (``templates/single.txt``);
- ``multi`` — one query per trail image; the per-image scores are compared;
- ``context`` — first ask for a structured description of the image, then the single-image
  question with that description as context;
- ``gallery`` — the screenshot gallery (one row per trail); choose the row;
- ``geometry`` (ours) — the single image plus a table of each trail's measured features.

Templates are plain text files with ``{instruction}``, ``{colours}``, ``{colour}``,
``{context}`` and ``{features}`` fields; pass ``templates_dir`` to use your own.
A method is a sequence of *steps*; each step is a list of :class:`Request` (sent in parallel),
and the next step may use the previous step's answers (``context``).
"""

from __future__ import annotations

import functools
import re
from collections.abc import Awaitable, Callable, Generator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InstructionError, SettingsError
from ..preferences import context, parse
from ..scoring import Answer
from .parse import parse_answer

TEMPLATES_DIR = Path(__file__).with_name("templates")
METHODS = ("single", "multi", "context", "gallery", "geometry")
#: The image layout each method shows the model.
METHOD_LAYOUTS = {"single": "single", "context": "single", "geometry": "single", "multi": "multi", "gallery": "gallery"}


@dataclass(frozen=True)
class Request:
    """One VLM query: a text prompt and the images (PNG bytes) that go with it."""

    prompt: str
    images: tuple[bytes, ...]
    role: str = "rate"  # "rate" or "describe"
    colour: str | None = None  # multi: the one trail this image shows


def load_template(name: str, templates_dir: str | Path | None = None) -> str:
    path = Path(templates_dir or TEMPLATES_DIR) / f"{name}.txt"
    try:
        return path.read_text().strip()
    except OSError as e:
        raise SettingsError(f"cannot read prompt template {path}: {e.strerror}") from None


def trail_features(
    problem: Any,
    candidates: Sequence[Any],
    colours: Sequence[str],
    instruction: str = "",
    contexts: Sequence[Any] | None = None,
) -> list[tuple[str, dict[str, str]]]:
    """The geometry method's table: per colour, the trail's length and turning and its clearance to
    the objects the instruction names (or, when it names none, to the three objects nearest it).
    ``contexts``: the candidates' :func:`vlmplan.preferences.context` when already computed (they
    do not depend on the instruction)."""
    try:
        named = [o for p in parse(instruction, problem.scene) for o in p.objects]
    except InstructionError:
        named = []
    if contexts is None:
        contexts = [context(problem, c) for c in candidates]
    rows = []
    for colour, ctx in zip(colours, contexts):
        f = {
            "length": f"{ctx.features['length']:.2f} m",
            "turning": f"{np.degrees(ctx.features['total_turning']):.0f} deg",
        }
        if named:
            f.update({f"clearance to {o}": f"{ctx.clearance(o):.2f} m" for o in dict.fromkeys(named)})
        else:
            near = sorted((v["min"], k) for k, v in ctx.clearances.items() if not k.startswith("wall"))[:3]
            f.update({f"clearance to {k}": f"{d:.2f} m" for d, k in near})
        rows.append((colour, f))
    return rows


def features_table(rows: Sequence[tuple[str, dict[str, Any]]]) -> str:
    """A plain-text table, one line per colour: ``red: length 8.2 m, turning 95°, nearest lamp 0.4 m``."""
    lines = []
    for colour, f in rows:
        parts = [f"{k} {v}" for k, v in f.items()]
        lines.append(f"- {colour}: " + ", ".join(parts))
    return "\n".join(lines)


# a minus sign (ASCII or U+2212) is kept: "Score: -20" is -20, out of range, not 20
_SCORE = re.compile(r"score\s*[:=]?\s*([-\u2212]?\d+(?:\.\d+)?)\s*(?:/\s*100|out of 100|%)?", re.I)
_ANY = re.compile(r"((?:(?<![\w.\-\u2212])[-\u2212])?\d+(?:\.\d+)?)\s*(?:/\s*100|out of 100)", re.I)


def single_score(text: str) -> float | None:
    """The score of a one-trail answer ("Score: 85/100", "85 out of 100"); None when absent or
    outside 0..100 (a negative score keeps its sign, so it is out of range too)."""
    m = list(_SCORE.finditer(text)) or list(_ANY.finditer(text))
    if not m:
        return None
    v = float(m[-1].group(1).replace("\u2212", "-"))
    return v if 0.0 <= v <= 100.0 else None


def as_clause(instruction: str) -> str:
    """The instruction as the templates quote it: ``User instruction: {instruction}. Give ...`` —
    its own final full stop dropped, so the prompt never reads "..". (A '?' or '!' is kept.)"""
    text = instruction.strip()
    return text[:-1].rstrip() if text.endswith(".") and not text.endswith("...") else text


@dataclass
class QueryMethod:
    """Builds the requests of one method and combines the answers."""

    name: str
    templates_dir: str | Path | None = None

    def __post_init__(self) -> None:
        if self.name not in METHODS:
            raise SettingsError(f"unknown query method '{self.name}'; use one of {', '.join(METHODS)}")

    def first_step(
        self,
        instruction: str,
        colours: Sequence[str],
        images: dict[str, Any],
        features: Sequence[tuple[str, dict[str, Any]]] | None = None,
    ) -> list[Request]:
        """``images``: layout → PNG bytes ("single", "gallery") or list of PNG bytes ("multi")."""
        instruction = as_clause(instruction)
        t = lambda n: load_template(n, self.templates_dir)  # noqa: E731
        cs = ", ".join(colours)
        if self.name == "single":
            return [Request(t("single").format(instruction=instruction, colours=cs), (_need(images, "single"),))]
        if self.name == "multi":
            multi = _need(images, "multi")
            if len(multi) != len(colours):
                raise SettingsError(f"multi needs one image per colour: {len(multi)} images, {len(colours)} colours")
            return [
                Request(t("multi").format(instruction=instruction, colour=c, colours=cs), (img,), colour=c)
                for c, img in zip(colours, multi)
            ]
        if self.name == "context":
            return [Request(t("context").format(colours=cs), (_need(images, "single"),), role="describe")]
        if self.name == "gallery":
            return [Request(t("gallery").format(instruction=instruction, colours=cs), (_need(images, "gallery"),))]
        if features is None:
            raise SettingsError("the geometry method needs the trails' measured features")
        return [
            Request(
                t("geometry").format(instruction=instruction, colours=cs, features=features_table(features)),
                (_need(images, "single"),),
            )
        ]

    def next_step(
        self, instruction: str, colours: Sequence[str], images: dict[str, Any], previous: Sequence[str]
    ) -> list[Request]:
        """The second step's requests (``context`` only; empty for the other methods)."""
        if self.name != "context":
            return []
        prompt = load_template("context_rate", self.templates_dir).format(
            instruction=as_clause(instruction), colours=", ".join(colours), context=previous[0].strip()
        )
        return [Request(prompt, (_need(images, "single"),))]

    def combine(self, colours: Sequence[str], requests: Sequence[Request], texts: Sequence[str]) -> Answer:
        """One answer from the final step's texts."""
        if self.name == "multi":
            scores = {r.colour: trail_score(text, r.colour) for r, text in zip(requests, texts)}
            got = {c: s for c, s in scores.items() if s is not None and c is not None}
            if not got:
                return Answer({}, None, understood=False, message="no score in any of the per-image answers")
            top = max(got.values())
            best = [c for c, s in got.items() if s == top]
            if len(best) != 1:
                return Answer(got, None, understood=False, message=f"a tie between {', '.join(best)}")
            return Answer(got, best[0])
        return _parsed(texts[-1], tuple(colours)).to_answer()

    def flags(self, colours: Sequence[str], requests: Sequence[Request], texts: Sequence[str]) -> tuple[bool, bool]:
        """``(hallucination, parse_failure)`` of the final step's answers: ``multi`` looks at every
        trail's answer (a colour named that is not shown; a score that cannot be read), the others
        at the one answer that chooses."""
        if self.name == "multi":
            hallucination = any(parse_answer(t, list(colours)).hallucination for t in texts)
            parse_failure = any(trail_score(t, r.colour) is None for r, t in zip(requests, texts))
            return hallucination, parse_failure
        parsed = _parsed(texts[-1], tuple(colours))
        return bool(parsed.hallucination), bool(parsed.parse_failure)


@functools.lru_cache(maxsize=64)
def _parsed(text: str, colours: tuple[str, ...]) -> Any:
    """:func:`parse_answer`, once for :meth:`QueryMethod.combine` and :meth:`QueryMethod.flags`."""
    return parse_answer(text, list(colours))


def trail_score(text: str, colour: str | None = None) -> float | None:
    """The score of a one-trail (``multi``) answer: "Score: 85/100" in text, or JSON scoring
    ``colour`` (what ``--json-schema`` asks for); None when absent."""
    v = single_score(text)
    if v is None and colour is not None and "{" in text:
        v = parse_answer(text, [colour]).scores.get(colour)
        if v is not None and not 0.0 <= v <= 100.0:
            return None  # out of the scale asked for: unreadable, never a deciding score
    return v


def _need(images: dict[str, Any], layout: str) -> Any:
    if images.get(layout) is None:
        raise SettingsError(f"this query method needs the '{layout}' image(s)")
    return images[layout]


def method_steps(
    method: QueryMethod,
    instruction: str,
    colours: Sequence[str],
    images: dict[str, Any],
    features: Sequence[tuple[str, dict[str, Any]]] | None = None,
) -> Generator[list[Request], list[str], tuple[Answer, list[Request], list[str]]]:
    """A method's steps as a generator: it yields each step's requests and is sent their answer
    texts; it returns ``(answer, every request sent, the final step's texts)``. :func:`run_method`
    and :func:`run_method_async` drive it."""
    sent: list[Request] = []
    requests = method.first_step(instruction, colours, images, features)
    texts = yield requests
    sent += requests
    follow = method.next_step(instruction, colours, images, texts)
    if follow:
        requests = follow
        texts = yield follow
        sent += follow
    return method.combine(colours, requests, texts), sent, texts


def run_method(
    method: QueryMethod,
    instruction: str,
    colours: Sequence[str],
    images: dict[str, Any],
    send: Callable[[list[Request]], list[str]],
    features: Sequence[tuple[str, dict[str, Any]]] | None = None,
) -> tuple[Answer, list[Request]]:
    """Runs a method's steps with ``send`` (requests → answer texts, e.g. a VLM client's batch
    call) and returns the combined answer and every request sent."""
    steps = method_steps(method, instruction, colours, images, features)
    requests = next(steps)
    while True:
        try:
            requests = steps.send(send(requests))
        except StopIteration as done:
            answer, sent, _ = done.value
            return answer, sent


async def run_method_async(
    method: QueryMethod,
    instruction: str,
    colours: Sequence[str],
    images: dict[str, Any],
    send: Callable[[list[Request]], Awaitable[list[str]]],
    features: Sequence[tuple[str, dict[str, Any]]] | None = None,
) -> tuple[Answer, list[Request], list[str]]:
    """:func:`run_method` with an awaitable ``send``; returns the final step's texts too."""
    steps = method_steps(method, instruction, colours, images, features)
    requests = next(steps)
    while True:
        texts = await send(requests)
        try:
            requests = steps.send(texts)
        except StopIteration as done:
            return done.value
