"""Stage 1 of the pipeline: diverse collision-free candidate paths.

:func:`sample` runs many seeded planner runs in parallel in the Rust core (the GIL released,
Ctrl-C interrupts): by default half BiRRT (RRT-Connect, smoothed: shortcuts for navigation, a greedy vertex
reduction for the arm) and half PRM, each PRM
searching one roadmap shared by the batch's PRM runs (built from the batch seed, edges checked
lazily and shared) with one of three seeded edge costs (``shortest``, ``sinusoidal``, ``circular``;
the formulas are in the README). The same seed gives the same candidates whatever ``threads`` is.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from ._core import PLANNERS as _PLANNERS
from ._core import PRM_COSTS as _PRM_COSTS
from ._core import BiRrtSettings, PlanStatus, PrmSettings
from ._core import plan as _plan
from .errors import InvalidProblemError, SettingsError
from .problems import ArmProblem, NavigationProblem, Problem

#: Run names the planners accept. "prm" alone spreads runs over the three costs.
PLANNERS: tuple[str, ...] = _PLANNERS
PRM_COSTS: tuple[str, ...] = _PRM_COSTS


@dataclass(frozen=True)
class PlannerSettings:
    """The settings of both planners: what :func:`sample` plans with unless told otherwise.

    The fields are validated once, in Rust, when a :class:`BiRrtSettings` / :class:`PrmSettings`
    is made (a bad value is a :class:`~vlmplan.errors.SettingsError` naming the field)."""

    birrt: BiRrtSettings = field(default_factory=BiRrtSettings)
    prm: PrmSettings = field(default_factory=PrmSettings)

    def __post_init__(self) -> None:
        if not isinstance(self.birrt, BiRrtSettings):
            raise SettingsError(f"birrt must be a BiRrtSettings, got {self.birrt!r}")
        if not isinstance(self.prm, PrmSettings):
            raise SettingsError(f"prm must be a PrmSettings, got {self.prm!r}")

    def updated(
        self, birrt: BiRrtSettings | Mapping[str, Any] | None = None, prm: PrmSettings | Mapping[str, Any] | None = None
    ) -> PlannerSettings:
        """A copy with ``birrt`` / ``prm`` replaced (a settings object) or changed field by field
        (a mapping of overrides, e.g. ``{"time_limit": 1.0}``); ``None`` keeps them."""
        return PlannerSettings(_updated(self.birrt, birrt, "birrt"), _updated(self.prm, prm, "prm"))


_Settings = TypeVar("_Settings", BiRrtSettings, PrmSettings)


def _updated(current: _Settings, change: _Settings | Mapping[str, Any] | None, name: str) -> _Settings:
    if change is None:
        return current
    if isinstance(change, type(current)):
        return change
    if isinstance(change, Mapping):
        return current.replace(**change)
    raise SettingsError(f"{name} must be a {type(current).__name__} or a mapping of overrides, got {change!r}")


#: Planner settings by task type (see the README for what each means).
NAVIGATION_SETTINGS = PlannerSettings(
    birrt=BiRrtSettings(
        step_size=0.5, goal_bias=0.05, max_iterations=20_000, time_limit=5.0, smooth=True, shortcut_iterations=60
    ),
    prm=PrmSettings(samples=200, k_neighbors=10, max_samples=3200, time_limit=5.0, shortcut_iterations=80),
)
ARM_SETTINGS = PlannerSettings(
    # No goal bias, as OMPL's RRTConnect: the connect step already heads for the other tree, and
    # extensions towards the other root (in clutter on MotionBenchMaker) are mostly trapped
    # (measured on 28 MBM problems x 40 seeds: 0.05 costs ~10% more time and iterations).
    # Smoothing is the greedy vertex reduction alone: on 159 MBM problems x 3 seeds it leaves
    # paths shorter than 20 random shortcuts did (median 4.93 rad against 5.06, mean 5.36
    # against 5.72) for a fifth less plan time (2.04 ms against 2.55); 20 shortcuts after it
    # cost 0.75 ms more for 3 % shorter paths.
    birrt=BiRrtSettings(
        step_size=0.6,
        goal_bias=0.0,
        max_iterations=200_000,
        time_limit=10.0,
        smooth=True,
        shortcut_iterations=0,
        reduce_vertices=True,
    ),
    prm=PrmSettings(samples=100, k_neighbors=10, max_samples=1600, time_limit=10.0, shortcut_iterations=20),
)
#: The planner defaults of each task type.
DEFAULT_SETTINGS: dict[str, PlannerSettings] = {
    NavigationProblem.task: NAVIGATION_SETTINGS,
    ArmProblem.task: ARM_SETTINGS,
}


@dataclass(frozen=True)
class Candidate:
    """One solved run: its configuration-space ``path``, how it was made, and its workspace
    ``trail`` — :meth:`vlmplan.problems.NavigationProblem.trail`: the base path for navigation, the
    tool point along the densified joint path for the arm. The trail is what clustering groups,
    the preferences score, the images draw and datasets store."""

    index: int
    path: np.ndarray
    planner: str
    cost_name: str
    seed: int
    length: float
    planning_time: float
    iterations: int
    planner_cost: float
    trail: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.trail is None:  # a navigation path is its own trail
            if self.path.ndim != 2 or self.path.shape[1] != 2:
                raise SettingsError("an arm candidate needs its trail: make it with Candidate.from_path(problem, path)")
            object.__setattr__(self, "trail", np.ascontiguousarray(self.path, dtype=float))

    @classmethod
    def from_path(
        cls,
        problem: Problem,
        path: Any,
        *,
        index: int = 0,
        planner: str = "external",
        cost_name: str = "external",
        seed: int = 0,
        length: float | None = None,
        planning_time: float = 0.0,
        iterations: int = 0,
        planner_cost: float | None = None,
    ) -> Candidate:
        """A candidate of ``problem`` from a configuration-space path (checked: finite, ``(m >= 2,
        dof)``), with its trail; ``length`` defaults to the path's length, ``planner_cost`` to it."""
        arr = problem.path_array(path, f"path {index}")
        if length is None:
            length = float(np.linalg.norm(np.diff(arr, axis=0), axis=1).sum())
        return cls(
            int(index),
            arr,
            planner,
            cost_name,
            int(seed),
            float(length),
            float(planning_time),
            int(iterations),
            float(length if planner_cost is None else planner_cost),
            problem.trail(arr),
        )

    @classmethod
    def _of_run(
        cls,
        index: int,
        path: np.ndarray,
        planner: str,
        cost_name: str,
        seed: int,
        length: float,
        planning_time: float,
        iterations: int,
        planner_cost: float,
        trail: np.ndarray,
    ) -> Candidate:
        """A candidate of a run the core solved: its fields as the binding gives them (checked
        types, a trail always), set without the frozen dataclass's per-field ``__init__`` (1.4 against
        0.5 µs a candidate: ~50 µs of a 2 ms 50-candidate navigation job)."""
        c = object.__new__(cls)
        c.__dict__.update(
            index=index,
            path=path,
            planner=planner,
            cost_name=cost_name,
            seed=seed,
            length=length,
            planning_time=planning_time,
            iterations=iterations,
            planner_cost=planner_cost,
            trail=trail,
        )
        return c

    @property
    def ee_path(self) -> np.ndarray | None:
        """The end-effector trail of an arm candidate (None for navigation)."""
        return self.trail if self.path.shape[1] != 2 else None

    @property
    def ee_length(self) -> float | None:
        ee = self.ee_path
        return None if ee is None else float(np.linalg.norm(np.diff(ee, axis=0), axis=1).sum())


@dataclass(frozen=True)
class FailedRun:
    """A run that found no path within its limits (never silently dropped)."""

    index: int
    planner: str
    cost_name: str
    seed: int
    status: str
    planning_time: float
    iterations: int


@dataclass
class Candidates:
    """The solved candidates of a :func:`sample` call, in run order, and the failed runs."""

    problem: Problem
    candidates: list[Candidate]
    failed: list[FailedRun] = field(default_factory=list)
    wall_time: float = 0.0

    def __len__(self) -> int:
        return len(self.candidates)

    def __iter__(self) -> Iterator[Candidate]:
        return iter(self.candidates)

    def __getitem__(self, i: int) -> Candidate:
        return self.candidates[i]

    @property
    def paths(self) -> list[np.ndarray]:
        """Configuration-space paths, float64 arrays (m_i, dof)."""
        return [c.path for c in self.candidates]

    @property
    def ee_paths(self) -> list[np.ndarray]:
        """End-effector paths (m_i, 3) of an arm problem."""
        if not isinstance(self.problem, ArmProblem):
            raise AttributeError("ee_paths exist for arm problems only; navigation paths are base paths")
        return [c.ee_path for c in self.candidates]  # type: ignore[misc]

    def summary(self) -> str:
        by_run = Counter(f"{c.planner}:{c.cost_name}" if c.planner == "prm" else c.planner for c in self.candidates)
        lengths = [c.length for c in self.candidates]
        unit = self.problem.length_unit
        lines = [
            f"{len(self)} candidates ({', '.join(f'{k} {v}' for k, v in sorted(by_run.items()))}), "
            f"{len(self.failed)} failed runs, {self.wall_time * 1000:.1f} ms wall",
        ]
        if lengths:
            lines.append(
                f"path length {min(lengths):.2f}–{max(lengths):.2f} {unit} "
                f"(median {float(np.median(lengths)):.2f}); "
                f"waypoints {min(len(c.path) for c in self.candidates)}–{max(len(c.path) for c in self.candidates)}"
            )
        for f in self.failed:
            lines.append(f"  run {f.index} ({f.planner}:{f.cost_name}, seed {f.seed}): {f.status}")
        return "\n".join(lines)


def run_names(n: int, planners: Sequence[str] | Mapping[str, int] | None) -> list[str]:
    """The run name of each of the ``n`` runs.

    ``None``: half BiRRT (rounded up), half PRM spread over the three costs. A sequence of names:
    the runs cycle through them ("prm" itself cycles through the three costs). A mapping
    name → count: exactly those counts (they must add up to ``n``).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise SettingsError(f"n must be an integer, got {n!r}")
    if n < 1:
        raise SettingsError(f"n must be at least 1, got {n}")

    def check(name: str) -> str:
        if name not in PLANNERS:
            raise SettingsError(f"unknown planner '{name}'; use one of {', '.join(PLANNERS)}")
        return name

    def expand(names: list[str]) -> list[str]:
        out, k = [], 0
        for name in names:
            if name == "prm":
                out.append(f"prm:{PRM_COSTS[k % 3]}")
                k += 1
            else:
                out.append(name)
        return out

    if planners is None:
        n_birrt = (n + 1) // 2
        return ["birrt"] * n_birrt + expand(["prm"] * (n - n_birrt))
    if isinstance(planners, str):
        planners = [planners]
    if isinstance(planners, Mapping):
        names: list[str] = []
        for name, count in planners.items():
            check(name)
            if not isinstance(count, (int, np.integer)) or count < 0:
                raise SettingsError(f"planner count for '{name}' must be a non-negative integer, got {count!r}")
            names += [name] * int(count)
        if len(names) != n:
            raise SettingsError(f"planner counts add up to {len(names)} but n is {n}")
        return expand(names)
    seq = [check(p) for p in planners]
    if not seq:
        raise SettingsError("planners must name at least one planner")
    return expand([seq[i % len(seq)] for i in range(n)])


def sample(
    problem: Problem,
    n: int = 50,
    *,
    seed: int = 0,
    planners: Sequence[str] | Mapping[str, int] | None = None,
    threads: int | None = None,
    time_limit: float | None = None,
    birrt: BiRrtSettings | Mapping[str, Any] | None = None,
    prm: PrmSettings | Mapping[str, Any] | None = None,
) -> Candidates:
    """Plans ``n`` diverse candidate paths for ``problem``.

    ``planners``: see :func:`run_names`. ``threads``: worker threads (default: the
    ``VLMPLAN_NUM_THREADS`` variable, else all cores). ``time_limit``: seconds for the whole batch
    (runs still going then are reported as failed with status ``timeout``). ``birrt`` / ``prm``:
    a mapping of fields overriding the task type's defaults (:data:`NAVIGATION_SETTINGS`,
    :data:`ARM_SETTINGS`), or a whole :class:`BiRrtSettings` / :class:`PrmSettings` in their place.

    Raises :class:`~vlmplan.errors.CollisionError` when the start or goal is in collision (the
    message names the object), :class:`~vlmplan.errors.InvalidProblemError` for out-of-bounds or
    malformed configurations (and a goal equal to the start), :class:`~vlmplan.errors.SettingsError` for bad settings.
    """
    import time

    if tuple(problem.start) == tuple(problem.goal):
        raise InvalidProblemError(f"the goal {list(problem.goal)} is the start: nothing to plan; give a goal elsewhere")
    names = run_names(n, planners)
    settings = DEFAULT_SETTINGS[problem.task].updated(birrt=birrt, prm=prm)
    world = problem.world
    t0 = time.perf_counter()
    # seed, threads and time_limit are checked by the binding (SettingsError naming the argument)
    results = _plan(
        world,
        list(problem.start),
        list(problem.goal),
        names,
        seed=seed,
        threads=threads,
        time_limit=time_limit,
        birrt=settings.birrt,
        prm=settings.prm,
        trail_step=problem.trail_step,
    )
    wall = time.perf_counter() - t0
    candidates, failed = [], []
    for r in results:
        if r.status is not PlanStatus.SOLVED:
            failed.append(FailedRun(r.index, r.planner, r.cost_name, r.seed, r.status.value, r.seconds, r.iterations))
            continue
        path, trail = r.path, r.trail
        candidates.append(
            Candidate._of_run(
                r.index,
                path,
                r.planner,
                r.cost_name,
                r.seed,
                r.length,
                r.seconds,
                r.iterations,
                r.cost,
                problem.trail(path) if trail is None else trail,
            )
        )
    return Candidates(problem, candidates, failed, wall)


def check_path(problem: Problem, path: np.ndarray, resolution: float | None = None) -> list[int]:
    """Indices of the points of ``path`` (densified to ``resolution``; default one tenth of the
    planning resolution) that are in collision. Empty means collision-free."""
    res = problem.check_resolution if resolution is None else resolution
    _, bad = problem.world.check_path(np.ascontiguousarray(path, dtype=float), float(res))
    return bad
