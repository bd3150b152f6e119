"""MotionBenchMaker problems (vlmplan.mbm): the conversion follows MBM's own files, every vendored
problem's endpoints are judged alike by our world and by PyBullet, and planned paths stay valid
under PyBullet.

The data: tests/data/mbm holds MBM's YAML for problems 21-25 of each family (source-subset.tar.bz2,
unchanged) and their conversion (<family>.json.gz); benches/data/mbm holds problems 21-100, the
benchmark's set. Problems 1-20 are reserved for independent checks and appear nowhere.
"""

from __future__ import annotations

import dataclasses
import math
import tarfile
from collections import Counter

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

import vlmplan
from conftest import REPO_ROOT, TEST_DATA
from vlmplan import Box, Cylinder, Mesh, Sphere, mbm
from vlmplan.errors import SceneError
from vlmplan.sim import PyBulletWorld, path_collisions_arm

MBM_DIR = TEST_DATA / "mbm"
SOURCE = MBM_DIR / "source-subset.tar.bz2"
BENCH_DIR = REPO_ROOT / "benches" / "data" / "mbm"
SUBSET = range(21, 26)
#: As in tests/test_planning.py: below PyBullet's margin compensation error, i.e. touching.
ARM_PB_TOLERANCE = 1e-4


@pytest.fixture(scope="module")
def source() -> dict[tuple[str, int], tuple[dict, dict]]:
    """MBM's own scene and request YAML of the subset, parsed here (not by vlmplan.mbm)."""
    out: dict[str, dict] = {}
    with tarfile.open(SOURCE) as tar:
        for m in tar.getmembers():
            out[m.name] = yaml.safe_load(tar.extractfile(m).read())  # type: ignore[union-attr]
    return {
        (fam, i): (out[f"problems/{fam}_panda/scene{i:04d}.yaml"], out[f"problems/{fam}_panda/request{i:04d}.yaml"])
        for fam in mbm.FAMILIES
        for i in SUBSET
    }


@pytest.fixture(scope="module")
def vendored() -> list[mbm.MbmProblem]:
    return mbm.load(MBM_DIR)


def test_vendored_sets_hold_problems_21_to_100_only():
    names = {m.name for m in tarfile.open(SOURCE).getmembers()}
    assert len(names) == 2 * len(mbm.FAMILIES) * len(SUBSET)
    assert all(21 <= int(n[-9:-5]) <= 25 for n in names), sorted(names)[:3]
    bench = mbm.load(BENCH_DIR)
    per_family = Counter(p.family for p in bench)
    assert per_family == {fam: 80 for fam in mbm.FAMILIES}
    assert {p.index for p in bench} == set(range(21, 101))


def test_vendored_files_are_what_the_converter_makes_of_the_source(vendored):
    converted = mbm.read_source(SOURCE, indices=SUBSET)
    assert [mbm.to_dict([p]) for p in converted] == [mbm.to_dict([p]) for p in vendored]
    # the benchmark's copy of these problems is the same conversion (one fact, checked equal)
    bench = {p.name: p for p in mbm.load(BENCH_DIR, indices=SUBSET)}
    assert [mbm.to_dict([bench[p.name]]) for p in vendored] == [mbm.to_dict([p]) for p in vendored]


def _source_corners(dims, pose) -> np.ndarray:
    r = Rotation.from_quat(pose["orientation"]).as_matrix()  # scipy's order is (x, y, z, w), as ROS
    half = np.array(dims) / 2
    signs = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    return np.array(pose["position"]) + (signs * half) @ r.T


def _box_corners(b: Box) -> np.ndarray:
    signs = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    r = Rotation.from_euler("z", b.yaw).as_matrix()
    return np.array(b.center) + (signs * np.array(b.size) / 2) @ r.T


def _same_points(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> bool:
    return len(a) == len(b) and all(np.min(np.linalg.norm(b - p, axis=1)) < tol for p in a)


def test_conversion_follows_the_source_object_by_object(source, vendored):
    kinds: Counter = Counter()
    for p in vendored:
        scene, request = source[(p.family, p.index)]
        objs = scene["world"]["collision_objects"]
        ours = p.problem.scene.objects
        assert len(ours) == len(objs) == p.source["objects"], p.name
        assert [o.id for o in ours] == [co["id"] for co in objs], p.name
        for o, co in zip(ours, objs):
            prim, pose = co["primitives"][0], co["primitive_poses"][0]
            axis_z = Rotation.from_quat(pose["orientation"]).as_matrix()[:, 2]
            assert np.allclose(o.center, pose["position"], atol=1e-12), (p.name, o.id)
            if prim["type"] == "box":
                want = _source_corners(prim["dimensions"], pose)
                if abs(axis_z[2]) > 1 - 1e-9:
                    assert isinstance(o, Box), (p.name, o.id)
                    assert sorted(o.size) == pytest.approx(sorted(prim["dimensions"]))
                    assert _same_points(_box_corners(o), want), (p.name, o.id, o.yaw)
                    kinds["box"] += 1
                else:  # tilted: the hull of exactly its corners
                    assert isinstance(o, Mesh) and o.yaw == 0.0, (p.name, o.id)
                    assert _same_points(np.array(o.center) + np.array(o.vertices), want), (p.name, o.id)
                    kinds["tilted box"] += 1
            elif prim["type"] == "cylinder":
                assert abs(axis_z[2]) > 1 - 1e-9, "MBM's Panda cylinders are upright"
                assert isinstance(o, Cylinder) and (o.height, o.radius) == tuple(prim["dimensions"]), (p.name, o.id)
                kinds["cylinder"] += 1
            else:
                assert prim["type"] == "sphere" and isinstance(o, Sphere) and o.radius == prim["dimensions"][0]
                kinds["sphere"] += 1
        js = request["start_state"]["joint_state"]
        assert p.problem.start == tuple(js["position"][js["name"].index(f"panda_joint{k}")] for k in range(1, 8))
        goal = {c["joint_name"]: c["position"] for c in request["goal_constraints"][0]["joint_constraints"]}
        assert p.problem.goal == tuple(goal[f"panda_joint{k}"] for k in range(1, 8))
        # MBM's fingers (0.065 m) exceed the URDF's limit; vlmplan opens them fully (0.04 m)
        assert p.source["fingers"] == [0.065, 0.065] and p.problem.finger_opening == 0.04
        assert p.problem.base == (0.0, 0.0, 0.0) and p.problem.base_yaw == 0.0
        (x0, y0), (x1, y1) = p.problem.scene.bounds
        assert x0 < 0 < x1 and y0 < 0 < y1
    # only the box family's lid is tilted: one per problem
    assert kinds["tilted box"] == len(SUBSET), kinds
    assert kinds["box"] > 100 and kinds["cylinder"] > 50, kinds
    lids = [o.id for p in vendored for o in p.problem.scene.objects if isinstance(o, Mesh)]
    assert lids == ["side_cap"] * len(SUBSET)


def test_tilted_and_rotated_primitives():
    tilt = np.eye(4)
    tilt[:3, :3] = Rotation.from_euler("xz", [0.3, 0.5]).as_matrix()
    tilt[:3, 3] = (0.5, 0.0, 0.2)
    cyl = mbm.convert_primitive("Can1", "cylinder", [0.2, 0.05], tilt)
    assert isinstance(cyl, Mesh) and cyl.label == "can" and cyl.id == "Can1"
    verts = np.array(cyl.vertices)
    # a prism around the cylinder: its axis points lie inside, the rim reaches at least r out
    axis = tilt[:3, 2]
    radial = verts - np.outer(verts @ axis, axis)
    assert np.all(np.linalg.norm(radial, axis=1) >= 0.05 - 1e-12)
    assert np.abs(verts @ axis).max() == pytest.approx(0.1)
    # a box lying on its side (its x axis vertical) is still a Box, sizes permuted
    side = np.eye(4)
    side[:3, :3] = Rotation.from_euler("ZY", [0.4, math.pi / 2]).as_matrix()  # tipped over, then yawed
    box = mbm.convert_primitive("crate", "box", [0.1, 0.2, 0.3], side)
    assert isinstance(box, Box) and box.size[2] == pytest.approx(0.1)
    corners = _source_corners(
        [0.1, 0.2, 0.3], {"position": [0, 0, 0], "orientation": Rotation.from_matrix(side[:3, :3]).as_quat()}
    )
    assert _same_points(_box_corners(box), corners, 1e-9)
    with pytest.raises(SceneError, match="unsupported primitive type 'cone'"):
        mbm.convert_primitive("x", "cone", [1.0, 1.0], np.eye(4))


def test_the_robot_must_stand_at_the_origin(source):
    scene, _ = source[("box", 21)]
    moved = dict(
        scene,
        robot_state={
            "multi_dof_joint_state": {"transforms": [{"translation": [0.1, 0.0, 0.0], "rotation": [0, 0, 0, 1]}]}
        },
    )
    with pytest.raises(SceneError, match="virtual joint is not the identity"):
        mbm.convert_scene(moved, "moved")


def test_bad_inputs_are_one_clear_error(tmp_path):
    with pytest.raises(SceneError, match="no converted MotionBenchMaker file"):
        mbm.load(tmp_path / "missing.json.gz")
    with pytest.raises(SceneError, match="holds no converted"):
        mbm.load(tmp_path)
    (tmp_path / "box.json").write_text('{"format": "something else"}')
    with pytest.raises(SceneError, match="not a converted MotionBenchMaker file"):
        mbm.load(tmp_path / "box.json")
    with pytest.raises(SceneError, match="unknown MotionBenchMaker families"):
        mbm.load(MBM_DIR, families=["kitchen"])
    with pytest.raises(SceneError, match="has no problem 30 of family 'box'"):
        mbm.read_source(SOURCE, families=["box"], indices=[30])


def test_load_selects_and_round_trips(tmp_path, vendored):
    two = mbm.load(MBM_DIR, families=["cage", "box"], indices=[22, 24], margin=0.002)
    assert [p.name for p in two] == ["cage/0022", "cage/0024", "box/0022", "box/0024"]
    assert all(p.problem.margin == 0.002 for p in two)
    written = mbm.save(vendored, tmp_path)
    assert [f.name for f in written] == [f"{fam}.json.gz" for fam in mbm.FAMILIES]
    assert all(f.read_bytes() == (MBM_DIR / f.name).read_bytes() for f in written)


def test_goal_grasps_sit_where_mbm_put_them(vendored):
    """MBM's goals are grasps of a target (a can, or the cage's cube) at a fixed offset in the
    target's frame. With our base frame and kinematics equal to MBM's, the tool point lands at
    the same distance from the target in every problem of a family, wherever the scene was moved."""
    by_family: dict[str, list[float]] = {}
    for p in vendored:
        w = p.problem.world
        ee = np.array(w.end_effector(list(p.problem.goal)))
        d = min(np.linalg.norm(ee - np.array(o.center)) for o in p.problem.scene.objects if o.label in ("can", "cube"))
        by_family.setdefault(p.family, []).append(d)
    for fam, ds in by_family.items():
        assert max(ds) < 0.075 and max(ds) - min(ds) < 0.012, (fam, np.round(ds, 4))


def test_endpoints_ours_and_pybullet_agree(vendored):
    counts: dict[str, Counter] = {}
    for p in vendored:
        pr, w = p.problem, p.problem.world
        # no MBM object counts as the base's support here: every object meets every link, as in MBM
        assert w.support_ids == [], (p.name, w.support_ids)
        c = counts.setdefault(p.family, Counter())
        with PyBulletWorld(pr.scene, arm_base=pr.base, finger_opening=pr.finger_opening) as pb:
            for end in ("start", "goal"):
                q = list(getattr(pr, end))
                ours = w.collisions(q)
                theirs = pb.arm_collisions(q, self_pairs=w.self_collision_pairs, tolerance=ARM_PB_TOLERANCE)
                assert w.is_free(q) == (not ours), (p.name, end)
                assert sorted(ours) == sorted(theirs), (p.name, end, ours, theirs)
                c[f"{end} {'free' if not ours else 'contact'}"] += 1
                if ours:
                    c[f"{end} contact with " + ",".join(ours)] += 1
    print("\nendpoints (ours = PyBullet):", {f: dict(c) for f, c in counts.items()})
    # the cage's goal grasps a 7 cm cube: with the fingers at 4 cm instead of MBM's 6.5 cm, a
    # finger touches the cube in 4 of these 5 problems (56 of problems 21-100)
    assert counts["cage"]["goal contact with Cube1"] == 4
    assert sum(c["start contact"] + c["goal contact"] for c in counts.values()) == 4


def _plannable(problems: list[mbm.MbmProblem], k: int) -> list[vlmplan.ArmProblem]:
    """The first ``k`` problems whose endpoints are free (however near an obstacle)."""
    out = []
    for p in problems:
        pr, w = p.problem, p.problem.world
        if all(w.is_free(list(q)) for q in (pr.start, pr.goal)):
            out.append(pr)
    return out[:k]


def _clearance(pr: vlmplan.ArmProblem, q) -> float:
    return min(d for _, d in pr.world.distances(list(q)))


@pytest.mark.parametrize("family", mbm.FAMILIES)
def test_planned_paths_are_valid_under_pybullet(family, vendored):
    """Two problems per family with free endpoints (the cage's only one here has its goal 2.3 mm
    from the cube, box 21 its start 4.5 mm from a wall: both closer than the old 5 mm margin, now
    planned as they are), 4 BiRRT and 4 PRM paths each, every one returned and re-checked densely
    by PyBullet with every object against every link (MBM's meaning)."""
    problems = _plannable([p for p in vendored if p.family == family], 1 if family == "cage" else 2)
    assert problems, family
    for pr in problems:
        c = vlmplan.sample(pr, n=8, seed=0)
        assert len(c) == 8 and not c.failed, c.summary()
        assert Counter(x.planner for x in c) == {"birrt": 4, "prm": 4}
        w = pr.world
        with PyBulletWorld(pr.scene, arm_base=pr.base, finger_opening=pr.finger_opening) as pb:
            for cand in c:
                assert np.allclose(cand.path[0], pr.start) and np.allclose(cand.path[-1], pr.goal)
                bad = path_collisions_arm(
                    pb, cand.path, pr.check_resolution, self_pairs=w.self_collision_pairs, tolerance=ARM_PB_TOLERANCE
                )
                assert bad == [], (pr.scene.name, cand.index, bad[:3])


def test_near_contact_endpoints_plan_and_a_margin_names_what_is_too_close(vendored):
    """Issue 13 item 2: the cage goal 2.3 mm from the cube (free, but closer than the old 5 mm
    margin, so every run used to end limit_reached) plans the full default job; with an explicit
    5 mm margin the same goal is one clear CollisionError naming the cube and the distance."""
    cage = next(p.problem for p in vendored if p.family == "cage" and p.index == 21)
    assert cage.margin == 0.0
    assert 0.002 < _clearance(cage, cage.goal) < 0.003
    c = vlmplan.sample(cage, 50, seed=1)
    assert len(c) == 50 and not c.failed, c.summary()
    for cand in c:
        assert vlmplan.check_path(cage, cand.path) == [], (cand.index, cand.planner)
    strict = dataclasses.replace(cage, margin=0.005)
    with pytest.raises(vlmplan.errors.CollisionError, match=r"goal is 2\.\d\d mm from Cube1, closer than the 5\.0 mm"):
        vlmplan.sample(strict, 4, seed=0)
    # a margin the endpoints clear is kept along every path
    loose = dataclasses.replace(cage, margin=0.001)
    for cand in vlmplan.sample(loose, 6, seed=2):
        dense = vlmplan.problems.densify(cand.path, 0.01)
        assert min(_clearance(loose, q) for q in dense) > 0.001 - 1e-6, cand.index


def test_the_default_job_delivers_every_candidate_deterministically(vendored):
    """Issue 13 item 3: the default 50-candidate job returns 50 paths on the first plannable
    problem of every family (it used to return 3-44 as PRM runs hit their limits), the same on 1
    and on 2 threads, every path free when re-checked densely."""
    for fam in mbm.FAMILIES:
        pr = _plannable([p for p in vendored if p.family == fam], 1)[0]
        one = vlmplan.sample(pr, 50, seed=3, threads=1)
        two = vlmplan.sample(pr, 50, seed=3, threads=2)
        assert len(one) == 50 and not one.failed, (fam, one.summary())
        assert [c.seed for c in one] == [c.seed for c in two]
        for a, b in zip(one, two):
            assert np.array_equal(a.path, b.path), (fam, a.index)
            assert vlmplan.check_path(pr, a.path) == [], (fam, a.index, a.planner)
        prm = [c.path for c in one if c.planner == "prm"]
        assert len({p.tobytes() for p in prm}) == len(prm), f"{fam}: PRM runs repeat a path"
