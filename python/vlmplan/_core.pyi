"""Type stubs for the Rust extension ``vlmplan._core`` (written by hand; checked by the tests)."""

from os import PathLike
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt

__version__: str

#: (id, label, kind, center, yaw, params, vertices, obstacle) as ``Scene.core_objects()`` gives.
ObjectTuple = tuple[str, str, str, Sequence[float], float, Sequence[float], Sequence[Sequence[float]] | None, bool]

class NavWorld:
    """Collision world of a disc robot among object footprints (exact swept-disc motions)."""

    def __init__(self, objects: Sequence[ObjectTuple], bounds: tuple[Sequence[float], Sequence[float]], robot_radius: float) -> None: ...
    @property
    def dof(self) -> int: ...
    @property
    def robot_radius(self) -> float: ...
    @property
    def limits(self) -> tuple[list[float], list[float]]: ...
    def is_free(self, q: Sequence[float]) -> bool: ...
    def is_free_motion(self, a: Sequence[float], b: Sequence[float]) -> bool: ...
    def collisions(self, q: Sequence[float]) -> list[str]: ...
    def distances(self, q: Sequence[float]) -> list[tuple[str, float]]: ...
    def clearance(self, q: Sequence[float]) -> float: ...
    def trail_clearances(self, trail: npt.ArrayLike, resolution: float = 0.05) -> dict[str, dict[str, float]]:
        """{object id: {"min", "mean", "over"}}: distance from the robot's disc to each footprint
        along the base trail (min and mean; negative when overlapping) and the share of the trail
        over the footprint."""
    def check_path(self, path: npt.NDArray[np.float64], resolution: float) -> tuple[int, list[int]]: ...

class ArmWorld:
    """Collision world of the Franka Panda on a support among objects."""

    def __init__(
        self,
        objects: Sequence[ObjectTuple],
        urdf_path: str | PathLike[str],
        base: Sequence[float],
        base_yaw: float = 0.0,
        finger_opening: float = 0.0,
        resolution: float = 0.02,
        margin: float = 0.005,
    ) -> None: ...
    @property
    def dof(self) -> int: ...
    @property
    def limits(self) -> tuple[list[float], list[float]]: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def resolution(self) -> float: ...
    @property
    def margin(self) -> float: ...
    @property
    def support_ids(self) -> list[str]: ...
    @property
    def self_collision_pairs(self) -> list[tuple[str, str]]: ...
    def is_free(self, q: Sequence[float]) -> bool: ...
    def is_free_motion(self, a: Sequence[float], b: Sequence[float]) -> bool: ...
    def collisions(self, q: Sequence[float]) -> list[str]: ...
    def distances(self, q: Sequence[float]) -> list[tuple[str, float]]: ...
    def point_distances(self, p: Sequence[float]) -> list[tuple[str, float]]: ...
    def trail_clearances(self, trail: npt.ArrayLike, resolution: float = 0.01) -> dict[str, dict[str, float]]:
        """{object id: {"min", "mean", "over"}}: distance from the tool point to each object along
        the end-effector trail and the share of the trail above the object."""
    def end_effector(self, q: Sequence[float]) -> tuple[float, float, float]: ...
    def end_effector_path(self, path: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
    def link_frames(self, q: Sequence[float]) -> dict[str, npt.NDArray[np.float64]]: ...
    def check_path(self, path: npt.NDArray[np.float64], resolution: float) -> tuple[int, list[int]]: ...

def plan(
    world: NavWorld | ArmWorld,
    start: Sequence[float],
    goal: Sequence[float],
    runs: Sequence[str],
    *,
    seed: int = 0,
    threads: int | None = None,
    time_limit: float | None = None,
    birrt: dict[str, Any] | None = None,
    prm: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """One dict per run, in run order: index, run, seed, status, iterations, cost, seconds,
    length, path (float64 (m, dof); empty unless status is "solved")."""

def trail_features(trail: npt.ArrayLike) -> dict[str, float]:
    """length, chord, total_turning, net_turning, max_turn (radians, in xy) and turn_sign_changes."""
def side_of(trail: npt.ArrayLike, point: Sequence[float]) -> float:
    """+1 if the point is on the left of the motion at the closest approach, -1 on the right."""
def segment_crossings(trail: npt.ArrayLike, a: Sequence[float], b: Sequence[float]) -> int:
    """How many times the trail (xy) crosses the segment a-b."""
