"""Language preferences over motion, coded once: what each preference means geometrically (its
**rule**), how it is phrased, and how an instruction is read back into preferences.

Every rule reads the trails as they are drawn — a candidate's workspace trail
(:attr:`vlmplan.Candidate.trail`: the base path, or the tool point along the densified joint path)
— and gives each trail a **value** (higher = matches better; ``None`` = the trail cannot be said to
do it at all, e.g. it loops back for "curved"). Automatic ground truth (:func:`judge`) and the
offline ``geometric`` scorer (:func:`score_candidates`) both use these values, so they can never
disagree about what "stay away from the lamp" means.

A rule also says when it is **moot** — when no careful reader could pick one trail — and an item
is only written when its rule applies and its best trail beats the runner-up by the rule's
absolute margin *and* by a quarter of the best-to-worst spread (:data:`RELATIVE_MARGIN`). For the
arm the proximity and length rules must also pick the same trail seen from above
(:meth:`TrailContext.planar_clearance`, :attr:`TrailContext.planar_length`), and every proximity
rule about X is moot when the start or goal is within :data:`ENDPOINT_NEAR` of X.
Distances are metres; the arm's limits are the navigation ones scaled to a tabletop.

================  ===========================================================================
preference        rule (value of a trail; when it is moot)
================  ===========================================================================
``close_to`` X    value −clearance to X. Moot unless the best trail comes within
                  :data:`CLOSE_LIMIT` (0.5 m navigation, 0.10 m arm) and the others clearly not.
``away_from`` X   value clearance to X. Moot unless some trail comes within
                  :data:`NEAR_LIMIT` of X (1.0 m / 0.12 m): when every trail is far, "stay away"
                  is no choice.
``left_of`` X /   X must be alongside the route: its projection on the start→goal chord falls in
``right_of`` X    the middle 70 % of it and it lies within :data:`ALONGSIDE_LIMIT` (2.5 m /
                  0.35 m) of the chord. Each trail is judged where it passes X (where it crosses
                  the line through X across the chord, once, away from its ends); value = how far
                  X is on the side the instruction asks for. Exactly one trail may pass on that
                  side, by at least :data:`SIDE_MIN_OFFSET` beyond X's half width; the others
                  on the other side.
``between`` X, Y  value 1 + how centred the crossing of the X–Y gap is (1 in the middle). A trail
                  counts only when it crosses the gap once — and for the arm, no higher than
                  :data:`BETWEEN_ABOVE` over the lower object's top. The truth must be the only
                  trail that crosses; for the arm also the only one whose trail crosses the gap
                  in the top view at any height (a trail passing high over the gap looks as
                  much "between" there as the truth).
``not_over`` X    value −share of the hand's trail over X (arm). Moot unless some trail passes
                  over X; the truth stays off it (share ≤ 2 %).
``straight``      value chord / length (3-D for the arm). Moot if the straightest is below 0.85.
``curved``        value largest distance from the chord / chord length (3-D for the arm), for
                  arc-like trails only: steady progress along the chord (no loops, no doubling
                  back), no self-crossings, one bulge to one side, no turn sharper than
                  :data:`ARC_MAX_TURN`. Moot below 0.15, or when a trail that is no arc bulges
                  :data:`ARC_WIDER` more (in a home: when any other trail bulges within
                  :data:`ARC_ALONE` of the truth).
``zigzag``        value how many sides of the start-goal chord the trail visits in turn (left,
                  right, left: 3), a side counting once the trail is :data:`SWING_AMPLITUDE`
                  (0.25 m / 0.025 m) or :data:`ZIGZAG_SHARE` of the chord from it, whichever is
                  more, counted over the middle of the way (:data:`ZIGZAG_ENDS`) and each
                  :data:`ZIGZAG_STEP` of the chord after the last; 0 for a trail that doubles
                  back along the chord (a loop, an overshoot and return: no weave). Moot below
                  3 sides; every other trail at least 2 fewer.
``smooth``        value −sharpest turn, measured over :data:`TURN_SCALE` (0.25 m / 0.03 m)
                  steps, away from the ends (:data:`SMOOTH_ENDS`, 0.3 m / 0.04 m: under the
                  markers). Moot if even the smoothest turns more than 60° at once.
``shortest``      value −length; the runner-up must also be :data:`LENGTH_SHARE` (15 %) longer.
``longest``       value length; 15 % longer than the runner-up.
================  ===========================================================================
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._core import trail_features
from .errors import InstructionError
from .planning import Candidate
from .problems import Problem
from .scene import Scene

PROXIMITY = "proximity"
STYLE = "style"
NAV, ARM = "navigation", "manipulation"

#: Share of the best-to-worst spread by which the truth must beat the runner-up.
RELATIVE_MARGIN = 0.25
#: close_to: the closest trail must come at least this close (navigation, arm).
CLOSE_LIMIT = {NAV: 0.5, ARM: 0.10}
#: away_from: some trail must come this close to the object, or the instruction is moot.
NEAR_LIMIT = {NAV: 1.0, ARM: 0.12}
#: left/right of X: X must lie within this distance of the start-goal chord ...
ALONGSIDE_LIMIT = {NAV: 2.5, ARM: 0.35}
#: ... and project onto its middle part.
ALONGSIDE_SPAN = (0.15, 0.85)
#: left/right: how far on its side a trail must pass X to count (the disc's edge, or the tool).
SIDE_MIN_OFFSET = {NAV: 0.15, ARM: 0.02}
#: between (arm): the tool may cross the gap at most this high over the lower object's top.
BETWEEN_ABOVE = 0.05
#: zigzag: a trail is on a side of the chord once it is this far from it (m) ...
SWING_AMPLITUDE = {NAV: 0.25, ARM: 0.025}
#: ... or this share of the chord's planar length, if more (a 5 cm wobble on a 1 m reach is no
#: weave).
ZIGZAG_SHARE = 0.06
#: zigzag: a weaving trail keeps going; one that goes back along the chord by more than this
#: share of it (a loop, an overshoot and return) does not weave.
ZIGZAG_BACK = 0.05
#: zigzag: the sides are counted between this share of the chord from either end (a hook into the
#: goal, a swerve off the start is no swing) ...
ZIGZAG_ENDS = 0.1
#: ... and each only this share of the chord after the last (a weave spreads along the way).
ZIGZAG_STEP = 0.15
#: smooth: turns are measured between steps of this length along the trail.
TURN_SCALE = {NAV: 0.25, ARM: 0.03}
#: smooth: turns this near the start or the goal (m of trail) do not count; they sit under the
#: start and goal markers, where no one can see them (the arm's first and last centimetres).
SMOOTH_ENDS = {NAV: 0.3, ARM: 0.04}
#: Resolution (m) of the clearance measurement along a trail.
CLEARANCE_RESOLUTION = {NAV: 0.05, ARM: 0.01}
#: A proximity preference about X is moot when the start or the goal is this close to X: every
#: trail begins or ends next to it ("stay away from the ball" from above the ball).
ENDPOINT_NEAR = {NAV: 1.0, ARM: 0.15}
#: curved: an arc turns at most this much at once (over TURN_SCALE steps): a boxy detour with
#: corners is no arc. A home's trails are the base's own polylines, whose corners show as corners
#: (an independent look at built items disputed curved trails with 45-60 degree corners); the
#: hand's are 3-D and bend down into the goal out of the top view's sight.
ARC_MAX_TURN = {NAV: math.radians(40), ARM: math.radians(60)}
#: curved: a trail that is no arc but swings out this much wider (bulge / chord) than the truth
#: makes the item ambiguous ...
ARC_WIDER = 0.08
#: ... and in a home any other trail that swings out within this of the truth, arc or not: a
#: home's trails are all polylines, and two independent looks at built items found that the ones
#: the rule rejects (a corner, an S-bend, a hook at the goal) look as curved as the truth when they
#: swing out as wide.
ARC_ALONE = {NAV: 0.08}
#: The arm's top-view check: a trail within this (metres of clearance or length) of the truth
#: as seen from above looks the same as it there (two trails both passing over X).
TOP_VIEW_EQUAL = 0.005
#: shortest/longest: the runner-up's length must differ by this share (a person compares lengths
#: by eye).
LENGTH_SHARE = 0.15


# ------------------------------------------------------------------------------------ geometry


def _cross2(a: np.ndarray, b: np.ndarray) -> float:
    """z of the cross product of two planar vectors."""
    return float(a[0] * b[1] - a[1] * b[0])


def _arc_length(pts: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1) if len(pts) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample_by_step(pts: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` of arc length along a polyline (both ends kept)."""
    s = _arc_length(pts)
    if s[-1] <= 0:
        return pts[:1].copy()
    n = max(2, int(math.ceil(s[-1] / step)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, pts[:, d]) for d in range(pts.shape[1])])


def _crossings(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether segments ``p``-``q`` properly cross segments ``a``-``b`` (endpoint arrays whose last
    axis is x, y; the others broadcast): the signs of the four orientations differ pairwise;
    touching or collinear is no crossing."""
    d1 = (b[..., 0] - a[..., 0]) * (p[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (p[..., 0] - a[..., 0])
    d2 = (b[..., 0] - a[..., 0]) * (q[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (q[..., 0] - a[..., 0])
    d3 = (q[..., 0] - p[..., 0]) * (a[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (a[..., 0] - p[..., 0])
    d4 = (q[..., 0] - p[..., 0]) * (b[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (b[..., 0] - p[..., 0])
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def self_crossings(xy: np.ndarray) -> int:
    """How many times a planar polyline crosses itself (non-adjacent segments)."""
    a, b = xy[:-1], xy[1:]
    n = len(a)
    count = 0
    rows = max(1, 1_000_000 // max(n, 1))  # segment pairs are compared a block of rows at a time
    for i0 in range(0, max(n - 2, 0), rows):
        i = np.arange(i0, min(i0 + rows, n - 2))
        # every segment j against the block's segments i, non-adjacent pairs once each
        cross = _crossings(a[None, :, :], b[None, :, :], a[i][:, None, :], b[i][:, None, :])
        later = np.arange(n)[None, :] >= i[:, None] + 2
        count += int(np.count_nonzero(cross & later))
    return count


@dataclass
class TrailContext:
    """What the rules read: one trail, the problem's start and goal points and scene, and the
    trail's measured clearances to every object."""

    trail: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    task: str
    scene: Scene
    clearances: dict[str, dict[str, float]]
    features: dict[str, float]
    #: The problem's collision world (measures what the top view shows, and the endpoints).
    world: Any = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    # -- objects
    def ids(self, label: str) -> list[str]:
        return [str(o.id) for o in self.scene.objects if o.label == label or o.id == label]

    def objects(self, label: str) -> list[Any]:
        return [o for o in self.scene.objects if o.label == label or o.id == label]

    def clearance(self, label: str, key: str = "min") -> float:
        """The smallest ``key`` clearance to any object with this label (or id)."""
        return min(self.clearances[i][key] for i in self.ids(label))

    def center(self, label: str) -> tuple[float, float]:
        objs = self.objects(label)
        if len(objs) != 1:
            raise InstructionError(f"'{label}' names {len(objs)} objects; a side or a gap needs exactly one")
        return (objs[0].center[0], objs[0].center[1])

    def top(self, label: str) -> float:
        return max(o.z_range()[1] for o in self.objects(label))

    def planar_clearance(self, label: str) -> float:
        """The clearance to X the top view shows: for the arm, from the trail's points moved to
        X's mid-height (how far the hand passes beside X, however high); for navigation the
        clearance itself."""
        if self.task != ARM or self.world is None:
            return self.clearance(label)
        key = f"planar:{label}"
        if key not in self._cache:
            best = math.inf
            for o in self.objects(label):
                lo, hi = o.z_range()
                pts = np.column_stack([self.xy, np.full(len(self.xy), 0.5 * (lo + hi))])
                got = self.world.trail_clearances(np.ascontiguousarray(pts), CLEARANCE_RESOLUTION[ARM])
                best = min(best, got[str(o.id)]["min"])
            self._cache[key] = best
        return float(self._cache[key])

    def endpoint_clearance(self, label: str) -> float:
        """How close the start or the goal point is to X (the disc's edge, or the tool point)."""
        if self.world is None:
            return math.inf
        key = f"ends:{label}"
        if key not in self._cache:
            best = math.inf
            for p in (self.start, self.goal):
                got = self.world.trail_clearances(np.ascontiguousarray([p, p], dtype=float), 1.0)
                best = min(best, min(got[i]["min"] for i in self.ids(label)))
            self._cache[key] = best
        return float(self._cache[key])

    @property
    def planar_length(self) -> float:
        """The trail's length as the top view shows it."""
        return float(_arc_length(self.xy)[-1])

    # -- shape
    @property
    def xy(self) -> np.ndarray:
        return self.trail[:, :2]

    @property
    def length(self) -> float:
        return float(_arc_length(self.trail)[-1])

    @property
    def chord(self) -> np.ndarray:
        return self.goal - self.start

    def along(self) -> tuple[np.ndarray, np.ndarray]:
        """Per resampled trail point (``TURN_SCALE`` / 4 apart): the fraction of the way along the
        start→goal chord, and the offset vector away from the chord (in the trail's dimension)."""
        if "along" not in self._cache:
            pts = resample_by_step(self.trail, TURN_SCALE[self.task] / 4)
            c = self.chord
            c2 = float(c @ c)
            t = (pts - self.start) @ c / c2 if c2 > 0 else np.zeros(len(pts))
            off = pts - self.start - np.outer(t, c)
            self._cache["along"] = (t, off, pts)
        t, off, _ = self._cache["along"]
        return t, off

    def lateral(self) -> np.ndarray:
        """Signed planar offset from the chord (positive to the left of start→goal)."""
        t, _ = self.along()
        pts = self._cache["along"][2]
        c = self.chord[:2]
        n = np.array([-c[1], c[0]]) / max(float(np.linalg.norm(c)), 1e-12)
        return (pts[:, :2] - self.start[:2]) @ n


def context(problem: Problem, candidate: Candidate) -> TrailContext:
    """Measures a candidate's drawn trail against the problem's scene."""
    trail = np.ascontiguousarray(candidate.trail, dtype=float)
    start, goal = problem.endpoints
    res = CLEARANCE_RESOLUTION[problem.task]
    return TrailContext(
        trail,
        np.asarray(start, dtype=float),
        np.asarray(goal, dtype=float),
        problem.task,
        problem.scene,
        problem.world.trail_clearances(trail, res),
        trail_features(trail),
        problem.world,
    )


# --------------------------------------------------------------------------------------- rules


def _away(ctx: TrailContext, objs: Sequence[str]) -> float | None:
    return ctx.clearance(objs[0])


def _close(ctx: TrailContext, objs: Sequence[str]) -> float | None:
    return -ctx.clearance(objs[0])


def _alongside(ctx: TrailContext, label: str) -> tuple[float, float] | None:
    """(fraction along the chord, lateral distance) of X when it lies alongside the route."""
    x = np.array(ctx.center(label))
    c = ctx.chord[:2]
    c2 = float(c @ c)
    if c2 <= 0:
        return None
    t = float((x - ctx.start[:2]) @ c / c2)
    d = abs(_cross2(c, x - ctx.start[:2])) / math.sqrt(c2)
    return t, d


def _pass_offset(ctx: TrailContext, label: str) -> float | None:
    """Signed distance at which the trail passes X where it crosses the line through X across the
    chord: positive when X is on the trail's right (the trail passes to its left). None when the
    trail does not cross that line exactly once, or crosses it near its own ends."""
    x = np.array(ctx.center(label))
    c = ctx.chord[:2] / max(float(np.linalg.norm(ctx.chord[:2])), 1e-12)
    pts = resample_by_step(ctx.trail, TURN_SCALE[ctx.task] / 4)[:, :2]
    u = (pts - x) @ c  # signed position along the chord direction relative to X
    crossings = np.nonzero(np.signbit(u[:-1]) != np.signbit(u[1:]))[0]
    if len(crossings) != 1:
        return None
    i = int(crossings[0])
    if not 0.1 <= i / max(len(pts) - 1, 1) <= 0.9:
        return None
    w = u[i] / (u[i] - u[i + 1]) if u[i] != u[i + 1] else 0.0
    p = pts[i] + w * (pts[i + 1] - pts[i])
    tangent = pts[i + 1] - pts[i]
    cross = _cross2(tangent / max(float(np.linalg.norm(tangent)), 1e-12), x - p)
    return -cross  # cross > 0: X on the left of the motion


def _side_min_offset(ctx: TrailContext, label: str) -> float:
    """How far from X's centre a trail must pass to be clearly on one side of it: X's own half
    width across the route plus :data:`SIDE_MIN_OFFSET` (a trail over X is on neither side)."""
    c = ctx.chord[:2] / max(float(np.linalg.norm(ctx.chord[:2])), 1e-12)
    normal = (-float(c[1]), float(c[0]))
    return SIDE_MIN_OFFSET[ctx.task] + max(o.half_width(normal) for o in ctx.objects(label))


def _side(sign: float) -> Callable[[TrailContext, Sequence[str]], float | None]:
    # left_of X: the trail passes to X's left, X on the robot's right: _pass_offset > 0
    def value(ctx: TrailContext, objs: Sequence[str]) -> float | None:
        off = _pass_offset(ctx, objs[0])
        return None if off is None else sign * off

    return value


def gap_crossings(ctx: TrailContext, objs: Sequence[str]) -> list[tuple[float, float]]:
    """Where the trail crosses the segment between the centres of ``objs[0]`` and ``objs[1]`` as
    seen from above: per crossing, how far along the gap (0 at the first) and the trail's height
    there (0 for navigation)."""
    a, b = np.array(ctx.center(objs[0])), np.array(ctx.center(objs[1]))
    pts = resample_by_step(ctx.trail, TURN_SCALE[ctx.task] / 4)
    gap = b - a
    hits = []
    for i in np.flatnonzero(_crossings(pts[:-1, :2], pts[1:, :2], a, b)):
        p, q = pts[i, :2], pts[i + 1, :2]
        d = q - p
        den = _cross2(d, gap)
        s = _cross2(a - p, gap) / den if den != 0 else 0.0
        u = _cross2(a - p, d) / den if den != 0 else 0.5
        z = float(pts[i, 2] + s * (pts[i + 1, 2] - pts[i, 2])) if pts.shape[1] == 3 else 0.0
        hits.append((u, z))
    return hits


def _between(ctx: TrailContext, objs: Sequence[str]) -> float | None:
    hits = gap_crossings(ctx, objs)
    if len(hits) != 1:
        return None
    u, z = hits[0]
    if ctx.task == ARM and z > min(ctx.top(objs[0]), ctx.top(objs[1])) + BETWEEN_ABOVE:
        return None  # the hand passes over the gap, not through it
    return 1.0 + (1.0 - 2.0 * abs(u - 0.5))


def _not_over(ctx: TrailContext, objs: Sequence[str]) -> float | None:
    return -max(ctx.clearances[i]["over"] for i in ctx.ids(objs[0]))


def _straight(ctx: TrailContext, objs: Sequence[str]) -> float | None:
    length = ctx.length
    return float(np.linalg.norm(ctx.chord)) / length if length > 0 else 1.0


def bulge(ctx: TrailContext) -> float:
    """The trail's largest distance from the start-goal chord, over the chord's length (what a
    person sees as how wide it swings out, arc or not)."""
    _, off = ctx.along()
    chord = float(np.linalg.norm(ctx.chord))
    return float(np.max(np.linalg.norm(off, axis=1)) / chord) if chord > 0 and len(off) else 0.0


def _curved(ctx: TrailContext, objs: Sequence[str]) -> float | None:
    t, off = ctx.along()
    chord = float(np.linalg.norm(ctx.chord))
    if chord <= 0:
        return None
    if sharpest_turn(ctx.trail, TURN_SCALE[ctx.task]) > ARC_MAX_TURN[ctx.task]:
        return None  # corners: a detour, not an arc
    if _goes_back(ctx, 0.03):  # steady progress along the chord: never back by more than 3 % of it
        return None
    if self_crossings(ctx._cache["along"][2][:, :2]) > 0:
        return None
    dev = np.linalg.norm(off, axis=1)
    k = int(np.argmax(dev))
    if dev[k] <= 0:
        return 0.0
    direction = off[k] / dev[k]
    # one bulge to one side: hardly any point is offset the other way
    if float(np.min(off @ direction)) < -0.15 * dev[k]:
        return None
    return float(dev[k] / chord)


def sides_visited(offsets: np.ndarray, amplitude: float, progress: np.ndarray | None = None, step: float = 0.0) -> int:
    """How many sides of a line a signed offset visits in turn: a side counts when the offset
    reaches ``amplitude`` on it, and again only after the other side was reached (wiggles on one
    side count once; left, right, left is 3) — and, given each point's ``progress`` along the
    line, only at least ``step`` of progress after the last side counted (a hook is no swing)."""
    count, last, at = 0, 0, -math.inf
    for i, v in enumerate(map(float, offsets)):
        side = 1 if v >= amplitude else -1 if v <= -amplitude else 0
        if side == 0 or side == last:
            continue
        t = float(progress[i]) if progress is not None else 0.0
        if last != 0 and t - at < step:
            continue
        count, last, at = count + 1, side, t
    return count


def _weave(ctx: TrailContext) -> int:
    """The sides of the chord a trail visits in turn (see the module docs), back-steps or not."""
    t, _ = ctx.along()
    amplitude = max(SWING_AMPLITUDE[ctx.task], ZIGZAG_SHARE * float(np.linalg.norm(ctx.chord[:2])))
    inner = (t >= ZIGZAG_ENDS) & (t <= 1.0 - ZIGZAG_ENDS)  # a turn into the goal is no swing
    return sides_visited(ctx.lateral()[inner], amplitude, t[inner], ZIGZAG_STEP)


def _goes_back(ctx: TrailContext, share: float) -> bool:
    """Whether the trail goes back along the start-goal chord by more than ``share`` of it."""
    t, _ = ctx.along()
    return bool(np.any(np.maximum.accumulate(t) - t > share))


def _doubles_back(ctx: TrailContext) -> bool:
    return _goes_back(ctx, ZIGZAG_BACK)


def _zigzag(ctx: TrailContext, objs: Sequence[str]) -> float | None:
    if _doubles_back(ctx):
        return 0.0  # back along the chord: a loop or an overshoot, not a weave
    return float(_weave(ctx))


def _no_weave_doubling_back(ctx: Sequence[TrailContext], objs: Sequence[str], truth: int) -> str | None:
    """zigzag: no trail that doubles back somewhere (a step back under a marker) weaves about as
    much as the truth: a person would see it as the zigzag too."""
    sides = _weave(ctx[truth])
    alike = [i for i, c in enumerate(ctx) if i != truth and _doubles_back(c) and _weave(c) >= sides - 1]
    return f"trail {alike[0]} weaves about as much, though it steps back" if alike else None


def sharpest_turn(pts: np.ndarray, step: float) -> float:
    """The largest heading change (radians) between consecutive ``step``-long pieces of a trail."""
    p = resample_by_step(pts, step)
    if len(p) < 3:
        return 0.0
    d = np.diff(p, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    cos = np.clip(np.sum(d[:-1] * d[1:], axis=1), -1.0, 1.0)
    return float(np.max(np.arccos(cos)))


def trim_ends(pts: np.ndarray, skip: float) -> np.ndarray:
    """The part of a trail more than ``skip`` of arc length from both of its ends (the whole trail
    when it is too short to trim)."""
    s = _arc_length(pts)
    if s[-1] <= 2 * skip:
        return pts
    keep = (s > skip) & (s < s[-1] - skip)
    ends = np.array([[np.interp(t, s, pts[:, d]) for d in range(pts.shape[1])] for t in (skip, s[-1] - skip)])
    return np.vstack([ends[:1], pts[keep], ends[1:]])


def _smooth(ctx: TrailContext, objs: Sequence[str]) -> float | None:
    return -sharpest_turn(trim_ends(ctx.trail, SMOOTH_ENDS[ctx.task]), TURN_SCALE[ctx.task])


def _length(sign: float) -> Callable[[TrailContext, Sequence[str]], float | None]:
    def value(ctx: TrailContext, objs: Sequence[str]) -> float | None:
        return sign * ctx.length

    return value


@dataclass(frozen=True)
class Judgement:
    """What a rule says of a set of trails: the ``truth`` (index) or None and why not
    (``reason``), the margin over the runner-up, every trail's value, and the figures the rule
    decided on (for audits)."""

    truth: int | None
    margin: float
    values: tuple[float | None, ...]
    reason: str = ""
    figures: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PreferenceKind:
    """One entry of the vocabulary: its name, type, number of objects, rule (``value`` per trail,
    ``applies``: None when the rule applies to these trails, else why it is moot), margins per
    task, the phrasings used to write instructions, and the patterns that read them back."""

    name: str
    type: str
    objects: int
    value: Callable[[TrailContext, Sequence[str]], float | None]
    templates: tuple[str, ...]
    patterns: tuple[str, ...] = ()
    tasks: tuple[str, ...] = (NAV, ARM)
    #: The truth must beat the runner-up by this much of the value, per task ...
    margin: dict[str, float] = field(default_factory=lambda: {NAV: 0.0, ARM: 0.0})
    #: ... and by this share of the runner-up's own value (lengths).
    value_margin: float = 0.0
    applies: Callable[[Sequence[TrailContext], Sequence[str], list[float | None]], str | None] | None = None
    #: A second reading the truth must also win (the top view, or the trails the rule cannot
    #: credit): None when it agrees, else why not.
    agrees: Callable[[Sequence[TrailContext], Sequence[str], int], str | None] | None = None


def _at_an_end(ctxs: Sequence[TrailContext], objs: Sequence[str]) -> str | None:
    """Why a proximity preference about these objects is moot because the route starts or ends
    next to one of them, or None."""
    limit = ENDPOINT_NEAR[ctxs[0].task]
    for o in objs:
        d = ctxs[0].endpoint_clearance(o)
        if d <= limit:
            return f"the route starts or ends {d:.2f} m from the {o} (within {limit} m)"
    return None


def _close_applies(ctxs: Sequence[TrailContext], objs: Sequence[str], values: list[float | None]) -> str | None:
    end = _at_an_end(ctxs, objs)
    if end is not None:
        return end
    limit = CLOSE_LIMIT[ctxs[0].task]
    best = min(c.clearance(objs[0]) for c in ctxs)
    return None if best <= limit else f"no trail comes within {limit} m of the {objs[0]} (closest {best:.2f} m)"


def _away_applies(ctxs: Sequence[TrailContext], objs: Sequence[str], values: list[float | None]) -> str | None:
    end = _at_an_end(ctxs, objs)
    if end is not None:
        return end
    limit = NEAR_LIMIT[ctxs[0].task]
    closest = min(c.clearance(objs[0]) for c in ctxs)
    return None if closest <= limit else f"every trail stays {closest:.2f} m or more from the {objs[0]}"


def _side_applies(ctxs: Sequence[TrailContext], objs: Sequence[str], values: list[float | None]) -> str | None:
    where = _alongside(ctxs[0], objs[0])
    if where is None:
        return "the start and the goal coincide"
    t, d = where
    lo, hi = ALONGSIDE_SPAN
    if not lo <= t <= hi:
        return f"the {objs[0]} is not alongside the route ({t:.2f} of the way from start to goal)"
    limit = ALONGSIDE_LIMIT[ctxs[0].task]
    if d > limit:
        return f"the {objs[0]} is {d:.2f} m from the route (more than {limit} m)"
    eligible = [v for v in values if v is not None]
    if len(eligible) < len(values):
        return f"a trail does not pass the {objs[0]} cleanly (it crosses its line more than once, or near an end)"
    min_off = _side_min_offset(ctxs[0], objs[0])
    on_side = [v for v in eligible if v >= min_off]
    if len(on_side) != 1:
        return f"{len(on_side)} trails pass clearly on that side of the {objs[0]} (exactly one must)"
    if any(-min_off < v < min_off for v in eligible):
        return f"a trail passes over or within {min_off:.2f} m of the {objs[0]}'s centre: its side is not clear"
    return None


def _between_applies(ctxs: Sequence[TrailContext], objs: Sequence[str], values: list[float | None]) -> str | None:
    end = _at_an_end(ctxs, objs)
    if end is not None:
        return end
    crossing = sum(v is not None for v in values)
    if crossing != 1:
        return f"{crossing} trails cross the gap between the {objs[0]} and the {objs[1]} (exactly one must)"
    return None


def _between_seen_from_above(ctxs: Sequence[TrailContext], objs: Sequence[str], truth: int) -> str | None:
    """between (arm): in the top view no other trail crosses the gap, at any height."""
    if ctxs[0].task != ARM:
        return None
    others = [i for i, c in enumerate(ctxs) if i != truth and gap_crossings(c, objs)]
    if others:
        return f"the top view disagrees: trail {others[0]} crosses the gap too (higher up)"
    return None


def _not_over_applies(ctxs: Sequence[TrailContext], objs: Sequence[str], values: list[float | None]) -> str | None:
    shares = [-v for v in values if v is not None]
    if max(shares) < 0.1:
        return f"no trail passes over the {objs[0]}"
    if min(shares) > 0.02:
        return f"every trail passes over the {objs[0]} (least {min(shares):.0%})"
    return None


def _top_view(
    measure: Callable[[TrailContext, Sequence[str]], float], what: str
) -> Callable[[Sequence[TrailContext], Sequence[str], int], str | None]:
    """The truth must also be the best by ``measure`` (higher is better) as the top view shows it
    (the arm: heights foreshortened away; navigation is planar already), and strictly: a trail
    as good from above (two trails both passing over X) leaves the picture undecided — and an
    order-independent rule, whatever order the trails are given in."""

    def agrees(ctxs: Sequence[TrailContext], objs: Sequence[str], truth: int) -> str | None:
        if ctxs[0].task != ARM:
            return None
        seen = [measure(c, objs) for c in ctxs]
        if any(i != truth and v >= seen[truth] - TOP_VIEW_EQUAL for i, v in enumerate(seen)):
            return f"the top view disagrees: another trail is {what} from above, or level with it"
        return None

    return agrees


def _widest_bulge(ctxs: Sequence[TrailContext], objs: Sequence[str], truth: int) -> str | None:
    """curved: no trail that is not an arc (a hook, a boxy detour) swings out clearly wider than
    the truth (by the rule's margin, :data:`ARC_WIDER`): a person would call that one curved; in
    a home no other trail swings out about as wide (:data:`ARC_ALONE`)."""
    widths = [bulge(c) for c in ctxs]
    wider = [i for i, w in enumerate(widths) if i != truth and w > widths[truth] + ARC_WIDER]
    if wider:
        return f"trail {wider[0]} swings out wider without being an arc"
    alone = ARC_ALONE.get(ctxs[0].task)
    if alone is not None:
        alike = [i for i, w in enumerate(widths) if i != truth and w > widths[truth] - alone]
        if alike:
            return f"trail {alike[0]} swings out about as wide (in a home every trail is a polyline)"
    return None


def _at_least(limit: float, what: str) -> Callable[..., str | None]:
    def applies(ctxs: Sequence[TrailContext], objs: Sequence[str], values: list[float | None]) -> str | None:
        best = max((v for v in values if v is not None), default=None)
        if best is None or best < limit:
            return f"no trail is {what} ({'none' if best is None else f'best {best:.2f}'}, needs {limit})"
        return None

    return applies


def _smooth_applies(ctxs: Sequence[TrailContext], objs: Sequence[str], values: list[float | None]) -> str | None:
    best = max(v for v in values if v is not None)
    if -best > math.radians(60):
        return f"every trail turns sharply (the smoothest by {math.degrees(-best):.0f} deg at once)"
    return None


VOCABULARY: dict[str, PreferenceKind] = {
    k.name: k
    for k in [
        PreferenceKind(
            "away_from",
            PROXIMITY,
            1,
            _away,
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
            margin={NAV: 0.25, ARM: 0.04},
            applies=_away_applies,
            agrees=_top_view(lambda c, o: c.planar_clearance(o[0]), "farther from it"),
        ),
        PreferenceKind(
            "close_to",
            PROXIMITY,
            1,
            _close,
            ("{go}, passing close to the {x}", "{go} and pass by the {x} on the way", "{go}, staying near the {x}"),
            (
                r"(?:pass|passing|go|going|stay|staying|move|moving) (?:close to|near|by) the {x}",
                r"close to the {x}",
                r"near the {x}",
            ),
            margin={NAV: 0.25, ARM: 0.04},
            applies=_close_applies,
            agrees=_top_view(lambda c, o: -c.planar_clearance(o[0]), "closer to it"),
        ),
        PreferenceKind(
            "between",
            PROXIMITY,
            2,
            _between,
            ("{go}, passing between the {x} and the {y}", "{go} through the gap between the {x} and the {y}"),
            (r"between the {x} and the {y}",),
            margin={NAV: 0.25, ARM: 0.25},
            applies=_between_applies,
            agrees=_between_seen_from_above,
        ),
        PreferenceKind(
            "left_of",
            PROXIMITY,
            1,
            _side(+1.0),
            ("{go}, passing to the left of the {x}", "{go}, keeping the {x} on your right"),
            (r"(?:to the )?left (?:side )?of the {x}", r"keep(?:ing)? the {x} on (?:your|the) right"),
            margin={NAV: 0.3, ARM: 0.04},
            applies=_side_applies,
        ),
        PreferenceKind(
            "right_of",
            PROXIMITY,
            1,
            _side(-1.0),
            ("{go}, passing to the right of the {x}", "{go}, keeping the {x} on your left"),
            (r"(?:to the )?right (?:side )?of the {x}", r"keep(?:ing)? the {x} on (?:your|the) left"),
            margin={NAV: 0.3, ARM: 0.04},
            applies=_side_applies,
        ),
        PreferenceKind(
            "not_over",
            PROXIMITY,
            1,
            _not_over,
            ("{go} without moving the hand over the {x}", "{go}, avoiding passing over the {x}"),
            (r"\b(?:not|never|without|avoid(?:ing)?) (?:[\w'-]+ ){0,3}over the {x}",),
            tasks=(ARM,),
            margin={NAV: 0.15, ARM: 0.15},
            applies=_not_over_applies,
        ),
        PreferenceKind(
            "straight",
            STYLE,
            0,
            _straight,
            ("{go} in a straight line", "{go} as straight as you can"),
            (r"straight",),
            margin={NAV: 0.04, ARM: 0.04},
            applies=_at_least(0.85, "close to straight"),
        ),
        PreferenceKind(
            "curved",
            STYLE,
            0,
            _curved,
            ("{go} along a curved path", "{go} in a wide arc"),
            (r"\bcurv", r"\barc\b"),
            margin={NAV: 0.08, ARM: 0.08},
            applies=_at_least(0.15, "an arc"),
            agrees=_widest_bulge,
        ),
        PreferenceKind(
            "zigzag",
            STYLE,
            0,
            _zigzag,
            ("{go} in a zigzag", "{go} along a wavy path", "{go}, weaving from side to side"),
            (r"zig-?zag", r"wav(?:y|e)", r"weav"),
            margin={NAV: 2.0, ARM: 2.0},
            applies=_at_least(3.0, "a zigzag (sides visited in turn)"),
            agrees=_no_weave_doubling_back,
        ),
        PreferenceKind(
            "shortest",
            STYLE,
            0,
            _length(-1.0),
            ("{go} by the shortest path", "{go} as directly as possible"),
            (r"shortest", r"as directly as"),
            margin={NAV: 0.8, ARM: 0.08},
            value_margin=LENGTH_SHARE,
            agrees=_top_view(lambda c, o: -c.planar_length, "shorter"),
        ),
        PreferenceKind(
            "longest",
            STYLE,
            0,
            _length(+1.0),
            ("{go} by the longest route", "{go}, taking the long way round"),
            (r"longest", r"long way"),
            margin={NAV: 0.8, ARM: 0.08},
            value_margin=LENGTH_SHARE,
            agrees=_top_view(lambda c, o: c.planar_length, "longer"),
        ),
        PreferenceKind(
            "smooth",
            STYLE,
            0,
            _smooth,
            ("{go} smoothly, without sharp turns", "{go} with gentle turns only"),
            (r"smooth", r"without sharp turns", r"gentle turns"),
            margin={NAV: 0.25, ARM: 0.25},
            applies=_smooth_applies,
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

    def value(self, ctx: TrailContext) -> float | None:
        """The rule's value of one trail (None: the trail cannot be said to do it)."""
        v = self.entry.value(ctx, self.objects)
        return None if v is None else float(v)

    def describe(self) -> str:
        return f"{self.kind}({', '.join(self.objects)})" if self.objects else self.kind


def judge(pref: Preference, ctxs: Sequence[TrailContext]) -> Judgement:
    """Whether one of the trails clearly is what ``pref`` asks for (see the module docs)."""
    values = [pref.value(c) for c in ctxs]
    entry = pref.entry
    task = ctxs[0].task
    figures: dict[str, Any] = {}
    if entry.applies is not None:
        reason = entry.applies(ctxs, pref.objects, values)
        if reason is not None:
            return Judgement(None, 0.0, tuple(values), f"moot: {reason}", figures)
    ranked = sorted((v, i) for i, v in enumerate(values) if v is not None)
    if not ranked:
        return Judgement(None, 0.0, tuple(values), "no trail qualifies", figures)
    best, truth = ranked[-1]
    others = [v for v, i in ranked[:-1]]
    ineligible = sum(v is None for v in values)
    if not others:  # the only trail the rule can credit: it wins by its whole value
        if not ineligible:
            return Judgement(None, 0.0, tuple(values), "one trail", figures)
        why = entry.agrees(ctxs, pref.objects, truth) if entry.agrees is not None else None
        if why is not None:
            return Judgement(None, abs(best), tuple(values), f"tie: {why}", figures)
        return Judgement(truth, abs(best), tuple(values), "", dict(figures, best=best, runner_up=None))
    second = others[-1]
    margin = best - second
    spread = best - ranked[0][0]
    figures.update(best=best, runner_up=second, spread=spread)
    if margin < entry.margin[task]:
        return Judgement(None, margin, tuple(values), f"tie: margin {margin:.3g} < {entry.margin[task]}", figures)
    if spread > 0 and margin < RELATIVE_MARGIN * spread:
        return Judgement(
            None,
            margin,
            tuple(values),
            f"tie: margin {margin:.3g} < {RELATIVE_MARGIN} of the spread {spread:.3g}",
            figures,
        )
    if entry.value_margin and margin < entry.value_margin * abs(second):
        return Judgement(
            None,
            margin,
            tuple(values),
            f"tie: margin {margin:.3g} < {entry.value_margin:.0%} of the runner-up",
            figures,
        )
    if entry.agrees is not None:
        why = entry.agrees(ctxs, pref.objects, truth)
        if why is not None:
            return Judgement(None, margin, tuple(values), f"tie: {why}", figures)
    return Judgement(truth, margin, tuple(values), "", figures)


def _label_pattern(scene: Scene) -> str:
    labels = sorted({o.label for o in scene.objects} | {o.id for o in scene.objects if o.id}, key=len, reverse=True)
    return (
        "("
        + "|".join(re.escape(lab.replace("_", " ")) + ("|" + re.escape(lab) if "_" in lab else "") for lab in labels)
        + ")"
    )


#: Words that negate the phrase they come before, within :data:`NEGATION_WINDOW` words of it and
#: in the same clause (not across punctuation, "but", "and", "while", "then" or "so").
_NEGATION = re.compile(r"\b(?:not|never|no(?!-)|without|avoid|avoiding|do not|\w+n't|dont)\b")
_CLAUSE = re.compile(r"(?:^|\s)(?:[,;:.!?]|but|and|while|then|so)(?=\s|$)")
NEGATION_WINDOW = 6
#: What a negated phrase of a kind means, where it has one meaning ("don't go near X" = away from
#: X); any other negated kind ("don't stay away from X", "not in a zigzag") is an error.
_NEGATED_MEANS = {"close_to": "away_from"}


def _negated(text: str, start: int) -> bool:
    """Whether the phrase at ``text[start:]`` is negated by the words just before it, in its
    clause."""
    before = " ".join(text[:start].split()[-NEGATION_WINDOW:])
    clause = list(_CLAUSE.finditer(before))
    if clause:
        before = before[clause[-1].end() :]
    return _NEGATION.search(before) is not None


def _normalised(instruction: str) -> str:
    """Lower case, curly apostrophes straight, punctuation as words of its own (a clause ends
    there), single spaces."""
    text = instruction.lower().replace("\u2019", "'").replace("\u2018", "'")
    text = re.sub(r"([,;:!?]|\.(?!\d))", r" \1 ", text)
    return " ".join(text.split())


def parse(instruction: str, scene: Scene) -> list[Preference]:
    """The preferences an instruction states, read with the vocabulary's patterns and the scene's
    labels. A negated phrase is read as what it means where that is one preference ("don't go
    near the X", "without getting close to the X": away from X); other negations ("not in a
    zigzag", "don't pass between ...") have no preference that means them. Raises
    :class:`InstructionError` when the instruction names none, or a negation the vocabulary
    cannot state."""
    text = _normalised(instruction)
    labels = _label_pattern(scene)
    found: list[tuple[int, Preference]] = []
    for kind in VOCABULARY.values():
        for pattern in kind.patterns:
            regex = pattern.replace("{x}", labels).replace("{y}", labels)
            for m in re.finditer(regex, text):  # every mention ("near the X ... not near the Y")
                objs = tuple(_resolve(g, scene) for g in m.groups() if g is not None)[: kind.objects]
                name = kind.name
                if _negated(text, m.start()):
                    if name not in _NEGATED_MEANS:
                        raise InstructionError(
                            f"{instruction!r} negates '{m.group(0)}', and no preference of the vocabulary "
                            f"means that; say what the motion should do (the vocabulary: {', '.join(VOCABULARY)})"
                        )
                    name = _NEGATED_MEANS[name]
                found.append((m.start(), Preference(name, objs)))
    if not found:
        raise InstructionError(
            f"no known preference in {instruction!r}; the vocabulary: {', '.join(VOCABULARY)} "
            f"(objects by their labels: {', '.join(scene.labels)})"
        )
    found.sort(key=lambda x: x[0])
    out: list[Preference] = []
    for _, p in found:
        if p not in out:
            out.append(p)
    for p in out:
        if p.kind == "close_to" and Preference("away_from", p.objects) in out:
            raise InstructionError(
                f"{instruction!r} asks to pass both close to and away from the {p.objects[0]}; say which"
            )
    return out


def _resolve(word: str, scene: Scene) -> str:
    for o in scene.objects:
        if o.label == word or o.id == word or (o.id or "").replace("_", " ") == word:
            return o.label if o.label == word else str(o.id)
    raise InstructionError(f"the scene has no object called '{word}'")


def score_candidates(
    problem: Problem, candidates: Sequence[Candidate], preferences: Sequence[Preference]
) -> np.ndarray:
    """Scores out of 100 per candidate: each preference's rule value min-max normalised over the
    candidates (best 100, worst 0; a trail the rule cannot credit at all scores 0), averaged over
    the preferences."""
    ctxs = [context(problem, c) for c in candidates]
    total = np.zeros(len(candidates))
    for pref in preferences:
        values = [pref.value(x) for x in ctxs]
        known = [v for v in values if v is not None]
        if not known:
            continue
        lo, hi = min(known), max(known)
        span = hi - lo
        total += np.array([0.0 if v is None else (100.0 * (v - lo) / span if span > 0 else 100.0) for v in values])
    return total / max(len(preferences), 1)


#: How instructions say where to go, by task; ``{goal}`` is what the goal is called.
GO_PHRASES = {
    NAV: ("go to the {goal}", "head to the {goal}", "move to the {goal}", "make your way to the {goal}"),
    ARM: ("move the hand to the {goal}", "reach over to the {goal}", "bring the gripper to the {goal}"),
}
#: The goal is named by an object only when the robot ends this close to it (m): the disc's edge
#: (navigation) or the tool point (arm) to the object.
GOAL_NEAR = {NAV: 1.0, ARM: 0.15}
#: The arm's goal is named by its nearest object only when the next is this much farther (on a
#: tabletop a tall neighbour is often about as near as the object below the hand).
GOAL_CLEAR = 0.05
#: What the goal is called when no object is that near: the marker every image shows.
GOAL_MARKER = "marked goal"
#: Labels never used to name a goal.
_NOT_LANDMARKS = {"wall", "rug", "floor", "door", "window", "painting"}


def goal_landmark(problem: Problem) -> str:
    """What a person calls the goal: for the arm, the object the hand ends right above (its
    footprint under the tool point, its top within :data:`GOAL_NEAR` below); else the object
    nearest the goal when the robot ends within :data:`GOAL_NEAR` of it and its label names one
    thing (for the arm, only when the next object is :data:`GOAL_CLEAR` farther and the hand
    is not over another object's footprint); else
    :data:`GOAL_MARKER` (the star drawn at the goal)."""
    dists = problem.goal_distances()
    by_id = {o.id: o for o in problem.scene.objects}
    counts: dict[str, int] = {}
    for o in problem.scene.objects:
        counts[o.label] = counts.get(o.label, 0) + 1
    support = set(getattr(problem.world, "support_ids", ()) or ())
    landmarks = {
        i for i, _ in dists if by_id[i].label not in _NOT_LANDMARKS and counts[by_id[i].label] == 1 and i not in support
    }
    near = GOAL_NEAR[problem.task]
    # rivals: anything a person might name instead (not walls, rugs, ...; twins of a label count)
    ranked = sorted((d, i) for i, d in dists if by_id[i].label not in _NOT_LANDMARKS and i not in support)
    below: list[str] = []  # the arm: objects under the hand, seen from above
    if problem.task == ARM:
        g = np.asarray(problem.endpoints[1], dtype=float)
        below = _objects_below(problem, g, sorted(j for _, j in ranked))
        under = [i for i in below if i in landmarks and g[2] - by_id[i].z_range()[1] <= near]
        if len(under) == 1:
            return by_id[under[0]].label
    usable = [(d, i) for d, i in ranked if i in landmarks]
    if not usable or usable[0][0] > near:
        return GOAL_MARKER
    d, i = usable[0]
    rivals = [e for e, j in ranked if j != i]
    if problem.task == ARM and rivals and rivals[0] - d < GOAL_CLEAR:
        return GOAL_MARKER  # another object is about as near: naming one would mislead
    if any(j != i for j in below):
        return GOAL_MARKER  # the star sits over another object, seen from above
    return by_id[i].label


def _objects_below(problem: Problem, point: np.ndarray, ids: Sequence[str]) -> list[str]:
    """The objects among ``ids`` whose footprint holds ``point`` seen from above, under it."""
    by_id = {o.id: o for o in problem.scene.objects}
    out = []
    for i in ids:
        lo, hi = by_id[i].z_range()
        if point[2] < hi:
            continue
        p = np.array([[point[0], point[1], 0.5 * (lo + hi)]] * 2)
        if problem.world.trail_clearances(p, 1.0)[i]["min"] <= 1e-6:
            out.append(i)
    return out


#: Labels never tagged in the images.
UNTAGGED = {"wall", "floor"}
#: Which objects the images label: the named ones (an instruction's and the goal's), all, none.
TAG_MODES = ("named", "all", "none")


def objects_to_tag(problem: Problem, named: set[str] | Sequence[str], mode: str = "named") -> tuple[str, ...]:
    """The ids of the objects whose labels the images draw: with ``"named"`` the objects called
    ``named`` (labels or ids) and the goal's object (:func:`goal_landmark`), with ``"all"`` every
    labelled object but walls and floors, with ``"none"`` none."""
    if mode not in TAG_MODES:
        raise InstructionError(f"tags must be one of {', '.join(TAG_MODES)}, got {mode!r}")
    if mode == "none":
        return ()
    scene = problem.scene
    if mode == "all":
        return tuple(str(o.id) for o in scene.objects if o.label not in UNTAGGED)
    names = set(named)
    goal = goal_landmark(problem)
    if goal != GOAL_MARKER:
        names.add(goal)
    return tuple(str(o.id) for o in scene.objects if (o.label in names or o.id in names) and o.label not in UNTAGGED)


def write_instruction(pref: Preference, problem: Problem, rng: np.random.Generator) -> str:
    """An instruction for ``pref`` from one of its templates (chosen with ``rng``), naming the
    goal as :func:`goal_landmark` does and the preference's objects by their labels."""
    go_phrases = GO_PHRASES[problem.task]
    go = go_phrases[int(rng.integers(len(go_phrases)))].format(goal=goal_landmark(problem).replace("_", " "))
    template = pref.entry.templates[int(rng.integers(len(pref.entry.templates)))]
    names = [o.replace("_", " ") for o in pref.objects] + ["", ""]
    text = template.format(go=go, x=names[0], y=names[1])
    return text[0].upper() + text[1:].rstrip(".") + "."
