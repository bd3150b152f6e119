"""vlmplan.sample(): the candidate API, validity (re-checked by Rust and by PyBullet), determinism,
limits, Ctrl-C and the shapes of the three PRM costs."""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import vlmplan
from conftest import HUGE_LIMITS, REPO_ROOT, unreachable_problem
from vlmplan import NavigationProblem, Scene
from vlmplan.sim import PyBulletWorld, path_collisions_arm, path_collisions_disc

#: PyBullet re-check of navigation paths: a sample every centimetre.
NAV_PB_RESOLUTION = 0.01
#: PyBullet re-check of arm paths: forgive this much penetration (metres). sim.py adds back the
#: 1 mm margin Bullet keeps around the URDF link hulls; tests/test_sim.py checks that compensation
#: to 1e-4 m, so anything up to 1e-4 is indistinguishable from touching. The planner certifies
#: every motion free of the exact hulls along its whole length, so a real miss would show up as a
#: penetration of the hulls, not as a reading within this tolerance.
ARM_PB_TOLERANCE = 1e-4


def all_runs(c: vlmplan.Candidates) -> list:
    """Solved and failed runs together, in run order."""
    runs = sorted([*c.candidates, *c.failed], key=lambda r: r.index)
    assert [r.index for r in runs] == list(range(len(runs)))
    return runs


def run_names(c: vlmplan.Candidates) -> list[str]:
    return [r.planner if r.planner == "birrt" else f"prm:{r.cost_name}" for r in all_runs(c)]


# ------------------------------------------------------------------ the API


def test_candidates_api_navigation(nav_problem, nav_candidates):
    c = nav_candidates
    assert len(c) == 50 and not c.failed
    assert list(c) == c.candidates and c[3] is c.candidates[3]
    assert len(c.paths) == 50
    assert c.wall_time > 0
    for cand, path in zip(c, c.paths):
        assert path is cand.path
        assert isinstance(path, np.ndarray) and path.dtype == np.float64
        assert path.ndim == 2 and path.shape[1] == 2 and path.shape[0] >= 2
        assert np.all(np.isfinite(path))
        assert cand.planner in ("birrt", "prm")
        assert cand.cost_name == ("length" if cand.planner == "birrt" else cand.cost_name)
        assert cand.planner == "birrt" or cand.cost_name in ("shortest", "sinusoidal", "circular")
        assert isinstance(cand.seed, int) and 0 <= cand.seed < 2**64
        assert cand.length == pytest.approx(np.linalg.norm(np.diff(path, axis=0), axis=1).sum(), rel=1e-12)
        # no path is shorter than the straight line
        assert cand.length >= np.linalg.norm(np.subtract(nav_problem.goal, nav_problem.start)) - 1e-9
        assert 0 < cand.planning_time < 10
        assert cand.iterations >= 1
        assert cand.ee_path is None and cand.ee_length is None
    # per-run seeds are distinct
    assert len({cand.seed for cand in c}) == 50
    # a sampled candidate is the frozen dataclass its constructor makes, field for field
    first = c[0]
    made = vlmplan.Candidate(*(getattr(first, f.name) for f in dataclasses.fields(first)))
    assert repr(made) == repr(first) and vars(made).keys() == vars(first).keys()
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.seed = 1  # type: ignore[misc]
    assert dataclasses.replace(first, seed=1).seed == 1 and first.seed != 1
    with pytest.raises(AttributeError, match="arm problems only"):
        c.ee_paths  # noqa: B018


def test_candidates_api_arm(arm_problem, arm_candidates):
    c = arm_candidates
    w = arm_problem.world
    assert len(c) == 50 and not c.failed
    assert len(c.ee_paths) == 50
    for cand, path, ee in zip(c, c.paths, c.ee_paths):
        assert path.dtype == np.float64 and path.shape[1] == 7 and path.shape[0] >= 2
        assert ee is cand.ee_path and ee is cand.trail
        # the trail is the tool point along the joint path densified to ARM_TRAIL_STEP (one rule,
        # the one the images draw): every waypoint's tool point is on it, in order
        dense = vlmplan.problems.densify(path, vlmplan.problems.ARM_TRAIL_STEP)
        assert np.max(np.linalg.norm(np.diff(dense, axis=0), axis=1)) <= vlmplan.problems.ARM_TRAIL_STEP + 1e-12
        assert ee.dtype == np.float64 and ee.shape == (len(dense), 3)
        expected = np.array([w.end_effector(list(q)) for q in dense])
        np.testing.assert_allclose(ee, expected, rtol=0, atol=1e-12)
        at_waypoints = np.array([w.end_effector(list(q)) for q in path])
        idx = [int(np.argmin(np.linalg.norm(ee - p, axis=1))) for p in at_waypoints]
        assert idx == sorted(idx) and idx[0] == 0 and idx[-1] == len(ee) - 1
        np.testing.assert_allclose(ee[idx], at_waypoints, rtol=0, atol=1e-12)
        assert cand.ee_length == pytest.approx(np.linalg.norm(np.diff(ee, axis=0), axis=1).sum())
        lo, hi = map(np.array, w.limits)
        assert np.all(path >= lo) and np.all(path <= hi), "waypoints must respect the joint limits"


def test_densify_is_the_segment_by_segment_rule_bit_for_bit():
    # one rule, written out here segment by segment: n = max(1, ceil(|b - a| / step)) points
    # a + (k / n)(b - a), the length's squares summed over the coordinates in order (the Rust
    # core's densify, which the planning threads use for arm trails): the same floats, bit for bit
    import math

    def one_at_a_time(path, step):
        out = [path[:1]]
        for a, b in zip(path[:-1], path[1:]):
            squares = 0.0
            for x, y in zip(a, b):
                squares += (float(x) - float(y)) * (float(x) - float(y))
            n = max(1, int(math.ceil(math.sqrt(squares) / step)))
            out.append(a + (np.arange(1, n + 1) / n)[:, None] * (b - a))
        return np.vstack(out)

    rng = np.random.default_rng(5)
    for i in range(400):
        shape = (int(rng.integers(2, 25)), [2, 3, 7][i % 3])
        path = np.cumsum(rng.normal(size=shape), axis=0) * [0.05, 0.4, 2.0][i % 3]
        if i % 4 == 0:
            path[1] = path[0]  # a zero-length segment keeps its end point
        step = [0.03, 0.01, 0.25][i % 3]
        got, want = vlmplan.problems.densify(path, step), one_at_a_time(path, step)
        assert got.shape == want.shape and got.tobytes() == want.tobytes(), i
    one = np.array([[0.5, 1.0, 2.0]])
    assert vlmplan.problems.densify(one, 0.1).tobytes() == one.tobytes()
    # a segment exactly 20 steps long (a BiRRT step of 0.6 rad at the 0.03 trail step) is cut
    # into 20 pieces or 21 depending on the order its squares are summed in: the rule fixes it
    a = np.zeros(7)
    for _ in range(200):
        u = rng.normal(size=7)
        b = a + 0.6 * u / np.linalg.norm(u)
        want = one_at_a_time(np.array([a, b]), 0.03)
        assert vlmplan.problems.densify(np.array([a, b]), 0.03).tobytes() == want.tobytes()
    with pytest.raises(vlmplan.errors.SettingsError, match="positive"):
        vlmplan.problems.densify(np.zeros((3, 2)), 0.0)
    with pytest.raises(vlmplan.errors.SettingsError, match="larger step"):
        vlmplan.problems.densify(np.array([[0.0, 0.0], [1000.0, 0.0]]), 1e-6)
    # one segment whose piece count does not fit an integer: an error, not an allocation
    with pytest.raises(vlmplan.errors.SettingsError, match="larger step"):
        vlmplan.problems.densify(np.array([[0.0, 0.0], [1e300, 0.0]]), 0.03)
    with pytest.raises(vlmplan.errors.SettingsError, match="positive finite"):
        vlmplan.problems.densify(np.zeros((1, 2)), -1.0)
    # lists are paths too
    assert vlmplan.problems.densify([[0.0, 0.0], [1.0, 0.0]], 0.5).tolist() == [[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]


def test_arm_trails_from_the_planning_threads_are_problem_trail(arm_problem, arm_candidates, nav_problem):
    from vlmplan._core import plan

    w, step = arm_problem.world, vlmplan.problems.ARM_TRAIL_STEP
    # plan(trail_step=) computes every solved run's trail on the planning threads: the same floats
    # as world.trail(path) (what problem.trail gives), whatever the thread count
    runs = ["birrt"] * 4 + ["prm:shortest", "prm:sinusoidal", "prm:circular"]
    by_threads = {}
    for threads in (1, 2):
        results = plan(
            w, list(arm_problem.start), list(arm_problem.goal), runs, seed=3, threads=threads, trail_step=step
        )
        assert all(r.status.value == "solved" for r in results)
        for r in results:
            assert r.trail is not None and r.trail.shape[1] == 3
            assert r.trail.tobytes() == w.trail(r.path, step).tobytes() == arm_problem.trail(r.path).tobytes()
        by_threads[threads] = [r.trail.tobytes() for r in results]
    assert by_threads[1] == by_threads[2]
    # sample() hands them on
    for cand in arm_candidates:
        assert cand.trail.tobytes() == arm_problem.trail(cand.path).tobytes()
    with pytest.raises(vlmplan.errors.SettingsError, match="trail step"):
        w.trail(arm_candidates[0].path, 0.0)
    with pytest.raises(vlmplan.errors.SettingsError, match="larger step"):
        w.trail(np.array([[0.0] * 7, [1e300] * 7]), step)
    with pytest.raises(vlmplan.errors.SettingsError, match="ArmWorld"):
        plan(nav_problem.world, list(nav_problem.start), list(nav_problem.goal), ["birrt"], trail_step=0.03)
    with pytest.raises(vlmplan.errors.SettingsError, match="trail step"):
        plan(w, list(arm_problem.start), list(arm_problem.goal), ["birrt"], trail_step=float("nan"))
    # without trail_step the runs carry none (the Python side computes it)
    (r,) = plan(w, list(arm_problem.start), list(arm_problem.goal), ["birrt"])
    assert r.trail is None and len(r.path) >= 2


@pytest.mark.parametrize("batch", ["nav_candidates", "arm_candidates"])
def test_default_mix_for_50(batch, request):
    names = run_names(request.getfixturevalue(batch))
    assert names[:25] == ["birrt"] * 25
    prm = names[25:]
    assert prm.count("prm:shortest") == 9 and prm.count("prm:sinusoidal") == 8 and prm.count("prm:circular") == 8
    # interleaved, so a shorter batch still sees all three costs
    assert prm[:3] == ["prm:shortest", "prm:sinusoidal", "prm:circular"]


@pytest.mark.parametrize(
    "n, planners, expected",
    [
        (4, ["birrt"], ["birrt"] * 4),
        (5, {"birrt": 3, "prm:circular": 2}, ["birrt"] * 3 + ["prm:circular"] * 2),
        (6, ["prm"], ["prm:shortest", "prm:sinusoidal", "prm:circular"] * 2),
        (4, ["birrt", "prm:sinusoidal"], ["birrt", "prm:sinusoidal"] * 2),
        (3, "prm:circular", ["prm:circular"] * 3),
        (7, None, ["birrt"] * 4 + ["prm:shortest", "prm:sinusoidal", "prm:circular"]),
        (1, None, ["birrt"]),
    ],
)
def test_planner_selection(nav_problem, n, planners, expected):
    c = vlmplan.sample(nav_problem, n=n, seed=1, planners=planners)
    assert run_names(c) == expected
    assert len(c) == n


def test_summary_mentions_counts(nav_candidates):
    s = nav_candidates.summary()
    first = s.splitlines()[0]
    assert first.startswith("50 candidates")
    for part in ("birrt 25", "prm:shortest 9", "prm:sinusoidal 8", "prm:circular 8", "0 failed runs"):
        assert part in first, (part, first)
    assert " m " in s.splitlines()[1]  # navigation lengths are metres


# ------------------------------------------------------------------ validity


def _assert_endpoints(problem, c):
    for cand in c:
        assert np.array_equal(cand.path[0], np.array(problem.start)), cand.index
        assert np.array_equal(cand.path[-1], np.array(problem.goal)), cand.index


def test_paths_start_and_end_exactly(nav_problem, nav_candidates, arm_problem, arm_candidates):
    _assert_endpoints(nav_problem, nav_candidates)
    _assert_endpoints(arm_problem, arm_candidates)


def test_navigation_paths_collision_free_rust(nav_problem, nav_candidates):
    assert nav_problem.check_resolution == 0.001
    for cand in nav_candidates:
        assert vlmplan.check_path(nav_problem, cand.path) == [], (cand.index, cand.planner, cand.cost_name)


def test_arm_paths_collision_free_rust(arm_problem, arm_candidates):
    assert arm_problem.check_resolution == pytest.approx(arm_problem.resolution / 10)
    for cand in arm_candidates:
        assert vlmplan.check_path(arm_problem, cand.path) == [], (cand.index, cand.planner, cand.cost_name)


def test_navigation_paths_collision_free_pybullet(nav_problem, nav_candidates):
    with PyBulletWorld(nav_problem.scene, nav_robot_radius=nav_problem.robot_radius) as pb:
        for cand in nav_candidates:
            assert path_collisions_disc(pb, cand.path, NAV_PB_RESOLUTION) == [], (cand.index, cand.planner)


def test_arm_paths_collision_free_pybullet(arm_problem, arm_candidates):
    w = arm_problem.world
    with PyBulletWorld(
        arm_problem.scene,
        arm_base=arm_problem.base,
        arm_base_yaw=arm_problem.base_yaw,
        finger_opening=arm_problem.finger_opening,
    ) as pb:
        for cand in arm_candidates:
            bad = path_collisions_arm(
                pb,
                cand.path,
                arm_problem.resolution / 10,
                self_pairs=w.self_collision_pairs,
                support_ids=w.support_ids,
                tolerance=ARM_PB_TOLERANCE,
            )
            assert bad == [], (cand.index, cand.planner, cand.cost_name, bad[:3])


def test_the_checkers_do_see_collisions(nav_problem, arm_problem):
    """The straight lines start -> goal cross the partition wall / sweep the arm through the box:
    both checkers must flag them, or the validity tests above prove nothing."""
    nav_line = np.array([nav_problem.start, nav_problem.goal])
    assert vlmplan.check_path(nav_problem, nav_line)
    with PyBulletWorld(nav_problem.scene, nav_robot_radius=nav_problem.robot_radius) as pb:
        hits = path_collisions_disc(pb, nav_line, NAV_PB_RESOLUTION)
        assert any("wall" in name for _, names in hits for name in names)
    arm_line = np.array([arm_problem.start, arm_problem.goal])
    assert vlmplan.check_path(arm_problem, arm_line)
    w = arm_problem.world
    with PyBulletWorld(arm_problem.scene, arm_base=arm_problem.base) as pb:
        hits = path_collisions_arm(
            pb, arm_line, 0.02, self_pairs=w.self_collision_pairs, support_ids=w.support_ids, tolerance=ARM_PB_TOLERANCE
        )
        assert any("box" in names for _, names in hits)


# ------------------------------------------------------------------ determinism


@pytest.mark.parametrize("which", ["nav", "arm"])
def test_same_seed_same_paths_whatever_threads(which, nav_problem, arm_problem):
    problem = nav_problem if which == "nav" else arm_problem
    n = 12 if which == "nav" else 8
    a = vlmplan.sample(problem, n=n, seed=7, threads=1)
    b = vlmplan.sample(problem, n=n, seed=7, threads=2)
    again = vlmplan.sample(problem, n=n, seed=7, threads=2)
    assert len(a) == len(b) == len(again) == n
    for x, y, z in zip(a, b, again):
        assert (x.planner, x.cost_name, x.seed) == (y.planner, y.cost_name, y.seed) == (z.planner, z.cost_name, z.seed)
        assert np.array_equal(x.path, y.path) and np.array_equal(x.path, z.path), x.index
    other = vlmplan.sample(problem, n=n, seed=8, threads=2)
    assert [c.seed for c in other] != [c.seed for c in a]
    differ = sum(not (x.path.shape == y.path.shape and np.array_equal(x.path, y.path)) for x, y in zip(a, other))
    assert differ == n, f"only {differ} of {n} paths differ between seeds 7 and 8"


# ------------------------------------------------------------------ limits


def test_unreachable_goal_stops_at_the_batch_time_limit():
    problem = unreachable_problem()
    t0 = time.perf_counter()
    c = vlmplan.sample(problem, n=4, seed=0, threads=2, time_limit=0.5, **HUGE_LIMITS)
    elapsed = time.perf_counter() - t0
    assert elapsed < 2.0, elapsed
    assert len(c) == 0 and c.paths == []
    assert len(c.failed) == 4
    assert [f.index for f in c.failed] == [0, 1, 2, 3]
    assert {f.status for f in c.failed} == {"timeout"}
    assert "0 candidates" in c.summary() and "4 failed runs" in c.summary() and "timeout" in c.summary()


def test_unreachable_goal_with_default_limits_ends():
    """Default limits (20k BiRRT iterations, 2400 PRM samples, 5 s per run): measured ~0.5 s for
    these 10 runs on 2 cores; the bound leaves room for a slow, busy machine."""
    problem = unreachable_problem()
    t0 = time.perf_counter()
    c = vlmplan.sample(problem, n=10, seed=0)
    elapsed = time.perf_counter() - t0
    assert elapsed < 20.0, elapsed
    assert len(c) == 0 and len(c.failed) == 10
    assert {f.status for f in c.failed} == {"limit_reached"}, c.summary()
    by = {f.planner: f.iterations for f in c.failed}
    assert by["birrt"] == vlmplan.NAVIGATION_SETTINGS.birrt.max_iterations


@pytest.mark.parametrize(
    "threads, beside",
    [
        (1, False),  # planned on the calling (main) thread, which checks for Ctrl-C itself
        (2, False),  # on workers the main thread waits for
        (1, True),  # another Python thread is alive: a planning thread plans, the main thread checks
    ],
)
def test_ctrl_c_interrupts_a_long_sample(threads, beside):
    code = textwrap.dedent(f"""
        import signal, sys, threading, time
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sys.path.insert(0, {str(REPO_ROOT / "tests")!r})
        import vlmplan
        from conftest import HUGE_LIMITS, unreachable_problem
        problem = unreachable_problem()
        problem.world
        if {beside}:
            threading.Thread(target=time.sleep, args=(60,), daemon=True).start()
        print("READY", flush=True)
        vlmplan.sample(problem, n=4, planners=["birrt"], threads={threads}, **HUGE_LIMITS)
        print("RETURNED", flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "READY", proc.stderr.read()
        time.sleep(1.0)
        assert proc.poll() is None, "sample() returned before the interrupt"
        proc.send_signal(signal.SIGINT)
        t0 = time.perf_counter()
        out, err = proc.communicate(timeout=10)
        elapsed = time.perf_counter() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert "KeyboardInterrupt" in err, err
    assert "RETURNED" not in out
    assert proc.returncode != 0
    assert elapsed < 3.0, f"took {elapsed:.2f} s to stop after SIGINT"


def test_planning_off_the_main_thread_never_waits_for_the_gil():
    """Only the main thread can see Ctrl-C, so a sample() on another thread makes no checks that
    would take the GIL: with the main thread holding it (a pure-Python loop, a 0.5 s switch
    interval), the runs' own times stay those of the planning."""
    code = textwrap.dedent("""
        import sys, threading
        sys.setswitchinterval(0.5)
        import vlmplan
        from vlmplan import scenes
        problem = scenes.problem("panda_tabletop/left_to_right")
        problem.world
        vlmplan.sample(problem, 2, planners=["birrt"], threads=1)
        out = {}
        def plan():
            out["c"] = vlmplan.sample(problem, 400, planners=["birrt"], threads=1, seed=1)
        t = threading.Thread(target=plan)
        t.start()
        x = 0
        while t.is_alive():  # keeps the GIL but for the switch interval's hand-overs
            x += 1
        runs = [c.planning_time for c in out["c"]]
        print(len(runs), sum(runs), max(runs))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    n, total, longest = r.stdout.split()
    assert int(n) == 400
    # 400 runs take ~0.15 s, so a check every 50 ms waiting up to 0.5 s for the GIL would show
    assert float(total) > 0.05 and float(longest) < 0.25, r.stdout


def test_time_limit_bounds_a_long_birrt_connect():
    code = textwrap.dedent("""
        import vlmplan
        from vlmplan import NavigationProblem, Scene
        p = NavigationProblem(Scene("open", ((0.0, 0.0), (10.0, 8.0)), []), start=(1.0, 4.0), goal=(9.0, 4.0))
        c = vlmplan.sample(p, n=1, planners=["birrt"], time_limit=0.5,
                           birrt={"step_size": 1e-5, "max_iterations": 100, "time_limit": 0.5})
        print("RETURNED", c.failed[0].status if c.failed else "solved", flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=4.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail("sample() with time_limit=0.5 was still running after 4 s")
    assert "RETURNED" in out, err


# ------------------------------------------------------------------ PRM cost shapes


def test_prm_costs_give_different_shapes_on_an_open_floor():
    problem = NavigationProblem(
        Scene("open", ((0.0, 0.0), (10.0, 8.0)), []), start=(1.0, 4.0), goal=(9.0, 4.0), robot_radius=0.3
    )
    k = 8
    c = vlmplan.sample(problem, n=3 * k, seed=3, planners={"prm:shortest": k, "prm:sinusoidal": k, "prm:circular": k})
    assert len(c) == 3 * k
    start, goal = np.array(problem.start), np.array(problem.goal)
    u = (goal - start) / np.linalg.norm(goal - start)
    normal = np.array([-u[1], u[0]])

    def lateral(path):  # signed offset of each waypoint from the start-goal line
        return (path - start) @ normal

    dev = {name: [] for name in ("shortest", "sinusoidal", "circular")}
    for cand in c:
        t = lateral(cand.path)
        dev[cand.cost_name].append(np.abs(t).max())
        # bounds hold with room to spare for seeds 0-7 (shortest <= 0.13 m, arch's other side <= 0.16 m,
        # wave >= 0.6 m on each side, arch >= 1.1 m); the start-goal distance is 8 m
        if cand.cost_name == "shortest":
            assert np.abs(t).max() < 0.25, t
        elif cand.cost_name == "sinusoidal":
            # a wave crosses the line: clearly on both sides
            assert t.max() > 0.3 and t.min() < -0.3, (cand.index, t.max(), t.min())
        else:
            # an arch stays on one side
            assert min(t.max(), -t.min()) < 0.25 and np.abs(t).max() > 1.0, (cand.index, t.max(), t.min())
    med = {k_: float(np.median(v)) for k_, v in dev.items()}
    assert med["circular"] > med["sinusoidal"] > med["shortest"], med
    # both arch sides and both wave phases occur over the seeds
    sides = {
        np.sign(lateral(cand.path)[np.abs(lateral(cand.path)).argmax()]) for cand in c if cand.cost_name == "circular"
    }
    assert sides == {-1.0, 1.0}
