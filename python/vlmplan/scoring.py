"""Scorers: pick the shown candidate that matches an instruction, answering as a VLM is asked to
(a score out of 100 per trail colour, and the best colour).

A scorer gets a :class:`Shown` — the problem, the shown candidates in colour order, their colour
names and their images (rendered once by whoever shows them, or read from a dataset's files) —
and an instruction, and returns an :class:`Answer`. Scorers are named in one registry
(:func:`get_scorer`, :func:`register_scorer`, :func:`scorer_names`):

- ``geometric`` (the built-in default, no model needed): reads the instruction with the
  preference vocabulary and the scene's labels (:func:`vlmplan.preferences.parse`) and scores each
  candidate with the preferences' geometric scores. Automatic ground truth uses the same scores,
  so its accuracy on generated data is a **consistency check, not a result**.
- ``random``: seeded random scores — the chance baseline (1/k).
- ``openai``: a VLM on any OpenAI-compatible server with one of the query methods
  (:class:`vlmplan.vlm.scorer.VLMScorer`).

Your own: ``register_scorer("mine", factory)``; ``factory(**options)`` returns an object with
``name`` and ``answer(shown, instruction) -> Answer`` (and optionally ``close()``).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .errors import SettingsError
from .planning import Candidate
from .preferences import InstructionError, parse, score_candidates
from .problems import Problem


@dataclass(frozen=True)
class Answer:
    """A scorer's answer: per-colour scores out of 100, the best colour (None when the scorer
    could not answer), and a message saying why it could not. A model's answer also keeps its
    ``raw`` text and what it cost (tokens the server reported, HTTP requests sent)."""

    scores: dict[str, float]
    best: str | None
    understood: bool = True
    message: str = ""
    preferences: tuple[str, ...] = field(default_factory=tuple)
    raw: str | None = None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    requests: int = 0

    @property
    def text(self) -> str:
        """The model's answer text, or for an offline scorer its answer written out the way the
        study's prompt asks a VLM to answer."""
        if self.raw is not None:
            return self.raw
        if not self.understood:
            return f"I could not rate the trajectories: {self.message}"
        lines = [f"{name.capitalize()}: {score:.0f}/100" for name, score in self.scores.items()]
        return "\n".join(lines + [f"The color with the highest score is {self.best}."])


@runtime_checkable
class ImageSource(Protocol):
    """Images of one set of shown candidates, by layout name: ``png(layout)`` is a list of PNG
    files' bytes (one for ``single``/``single_top``/``gallery``, one per candidate for
    ``multi``)."""

    def png(self, layout: str) -> list[bytes]: ...


@dataclass(frozen=True)
class Shown:
    """What a scorer is shown for one instruction: the problem, the shown candidates in colour
    order (``candidates[i]`` is drawn in ``colours[i]``) and their images (None: no images; a
    scorer that needs them says so)."""

    problem: Problem
    candidates: tuple[Candidate, ...]
    colours: tuple[str, ...]
    images: ImageSource | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "candidates", tuple(self.candidates))
        object.__setattr__(self, "colours", tuple(self.colours))
        if len(self.candidates) != len(self.colours) or not self.candidates:
            raise SettingsError(f"{len(self.candidates)} candidates need as many colours, got {len(self.colours)}")

    def png(self, layout: str) -> list[bytes]:
        """The PNG bytes of a layout's images (:class:`SettingsError` when there are none)."""
        if self.images is None:
            raise SettingsError(f"this scorer needs the '{layout}' image(s), but none were given")
        return self.images.png(layout)


class Scorer(Protocol):
    name: str

    def answer(self, shown: Shown, instruction: str) -> Answer: ...


class GeometricScorer:
    """Answers from the geometric scores of the preferences the instruction states."""

    name = "geometric"

    def answer(self, shown: Shown, instruction: str) -> Answer:
        colours = shown.colours
        try:
            prefs = parse(instruction, shown.problem.scene)
        except InstructionError as e:
            return Answer({c: 0.0 for c in colours}, None, understood=False, message=str(e))
        scores = score_candidates(shown.problem, shown.candidates, prefs)
        best = colours[int(np.argmax(scores))]
        tied = [c for c, v in zip(colours, scores) if v == scores.max()]
        note = (
            f"{len(tied)} trails tie at {scores.max():.0f}/100 ({', '.join(tied)}): the instruction does "
            f"not decide between them; {best}, the first, is chosen"
            if len(tied) > 1
            else ""
        )
        return Answer(
            {c: float(round(s, 1)) for c, s in zip(colours, scores)},
            best,
            message=note,
            preferences=tuple(p.describe() for p in prefs),
        )


class RandomScorer:
    """Seeded random scores: the chance baseline."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def answer(self, shown: Shown, instruction: str) -> Answer:
        scores = self.rng.integers(0, 101, size=len(shown.colours)).astype(float)
        return Answer({c: float(s) for c, s in zip(shown.colours, scores)}, shown.colours[int(np.argmax(scores))])


#: The scorer registry: name → factory, or ``"module:attribute"`` of one (imported when asked for,
#: so naming a scorer never imports what the others need).
_REGISTRY: dict[str, Callable[..., Any] | str] = {
    "geometric": GeometricScorer,
    "random": RandomScorer,
    "openai": "vlmplan.vlm.scorer:VLMScorer.from_options",
}


def register_scorer(name: str, factory: Callable[..., Any] | str, *, replace: bool = False) -> None:
    """Adds a scorer: ``factory(**options)`` returns it (or ``"module:attribute"`` naming the
    factory). A name already taken needs ``replace=True``."""
    if not isinstance(name, str) or not name:
        raise SettingsError(f"a scorer name must be a non-empty string, got {name!r}")
    if name in _REGISTRY and not replace:
        raise SettingsError(f"a scorer '{name}' is already registered; pass replace=True to replace it")
    _REGISTRY[name] = factory


def scorer_names() -> list[str]:
    """The registered scorers' names."""
    return list(_REGISTRY)


def _resolve(ref: Callable[..., Any] | str) -> Callable[..., Any]:
    if not isinstance(ref, str):
        return ref
    module, _, attr = ref.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def get_scorer(name: str | Scorer, **options: Any) -> Scorer:
    """A scorer by registered name, built with ``options`` (``random``: ``seed``; ``openai``: see
    :meth:`vlmplan.vlm.scorer.VLMScorer.from_options`); a scorer object is returned as it is."""
    if not isinstance(name, str):
        if options:
            raise SettingsError("options can only be given with a scorer's name")
        return name
    if name not in _REGISTRY:
        raise SettingsError(f"unknown scorer '{name}'; available: {', '.join(_REGISTRY)}")
    factory = _resolve(_REGISTRY[name])
    try:
        inspect.signature(factory).bind(**options)
    except TypeError as e:
        raise SettingsError(f"scorer '{name}' does not take these options: {e}") from None
    except ValueError:  # no signature to check (a builtin): let the call decide
        pass
    return factory(**options)


def close_scorer(scorer: Any) -> None:
    """Closes a scorer that holds resources (a VLM client); a no-op for the others."""
    close = getattr(scorer, "close", None)
    if callable(close):
        close()


__all__ = [
    "Answer",
    "Shown",
    "ImageSource",
    "Scorer",
    "GeometricScorer",
    "RandomScorer",
    "register_scorer",
    "scorer_names",
    "get_scorer",
    "close_scorer",
]
