"""The built-in scenes and problems: each scene loads and round-trips through JSON, the homes have
rooms and the furniture people name, the Panda stands on its table with everyday objects in reach,
and every problem is solvable and (for the homes) solved in topologically different ways."""

from __future__ import annotations

import numpy as np
import pytest

import vlmplan
from vlmplan import Box, Cylinder, Scene, scenes

#: Every one of these labels appears in at least one home.
FURNITURE = {
    "table",
    "chair",
    "sofa",
    "bed",
    "shelf",
    "lamp",
    "plant",
    "oven",
    "fridge",
    "column",
    "door",
    "window",
    "painting",
    "tv",
}
PANDA_LOWER = np.array([-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671])
PANDA_UPPER = np.array([2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671])

#: The obstacle each navigation problem's candidates must pass on both sides (seed 0, 50 candidates).
PIVOTS = {
    "two_room_flat/sofa_to_bed": "wall_2",
    "two_room_flat/fridge_to_tv": "wall_2",
    "two_room_flat/oven_to_shelf": "wall_2",
    "studio_apartment/sofa_to_fridge": "wall_2",
    "studio_apartment/bed_to_bathroom": "table_1",
    "studio_apartment/front_door_to_shelf": "table_1",
    "family_house_ground_floor/sofa_to_oven": "island",
    "family_house_ground_floor/desk_to_dining_table": "table",
    "family_house_ground_floor/front_door_to_fridge": "tv",
    "l_shaped_flat/bed_to_fridge": "table_1",
    "l_shaped_flat/sofa_to_bathroom": "table_1",
    "l_shaped_flat/front_door_to_oven": "table_2",
    "loft_with_columns/sofa_to_fridge": "column_2",
    "loft_with_columns/bed_to_armchair": "column_1",
    "loft_with_columns/front_door_to_bathroom": "wall_2",
}

PROBLEMS = scenes.problem_names()


def _task(scene_name: str) -> str:
    tasks = {scenes.problem(p).task for p in PROBLEMS if p.split("/")[0] == scene_name}
    assert len(tasks) == 1, f"{scene_name}: problems of tasks {tasks}"
    return tasks.pop()


NAV_SCENES = [s for s in scenes.names() if _task(s) == "navigation"]
ARM_SCENES = [s for s in scenes.names() if _task(s) == "manipulation"]
NAV_PROBLEMS = [p for p in PROBLEMS if p.split("/")[0] in NAV_SCENES]


def test_scene_and_problem_counts():
    assert len(NAV_SCENES) >= 5 and len(ARM_SCENES) >= 3
    for s in scenes.names():
        n = sum(p.split("/")[0] == s for p in PROBLEMS)
        assert n >= (3 if s in NAV_SCENES else 2), f"{s} has {n} problems"
    assert set(PIVOTS) == set(NAV_PROBLEMS)


@pytest.mark.parametrize("name", scenes.names())
def test_scene_loads_and_round_trips(name):
    scene = scenes.load(name)
    assert isinstance(scene, Scene) and scene.name == name
    assert Scene.from_json(scene.to_json()).to_dict() == scene.to_dict()


@pytest.mark.parametrize("name", NAV_SCENES)
def test_home_layout(name):
    scene = scenes.load(name)
    (x0, y0), (x1, y1) = scene.bounds
    assert 8.0 <= x1 - x0 <= 14.0 and 8.0 <= y1 - y0 <= 14.0
    walls = [o for o in scene.objects if o.label == "wall"]
    assert len(walls) >= 4, "three rooms need at least four wall pieces"
    for o in scene.objects:
        if o.obstacle and o.label != "wall" and o.color is not None:
            # woods, greys and muted fabrics: no colour the trails could be mistaken for
            assert max(o.color[:3]) - min(o.color[:3]) <= 0.5, f"{o.id} colour {o.color} is too saturated"
        if isinstance(o, Box):
            assert x0 <= o.center[0] <= x1 and y0 <= o.center[1] <= y1, o.id


def test_homes_have_the_furniture_people_name():
    labels = set().union(*(scenes.load(s).labels for s in NAV_SCENES))
    assert FURNITURE <= labels, f"missing {FURNITURE - labels}"


@pytest.mark.parametrize("name", ARM_SCENES)
def test_panda_table(name):
    problems = [scenes.problem(p) for p in PROBLEMS if p.split("/")[0] == name]
    scene = problems[0].scene
    things = [o for o in scene.objects if o.id != "table"]
    assert 4 <= len(things) <= 8
    for p in problems:
        assert p.world.support_ids == ["table"]
        bx, by, _ = p.base
        for o in things:
            d = float(np.hypot(o.center[0] - bx, o.center[1] - by))
            assert 0.3 <= d <= 0.85, f"{o.id} is {d:.2f} m from the base"
    # the straight joint-space line of at least one problem runs into something
    assert any(not p.world.is_free_motion(list(p.start), list(p.goal)) for p in problems)


@pytest.mark.parametrize("name", PROBLEMS)
def test_problem_solvable(name):
    p = scenes.problem(name)
    assert p.world.is_free(list(p.start)) and p.world.is_free(list(p.goal))
    if p.task == "manipulation":
        table = p.scene.object("table")
        assert isinstance(table, Box)
        top = table.center[2] + table.size[2] / 2
        for q in (p.start, p.goal):
            q = np.asarray(q)
            assert np.all(q >= PANDA_LOWER) and np.all(q <= PANDA_UPPER)
            x, y, z = p.world.end_effector(list(q))
            assert z > top + 0.05
            assert abs(x - table.center[0]) < table.size[0] / 2 and abs(y - table.center[1]) < table.size[1] / 2
    c = vlmplan.sample(p, n=10, seed=0)
    assert len(c) >= 8, c.summary()


def _resample(path: np.ndarray, m: int = 50) -> np.ndarray:
    """``m`` points evenly spaced by arc length along ``path`` (xy)."""
    xy = np.asarray(path)[:, :2]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    t = np.linspace(0.0, s[-1], m)
    return np.stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])], axis=1)


def _turns(path: np.ndarray, c: np.ndarray) -> float:
    """The angle a path sweeps round point ``c`` (radians)."""
    d = np.asarray(path)[:, :2] - c
    a = np.arctan2(d[:, 1], d[:, 0])
    return float(np.sum((np.diff(a) + np.pi) % (2 * np.pi) - np.pi))


@pytest.mark.parametrize("name", NAV_PROBLEMS)
def test_navigation_routes_differ(name):
    p = scenes.problem(name)
    c = vlmplan.sample(p, n=50, seed=0)
    assert len(c) >= 40, c.summary()
    r = np.array([_resample(x) for x in c.paths])
    apart = np.linalg.norm(r[:, None] - r[None], axis=-1).max(axis=-1)
    assert apart.max() > 1.0, "no two candidates more than 1 m apart"
    # two paths between the same ends sweep angles round a point that differ by 2π × (how many
    # times the loop they make winds round it): different values = different sides
    pivot = p.scene.object(PIVOTS[name])
    assert isinstance(pivot, (Box, Cylinder))
    turns = np.array([_turns(x, np.array(pivot.center[:2])) for x in c.paths])
    side = np.round((turns - turns[0]) / (2 * np.pi)).astype(int)
    counts = np.unique(side, return_counts=True)[1]
    assert len(counts) >= 2 and np.sort(counts)[-2] >= 2, f"{pivot.id} passed on one side only: {counts}"
