"""Bring your own candidates: choose among paths from any planner (OMPL, MoveIt, VAMP … exported
as numpy arrays) with the rest of the pipeline — cluster → render → ask → choose.

    import vlmplan
    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    result = vlmplan.select(problem, my_paths, "Go to the bed, staying away from the lamp")
    result.chosen.path, result.answer.best, result.images[0]

``scorer`` is a registered scorer's name (``"geometric"``, offline; ``"random"``; ``"openai"``
with ``scorer_options``) or any object with the scorer interface (:class:`vlmplan.scoring.Scorer`),
e.g. :class:`vlmplan.vlm.scorer.VLMScorer` for a model served over HTTP. The images are rendered
once and handed to the scorer with the candidates (:class:`vlmplan.scoring.Shown`).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .cluster import Clusters, cluster
from .errors import InstructionError, InvalidProblemError
from .planning import Candidate, check_path
from .preferences import objects_to_tag, parse
from .problems import Problem
from .scoring import Answer, Scorer, Shown, close_scorer, get_scorer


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
    for the Panda) as candidates with their workspace trails."""
    return [Candidate.from_path(problem, p, index=i, planner=planner) for i, p in enumerate(paths)]


def _named(instruction: str, problem: Problem) -> set[str]:
    """The objects an instruction names (none when the vocabulary cannot read it)."""
    try:
        return {o for p in parse(instruction, problem.scene) for o in p.objects}
    except InstructionError:
        return set()


def select(
    problem: Problem,
    paths: Sequence[Any],
    instruction: str,
    *,
    scorer: str | Scorer = "geometric",
    scorer_options: Mapping[str, Any] | None = None,
    k: int = 6,
    seed: int = 0,
    render: bool = True,
    width: int = 640,
    height: int = 480,
    tags: str = "named",
) -> Selection:
    """Clusters the given paths to at most ``k``, renders them (the single layout; what else the
    scorer's query method needs is rendered when it asks), asks the scorer and returns the chosen
    path. Paths are re-checked for collisions (reported, not dropped: a planner's own checker may
    differ from ours). ``tags``: label the objects the instruction names and the goal's
    (``"named"``), every object (``"all"``) or none (``"none"``)."""
    cands = candidates_from_paths(problem, paths)
    if not cands:
        raise InvalidProblemError("select needs at least one path")
    collisions = {c.index: len(check_path(problem, c.path)) for c in cands}
    shown = cluster(cands, k=k, seed=seed)
    made = isinstance(scorer, str)
    the_scorer = get_scorer(scorer, **dict(scorer_options or {}))
    try:
        if render:
            from .render import ImageSettings, RenderedImages, Renderer

            with Renderer(problem) as r:
                colours = [name for name, _ in r.trail_colors(shown.k)]
                images = RenderedImages(
                    r,
                    list(shown),
                    settings=ImageSettings(width=width, height=height),
                    tags=objects_to_tag(problem, _named(instruction, problem), tags),
                )
                answer = the_scorer.answer(Shown(problem, tuple(shown), tuple(colours), images), instruction)
                pictures = images.images("single")
        else:
            from .render.palette import palette_for

            colours = [name for name, _ in palette_for(problem.scene, shown.k)]
            answer = the_scorer.answer(Shown(problem, tuple(shown), tuple(colours)), instruction)
            pictures = []
    finally:
        if made:
            close_scorer(the_scorer)
    chosen = shown[colours.index(answer.best)] if answer.best in colours else None
    if chosen is not None and collisions.get(chosen.index):
        warnings.warn(
            f"the chosen path (run {chosen.index}) collides at {collisions[chosen.index]} of its checked points; "
            "Selection.collisions has every path's count",
            stacklevel=2,
        )
    return Selection(chosen, answer, shown, colours, pictures, collisions)
