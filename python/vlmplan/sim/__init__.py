"""PyBullet worlds built from a :class:`vlmplan.scene.Scene`: :class:`PyBulletScene` (the scene
and the robot, for rendering; :mod:`.scene`) and :class:`PyBulletWorld` (the same, plus an
independent collision checker for tests and benchmarks; :mod:`.check`)."""

from __future__ import annotations

from .check import URDF_HULL_MARGIN, PyBulletWorld, path_collisions_arm, path_collisions_disc
from .scene import (
    PANDA_FINGER_JOINTS,
    PANDA_FINGER_MAX,
    PANDA_LIGHT_URDF,
    PANDA_NEUTRAL,
    PANDA_TOOL_LINK,
    PANDA_URDF,
    PyBulletScene,
)

__all__ = [
    "PyBulletScene",
    "PyBulletWorld",
    "path_collisions_arm",
    "path_collisions_disc",
    "URDF_HULL_MARGIN",
    "PANDA_NEUTRAL",
    "PANDA_LIGHT_URDF",
    "PANDA_URDF",
    "PANDA_TOOL_LINK",
    "PANDA_FINGER_JOINTS",
    "PANDA_FINGER_MAX",
]
