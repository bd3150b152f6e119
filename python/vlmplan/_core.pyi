"""Type stubs for the Rust extension ``vlmplan._core`` (written by hand; tests/test_stubs.py and
``python -m mypy.stubtest vlmplan._core`` check them against the built module)."""

from collections.abc import Sequence
from os import PathLike
from typing import Any, ClassVar, TypeAlias, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "PLANNERS",
    "PRM_COSTS",
    "ArmWorld",
    "BiRrtSettings",
    "NavWorld",
    "PlanStatus",
    "PrmSettings",
    "RunResult",
    "__version__",
    "densify",
    "plan",
    "png_encode",
    "segment_crossings",
    "side_of",
    "trail_features",
]

__version__: str
#: Run names ``plan`` accepts: "birrt", "prm" (= "prm:shortest") and "prm:<cost>".
PLANNERS: tuple[str, ...]
#: The PRM edge costs, in the order "prm" runs of ``vlmplan.sample`` cycle through them.
PRM_COSTS: tuple[str, ...]

#: (id, label, kind, center, yaw, params, vertices, obstacle) as ``Scene.core_objects()`` gives.
_ObjectTuple: TypeAlias = tuple[
    str, str, str, Sequence[float], float, Sequence[float], Sequence[Sequence[float]] | None, bool
]

@final
class NavWorld:
    """Collision world of a disc robot among object footprints (exact swept-disc motions)."""

    def __new__(
        cls, objects: Sequence[_ObjectTuple], bounds: tuple[Sequence[float], Sequence[float]], robot_radius: float
    ) -> NavWorld: ...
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

@final
class ArmWorld:
    """Collision world of the Franka Panda on a support among objects."""

    def __new__(
        cls,
        objects: Sequence[_ObjectTuple],
        urdf_path: str | PathLike[str],
        base: Sequence[float],
        base_yaw: float = 0.0,
        finger_opening: float = 0.0,
        resolution: float = 0.02,
        margin: float = 0.0,
    ) -> ArmWorld: ...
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
    def trail(self, path: npt.ArrayLike, step: float) -> npt.NDArray[np.float64]:
        """The tool point (m', 3) along the joint path densified to ``step`` rad."""
    def link_frames(self, q: Sequence[float]) -> dict[str, npt.NDArray[np.float64]]: ...
    def check_path(self, path: npt.NDArray[np.float64], resolution: float) -> tuple[int, list[int]]: ...

@final
class BiRrtSettings:
    """Settings of one BiRRT (RRT-Connect) run; frozen, validated on construction (a bad field is
    a ``SettingsError`` naming it)."""

    def __new__(
        cls,
        *,
        step_size: float = 0.3,
        goal_bias: float = 0.05,
        max_iterations: int = 20000,
        time_limit: float | None = 5.0,
        smooth: bool = True,
        shortcut_iterations: int = 60,
        reduce_vertices: bool = False,
    ) -> BiRrtSettings: ...
    def replace(
        self,
        *,
        step_size: float = ...,
        goal_bias: float = ...,
        max_iterations: int = ...,
        time_limit: float | None = ...,
        smooth: bool = ...,
        shortcut_iterations: int = ...,
        reduce_vertices: bool = ...,
    ) -> BiRrtSettings:
        """A copy with the given fields changed (validated like the constructor)."""
    def to_dict(self) -> dict[str, Any]: ...
    @property
    def step_size(self) -> float: ...
    @property
    def goal_bias(self) -> float: ...
    @property
    def max_iterations(self) -> int: ...
    @property
    def time_limit(self) -> float | None:
        """Seconds per run, or None for no limit."""
    @property
    def smooth(self) -> bool: ...
    @property
    def shortcut_iterations(self) -> int: ...
    @property
    def reduce_vertices(self) -> bool:
        """When smoothing, first join each waypoint to the farthest of the next 32 a free motion reaches."""
    def __eq__(self, other: object, /) -> bool: ...
    def __hash__(self) -> int: ...
    def __getnewargs_ex__(self) -> tuple[tuple[()], dict[str, Any]]: ...

@final
class PrmSettings:
    """Settings of one PRM run; frozen, validated on construction. A ``max_samples`` below
    ``samples`` is raised to ``samples``."""

    def __new__(
        cls,
        *,
        samples: int = 300,
        k_neighbors: int = 10,
        max_samples: int = 2400,
        time_limit: float | None = 5.0,
        shortcut_iterations: int = 60,
    ) -> PrmSettings: ...
    def replace(
        self,
        *,
        samples: int = ...,
        k_neighbors: int = ...,
        max_samples: int = ...,
        time_limit: float | None = ...,
        shortcut_iterations: int = ...,
    ) -> PrmSettings:
        """A copy with the given fields changed (validated like the constructor)."""
    def to_dict(self) -> dict[str, Any]: ...
    @property
    def samples(self) -> int: ...
    @property
    def k_neighbors(self) -> int: ...
    @property
    def max_samples(self) -> int: ...
    @property
    def time_limit(self) -> float | None:
        """Seconds per run, or None for no limit."""
    @property
    def shortcut_iterations(self) -> int: ...
    def __eq__(self, other: object, /) -> bool: ...
    def __hash__(self) -> int: ...
    def __getnewargs_ex__(self) -> tuple[tuple[()], dict[str, Any]]: ...

@final
class PlanStatus:
    """How a run ended (members compare with ``is`` and ``==``; ``value`` is the record string)."""

    SOLVED: ClassVar[PlanStatus]
    TIMEOUT: ClassVar[PlanStatus]
    LIMIT_REACHED: ClassVar[PlanStatus]
    CANCELLED: ClassVar[PlanStatus]
    @property
    def name(self) -> str: ...
    @property
    def value(self) -> str:
        """ "solved", "timeout", "limit_reached" or "cancelled"."""
    def __eq__(self, other: object, /) -> bool: ...
    def __hash__(self) -> int: ...

@final
class RunResult:
    """One planner run of a batch (``plan`` makes them)."""

    @property
    def index(self) -> int:
        """Position of the run in the batch."""
    @property
    def run(self) -> str:
        """The run name as given ("birrt", "prm:circular", ...)."""
    @property
    def planner(self) -> str:
        """ "birrt" or "prm"."""
    @property
    def cost_name(self) -> str:
        """ "length" (BiRRT) or the PRM cost."""
    @property
    def seed(self) -> int:
        """The run's own seed, derived from the batch seed and the index."""
    @property
    def status(self) -> PlanStatus: ...
    @property
    def path(self) -> npt.NDArray[np.float64]:
        """float64 (m, dof) from the start to the goal; (0, dof) unless solved."""
    @property
    def length(self) -> float: ...
    @property
    def cost(self) -> float:
        """The planner's cost of the path (NaN unless solved)."""
    @property
    def seconds(self) -> float: ...
    @property
    def iterations(self) -> int:
        """BiRRT iterations, or PRM roadmap samples."""
    @property
    def trail(self) -> npt.NDArray[np.float64] | None:
        """(m', 3) tool-point trail (``plan`` with ``trail_step`` on an ArmWorld, solved runs)."""

def plan(
    world: NavWorld | ArmWorld,
    start: Sequence[float],
    goal: Sequence[float],
    runs: Sequence[str],
    *,
    seed: int = 0,
    threads: int | None = None,
    time_limit: float | None = None,
    birrt: BiRrtSettings | None = None,
    prm: PrmSettings | None = None,
    trail_step: float | None = None,
) -> list[RunResult]:
    """One ``RunResult`` per run, in run order. ``birrt`` / ``prm`` default to
    ``BiRrtSettings()`` / ``PrmSettings()``; ``time_limit`` bounds the whole batch;
    ``trail_step`` (ArmWorld only) also computes each solved run's ``trail``."""

def densify(path: npt.ArrayLike, step: float) -> npt.NDArray[np.float64]:
    """``path`` (m, d) with each segment cut into ``max(1, ceil(|b - a| / step))`` equal pieces."""

def trail_features(trail: npt.ArrayLike) -> dict[str, float]:
    """length, chord, total_turning, net_turning, max_turn (radians, in xy) and turn_sign_changes."""

def side_of(trail: npt.ArrayLike, point: Sequence[float]) -> float:
    """+1 if the point is on the left of the motion at the closest approach, -1 on the right."""

def segment_crossings(trail: npt.ArrayLike, a: Sequence[float], b: Sequence[float]) -> int:
    """How many times the trail (xy) crosses the segment a-b."""

def png_encode(pixels: bytes, width: int, height: int, channels: int, level: int) -> bytes:
    """An 8-bit image (1 to 4 channels, rows top first) as PNG bytes: filter "none", deflate
    level 1..9, no metadata; ``SettingsError`` for a size, channel count or level out of range."""
