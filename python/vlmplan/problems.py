"""Planning problems: what a task is, declared once — the robot, its configuration space, the
Rust collision world, and the **workspace trail** of a path.

Two task types:

- :class:`NavigationProblem` — a disc robot moving its base in the floor plane; a configuration is
  ``(x, y)``; its trail is the base path itself (metres, ``(m, 2)``).
- :class:`ArmProblem` — the 7-DoF Franka Panda on a table; a configuration is 7 joint angles; its
  trail is the tool point (``panda_grasptarget``) along the joint path densified to
  :data:`ARM_TRAIL_STEP` radians, through the Rust core's forward kinematics (``(m, 3)``).

The trail is the one geometric fact the rest of the pipeline shares: it is what clustering groups,
what the preferences score, what the images draw and what datasets store (:meth:`trail`).
Everything that differs between the tasks lives on these classes (``dof``, ``trail``, the
workspace points of the start and goal, distances to the objects there, the unit of a path's
length, the jitter that makes variants), so the stages above never branch on the task.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from ._core import ArmWorld, NavWorld
from ._core import densify as _densify
from .errors import InvalidProblemError, RobotModelError, SettingsError
from .scene import Scene

#: Joint-space step (radians) to which arm paths are densified before forward kinematics, so an
#: arm trail follows the real curve of the tool between waypoints.
ARM_TRAIL_STEP = 0.03


def _finite_vector(value: Any, n: int | None, what: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in np.asarray(value, dtype=float).ravel())
    except (TypeError, ValueError):
        raise InvalidProblemError(f"{what} must be a sequence of numbers, got {value!r}") from None
    if n is not None and len(out) != n:
        raise InvalidProblemError(f"{what} must have {n} coordinates, got {len(out)}")
    for i, v in enumerate(out):
        if not math.isfinite(v):
            raise InvalidProblemError(f"{what} contains a non-finite value (NaN or infinity) at index {i}")
    return out


def densify(path: np.ndarray, step: float) -> np.ndarray:
    """``path`` with points inserted so consecutive points are at most ``step`` apart (Euclidean,
    in the path's own space); the original points are kept. Segment a→b becomes the ``n = max(1,
    ceil(|b - a| / step))`` points ``a + (k / n)(b - a)``, ``k = 1..n`` — the Rust core's rule
    (``vlmplan._core.densify``), the one the planning threads use for the arm's trails."""
    path = np.asarray(path, dtype=float)
    if path.ndim == 1:  # points on a line
        path = path[:, None]
    if path.size == 0:  # no points, or points of no coordinates
        if not (math.isfinite(step) and step > 0):
            raise SettingsError(f"densify step must be a positive finite number, got {step}")
        return path.copy()
    return np.asarray(_densify(np.ascontiguousarray(path), float(step)))


class _Problem:
    """What both task types share; the concrete classes fill in the class attributes."""

    scene: Scene
    start: tuple[float, ...]
    goal: tuple[float, ...]

    #: ``"navigation"`` or ``"manipulation"``.
    task: ClassVar[str]
    #: Short name used in dataset keys (``nav_0007``).
    key_prefix: ClassVar[str]
    #: Unit of a configuration-space path length.
    length_unit: ClassVar[str]
    #: Which dataset ``jitter`` setting perturbs this task's start and goal.
    jitter_key: ClassVar[str]
    #: Configuration-space dimension.
    dof: ClassVar[int]

    @property
    def world(self) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError

    def path_array(self, path: Any, what: str = "path") -> np.ndarray:
        """``path`` as a finite float64 ``(m >= 2, dof)`` array, or :class:`InvalidProblemError`."""
        arr = np.ascontiguousarray(path, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != self.dof or len(arr) < 2:
            raise InvalidProblemError(f"{what} must be an array of shape (m >= 2, {self.dof}), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise InvalidProblemError(f"{what} contains NaN or infinity")
        return arr

    def trail(self, path: np.ndarray) -> np.ndarray:  # pragma: no cover - overridden
        """The workspace trail of a configuration-space path (see the module docs)."""
        raise NotImplementedError

    def workspace_point(self, q: Sequence[float]) -> np.ndarray:  # pragma: no cover - overridden
        """Where configuration ``q`` puts the trail's point (base xy, or the tool point xyz)."""
        raise NotImplementedError

    @property
    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """The workspace points of the start and the goal."""
        return self.workspace_point(self.start), self.workspace_point(self.goal)

    def goal_distances(self) -> list[tuple[str, float]]:  # pragma: no cover - overridden
        """``(object id, distance)`` from the robot at its goal (the disc, or the tool point)."""
        raise NotImplementedError

    def with_endpoints(self, start: Sequence[float] | np.ndarray, goal: Sequence[float] | np.ndarray) -> Problem:
        """The same problem with another start and goal (the collision world is rebuilt lazily)."""
        return dataclasses.replace(
            self,
            start=tuple(float(v) for v in start),  # type: ignore[type-var, return-value]
            goal=tuple(float(v) for v in goal),
        )

    def is_free(self, q: Sequence[float] | np.ndarray) -> bool:
        return bool(self.world.is_free([float(v) for v in q]))


@dataclass(frozen=True)
class NavigationProblem(_Problem):
    """A disc robot of ``robot_radius`` metres moving its base from ``start`` to ``goal`` (x, y)."""

    scene: Scene
    start: tuple[float, float]
    goal: tuple[float, float]
    robot_radius: float = 0.3

    task: ClassVar[str] = "navigation"
    key_prefix: ClassVar[str] = "nav"
    length_unit: ClassVar[str] = "m"
    jitter_key: ClassVar[str] = "position"
    dof: ClassVar[int] = 2
    #: The step a path is densified to for its trail (None: a base path is its own trail).
    trail_step: ClassVar[float | None] = None
    #: Exact swept-disc motion checks; paths are re-checked at this resolution (metres).
    check_resolution: ClassVar[float] = 0.001

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _finite_vector(self.start, 2, "start"))
        object.__setattr__(self, "goal", _finite_vector(self.goal, 2, "goal"))

    @cached_property
    def world(self) -> NavWorld:
        """The Rust collision world (built once per problem)."""
        return NavWorld(self.scene.core_objects(), self.scene.bounds, float(self.robot_radius))

    def trail(self, path: np.ndarray) -> np.ndarray:
        """The base path itself, ``(m, 2)``."""
        return np.ascontiguousarray(np.asarray(path, dtype=float)[:, :2])

    def workspace_point(self, q: Sequence[float]) -> np.ndarray:
        return np.array([float(q[0]), float(q[1])])

    def goal_distances(self) -> list[tuple[str, float]]:
        return list(self.world.distances(list(self.goal)))


def panda_urdf_path() -> str:
    """pybullet_data's ``franka_panda/panda.urdf`` (the pybullet package ships it)."""
    try:
        import pybullet_data
    except ImportError:  # pragma: no cover - pybullet is a dependency
        raise RobotModelError("the Panda model comes with pybullet: pip install pybullet") from None
    path = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
    if not os.path.exists(path):
        raise RobotModelError(f"pybullet_data has no Panda model at {path}; reinstall pybullet")
    return path


@dataclass(frozen=True)
class ArmProblem(_Problem):
    """A 7-DoF Franka Panda whose base stands at ``base`` (x, y, z; ``base_yaw`` about z) moving
    its joints from ``start`` to ``goal``.

    Every motion the planners use is *certified* collision-free along its whole length (adaptive
    clearance bisection, see the README), so no margin is needed and start or goal configurations
    any distance from an obstacle can be planned. ``margin`` (metres, default 0) is an optional
    clearance every motion then keeps from obstacles (twice that between links); a start or goal
    closer than it is a :class:`~vlmplan.errors.CollisionError` naming the object. ``resolution``
    (radians) sets the step at which paths are re-checked (:attr:`check_resolution`); it does not
    affect planning."""

    scene: Scene
    robot: str = "panda"
    base: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start: tuple[float, ...] = ()
    goal: tuple[float, ...] = ()
    base_yaw: float = 0.0
    finger_opening: float = 0.0
    resolution: float = 0.02
    margin: float = 0.0

    task: ClassVar[str] = "manipulation"
    key_prefix: ClassVar[str] = "arm"
    length_unit: ClassVar[str] = "rad"
    jitter_key: ClassVar[str] = "angle"
    dof: ClassVar[int] = 7
    trail_step: ClassVar[float] = ARM_TRAIL_STEP

    def __post_init__(self) -> None:
        if self.robot != "panda":
            raise RobotModelError(f"unknown robot '{self.robot}'; the built-in arm is 'panda'")
        object.__setattr__(self, "base", _finite_vector(self.base, 3, "base"))
        object.__setattr__(self, "start", _finite_vector(self.start, 7, "start"))
        object.__setattr__(self, "goal", _finite_vector(self.goal, 7, "goal"))
        if not (0.0 <= float(self.finger_opening) <= 0.04):
            raise InvalidProblemError(f"finger_opening must be in [0, 0.04] m, got {self.finger_opening}")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise SettingsError(f"resolution must be positive, got {self.resolution}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise SettingsError(f"margin must be >= 0 metres, got {self.margin}")

    @cached_property
    def world(self) -> ArmWorld:
        """The Rust collision world (the robot's URDF and hulls are read once per process; a world
        adds the scene's obstacles)."""
        return ArmWorld(
            self.scene.core_objects(),
            panda_urdf_path(),
            list(self.base),
            float(self.base_yaw),
            float(self.finger_opening),
            float(self.resolution),
            float(self.margin),
        )

    @property
    def check_resolution(self) -> float:
        return self.resolution / 10.0

    def trail(self, path: np.ndarray) -> np.ndarray:
        """The tool point along the joint path densified to :data:`ARM_TRAIL_STEP`, ``(m, 3)``
        (the Rust core's ``ArmWorld.trail``: what ``sample`` computes on its planning threads)."""
        return np.asarray(self.world.trail(np.ascontiguousarray(path, dtype=float), self.trail_step), dtype=float)

    def workspace_point(self, q: Sequence[float]) -> np.ndarray:
        return np.asarray(self.world.end_effector([float(v) for v in q]), dtype=float)

    def goal_distances(self) -> list[tuple[str, float]]:
        return list(self.world.point_distances(list(map(float, self.workspace_point(self.goal)))))


Problem = NavigationProblem | ArmProblem
#: The problem class of each task type.
PROBLEM_CLASSES: dict[str, type[NavigationProblem] | type[ArmProblem]] = {
    NavigationProblem.task: NavigationProblem,
    ArmProblem.task: ArmProblem,
}
#: The task types, in the order datasets list them.
TASKS = tuple(PROBLEM_CLASSES)


def problem_to_dict(problem: Problem) -> dict[str, Any]:
    """A problem as plain JSON data: ``{"task", "scene": {...}, <its fields>}``
    (:func:`problem_from_dict` reads it back)."""
    d: dict[str, Any] = {"task": problem.task}
    for f in dataclasses.fields(problem):
        v = getattr(problem, f.name)
        d[f.name] = v.to_dict() if isinstance(v, Scene) else (list(v) if isinstance(v, tuple) else v)
    return d


def problem_from_dict(data: Any, where: str = "problem") -> Problem:
    """The problem :func:`problem_to_dict` wrote (or a user wrote: a scene object or a scene file
    path is not accepted here; see :func:`vlmplan.scenes.problem_from_spec`)."""
    if not isinstance(data, dict):
        raise InvalidProblemError(f"{where} must be an object, got {type(data).__name__}")
    cls = PROBLEM_CLASSES.get(data.get("task"))  # type: ignore[arg-type]
    if cls is None:
        raise InvalidProblemError(f"{where}.task must be one of {list(PROBLEM_CLASSES)}, got {data.get('task')!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names - {"task"})
    if unknown:
        raise InvalidProblemError(f"{where} ({data['task']}) has unknown fields {unknown}; known: {sorted(names)}")
    kwargs = {k: v for k, v in data.items() if k != "task"}
    if "scene" not in kwargs:
        raise InvalidProblemError(f"{where} needs a 'scene'")
    kwargs["scene"] = Scene.from_dict(kwargs["scene"])
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise InvalidProblemError(f"{where}: {e}") from None


__all__ = [
    "NavigationProblem",
    "ArmProblem",
    "Problem",
    "TASKS",
    "ARM_TRAIL_STEP",
    "densify",
    "panda_urdf_path",
    "problem_to_dict",
    "problem_from_dict",
    "PROBLEM_CLASSES",
]
