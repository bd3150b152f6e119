"""vlmplan: robot motion planning with language preferences.

Stages: diverse collision-free candidate paths from a Rust core, then clustering::

    import vlmplan
    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    candidates = vlmplan.sample(problem, n=50, seed=0)
    print(candidates.summary())
    shown = vlmplan.cluster(candidates, k=6, seed=0)   # one real candidate per cluster
"""

from . import errors, sim  # noqa: F401  (sim first: it imports pybullet quietly)
from . import render, scenes
from ._core import __version__
from .cluster import Clusters, cluster
from .errors import (
    CollisionError,
    InvalidProblemError,
    RobotModelError,
    SceneError,
    SettingsError,
    VlmplanError,
)
from .planning import (
    ARM_SETTINGS,
    NAVIGATION_SETTINGS,
    ArmProblem,
    BiRrtSettings,
    Candidate,
    Candidates,
    FailedRun,
    NavigationProblem,
    PlannerSettings,
    PrmSettings,
    check_path,
    sample,
)
from .scene import Box, Cylinder, Mesh, Scene, Sphere
from .selection import Selection, select

__all__ = [
    "__version__",
    "errors",
    "scenes",
    "render",
    "Scene",
    "Box",
    "Cylinder",
    "Sphere",
    "Mesh",
    "NavigationProblem",
    "ArmProblem",
    "sample",
    "check_path",
    "cluster",
    "Clusters",
    "select",
    "Selection",
    "Candidates",
    "Candidate",
    "FailedRun",
    "PlannerSettings",
    "BiRrtSettings",
    "PrmSettings",
    "NAVIGATION_SETTINGS",
    "ARM_SETTINGS",
    "VlmplanError",
    "SceneError",
    "RobotModelError",
    "InvalidProblemError",
    "CollisionError",
    "SettingsError",
]
