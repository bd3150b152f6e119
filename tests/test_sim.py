"""Tests of vlmplan.sim (PyBullet world built from a Scene). Headless; needs pybullet."""

from __future__ import annotations

import math

import numpy as np
import pytest

pybullet = pytest.importorskip("pybullet")

from vlmplan.errors import InvalidProblemError, RobotModelError, SceneError, SettingsError  # noqa: E402
from vlmplan.scene import Box, Cylinder, Mesh, Scene, Sphere  # noqa: E402
from vlmplan.sim import (  # noqa: E402
    PANDA_NEUTRAL,
    URDF_HULL_MARGIN,
    PyBulletWorld,
    path_collisions_arm,
    path_collisions_disc,
)

R = 0.3  # disc radius
D = 0.01  # +-1 cm


def world(*objects, **kw):
    return PyBulletWorld(Scene("t", ((-10.0, -10.0), (10.0, 10.0)), list(objects)), **kw)


def rot(yaw, x, y):
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x - s * y, s * x + c * y


# ------------------------------------------------------------------ disc vs footprints


def test_disc_next_to_box():
    with world(Box("box", (1.0, 2.0, 0.5), size=(2.0, 1.0, 1.0)), nav_robot_radius=R) as w:
        edge = 1.0 + 1.0 + R  # disc centre x when touching the +x face
        assert w.disc_collisions((edge - D, 2.0)) == ["box"]
        assert w.disc_collisions((edge + D, 2.0)) == []
        # the +y face, 0.5 from the centre
        assert w.disc_collisions((1.0, 2.0 + 0.5 + R - D)) == ["box"]
        assert w.disc_collisions((1.0, 2.0 + 0.5 + R + D)) == []
        # at a corner the footprint is rounded by the disc: diagonal distance counts
        cx, cy = 2.0, 2.5
        u = 1 / math.sqrt(2)
        assert w.disc_collisions((cx + (R - D) * u, cy + (R - D) * u)) == ["box"]
        assert w.disc_collisions((cx + (R + D) * u, cy + (R + D) * u)) == []
        # a radius other than the default builds another probe
        assert w.disc_collisions((edge + D, 2.0), radius=R + 2 * D) == ["box"]


def test_disc_tolerance_sign():
    with world(Box("box", (0.0, 0.0, 0.5), size=(2.0, 2.0, 1.0)), nav_robot_radius=R) as w:
        x = 1.0 + R - 0.004  # 4 mm overlap
        assert w.disc_collisions((x, 0.0)) == ["box"]
        assert w.disc_collisions((x, 0.0), tolerance=0.005) == []  # forgive 5 mm penetration
        x = 1.0 + R + 0.004  # 4 mm clearance
        assert w.disc_collisions((x, 0.0)) == []
        assert w.disc_collisions((x, 0.0), tolerance=-0.005) == ["box"]  # demand 5 mm clearance


def test_disc_yawed_box():
    yaw = 0.7
    c = (3.0, -1.0, 0.4)
    with world(Box("crate", c, size=(1.2, 0.6, 0.8), yaw=yaw), nav_robot_radius=R) as w:
        for lx, ly in ((0.6, 0.0), (0.0, 0.3), (-0.6, 0.1), (0.2, -0.3)):
            n = (1.0, 0.0) if abs(lx) == 0.6 else (0.0, 1.0)
            sgn = math.copysign(1.0, lx if abs(lx) == 0.6 else ly)
            for off, want in ((R - D, ["crate"]), (R + D, [])):
                px, py = lx + sgn * n[0] * off, ly + sgn * n[1] * off
                wx, wy = rot(yaw, px, py)
                assert w.disc_collisions((c[0] + wx, c[1] + wy)) == want, (lx, ly, off)
        # just above the yawed box's corner: a hit for the yawed box, not for an unrotated one
        kx, ky = rot(yaw, 0.6, 0.3)
        probe = (c[0] + kx, c[1] + ky + R - D)
        assert w.disc_collisions(probe) == ["crate"]
    with world(Box("crate", c, size=(1.2, 0.6, 0.8)), nav_robot_radius=R) as w0:
        assert w0.disc_collisions(probe) == []


def test_disc_cylinder_and_sphere():
    with world(
        Cylinder("bin", (0.0, 0.0, 0.4), radius=0.25, height=0.8),
        Sphere("ball", (5.0, 0.0, 1.5), radius=0.4),
        nav_robot_radius=R,
    ) as w:
        for ang in (0.0, 1.0, 2.5, 4.0):
            u = (math.cos(ang), math.sin(ang))
            assert w.disc_collisions(((0.25 + R - D) * u[0], (0.25 + R - D) * u[1])) == ["bin"]
            assert w.disc_collisions(((0.25 + R + D) * u[0], (0.25 + R + D) * u[1])) == []
            # a ball floating at 1.5 m still blocks by its footprint
            assert w.disc_collisions((5.0 + (0.4 + R - D) * u[0], (0.4 + R - D) * u[1])) == ["ball"]
            assert w.disc_collisions((5.0 + (0.4 + R + D) * u[0], (0.4 + R + D) * u[1])) == []


def test_disc_mesh_hull_footprint():
    # an upside-down pyramid: a point on the floor, a 1 x 1 square at z = 1. The footprint is the
    # square, although the bottom is a point (whole vertical extent counts).
    verts = [
        (0.0, 0.0, -0.5),
        (0.5, 0.5, 0.5),
        (-0.5, 0.5, 0.5),
        (-0.5, -0.5, 0.5),
        (0.5, -0.5, 0.5),
        (0.1, 0.1, 0.0),
    ]  # an interior point: the hull ignores it
    yaw = 0.4
    c = (-3.0, 4.0, 0.5)
    with world(Mesh("vase", c, vertices=verts, yaw=yaw), nav_robot_radius=R) as w:
        for off, want in ((R - D, ["vase"]), (R + D, [])):
            wx, wy = rot(yaw, 0.5 + off, 0.2)
            assert w.disc_collisions((c[0] + wx, c[1] + wy)) == want
            wx, wy = rot(yaw, -0.1, -0.5 - off)
            assert w.disc_collisions((c[0] + wx, c[1] + wy)) == want


def test_disc_mesh_triangle_prism_edge():
    # footprint triangle (0,0) (1,0) (0,1): approach the hypotenuse x + y = 1
    verts = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (0, 1, 1)]
    with world(Mesh("wedge", (0.0, 0.0, 0.0), vertices=verts), nav_robot_radius=R) as w:
        u = 1 / math.sqrt(2)
        for off, want in ((R - D, ["wedge"]), (R + D, [])):
            assert w.disc_collisions((0.5 + off * u, 0.5 + off * u)) == want


def test_disc_geometry_is_exact_to_a_fraction_of_a_millimetre():
    """Scene bodies carry no collision margin: a box corner is sharp and a hull is not inflated
    (Bullet's default 1 mm margin would round the corner by 0.4 mm and inflate the hull by 1 mm)."""
    e = 0.0003
    cube = [(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
    with world(
        Box("box", (0.0, 0.0, 0.5), size=(1.0, 1.0, 1.0)),
        Mesh("cube", (5.0, 0.0, 0.5), vertices=cube),
        nav_robot_radius=R,
    ) as w:
        u = 1 / math.sqrt(2)
        assert w.disc_collisions((0.5 + (R - e) * u, 0.5 + (R - e) * u)) == ["box"]
        assert w.disc_collisions((0.5 + (R + e) * u, 0.5 + (R + e) * u)) == []
        assert w.disc_collisions((5.5 + R - e, 0.2)) == ["cube"]
        assert w.disc_collisions((5.5 + R + e, 0.2)) == []
        assert w.disc_collisions((5.5 + (R - e) * u, 0.5 + (R - e) * u)) == ["cube"]
        assert w.disc_collisions((5.5 + (R + e) * u, 0.5 + (R + e) * u)) == []


def test_disc_skips_non_obstacles_and_sees_raised_objects():
    with world(
        Box("rug", (0.0, 0.0, 0.005), size=(3.0, 3.0, 0.01), obstacle=False),
        Box("shelf", (5.0, 0.0, 1.8), size=(1.0, 0.4, 0.05)),
        nav_robot_radius=R,
    ) as w:
        assert w.disc_collisions((0.0, 0.0)) == []
        assert w.disc_collisions((5.0, 0.0)) == ["shelf"]
        assert w.disc_collisions((5.0, 0.2 + R + D)) == []


def test_disc_reports_every_object_touched_in_scene_order():
    with world(
        Box("a", (0.0, 0.0, 0.5), size=(1.0, 1.0, 1.0)),
        Box("b", (1.2, 0.0, 0.5), size=(1.0, 1.0, 1.0)),
        nav_robot_radius=R,
    ) as w:
        assert w.disc_collisions((0.6, 0.0)) == ["a", "b"]
        assert w.disc_collisions((1.0 + R - D, 0.0)) == ["b"]


def test_worlds_coexist():
    w1 = world(Box("box", (0.0, 0.0, 0.5), size=(1.0, 1.0, 1.0)), nav_robot_radius=R)
    w2 = world(Cylinder("bin", (3.0, 0.0, 0.5), radius=0.5, height=1.0), nav_robot_radius=R)
    try:
        assert w1.client != w2.client
        assert w1.disc_collisions((0.0, 0.0)) == ["box"]
        assert w2.disc_collisions((0.0, 0.0)) == []
        assert w2.disc_collisions((3.0, 0.0)) == ["bin"]
        assert w1.disc_collisions((3.0, 0.0)) == []
    finally:
        w1.close()
        w2.close()
    w1.close()  # idempotent
    with pytest.raises(InvalidProblemError):
        w1.disc_collisions((0.0, 0.0))


def test_path_collisions_disc():
    with world(Box("box", (2.0, 0.0, 0.5), size=(1.0, 1.0, 1.0)), nav_robot_radius=R) as w:
        through = np.array([[0.0, 0.0], [4.0, 0.0]])
        bad = path_collisions_disc(w, through, 0.01)
        params = [p for p, names in bad]
        assert all(names == ["box"] for _, names in bad)
        # blocked while |x - 2| < 0.5 + R: x in (1.2, 2.8), i.e. params (0.3, 0.7)
        assert min(params) == pytest.approx(0.3, abs=0.003)
        assert max(params) == pytest.approx(0.7, abs=0.003)
        around = np.array([[0.0, 0.0], [0.0, 1.0], [4.0, 1.0], [4.0, 0.0]])
        assert path_collisions_disc(w, around, 0.01) == []
        with pytest.raises(InvalidProblemError):
            path_collisions_disc(w, np.zeros((3, 3)), 0.01)
        with pytest.raises(SettingsError):
            path_collisions_disc(w, through, 0.0)


# ------------------------------------------------------------------ Panda

TABLE_TOP = 0.7
BASE = (0.0, 0.0, TABLE_TOP)
REACH = (0.0, 0.6, 0.0, -1.8, 0.0, 2.4, 0.785)  # tool ~0.65 m in front of the base, 0.11 m up
FOLDED = (0.0, -0.785, 0.0, -3.0, 0.0, 0.0, 0.785)  # link7 folds onto link5


def table():
    return Box("table", (0.3, 0.0, TABLE_TOP / 2), size=(1.2, 1.0, TABLE_TOP))


def block():
    return Box("block", (0.65, 0.0, TABLE_TOP + 0.1), size=(0.1, 0.3, 0.2))


@pytest.fixture(scope="module")
def panda():
    with world(table(), block(), arm_base=BASE) as w:
        yield w


def test_panda_model(panda):
    names = panda.link_names()
    assert names[-1] == "panda_link0" and names[0] == "panda_link1" and names[6] == "panda_link7"
    assert panda.dof == 7
    assert panda.joint_names() == [f"panda_joint{i}" for i in range(1, 8)]
    lo, hi = panda.joint_limits()
    assert lo[3] == pytest.approx(-3.1416) and hi[3] == pytest.approx(0.0)
    pairs = panda.non_adjacent_link_pairs()
    assert ("panda_link0", "panda_link1") not in pairs
    assert ("panda_link7", "panda_hand") not in pairs  # adjacent through geometry-less panda_link8
    assert ("panda_leftfinger", "panda_rightfinger") not in pairs
    assert ("panda_link5", "panda_link7") in pairs and ("panda_link0", "panda_hand") in pairs
    assert len(pairs) == 44


def test_panda_frames_and_tool(panda):
    frames = panda.link_world_frames(PANDA_NEUTRAL)
    assert list(frames)[0] == "panda_link0"
    np.testing.assert_allclose(frames["panda_link0"][:3, 3], BASE, atol=1e-9)
    np.testing.assert_allclose(frames["panda_link1"][:3, 3], (0.0, 0.0, TABLE_TOP + 0.333), atol=1e-6)
    ee = panda.end_effector(PANDA_NEUTRAL)
    # Franka's "ready" pose: tool about 0.307 m forward, 0.485 m up, pointing down
    np.testing.assert_allclose(ee - BASE, (0.3070, 0.0, 0.4853), atol=1e-3)
    np.testing.assert_allclose(frames["panda_grasptarget"][:3, 3], ee, atol=1e-9)
    np.testing.assert_allclose(frames["panda_grasptarget"][:3, 2], (0.0, 0.0, -1.0), atol=1e-3)


def test_panda_base_yaw_turns_the_arm():
    with world(arm_base=(1.0, 2.0, 0.0), arm_base_yaw=math.pi / 2) as w:
        ee = w.end_effector(PANDA_NEUTRAL)
        np.testing.assert_allclose(ee, (1.0, 2.0 + 0.3070, 0.4853), atol=1e-3)


def test_panda_neutral_on_table_is_free(panda):
    pairs = panda.non_adjacent_link_pairs()
    assert panda.arm_collisions(PANDA_NEUTRAL, self_pairs=pairs, support_ids=("table",)) == []
    # the base stands on the table: without support_ids it touches it
    assert panda.arm_collisions(PANDA_NEUTRAL, self_pairs=pairs) == ["table"]


def test_panda_reach_hits_block(panda):
    pairs = panda.non_adjacent_link_pairs()
    assert panda.arm_collisions(REACH, self_pairs=pairs, support_ids=("table",)) == ["block"]
    assert panda.arm_collisions(REACH, support_ids=["table"]) == ["block"]


def test_panda_self_collision(panda):
    pairs = panda.non_adjacent_link_pairs()
    assert panda.arm_collisions(FOLDED, self_pairs=pairs, support_ids=("table",)) == ["self:panda_link5|panda_link7"]
    assert panda.arm_collisions(FOLDED, support_ids=("table",)) == []  # self_pairs=None: no self check
    assert panda.arm_collisions(FOLDED, self_pairs=[("panda_link0", "panda_link2")], support_ids=("table",)) == []


def test_panda_path_collisions(panda):
    path = np.array([PANDA_NEUTRAL, REACH])
    bad = path_collisions_arm(panda, path, 0.02, support_ids=("table",))
    assert bad, "the path ends inside the block"
    assert bad[-1] == (1.0, ["block"])
    assert all(p > 0.0 for p, _ in bad)  # the neutral start is free
    assert path_collisions_arm(panda, np.array([PANDA_NEUTRAL, PANDA_NEUTRAL]), 0.02, support_ids=("table",)) == []


def _link_hull_world_vertices(w, link):
    """World positions of a link's collision-mesh vertices, read from the .obj PyBullet loaded."""
    cid = w.client
    data = pybullet.getCollisionShapeData(w.arm, link, physicsClientId=cid)[0]
    with open(data[4].decode()) as f:
        verts = np.array([[float(t) for t in line.split()[1:4]] for line in f if line.startswith("v ")])
    if link == -1:
        pos, orn = pybullet.getBasePositionAndOrientation(w.arm, physicsClientId=cid)  # inertial frame
    else:
        st = pybullet.getLinkState(w.arm, link, computeForwardKinematics=True, physicsClientId=cid)
        pos, orn = st[0], st[1]
    pos, orn = pybullet.multiplyTransforms(pos, orn, data[5], data[6])
    rmat = np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)
    return verts @ rmat.T + np.array(pos)


@pytest.mark.parametrize("q", [PANDA_NEUTRAL, REACH, (0.4, -0.3, 0.5, -2.0, 0.6, 1.9, -0.3)])
def test_panda_margin_compensation_matches_hull_vertices(q):
    """True hull geometry: a wall 0.5 mm beyond the arm's farthest vertex is free, 0.5 mm inside
    is hit, and the reported distance equals the vertex distance. Without adding back the 1 mm
    URDF hull margin, the first check would fail."""
    with world(arm_base=(0.0, 0.0, 0.0), arm_base_yaw=0.3) as probe:
        probe.set_arm(q)
        xmax = max(
            _link_hull_world_vertices(probe, link)[:, 0].max()
            for link in range(-1, 11)
            if pybullet.getCollisionShapeData(probe.arm, link, physicsClientId=probe.client)
        )
    for gap, want in ((0.0005, []), (-0.0005, ["wall"])):
        wall = Box("wall", (xmax + gap + 0.05, 0.0, 1.0), size=(0.1, 6.0, 6.0))
        with world(wall, arm_base=(0.0, 0.0, 0.0), arm_base_yaw=0.3) as w:
            assert w.arm_collisions(q) == want, gap
            assert w.arm_distances(q)["wall"] == pytest.approx(gap, abs=1e-4)
    assert URDF_HULL_MARGIN == 0.001


def test_panda_finger_opening_moves_fingers():
    with world(arm_base=(0.0, 0.0, 0.0), finger_opening=0.04) as w_open, world(arm_base=(0.0, 0.0, 0.0)) as w_closed:
        fo = w_open.link_world_frames(PANDA_NEUTRAL)
        fc = w_closed.link_world_frames(PANDA_NEUTRAL)
        gap_open = np.linalg.norm(fo["panda_leftfinger"][:3, 3] - fo["panda_rightfinger"][:3, 3])
        gap_closed = np.linalg.norm(fc["panda_leftfinger"][:3, 3] - fc["panda_rightfinger"][:3, 3])
        assert gap_closed == pytest.approx(0.0, abs=1e-6)
        assert gap_open == pytest.approx(0.08, abs=1e-6)


def test_errors():
    with pytest.raises(SceneError):
        PyBulletWorld("not a scene")  # type: ignore[arg-type]
    with pytest.raises(RobotModelError):
        world(arm_base=(0, 0, 0), finger_opening=0.05)
    with world(Box("box", (0.0, 0.0, 0.5), size=(1.0, 1.0, 1.0))) as w:
        with pytest.raises(RobotModelError):
            w.arm_collisions(PANDA_NEUTRAL)
        with pytest.raises(InvalidProblemError):
            w.disc_collisions((0.0, 0.0))  # no radius given and no nav_robot_radius
        with pytest.raises(InvalidProblemError):
            w.disc_collisions((0.0, 0.0), radius=-1.0)
        with pytest.raises(InvalidProblemError):
            w.disc_collisions((0.0, float("nan")), radius=0.3)
    with world(table(), arm_base=BASE) as w:
        with pytest.raises(InvalidProblemError):
            w.set_arm([0.0] * 6)
        with pytest.raises(InvalidProblemError):
            w.arm_collisions([0.0] * 6 + [float("inf")])
        with pytest.raises(SceneError):
            w.arm_collisions(PANDA_NEUTRAL, support_ids=("desk",))
        with pytest.raises(RobotModelError):
            w.arm_collisions(PANDA_NEUTRAL, self_pairs=[("panda_link0", "panda_link99")])


# ------------------------------------------------------------------ the OMPL peer's Python checker


def _ompl_peer():
    import importlib.util
    import pathlib

    pytest.importorskip("ompl")
    path = pathlib.Path(__file__).resolve().parents[1] / "benches" / "ompl_peer.py"
    spec = importlib.util.spec_from_file_location("ompl_peer", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_ompl_peer_footprints_agree_with_pybullet():
    peer = _ompl_peer()
    scene = Scene(
        "x",
        ((0.0, 0.0), (10.0, 10.0)),
        [
            Box("b", (3.0, 3.0, 0.5), size=(1.0, 2.0, 1.0), yaw=0.4),
            Cylinder("c", (6.0, 6.0, 1.0), radius=0.5, height=2.0),
            Sphere("s", (3.0, 7.0, 2.0), radius=0.6),
            Mesh(
                "m",
                (7.0, 3.0, 0.5),
                vertices=[(0, 0, 0), (1, 0, 0), (0, 1.2, 0), (0.3, 0.3, 1), (0.5, -0.4, 0.2)],
                yaw=1.0,
            ),
            Box("rug", (5.0, 5.0, 0.01), size=(2.0, 2.0, 0.02), obstacle=False),
        ],
    )
    hits = peer.footprint_checker(scene, R)
    rng = np.random.default_rng(7)
    seen = set()
    with PyBulletWorld(scene, nav_robot_radius=R) as w:
        for x, y in rng.uniform(0.0, 10.0, size=(3000, 2)):
            mine = hits(x, y)
            seen.update(mine)
            if mine != w.disc_collisions((x, y)):
                # only within 0.5 mm of a boundary may the two round differently
                assert (
                    set(w.disc_collisions((x, y), tolerance=0.0005))
                    <= set(mine)
                    <= set(w.disc_collisions((x, y), tolerance=-0.0005))
                ), (x, y)
    assert seen == {"b", "c", "s", "m"}


def test_ompl_peer_disc_paths_are_valid_in_pybullet():
    peer = _ompl_peer()
    scene = peer.demo_scene()
    res = peer.ompl_rrtconnect_disc(scene, (0.8, 0.8), (9.2, 7.2), R, n=3, resolution=0.001)
    assert [r["solved"] for r in res] == [True, True, True]
    with PyBulletWorld(scene, nav_robot_radius=R) as w:
        for r in res:
            np.testing.assert_allclose(r["path"][0], (0.8, 0.8))
            np.testing.assert_allclose(r["path"][-1], (9.2, 7.2))
            assert path_collisions_disc(w, r["path"], 0.005, tolerance=0.001) == []
    again = peer.ompl_rrtconnect_disc(scene, (0.8, 0.8), (9.2, 7.2), R, n=1, resolution=0.001)
    np.testing.assert_array_equal(again[0]["path"], res[0]["path"])  # seeded: reproducible


# ------------------------------------------------------------------ the Panda that images draw


def test_light_panda_is_pybullet_datas_robot_with_lighter_visual_meshes():
    """The URDF images draw (``PANDA_LIGHT_URDF``) is pybullet_data's but for the visual meshes'
    files: the same links, joints, limits, origins and collision meshes, so a drawn pose is the
    planned one; its visual meshes are decimated (fewer triangles) yet fill the same space."""
    import xml.etree.ElementTree as ET
    from pathlib import Path

    from vlmplan.sim import PANDA_LIGHT_URDF, PANDA_URDF, PyBulletScene

    full, light = ET.parse(PANDA_URDF).getroot(), ET.parse(PANDA_LIGHT_URDF).getroot()
    full_visuals = [m.get("filename") for m in full.iterfind("link/visual/geometry/mesh")]
    light_visuals = [m.get("filename") for m in light.iterfind("link/visual/geometry/mesh")]
    assert len(full_visuals) == len(light_visuals) == 11
    assert ET.tostring(light) == ET.tostring(full)  # byte-equal trees: only the mesh files differ

    def triangles(urdf: str, visual: str) -> np.ndarray:
        path = Path(urdf).parent / visual.replace("package://", "")
        verts, faces = [], []
        for line in path.read_text().splitlines():
            tok = line.split()
            if tok and tok[0] == "v":
                verts.append([float(x) for x in tok[1:4]])
            elif tok and tok[0] == "f":
                idx = [int(t.split("/")[0]) - 1 for t in tok[1:]]
                faces += [(idx[0], idx[i], idx[i + 1]) for i in range(1, len(idx) - 1)]
        return np.asarray(verts)[np.asarray(faces)]

    total_full = total_light = 0
    for visual in sorted(set(full_visuals)):
        a, b = triangles(PANDA_URDF, visual), triangles(PANDA_LIGHT_URDF, visual)
        total_full, total_light = total_full + len(a), total_light + len(b)
        lo_a, hi_a = a.reshape(-1, 3).min(0), a.reshape(-1, 3).max(0)
        lo_b, hi_b = b.reshape(-1, 3).min(0), b.reshape(-1, 3).max(0)
        np.testing.assert_allclose(lo_b, lo_a, atol=2e-3, err_msg=visual)  # same extent to 2 mm
        np.testing.assert_allclose(hi_b, hi_a, atol=2e-3, err_msg=visual)
    assert total_light < 0.2 * total_full

    # the same frames at a random pose, whichever URDF the world loads
    q = np.array([0.3, -0.4, 0.2, -2.0, 0.1, 1.7, 0.5])
    scene = Scene("t", ((-10.0, -10.0), (10.0, 10.0)), [])
    with (
        PyBulletScene(scene, arm_base=BASE) as w_full,
        PyBulletScene(scene, arm_base=BASE, arm_urdf=PANDA_LIGHT_URDF) as w_light,
    ):
        f_full, f_light = w_full.link_world_frames(q), w_light.link_world_frames(q)
        assert list(f_full) == list(f_light)
        for name in f_full:
            np.testing.assert_allclose(f_light[name], f_full[name], atol=1e-12)


def test_an_open_box_has_its_sides_and_bottom_wound_outward_and_no_top():
    """What images draw of a box (``open_boxes``): ten triangles, every one wound
    counter-clockwise seen from outside (TinyRenderer culls the others), none on the top face
    (the renderer fills that in), the collision shape still the whole box."""
    import numpy as np

    from vlmplan import Box, Scene
    from vlmplan.sim.scene import PyBulletScene, open_box_mesh

    half = (0.7, 0.45, 0.375)
    verts, tris, normals = open_box_mesh(half)
    v = np.asarray(verts)
    assert len(tris) == 30
    faces = set()
    for i in range(0, 30, 3):
        a, b, c = v[tris[i : i + 3]]
        n = np.cross(b - a, c - a)
        centre = (a + b + c) / 3
        assert float(np.dot(n, centre)) > 0  # outward: the box is centred at the origin
        assert np.allclose(normals[tris[i]], n / np.linalg.norm(n))
        axis = int(np.argmax(np.abs(n)))
        faces.add((axis, float(np.sign(n[axis]))))
    assert (2, 1.0) not in faces and len(faces) == 5
    scene = Scene("open", ((-5.0, -5.0), (5.0, 5.0)), [Box("table", (0.5, 0.0, 0.375), size=(1.4, 0.9, 0.75))])
    with PyBulletScene(scene, open_boxes=True) as w, PyBulletScene(scene) as whole:
        assert [b for b, _, _ in w.open_tops] == [w.object_to_body["table"]] and not whole.open_tops
        body = w.object_to_body["table"]
        from vlmplan._pybullet import pybullet

        aabb = pybullet.getAABB(body, -1, physicsClientId=w.client)
        ref = pybullet.getAABB(whole.object_to_body["table"], -1, physicsClientId=whole.client)
        assert np.allclose(aabb, ref)


def test_a_world_is_rebuilt_in_its_client_a_bounded_number_of_times():
    """PyBulletScene.rebuild gives a world the ids a new one would have (the renderer's pixels
    depend on them) and refuses after MAX_REBUILDS rebuilds: a client keeps memory of every robot
    loaded in it until it disconnects."""
    from vlmplan import Box, Cylinder, Scene
    from vlmplan.sim.scene import MAX_REBUILDS, PANDA_LIGHT_URDF, PyBulletScene

    scenes = [
        Scene("a", ((-2.0, -2.0), (2.0, 2.0)), [Box("table", (0.5, 0.0, 0.375), size=(1.4, 0.9, 0.75))]),
        Scene(
            "b",
            ((-2.0, -2.0), (2.0, 2.0)),
            [
                Box("table", (0.5, 0.0, 0.375), size=(1.2, 0.8, 0.75)),
                Cylinder("can", (0.6, 0.2, 0.8), radius=0.03, height=0.1),
            ],
        ),
    ]
    arm = dict(arm_base=(0.0, 0.0, 0.75), arm_urdf=PANDA_LIGHT_URDF)
    with PyBulletScene(scenes[0], open_boxes=True, **arm) as w:
        for i in range(MAX_REBUILDS):
            scene = scenes[(i + 1) % 2]
            assert w.rebuild(scene, **arm), i
            with PyBulletScene(scene, open_boxes=True, **arm) as fresh:
                assert w.object_to_body == fresh.object_to_body and w.arm == fresh.arm
                assert [b for b, _, _ in w.open_tops] == [b for b, _, _ in fresh.open_tops]
        assert not w.rebuild(scenes[0], **arm)  # the next one builds a new world


def test_a_checker_world_is_not_rebuilt_for_another_scene():
    """PyBulletWorld (the independent checker) keeps obstacle tables and probes for its scene:
    rebuild refuses (False) and leaves it answering for its own scene."""
    from vlmplan import Box, Scene
    from vlmplan.sim.check import PyBulletWorld

    a = Scene("a", ((-3.0, -3.0), (3.0, 3.0)), [Box("crate", (-1.0, 0.0, 0.25), size=(0.5, 0.5, 0.5))])
    b = Scene("b", ((-3.0, -3.0), (3.0, 3.0)), [Box("crate", (1.0, 0.0, 0.25), size=(0.5, 0.5, 0.5))])
    with PyBulletWorld(a, nav_robot_radius=0.2) as w:
        assert w.disc_collisions((-1.0, 0.0)) == ["crate"]
        assert not w.rebuild(b)
        assert w.disc_collisions((-1.0, 0.0)) == ["crate"] and w.disc_collisions((1.0, 0.0)) == []
