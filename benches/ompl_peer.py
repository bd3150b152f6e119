"""OMPL's RRTConnect on the same jobs as vlmplan's planner: the benchmark's peer.

Each job is ``n`` independent solves; every solve builds a fresh ``RRTConnect`` and
``ProblemDefinition`` (the state space and ``SpaceInformation`` are shared) and seeds OMPL's
global RNG with ``seed + i`` first, so solve ``i`` is reproducible on its own. A solve's ``time``
is the wall time of planner construction, ``setup()`` and ``solve()``; the path is not simplified
unless ``simplify=True`` (then ``simplify_time`` is reported separately and not included).

* :func:`ompl_rrtconnect_disc` — a disc robot in the floor plane; validity is a plain-Python
  disc-vs-footprint check of the scene (:func:`footprint_collisions`), the kind of checker a
  Python user of OMPL writes.
* :func:`ompl_rrtconnect_panda` — the Franka Panda; validity is
  ``PyBulletWorld.arm_collisions(q) == []`` with self-collision among non-adjacent links.

OMPL 2.x Python bindings (nanobind; the PyPI wheel ``ompl``), as used here:

* a validity checker is any Python callable ``f(state) -> bool`` passed to
  ``SpaceInformation.setStateValidityChecker`` (no ``StateValidityCheckerFn`` wrapper);
  the state arrives as ``RealVectorStateType``, read with ``state[i]`` / ``state[0:n]``;
* states come from ``si.allocState()`` and are written with ``state[i] = v``
  (there is no ``ScopedState``);
* ``RRTConnect.solve`` takes a time in seconds or a ``PlannerTerminationCondition``; the status'
  ``getStatus()`` is a ``PlannerStatus.PlannerStatusType``;
* ``ompl.util.RNG.setSeed(s)`` (static, ``s > 0``) may be called again between solves: OMPL logs
  "Random number generation already started..." as an ERROR, but the re-seed takes effect
  (identical paths for identical seeds); the log level is lowered around the call to hide it;
* the wheel prints nanobind "leaked" warnings at interpreter exit — harmless.

Run ``python benches/ompl_peer.py`` (``--panda`` for the arm job as well) for a demo.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

try:
    import vlmplan.scene  # noqa: F401
except ImportError:  # running from a checkout without installing
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "python"))

import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from vlmplan.errors import CollisionError, InvalidProblemError, SettingsError
from vlmplan.scene import Box, Cylinder, Mesh, Scene, Sphere

# --------------------------------------------------------------------------- footprints


def _hull_2d(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Counter-clockwise convex hull (Andrew's monotone chain)."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def _seg_dist(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0.0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / L2))
    return math.hypot(px - (ax + t * dx), py - (ay + t * dy))


class _Footprint:
    """One obstacle's footprint: ``distance(x, y)`` is the 2D signed-ish distance (<= 0 inside)."""

    __slots__ = ("id", "kind", "cx", "cy", "c", "s", "hx", "hy", "r", "poly", "box")

    def __init__(self, obj: Any) -> None:
        self.id = obj.id
        self.cx, self.cy = obj.center[0], obj.center[1]
        self.c, self.s = math.cos(obj.yaw), math.sin(obj.yaw)
        if isinstance(obj, Box):
            self.kind = "box"
            self.hx, self.hy = obj.size[0] / 2, obj.size[1] / 2
            ext = abs(self.c) * self.hx + abs(self.s) * self.hy, abs(self.s) * self.hx + abs(self.c) * self.hy
        elif isinstance(obj, (Cylinder, Sphere)):
            self.kind = "circle"
            self.r = obj.radius
            ext = (self.r, self.r)
        elif isinstance(obj, Mesh):
            self.kind = "poly"
            pts = [
                (self.cx + self.c * v[0] - self.s * v[1], self.cy + self.s * v[0] + self.c * v[1]) for v in obj.vertices
            ]
            self.poly = _hull_2d(pts)
            xs, ys = [p[0] for p in self.poly], [p[1] for p in self.poly]
            self.box = (min(xs), min(ys), max(xs), max(ys))
        else:  # pragma: no cover
            raise InvalidProblemError(f"object '{obj.id}': unsupported kind")
        if self.kind != "poly":
            self.box = (self.cx - ext[0], self.cy - ext[1], self.cx + ext[0], self.cy + ext[1])

    def distance(self, x: float, y: float) -> float:
        if self.kind == "circle":
            return math.hypot(x - self.cx, y - self.cy) - self.r
        if self.kind == "box":
            dx, dy = x - self.cx, y - self.cy
            lx, ly = self.c * dx + self.s * dy, -self.s * dx + self.c * dy
            ex, ey = abs(lx) - self.hx, abs(ly) - self.hy
            if ex <= 0.0 and ey <= 0.0:
                return max(ex, ey)
            return math.hypot(max(ex, 0.0), max(ey, 0.0))
        poly = self.poly
        n = len(poly)
        if n < 3:  # degenerate (a vertical sheet): distance to the segment
            a, b = poly[0], poly[-1]
            return _seg_dist(x, y, a[0], a[1], b[0], b[1])
        inside = True
        best = math.inf
        for i in range(n):
            ax, ay = poly[i]
            bx, by = poly[(i + 1) % n]
            if (bx - ax) * (y - ay) - (by - ay) * (x - ax) < 0.0:
                inside = False
            d = _seg_dist(x, y, ax, ay, bx, by)
            if d < best:
                best = d
        return -best if inside else best


def footprint_checker(scene: Scene, radius: float) -> Callable[[float, float], list[str]]:
    """A pure-Python function ``hits(x, y) -> [object ids]`` for a disc of ``radius``: the
    obstacle objects (``obstacle=True``) whose footprint (whole vertical extent projected to the
    floor) the disc overlaps. Touching is not a hit (distance must be ``< radius``)."""
    r = float(radius)
    prints = [_Footprint(o) for o in scene.objects if o.obstacle]
    boxes = [(fp, fp.box[0] - r, fp.box[1] - r, fp.box[2] + r, fp.box[3] + r) for fp in prints]

    def hits(x: float, y: float) -> list[str]:
        out = []
        for fp, x0, y0, x1, y1 in boxes:
            if x0 <= x <= x1 and y0 <= y <= y1 and fp.distance(x, y) < r:
                out.append(fp.id)
        return out

    return hits


def footprint_collisions(scene: Scene, xy: Sequence[float], radius: float) -> list[str]:
    """Ids of the obstacle footprints a disc of ``radius`` at ``xy`` overlaps (see
    :func:`footprint_checker`)."""
    return footprint_checker(scene, radius)(float(xy[0]), float(xy[1]))


# --------------------------------------------------------------------------- OMPL plumbing


@contextlib.contextmanager
def _log_level(level: Any) -> Iterator[None]:
    old = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(old)


def _seed(seed: int) -> None:
    # OMPL logs an ERROR when the seed changes after the first RNG exists, but applies it.
    with _log_level(ou.LogLevel.LOG_NONE):
        ou.RNG.setSeed(int(seed))


def _check_common(n: int, time_limit: float, resolution: float, range_: float | None, seed: int) -> None:
    if not (isinstance(n, int) and n >= 1):
        raise SettingsError(f"n must be a positive integer, got {n!r}")
    if not (math.isfinite(time_limit) and time_limit > 0):
        raise SettingsError(f"time_limit must be positive, got {time_limit!r}")
    if not (math.isfinite(resolution) and 0 < resolution <= 1):
        raise SettingsError(f"resolution is a fraction of the space extent in (0, 1], got {resolution!r}")
    if range_ is not None and not (math.isfinite(range_) and range_ > 0):
        raise SettingsError(f"range_ must be positive, got {range_!r}")
    if not (isinstance(seed, int) and seed >= 1):
        raise SettingsError(f"seed must be an integer >= 1 (OMPL ignores 0), got {seed!r}")


def real_vector_space(lower: Sequence[float], upper: Sequence[float]) -> Any:
    """An OMPL ``RealVectorStateSpace`` with these bounds."""
    dim = len(lower)
    space = ob.RealVectorStateSpace(dim)
    bounds = ob.RealVectorBounds(dim)
    for i in range(dim):
        bounds.setLow(i, float(lower[i]))
        bounds.setHigh(i, float(upper[i]))
    space.setBounds(bounds)
    return space


class _WorldMotionValidator(ob.MotionValidator):
    """An OMPL motion validator asking a vlmplan world (``is_free_motion``: exact swept-disc
    checks for navigation, certified motions for the arm) once per motion."""

    def __init__(self, si: Any, world: Any, dim: int) -> None:
        super().__init__(si)
        self.world, self.dim = world, dim

    def checkMotion(self, s1: Any, s2: Any, *_: Any) -> bool:  # noqa: N802 - OMPL's name
        return bool(self.world.is_free_motion(s1[0 : self.dim], s2[0 : self.dim]))


def _run_rrtconnect(
    lower: Sequence[float],
    upper: Sequence[float],
    is_valid: Callable[[Any], bool],
    start: np.ndarray,
    goal: np.ndarray,
    *,
    n: int,
    time_limit: float,
    range_: float | None,
    resolution: float,
    seed: int,
    simplify: bool,
    motion_world: Any = None,
) -> list[dict[str, Any]]:
    dim = len(lower)
    space = real_vector_space(lower, upper)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(is_valid)
    si.setStateValidityCheckingResolution(float(resolution))
    validator = None
    if motion_world is not None:
        validator = _WorldMotionValidator(si, motion_world, dim)
        si.setMotionValidator(validator)
    si.setup()

    s0, s1 = si.allocState(), si.allocState()
    for i in range(dim):
        s0[i] = float(start[i])
        s1[i] = float(goal[i])

    results = []
    with _log_level(ou.LogLevel.LOG_WARN):
        for k in range(n):
            _seed(seed + k)
            t0 = time.perf_counter()
            pdef = ob.ProblemDefinition(si)
            pdef.setStartAndGoalStates(s0, s1)
            planner = og.RRTConnect(si)
            if range_ is not None:
                planner.setRange(float(range_))
            planner.setProblemDefinition(pdef)
            planner.setup()
            status = planner.solve(float(time_limit))
            elapsed = time.perf_counter() - t0
            st = status.getStatus()
            solved = st == ob.PlannerStatus.PlannerStatusType.EXACT_SOLUTION
            entry: dict[str, Any] = {"time": elapsed, "solved": bool(solved), "status": st.name}
            path = np.zeros((0, dim))
            if pdef.hasSolution():
                geo = pdef.getSolutionPath()
                if simplify and solved:
                    ts = time.perf_counter()
                    og.PathSimplifier(si).simplifyMax(geo)
                    entry["simplify_time"] = time.perf_counter() - ts
                # copy out now: the states belong to the problem definition
                path = np.array([st_[0:dim] for st_ in geo.getStates()], dtype=float)
            entry["path"] = path
            results.append(entry)
    return results


def summarize(results: list[dict[str, Any]]) -> dict[str, float]:
    """Median / mean / total time, success count and median path length of a batch."""
    times = [r["time"] for r in results]
    lengths = [
        float(np.linalg.norm(np.diff(r["path"], axis=0), axis=1).sum())
        for r in results
        if r["solved"] and len(r["path"]) > 1
    ]
    return {
        "n": len(results),
        "solved": sum(r["solved"] for r in results),
        "total_time": sum(times),
        "median_time": statistics.median(times),
        "mean_time": statistics.fmean(times),
        "median_length": statistics.median(lengths) if lengths else float("nan"),
    }


# --------------------------------------------------------------------------- jobs


def ompl_rrtconnect_disc(
    scene: Scene,
    start: Sequence[float],
    goal: Sequence[float],
    radius: float,
    n: int = 50,
    time_limit: float = 5.0,
    range_: float | None = None,
    resolution: float = 0.01,
    *,
    seed: int = 1,
    simplify: bool = False,
) -> list[dict[str, Any]]:
    """``n`` RRTConnect solves for a disc of ``radius`` from ``start`` to ``goal`` (xy).

    The space is ``RealVectorStateSpace(2)`` over the scene bounds shrunk by ``radius``;
    ``resolution`` is OMPL's state validity checking resolution (a fraction of the space's
    maximum extent); ``range_`` is RRTConnect's range (default: OMPL's, 0.2 x maximum extent).
    Returns one ``dict(path=(m, 2) array, time=seconds, solved=bool, status=str)`` per solve.
    """
    _check_common(n, time_limit, resolution, range_, seed)
    r = float(radius)
    if not (math.isfinite(r) and r > 0):
        raise InvalidProblemError(f"radius must be positive, got {radius!r}")
    (x0, y0), (x1, y1) = scene.bounds
    lower, upper = [x0 + r, y0 + r], [x1 - r, y1 - r]
    if not (lower[0] < upper[0] and lower[1] < upper[1]):
        raise InvalidProblemError(f"scene '{scene.name}' is too small for a disc of radius {r}")
    hits = footprint_checker(scene, r)
    ends = {}
    for what, p in (("start", start), ("goal", goal)):
        v = np.asarray(p, dtype=float).reshape(-1)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise InvalidProblemError(f"{what} must be (x, y), got {p!r}")
        if not (lower[0] <= v[0] <= upper[0] and lower[1] <= v[1] <= upper[1]):
            raise InvalidProblemError(
                f"{what} {v.tolist()} is outside the bounds shrunk by the radius {lower}..{upper}"
            )
        h = hits(v[0], v[1])
        if h:
            raise CollisionError(f"{what} {v.tolist()} collides with {h}")
        ends[what] = v

    def is_valid(state: Any) -> bool:
        return not hits(state[0], state[1])

    return _run_rrtconnect(
        lower,
        upper,
        is_valid,
        ends["start"],
        ends["goal"],
        n=n,
        time_limit=time_limit,
        range_=range_,
        resolution=resolution,
        seed=seed,
        simplify=simplify,
    )


def ompl_rrtconnect_panda(
    scene: Scene,
    base: Sequence[float],
    base_yaw: float,
    start: Sequence[float],
    goal: Sequence[float],
    n: int = 50,
    time_limit: float = 10.0,
    resolution: float = 0.01,
    *,
    range_: float | None = None,
    seed: int = 1,
    simplify: bool = False,
    support_ids: Sequence[str] = (),
    finger_opening: float = 0.0,
    tolerance: float = 0.0,
) -> list[dict[str, Any]]:
    """``n`` RRTConnect solves for the Panda standing at ``base`` (x, y, z) with ``base_yaw``.

    The space is ``RealVectorStateSpace(7)`` with the URDF joint limits; a state is valid when
    ``PyBulletWorld.arm_collisions(q, self_pairs=non_adjacent_link_pairs(),
    support_ids=support_ids, tolerance=tolerance)`` is empty. Returns one
    ``dict(path=(m, 7) array, time, solved, status)`` per solve.
    """
    from vlmplan.sim import PyBulletWorld

    _check_common(n, time_limit, resolution, range_, seed)
    with PyBulletWorld(scene, arm_base=base, arm_base_yaw=base_yaw, finger_opening=finger_opening) as world:
        lower, upper = world.joint_limits()
        pairs = world.non_adjacent_link_pairs()
        support = tuple(support_ids)
        ends = {}
        for what, q in (("start", start), ("goal", goal)):
            v = np.asarray(q, dtype=float).reshape(-1)
            if v.shape != (7,) or not np.all(np.isfinite(v)):
                raise InvalidProblemError(f"{what} must be 7 finite joint angles, got {q!r}")
            if np.any(v < lower) or np.any(v > upper):
                raise InvalidProblemError(f"{what} {v.tolist()} is outside the joint limits")
            h = world.arm_collisions(v, self_pairs=pairs, support_ids=support, tolerance=tolerance)
            if h:
                raise CollisionError(f"{what} configuration collides with {h}")
            ends[what] = v

        def is_valid(state: Any) -> bool:
            return not world.arm_collisions(state[0:7], self_pairs=pairs, support_ids=support, tolerance=tolerance)

        return _run_rrtconnect(
            lower,
            upper,
            is_valid,
            ends["start"],
            ends["goal"],
            n=n,
            time_limit=time_limit,
            range_=range_,
            resolution=resolution,
            seed=seed,
            simplify=simplify,
        )


def ompl_rrtconnect_world(
    world: Any,
    start: Sequence[float],
    goal: Sequence[float],
    n: int = 50,
    time_limit: float = 5.0,
    range_: float | None = None,
    *,
    seed: int = 1,
    simplify: bool = False,
) -> list[dict[str, Any]]:
    """``n`` RRTConnect solves in a vlmplan world (``NavWorld`` or ``ArmWorld``) with vlmplan's own
    checks as OMPL's: ``world.is_free`` as the state validity checker and ``world.is_free_motion``
    as the motion validator (one call per motion: exact swept-disc checks for the disc,
    certified motions for the arm) — the fastest checking OMPL can be given here, so the ratio
    against vlmplan measures the planners, not the checkers. Returns what
    :func:`ompl_rrtconnect_disc` returns."""
    _check_common(n, time_limit, 0.5, range_, seed)
    lower, upper = world.limits
    ends = {}
    for what, q in (("start", start), ("goal", goal)):
        v = np.asarray(q, dtype=float).reshape(-1)
        if v.shape != (world.dof,) or not np.all(np.isfinite(v)):
            raise InvalidProblemError(f"{what} must be {world.dof} finite coordinates, got {q!r}")
        if not world.is_free(list(v)):
            raise CollisionError(f"{what} {v.tolist()} collides with {world.collisions(list(v))}")
        ends[what] = v
    dim = world.dof

    def is_valid(state: Any) -> bool:
        return bool(world.is_free(state[0:dim]))

    return _run_rrtconnect(
        lower,
        upper,
        is_valid,
        ends["start"],
        ends["goal"],
        n=n,
        time_limit=time_limit,
        range_=range_,
        resolution=0.5,
        seed=seed,
        simplify=simplify,
        motion_world=world,
    )


# --------------------------------------------------------------------------- demo


def demo_scene() -> Scene:
    """A 10 x 8 m room with a few boxes (walls with gaps, a yawed crate, a pillar)."""
    return Scene(
        "ompl_demo",
        ((0.0, 0.0), (10.0, 8.0)),
        [
            Box("wall", (3.0, 2.75, 1.0), size=(0.2, 5.5, 2.0)),
            Box("wall", (6.5, 5.25, 1.0), size=(0.2, 5.5, 2.0)),
            Box("crate", (4.8, 1.5, 0.4), size=(1.0, 0.8, 0.8), yaw=0.6),
            Box("table", (8.3, 2.5, 0.375), size=(1.6, 0.9, 0.75)),
            Cylinder("pillar", (1.5, 6.0, 1.0), radius=0.3, height=2.0),
        ],
    )


def demo_panda_scene() -> Scene:
    """A Panda on a table (base at (0, 0, 0.7)) with a block in front of it."""
    return Scene(
        "ompl_panda_demo",
        ((-1.0, -1.0), (1.5, 1.0)),
        [
            Box("table", (0.4, 0.0, 0.35), size=(1.2, 1.0, 0.7)),
            Box("block", (0.55, 0.0, 0.85), size=(0.1, 0.2, 0.3)),
        ],
    )


#: Reaching low on either side of the demo block (the straight joint-space line goes through it).
PANDA_DEMO_START = (-0.8, 0.6, 0.0, -1.8, 0.0, 2.4, 0.785)
PANDA_DEMO_GOAL = (0.8, 0.6, 0.0, -1.8, 0.0, 2.4, 0.785)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=50)
    ap.add_argument("--radius", type=float, default=0.3)
    ap.add_argument("--panda", action="store_true", help="also run the Panda job")
    args = ap.parse_args(argv)

    scene = demo_scene()
    t0 = time.perf_counter()
    res = ompl_rrtconnect_disc(scene, (0.8, 0.8), (9.2, 7.2), args.radius, n=args.n)
    wall = time.perf_counter() - t0
    s = summarize(res)
    print(
        f"disc r={args.radius} on {scene.name} (10 x 8 m): {s['solved']}/{s['n']} solved, "
        f"median {s['median_time'] * 1e3:.2f} ms per solve (mean {s['mean_time'] * 1e3:.2f} ms), "
        f"{wall:.3f} s for all {s['n']}, median path length {s['median_length']:.2f} m"
    )
    if args.panda:
        pscene = demo_panda_scene()
        t0 = time.perf_counter()
        res = ompl_rrtconnect_panda(
            pscene, (0.0, 0.0, 0.7), 0.0, PANDA_DEMO_START, PANDA_DEMO_GOAL, n=args.n, support_ids=("table",)
        )
        wall = time.perf_counter() - t0
        s = summarize(res)
        print(
            f"panda on {pscene.name}: {s['solved']}/{s['n']} solved, median {s['median_time'] * 1e3:.2f} ms "
            f"per solve (mean {s['mean_time'] * 1e3:.2f} ms), {wall:.3f} s for all {s['n']}"
        )


if __name__ == "__main__":
    main()
