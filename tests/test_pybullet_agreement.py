"""The Rust collision worlds agree with PyBullet (vlmplan.sim), an independent checker built from
the same Scene: the disc robot on random floor points, the Panda on random joint configurations,
and the Panda's forward kinematics."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest

import vlmplan
from vlmplan import Box, Cylinder, Mesh, NavigationProblem, Scene, Sphere
from vlmplan.scenes import PANDA_LEFT, PANDA_RIGHT
from vlmplan.sim import URDF_HULL_MARGIN, PyBulletWorld

#: Navigation points closer than this to an object's boundary are not compared (m).
NAV_BOUNDARY = 1e-3
#: Arm configurations are not compared on an object when both checkers put it this close (m).
ARM_BOUNDARY = 2e-3
#: Self-collision entries (no Rust distance API) must agree on this share of configurations.
SELF_AGREEMENT = 0.99


def _compare_nav(problem: NavigationProblem, points: np.ndarray) -> tuple[int, int, int]:
    """Returns (compared, excluded near a boundary, colliding among compared)."""
    w = problem.world
    obstacles = {o.id for o in problem.scene.objects if o.obstacle}
    compared = excluded = colliding = 0
    mismatches = []
    with PyBulletWorld(problem.scene, nav_robot_radius=problem.robot_radius) as pb:
        for q in points:
            q = [float(q[0]), float(q[1])]
            if any(abs(d) < NAV_BOUNDARY for oid, d in w.distances(q) if oid in obstacles):
                excluded += 1
                continue
            mine = sorted(w.collisions(q))
            theirs = sorted(pb.disc_collisions(q))
            if mine != theirs:
                mismatches.append((q, mine, theirs))
            compared += 1
            colliding += bool(mine)
    assert not mismatches, f"{len(mismatches)} disagreements, e.g. {mismatches[:5]}"
    return compared, excluded, colliding


def test_nav_two_room_flat_random_points():
    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    lo, hi = map(np.array, problem.world.limits)
    rng = np.random.default_rng(0)
    points = [rng.uniform(lo, hi, size=(2000, 2))]
    # and 20 points around every obstacle, so small ones (the plant, the lamp) are probed too
    for o in problem.scene.objects:
        if o.obstacle:
            reach = 0.6 + (max(o.size[:2]) / 2 if isinstance(o, Box) else o.radius)
            points.append(np.clip(np.array(o.center[:2]) + rng.uniform(-reach, reach, size=(20, 2)), lo, hi))
    points = np.vstack(points)
    compared, excluded, colliding = _compare_nav(problem, points)
    assert excluded < 0.01 * len(points), excluded
    assert colliding > 300, colliding  # a comparison that never sees a collision proves little


def test_nav_every_shape_yawed_random_points():
    scene = Scene(
        "shapes",
        ((0.0, 0.0), (8.0, 6.0)),
        [
            Box("crate", (2.0, 2.0, 0.4), size=(1.2, 0.6, 0.8), yaw=0.7),
            Box("shelf", (6.0, 1.5, 1.0), size=(0.4, 1.6, 2.0), yaw=-1.2),
            Cylinder("column", (4.0, 4.5, 1.0), radius=0.3, height=2.0),
            Sphere("ball", (6.5, 4.5, 0.25), radius=0.25),
            Mesh(
                "rock",
                (2.0, 4.5, 0.2),
                yaw=0.4,
                vertices=[(-0.4, -0.3, -0.2), (0.5, -0.2, -0.2), (0.1, 0.45, -0.2), (0.0, 0.0, 0.3), (-0.3, 0.2, 0.1)],
            ),
            Box("rug", (4.0, 2.0, 0.005), size=(2.0, 1.0, 0.01), obstacle=False),
        ],
    )
    problem = NavigationProblem(scene, start=(0.5, 0.5), goal=(7.5, 5.5), robot_radius=0.25)
    lo, hi = map(np.array, problem.world.limits)
    points = np.random.default_rng(1).uniform(lo, hi, size=(2000, 2))
    compared, excluded, colliding = _compare_nav(problem, points)
    assert excluded < 0.01 * len(points), excluded
    assert colliding > 200, colliding


# ------------------------------------------------------------------ arm


def _pair_distance(pb: PyBulletWorld, a: str, b: str) -> float:
    """True (margin-compensated) distance between two arm links in PyBullet at the current q."""
    index = {name: i for i, name in pb.link_names().items()}
    pts = pybullet.getClosestPoints(
        pb.arm, pb.arm, distance=0.05, linkIndexA=index[a], linkIndexB=index[b], physicsClientId=pb.client
    )
    return min((p[8] + 2 * URDF_HULL_MARGIN for p in pts), default=np.inf)


def _arm_configurations(world, rng) -> np.ndarray:
    lo, hi = map(np.array, world.limits)
    uniform = rng.uniform(lo, hi, size=(2000, 7))
    # plus configurations around the tabletop problem's reach over the box, where the hand meets
    # the objects on the table rather than the table itself
    centres = np.array([PANDA_LEFT, PANDA_RIGHT, np.add(PANDA_LEFT, PANDA_RIGHT) / 2])
    near = np.clip(centres[rng.integers(0, 3, 500)] + rng.normal(0.0, 0.35, size=(500, 7)), lo, hi)
    return np.vstack([uniform, near])


def test_arm_collisions_agree_on_random_configurations(arm_problem):
    w = arm_problem.world
    rng = np.random.default_rng(2)
    configs = _arm_configurations(w, rng)
    object_mismatch, excluded, self_disagree = [], 0, []
    stats = {"any": 0, "objects": 0, "self": 0, "small objects": 0}
    with PyBulletWorld(
        arm_problem.scene,
        arm_base=arm_problem.base,
        arm_base_yaw=arm_problem.base_yaw,
        finger_opening=arm_problem.finger_opening,
    ) as pb:
        for q in configs:
            q = [float(v) for v in q]
            mine = set(w.collisions(q))
            theirs = set(pb.arm_collisions(q, self_pairs=w.self_collision_pairs, support_ids=w.support_ids))
            stats["any"] += bool(mine)
            stats["objects"] += any(not h.startswith("self:") for h in mine)
            stats["self"] += any(h.startswith("self:") for h in mine)
            stats["small objects"] += bool(mine - {"table"} - {h for h in mine if h.startswith("self:")})
            obj_diff = {h for h in mine ^ theirs if not h.startswith("self:")}
            if obj_diff:
                rust_d = dict(w.distances(q))
                pb_d = pb.arm_distances(q, support_ids=w.support_ids, max_distance=0.05)
                if all(rust_d[o] < ARM_BOUNDARY and abs(pb_d.get(o, np.inf)) < ARM_BOUNDARY for o in obj_diff):
                    excluded += 1
                else:
                    object_mismatch.append(
                        (q, sorted(mine), sorted(theirs), {o: (rust_d[o], pb_d.get(o)) for o in obj_diff})
                    )
            self_diff = {h for h in mine ^ theirs if h.startswith("self:")}
            if self_diff:
                pb.set_arm(q)
                gaps = {h: _pair_distance(pb, *h[len("self:") :].split("|")) for h in self_diff}
                self_disagree.append((q, sorted(mine), sorted(theirs), gaps))
    print(
        f"\narm agreement over {len(configs)} configurations: {stats}; {excluded} excluded near a boundary; "
        f"{len(self_disagree)} self-collision disagreements"
    )
    for q, mine, theirs, gaps in self_disagree:
        print(
            f"  self disagreement at q={np.round(q, 4).tolist()}: rust {mine} pybullet {theirs} "
            f"pybullet pair distances {gaps}"
        )
    assert not object_mismatch, f"{len(object_mismatch)} object disagreements, e.g. {object_mismatch[:3]}"
    assert excluded <= 0.02 * len(configs), excluded
    assert len(self_disagree) <= (1 - SELF_AGREEMENT) * len(configs), self_disagree
    # every self disagreement is a grazing contact, not a different hull
    for _, _, _, gaps in self_disagree:
        assert all(abs(g) < ARM_BOUNDARY for g in gaps.values()), gaps
    # the sample must exercise all three kinds of verdict
    assert stats["objects"] >= 100 and stats["self"] >= 100 and stats["small objects"] >= 30, stats
    assert len(configs) - stats["any"] >= 200, stats


def test_arm_frames_and_end_effector_agree(arm_problem):
    w = arm_problem.world
    configs = np.random.default_rng(3).uniform(*map(np.array, w.limits), size=(200, 7))
    with PyBulletWorld(arm_problem.scene, arm_base=arm_problem.base) as pb:
        for q in configs:
            q = [float(v) for v in q]
            mine, theirs = w.link_frames(q), pb.link_world_frames(q)
            assert list(mine) == list(theirs)
            for name in mine:
                assert mine[name].shape == (4, 4)
                np.testing.assert_allclose(mine[name], theirs[name], rtol=0, atol=1e-6, err_msg=name)
            np.testing.assert_allclose(w.end_effector(q), pb.end_effector(q), rtol=0, atol=1e-6)
            np.testing.assert_allclose(mine["panda_grasptarget"][:3, 3], w.end_effector(q), rtol=0, atol=1e-12)


@pytest.mark.parametrize("base, yaw, fingers", [((0.3, -0.2, 0.75), 0.9, 0.02), ((-1.0, 2.0, 0.0), -2.5, 0.04)])
def test_arm_frames_agree_with_a_moved_base_and_open_fingers(base, yaw, fingers):
    problem = vlmplan.ArmProblem(
        vlmplan.scenes.load("panda_tabletop"),
        base=base,
        base_yaw=yaw,
        finger_opening=fingers,
        start=PANDA_LEFT,
        goal=PANDA_RIGHT,
    )
    w = problem.world
    configs = np.random.default_rng(4).uniform(*map(np.array, w.limits), size=(50, 7))
    with PyBulletWorld(problem.scene, arm_base=base, arm_base_yaw=yaw, finger_opening=fingers) as pb:
        for q in configs:
            q = [float(v) for v in q]
            mine, theirs = w.link_frames(q), pb.link_world_frames(q)
            for name in mine:
                np.testing.assert_allclose(mine[name], theirs[name], rtol=0, atol=1e-6, err_msg=name)
            np.testing.assert_allclose(w.end_effector(q), pb.end_effector(q), rtol=0, atol=1e-6)


def test_arm_self_collision_pairs_are_pybullet_link_pairs(arm_problem):
    """The Rust pair list is a subset of PyBullet's non-adjacent pairs (it also drops pairs that can
    never touch), so checking PyBullet on the Rust list compares like with like."""
    with PyBulletWorld(arm_problem.scene, arm_base=arm_problem.base) as pb:
        pb_pairs = {frozenset(p) for p in pb.non_adjacent_link_pairs()}
        rust_pairs = [frozenset(p) for p in arm_problem.world.self_collision_pairs]
    assert rust_pairs and len(set(rust_pairs)) == len(rust_pairs)
    assert set(rust_pairs) <= pb_pairs


NAV_SCENES = [n for n in vlmplan.scenes.names() if not n.startswith("panda_")]
ARM_SCENES = [n for n in vlmplan.scenes.names() if n.startswith("panda_")]


def _first_problem(scene: str):
    return vlmplan.scenes.problem(next(p for p in vlmplan.scenes.problem_names() if p.startswith(scene + "/")))


@pytest.mark.parametrize("scene", NAV_SCENES)
def test_every_home_agrees_with_pybullet(scene):
    problem = _first_problem(scene)
    lo, hi = map(np.array, problem.world.limits)
    points = np.random.default_rng(3).uniform(lo, hi, size=(600, 2))
    compared, excluded, colliding = _compare_nav(problem, points)
    assert excluded < 0.02 * len(points) and colliding > 30, (excluded, colliding)


@pytest.mark.parametrize("scene", ARM_SCENES)
def test_every_table_agrees_with_pybullet_on_objects(scene):
    problem = _first_problem(scene)
    w = problem.world
    configs = _arm_configurations(w, np.random.default_rng(4))[:300]
    mismatches, hits = [], 0
    with PyBulletWorld(
        problem.scene, arm_base=problem.base, arm_base_yaw=problem.base_yaw, finger_opening=problem.finger_opening
    ) as pb:
        for q in configs:
            q = [float(v) for v in q]
            mine = {h for h in w.collisions(q) if not h.startswith("self:")}
            theirs = {h for h in pb.arm_collisions(q, support_ids=w.support_ids) if not h.startswith("self:")}
            hits += bool(mine - {"table"})
            if mine != theirs:
                rust_d = dict(w.distances(q))
                if not all(rust_d[o] < ARM_BOUNDARY for o in mine ^ theirs):
                    mismatches.append((q, sorted(mine), sorted(theirs)))
    assert not mismatches, mismatches[:3]
    assert hits >= 10, hits  # the sample reaches the objects on the table
