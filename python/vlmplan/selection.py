"""Bring your own candidates: choose among paths from any planner (OMPL, MoveIt, VAMP … exported
as numpy arrays) with the rest of the pipeline — cluster → render → ask → choose.

    import vlmplan
    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    result = vlmplan.select(problem, my_paths, "Go to the bed, staying away from the lamp")
    result.chosen.path, result.answer.best, result.images[0]

``scorer`` is ``"geometric"`` (offline), ``"random"``, or any object with the scorer interface
(:class:`vlmplan.scoring.Scorer`), e.g. :class:`vlmplan.vlm.scorer.VLMScorer` for a model served
over HTTP.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .cluster import Clusters, cluster
from .errors import InvalidProblemError
from .planning import Candidate, Problem, check_path
from .scoring import Answer, Scorer, get_scorer


@dataclass
class Selection:
    chosen: Candidate | None
    answer: Answer
    shown: Clusters
    colours: list[str]
    images: list[Any]
    collisions: dict[int, int]  # input index → number of colliding re-check points (0 = free)


def candidates_from_paths(problem: Problem, paths: Sequence[Any], planner: str = "external") -> list[Candidate]:
    """Wraps configuration-space paths ((m, dof) arrays: base (x, y) for navigation, 7 joint angles
    for the Panda) as candidates; arm candidates get their end-effector paths."""
    dof = 2 if problem.task == "navigation" else 7
    out = []
    for i, p in enumerate(paths):
        arr = np.ascontiguousarray(p, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != dof or len(arr) < 2:
            raise InvalidProblemError(f"path {i} must be an array of shape (m >= 2, {dof}), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise InvalidProblemError(f"path {i} contains NaN or infinity")
        length = float(np.linalg.norm(np.diff(arr, axis=0), axis=1).sum())
        ee = problem.world.end_effector_path(arr) if problem.task == "manipulation" else None
        out.append(Candidate(i, arr, planner, "external", 0, length, 0.0, 0, length, ee))
    return out


def select(problem: Problem, paths: Sequence[Any], instruction: str, *, scorer: str | Scorer = "geometric",
           k: int = 6, seed: int = 0, render: bool = True, width: int = 640, height: int = 480) -> Selection:
    """Clusters the given paths to at most ``k``, renders them (the single layout), asks the
    scorer and returns the chosen path. Paths are re-checked for collisions (reported, not
    dropped: a planner's own checker may differ from ours)."""
    cands = candidates_from_paths(problem, paths)
    if not cands:
        raise InvalidProblemError("select needs at least one path")
    collisions = {c.index: len(check_path(problem, c.path)) for c in cands}
    shown = cluster(cands, k=k, seed=seed)
    the_scorer = get_scorer(scorer) if isinstance(scorer, str) else scorer
    images: list[Any] = []
    if render:
        from .render import Renderer

        with Renderer(problem) as r:
            colours = [name for name, _ in r.trail_colors(shown.k)]
            images = r.render(shown, "single", width=width, height=height)
    else:
        from .render.palette import palette_for

        colours = [name for name, _ in palette_for(problem.scene, shown.k)]
    answer = the_scorer.answer(problem, list(shown), colours, instruction)
    chosen = shown[colours.index(answer.best)] if answer.best in colours else None
    return Selection(chosen, answer, shown, colours, images, collisions)
