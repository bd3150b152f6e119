"""Language preferences over motion, coded once: what each preference means geometrically, how it
is phrased, and how an instruction is read back into preferences.

Every preference has a **geometric score** of a candidate's workspace trail (higher = matches
better), computed from features the Rust core measures along the trail
(:func:`vlmplan._core.trail_features`, ``world.trail_clearances``, :func:`vlmplan._core.side_of`,
:func:`vlmplan._core.segment_crossings`). Automatic ground truth (which candidate an instruction
describes) and the offline ``geometric`` scorer both use these scores, so they can never disagree
about what "stay away from the lamp" means.

Object proximity: ``away_from`` X, ``close_to`` X, ``between`` X and Y, ``left_of`` / ``right_of``
X (as seen along the motion: passing left of X keeps X on the robot's right), ``not_over`` X (the
hand, or the base, never above X). Path style: ``straight``, ``curved``, ``zigzag`` (wavy),
``shortest``, ``longest``, ``smooth``.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import _core
from .errors import InstructionError
from .planning import Candidate
from .problems import Problem
from .scene import Scene

PROXIMITY = "proximity"
STYLE = "style"


@dataclass
class TrailContext:
    """What the scores read: one candidate's trail and its measured features."""

    trail: np.ndarray
    features: dict[str, float]
    clearances: dict[str, dict[str, float]]
    scene: Scene

    def ids(self, label: str) -> list[str]:
        return [o.id for o in self.scene.objects if o.label == label or o.id == label]  # type: ignore[misc]

    def clearance(self, label: str, key: str = "min") -> float:
        """The smallest ``key`` clearance to any object with this label (or id)."""
        return min(self.clearances[i][key] for i in self.ids(label))

    def center(self, label: str) -> tuple[float, float]:
        objs = [o for o in self.scene.objects if o.label == label or o.id == label]
        if len(objs) != 1:
            raise InstructionError(f"'{label}' names {len(objs)} objects; a side or a gap needs exactly one")
        return (objs[0].center[0], objs[0].center[1])


def context(problem: Problem, candidate: Candidate) -> TrailContext:
    """Measures a candidate's trail (base path for navigation, end-effector path for the arm)."""
    trail = candidate.trail
    trail = np.ascontiguousarray(trail, dtype=float)
    return TrailContext(trail, _core.trail_features(trail), problem.world.trail_clearances(trail), problem.scene)


@dataclass(frozen=True)
class PreferenceKind:
    """One entry of the vocabulary: its name, type, number of objects, geometric score, the
    phrasings used to write instructions, and the patterns that read them back."""

    name: str
    type: str
    objects: int
    score: Callable[[TrailContext, Sequence[str]], float]
    templates: tuple[str, ...]
    patterns: tuple[str, ...] = ()
    navigation_only: bool = False
    manipulation_only: bool = False
    #: Ground truth needs the best candidate to beat the runner-up by at least this much of the
    #: score (navigation units: metres, radians, counts) ...
    margin: float = 0.0
    #: ... (the same for the arm, whose trails are shorter) ...
    arm_margin: float = 0.0
    #: ... and by at least this share of the best-to-worst spread.
    relative_margin: float = 0.25


def _between(ctx: TrailContext, objs: Sequence[str]) -> float:
    crossings = _core.segment_crossings(ctx.trail, ctx.center(objs[0]), ctx.center(objs[1]))
    # crossing the gap wins; among paths that do, the one keeping clear of both is better
    return float(crossings > 0) + 0.01 * min(ctx.clearance(objs[0]), ctx.clearance(objs[1]))


def _side(sign: float) -> Callable[[TrailContext, Sequence[str]], float]:
    # left_of X: X is on the right of the motion, side_of(...) == -1
    def score(ctx: TrailContext, objs: Sequence[str]) -> float:
        side = _core.side_of(ctx.trail, ctx.center(objs[0]))
        return -sign * side + 0.01 * ctx.clearance(objs[0])

    return score


def _straightness(f: dict[str, float]) -> float:
    return f["chord"] / f["length"] if f["length"] > 0 else 1.0


VOCABULARY: dict[str, PreferenceKind] = {
    k.name: k
    for k in [
        PreferenceKind(
            "away_from",
            PROXIMITY,
            1,
            lambda c, o: c.clearance(o[0]),
            (
                "{go}, staying away from the {x}",
                "{go} but keep clear of the {x}",
                "{go} while keeping far from the {x}",
                "stay away from the {x} on the way",
            ),
            (
                r"(?:stay|keep|keeping|staying) (?:well )?(?:away|clear|far) from the {x}",
                r"keep(?:ing)? clear of the {x}",
                r"avoid(?:ing)? (?:going near |getting close to )?the {x}",
            ),
            margin=0.25,
            arm_margin=0.04,
        ),
        PreferenceKind(
            "close_to",
            PROXIMITY,
            1,
            lambda c, o: -c.clearance(o[0]),
            ("{go}, passing close to the {x}", "{go} and pass by the {x} on the way", "{go}, staying near the {x}"),
            (
                r"(?:pass|passing|go|going|stay|staying|move|moving) (?:close to|near|by) the {x}",
                r"close to the {x}",
                r"near the {x}",
            ),
            margin=0.25,
            arm_margin=0.04,
        ),
        PreferenceKind(
            "between",
            PROXIMITY,
            2,
            _between,
            ("{go}, passing between the {x} and the {y}", "{go} through the gap between the {x} and the {y}"),
            (r"between the {x} and the {y}",),
            margin=0.5,
            arm_margin=0.5,
        ),
        PreferenceKind(
            "left_of",
            PROXIMITY,
            1,
            _side(+1.0),
            ("{go}, passing to the left of the {x}", "{go}, keeping the {x} on your right"),
            (r"(?:to the )?left (?:side )?of the {x}", r"keep(?:ing)? the {x} on (?:your|the) right"),
            margin=1.0,
            arm_margin=1.0,
        ),
        PreferenceKind(
            "right_of",
            PROXIMITY,
            1,
            _side(-1.0),
            ("{go}, passing to the right of the {x}", "{go}, keeping the {x} on your left"),
            (r"(?:to the )?right (?:side )?of the {x}", r"keep(?:ing)? the {x} on (?:your|the) left"),
            margin=1.0,
            arm_margin=1.0,
        ),
        PreferenceKind(
            "not_over",
            PROXIMITY,
            1,
            lambda c, o: -max(c.clearances[i]["over"] for i in c.ids(o[0])),
            ("{go} without moving the hand over the {x}", "{go}, avoiding passing over the {x}"),
            (r"(?:not|never|without|avoid(?:ing)?) (?:\w+ ){0,3}over the {x}",),
            manipulation_only=True,
            margin=0.15,
            arm_margin=0.15,
        ),
        PreferenceKind(
            "straight",
            STYLE,
            0,
            lambda c, o: _straightness(c.features) - 0.02 * c.features["total_turning"],
            ("{go} in a straight line", "{go} as straight as you can"),
            (r"straight",),
            margin=0.04,
            arm_margin=0.04,
        ),
        PreferenceKind(
            "curved",
            STYLE,
            0,
            # an arc keeps turning one way: its net turning is its whole turning
            lambda c, o: c.features["net_turning"] - 0.1 * (c.features["total_turning"] - c.features["net_turning"]),
            ("{go} along a curved path", "{go} in a wide arc"),
            (r"\bcurv", r"\barc\b"),
            margin=0.4,
            arm_margin=0.4,
        ),
        PreferenceKind(
            "zigzag",
            STYLE,
            0,
            lambda c, o: c.features["turn_sign_changes"] + 0.01 * c.features["total_turning"],
            ("{go} in a zigzag", "{go} along a wavy path", "{go}, weaving from side to side"),
            (r"zig-?zag", r"wav(?:y|e)", r"weav"),
            margin=1.5,
            arm_margin=1.5,
        ),
        PreferenceKind(
            "shortest",
            STYLE,
            0,
            lambda c, o: -c.features["length"],
            ("{go} by the shortest path", "{go} as directly as possible"),
            (r"shortest", r"as directly as"),
            margin=0.8,
            arm_margin=0.1,
        ),
        PreferenceKind(
            "longest",
            STYLE,
            0,
            lambda c, o: c.features["length"],
            ("{go} by the longest route", "{go}, taking the long way round"),
            (r"longest", r"long way"),
            margin=0.8,
            arm_margin=0.1,
        ),
        PreferenceKind(
            "smooth",
            STYLE,
            0,
            lambda c, o: -c.features["max_turn"],
            ("{go} smoothly, without sharp turns", "{go} with gentle turns only"),
            (r"smooth", r"without sharp turns", r"gentle turns"),
            margin=0.15,
            arm_margin=0.15,
        ),
    ]
}


@dataclass(frozen=True)
class Preference:
    """A preference of the vocabulary applied to objects (labels or ids of the scene)."""

    kind: str
    objects: tuple[str, ...] = field(default_factory=tuple)

    @property
    def entry(self) -> PreferenceKind:
        return VOCABULARY[self.kind]

    @property
    def type(self) -> str:
        return self.entry.type

    def score(self, ctx: TrailContext) -> float:
        return float(self.entry.score(ctx, self.objects))

    def describe(self) -> str:
        return f"{self.kind}({', '.join(self.objects)})" if self.objects else self.kind


def _label_pattern(scene: Scene) -> str:
    labels = sorted({o.label for o in scene.objects} | {o.id for o in scene.objects if o.id}, key=len, reverse=True)
    return (
        "("
        + "|".join(re.escape(lab.replace("_", " ")) + ("|" + re.escape(lab) if "_" in lab else "") for lab in labels)
        + ")"
    )


def parse(instruction: str, scene: Scene) -> list[Preference]:
    """The preferences an instruction states, read with the vocabulary's patterns and the scene's
    labels. Raises :class:`InstructionError` when it names none."""
    text = " ".join(instruction.lower().replace(",", " ").split())
    labels = _label_pattern(scene)
    found: list[tuple[int, Preference]] = []
    for kind in VOCABULARY.values():
        for pattern in kind.patterns:
            regex = pattern.replace("{x}", labels).replace("{y}", labels)
            m = re.search(regex, text)
            if m:
                objs = tuple(_resolve(g, scene) for g in m.groups() if g is not None)[: kind.objects]
                found.append((m.start(), Preference(kind.name, objs)))
                break
    if not found:
        raise InstructionError(
            f"no known preference in {instruction!r}; the vocabulary: {', '.join(VOCABULARY)} "
            f"(objects by their labels: {', '.join(scene.labels)})"
        )
    # "between" also matches "left of" style fragments rarely; keep the first match per position
    found.sort(key=lambda x: x[0])
    out: list[Preference] = []
    for _, p in found:
        if p not in out:
            out.append(p)
    return out


def _resolve(word: str, scene: Scene) -> str:
    for o in scene.objects:
        if o.label == word or o.id == word or (o.id or "").replace("_", " ") == word:
            return o.label if o.label == word else o.id  # type: ignore[return-value]
    raise InstructionError(f"the scene has no object called '{word}'")


def score_candidates(
    problem: Problem, candidates: Sequence[Candidate], preferences: Sequence[Preference]
) -> np.ndarray:
    """Scores out of 100 per candidate: each preference's geometric score min-max normalised over
    the candidates (best 100, worst 0), averaged over the preferences."""
    ctxs = [context(problem, c) for c in candidates]
    total = np.zeros(len(candidates))
    for pref in preferences:
        raw = np.array([pref.score(x) for x in ctxs])
        span = raw.max() - raw.min()
        total += 100.0 * (raw - raw.min()) / span if span > 0 else 100.0
    return total / max(len(preferences), 1)


#: How instructions say where to go, by task; ``{goal}`` is the label of the object nearest the goal.
GO_PHRASES = {
    "navigation": ("go to the {goal}", "head to the {goal}", "move to the {goal}", "make your way to the {goal}"),
    "manipulation": ("move the hand to the {goal}", "reach over to the {goal}", "bring the gripper to the {goal}"),
}
#: Labels never used to name a goal.
_NOT_LANDMARKS = {"wall", "table", "rug", "floor", "door"}


def goal_landmark(problem: Problem) -> str:
    """The label of the object nearest the goal (base position, or the hand at the goal), the
    way people name where they want to go ("the oven")."""
    dists = problem.goal_distances()
    by_id = {o.id: o for o in problem.scene.objects}
    counts: dict[str, int] = {}
    for o in problem.scene.objects:
        counts[o.label] = counts.get(o.label, 0) + 1
    # a landmark names one thing: labels that repeat ("chair") are not used
    usable = [(d, i) for i, d in dists if by_id[i].label not in _NOT_LANDMARKS and counts[by_id[i].label] == 1]
    if not usable:
        return "goal"
    return by_id[min(usable)[1]].label


def write_instruction(pref: Preference, problem: Problem, rng: np.random.Generator) -> str:
    """An instruction for ``pref`` from one of its templates (chosen with ``rng``), naming the
    goal by its nearest object and the preference's objects by their labels."""
    go_phrases = GO_PHRASES[problem.task]
    go = go_phrases[int(rng.integers(len(go_phrases)))].format(goal=goal_landmark(problem))
    template = pref.entry.templates[int(rng.integers(len(pref.entry.templates)))]
    names = [o.replace("_", " ") for o in pref.objects] + ["", ""]
    text = template.format(go=go, x=names[0], y=names[1])
    return text[0].upper() + text[1:] + "."
