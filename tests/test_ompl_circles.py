"""OMPL's own 2-D circles environment (70 circles, 100 queries) as peer test data.

OMPL (tests/resources/circles2D.h) plans for a point robot inside the circles' bounding box
[min(x - r), max(x + r)] x [min(y - r), max(y + r)], where a state is valid when it lies outside
every circle. Here the robot is a disc of radius 1 mm (our navigation robot is a disc; 1 mm is
negligible next to circles of radius >= 1), the circles are upright cylinders, and the floor is
that bounding box. Every returned path is re-checked by an independent numpy check: exact
segment-vs-circle distances and a dense point sampling.
"""

from __future__ import annotations

import numpy as np
import pytest

import vlmplan
from vlmplan import CollisionError, Cylinder, InvalidProblemError, NavigationProblem, Scene

ROBOT_RADIUS = 1e-3
#: Dense re-check: a point every 5 mm along each path.
DENSE_RESOLUTION = 0.005
#: Planner runs per query: 2 BiRRT + 2 PRM (shortest and sinusoidal).
RUNS = ["birrt", "prm"]
N_PER_QUERY = 4
#: The counts this data set gives (see classify()): a changed data set or geometry shows up here.
EXPECTED_COUNTS = {"valid": 100, "in_collision": 0, "out_of_bounds": 0}


def load(peer_dir):
    circles = np.loadtxt(peer_dir / "circles.tsv", skiprows=1, ndmin=2)  # id x y r
    queries = np.loadtxt(peer_dir / "queries.tsv", skiprows=1, ndmin=2)  # id sx sy gx gy
    assert circles.shape == (70, 4), circles.shape
    assert queries.shape == (100, 5), queries.shape
    return circles, queries


def bounding_box(circles):
    x, y, r = circles[:, 1], circles[:, 2], circles[:, 3]
    return (float((x - r).min()), float((y - r).min())), (float((x + r).max()), float((y + r).max()))


def circles_scene(circles) -> Scene:
    objects = [
        Cylinder("circle", center=(x, y, 0.5), radius=r, height=1.0, obstacle=True, id=f"circle_{int(i)}")
        for i, x, y, r in circles
    ]
    return Scene("ompl_circles2d", bounding_box(circles), objects)


def clearance(points, circles):
    """Distance from each point (k, 2) to the nearest circle boundary (negative inside)."""
    d = (
        np.hypot(points[:, None, 0] - circles[None, :, 1], points[:, None, 1] - circles[None, :, 2])
        - circles[None, :, 3]
    )
    return d.min(axis=1)


def segment_clearance(a, b, circles):
    """Exact distance from each segment a[i] -> b[i] to the nearest circle boundary."""
    c = circles[None, :, 1:3]  # (1, n, 2)
    ab = (b - a)[:, None, :]
    t = np.einsum("kij,kij->ki", c - a[:, None, :], ab) / np.maximum(np.einsum("kij,kij->ki", ab, ab), 1e-300)
    closest = a[:, None, :] + np.clip(t, 0.0, 1.0)[..., None] * ab
    d = np.linalg.norm(c - closest, axis=2) - circles[None, :, 3]
    return d.min(axis=1)


def densify(path, resolution):
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / resolution)))
        t = np.arange(1, k + 1)[:, None] / k
        pts.append(a + t * (b - a))
    return np.vstack(pts)


def classify(point, circles, lo, hi):
    """What OMPL's environment plus our 1 mm disc say about a start or goal."""
    x, y = point
    r = ROBOT_RADIUS
    if not (lo[0] + r <= x <= hi[0] - r and lo[1] + r <= y <= hi[1] - r):
        return "out_of_bounds"
    if clearance(np.array([point]), circles)[0] < r:
        return "in_collision"
    return "valid"


def check_path(path, start, goal, circles, lo, hi):
    assert path.ndim == 2 and path.shape[1] == 2 and path.dtype == np.float64
    assert np.array_equal(path[0], start) and np.array_equal(path[-1], goal)
    r = ROBOT_RADIUS
    assert np.all(path[:, 0] >= lo[0] + r) and np.all(path[:, 0] <= hi[0] - r)
    assert np.all(path[:, 1] >= lo[1] + r) and np.all(path[:, 1] <= hi[1] - r)
    exact = segment_clearance(path[:-1], path[1:], circles)
    assert exact.min() >= r - 1e-9, f"segment {exact.argmin()} comes {r - exact.min():.3g} m into a circle"
    dense = densify(path, DENSE_RESOLUTION)
    assert clearance(dense, circles).min() >= r - 1e-9


def test_scene_follows_ompl_conventions(peer_dir):
    circles, _ = load(peer_dir)
    scene = circles_scene(circles)
    lo, hi = scene.bounds
    assert lo == (2.0, -4.6) and hi == (66.0, 62.0)
    assert len(scene.objects) == 70 and scene.objects[0].id == "circle_1"
    # the Rust world sees the same circles as the numpy check (away from the boundaries)
    world = NavigationProblem(scene, start=(10.0, 10.0), goal=(10.0, 10.0), robot_radius=ROBOT_RADIUS).world
    pts = np.random.default_rng(0).uniform(np.add(lo, ROBOT_RADIUS), np.subtract(hi, ROBOT_RADIUS), size=(2000, 2))
    d = np.hypot(pts[:, None, 0] - circles[None, :, 1], pts[:, None, 1] - circles[None, :, 2]) - circles[None, :, 3]
    compared = 0
    for p, dp in zip(pts, d):
        if np.abs(dp - ROBOT_RADIUS).min() < 1e-6:
            continue
        expected = [f"circle_{int(i)}" for i in circles[dp < ROBOT_RADIUS, 0]]
        assert sorted(world.collisions(list(p))) == sorted(expected), p
        compared += 1
    assert compared > 1990
    for i, x, y, _ in circles:
        assert f"circle_{int(i)}" in world.collisions([x, y])


def test_all_queries(peer_dir):
    circles, queries = load(peer_dir)
    scene = circles_scene(circles)
    lo, hi = scene.bounds
    counts = {"valid": 0, "in_collision": 0, "out_of_bounds": 0}
    n_paths = 0
    n_failed_runs = 0
    n_blocked_lines = 0
    for qid, sx, sy, gx, gy in queries:
        start, goal = (sx, sy), (gx, gy)
        kinds = [classify(start, circles, lo, hi), classify(goal, circles, lo, hi)]
        problem = NavigationProblem(scene, start=start, goal=goal, robot_radius=ROBOT_RADIUS)
        if "out_of_bounds" in kinds:
            counts["out_of_bounds"] += 1
            with pytest.raises(InvalidProblemError, match="outside the allowed range"):
                vlmplan.sample(problem, n=N_PER_QUERY, seed=int(qid), planners=RUNS)
            continue
        if "in_collision" in kinds:
            counts["in_collision"] += 1
            with pytest.raises(CollisionError, match="circle_"):
                vlmplan.sample(problem, n=N_PER_QUERY, seed=int(qid), planners=RUNS)
            continue
        counts["valid"] += 1
        line = np.array([start, goal])
        if segment_clearance(line[:1], line[1:], circles)[0] < ROBOT_RADIUS:
            # the straight line is blocked: the numpy check and vlmplan's re-check both see it
            n_blocked_lines += 1
            with pytest.raises(AssertionError):
                check_path(line, line[0], line[1], circles, lo, hi)
            assert vlmplan.check_path(problem, line)
        c = vlmplan.sample(problem, n=N_PER_QUERY, seed=int(qid), planners=RUNS)
        n_failed_runs += len(c.failed)
        # the circles leave every query connected: all four runs must succeed
        assert len(c) == N_PER_QUERY, (int(qid), c.summary())
        assert sorted(cand.planner for cand in c) == ["birrt", "birrt", "prm", "prm"]
        for cand in c:
            check_path(cand.path, np.array(start), np.array(goal), circles, lo, hi)
            n_paths += 1
    print(
        f"\nOMPL circles2d: {counts['valid']} valid queries, {counts['in_collision']} with start/goal in "
        f"collision, {counts['out_of_bounds']} out of bounds; {n_paths} paths checked, {n_failed_runs} failed runs; "
        f"{n_blocked_lines} straight lines blocked"
    )
    assert n_blocked_lines > 20  # the circles make these queries non-trivial
    assert sum(counts.values()) == 100
    assert counts == EXPECTED_COUNTS


def test_invalid_queries_get_the_right_error(peer_dir):
    """The data set has no invalid query; make sure the two error branches above work here too."""
    circles, queries = load(peer_dir)
    scene = circles_scene(circles)
    lo, hi = scene.bounds
    _, sx, sy, gx, gy = queries[0]
    i, x, y, _ = circles[5]
    assert classify((x, y), circles, lo, hi) == "in_collision"
    with pytest.raises(CollisionError, match=f"start is in collision with circle_{int(i)}"):
        vlmplan.sample(NavigationProblem(scene, start=(x, y), goal=(gx, gy), robot_radius=ROBOT_RADIUS), n=1)
    outside = (hi[0] + 1.0, sy)
    assert classify(outside, circles, lo, hi) == "out_of_bounds"
    with pytest.raises(InvalidProblemError, match="goal is outside the allowed range"):
        vlmplan.sample(NavigationProblem(scene, start=(sx, sy), goal=outside, robot_radius=ROBOT_RADIUS), n=1)
