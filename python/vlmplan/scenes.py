"""Built-in scenes and problems.

Each scene is declared once with :class:`vlmplan.Scene`; the same declaration feeds the Rust
collision world and PyBullet. ``names()`` lists the scenes, ``load(name)`` returns one,
``problem(name)`` returns a named planning problem (``"<scene>/<problem>"``), and
``load_file(path)`` reads a scene a user wrote as JSON (see the README for the schema).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Callable

from .errors import SceneError
from .planning import ArmProblem, NavigationProblem, Problem
from .scene import Box, Cylinder, Mesh, Scene, Sphere

WALL_HEIGHT = 2.5
WALL_THICKNESS = 0.12

# Colours (RGBA) that read well in an image and stay apart from the trail palette.
WOOD = (0.55, 0.38, 0.22, 1.0)
LIGHT_WOOD = (0.76, 0.62, 0.45, 1.0)
WALL = (0.85, 0.84, 0.80, 1.0)
FABRIC = (0.35, 0.42, 0.55, 1.0)
WHITE = (0.95, 0.95, 0.93, 1.0)
STEEL = (0.62, 0.64, 0.67, 1.0)
LEAF = (0.20, 0.45, 0.22, 1.0)
DARK = (0.15, 0.15, 0.17, 1.0)


def _wall(x0: float, y0: float, x1: float, y1: float) -> Box:
    """A wall segment from (x0, y0) to (x1, y1), axis-aligned."""
    t = WALL_THICKNESS
    sx = abs(x1 - x0) if x1 != x0 else t
    sy = abs(y1 - y0) if y1 != y0 else t
    return Box("wall", center=((x0 + x1) / 2, (y0 + y1) / 2, WALL_HEIGHT / 2),
               size=(sx, sy, WALL_HEIGHT), color=WALL)


def two_room_flat() -> Scene:
    """A 10 m × 8 m flat: living room and kitchen on the left, bedroom on the right, split by a
    wall with two doorways; furniture people name."""
    objects = [
        # Partition wall at x = 5.5 with doorways at y in [1.2, 2.2] and [5.2, 6.2].
        _wall(5.5, 0.0, 5.5, 1.2),
        _wall(5.5, 2.2, 5.5, 5.2),
        _wall(5.5, 6.2, 5.5, 8.0),
        # Kitchen wall stub at y = 5 from x = 0 to 2.2 (open plan beyond).
        _wall(0.0, 5.0, 2.2, 5.0),
        Box("table", center=(3.0, 3.0, 0.38), size=(1.4, 0.8, 0.76), color=WOOD),
        Box("chair", center=(3.0, 2.2, 0.45), size=(0.45, 0.45, 0.9), color=LIGHT_WOOD),
        Box("chair", center=(3.0, 3.8, 0.45), size=(0.45, 0.45, 0.9), color=LIGHT_WOOD),
        Box("sofa", center=(1.0, 2.0, 0.4), size=(0.9, 2.0, 0.8), color=FABRIC),
        Box("fridge", center=(0.4, 7.5, 0.9), size=(0.7, 0.7, 1.8), color=WHITE),
        Box("oven", center=(1.4, 7.6, 0.45), size=(0.6, 0.6, 0.9), color=STEEL),
        Cylinder("column", center=(4.2, 5.8, WALL_HEIGHT / 2), radius=0.2, height=WALL_HEIGHT, color=WALL),
        Cylinder("plant", center=(4.9, 0.5, 0.5), radius=0.25, height=1.0, color=LEAF),
        Box("bed", center=(8.7, 6.6, 0.3), size=(2.2, 1.6, 0.6), color=FABRIC),
        Box("shelf", center=(9.75, 2.5, 1.0), size=(0.4, 1.6, 2.0), color=WOOD),
        Cylinder("lamp", center=(7.2, 4.0, 0.8), radius=0.18, height=1.6, color=(0.95, 0.85, 0.45, 1.0)),
        Box("tv", center=(7.5, 0.15, 0.6), size=(1.2, 0.2, 0.7), color=DARK),
        Box("rug", center=(7.8, 3.0, 0.005), size=(2.0, 1.4, 0.01), color=(0.7, 0.3, 0.3, 1.0), obstacle=False),
        Box("window", center=(10.0 - 0.03, 5.0, 1.4), size=(0.06, 1.2, 1.0), color=(0.6, 0.8, 0.95, 1.0), obstacle=False),
        Box("painting", center=(3.0, 8.0 - 0.03, 1.6), size=(1.0, 0.04, 0.7), color=(0.8, 0.5, 0.2, 1.0), obstacle=False),
    ]
    return Scene("two_room_flat", bounds=((0.0, 0.0), (10.0, 8.0)), objects=objects)


#: The Panda stands on the table top at this point.
TABLETOP_BASE = (0.0, 0.0, 0.75)


def _vase_vertices(radius: float = 0.06, height: float = 0.25, sides: int = 8) -> list[tuple[float, float, float]]:
    verts = []
    for z, r in ((-height / 2, radius * 0.6), (0.0, radius), (height / 2, radius * 0.7)):
        for k in range(sides):
            a = 2 * math.pi * k / sides
            verts.append((r * math.cos(a), r * math.sin(a), z))
    return verts


def panda_tabletop() -> Scene:
    """The Franka Panda standing at the back of a 1.6 m × 1.0 m table with everyday objects."""
    top = TABLETOP_BASE[2]
    objects = [
        Box("table", center=(0.45, 0.0, top / 2), size=(1.6, 1.0, top), color=LIGHT_WOOD),
        Box("box", center=(0.55, 0.0, top + 0.15), size=(0.14, 0.14, 0.30), color=(0.75, 0.55, 0.30, 1.0)),
        Cylinder("mug", center=(0.45, 0.32, top + 0.05), radius=0.045, height=0.10, color=(0.85, 0.2, 0.2, 1.0)),
        Cylinder("bottle", center=(0.65, -0.30, top + 0.12), radius=0.035, height=0.24, color=(0.2, 0.6, 0.3, 1.0)),
        Sphere("ball", center=(0.35, -0.35, top + 0.05), radius=0.05, color=(0.9, 0.6, 0.1, 1.0)),
        Box("book", center=(0.75, 0.25, top + 0.02), size=(0.22, 0.15, 0.04), color=(0.2, 0.3, 0.7, 1.0)),
        Mesh("vase", vertices=_vase_vertices(), center=(0.80, -0.05, top + 0.125), color=(0.6, 0.4, 0.7, 1.0)),
    ]
    return Scene("panda_tabletop", bounds=((-0.5, -0.6), (1.3, 0.6)), objects=objects)


_SCENES: dict[str, Callable[[], Scene]] = {
    "two_room_flat": two_room_flat,
    "panda_tabletop": panda_tabletop,
}

#: The arm's start and goal of the tabletop problems: reaching over the table from the left of
#: the box to its right, where the straight joint-space line sweeps through the box.
PANDA_LEFT = (0.9, 0.3, 0.0, -2.0, 0.0, 2.3, 0.785)
PANDA_RIGHT = (-0.9, 0.3, 0.0, -2.0, 0.0, 2.3, 0.785)

_PROBLEMS: dict[str, Callable[[], Problem]] = {
    "two_room_flat/sofa_to_bed": lambda: NavigationProblem(load("two_room_flat"), start=(1.0, 3.6), goal=(8.5, 5.0),
                                                           robot_radius=0.3),
    "two_room_flat/fridge_to_tv": lambda: NavigationProblem(load("two_room_flat"), start=(0.8, 6.4), goal=(7.5, 1.0),
                                                            robot_radius=0.3),
    "panda_tabletop/left_to_right": lambda: ArmProblem(load("panda_tabletop"), base=TABLETOP_BASE,
                                                       start=PANDA_LEFT, goal=PANDA_RIGHT),
}

#: The main job's default problem.
DEFAULT_PROBLEM = "two_room_flat/sofa_to_bed"


def names() -> list[str]:
    """Names of the built-in scenes."""
    return sorted(_SCENES)


def load(name: str) -> Scene:
    """A built-in scene by name (a fresh copy each call)."""
    if name not in _SCENES:
        raise SceneError(f"no built-in scene '{name}'; choose one of {names()} or load a JSON file with load_file()")
    return _SCENES[name]()


def problem_names() -> list[str]:
    """Names of the built-in problems, ``"<scene>/<problem>"``."""
    return sorted(_PROBLEMS)


def problem(name: str) -> Problem:
    """A built-in planning problem by name."""
    if name not in _PROBLEMS:
        raise SceneError(f"no built-in problem '{name}'; choose one of {problem_names()}")
    return _PROBLEMS[name]()


def load_file(path: str | Path) -> Scene:
    """Reads a scene from a JSON file (``Scene.to_json`` writes the same schema)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise SceneError(f"cannot read scene file {p}: {e.strerror}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise SceneError(f"scene file {p} is not valid JSON: {e}") from None
    try:
        return Scene.from_dict(data)
    except SceneError as e:
        raise SceneError(f"scene file {p}: {e}") from None
