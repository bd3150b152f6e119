"""Every bad input gets a vlmplan exception of the right class whose message names the problem;
nothing reaches the user as a Rust panic."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vlmplan
from vlmplan import (
    ArmProblem,
    CollisionError,
    InvalidProblemError,
    NavigationProblem,
    RobotModelError,
    SceneError,
    SettingsError,
    VlmplanError,
    _core,
    scenes,
)
from vlmplan.scenes import PANDA_LEFT, PANDA_RIGHT, TABLETOP_BASE

#: The middle of the tabletop problem: the straight joint-space line from left to right passes
#: through the box, and halfway the hand is inside it.
ARM_IN_BOX = tuple((a + b) / 2 for a, b in zip(PANDA_LEFT, PANDA_RIGHT))
#: Found by sampling ArmWorld.collisions: only the self pair link2 / link5 touches.
ARM_SELF_COLLIDING = (2.21, -1.76, 1.23, -3.14, 0.02, 1.62, -1.76)


def nav(**kw) -> NavigationProblem:
    args = {"start": (1.0, 3.6), "goal": (8.5, 5.0), "robot_radius": 0.3, **kw}
    return NavigationProblem(scenes.load("two_room_flat"), **args)


def arm(**kw) -> ArmProblem:
    args = {"base": TABLETOP_BASE, "start": PANDA_LEFT, "goal": PANDA_RIGHT, **kw}
    return ArmProblem(scenes.load("panda_tabletop"), **args)


def test_exception_tree():
    for cls in (SceneError, RobotModelError, InvalidProblemError, CollisionError, SettingsError):
        assert issubclass(cls, VlmplanError) and issubclass(cls, ValueError), cls
    assert issubclass(CollisionError, InvalidProblemError)
    assert vlmplan.errors.VlmplanError is VlmplanError


# ------------------------------------------------------------------ navigation start / goal


@pytest.mark.parametrize(
    "which, point, objects",
    [
        ("start", (3.0, 3.0), ["table"]),
        ("goal", (8.7, 6.6), ["bed"]),
        ("start", (3.0, 2.55), ["table", "chair_1"]),  # between the table and the first chair
        ("goal", (5.5, 3.0), ["wall_2"]),  # in the partition wall
    ],
)
def test_nav_endpoint_in_collision_names_the_object(which, point, objects):
    p = nav(**{which: point})
    with pytest.raises(CollisionError) as e:
        vlmplan.sample(p, n=2)
    msg = str(e.value)
    assert msg.startswith(which) and "collision" in msg, msg
    for obj in objects:
        assert obj in msg, (obj, msg)


def test_nav_non_obstacles_do_not_block_the_start():
    # standing on the rug is fine
    c = vlmplan.sample(nav(start=(7.8, 3.0)), n=1)
    assert len(c) == 1


@pytest.mark.parametrize(
    "which, point, index, value",
    [
        ("start", (0.1, 3.0), 0, "0.1"),  # the disc would leave the floor on the left
        ("start", (11.0, 3.0), 0, "11"),
        ("goal", (5.0, 7.9), 1, "7.9"),
        ("goal", (5.0, -2.0), 1, "-2"),
    ],
)
def test_nav_outside_bounds(which, point, index, value):
    with pytest.raises(InvalidProblemError) as e:
        vlmplan.sample(nav(**{which: point}), n=2)
    assert not isinstance(e.value, CollisionError)
    msg = str(e.value)
    assert msg.startswith(which) and "outside the allowed range" in msg, msg
    assert f"coordinate {index} is {value}" in msg, msg
    # the allowed range is the floor shrunk by the robot radius
    assert ("[0.3, 9.7]" if index == 0 else "[0.3, 7.7]") in msg, msg
    assert "radius 0.3" in msg, msg


@pytest.mark.parametrize("which", ["start", "goal"])
def test_nav_wrong_dimension(which):
    with pytest.raises(InvalidProblemError, match=f"{which} must have 2 coordinates, got 3"):
        nav(**{which: (1.0, 2.0, 3.0)})
    with pytest.raises(InvalidProblemError, match=f"{which} must have 2 coordinates, got 1"):
        nav(**{which: (1.0,)})


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("which", ["start", "goal"])
def test_non_finite_start_or_goal(which, bad):
    with pytest.raises(
        InvalidProblemError, match=rf"{which} contains a non-finite value \(NaN or infinity\) at index 1"
    ):
        nav(**{which: (1.0, bad)})
    with pytest.raises(InvalidProblemError, match=rf"{which} contains a non-finite value.*index 3"):
        arm(**{which: (0.0, 0.0, 0.0, bad, 0.0, 2.0, 0.0)})


def test_not_numbers():
    with pytest.raises(InvalidProblemError, match="start must be a sequence of numbers"):
        nav(start=("left", "door"))


def test_core_plan_checks_dimension_itself(nav_problem):
    """The binding re-validates what the Python layer already checked (the _core API is public)."""
    w = nav_problem.world
    with pytest.raises(InvalidProblemError, match="start has 3 coordinates but the robot has 2"):
        _core.plan(w, [1.0, 3.6, 0.0], [8.5, 5.0], ["birrt"])
    with pytest.raises(InvalidProblemError, match="goal contains a non-finite value"):
        _core.plan(w, [1.0, 3.6], [8.5, math.nan], ["birrt"])
    with pytest.raises(SettingsError, match="world must be"):
        _core.plan(object(), [1.0, 3.6], [8.5, 5.0], ["birrt"])


# ------------------------------------------------------------------ settings


@pytest.mark.parametrize(
    "n, needle",
    [
        (0, "n must be at least 1, got 0"),
        (-3, "at least 1"),
        (2.5, "n must be an integer, got 2.5"),
        ("3", "n must be an integer"),
        (True, "n must be an integer"),
        (None, "n must be an integer"),
    ],
)
def test_bad_n(nav_problem, n, needle):
    with pytest.raises(SettingsError, match=needle):
        vlmplan.sample(nav_problem, n=n)


def test_unknown_planner_lists_the_valid_ones(nav_problem):
    for planners in (["rrt*"], {"rrt*": 2}, "rrt*", ["birrt", "rrt*"]):
        with pytest.raises(SettingsError) as e:
            vlmplan.sample(nav_problem, n=2, planners=planners)
        msg = str(e.value)
        assert "'rrt*'" in msg, msg
        for valid in ("birrt", "prm", "prm:shortest", "prm:sinusoidal", "prm:circular"):
            assert valid in msg, (valid, msg)


def test_unknown_cost_lists_the_valid_ones(nav_problem):
    for planners in (["prm:zigzag"], {"prm:zigzag": 2}):
        with pytest.raises(SettingsError) as e:
            vlmplan.sample(nav_problem, n=2, planners=planners)
        msg = str(e.value)
        assert "prm:zigzag" in msg
        for valid in ("prm:shortest", "prm:sinusoidal", "prm:circular"):
            assert valid in msg, (valid, msg)
    # the binding's own parser says the same
    with pytest.raises(SettingsError, match=r"unknown PRM cost 'zigzag'.*shortest, sinusoidal or circular"):
        _core.plan(nav_problem.world, list(nav_problem.start), list(nav_problem.goal), ["prm:zigzag"])


def test_bad_planner_mappings(nav_problem):
    with pytest.raises(SettingsError, match="add up to 3 but n is 4"):
        vlmplan.sample(nav_problem, n=4, planners={"birrt": 2, "prm": 1})
    with pytest.raises(SettingsError, match="'birrt' must be a non-negative integer"):
        vlmplan.sample(nav_problem, n=4, planners={"birrt": -1, "prm": 5})
    with pytest.raises(SettingsError, match="at least one planner"):
        vlmplan.sample(nav_problem, n=4, planners=[])


@pytest.mark.parametrize(
    "which, overrides, needles",
    [
        ("birrt", {"stepsize": 1}, ["birrt", "stepsize", "step_size"]),
        ("prm", {"sample": 100}, ["prm", "sample", "samples", "k_neighbors"]),
        ("prm", {"step_size": 0.3}, ["prm", "step_size"]),
    ],
)
def test_unknown_setting_key(nav_problem, which, overrides, needles):
    with pytest.raises(SettingsError) as e:
        vlmplan.sample(nav_problem, n=2, **{which: overrides})
    for needle in needles:
        assert needle in str(e.value), (needle, str(e.value))


@pytest.mark.parametrize(
    "which, overrides, needle",
    [
        ("birrt", {"step_size": 0}, "birrt.step_size must be positive"),
        ("birrt", {"step_size": -0.5}, "birrt.step_size must be positive"),
        ("birrt", {"goal_bias": 1.5}, r"birrt.goal_bias must be in \[0, 1\]"),
        ("birrt", {"max_iterations": 0}, "birrt.max_iterations must be at least 1"),
        ("birrt", {"max_iterations": 2.5}, "birrt.max_iterations must be an integer"),
        ("birrt", {"time_limit": 0}, "birrt.time_limit must be positive"),
        ("birrt", {"time_limit": -1}, "birrt.time_limit must be positive"),
        ("birrt", {"time_limit": math.nan}, "birrt.time_limit must be finite"),
        ("birrt", {"time_limit": "soon"}, "birrt.time_limit must be a number"),
        ("birrt", {"smooth": "yes"}, "birrt.smooth must be True or False"),
        ("birrt", {"shortcut_iterations": -1}, r"birrt\.shortcut_iterations must be .*got -1"),
        ("prm", {"samples": 0}, "prm.samples must be at least 1"),
        ("prm", {"k_neighbors": -2}, "prm.k_neighbors must be at least 1"),
        ("prm", {"time_limit": 0}, "prm.time_limit must be positive"),
    ],
)
def test_bad_setting_values(nav_problem, which, overrides, needle):
    with pytest.raises(SettingsError, match=needle):
        vlmplan.sample(nav_problem, n=2, **{which: overrides})


@pytest.mark.parametrize("time_limit", [0, -1, -0.5, math.nan, math.inf, "1"])
def test_bad_batch_time_limit(nav_problem, time_limit):
    with pytest.raises(SettingsError, match="time_limit must be a positive number of seconds"):
        vlmplan.sample(nav_problem, n=2, time_limit=time_limit)


@pytest.mark.parametrize("threads", [0, -1, 1.5, "2", True])
def test_bad_threads(nav_problem, threads):
    with pytest.raises(SettingsError, match="threads must be a positive integer"):
        vlmplan.sample(nav_problem, n=2, threads=threads)
    with pytest.raises(SettingsError, match=r"threads must be .*1"):
        _core.plan(nav_problem.world, list(nav_problem.start), list(nav_problem.goal), ["birrt"], threads=0)


@pytest.mark.parametrize("seed", [-1, 2**64, 1.5, "0"])
def test_bad_seed(nav_problem, seed):
    with pytest.raises(SettingsError, match="seed must be an integer"):
        vlmplan.sample(nav_problem, n=2, seed=seed)


def test_robot_radius_that_does_not_fit_the_floor():
    with pytest.raises(SettingsError) as e:
        vlmplan.sample(nav(robot_radius=5.0), n=2)
    msg = str(e.value)
    assert "robot_radius 5" in msg and "does not fit the floor" in msg and "below 4.000 m" in msg, msg
    for r in (0.0, -1.0, math.nan):
        with pytest.raises(SettingsError, match="robot_radius must be positive and finite"):
            nav(robot_radius=r).world  # noqa: B018


# ------------------------------------------------------------------ arm


def test_arm_wrong_dimension():
    with pytest.raises(InvalidProblemError, match="start must have 7 coordinates, got 6"):
        arm(start=PANDA_LEFT[:6])
    with pytest.raises(InvalidProblemError, match="goal must have 7 coordinates, got 8"):
        arm(goal=PANDA_RIGHT + (0.0,))
    with pytest.raises(InvalidProblemError, match="base must have 3 coordinates"):
        arm(base=(0.0, 0.0))


@pytest.mark.parametrize("which, index, value", [("start", 0, 3.0), ("goal", 3, 0.5), ("start", 5, -0.5)])
def test_arm_outside_joint_limits(arm_problem, which, index, value):
    q = list(PANDA_LEFT)
    q[index] = value
    lo, hi = arm_problem.world.limits
    with pytest.raises(InvalidProblemError) as e:
        vlmplan.sample(arm(**{which: tuple(q)}), n=2)
    msg = str(e.value)
    assert msg.startswith(which) and f"coordinate {index} is {value:g}" in msg, msg
    assert f"allowed [{lo[index]:g}, {hi[index]:g}]" in msg and "joint limits" in msg, msg


def test_arm_start_reaching_into_the_box(arm_problem):
    assert arm_problem.world.collisions(list(ARM_IN_BOX)) == ["box"]  # precondition
    with pytest.raises(CollisionError) as e:
        vlmplan.sample(arm(start=ARM_IN_BOX), n=2)
    assert str(e.value) == "start is in collision with box; move it clear of that object"
    with pytest.raises(CollisionError, match="goal is in collision with box"):
        vlmplan.sample(arm(goal=ARM_IN_BOX), n=2)


def test_arm_goal_in_self_collision(arm_problem):
    hits = arm_problem.world.collisions(list(ARM_SELF_COLLIDING))
    assert hits and all(h.startswith("self:") for h in hits)  # precondition
    with pytest.raises(CollisionError) as e:
        vlmplan.sample(arm(goal=ARM_SELF_COLLIDING), n=2)
    assert "goal is in collision with self:panda_link2|panda_link5" in str(e.value)


@pytest.mark.parametrize(
    "kw, cls, needle",
    [
        ({"robot": "ur5"}, RobotModelError, "unknown robot 'ur5'; the built-in arm is 'panda'"),
        ({"finger_opening": 0.05}, InvalidProblemError, r"finger_opening must be in \[0, 0.04\]"),
        ({"resolution": 0.0}, SettingsError, "resolution must be positive"),
        ({"resolution": math.nan}, SettingsError, "resolution must be positive"),
        ({"margin": -0.01}, SettingsError, "margin must be >= 0"),
    ],
)
def test_bad_arm_problem_fields(kw, cls, needle):
    with pytest.raises(cls, match=needle):
        arm(**kw)


def test_bad_urdf_path():
    with pytest.raises(RobotModelError):
        _core.ArmWorld(scenes.load("panda_tabletop").core_objects(), "/nonexistent/panda.urdf", [0.0, 0.0, 0.75])


# ------------------------------------------------------------------ no panics from the worlds


def _expect_vlmplan_error(fn, cls=VlmplanError, match=None):
    """``fn()`` must raise ``cls`` (a VlmplanError) whose message contains ``match``. Anything else,
    notably pyo3's PanicException (a BaseException, so ``pytest.raises(Exception)`` would miss it),
    fails the test with its type named."""
    try:
        fn()
    except VlmplanError as e:
        assert isinstance(e, cls), (type(e).__name__, str(e))
        if match is not None:
            assert match in str(e), (match, str(e))
        return e
    except BaseException as e:  # noqa: BLE001 - PanicException derives from BaseException
        pytest.fail(f"expected a {cls.__name__}, got {type(e).__module__}.{type(e).__name__}: {e}")
    pytest.fail("no error raised")


@pytest.mark.parametrize("which", ["nav", "arm"])
def test_check_path_bad_arrays(which, nav_problem, arm_problem):
    p = nav_problem if which == "nav" else arm_problem
    w, dof = p.world, p.world.dof
    ok = np.array([p.start, p.goal])
    _expect_vlmplan_error(lambda: w.check_path(np.zeros((0, dof)), 0.01), match="no waypoints")
    _expect_vlmplan_error(lambda: w.check_path(np.zeros((3, dof + 1)), 0.01), InvalidProblemError, "columns")
    _expect_vlmplan_error(lambda: w.check_path(np.zeros((3, dof - 1)), 0.01), InvalidProblemError, "columns")
    _expect_vlmplan_error(lambda: w.check_path(np.full((2, dof), np.nan), 0.01), InvalidProblemError, "non-finite")
    for res in (0.0, -1.0, math.nan, math.inf):
        _expect_vlmplan_error(lambda: w.check_path(ok, res), SettingsError, "resolution must be positive")
    # the public helper goes through the same checks
    _expect_vlmplan_error(lambda: vlmplan.check_path(p, np.zeros((0, dof))), match="no waypoints")
    _expect_vlmplan_error(lambda: vlmplan.check_path(p, np.zeros((2, dof + 1))), InvalidProblemError, "columns")
    # a single waypoint is a valid (trivial) path
    n, bad = w.check_path(ok[:1].copy(), 0.01)
    assert n == 1 and bad == []


@pytest.mark.parametrize("which", ["nav", "arm"])
def test_world_queries_bad_configurations(which, nav_problem, arm_problem):
    w = (nav_problem if which == "nav" else arm_problem).world
    dof = w.dof
    methods = [w.is_free, w.collisions, w.distances]
    if which == "arm":
        methods += [w.end_effector, w.link_frames]
    else:
        methods += [w.clearance]
    for m in methods:
        _expect_vlmplan_error(lambda: m([0.1] * (dof + 1)), InvalidProblemError, f"has {dof + 1} coordinates")
        _expect_vlmplan_error(lambda: m([0.1] * (dof - 1)), InvalidProblemError, f"has {dof - 1} coordinates")
        _expect_vlmplan_error(lambda: m([math.nan] * dof), InvalidProblemError, "non-finite")
        _expect_vlmplan_error(lambda: m([]), InvalidProblemError, "has 0 coordinates")
    _expect_vlmplan_error(lambda: w.is_free_motion([0.1] * dof, [0.1] * (dof + 1)), InvalidProblemError, "b has")
    if which == "arm":
        _expect_vlmplan_error(lambda: w.end_effector_path(np.zeros((0, dof))), match="no waypoints")
        _expect_vlmplan_error(lambda: w.end_effector_path(np.zeros((2, dof - 1))), InvalidProblemError, "columns")


def test_bad_core_objects_are_scene_errors():
    objs = [("a", "a", "box", [1.0, 1.0, 0.5], 0.0, [1.0, 1.0], None, True)]
    _expect_vlmplan_error(lambda: _core.NavWorld(objs, ([0, 0], [5, 5]), 0.3), SceneError, "takes 3 shape parameters")
    objs = [("a", "a", "cone", [1.0, 1.0, 0.5], 0.0, [1.0], None, True)]
    _expect_vlmplan_error(lambda: _core.NavWorld(objs, ([0, 0], [5, 5]), 0.3), SceneError, "unknown kind 'cone'")
    objs = [("m", "m", "mesh", [1.0, 1.0, 0.5], 0.0, [], None, True)]
    _expect_vlmplan_error(lambda: _core.NavWorld(objs, ([0, 0], [5, 5]), 0.3), SceneError, "needs vertices")
    _expect_vlmplan_error(lambda: _core.NavWorld([], ([0, 0], [0, 5]), 0.3), SceneError, "bounds")
    # a mesh that is flat seen from above has no footprint
    flat = [("m", "m", "mesh", [1.0, 1.0, 0.5], 0.0, [], [[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]], True)]
    _expect_vlmplan_error(lambda: _core.NavWorld(flat, ([0, 0], [5, 5]), 0.3), SceneError, "no 2-D footprint")


def test_point_distances_validates_the_point(arm_problem):
    w = arm_problem.world
    _expect_vlmplan_error(lambda: w.point_distances([math.nan, 0.0, 0.0]), InvalidProblemError)
    _expect_vlmplan_error(lambda: w.point_distances([0.0, 0.0]), InvalidProblemError)


def test_check_path_one_dimensional_array(nav_problem):
    _expect_vlmplan_error(lambda: vlmplan.check_path(nav_problem, np.zeros(4)), InvalidProblemError)
