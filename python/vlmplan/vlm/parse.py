"""Turning a VLM's free-text or JSON answer into per-colour scores and a chosen colour.

:func:`parse_answer` never raises on a string (a non-string is a ``TypeError``). It reads

* JSON — ``{"scores": {"red": 85, ...}, "best": "red"}`` or ``{"red": 85, ...}`` or a list of
  ``{"color": "red", "score": 85}``, bare or inside a ```` ```json ```` fence; score values may be
  strings such as ``"85/100"``;
* free text — ``Red: 85/100``, ``**Blue** - 70 out of 100``, ``green (60/100)``, ``Yellow — 55``,
  ``| cyan | 40 |``, ``the red trajectory scores 8.5/10`` (a score over another denominator is
  scaled to /100, ``85%`` is 85);
* a final statement — ``The color with the highest score is red.``, ``Best: RED``,
  ``Answer: the purple trajectory``, ``I choose blue``, ``Green is the best``.

Rules (the ones a reader may need):

* Colour words are matched case-insensitively as whole words: ``redirect`` and ``greenish`` are not
  colours (``red-ish`` is red). The known words are the palette (:data:`ALL_COLOUR_NAMES`), common
  other colour words (:data:`EXTRA_COLOUR_WORDS`) and the image's own colours.
* A colour scored twice keeps its **last** score (models that reason first restate at the end).
* The final colour is the last final statement in the text; within one statement an image colour
  is preferred over another colour word (``best is the red one next to the white ring``). With no
  statement it is the highest-scored colour; a **tie at the top gives no final colour** (the model
  did not choose), so ``best`` is None and :meth:`ParsedAnswer.to_answer` is not understood.
* A final colour that is a known colour word but not in the image, or a top score given to such a
  colour, is a *hallucination*: ``best`` is None and ``hallucination`` is set.
* No colour word at all is a *parse failure*. Negations ("not red but blue") are not understood.
"""

from __future__ import annotations

import bisect
import functools
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ..scoring import Answer

#: The trail palette's colour names (the same as :data:`vlmplan.render.PALETTE`, in order).
ALL_COLOUR_NAMES: tuple[str, ...] = (
    "red",
    "blue",
    "green",
    "yellow",
    "purple",
    "orange",
    "cyan",
    "magenta",
    "pink",
    "lime",
    "black",
    "brown",
)

#: Other colour words a model may answer with; naming one that is not shown is a hallucination.
EXTRA_COLOUR_WORDS: tuple[str, ...] = (
    "white",
    "grey",
    "gray",
    "violet",
    "teal",
    "gold",
    "golden",
    "navy",
    "silver",
    "beige",
    "maroon",
    "turquoise",
    "indigo",
    "olive",
    "aqua",
    "crimson",
    "lavender",
    "scarlet",
    "amber",
    "fuchsia",
    "khaki",
    "coral",
    "salmon",
    "ivory",
    "mauve",
    "lilac",
    "burgundy",
    "azure",
    "cerulean",
    "mint",
)

_LETTER_BEFORE = r"(?<![^\W\d_])"
_LETTER_AFTER = r"(?![^\W\d_])"
_NUM = r"(\d{1,6}(?:\.\d{1,6})?)"
# What may stand between a colour and its score: markdown, punctuation and a few filler words.
_GAP = (
    r"(?:[\s*_`'\"\[\]()|:=~\-\u2013\u2014>,]"
    r"|(?:trajectory|trajectories|path|line|route|one|option|candidate|scores?|scored|rating"
    r"|rated|gets?|got|has|is|with|an?|of|at|receives?|earns?|deserves?)" + _LETTER_AFTER + r")"
    r"{0,24}?"
)
_SCORE = re.compile(_GAP + _NUM + r"(?:\s*(?:/|out\s+of)\s*" + _NUM + r"|\s*(%))?", re.IGNORECASE)
_TRIGGER = re.compile(
    _LETTER_BEFORE + r"(?:highest|best|answer|final|winner|choice|chosen|choose|pick(?:ed)?"
    r"|select(?:ed)?|recommend(?:ed)?|prefer(?:red)?|go\s+with)" + _LETTER_AFTER,
    re.IGNORECASE,
)
_TRIGGER_WINDOW = 60  # characters after a trigger word searched for the colour
_CLAUSE_END = re.compile(r"[\n.!?;,|]")
_AFTER_COLOUR = re.compile(
    r"[\s*_`'\"]*(?:(?:trajectory|path|line|route|one|option|candidate)[\s*_`'\"]*)?"
    r"(?:(?:is|was|seems|looks|appears)(?:\s+to\s+be)?(?:\s+(?:clearly|definitely|probably|overall"
    r"|still|also))?\s+(?:the\s+)?(?:best|winner|top|highest|preferred)"
    r"|(?:has|gets|receives|earns)\s+the\s+highest|wins|scores\s+(?:the\s+)?highest)" + _LETTER_AFTER,
    re.IGNORECASE,
)
_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.DOTALL)
_BEST_KEYS = (
    "best",
    "best_color",
    "best_colour",
    "bestcolor",
    "best_trajectory",
    "answer",
    "final",
    "final_answer",
    "choice",
    "chosen",
    "winner",
    "highest",
    "selected",
)
_SCORES_KEYS = ("scores", "score", "ratings", "rating")


@dataclass(frozen=True)
class ParsedAnswer:
    """What a VLM answered. ``scores``: per image colour found with a score (out of 100).
    ``best``: the final colour if it is one of the image's. ``named``: the final colour named,
    shown or not. ``hallucination``: the final (or top-scored) colour is not in the image.
    ``unknown_colours``: the colours not in the image that were scored or named.
    ``parse_failure``: no colour found at all."""

    scores: dict[str, float]
    best: str | None
    named: str | None
    hallucination: bool
    parse_failure: bool
    raw: str
    unknown_colours: tuple[str, ...] = field(default_factory=tuple)

    @property
    def understood(self) -> bool:
        return not self.parse_failure and self.best is not None

    @property
    def message(self) -> str:
        if self.parse_failure:
            return "no colour found in the answer"
        if self.hallucination:
            return f"the answer names a colour not in the image ({self.named})"
        if self.best is None:
            return "the answer does not choose one colour"
        return ""

    def to_answer(self) -> Answer:
        """The answer as :class:`vlmplan.scoring.Answer` (``scores`` holds only the colours the
        model scored)."""
        return Answer(
            dict(self.scores), self.best if self.understood else None, understood=self.understood, message=self.message
        )


def parse_answer(text: str, colours: Sequence[str], *, palette: Sequence[str] = ALL_COLOUR_NAMES) -> ParsedAnswer:
    """Read per-colour scores and the final colour from a VLM's answer ``text``; ``colours`` are
    the colours shown in the image. Never raises on a string."""
    if not isinstance(text, str):
        raise TypeError(f"an answer must be a str, got {type(text).__name__}")
    shown = {str(c).strip().lower(): str(c) for c in colours}
    colour_re = _colour_regex(frozenset(shown), tuple(palette))

    def norm(s: str) -> str:
        return re.sub(r"\s+", " ", s.lower())

    found: dict[str, float] = {}
    final: str | None = None
    any_colour = False
    data = _load_json(text)
    if data is not None:
        found, final, any_colour = _from_json(data, colour_re, norm, shown)
    if not found and final is None:
        found, final, any_colour = _from_text(text, colour_re, norm, shown)

    named = final
    top_unknown = False
    if found:
        top = max(found.values())
        leaders = [c for c, s in found.items() if s == top]
        top_unknown = all(c not in shown for c in leaders)
        if named is None and len(leaders) == 1:
            named = leaders[0]
    unknown = tuple(dict.fromkeys(c for c in [*found, *([named] if named else [])] if c not in shown))
    hallucination = (named is not None and named not in shown) or top_unknown
    best = shown[named] if named is not None and named in shown else None
    return ParsedAnswer(
        scores={shown[c]: s for c, s in found.items() if c in shown},
        best=best,
        named=named,
        hallucination=hallucination,
        parse_failure=not any_colour,
        raw=text,
        unknown_colours=unknown,
    )


@functools.lru_cache(maxsize=256)
def _colour_regex(shown: frozenset[str], palette: tuple[str, ...]) -> re.Pattern:
    """The colour-word pattern of one set of shown colours (compiled once per set)."""
    words = {w.lower() for w in (*palette, *EXTRA_COLOUR_WORDS)} | set(shown)
    words.discard("")
    return re.compile(
        _LETTER_BEFORE
        + "("
        + "|".join(re.escape(w).replace(r"\ ", r"\s+") for w in sorted(words, key=len, reverse=True))
        + ")"
        + _LETTER_AFTER,
        re.IGNORECASE,
    )


# --- JSON ---------------------------------------------------------------------------------------


def _load_json(text: str) -> Any:
    candidates = [m.group(1) for m in _FENCE.finditer(text)] + [text]
    start, end = text.find("{"), text.rfind("}")
    if 0 <= start < end:
        candidates.append(text[start : end + 1])
    start, end = text.find("["), text.rfind("]")
    if 0 <= start < end:
        candidates.append(text[start : end + 1])
    for c in candidates:
        c = c.strip()
        if not c or c[0] not in "{[":
            continue
        try:
            data = json.loads(c)
        except (ValueError, RecursionError):
            continue
        if isinstance(data, (dict, list)):
            return data
    return None


def _from_json(data: Any, colour_re: re.Pattern, norm, shown) -> tuple[dict[str, float], str | None, bool]:
    found: dict[str, float] = {}
    final: str | None = None
    any_colour = False

    def colour_of(s: Any) -> str | None:
        if not isinstance(s, str):
            return None
        ms = [norm(m.group(1)) for m in colour_re.finditer(s)]
        if not ms:
            return None
        in_image = [m for m in ms if m in shown]
        return (in_image or ms)[0]

    def add_scores(obj: Any) -> None:
        nonlocal any_colour
        items: list[tuple[Any, Any]] = []
        if isinstance(obj, dict):
            items = list(obj.items())
        elif isinstance(obj, list):
            for e in obj:
                if isinstance(e, dict):
                    lower = {str(k).lower(): v for k, v in e.items()}
                    name = next(
                        (lower[k] for k in ("color", "colour", "name", "trajectory", "label") if k in lower), None
                    )
                    value = next((lower[k] for k in ("score", "rating", "value") if k in lower), None)
                    items.append((name, value))
        for k, v in items:
            c = colour_of(k)
            if c is None:
                continue
            any_colour = True
            s = _json_score(v)
            if s is not None:
                found[c] = s

    if isinstance(data, dict):
        lower = {str(k).strip().lower(): v for k, v in data.items()}
        for k in _SCORES_KEYS:
            if k in lower and isinstance(lower[k], (dict, list)):
                add_scores(lower[k])
                break
        else:
            add_scores(data)
        for k in _BEST_KEYS:
            if k in lower:
                final = colour_of(lower[k])
                if final is not None:
                    any_colour = True
                    break
    else:
        add_scores(data)
    return found, final, any_colour


def _json_score(v: Any) -> float | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, str):
        m = _SCORE.match(v.strip())
        if m:
            return _value(m)
    if isinstance(v, dict):
        lower = {str(k).lower(): x for k, x in v.items()}
        for k in ("score", "rating", "value"):
            if k in lower:
                return _json_score(lower[k])
    return None


# --- free text ----------------------------------------------------------------------------------


def _value(m: re.Match) -> float | None:
    try:
        value = float(m.group(1))
        if m.group(2) is not None:
            denominator = float(m.group(2))
            if denominator > 0 and denominator != 100:
                value = value * 100.0 / denominator
    except (ValueError, OverflowError):
        return None
    return value if math.isfinite(value) else None


def _from_text(text: str, colour_re: re.Pattern, norm, shown) -> tuple[dict[str, float], str | None, bool]:
    hits = [(m.start(), m.end(), norm(m.group(1))) for m in colour_re.finditer(text)]
    found: dict[str, float] = {}
    statements: list[tuple[int, str]] = []  # (position, colour)
    for i, (_start, end, colour) in enumerate(hits):
        stop = hits[i + 1][0] if i + 1 < len(hits) else len(text)
        newline = text.find("\n", end, stop)
        stop = newline if newline >= 0 else stop
        m = _SCORE.match(text, end, stop)
        if m:
            s = _value(m)
            if s is not None:
                found.pop(colour, None)
                found[colour] = s  # the last score of a colour wins (and moves to the end)
        if _AFTER_COLOUR.match(text, end):
            statements.append((end, colour))
    starts = [h[0] for h in hits]
    for t in _TRIGGER.finditer(text):
        window_end = min(len(text), t.end() + _TRIGGER_WINDOW)
        clause = _CLAUSE_END.search(text, t.end(), window_end)
        window_end = clause.start() if clause else window_end
        first = bisect.bisect_left(starts, t.end())
        last = bisect.bisect_left(starts, window_end, lo=first)
        inside = [h for h in hits[first:last] if h[1] <= window_end]
        if inside:
            in_image = [h for h in inside if h[2] in shown]
            h = (in_image or inside)[0]
            statements.append((h[1], h[2]))
    final = max(statements)[1] if statements else None
    return found, final, bool(hits)
