"""How a problem's shown candidates are shown, decided before its items are chosen: which objects
get a label tag, in which z-order the trails are drawn, and how much of each trail then shows.

- **Tags**: with the config's ``tags = "named"`` (the default) every object an instruction of the
  problem could name — the objects of the preferences its rules accepted, and the goal's object —
  gets its label drawn as a small tag at its projected top (``"all"``: every labelled object but
  walls and floors; ``"none"``: no tags). The study's scenes had realistic furniture a model can
  recognise; ours are boxes and cylinders, so the words are drawn.
- **Draw order**: the trails' z-order is a seeded permutation of the candidates (not their colour
  order), so no colour or palette position is always on top; of :data:`ORDER_TRIES` seeded
  orders the one whose least visible trail shows most is kept.
- **Visibility**: for each single-image layout the share of each trail's dots that stays on top
  (:meth:`vlmplan.render.Renderer.visibility` over the scene's depth: exactly what the rendered
  image shows, which the image set stores again and the audit re-checks). An item whose true trail shows less than
  :data:`MIN_TRUTH_VISIBLE`, or whose runner-up (the rival it is judged against) less than
  :data:`MIN_RIVAL_VISIBLE`, in any of them is dropped: nobody can be asked to pick a trail they
  cannot see.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..preferences import Judgement, Preference, objects_to_tag
from ..problems import Problem
from ..render.camera import Camera

#: Seeded draw orders tried per problem (the first whose every trail shows enough is kept).
ORDER_TRIES = 4
#: The true trail must keep at least this share of its dots on top in every single image ...
MIN_TRUTH_VISIBLE = 0.7
#: ... and its runner-up at least this share (a dataset config's ``min_visible`` may set others).
MIN_RIVAL_VISIBLE = 0.5
#: Every object an item's instruction names must show in at least this share of each measured
#: image (~90 pixels of 640 x 480): not hidden behind other objects or the robot, not under the
#: legend.
MIN_OBJECT_VISIBLE = 0.0003
#: The single-image layouts whose visibility is measured.
MEASURED = ("single", "single_top")


@dataclass(frozen=True)
class Showing:
    """How a problem's candidates are shown: the z-order (plan indices, bottom first), the tagged
    object ids, the cameras of the measured layouts, and per layout each candidate's visible
    share (plan order)."""

    order: tuple[int, ...]
    tags: tuple[str, ...]
    cameras: dict[str, Camera]
    visibility: dict[str, tuple[float, ...]]
    #: layout -> object id -> the share of the image the object shows in (measured only when
    #: some preference has a truth).
    objects: dict[str, dict[str, float]] = field(default_factory=dict)
    #: layout -> the scene's background render (:class:`vlmplan.render.renderer.Frame`) the
    #: measures were taken on, for the render step to draw on instead of rendering it again
    #: (only when the scene was rendered: some preference has a truth). Not stored.
    backgrounds: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)


def tagged_objects(problem: Problem, judged: Sequence[tuple[Preference, Judgement]], mode: str) -> tuple[str, ...]:
    """The ids of the objects to tag (see the module docs)."""
    named = {o for pref, j in judged if j.truth is not None for o in pref.objects}
    return objects_to_tag(problem, named, mode)


def plan_showing(
    problem: Problem,
    shown: Sequence[Any],
    judged: Sequence[tuple[Preference, Judgement]],
    *,
    layouts: Sequence[str],
    size: tuple[int, int],
    tag_mode: str,
    seed: int,
) -> Showing:
    """Chooses the tags and the draw order and measures every trail's visibility as the images
    will show it (the overlay's own geometry over the scene's depth, so dots behind objects are
    the hollow rings drawn). The scene is rendered only when some preference has a truth: with
    none, no item can come of the problem and the overlay's geometry alone is measured."""
    from ..render import shared_renderer

    measured = [lay for lay in MEASURED if lay in layouts] or ["single"]
    tags = tagged_objects(problem, judged, tag_mode)
    k = len(shown)
    rng = np.random.default_rng(seed)
    with shared_renderer(problem) as r:
        cams = r.cameras(size[0], size[1], shown)
        cameras = {lay: cams["perspective" if lay == "single" else "top"] for lay in measured}
        best: tuple[float, tuple[int, ...], dict[str, tuple[float, ...]], dict[str, dict[str, float]]] | None = None
        depth = any(j.truth is not None for _, j in judged)
        for _ in range(ORDER_TRIES):
            order = tuple(int(i) for i in rng.permutation(k))
            vis: dict[str, tuple[float, ...]] = {}
            objects: dict[str, dict[str, float]] = {}
            # the layout where the best order so far was worst first: once an order's least
            # visible trail shows no more than the best's, it cannot be kept and its other
            # layouts are not measured (the same order is kept as when measuring all)
            first = [] if best is None else [min(best[2], key=lambda lay: min(best[2][lay]))]  # type: ignore[index]
            for lay in first + [lay for lay in measured if lay not in first]:
                fractions, seen = r.measure(shown, lay, camera=cameras[lay], order=order, tags=tags, scene_depth=depth)
                vis[lay] = tuple(fractions)
                if seen is not None:
                    objects[lay] = seen
                if best is not None and min(vis[lay]) <= best[0]:
                    break
            else:
                worst = min(min(v) for v in vis.values())
                if best is None or worst > best[0]:
                    best = (
                        worst,
                        order,
                        {lay: vis[lay] for lay in measured},
                        {lay: objects[lay] for lay in measured if lay in objects},
                    )
                if worst >= MIN_TRUTH_VISIBLE:
                    break
        assert best is not None
        backgrounds = {lay: r.background(cameras[lay]) for lay in measured} if depth else {}
    return Showing(best[1], tags, cameras, best[2], best[3], backgrounds)


def hidden_reason(
    judgement: Judgement,
    showing: Showing,
    min_truth: float = MIN_TRUTH_VISIBLE,
    min_rival: float = MIN_RIVAL_VISIBLE,
    named: Sequence[str] = (),
) -> str | None:
    """Why an accepted item cannot be shown (its truth or runner-up too hidden, or an object
    it names — ids in ``named`` — not to be seen), or None."""
    truth = judgement.truth
    if truth is None:
        return None
    for lay, seen in showing.objects.items():
        for oid in named:
            if seen.get(oid, 0.0) < MIN_OBJECT_VISIBLE:
                return f"hidden: the {oid} shows in {seen.get(oid, 0.0):.3%} of {lay} (needs {MIN_OBJECT_VISIBLE:.2%})"
    rivals = runners_up(judgement.values, truth)
    for lay, vis in showing.visibility.items():
        if vis[truth] < min_truth:
            return f"hidden: the true trail shows {vis[truth]:.0%} in {lay} (needs {min_truth:.0%})"
        for i in rivals:
            if vis[i] < min_rival:
                return f"hidden: the runner-up shows {vis[i]:.0%} in {lay} (needs {min_rival:.0%})"
    return None


def runners_up(values: Sequence[float | None], truth: int) -> list[int]:
    """The rivals a truth is judged against: every other candidate with the best value after the
    truth's (several when they tie, so the answer does not depend on the candidates' order)."""
    rivals = [v for i, v in enumerate(values) if v is not None and i != truth]
    if not rivals:
        return []
    best = max(rivals)
    return [i for i, v in enumerate(values) if v is not None and i != truth and v == best]


def camera_to_dict(cam: Camera) -> dict[str, Any]:
    return {
        "eye": list(cam.eye),
        "target": list(cam.target),
        "up": list(cam.up),
        "fov": cam.fov,
        "near": cam.near,
        "far": cam.far,
        "width": cam.width,
        "height": cam.height,
        "name": cam.name,
    }


def _v3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def camera_from_dict(d: dict[str, Any]) -> Camera:
    return Camera(
        _v3(d["eye"]),
        _v3(d["target"]),
        _v3(d["up"]),
        d["fov"],
        d["near"],
        d["far"],
        d["width"],
        d["height"],
        name=d.get("name", "custom"),
    )
