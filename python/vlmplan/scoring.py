"""Scorers: pick the shown candidate that matches an instruction, answering as a VLM would
(a score out of 100 per trail colour, and the best colour).

- ``geometric`` (the built-in default, no model needed): reads the instruction with the
  preference vocabulary and the scene's labels (:func:`vlmplan.preferences.parse`) and scores each
  candidate with the preferences' geometric scores. Automatic ground truth uses the same scores,
  so its accuracy on generated data is a **consistency check, not a result**.
- ``random``: seeded random scores — the chance baseline (1/k).

VLM scorers over HTTP come in a later stage; they answer through the same :class:`Answer`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np

from .errors import SettingsError
from .planning import Candidate, Problem
from .preferences import InstructionError, parse, score_candidates


@dataclass(frozen=True)
class Answer:
    """A scorer's answer: per-colour scores out of 100, the best colour (None when the scorer
    could not answer), and a message saying why it could not."""

    scores: dict[str, float]
    best: str | None
    understood: bool = True
    message: str = ""
    preferences: tuple[str, ...] = field(default_factory=tuple)

    @property
    def text(self) -> str:
        """The answer written out the way the study's prompt asks a VLM to answer."""
        if not self.understood:
            return f"I could not rate the trajectories: {self.message}"
        lines = [f"{name.capitalize()}: {score:.0f}/100" for name, score in self.scores.items()]
        return "\n".join(lines + [f"The color with the highest score is {self.best}."])


class Scorer(Protocol):
    name: str

    def answer(self, problem: Problem, shown: Sequence[Candidate], colours: Sequence[str],
               instruction: str) -> Answer: ...


class GeometricScorer:
    """Answers from the geometric scores of the preferences the instruction states."""

    name = "geometric"

    def answer(self, problem: Problem, shown: Sequence[Candidate], colours: Sequence[str],
               instruction: str) -> Answer:
        _check(shown, colours)
        try:
            prefs = parse(instruction, problem.scene)
        except InstructionError as e:
            return Answer({c: 0.0 for c in colours}, None, understood=False, message=str(e))
        scores = score_candidates(problem, shown, prefs)
        best = colours[int(np.argmax(scores))]
        return Answer({c: float(round(s, 1)) for c, s in zip(colours, scores)}, best,
                      preferences=tuple(p.describe() for p in prefs))


class RandomScorer:
    """Seeded random scores: the chance baseline."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def answer(self, problem: Problem, shown: Sequence[Candidate], colours: Sequence[str],
               instruction: str) -> Answer:
        _check(shown, colours)
        scores = self.rng.integers(0, 101, size=len(colours)).astype(float)
        return Answer({c: float(s) for c, s in zip(colours, scores)}, colours[int(np.argmax(scores))])


SCORERS = {"geometric": GeometricScorer, "random": RandomScorer}


def get_scorer(name: str, **kwargs) -> Scorer:
    """A scorer by name: ``geometric`` or ``random``."""
    if name not in SCORERS:
        raise SettingsError(f"unknown scorer '{name}'; available: {', '.join(SCORERS)}")
    return SCORERS[name](**kwargs)


def _check(shown: Sequence[Candidate], colours: Sequence[str]) -> None:
    if len(shown) != len(colours) or not shown:
        raise SettingsError(f"{len(shown)} candidates need as many colours, got {len(colours)}")
