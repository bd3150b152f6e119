"""What a dataset shows and asks is what a careful reader sees: the trail that is drawn is the
trail that is scored; a trail covered by others is measured as hidden and its items are dropped;
the preference rules apply only where they make sense (an object alongside the route, an arc
that is an arc)."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import vlmplan
from vlmplan.dataset.showing import MIN_TRUTH_VISIBLE, Showing, hidden_reason, plan_showing, runners_up
from vlmplan.planning import Candidate
from vlmplan.preferences import (
    GOAL_CLEAR,
    GOAL_MARKER,
    TURN_SCALE,
    Judgement,
    Preference,
    context,
    goal_landmark,
    judge,
    resample_by_step,
    sharpest_turn,
)
from vlmplan.problems import problem_from_dict
from vlmplan.render import Renderer

SCENE = vlmplan.Scene(
    "room",
    ((0.0, 0.0), (12.0, 8.0)),
    [
        vlmplan.Cylinder("lamp", center=(6.0, 4.0, 0.8), radius=0.2, height=1.6),
        vlmplan.Box("crate", center=(0.2, 4.0, 0.4), size=(0.3, 0.3, 0.8)),  # behind the start
        vlmplan.Box("shelf", center=(11.8, 0.8, 1.0), size=(0.3, 1.0, 2.0)),
    ],
)
PROBLEM = vlmplan.NavigationProblem(SCENE, start=(1.0, 4.0), goal=(11.0, 4.0), robot_radius=0.2)


def _cand(i, pts):
    pts = np.asarray(pts, dtype=float)
    return Candidate(i, pts, "test", "test", i, 0.0, 0.0, 0, 0.0)


def _bulge(b, n=41):
    x = np.linspace(1.0, 11.0, n)
    return np.column_stack([x, 4.0 + b * np.sin(np.pi * (x - 1.0) / 10.0)])


def test_the_drawn_trail_is_the_scored_and_the_stored_trail(tmp_path):
    """Arm (where the trail is the tool point along the densified joint path): every layout draws
    exactly the candidate's trail, the rules measure exactly it, and a dataset stores exactly it."""
    problem = vlmplan.scenes.problem("panda_tabletop/left_to_right")
    shown = vlmplan.cluster(vlmplan.sample(problem, 12, seed=0), k=3, seed=0).candidates
    with Renderer(problem) as r:
        for c in shown:
            np.testing.assert_array_equal(r.trail(c).points, c.trail)  # single, multi and gallery use it
            np.testing.assert_array_equal(context(problem, c).trail, c.trail)
            np.testing.assert_array_equal(problem.trail(c.path), c.trail)
    nav = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    for c in vlmplan.cluster(vlmplan.sample(nav, 8, seed=0), k=3, seed=0).candidates:
        with Renderer(nav) as r:
            drawn = r.trail(c).points
        np.testing.assert_array_equal(drawn[:, :2], c.trail)  # the base path, just above the floor
        np.testing.assert_array_equal(context(nav, c).trail, c.trail)
    cfg = {
        "name": "t",
        "seed": 2,
        "n_candidates": 12,
        "k": 3,
        "layouts": ["single", "multi", "gallery"],
        "quotas": {"navigation": {"proximity": 0, "style": 1}, "manipulation": {"proximity": 0, "style": 1}},
        "width": 160,
        "height": 120,
        "gallery_width": 256,
        "gallery_frames": 2,
        "min_visible": {"truth": 0.0, "rival": 0.0},
    }
    vlmplan.dataset.build(cfg, tmp_path, executor="serial", progress=False)
    ds = vlmplan.Dataset(tmp_path)
    assert len(ds) == 2
    for item in ds:
        p = ds.problem(item)
        geometry = ds.geometry(item)
        with Renderer(p) as r:
            for c, path, trail in zip(ds.candidates(item), geometry["paths"], geometry["trails"]):
                np.testing.assert_array_equal(p.trail(path), trail)
                np.testing.assert_array_equal(c.trail, trail)
                np.testing.assert_array_equal(r.trail(c).points[:, : trail.shape[1]], trail)


def test_the_gate_measures_what_the_images_show():
    """The plan step decides an item's visibility before any image exists; the shares it gates on
    must be the shares of the rendered images, dots behind walls and furniture being the hollow
    rings drawn, or an item can pass the gate and show its runner-up under the limit. The fixture
    is the default build's problem where that happened (runner-up 0.504 gated, 0.499 drawn)."""
    data = json.loads((Path(__file__).parent / "data" / "gate_nav_0121.json").read_text())
    problem = problem_from_dict(data["problem"])
    cands = [Candidate.from_path(problem, np.asarray(p), index=i) for i, p in enumerate(data["paths"])]
    judged = [(Preference("away_from", ("plant",)), Judgement(1, 1.0, (0.0, 3.0, 1.0, 0.0, 0.0, 1.0)))]
    s = plan_showing(
        problem, cands, judged, layouts=["single", "single_top"], size=(640, 480), tag_mode="named", seed=0
    )
    with Renderer(problem) as r:
        for lay in ("single", "single_top"):
            cam = s.cameras[lay]
            _, drawn = r.render_and_measure(cands, lay, camera=cam, order=s.order, tags=s.tags)
            assert drawn is not None and tuple(drawn[0]) == s.visibility[lay]
        flat = r.visibility(cands, "single", camera=s.cameras["single"], order=s.order, tags=s.tags)[0]
    assert flat != list(s.visibility["single"])  # without the scene's depth the shares differ


def test_tied_runners_up_must_all_show():
    """With several rivals tied behind the truth, each is the runner-up: which one the gate looks at
    must not depend on the order the candidates are listed in."""
    showing = Showing((0, 1, 2, 3), (), {}, {"single": (0.9, 0.3, 0.9, 0.9)})
    tied = Judgement(0, 2.0, (3.0, 1.0, 1.0, 0.0))  # 1 and 2 tie for second; 1 hardly shows
    assert hidden_reason(tied, showing).startswith("hidden: the runner-up")
    assert runners_up((3.0, 1.0, 1.0, 0.0), 0) == [1, 2]


def test_a_covered_trail_is_measured_hidden_and_its_item_dropped():
    base = _bulge(1.5)
    twin = base + [0.0, 0.02]  # drawn over the first almost everywhere
    other = _bulge(-2.0)
    cands = [_cand(0, base), _cand(1, twin), _cand(2, other)]
    with Renderer(PROBLEM) as r:
        vis = r.visibility(cands, "single", width=640, height=480)[0]
        # the colours take turns where trails overlap: each twin keeps about half of its dots
        assert vis[2] > 0.85 and vis[0] < 0.7 and vis[1] < 0.7 and 0.7 < vis[0] + vis[1] < 1.2
        flipped = r.visibility(cands, "single", width=640, height=480, order=[2, 1, 0])[0]
        assert flipped != vis  # the draw order decides who is on top
    showing = Showing((0, 1, 2), (), {}, {"single": tuple(vis)})
    hidden = Judgement(0, 1.0, (3.0, 1.0, 2.0))  # the truth is a covered twin
    assert hidden_reason(hidden, showing).startswith("hidden: the true trail")
    visible = Judgement(2, 1.0, (1.0, 0.5, 3.0))  # the truth shows; its runner-up (0) is half covered
    assert hidden_reason(visible, showing, min_rival=0.4) is None
    assert hidden_reason(visible, showing, min_rival=0.6).startswith("hidden: the runner-up")


def test_plan_showing_keeps_every_trail_visible_when_it_can():
    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    shown = vlmplan.cluster(vlmplan.sample(problem, 50, seed=0), k=6, seed=0).candidates
    judged = [(Preference("away_from", ("lamp",)), Judgement(0, 1.0, (1.0,) * 6))]
    s = plan_showing(
        problem, shown, judged, layouts=["single", "single_top"], size=(640, 480), tag_mode="named", seed=0
    )
    assert sorted(s.order) == list(range(6)) and set(s.visibility) == {"single", "single_top"}
    assert "lamp" in s.tags and "bed" in s.tags  # the named object and the goal's
    again = plan_showing(problem, shown, judged, layouts=["single"], size=(640, 480), tag_mode="none", seed=0)
    assert again.tags == ()
    assert min(s.visibility["single"]) >= min(MIN_TRUTH_VISIBLE, 0.3)


def test_left_of_is_moot_for_an_object_behind_the_start():
    north, south = _cand(0, _bulge(1.0)), _cand(1, _bulge(-1.0))
    ctxs = [context(PROBLEM, c) for c in (north, south)]
    alongside = judge(Preference("left_of", ("lamp",)), ctxs)  # the lamp is halfway: north keeps it right
    assert alongside.truth == 0 and alongside.reason == ""
    assert judge(Preference("right_of", ("lamp",)), ctxs).truth == 1
    behind = judge(Preference("left_of", ("crate",)), ctxs)
    assert behind.truth is None and "not alongside" in behind.reason
    far = judge(Preference("left_of", ("shelf",)), ctxs)  # beyond the goal and off to the side
    assert far.truth is None and far.reason.startswith("moot")


def test_a_hook_is_not_an_arc():
    arc = _bulge(2.0)
    hook = np.vstack(
        [
            np.column_stack([np.linspace(1, 10, 19), np.full(19, 4.0)]),
            [[10.8, 5.0], [10.0, 6.2], [9.0, 5.5], [10.0, 4.5], [11.0, 4.0]],
        ]
    )  # loops before the goal
    straightish = _bulge(0.2)
    small_hook = hook.copy()
    small_hook[-4:, 1] = 4.0 + (hook[-4:, 1] - 4.0) * 0.4  # the same loop, narrower than the arc
    ctxs = [context(PROBLEM, _cand(i, p)) for i, p in enumerate([small_hook, arc, straightish])]
    pref = Preference("curved")
    assert pref.value(ctxs[0]) is None  # doubles back: not arc-like
    j = judge(pref, ctxs)
    assert j.truth == 1 and j.reason == ""
    assert judge(pref, [ctxs[0], ctxs[2]]).truth is None  # no trail is an arc: moot
    # a home's hook that swings out as wide as the arc looks as curved (nav_0019_1): no item
    j = judge(pref, [context(PROBLEM, _cand(i, p)) for i, p in enumerate([hook, arc, straightish])])
    assert j.truth is None and "about as wide" in j.reason


def test_a_home_trail_with_corners_is_no_arc():
    """nav_0038_1 / nav_0040_0: polylines with 45-60 degree corners were accepted as curved."""
    x = np.linspace(1, 11, 81)
    arc = np.column_stack([x, 4.0 + 2.0 * np.sin(np.pi * (x - 1) / 10)])
    cornered = np.array([[1.0, 4.0], [2.6, 6.2], [9.4, 6.2], [11.0, 4.0]])  # two 54-degree corners
    ctxs = [context(PROBLEM, _cand(i, p)) for i, p in enumerate([arc, cornered])]
    pref = Preference("curved")
    assert pref.value(ctxs[0]) is not None and pref.value(ctxs[1]) is None


def test_zigzag_needs_real_swings():
    x = np.linspace(1, 11, 41)
    wiggle = np.column_stack([x, 4.0 + 0.05 * np.sin(8 * x)])  # 5 cm wiggles: not a zigzag
    zig = np.column_stack([x, 4.0 + 1.0 * np.sign(np.sin(2.5 * x)) * (np.abs(x - 6) < 4.5)])
    ctxs = [context(PROBLEM, _cand(i, p)) for i, p in enumerate([wiggle, zig])]
    assert Preference("zigzag").value(ctxs[0]) == 0
    assert Preference("zigzag").value(ctxs[1]) >= 3
    assert judge(Preference("zigzag"), ctxs).truth == 1
    assert judge(Preference("zigzag"), [ctxs[0], ctxs[0]]).reason.startswith("moot")


@pytest.mark.parametrize("limit", [0.3, 3.0])
def test_close_to_needs_a_trail_that_is_close(limit):
    lamp_side = _bulge(0.2 + limit)  # passes the lamp at about `limit`
    far = _bulge(-3.0)
    ctxs = [context(PROBLEM, _cand(i, p)) for i, p in enumerate([lamp_side, far])]
    j = judge(Preference("close_to", ("lamp",)), ctxs)
    assert (j.truth == 0) == (limit < 0.5), j


# ---- what a person reading the images would dispute (the independent review of the default build)


def _trail_candidate(trail):
    """An arm candidate whose drawn trail is ``trail`` (tool points), resampled every 1 cm."""
    return vlmplan.Candidate(0, np.zeros((2, 7)), "test", "test", 0, 0.0, 0.0, 0, 0.0, resample_by_step(trail, 0.01))


def _arm_trail(problem, *via):
    """A hand-made tool-point trail from the problem's start through ``via`` to its goal."""
    start, goal = problem.endpoints
    return _trail_candidate(np.vstack([start, *[np.asarray(v, dtype=float) for v in via], goal]))


def test_away_from_must_also_hold_in_the_top_view():
    """Flying high over the box is farthest from it in 3-D, but from above it passes right over
    it: a person sees the trail beside the box as the one keeping clear (arm_0557_0)."""
    problem = vlmplan.scenes.problem("panda_tabletop/left_to_right")  # the box stands halfway
    over = _arm_trail(problem, (0.45, 0.3, 1.40), (0.55, 0.0, 1.45), (0.45, -0.3, 1.40))
    beside = _arm_trail(problem, (0.30, 0.1, 0.95), (0.30, 0.0, 0.95), (0.30, -0.1, 0.95))
    close = _arm_trail(problem, (0.40, 0.1, 0.95), (0.40, 0.0, 0.95), (0.40, -0.1, 0.95))
    around = _arm_trail(problem, (0.85, 0.2, 0.95), (0.90, 0.0, 0.95), (0.85, -0.2, 0.95))
    pref = Preference("away_from", ("box",))
    ctxs = [context(problem, c) for c in (over, beside, close)]
    assert ctxs[0].clearance("box") > ctxs[1].clearance("box") + 0.04  # the 3-D rule alone picks "over"
    assert ctxs[0].planar_clearance("box") == 0.0 and ctxs[1].planar_clearance("box") > 0.1
    j = judge(pref, ctxs)
    assert j.truth is None and "top view" in j.reason
    j = judge(pref, [context(problem, c) for c in (around, beside, close)])
    assert j.truth == 0 and j.reason == ""


def test_between_must_be_the_only_crossing_seen_from_above():
    """Only the low trail passes through the box-vase gap, but one high over the gap crosses it
    just as much in the top view: a person cannot tell them apart there (arm_0362_0)."""
    problem = vlmplan.scenes.problem("panda_tabletop/left_to_right")
    low = _arm_trail(problem, (0.70, 0.2, 0.85), (0.67, -0.02, 0.85), (0.70, -0.25, 0.85))
    high = _arm_trail(problem, (0.70, 0.2, 1.40), (0.67, -0.02, 1.45), (0.70, -0.25, 1.40))
    around = _arm_trail(problem, (0.25, 0.2, 0.95), (0.25, 0.0, 0.95), (0.25, -0.2, 0.95))
    pref = Preference("between", ("box", "vase"))
    ctxs = [context(problem, c) for c in (low, high, around)]
    assert pref.value(ctxs[0]) is not None and pref.value(ctxs[1]) is None  # the 3-D rule: low only
    j = judge(pref, ctxs)
    assert j.truth is None and "top view" in j.reason, j
    j = judge(pref, [ctxs[0], ctxs[2]])
    assert j.truth == 0 and j.reason == ""


def test_a_zigzag_weaves_across_the_chord_and_keeps_going():
    """arm_0059_0 / arm_0072_0: an overshoot of the goal and a hook back, or a detour that
    wobbles on one side, were counted as zigzags; neither weaves from side to side."""
    x = np.linspace(1, 11, 201)
    weave = np.column_stack([x, 4.0 + 1.0 * np.sin(2 * np.pi * (x - 1) / 4)])  # left, right, left...
    s_curve = np.column_stack([x, 4.0 + 1.0 * np.sin(2 * np.pi * (x - 1) / 10)])  # left, then right
    wobble = np.column_stack([x, 5.5 + 0.6 * np.sin(3 * x) * (np.abs(x - 6) < 4.5) * (1 - np.abs(x - 6) / 5)])
    overshoot = np.vstack(
        [np.column_stack([np.linspace(1, 12.5, 60), 4 + 1.2 * np.sin(np.linspace(0, 3, 60))]), [[11.0, 4.0]]]
    )
    # arm_0153_0: left of the chord, right in a hook just before the goal, then into it
    hook = np.array([[1.0, 4.0], [4.0, 5.2], [8.0, 5.2], [10.0, 4.8], [10.4, 2.6], [10.8, 3.2], [11.0, 4.0]])
    pref = Preference("zigzag")
    paths = [weave, s_curve, wobble, overshoot, hook]
    ctxs = [context(PROBLEM, _cand(i, p)) for i, p in enumerate(paths)]
    values = [pref.value(c) for c in ctxs]
    assert values[0] >= 4 and values[1] == 2 and values[2] <= 1 and values[3] == 0 and values[4] == 1, values
    assert judge(pref, ctxs).truth == 0
    assert judge(pref, ctxs[1:]).reason.startswith("moot")


def test_two_trails_level_from_above_leave_the_top_view_undecided():
    """Two trails both pass right over the box, one just above it and one high: "pass close to
    the box" picks the low one in 3-D, but from above they look the same, so no item — whatever
    order the trails come in (the build judged them in cluster order, the audit in colour order,
    and an index tie-break once made them disagree: arm_0030_0)."""
    import itertools

    problem = vlmplan.scenes.problem("panda_tabletop/left_to_right")
    top = max(o.z_range()[1] for o in problem.scene.objects if o.label == "box")
    low = _arm_trail(problem, (0.50, 0.1, top + 0.04), (0.55, 0.0, top + 0.03), (0.50, -0.1, top + 0.04))
    high = _arm_trail(problem, (0.50, 0.1, 1.40), (0.55, 0.0, 1.45), (0.50, -0.1, 1.40))
    around = _arm_trail(problem, (0.85, 0.2, 0.95), (0.90, 0.0, 0.95), (0.85, -0.2, 0.95))
    pref = Preference("close_to", ("box",))
    ctxs = [context(problem, c) for c in (low, high, around)]
    assert ctxs[0].clearance("box") < ctxs[1].clearance("box") - 0.1  # 3-D alone: the low one
    assert ctxs[0].planar_clearance("box") == ctxs[1].planar_clearance("box") == 0.0
    for order in itertools.permutations(range(3)):
        j = judge(pref, [ctxs[i] for i in order])
        assert j.truth is None and "level with it" in j.reason, (order, j)
    j = judge(pref, [ctxs[0], ctxs[2]])  # without the high one, the top view agrees
    assert j.truth == 0 and j.reason == ""


def test_smooth_ignores_turns_under_the_markers():
    """Two copies of one smooth arc, one with a sharp tooth in its first 3 cm (under the start
    marker, arm_0471_0), one with the tooth halfway: the halfway one is what a person sees."""
    problem = vlmplan.scenes.problem("panda_tabletop/left_to_right")
    start, goal = (np.asarray(p, dtype=float) for p in problem.endpoints)
    t = np.linspace(0.0, 1.0, 101)[:, None]
    arc = start + t * (goal - start) + np.sin(np.pi * t) * np.array([0.25, 0.0, 0.0])

    def jog(at: int) -> np.ndarray:
        p = arc.copy()
        p[at : at + 2] += np.array([0.0, 0.0, 0.03])  # a tooth 3 cm high, ~1 cm wide
        return p

    trails = [jog(1), jog(50)]
    ctxs = [context(problem, _trail_candidate(p)) for p in trails]
    whole = [sharpest_turn(p, TURN_SCALE["manipulation"]) for p in trails]
    assert min(whole) > math.radians(30)  # over the whole trail both jogs count
    j = judge(Preference("smooth"), ctxs)
    assert j.truth == 0, j
    assert judge(Preference("smooth"), ctxs[::-1]).truth == 1


def test_a_goal_over_another_object_is_not_named_by_its_neighbour():
    """arm_0710_0: the hand ends 20 cm over the book, so from above the star sits on the book,
    while the lamp beside it is nearer in 3-D: naming the lamp would mislead."""
    data = json.loads((Path(__file__).parent / "data" / "goal_arm_0710.json").read_text())
    problem = problem_from_dict(data["problem"])
    by = dict(problem.goal_distances())
    assert by["lamp"] < by["book"] - GOAL_CLEAR  # the old rule named the lamp
    assert goal_landmark(problem) == GOAL_MARKER


def test_between_needs_exactly_one_trail_through_the_gap():
    problem = vlmplan.scenes.problem("panda_tabletop/left_to_right")  # box (0.55, 0), vase (0.80, -0.05)
    middle = _arm_trail(problem, (0.60, 0.2, 0.95), (0.675, -0.025, 0.95), (0.60, -0.2, 0.95))
    off_centre = _arm_trail(problem, (0.60, 0.2, 0.95), (0.645, -0.02, 0.95), (0.60, -0.2, 0.95))
    near_side = _arm_trail(problem, (0.30, 0.1, 0.95), (0.30, 0.0, 0.95), (0.30, -0.1, 0.95))
    pref = Preference("between", ("box", "vase"))
    two = judge(pref, [context(problem, c) for c in (middle, off_centre, near_side)])
    assert two.truth is None and "2 trails cross" in two.reason
    one = judge(pref, [context(problem, c) for c in (middle, near_side)])
    assert one.truth == 0


def test_proximity_to_what_the_route_starts_at_is_moot():
    """The hand starts right above the ball: every trail is next to it there (arm_0642_0)."""
    problem = vlmplan.scenes.problem("panda_tabletop/ball_to_mug")
    a = _arm_trail(problem, (0.30, 0.0, 1.05))
    b = _arm_trail(problem, (0.85, 0.0, 1.05))
    for pref in (Preference("away_from", ("ball",)), Preference("between", ("ball", "bottle"))):
        j = judge(pref, [context(problem, c) for c in (a, b)])
        assert j.truth is None and "starts or ends" in j.reason


def test_a_trail_over_the_object_is_on_neither_side():
    over = _cand(0, _bulge(0.25))  # passes 0.25 m from the lamp's centre: over its 0.2 m radius
    south = _cand(1, _bulge(-1.0))
    j = judge(Preference("left_of", ("lamp",)), [context(PROBLEM, c) for c in (over, south)])
    assert j.truth is None and "clearly on that side" in j.reason
    clear = _cand(0, _bulge(1.0))
    assert judge(Preference("left_of", ("lamp",)), [context(PROBLEM, c) for c in (clear, south)]).truth == 0


def test_a_boxy_detour_is_not_an_arc():
    boxy = _cand(0, [(1, 4), (2, 4), (2, 4.8), (10, 4.8), (10, 4), (11, 4)])  # right angles, narrow
    arc = _cand(1, _bulge(2.0))
    flat = _cand(2, _bulge(0.3))
    ctxs = [context(PROBLEM, c) for c in (boxy, arc, flat)]
    assert Preference("curved").value(ctxs[0]) is None
    assert judge(Preference("curved"), ctxs).truth == 1
    # in a home, a detour with corners as wide as the arc is as curved to the eye (nav_0043_0)
    as_wide = _cand(0, [(1, 4), (2, 4), (2, 6.0), (10, 6.0), (10, 4), (11, 4)])
    j = judge(Preference("curved"), [context(PROBLEM, c) for c in (as_wide, arc, flat)])
    assert j.truth is None and "about as wide" in j.reason
    wide_hook = _cand(0, [(1, 4), (2, 4), (2, 7.5), (10, 7.5), (10, 4), (11, 4)])  # far wider than the arc
    j = judge(Preference("curved"), [context(PROBLEM, c) for c in (wide_hook, arc, flat)])
    assert j.truth is None and "wider without being an arc" in j.reason


def test_the_arm_goal_is_named_by_the_object_under_the_hand():
    """On the desk the hand ends 12 cm above the books, with the lamp's shade about as near: the
    books are what a person names; with nothing under the hand and the two as near, neither."""
    problem = vlmplan.scenes.problem("panda_desk/laptop_to_book")
    d = dict(problem.goal_distances())
    assert abs(d["lamp"] - d["book"]) < GOAL_CLEAR  # nearest-object naming could pick either
    assert goal_landmark(problem) == "book"
    scene = problem.scene
    moved = vlmplan.Scene(
        scene.name,
        scene.bounds,
        [
            dataclasses.replace(o, center=(o.center[0], o.center[1] - 0.12, o.center[2])) if o.id == "book" else o
            for o in scene.objects
        ],
    )
    off = dataclasses.replace(problem, scene=moved)  # the books 12 cm aside: no longer under the hand
    assert min(off.goal_distances(), key=lambda x: x[1])[0] == "book"
    assert goal_landmark(off) == GOAL_MARKER


def test_an_object_no_one_can_see_is_never_named():
    """An item naming an object the images do not show (behind another object, under the robot or
    the legend) cannot be answered by looking (arm_0360_2: the mug hidden behind the lamp, its tag
    drawn on the lamp)."""
    scene = vlmplan.Scene(
        "room",
        ((0.0, 0.0), (12.0, 8.0)),
        [
            vlmplan.Cylinder("lamp", center=(6.0, 4.0, 0.8), radius=0.3, height=1.6),
            vlmplan.Box("coin", center=(6.0, 4.0, 0.5), size=(0.1, 0.1, 0.05)),  # inside the lamp
            vlmplan.Box("crate", center=(3.0, 6.0, 0.4), size=(0.6, 0.6, 0.8)),
        ],
    )
    problem = vlmplan.NavigationProblem(scene, start=(1.0, 4.0), goal=(11.0, 4.0), robot_radius=0.2)
    cands = [_cand(0, _bulge(1.5)), _cand(1, _bulge(-1.5))]
    judged = [(Preference("away_from", ("lamp",)), Judgement(0, 1.0, (1.0, 0.0)))]
    s = plan_showing(problem, cands, judged, layouts=["single", "single_top"], size=(320, 240), tag_mode="all", seed=0)
    for lay in ("single", "single_top"):
        assert s.objects[lay]["coin"] == 0.0 and s.objects[lay]["lamp"] > 0.001 and s.objects[lay]["crate"] > 0.0005
    ok = Judgement(0, 1.0, (1.0, 0.0))
    assert hidden_reason(ok, s, 0.0, 0.0, named=["lamp"]) is None
    assert hidden_reason(ok, s, 0.0, 0.0, named=["coin"]).startswith("hidden: the coin shows")
    with Renderer(problem) as r:  # the coin gets no tag: it would sit on the lamp
        flat = r.render(cands, "single_top", camera=s.cameras["single_top"], order=s.order, tags=("coin",))[0]
        bare = r.render(cands, "single_top", camera=s.cameras["single_top"], order=s.order, tags=())[0]
        lamp = r.render(cands, "single_top", camera=s.cameras["single_top"], order=s.order, tags=("lamp",))[0]
    assert np.array_equal(np.asarray(flat), np.asarray(bare)) and not np.array_equal(np.asarray(lamp), np.asarray(bare))


def test_the_kept_draw_order_is_the_best_of_every_order_tried_in_full():
    """plan_showing stops measuring an order once it cannot beat the best so far; what it keeps
    (order, visibility, objects) is what measuring every layout of every tried order keeps."""
    from vlmplan.dataset.showing import ORDER_TRIES

    problem = vlmplan.scenes.problem("panda_tabletop/left_to_right")
    judged = [(Preference("away_from", ("mug",)), Judgement(0, 1.0, (1.0,) * 6))]
    lays = ["single", "single_top"]
    several = 0
    for seed in range(6):
        shown = vlmplan.cluster(vlmplan.sample(problem, 50, seed=seed), k=6, seed=seed).candidates
        s = plan_showing(problem, shown, judged, layouts=lays, size=(640, 480), tag_mode="named", seed=seed)
        rng = np.random.default_rng(seed)
        tried = []
        with Renderer(problem) as r:
            for _ in range(ORDER_TRIES):
                order = tuple(int(i) for i in rng.permutation(len(shown)))
                full = {lay: r.measure(shown, lay, camera=s.cameras[lay], order=order, tags=s.tags) for lay in lays}
                worst = min(min(f) for f, _ in full.values())
                tried.append((worst, order, full))
                if worst >= MIN_TRUTH_VISIBLE:
                    break
        best = tried[0]
        for t in tried[1:]:
            if t[0] > best[0]:
                best = t
        assert s.order == best[1], seed
        assert s.visibility == {lay: tuple(f) for lay, (f, _) in best[2].items()}, seed
        assert s.objects == {lay: o for lay, (_, o) in best[2].items()}, seed
        several += len(tried) > 1
    assert several >= 2  # the early stop had orders to skip
