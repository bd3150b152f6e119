"""vlmplan: robot motion planning with language preferences.

The pipeline, one stage a module (each calls only the ones above it in this list)::

    import vlmplan
    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")   # problems, scenes
    candidates = vlmplan.sample(problem, n=50, seed=0)              # planning (Rust core)
    shown = vlmplan.cluster(candidates, k=6, seed=0)                # one real candidate per cluster
    vlmplan.render.render(problem, shown, "single")                 # images
    vlmplan.select(problem, paths, "Go to the bed, away from the lamp")  # cluster → render → ask → choose
    ds = vlmplan.Dataset("out/dataset")                             # a built dataset, read

Stages: :mod:`.scene` / :mod:`.scenes` / :mod:`.problems` (what is planned), :mod:`.planning`,
:mod:`.cluster`, :mod:`.render`, :mod:`.preferences` / :mod:`.annotate` (what instructions mean,
ground truth), :mod:`.scoring` / :mod:`.vlm` (who chooses), :mod:`.selection`, :mod:`.dataset`,
:mod:`.evaluate`, :mod:`.report`, :mod:`.export`, :mod:`.viewer`, :mod:`.cli`; record schemas in
:mod:`.records`, exceptions in :mod:`.errors`.
"""

from . import errors, render, scenes, sim  # noqa: F401
from ._core import __version__
from .cluster import Clusters, cluster
from .dataset import Dataset
from .errors import (
    CollisionError,
    DatasetError,
    InstructionError,
    InvalidProblemError,
    RecordsError,
    RenderError,
    RobotModelError,
    SceneError,
    SettingsError,
    VLMError,
    VlmplanError,
)
from .planning import (
    ARM_SETTINGS,
    NAVIGATION_SETTINGS,
    BiRrtSettings,
    Candidate,
    Candidates,
    FailedRun,
    PlannerSettings,
    PrmSettings,
    check_path,
    sample,
)
from .problems import ArmProblem, NavigationProblem
from .scene import Box, Cylinder, Mesh, Scene, Sphere
from .scoring import Answer, Shown, get_scorer, register_scorer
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
    "Dataset",
    "Answer",
    "Shown",
    "get_scorer",
    "register_scorer",
    "VlmplanError",
    "SceneError",
    "RobotModelError",
    "InvalidProblemError",
    "CollisionError",
    "SettingsError",
    "RenderError",
    "InstructionError",
    "DatasetError",
    "RecordsError",
    "VLMError",
]
