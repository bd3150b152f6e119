"""Automatic ground truth: instructions whose best candidate is clear to a careful reader.

For a problem's k shown candidates, every preference of the vocabulary that applies to the scene
(proximity to each uniquely labelled object, gaps between nearby pairs, and every path style) is
judged on the candidates' drawn trails by its rule (:func:`vlmplan.preferences.judge`: the rule
must apply — not be moot — and its best trail must beat the runner-up by the rule's absolute and
relative margins). A preference that passes is written as an instruction from a template, with
the best candidate as its ground truth; one that fails is kept with its reason
(:func:`judge_all`), which dataset builds count. Human annotations (CSV or JSONL with problem id,
instruction and colour) can be imported to override or extend the automatic ones.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np

from .errors import AnnotationError
from .planning import Candidate
from .preferences import VOCABULARY, Judgement, Preference, context, goal_landmark, judge, write_instruction
from .problems import Problem

#: Labels never used as the object of a proximity preference (besides the arm's support).
NOT_PREFERENCE_OBJECTS = {"wall", "floor"}
#: Objects further apart than this (centre to centre, metres) are not offered as a "between" pair.
BETWEEN_MAX_GAP = {"navigation": 3.0, "manipulation": 0.5}


@dataclass(frozen=True)
class GroundTruth:
    """An instruction and the shown candidate it describes."""

    preference: Preference
    instruction: str
    truth: int  # position of the true candidate among the shown ones
    scores: tuple[float | None, ...]  # the rule's value of every shown candidate (None: cannot be credited)
    margin: float  # best minus runner-up

    @property
    def type(self) -> str:
        return self.preference.type


def candidate_preferences(problem: Problem) -> list[Preference]:
    """Every preference of the vocabulary that applies to the problem's scene and task. The object
    the instruction names as the goal is not also a preference's object ("head to the island,
    passing close to the island" says nothing every path does not do), nor is the table the arm
    stands on."""
    scene = problem.scene
    counts: dict[str, int] = {}
    for o in scene.objects:
        counts[o.label] = counts.get(o.label, 0) + 1
    goal = goal_landmark(problem)
    support = set(getattr(problem.world, "support_ids", ()) or ())
    unique = [
        o
        for o in scene.objects
        if counts[o.label] == 1 and o.label not in NOT_PREFERENCE_OBJECTS and o.label != goal and o.id not in support
    ]
    max_gap = BETWEEN_MAX_GAP[problem.task]
    out: list[Preference] = []
    for kind in VOCABULARY.values():
        if problem.task not in kind.tasks:
            continue
        if kind.objects == 0:
            out.append(Preference(kind.name))
        elif kind.objects == 1:
            out += [Preference(kind.name, (o.label,)) for o in unique]
        else:
            for a, b in combinations(unique, 2):
                gap = float(np.hypot(a.center[0] - b.center[0], a.center[1] - b.center[1]))
                if a.obstacle and b.obstacle and gap <= max_gap:
                    out.append(Preference(kind.name, (a.label, b.label)))
    return out


def judge_all(problem: Problem, shown: Sequence[Candidate]) -> list[tuple[Preference, Judgement]]:
    """Every candidate preference of the problem judged on the shown candidates' trails."""
    ctxs = [context(problem, c) for c in shown]
    return [(pref, judge(pref, ctxs)) for pref in candidate_preferences(problem)]


def annotate(
    problem: Problem,
    shown: Sequence[Candidate],
    *,
    seed: int = 0,
    max_items: int | None = None,
    types: Iterable[str] = ("proximity", "style"),
    judged: Sequence[tuple[Preference, Judgement]] | None = None,
) -> list[GroundTruth]:
    """Ground-truth instructions for the shown candidates, in a seeded order (at most
    ``max_items``; each preference kind at most once per problem, so a problem's items differ).
    ``judged``: :func:`judge_all`'s result, when the caller has it already."""
    rng = np.random.default_rng(seed)
    wanted = set(types)
    found: list[GroundTruth] = []
    for pref, j in judged if judged is not None else judge_all(problem, shown):
        if pref.type not in wanted or j.truth is None:
            continue
        found.append(GroundTruth(pref, "", j.truth, j.values, float(j.margin)))
    order = rng.permutation(len(found))
    out: list[GroundTruth] = []
    used_kinds: set[str] = set()
    for i in order:
        g = found[i]
        if g.preference.kind in used_kinds:
            continue
        used_kinds.add(g.preference.kind)
        text = write_instruction(g.preference, problem, rng)
        out.append(GroundTruth(g.preference, text, g.truth, g.scores, g.margin))
        if max_items is not None and len(out) >= max_items:
            break
    return out


def colour_order(k: int, truth: int, target_position: int, rng: np.random.Generator) -> list[int]:
    """A seeded order of the k shown candidates (which gets palette colour 0, 1, …) that puts
    the true candidate at ``target_position``: cycling the target over a dataset spreads the
    true colours evenly over palette positions, so "always answer red" scores 1/k."""
    others = [i for i in range(k) if i != truth]
    rng.shuffle(others)
    others.insert(target_position % k, truth)
    return others


@dataclass(frozen=True)
class HumanAnnotation:
    problem_id: str
    instruction: str
    colour: str


def load_human_annotations(path: str | Path) -> list[HumanAnnotation]:
    """Reads annotations from CSV (header ``problem_id,instruction,colour``) or JSONL (one
    object with those keys per line). Errors name the file, line and field."""
    p = Path(path)
    if p.suffix.lower() not in (".csv", ".jsonl"):
        raise AnnotationError(f"annotations file {p} must be .csv or .jsonl")
    try:
        text = p.read_text(encoding="utf-8-sig")  # a spreadsheet's CSV may start with a BOM
    except OSError as e:
        raise AnnotationError(f"cannot read annotations file {p}: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise AnnotationError(f"annotations file {p} is not UTF-8 text (byte {e.start}); save it as UTF-8") from None
    rows: list[tuple[int, dict]] = []
    if p.suffix.lower() == ".jsonl":
        for n, line in enumerate(text.splitlines(), 1):
            if line.strip():
                try:
                    rows.append((n, json.loads(line)))
                except json.JSONDecodeError as e:
                    raise AnnotationError(f"{p} line {n}: not valid JSON ({e.msg})") from None
    else:
        rows = [(n, r) for n, r in enumerate(csv.DictReader(text.splitlines()), 2)]
    out = []
    for n, row in rows:
        if not isinstance(row, dict):
            raise AnnotationError(f"{p} line {n}: expected an object with problem_id, instruction, colour")
        for key in ("problem_id", "instruction", "colour"):
            if not isinstance(row.get(key), str) or not row[key].strip():
                raise AnnotationError(f"{p} line {n}: field '{key}' is missing or empty")
        out.append(
            HumanAnnotation(row["problem_id"].strip(), row["instruction"].strip(), row["colour"].strip().lower())
        )
    return out
