"""Built-in scenes and problems.

Five homes for navigation (``two_room_flat``, ``studio_apartment``, ``family_house_ground_floor``,
``l_shaped_flat``, ``loft_with_columns``; loosely modelled on the five furnished iGibson homes of
the reference study) and three tables for the Franka Panda (``panda_tabletop``,
``panda_kitchen_table``, ``panda_desk``). Every navigation problem can be solved in topologically
different ways (round either side of a table, through either of two doorways, between or around
columns); every arm problem has a tall object standing between its start and goal.

Each scene is declared once with :class:`vlmplan.Scene`; the same declaration feeds the Rust
collision world and PyBullet. ``names()`` lists the scenes, ``load(name)`` returns one,
``problem(name)`` returns a named planning problem (``"<scene>/<problem>"``), and
``load_file(path)`` reads a scene a user wrote as JSON (see the README for the schema).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from pathlib import Path

from ._util import read_json_file
from .errors import SceneError
from .problems import ArmProblem, NavigationProblem, Problem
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
    return Box("wall", center=((x0 + x1) / 2, (y0 + y1) / 2, WALL_HEIGHT / 2), size=(sx, sy, WALL_HEIGHT), color=WALL)


def two_room_flat() -> Scene:
    """A 10 m × 8 m flat, loosely modelled on iGibson's Benevolence_1_int (the layout is our own):
    living room and kitchen on the left (a wall stub marks the kitchen), bedroom on the right,
    split by a wall with two doorways; furniture people name."""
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
        Box(
            "window", center=(10.0 - 0.03, 5.0, 1.4), size=(0.06, 1.2, 1.0), color=(0.6, 0.8, 0.95, 1.0), obstacle=False
        ),
        Box(
            "painting", center=(3.0, 8.0 - 0.03, 1.6), size=(1.0, 0.04, 0.7), color=(0.8, 0.5, 0.2, 1.0), obstacle=False
        ),
    ]
    return Scene("two_room_flat", bounds=((0.0, 0.0), (10.0, 8.0)), objects=objects)


# ------------------------------------------------------------------ home scenes
# More colours for furniture: woods, greys and muted fabrics (no saturated trail colours).
WALNUT = (0.42, 0.29, 0.19, 1.0)
OAK = (0.70, 0.56, 0.38, 1.0)
GREY_FABRIC = (0.55, 0.55, 0.53, 1.0)
SAGE = (0.48, 0.56, 0.46, 1.0)
TAUPE = (0.62, 0.55, 0.48, 1.0)
CHARCOAL = (0.30, 0.30, 0.32, 1.0)
LINEN = (0.88, 0.84, 0.74, 1.0)
CERAMIC = (0.90, 0.91, 0.90, 1.0)
PLANT = (0.31, 0.46, 0.30, 1.0)
CONCRETE = (0.72, 0.71, 0.68, 1.0)
DOOR = (0.63, 0.50, 0.37, 1.0)
GLASS = (0.74, 0.84, 0.90, 1.0)
RUG = (0.66, 0.58, 0.50, 1.0)
CANVAS = (0.52, 0.46, 0.44, 1.0)
OUTSIDE = (0.68, 0.67, 0.64, 1.0)

DOOR_WIDTH = 0.8
DOOR_HEIGHT = 2.0


def _walls(x0: float, y0: float, x1: float, y1: float, doors: tuple[tuple[float, float], ...] = ()) -> list[Box]:
    """An axis-aligned wall from (x0, y0) to (x1, y1) with doorway gaps ``(a, b)`` measured along
    it (x for a wall along x, y for a wall along y)."""
    along_x = y0 == y1
    a0, a1 = (min(x0, x1), max(x0, x1)) if along_x else (min(y0, y1), max(y0, y1))
    segments, pos = [], a0
    for a, b in sorted(doors):
        if a > pos:
            segments.append((pos, a))
        pos = b
    if a1 > pos:
        segments.append((pos, a1))
    return [_wall(s, y0, e, y0) if along_x else _wall(x0, s, x0, e) for s, e in segments]


def _door_leaf(hinge: tuple[float, float], wall_along: str, swing: int, toward: int) -> Box:
    """An open door leaf at right angles to its wall: hinged at the doorway jamb ``hinge``, just on
    the wall's side of the jamb (``toward`` = +1 when the wall continues towards +x / +y from the
    jamb), swung into the room on side ``swing`` (+1: towards +y for a wall along x, +x for a wall
    along y). It stands beside the doorway without narrowing it."""
    hx, hy = hinge
    off = WALL_THICKNESS / 2 + DOOR_WIDTH / 2
    if wall_along == "x":
        center, size = (hx + toward * 0.03, hy + swing * off, DOOR_HEIGHT / 2), (0.04, DOOR_WIDTH, DOOR_HEIGHT)
    else:
        center, size = (hx + swing * off, hy + toward * 0.03, DOOR_HEIGHT / 2), (DOOR_WIDTH, 0.04, DOOR_HEIGHT)
    return Box("door", center=center, size=size, color=DOOR)


def _front_door(x: float, y: float, along: str) -> Box:
    """A closed entrance door set in the outer wall (the floor's edge) at (x, y)."""
    size = (0.9, 0.06, DOOR_HEIGHT) if along == "x" else (0.06, 0.9, DOOR_HEIGHT)
    return Box("door", center=(x, y, DOOR_HEIGHT / 2), size=size, color=DOOR)


def _window(x: float, y: float, along: str, width: float = 1.4) -> Box:
    size = (width, 0.06, 1.2) if along == "x" else (0.06, width, 1.2)
    return Box("window", center=(x, y, 1.4), size=size, color=GLASS, obstacle=False)


def _painting(x: float, y: float, along: str, width: float = 1.0) -> Box:
    size = (width, 0.04, 0.7) if along == "x" else (0.04, width, 0.7)
    return Box("painting", center=(x, y, 1.6), size=size, color=CANVAS, obstacle=False)


RGBA = tuple[float, float, float, float]


def _box(label: str, x: float, y: float, sx: float, sy: float, h: float, color: RGBA) -> Box:
    """A box standing on the floor: centre (x, y), footprint sx × sy, height h."""
    return Box(label, center=(x, y, h / 2), size=(sx, sy, h), color=color)


def _cyl(label: str, x: float, y: float, r: float, h: float, color: RGBA) -> Cylinder:
    return Cylinder(label, center=(x, y, h / 2), radius=r, height=h, color=color)


def _chair(x: float, y: float) -> Box:
    return _box("chair", x, y, 0.45, 0.45, 0.9, OAK)


def _rug(x: float, y: float, sx: float, sy: float) -> Box:
    return Box("rug", center=(x, y, 0.005), size=(sx, sy, 0.01), color=RUG, obstacle=False)


def studio_apartment() -> Scene:
    """A 10 m × 8 m studio flat, loosely modelled on iGibson's Pomaria_1_int (the layout is our
    own): one large living-and-sleeping room (bed, wardrobe, dining table with four chairs, sofa
    facing the TV) on the left; on the right a bathroom, an entrance hall and a kitchen with a
    small round table. The main room opens onto the hall and, through a second doorway, straight
    onto the kitchen, so trips between them go either way."""
    objects = [
        # Main room | right-hand strip; doorways to the hall (y 3.1–4.1) and the kitchen (y 5.8–6.8).
        *_walls(6.5, 0.0, 6.5, 8.0, doors=((3.1, 4.1), (5.8, 6.8))),
        # Bathroom | hall (doorway x 7.3–8.3), hall | kitchen (doorway x 8.7–9.7).
        *_walls(6.5, 2.6, 10.0, 2.6, doors=((7.3, 8.3),)),
        *_walls(6.5, 4.6, 10.0, 4.6, doors=((8.7, 9.7),)),
        _door_leaf((6.5, 3.1), "y", swing=+1, toward=-1),
        _door_leaf((6.5, 6.8), "y", swing=+1, toward=+1),
        _door_leaf((8.3, 2.6), "x", swing=-1, toward=+1),
        _door_leaf((9.7, 4.6), "x", swing=+1, toward=+1),
        _front_door(9.97, 3.6, "y"),
        # Sleeping corner.
        _box("bed", 1.1, 6.8, 2.1, 1.6, 0.55, LINEN),
        _box("nightstand", 0.3, 7.8, 0.4, 0.4, 0.5, WALNUT),
        _box("wardrobe", 3.6, 7.7, 1.8, 0.6, 2.1, WALNUT),
        _painting(0.03, 6.8, "y"),
        _window(5.3, 7.97, "x"),
        # Dining.
        _box("table", 3.6, 4.6, 1.2, 0.8, 0.75, WOOD),
        _chair(3.3, 3.95),
        _chair(3.9, 3.95),
        _chair(3.3, 5.25),
        _chair(3.9, 5.25),
        _box("shelf", 0.2, 4.4, 0.4, 1.4, 1.9, OAK),
        # Living corner: the sofa faces the TV on the left wall.
        _box("sofa", 3.4, 1.5, 0.9, 2.0, 0.8, SAGE),
        Box("coffee table", center=(1.9, 1.5, 0.22), size=(0.5, 1.0, 0.45), color=LIGHT_WOOD, id="coffee_table"),
        _box("tv", 0.2, 1.5, 0.3, 1.3, 0.7, DARK),
        _rug(2.0, 1.5, 2.4, 2.2),
        _cyl("lamp", 3.4, 0.22, 0.18, 1.6, LINEN),
        _cyl("plant", 6.05, 0.4, 0.25, 1.1, PLANT),
        _window(1.8, 0.03, "x", 1.6),
        # Kitchen.
        _box("counter", 7.5, 7.7, 1.6, 0.6, 0.9, CHARCOAL),
        _box("oven", 8.7, 7.7, 0.6, 0.6, 0.9, STEEL),
        _box("fridge", 9.6, 7.6, 0.7, 0.7, 1.8, WHITE),
        _cyl("table", 8.3, 6.1, 0.4, 0.75, LIGHT_WOOD),
        _window(9.97, 6.2, "y", 1.2),
        # Bathroom.
        _box("bathtub", 9.6, 0.9, 0.75, 1.7, 0.55, CERAMIC),
        _box("toilet", 6.85, 0.4, 0.4, 0.65, 0.75, CERAMIC),
        _box("sink", 7.9, 0.3, 0.6, 0.45, 0.85, CERAMIC),
        # Hall.
        _box("shelf", 7.6, 4.35, 1.0, 0.3, 1.8, OAK),
    ]
    return Scene("studio_apartment", bounds=((0.0, 0.0), (10.0, 8.0)), objects=objects)


def family_house_ground_floor() -> Scene:
    """The 14 m × 10 m ground floor of a family house, loosely modelled on iGibson's
    Beechwood_0_int (the layout is our own): a living room (sofa, armchairs, coffee table, TV)
    and, behind it, an open kitchen with an island and a dining room with a six-seat table,
    joined to the living room by a door and a wide opening; on the right an entrance hall that
    leads to a study, a bathroom and a guest bedroom, and opens onto both the living and the
    dining room."""
    objects = [
        # Living | kitchen-dining: a door (x 1.6–2.6) and a wide opening (x 5.0–6.4).
        *_walls(0.0, 5.0, 8.0, 5.0, doors=((1.6, 2.6), (5.0, 6.4))),
        # Left half | hall: doors from the living room (y 3.8–4.8) and the dining room (y 5.4–6.4).
        *_walls(8.0, 0.0, 8.0, 10.0, doors=((3.8, 4.8), (5.4, 6.4))),
        # Hall | bathroom (x 9–10), hall | guest room (x 12.2–13.2), hall | study (x 9–10).
        *_walls(8.0, 3.5, 14.0, 3.5, doors=((9.0, 10.0), (12.2, 13.2))),
        *_walls(11.0, 0.0, 11.0, 3.5),
        *_walls(8.0, 6.5, 14.0, 6.5, doors=((9.0, 10.0),)),
        _door_leaf((8.0, 4.8), "y", swing=+1, toward=+1),
        _door_leaf((8.0, 6.4), "y", swing=+1, toward=+1),
        _door_leaf((10.0, 3.5), "x", swing=-1, toward=+1),
        _door_leaf((13.2, 3.5), "x", swing=-1, toward=+1),
        _door_leaf((10.0, 6.5), "x", swing=+1, toward=+1),
        _door_leaf((1.6, 5.0), "x", swing=-1, toward=-1),
        _front_door(13.97, 5.0, "y"),
        # Living room: sofa against the front wall facing the TV on the back wall.
        _box("sofa", 3.4, 0.55, 2.4, 0.9, 0.8, GREY_FABRIC),
        Box("coffee table", center=(3.4, 2.2, 0.22), size=(1.1, 0.6, 0.45), color=WALNUT, id="coffee_table"),
        _box("tv", 3.6, 4.72, 1.6, 0.45, 0.6, DARK),
        _box("armchair", 1.1, 2.1, 0.85, 0.85, 0.8, SAGE),
        _box("armchair", 5.7, 2.1, 0.85, 0.85, 0.8, SAGE),
        _rug(3.4, 2.2, 3.2, 2.2),
        _cyl("lamp", 5.9, 0.45, 0.18, 1.6, LINEN),
        _cyl("plant", 0.4, 4.5, 0.25, 1.1, PLANT),
        _cyl("plant", 7.55, 0.4, 0.25, 1.1, PLANT),
        _box("shelf", 7.74, 2.0, 0.38, 1.6, 2.0, OAK),
        _window(3.4, 0.03, "x", 2.0),
        _painting(0.03, 2.2, "y"),
        # Kitchen: counters along the left and back walls, an island in the middle.
        _box("fridge", 0.4, 5.85, 0.7, 0.7, 1.8, WHITE),
        _box("counter", 0.35, 7.3, 0.6, 1.8, 0.9, CHARCOAL),
        _box("oven", 0.35, 8.6, 0.6, 0.6, 0.9, STEEL),
        _box("counter", 1.95, 9.65, 2.5, 0.6, 0.9, CHARCOAL),
        _box("island", 2.6, 7.4, 0.9, 1.8, 0.9, LIGHT_WOOD),
        _window(2.0, 9.97, "x"),
        # Dining room.
        _box("table", 5.8, 7.6, 1.8, 0.95, 0.75, WOOD),
        *[_chair(x, y) for y in (6.85, 8.35) for x in (5.2, 5.8, 6.4)],
        _box("shelf", 7.7, 8.6, 0.4, 1.4, 1.6, WALNUT),
        _cyl("plant", 7.6, 9.6, 0.25, 1.1, PLANT),
        _painting(5.8, 9.97, "x", 1.2),
        # Study.
        _box("desk", 12.0, 9.6, 1.4, 0.7, 0.75, WALNUT),
        _chair(12.0, 8.95),
        _box("shelf", 8.3, 8.5, 0.4, 1.8, 2.0, OAK),
        _box("armchair", 13.4, 7.2, 0.85, 0.85, 0.8, TAUPE),
        _cyl("lamp", 13.6, 9.6, 0.18, 1.6, LINEN),
        _window(12.0, 9.97, "x", 1.4),
        # Hall.
        _cyl("plant", 13.7, 6.15, 0.22, 1.0, PLANT),
        _box("shelf", 11.5, 3.75, 1.2, 0.35, 1.0, OAK),
        # Bathroom.
        _box("bathtub", 9.5, 0.45, 1.7, 0.75, 0.55, CERAMIC),
        _box("toilet", 10.6, 2.0, 0.65, 0.4, 0.75, CERAMIC),
        _box("sink", 8.35, 2.4, 0.45, 0.6, 0.85, CERAMIC),
        # Guest bedroom.
        _box("bed", 13.3, 1.05, 1.0, 2.0, 0.5, LINEN),
        _box("nightstand", 12.5, 0.25, 0.4, 0.4, 0.5, WALNUT),
        _box("wardrobe", 11.4, 1.2, 0.6, 1.6, 2.0, WALNUT),
        _window(13.97, 1.5, "y", 1.2),
    ]
    return Scene("family_house_ground_floor", bounds=((0.0, 0.0), (14.0, 10.0)), objects=objects)


def l_shaped_flat() -> Scene:
    """An L-shaped 12 m × 10 m flat, loosely modelled on iGibson's Ihlen_1_int (the layout is our
    own): along the bottom a living room with a dining table and, through two doorways, a kitchen
    with a table for four; up the left leg a bedroom and a bathroom off the living room. The
    top-right corner is outside the flat (the grey block)."""
    objects = [
        Box("wall", center=(9.5, 8.0, WALL_HEIGHT / 2), size=(5.0, 4.0, WALL_HEIGHT), color=OUTSIDE),
        # Living | kitchen: two doorways (y 1.0–2.0 and 3.9–4.9).
        *_walls(7.0, 0.0, 7.0, 6.0, doors=((1.0, 2.0), (3.9, 4.9))),
        # Living | bedroom (x 2.8–3.8) and bathroom (x 5.3–6.3); bedroom | bathroom.
        *_walls(0.0, 6.0, 7.0, 6.0, doors=((2.8, 3.8), (5.3, 6.3))),
        *_walls(4.4, 6.0, 4.4, 10.0),
        _door_leaf((7.0, 4.9), "y", swing=+1, toward=+1),
        _door_leaf((3.8, 6.0), "x", swing=+1, toward=+1),
        _door_leaf((6.3, 6.0), "x", swing=+1, toward=+1),
        _front_door(6.05, 0.03, "x"),
        # Living room: sofa facing the TV on the front wall, dining table by the kitchen.
        _box("tv", 2.0, 0.2, 1.6, 0.4, 0.6, DARK),
        _box("sofa", 2.0, 2.6, 2.2, 0.9, 0.8, FABRIC),
        Box("coffee table", center=(2.0, 1.3, 0.22), size=(1.0, 0.5, 0.45), color=LIGHT_WOOD, id="coffee_table"),
        _box("armchair", 0.55, 1.3, 0.8, 0.8, 0.8, TAUPE),
        _rug(2.0, 1.5, 3.0, 2.0),
        _cyl("lamp", 3.4, 2.6, 0.18, 1.6, LINEN),
        _box("shelf", 0.2, 4.5, 0.4, 1.6, 2.0, WALNUT),
        _box("table", 4.9, 4.0, 1.4, 0.9, 0.75, WOOD),
        _chair(4.6, 3.1),
        _chair(5.2, 3.1),
        _chair(4.6, 4.9),
        _chair(5.2, 4.9),
        _cyl("plant", 6.6, 0.4, 0.25, 1.1, PLANT),
        _window(4.2, 0.03, "x", 1.6),
        _painting(0.03, 2.6, "y"),
        # Kitchen: counters along the right wall, a table for four in the middle.
        _box("fridge", 11.6, 5.5, 0.7, 0.7, 1.8, WHITE),
        _box("counter", 11.65, 3.8, 0.6, 2.2, 0.9, CHARCOAL),
        _box("oven", 11.65, 2.2, 0.6, 0.6, 0.9, STEEL),
        _box("counter", 10.0, 0.35, 2.6, 0.6, 0.9, CHARCOAL),
        _box("table", 9.3, 3.2, 1.2, 0.8, 0.75, LIGHT_WOOD),
        _chair(9.0, 2.35),
        _chair(9.6, 2.35),
        _chair(9.0, 4.05),
        _chair(9.6, 4.05),
        _window(11.97, 1.0, "y", 1.0),
        # Bedroom.
        _box("bed", 2.2, 8.9, 1.6, 2.0, 0.55, LINEN),
        _box("nightstand", 0.9, 9.7, 0.4, 0.4, 0.5, WALNUT),
        _box("nightstand", 3.5, 9.7, 0.4, 0.4, 0.5, WALNUT),
        _box("wardrobe", 0.35, 7.0, 0.6, 1.6, 2.1, WALNUT),
        _cyl("lamp", 4.0, 9.6, 0.18, 1.5, LINEN),
        _window(0.03, 8.9, "y", 1.2),
        _painting(2.2, 9.97, "x", 1.2),
        # Bathroom.
        _box("bathtub", 6.57, 9.1, 0.75, 1.7, 0.55, CERAMIC),
        _box("toilet", 4.75, 9.6, 0.4, 0.65, 0.75, CERAMIC),
        _box("sink", 4.75, 8.3, 0.45, 0.6, 0.85, CERAMIC),
    ]
    return Scene("l_shaped_flat", bounds=((0.0, 0.0), (12.0, 10.0)), objects=objects)


def loft_with_columns() -> Scene:
    """A 13 m × 9 m loft, loosely modelled on iGibson's Merom_0_int (the layout is our own): one
    open hall carried by a row of three columns, with a living area (sofa facing the TV, coffee
    table, armchair) in front of the columns and a dining table and kitchen (island, counter,
    oven, fridge) behind them; on the left a bedroom and a bathroom, the bathroom reachable both
    from the hall and from the bedroom."""
    objects = [
        # Bedroom and bathroom | hall: doors to the bathroom (y 1.2–2.2) and the bedroom (y 5.6–6.6).
        *_walls(4.5, 0.0, 4.5, 9.0, doors=((1.2, 2.2), (5.6, 6.6))),
        # Bathroom | bedroom: en-suite door (x 1.4–2.4).
        *_walls(0.0, 3.5, 4.5, 3.5, doors=((1.4, 2.4),)),
        _door_leaf((4.5, 2.2), "y", swing=-1, toward=+1),
        _door_leaf((4.5, 6.6), "y", swing=-1, toward=+1),
        _door_leaf((2.4, 3.5), "x", swing=-1, toward=+1),
        _front_door(5.65, 8.97, "x"),
        # The columns.
        _cyl("column", 6.8, 4.5, 0.25, WALL_HEIGHT, CONCRETE),
        _cyl("column", 9.2, 4.5, 0.25, WALL_HEIGHT, CONCRETE),
        _cyl("column", 11.6, 4.5, 0.25, WALL_HEIGHT, CONCRETE),
        # Living area.
        _box("tv", 8.0, 0.2, 1.8, 0.4, 0.6, DARK),
        _box("sofa", 8.0, 2.6, 2.4, 0.9, 0.8, TAUPE),
        Box("coffee table", center=(8.0, 1.3, 0.22), size=(1.1, 0.55, 0.45), color=WALNUT, id="coffee_table"),
        _box("armchair", 10.2, 1.3, 0.85, 0.85, 0.8, GREY_FABRIC),
        _rug(8.4, 1.5, 3.6, 2.2),
        _cyl("lamp", 6.4, 2.6, 0.18, 1.6, LINEN),
        _box("shelf", 12.78, 2.5, 0.4, 1.6, 2.0, OAK),
        _cyl("plant", 12.6, 0.4, 0.25, 1.1, PLANT),
        _window(5.8, 0.03, "x"),
        _window(11.0, 0.03, "x"),
        # Dining.
        _box("table", 7.6, 7.0, 1.6, 0.9, 0.75, WOOD),
        _chair(7.2, 6.1),
        _chair(8.0, 6.1),
        _chair(7.2, 7.9),
        _chair(8.0, 7.9),
        _painting(7.6, 8.97, "x", 1.2),
        _cyl("plant", 4.85, 8.6, 0.22, 1.0, PLANT),
        # Kitchen.
        _box("island", 11.2, 6.6, 1.8, 0.9, 0.9, LIGHT_WOOD),
        _box("counter", 10.6, 8.65, 2.0, 0.6, 0.9, CHARCOAL),
        _box("oven", 11.9, 8.65, 0.6, 0.6, 0.9, STEEL),
        _box("fridge", 12.6, 8.6, 0.7, 0.7, 1.8, WHITE),
        _window(12.97, 6.6, "y", 1.2),
        # Bedroom.
        _box("bed", 1.05, 6.8, 2.0, 1.6, 0.55, LINEN),
        _box("nightstand", 0.25, 8.0, 0.4, 0.4, 0.5, WALNUT),
        _box("wardrobe", 2.6, 8.65, 1.6, 0.6, 2.1, WALNUT),
        _box("desk", 3.9, 3.9, 1.0, 0.55, 0.75, OAK),
        _chair(3.9, 4.5),
        _cyl("lamp", 0.3, 5.6, 0.18, 1.5, LINEN),
        _window(0.03, 6.8, "y", 1.2),
        _painting(2.6, 8.97, "x", 0.8),
        # Bathroom.
        _box("bathtub", 0.45, 1.7, 0.75, 1.7, 0.55, CERAMIC),
        _box("toilet", 2.5, 0.35, 0.4, 0.65, 0.75, CERAMIC),
        _box("sink", 3.5, 0.3, 0.6, 0.45, 0.85, CERAMIC),
    ]
    return Scene("loft_with_columns", bounds=((0.0, 0.0), (13.0, 9.0)), objects=objects)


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


def _bowl_vertices(
    bottom: float = 0.045, top: float = 0.085, height: float = 0.07, sides: int = 10
) -> list[tuple[float, float, float]]:
    """A bowl's convex hull: a cone frustum widening upwards, centred on its mid-height."""
    verts = []
    for z, r in ((-height / 2, bottom), (height / 2, top)):
        for k in range(sides):
            a = 2 * math.pi * k / sides
            verts.append((r * math.cos(a), r * math.sin(a), z))
    return verts


def _lamp_vertices() -> list[tuple[float, float, float]]:
    """A desk lamp's convex hull: a round foot, a shade 0.42 m up (hull of foot and shade)."""
    verts = []
    for z, r in ((-0.21, 0.08), (0.13, 0.05), (0.21, 0.10)):
        for k in range(8):
            a = 2 * math.pi * k / 8
            verts.append((r * math.cos(a), r * math.sin(a), z))
    return verts


#: The Panda stands on the kitchen table top, at the middle of its back edge.
KITCHEN_BASE = (0.0, 0.0, 0.75)
#: The Panda stands on the desk top, near its back left corner.
DESK_BASE = (0.0, 0.0, 0.74)


def panda_kitchen_table() -> Scene:
    """The Franka Panda standing at the back of a 1.4 m × 0.9 m kitchen table laid with a cereal
    box, a mug, a bowl, a bottle, a can and a potted herb; the tall cereal box stands in the
    middle, between the things on the left and those on the right."""
    top = KITCHEN_BASE[2]
    objects = [
        Box("table", center=(0.5, 0.0, top / 2), size=(1.4, 0.9, top), color=OAK),
        Box("box", center=(0.50, 0.02, top + 0.15), size=(0.08, 0.20, 0.30), color=(0.80, 0.68, 0.46, 1.0)),
        Cylinder("mug", center=(0.40, 0.30, top + 0.05), radius=0.045, height=0.10, color=(0.66, 0.42, 0.33, 1.0)),
        Mesh("bowl", vertices=_bowl_vertices(), center=(0.62, 0.30, top + 0.035), color=(0.90, 0.87, 0.80, 1.0)),
        Cylinder("bottle", center=(0.58, -0.30, top + 0.14), radius=0.035, height=0.28, color=(0.42, 0.55, 0.45, 1.0)),
        Cylinder("can", center=(0.38, -0.26, top + 0.06), radius=0.033, height=0.12, color=(0.70, 0.71, 0.73, 1.0)),
        Cylinder("plant", center=(0.80, -0.08, top + 0.11), radius=0.07, height=0.22, color=PLANT),
    ]
    return Scene("panda_kitchen_table", bounds=((-0.3, -0.55), (1.3, 0.55)), objects=objects)


def panda_desk() -> Scene:
    """The Franka Panda standing at the back of a 1.4 m × 0.8 m desk with a desk lamp, a stack
    of books, a laptop, a mug, a pen holder and a small plant; the lamp and the books stand
    between the left and the right of the desk."""
    top = DESK_BASE[2]
    objects = [
        Box("table", center=(0.45, 0.1, top / 2), size=(1.4, 0.8, top), color=WALNUT),
        Mesh("lamp", vertices=_lamp_vertices(), center=(0.55, 0.05, top + 0.21), color=LINEN),
        Box("book", center=(0.40, -0.14, top + 0.09), size=(0.24, 0.17, 0.18), yaw=0.3, color=(0.55, 0.35, 0.30, 1.0)),
        Box("laptop", center=(0.42, 0.34, top + 0.01), size=(0.33, 0.23, 0.02), yaw=-0.2, color=CHARCOAL),
        Cylinder("mug", center=(0.22, 0.30, top + 0.05), radius=0.045, height=0.10, color=(0.46, 0.52, 0.58, 1.0)),
        Cylinder(
            "pen holder", center=(0.76, -0.20, top + 0.06), radius=0.04, height=0.12, color=STEEL, id="pen_holder"
        ),
        Cylinder("plant", center=(0.72, 0.32, top + 0.09), radius=0.06, height=0.18, color=PLANT),
    ]
    return Scene("panda_desk", bounds=((-0.3, -0.35), (1.2, 0.55)), objects=objects)


_SCENES: dict[str, Callable[[], Scene]] = {
    "two_room_flat": two_room_flat,
    "studio_apartment": studio_apartment,
    "family_house_ground_floor": family_house_ground_floor,
    "l_shaped_flat": l_shaped_flat,
    "loft_with_columns": loft_with_columns,
    "panda_tabletop": panda_tabletop,
    "panda_kitchen_table": panda_kitchen_table,
    "panda_desk": panda_desk,
}

#: The arm's start and goal of the tabletop problems: reaching over the table from the left of
#: the box to its right, where the straight joint-space line sweeps through the box.
PANDA_LEFT = (0.9, 0.3, 0.0, -2.0, 0.0, 2.3, 0.785)
PANDA_RIGHT = (-0.9, 0.3, 0.0, -2.0, 0.0, 2.3, 0.785)
#: Above the ball (front right) and above the book (back left): the vase stands on the straight line.
PANDA_ABOVE_BALL = (-0.793, -0.005, 0.007, -2.374, 0.0, 2.367, 0.785)
PANDA_ABOVE_BOOK = (0.319, 0.981, 0.005, -0.926, -0.004, 1.914, 0.785)
#: The gripper pointing down 0.12 m above more of the tabletop's objects (inverse kinematics).
TABLETOP_ABOVE = {
    "ball": PANDA_ABOVE_BALL,
    "book": PANDA_ABOVE_BOOK,
    "mug": (0.271, 0.154, 0.352, -2.177, -0.072, 2.320, 1.455),
}

#: Arm configurations of the kitchen-table and desk problems: the gripper points down 0.1–0.2 m
#: above the named object (found by inverse kinematics, rounded to 1 mrad).
KITCHEN_ABOVE = {
    "mug": (0.622, 0.046, 0.022, -2.371, -0.001, 2.414, 0.785),
    "can": (-0.600, -0.058, 0.0, -2.501, 0.0, 2.440, 0.785),
    "bowl": (0.450, 0.591, 0.0, -1.632, 0.0, 2.225, 0.785),
}
DESK_ABOVE = {
    "mug": (0.923, -0.314, 0.016, -2.777, 0.008, 2.459, 0.785),
    "book": (-0.365, -0.350, 0.027, -2.486, 0.011, 2.134, 0.785),
    "laptop": (0.690, 0.224, -0.009, -2.249, 0.003, 2.472, 0.785),
    "pen_holder": (-0.255, 0.917, -0.005, -0.837, 0.004, 1.761, 0.785),
    "plant": (0.360, 1.011, 0.169, -0.574, -0.143, 1.579, 1.237),
}

#: Navigation problems of the home scenes: (scene, name, start, goal). Each has more than one way
#: round: two doorways between the rooms, or a table, island or column row to pass either side of.
_NAV_PROBLEMS: list[tuple[str, str, tuple[float, float], tuple[float, float]]] = [
    ("two_room_flat", "oven_to_shelf", (1.4, 6.8), (9.1, 2.5)),
    ("studio_apartment", "sofa_to_fridge", (2.5, 3.0), (9.3, 6.6)),
    ("studio_apartment", "bed_to_bathroom", (1.0, 5.55), (7.7, 1.5)),
    ("studio_apartment", "front_door_to_shelf", (9.3, 3.6), (0.9, 4.4)),
    ("family_house_ground_floor", "sofa_to_oven", (3.4, 1.42), (1.2, 8.6)),
    ("family_house_ground_floor", "desk_to_dining_table", (12.0, 8.3), (5.8, 9.2)),
    ("family_house_ground_floor", "front_door_to_fridge", (13.4, 5.0), (1.25, 5.85)),
    ("l_shaped_flat", "bed_to_fridge", (2.2, 7.4), (10.8, 4.8)),
    ("l_shaped_flat", "sofa_to_bathroom", (2.0, 3.45), (5.5, 7.5)),
    ("l_shaped_flat", "front_door_to_oven", (5.9, 0.75), (10.9, 2.2)),
    ("loft_with_columns", "sofa_to_fridge", (8.0, 3.45), (12.5, 7.8)),
    ("loft_with_columns", "bed_to_armchair", (2.5, 5.4), (10.2, 2.2)),
    ("loft_with_columns", "front_door_to_bathroom", (5.65, 8.3), (2.0, 2.3)),
]


def _nav_problem(scene: str, start: tuple[float, float], goal: tuple[float, float]) -> Problem:
    return NavigationProblem(load(scene), start=start, goal=goal, robot_radius=0.3)


#: More arm problems: (scene, from, to), the gripper above one object to above another, across
#: the tall thing in the middle of the table (the box, the lamp) or past it. Kept are the pairs
#: whose candidates let the preference rules decide often (tabletop mug -> bottle, book ->
#: bottle, kitchen mug -> bottle and bottle -> bowl gave 0-4 items in 15 jittered problems).
_ARM_PROBLEMS: list[tuple[str, str, str]] = [
    ("panda_tabletop", "ball", "mug"),
    ("panda_desk", "laptop", "book"),
    ("panda_desk", "plant", "book"),
    ("panda_desk", "mug", "pen_holder"),
]
_ARM_SETUPS = {
    "panda_tabletop": (TABLETOP_BASE, TABLETOP_ABOVE),
    "panda_kitchen_table": (KITCHEN_BASE, KITCHEN_ABOVE),
    "panda_desk": (DESK_BASE, DESK_ABOVE),
}


def _arm_problem(scene: str, a: str, b: str) -> Problem:
    base, above = _ARM_SETUPS[scene]
    return ArmProblem(load(scene), base=base, start=above[a], goal=above[b])


_PROBLEMS: dict[str, Callable[[], Problem]] = {
    "two_room_flat/sofa_to_bed": lambda: NavigationProblem(
        load("two_room_flat"), start=(1.0, 3.6), goal=(8.5, 5.0), robot_radius=0.3
    ),
    "two_room_flat/fridge_to_tv": lambda: NavigationProblem(
        load("two_room_flat"), start=(0.8, 6.4), goal=(7.5, 1.0), robot_radius=0.3
    ),
    **{
        f"{scene}/{what}": functools.partial(_nav_problem, scene, start, goal)
        for scene, what, start, goal in _NAV_PROBLEMS
    },
    "panda_tabletop/left_to_right": lambda: ArmProblem(
        load("panda_tabletop"), base=TABLETOP_BASE, start=PANDA_LEFT, goal=PANDA_RIGHT
    ),
    "panda_tabletop/ball_to_book": lambda: ArmProblem(
        load("panda_tabletop"), base=TABLETOP_BASE, start=PANDA_ABOVE_BALL, goal=PANDA_ABOVE_BOOK
    ),
    # The cereal box stands between the mug and the can, and between the can and the bowl.
    "panda_kitchen_table/mug_to_can": lambda: ArmProblem(
        load("panda_kitchen_table"), base=KITCHEN_BASE, start=KITCHEN_ABOVE["mug"], goal=KITCHEN_ABOVE["can"]
    ),
    "panda_kitchen_table/can_to_bowl": lambda: ArmProblem(
        load("panda_kitchen_table"), base=KITCHEN_BASE, start=KITCHEN_ABOVE["can"], goal=KITCHEN_ABOVE["bowl"]
    ),
    # The desk lamp stands between the mug and the books, and between the laptop and the pen holder.
    "panda_desk/mug_to_book": lambda: ArmProblem(
        load("panda_desk"), base=DESK_BASE, start=DESK_ABOVE["mug"], goal=DESK_ABOVE["book"]
    ),
    "panda_desk/laptop_to_pen_holder": lambda: ArmProblem(
        load("panda_desk"), base=DESK_BASE, start=DESK_ABOVE["laptop"], goal=DESK_ABOVE["pen_holder"]
    ),
    **{f"{scene}/{a}_to_{b}": functools.partial(_arm_problem, scene, a, b) for scene, a, b in _ARM_PROBLEMS},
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
    data = read_json_file(p, "scene file", SceneError)
    try:
        return Scene.from_dict(data)
    except SceneError as e:
        raise SceneError(f"scene file {p}: {e}") from None
