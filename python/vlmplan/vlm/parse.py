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
* A final statement that names **several colours** as best — ``The best are red and blue``,
  ``Red or blue is the best``, ``Red and blue are the best``, ``red and blue tie`` — chooses
  nothing either, in whatever order they are written: ``best`` is None, ``several`` lists them and
  the answer is not understood. (Scores tied at the top followed by a statement naming *one* colour
  are that colour: the model broke its tie. A list that goes on as a new clause, ``the best is red
  and blue is the worst``, names red.)
* Scores keep their sign (``Red: -50`` is -50). A score outside 0..100 — ``-50``, ``250/100``,
  JSON ``100000`` — means the answer did not use the scale asked for: it is a *parse failure*
  (``out_of_range`` lists the scores) and chooses nothing, even with a final statement; it is never
  clipped into a choice.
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
# A score may be negative: a minus sign (ASCII or U+2212) right before the digits, itself after a
# space, ':', '=' or an opening bracket ("Red: -50", "| red | -5 |"); "Blue - 70" is a dash.
_SIGNED = r"((?:(?<![^\s:=(\[|*_`'\"])[-\u2212])?\d{1,6}(?:\.\d{1,6})?)"
# What may stand between a colour and its score: markdown, punctuation and a few filler words.
_GAP = (
    r"(?:[\s*_`'\"\[\]()|:=~\-\u2013\u2014>,]"
    r"|(?:trajectory|trajectories|path|line|route|one|option|candidate|scores?|scored|rating"
    r"|rated|gets?|got|has|is|with|an?|of|at|receives?|earns?|deserves?)" + _LETTER_AFTER + r")"
    r"{0,24}?"
)
_SCORE = re.compile(_GAP + _SIGNED + r"(?:\s*(?:/|out\s+of)\s*" + _NUM + r"|\s*(%))?", re.IGNORECASE)
_TRIGGER = re.compile(
    _LETTER_BEFORE + r"(?:highest|best|answer|final|winner|choice|chosen|choose|pick(?:ed)?"
    r"|select(?:ed)?|recommend(?:ed)?|prefer(?:red)?|go\s+with)" + _LETTER_AFTER,
    re.IGNORECASE,
)
_TRIGGER_WINDOW = 60  # characters after a trigger word searched for the colour
_CLAUSE_END = re.compile(r"[\n.!?;,|]")
#: The nouns a colour may stand before ("the red trajectory", "red and blue paths").
_LIST_NOUN = r"(?:trajector(?:y|ies)|paths?|lines?|routes?|ones?|options?|candidates?)"
_AFTER_COLOUR = re.compile(
    r"[\s*_`'\"]*(?:" + _LIST_NOUN + r"[\s*_`'\"]*)?"
    r"(?:(?:both|all|each)\s+)?"
    r"(?:(?P<verb>is|was|are|were|seems?|looks?|appears?)(?:\s+to\s+be)?(?:\s+(?:clearly|definitely|probably"
    r"|overall|still|also|both|equally|jointly))?\s+(?:the\s+)?(?:best|winners?|top|highest|preferred)"
    r"|(?P<has>has|have|gets|get|receives|receive|earns|earn)\s+(?:both\s+)?the\s+highest"
    r"|(?P<wins>wins|win)|scores\s+(?:the\s+)?highest"
    r"|(?P<tie>tie[ds]?|(?:are|were)\s+(?:both\s+)?(?:tied|equal(?:ly\s+good)?)))" + _LETTER_AFTER,
    re.IGNORECASE,
)
#: Verbs of :data:`_AFTER_COLOUR` that take several colours ("red and blue are the best").
_PLURAL_VERBS = frozenset({"are", "were", "seem", "look", "appear", "have", "get", "receive", "earn", "win"})
# What joins the colours of a list ("red and blue", "red, blue or green", "red/blue", "the red
# and the blue trajectories"): the text between two colour words, on one line.
_FILL = r"[ \t*_`'\"()\[\]]*"
_JOIN = re.compile(
    rf"{_FILL}(?:{_LIST_NOUN}{_LETTER_AFTER}{_FILL})?(?P<comma>,)?{_FILL}"
    rf"(?:(?P<conj>(?:and|or|nor|plus|as\s+well\s+as){_LETTER_AFTER}|[&/+]){_FILL})?"
    rf"(?:(?:both|either|also)\s+)?(?:the{_LETTER_AFTER}{_FILL})?",
    re.IGNORECASE,
)
# A colour that starts a new clause is not part of the list before it ("the best is red and blue
# is the worst").
_NEW_CLAUSE = re.compile(
    r"[ \t*_`'\"]*(?:(?:trajectory|path|line|route|one|option|candidate)[ \t*_`'\"]*)?"
    r"(?:is|was|has|scores?|scored|gets|got|comes|came|ranks?|ranked|seems|looks|appears|performs"
    r"|avoids|goes|takes|passes|stays|keeps|does|would|could|should|might|can|will|isn't|doesn't)" + _LETTER_AFTER,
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
    """What a VLM answered. ``scores``: per image colour found with a score (as read, sign kept;
    out of 100). ``best``: the final colour if it is one of the image's and the answer is usable.
    ``named``: the final colour named, shown or not. ``hallucination``: the final (or top-scored)
    colour, or one of ``several``, is not in the image. ``unknown_colours``: the colours not in the
    image that were scored or named. ``several``: the colours a final statement names together as
    best (no choice). ``out_of_range``: ``(colour, score)`` of scores outside 0..100.
    ``parse_failure``: no colour found at all, or a score out of range."""

    scores: dict[str, float]
    best: str | None
    named: str | None
    hallucination: bool
    parse_failure: bool
    raw: str
    unknown_colours: tuple[str, ...] = field(default_factory=tuple)
    several: tuple[str, ...] = field(default_factory=tuple)
    out_of_range: tuple[tuple[str, float], ...] = field(default_factory=tuple)

    @property
    def understood(self) -> bool:
        return not self.parse_failure and self.best is not None

    @property
    def message(self) -> str:
        if self.out_of_range:
            shown = ", ".join(f"{c} {s:g}" for c, s in self.out_of_range)
            return f"score out of range (0..100): {shown}"
        if self.parse_failure:
            return "no colour found in the answer"
        if self.several:
            return f"the answer names several colours as best ({', '.join(self.several)})"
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


#: Scores are out of 100; a little slack for a rescaled score (``8.5/10``) rounding.
_SCORE_RANGE = (0.0, 100.0 + 1e-9)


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
    several: tuple[str, ...] = ()
    any_colour = False
    data = _load_json(text)
    if data is not None:
        found, final, several, any_colour = _from_json(data, colour_re, norm, shown)
    if not found and final is None and not several:
        found, final, several, any_colour = _from_text(text, colour_re, norm, shown)

    named = None if several else final
    top_unknown = False
    if found:
        top = max(found.values())
        leaders = [c for c, s in found.items() if s == top]
        top_unknown = all(c not in shown for c in leaders)
        if named is None and not several and len(leaders) == 1:
            named = leaders[0]
    out_of_range = tuple((c, s) for c, s in found.items() if not _SCORE_RANGE[0] <= s <= _SCORE_RANGE[1])
    unknown = tuple(dict.fromkeys(c for c in [*found, *([named] if named else []), *several] if c not in shown))
    hallucination = (named is not None and named not in shown) or top_unknown or any(c not in shown for c in several)
    usable = not several and not out_of_range
    best = shown[named] if usable and named is not None and named in shown else None
    return ParsedAnswer(
        scores={shown[c]: s for c, s in found.items() if c in shown},
        best=best,
        named=named,
        hallucination=hallucination,
        parse_failure=not any_colour or bool(out_of_range),
        raw=text,
        unknown_colours=unknown,
        several=tuple(shown.get(c, c) for c in several),
        out_of_range=tuple((shown.get(c, c), s) for c, s in out_of_range),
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


def _from_json(
    data: Any, colour_re: re.Pattern, norm, shown
) -> tuple[dict[str, float], str | None, tuple[str, ...], bool]:
    found: dict[str, float] = {}
    final: str | None = None
    several: tuple[str, ...] = ()
    any_colour = False

    def colour_of(s: Any) -> str | None:
        if not isinstance(s, str):
            return None
        ms = [norm(m.group(1)) for m in colour_re.finditer(s)]
        if not ms:
            return None
        in_image = [m for m in ms if m in shown]
        return (in_image or ms)[0]

    def best_of(v: Any) -> tuple[str | None, tuple[str, ...]]:
        """The colour a "best" value names, or the several it names together."""
        if isinstance(v, str):
            hits = _hits(v, colour_re, norm)
            if not hits:
                return None, ()
            _, colour, names = _window_statement(v, hits, 0, len(hits), shown)
            return colour, names
        if isinstance(v, list):  # ["red", "blue"]: several; ["red"]: red
            picks = [best_of(x) for x in v[:_MAX_LIST] if isinstance(x, str)]
            names = tuple(dict.fromkeys(c for colour, more in picks for c in ([colour] if colour else list(more))))
            if len(names) > 1:
                return None, names
            return (names[0] if names else None), ()
        return None, ()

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
                final, several = best_of(lower[k])
                if final is not None or several:
                    any_colour = True
                    break
    else:
        add_scores(data)
    return found, final, several, any_colour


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
        value = float(m.group(1).replace("\u2212", "-"))
        if m.group(2) is not None:
            denominator = float(m.group(2))
            if denominator > 0 and denominator != 100:
                value = value * 100.0 / denominator
    except (ValueError, OverflowError):
        return None
    return value if math.isfinite(value) else None


#: The longest list of colours read as one (a trail palette has 12 colours).
_MAX_LIST = 16
Statement = tuple[int, str | None, tuple[str, ...]]  # (position, colour, or the several colours named)


def _hits(text: str, colour_re: re.Pattern, norm) -> list[tuple[int, int, str]]:
    return [(m.start(), m.end(), norm(m.group(1))) for m in colour_re.finditer(text)]


def _join(text: str, hits: list[tuple[int, int, str]], j: int) -> re.Match | None:
    """How ``hits[j]`` and ``hits[j + 1]`` are joined as a list (a comma or a conjunction), or None."""
    m = _JOIN.fullmatch(text, hits[j][1], hits[j + 1][0])
    if m is None or (m.group("comma") is None and m.group("conj") is None):
        return None
    return m


def _list_from(text: str, hits: list[tuple[int, int, str]], start: int) -> tuple[list[int], bool]:
    """The hits of the colour list that starts at ``hits[start]``, and whether a conjunction (not
    only commas) joins it. A last colour that starts a new clause is left out."""
    chain, conj = [start], [False]
    while chain[-1] + 1 < len(hits) and len(chain) < _MAX_LIST:
        m = _join(text, hits, chain[-1])
        if m is None:
            break
        chain.append(chain[-1] + 1)
        conj.append(m.group("conj") is not None)
    while len(chain) > 1 and _NEW_CLAUSE.match(text, hits[chain[-1]][1]):
        chain.pop()
        conj.pop()
    return chain, any(conj)


def _window_statement(text: str, hits: list[tuple[int, int, str]], first: int, last: int, shown) -> Statement:
    """The statement a trigger word's window (``hits[first:last]``) makes: its image colour (else
    its first colour), or — when that colour is in a list joined by "and"/"or" — the list's
    colours (several named as best: no choice)."""
    k = next((i for i in range(first, last) if hits[i][2] in shown), first)
    start = k
    while start > first and k - start < _MAX_LIST and _join(text, hits, start - 1) is not None:
        start -= 1
    chain, conj = _list_from(text, hits, start)
    names = tuple(dict.fromkeys(hits[i][2] for i in chain))
    if conj and len(names) > 1 and k in chain:
        return hits[chain[-1]][1], None, names
    return hits[k][1], hits[k][2], ()


def _after_statement(text: str, hits: list[tuple[int, int, str]], i: int, m: re.Match) -> Statement:
    """The statement of a colour followed by "is the best" (:data:`_AFTER_COLOUR`): that colour,
    or the colours before it joined to it ("red or blue is the best", "red, blue and green are the
    best": no choice), or every colour of a tie ("red and blue tie", "red ties with blue")."""
    verb = (m.group("verb") or m.group("has") or m.group("wins") or "").lower()
    tie = m.group("tie") is not None
    plural = tie or verb in _PLURAL_VERBS
    start = i
    while start > 0 and i - start < _MAX_LIST:
        j = _join(text, hits, start - 1)
        # "I like red, and blue is the best": only a plural verb takes a list with commas
        if j is None or not (plural or (j.group("comma") is None and j.group("conj") is not None)):
            break
        start -= 1
    names = [hits[x][2] for x in range(start, i + 1)]
    if tie:  # the colours it ties with, to the end of the clause
        clause = _CLAUSE_END.search(text, m.end())
        stop = clause.start() if clause else len(text)
        x = i + 1
        while x < len(hits) and hits[x][0] < stop and len(names) < _MAX_LIST:
            names.append(hits[x][2])
            x += 1
    several = tuple(dict.fromkeys(names))
    if tie or len(several) > 1:
        return hits[i][1], None, several
    return hits[i][1], hits[i][2], ()


def _from_text(
    text: str, colour_re: re.Pattern, norm, shown
) -> tuple[dict[str, float], str | None, tuple[str, ...], bool]:
    hits = _hits(text, colour_re, norm)
    found: dict[str, float] = {}
    statements: list[Statement] = []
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
        after = _AFTER_COLOUR.match(text, end)
        if after:
            statements.append(_after_statement(text, hits, i, after))
    starts = [h[0] for h in hits]
    for t in _TRIGGER.finditer(text):
        window_end = min(len(text), t.end() + _TRIGGER_WINDOW)
        clause = _CLAUSE_END.search(text, t.end(), window_end)
        window_end = clause.start() if clause else window_end
        first = bisect.bisect_left(starts, t.end())
        last = bisect.bisect_left(starts, window_end, lo=first)
        while last > first and hits[last - 1][1] > window_end:
            last -= 1
        if last > first:
            statements.append(_window_statement(text, hits, first, last, shown))
    if not statements:
        return found, None, (), bool(hits)
    # the last statement; at one position a statement naming several colours wins
    _, final, several = max(statements, key=lambda st: (st[0], bool(st[2])))
    return found, final, several, bool(hits)
