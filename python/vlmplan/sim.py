"""A headless PyBullet world built from a :class:`vlmplan.scene.Scene`.

The world is an independent check of the Rust collision core: the same scene declaration becomes
static PyBullet bodies, the Franka Panda comes from ``pybullet_data``'s ``franka_panda/panda.urdf``
and the navigation robot is a disc in the floor plane. Typical use::

    from vlmplan.sim import PyBulletWorld, path_collisions_arm

    with PyBulletWorld(scene, arm_base=(0.0, 0.0, 0.75)) as world:
        print(world.arm_collisions(q, self_pairs=world.non_adjacent_link_pairs(),
                                   support_ids=("table",)))
        bad = path_collisions_arm(world, path, 0.01, support_ids=("table",))

Geometry agrees with a margin-free convex checker (parry) to well under a millimetre:

* Every scene body gets ``collisionMargin = 0`` (``changeDynamics``). With Bullet's default
  margin of 1 mm, box/cylinder corners are rounded (an edge of a box reads 0.41 mm too far, a
  corner 0.69 mm) and a convex hull is inflated by the full millimetre.
* The Panda's link hulls, loaded from URDF, keep a margin of :data:`URDF_HULL_MARGIN` (1 mm):
  PyBullet wraps each link shape in a compound, and ``changeDynamics(collisionMargin=...)`` only
  reaches the compound, not the hull inside. Bullet reports distances to the hull inflated by the
  margin, so the true distance is the reported one plus the margin (plus twice the margin for a
  link-vs-link pair). This module adds it back; ``tests/test_sim.py`` checks the compensation
  against the hull vertices read from the ``.obj`` files.

A pair counts as a contact when its true signed distance is ``< -tolerance``: ``tolerance > 0``
forgives that much penetration (handy to ignore sub-millimetre disagreements), ``tolerance < 0``
demands a clearance of ``-tolerance``. Touching (distance exactly 0) is not a contact.

Self-collision flags: the URDF is loaded *without* ``URDF_USE_SELF_COLLISION``. That flag only
changes which contacts ``stepSimulation`` generates; this module never steps the simulation and
asks ``getClosestPoints`` about explicit link pairs, which works with or without the flag.

Objects with ``obstacle=False`` (a rug, a painting) are created as bodies but never reported,
neither for the arm nor for the disc.
"""

from __future__ import annotations

import math
import os
from typing import Any, Iterable, Sequence

import numpy as np

from ._util import quiet_output

with quiet_output(1, 2):  # pybullet prints its build time (to stderr) on first import
    import pybullet
import pybullet_data  # noqa: E402

from .errors import InvalidProblemError, RobotModelError, SceneError, SettingsError
from .scene import Box, Cylinder, Mesh, Scene, SceneObject, Sphere

#: Collision margin (m) PyBullet gives convex hulls loaded from URDF (``gUrdfDefaultCollisionMargin``);
#: it cannot be changed after loading, so it is added back to every reported distance.
URDF_HULL_MARGIN = 0.001

#: Neutral ("ready") configuration of the Panda.
PANDA_NEUTRAL = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)

PANDA_URDF = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
PANDA_TOOL_LINK = "panda_grasptarget"
PANDA_FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
PANDA_FINGER_MAX = 0.04

_GREY = (0.6, 0.6, 0.6, 1.0)
_AABB_SLACK = 0.005  # extra metres around AABBs before the narrow phase (AABBs are conservative)


def _finite_vec(value: Any, n: int | None, what: str, error: type[Exception] = InvalidProblemError) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(f"{what} must be numbers, got {value!r}") from None
    if n is not None and arr.shape[0] != n:
        raise error(f"{what} must have {n} values, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{what} must be finite, got {arr.tolist()}")
    return arr


def _object_z_range(obj: SceneObject) -> tuple[float, float]:
    cz = obj.center[2]
    if isinstance(obj, Box):
        return cz - obj.size[2] / 2, cz + obj.size[2] / 2
    if isinstance(obj, Cylinder):
        return cz - obj.height / 2, cz + obj.height / 2
    if isinstance(obj, Sphere):
        return cz - obj.radius, cz + obj.radius
    zs = [v[2] for v in obj.vertices]  # type: ignore[attr-defined]
    return cz + min(zs), cz + max(zs)


def _aabb_overlap(a: tuple, b: tuple, pad: float) -> bool:
    (alo, ahi), (blo, bhi) = a, b
    return (alo[0] - pad <= bhi[0] and blo[0] - pad <= ahi[0]
            and alo[1] - pad <= bhi[1] and blo[1] - pad <= ahi[1]
            and alo[2] - pad <= bhi[2] and blo[2] - pad <= ahi[2])


def _hull_triangles(vertices: Sequence[Sequence[float]]) -> list[int] | None:
    """Triangle indices of the convex hull (for the visual shape), each wound counter-clockwise
    seen from outside (renderers cull back faces), or None without scipy."""
    try:
        from scipy.spatial import ConvexHull  # scipy comes with scikit-learn; only visuals need it
    except ImportError:  # pragma: no cover - scipy is optional
        return None
    pts = np.asarray(vertices, dtype=float)
    try:
        hull = ConvexHull(pts)
    except Exception:  # degenerate (flat) hulls: no visual
        return None
    centre = pts[hull.vertices].mean(axis=0)
    out: list[int] = []
    for tri in hull.simplices:
        a, b, c = pts[tri]
        if np.dot(np.cross(b - a, c - a), a - centre) < 0:
            tri = tri[[0, 2, 1]]
        out += [int(i) for i in tri]
    return out


class PyBulletWorld:
    """A PyBullet ``DIRECT`` (headless) client holding the scene's objects as static bodies.

    Parameters
    ----------
    scene:
        The :class:`~vlmplan.scene.Scene`; each object becomes a static body (mass 0).
    arm_base:
        ``(x, y, z)`` of the Panda's base frame (``panda_link0``, the bottom of the robot) or
        ``None`` for no arm. The base is fixed.
    arm_base_yaw:
        Yaw of the base about z (radians).
    finger_opening:
        Position of each finger joint (``panda_finger_joint1/2``) in metres, 0 = closed,
        at most 0.04.
    nav_robot_radius:
        Default disc radius for :meth:`disc_collisions` (its probe body is built up front).

    Each world has its own client id, so several worlds coexist. Use as a context manager or call
    :meth:`close`.
    """

    def __init__(self, scene: Scene, *, arm_base: Sequence[float] | None = None, arm_base_yaw: float = 0.0,
                 finger_opening: float = 0.0, nav_robot_radius: float | None = None) -> None:
        if not isinstance(scene, Scene):
            raise SceneError(f"PyBulletWorld needs a vlmplan Scene, got {type(scene).__name__}")
        self.scene = scene
        self._client = -1
        self._client = pybullet.connect(pybullet.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not start a PyBullet DIRECT client")
        cid = self._client

        #: body id -> object id, and back.
        self.body_to_object: dict[int, str] = {}
        self.object_to_body: dict[str, int] = {}
        self._obstacle_bodies: list[tuple[int, str]] = []  # obstacle=True only, scene order
        self._body_aabb: dict[int, tuple] = {}
        for obj in scene.objects:
            body = self._create_object(obj)
            self.body_to_object[body] = obj.id  # type: ignore[assignment]
            self.object_to_body[obj.id] = body  # type: ignore[index]
            if obj.obstacle:
                self._obstacle_bodies.append((body, obj.id))  # type: ignore[arg-type]
            self._body_aabb[body] = pybullet.getAABB(body, -1, physicsClientId=cid)

        zs = [_object_z_range(o) for o in scene.objects] or [(0.0, 0.0)]
        self._probe_z = (min(-1.0, min(z[0] for z in zs) - 1.0), max(10.0, max(z[1] for z in zs) + 1.0))
        self._probes: dict[float, int] = {}
        self.nav_robot_radius = None
        if nav_robot_radius is not None:
            self.nav_robot_radius = self._check_radius(nav_robot_radius)
            self._probe(self.nav_robot_radius)

        self.arm: int | None = None
        if arm_base is not None:
            self._load_arm(arm_base, arm_base_yaw, finger_opening)

    # ------------------------------------------------------------------ lifecycle
    @property
    def client(self) -> int:
        """The PyBullet physics client id (pass it as ``physicsClientId``)."""
        return self._client

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if self._client >= 0:
            try:
                pybullet.disconnect(physicsClientId=self._client)
            finally:
                self._client = -1

    def __enter__(self) -> "PyBulletWorld":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # best effort; close() is the real API
        try:
            self.close()
        except Exception:
            pass

    def _cid(self) -> int:
        if self._client < 0:
            raise InvalidProblemError("this PyBulletWorld is closed")
        return self._client

    # ------------------------------------------------------------------ scene bodies
    def _create_object(self, obj: SceneObject) -> int:
        cid = self._client
        rgba = list(obj.color) if obj.color is not None else list(_GREY)
        vis = -1
        if isinstance(obj, Box):
            half = [s / 2 for s in obj.size]
            col = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=cid)
        elif isinstance(obj, Cylinder):
            col = pybullet.createCollisionShape(pybullet.GEOM_CYLINDER, radius=obj.radius, height=obj.height,
                                                physicsClientId=cid)
            # createVisualShape calls the cylinder's height "length"
            vis = pybullet.createVisualShape(pybullet.GEOM_CYLINDER, radius=obj.radius, length=obj.height,
                                             rgbaColor=rgba, physicsClientId=cid)
        elif isinstance(obj, Sphere):
            col = pybullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=obj.radius, physicsClientId=cid)
            vis = pybullet.createVisualShape(pybullet.GEOM_SPHERE, radius=obj.radius, rgbaColor=rgba,
                                             physicsClientId=cid)
        elif isinstance(obj, Mesh):
            verts = [list(v) for v in obj.vertices]
            # a non-concave GEOM_MESH built from vertices is a btConvexHullShape of those points
            col = pybullet.createCollisionShape(pybullet.GEOM_MESH, vertices=verts, physicsClientId=cid)
            tris = _hull_triangles(verts)
            if tris:
                vis = pybullet.createVisualShape(pybullet.GEOM_MESH, vertices=verts, indices=tris, rgbaColor=rgba,
                                                 physicsClientId=cid)
        else:  # pragma: no cover - Scene validates kinds
            raise SceneError(f"object '{obj.id}': unsupported kind {type(obj).__name__}")
        if col < 0:
            raise SceneError(f"object '{obj.id}': PyBullet could not create its collision shape")
        body = pybullet.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                                        basePosition=list(obj.center),
                                        baseOrientation=pybullet.getQuaternionFromEuler([0.0, 0.0, obj.yaw]),
                                        physicsClientId=cid)
        # exact geometry: no rounded corners, no inflated hulls
        pybullet.changeDynamics(body, -1, collisionMargin=0.0, physicsClientId=cid)
        return body

    # ------------------------------------------------------------------ arm
    def _load_arm(self, base: Sequence[float], yaw: float, finger_opening: float) -> None:
        cid = self._client
        base_v = _finite_vec(base, 3, "arm_base", SceneError)
        try:
            yaw = float(yaw)
            finger_opening = float(finger_opening)
        except (TypeError, ValueError):
            raise SceneError("arm_base_yaw and finger_opening must be numbers") from None
        if not math.isfinite(yaw):
            raise SceneError("arm_base_yaw must be finite")
        if not (math.isfinite(finger_opening) and 0.0 <= finger_opening <= PANDA_FINGER_MAX):
            raise RobotModelError(f"finger_opening must be in [0, {PANDA_FINGER_MAX}] m, got {finger_opening!r}")
        if not os.path.exists(PANDA_URDF):
            raise RobotModelError(f"Panda URDF not found at {PANDA_URDF}")
        self.arm_base = tuple(float(v) for v in base_v)
        self.arm_base_yaw = yaw
        self.finger_opening = finger_opening
        self.arm = pybullet.loadURDF(PANDA_URDF, basePosition=list(base_v),
                                     baseOrientation=pybullet.getQuaternionFromEuler([0.0, 0.0, yaw]),
                                     useFixedBase=True, flags=0, physicsClientId=cid)
        if self.arm < 0:
            raise RobotModelError(f"PyBullet could not load {PANDA_URDF}")
        arm = self.arm
        root = pybullet.getBodyInfo(arm, physicsClientId=cid)[0].decode()
        self._link_names: dict[int, str] = {-1: root}
        self._link_parent: dict[int, int] = {-1: -2}
        self._joint_indices: list[int] = []
        self._joint_names: list[str] = []
        lower, upper = [], []
        for j in range(pybullet.getNumJoints(arm, physicsClientId=cid)):
            info = pybullet.getJointInfo(arm, j, physicsClientId=cid)
            name, jtype, link = info[1].decode(), info[2], info[12].decode()
            self._link_names[j] = link
            self._link_parent[j] = info[16]
            if name in PANDA_FINGER_JOINTS:
                pybullet.resetJointState(arm, j, finger_opening, physicsClientId=cid)
            elif jtype in (pybullet.JOINT_REVOLUTE, pybullet.JOINT_PRISMATIC):
                self._joint_indices.append(j)
                self._joint_names.append(name)
                lower.append(info[8])
                upper.append(info[9])
        self._lower = np.array(lower)
        self._upper = np.array(upper)
        self._link_index = {n: i for i, n in self._link_names.items()}
        self._collision_links = [i for i in sorted(self._link_names)
                                 if pybullet.getCollisionShapeData(arm, i, physicsClientId=cid)]
        self._q = None

    def _need_arm(self) -> int:
        self._cid()
        if self.arm is None:
            raise RobotModelError("this PyBulletWorld has no arm; pass arm_base=(x, y, z)")
        return self.arm

    @property
    def dof(self) -> int:
        """Number of planned arm joints (7 for the Panda)."""
        self._need_arm()
        return len(self._joint_indices)

    def joint_names(self) -> list[str]:
        """Names of the planned joints, in q order (panda_joint1..7)."""
        self._need_arm()
        return list(self._joint_names)

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) limits of the planned joints, from the URDF."""
        self._need_arm()
        return self._lower.copy(), self._upper.copy()

    def link_names(self) -> dict[int, str]:
        """PyBullet link index -> URDF link name; -1 is the base link ``panda_link0``."""
        self._need_arm()
        return dict(self._link_names)

    def collision_links(self) -> list[str]:
        """Names of the links that carry collision geometry (base first)."""
        self._need_arm()
        return [self._link_names[i] for i in self._collision_links]

    def non_adjacent_link_pairs(self) -> list[tuple[str, str]]:
        """Pairs of collision links to check for self-collision.

        All pairs of links with collision geometry except (a) parent and child — links without
        geometry (``panda_link8``) are merged into their parent first, so ``panda_link7`` and
        ``panda_hand`` are adjacent — and (b) siblings, i.e. the two fingers, which sit on the hand
        side by side and overlap by a fraction of a millimetre when closed.
        """
        self._need_arm()
        coll = set(self._collision_links)

        def geom_parent(i: int) -> int | None:
            p = self._link_parent[i]
            while p != -2 and p not in coll:
                p = self._link_parent[p]
            return None if p == -2 else p

        parent = {i: geom_parent(i) for i in self._collision_links}
        pairs = []
        links = self._collision_links
        for a_i, a in enumerate(links):
            for b in links[a_i + 1:]:
                if parent[a] == b or parent[b] == a:
                    continue
                if parent[a] is not None and parent[a] == parent[b]:
                    continue
                pairs.append((self._link_names[a], self._link_names[b]))
        return pairs

    def _check_q(self, q: Any) -> np.ndarray:
        return _finite_vec(q, len(self._joint_indices), "arm configuration q")

    def set_arm(self, q: Sequence[float]) -> None:
        """Set the 7 planned joints (radians) with ``resetJointState`` (limits are not enforced)."""
        arm = self._need_arm()
        qv = self._check_q(q)
        cid = self._client
        pybullet.resetJointStatesMultiDof(arm, self._joint_indices, [[float(v)] for v in qv], physicsClientId=cid)
        self._q = qv

    def arm_collisions(self, q: Sequence[float], *, self_pairs: Iterable[tuple[str, str]] | None = None,
                       support_ids: Iterable[str] = (), tolerance: float = 0.0) -> list[str]:
        """Everything the arm touches at ``q``.

        Returns the ids of the obstacle objects any arm link touches (scene order), then
        ``"self:<linkA>|<linkB>"`` for every pair in ``self_pairs`` that touches (given order).
        The base link is not checked against the objects named in ``support_ids`` (the table the
        arm stands on). ``self_pairs=None`` skips self-collision; use
        :meth:`non_adjacent_link_pairs` for the usual set. See the module docstring for
        ``tolerance`` and the margin compensation.
        """
        arm = self._need_arm()
        cid = self._client
        tol = float(tolerance)
        if not math.isfinite(tol):
            raise SettingsError(f"tolerance must be finite, got {tolerance!r}")
        support = set(support_ids) if not isinstance(support_ids, str) else {support_ids}
        unknown = support - set(self.object_to_body)
        if unknown:
            raise SceneError(f"support_ids {sorted(unknown)} are not object ids of scene '{self.scene.name}'")
        pairs = None
        if self_pairs is not None:
            pairs = []
            for pair in self_pairs:
                try:
                    a, b = pair
                    pairs.append((a, b, self._link_index[a], self._link_index[b]))
                except (KeyError, ValueError, TypeError):
                    raise RobotModelError(f"self pair {pair!r} must name two links of {sorted(self._link_index.values())}") from None
        self.set_arm(q)

        # reported distance + margin = true distance; contact when true distance < -tol
        limit = -tol
        query = max(0.0, limit) + _AABB_SLACK
        link_aabb = {i: pybullet.getAABB(arm, i, physicsClientId=cid) for i in self._collision_links}
        hits: list[str] = []
        for body, oid in self._obstacle_bodies:
            baabb = self._body_aabb[body]
            hit = False
            for link in self._collision_links:
                if link == -1 and oid in support:
                    continue
                if not _aabb_overlap(link_aabb[link], baabb, query):
                    continue
                pts = pybullet.getClosestPoints(arm, body, distance=query, linkIndexA=link, physicsClientId=cid)
                if any(pt[8] + URDF_HULL_MARGIN < limit for pt in pts):
                    hit = True
                    break
            if hit:
                hits.append(oid)
        if pairs:
            for a, b, ia, ib in pairs:
                if not _aabb_overlap(link_aabb[ia], link_aabb[ib], query):
                    continue
                pts = pybullet.getClosestPoints(arm, arm, distance=query, linkIndexA=ia, linkIndexB=ib,
                                                physicsClientId=cid)
                if any(pt[8] + 2 * URDF_HULL_MARGIN < limit for pt in pts):
                    hits.append(f"self:{a}|{b}")
        return hits

    def arm_distances(self, q: Sequence[float], *, support_ids: Iterable[str] = (), max_distance: float = 1.0) -> dict[str, float]:
        """True signed distance (margin-compensated) from the arm to each obstacle object within
        ``max_distance``; objects farther away are left out. Negative = penetration depth."""
        arm = self._need_arm()
        cid = self._client
        support = set(support_ids) if not isinstance(support_ids, str) else {support_ids}
        self.set_arm(q)
        out: dict[str, float] = {}
        for body, oid in self._obstacle_bodies:
            best = math.inf
            for link in self._collision_links:
                if link == -1 and oid in support:
                    continue
                pts = pybullet.getClosestPoints(arm, body, distance=max_distance, linkIndexA=link, physicsClientId=cid)
                for pt in pts:
                    best = min(best, pt[8] + URDF_HULL_MARGIN)
            if best <= max_distance:
                out[oid] = best
        return out

    def link_world_frames(self, q: Sequence[float]) -> dict[str, np.ndarray]:
        """World frame (4x4 homogeneous matrix) of every URDF link at ``q``, in link-index order
        (``panda_link0`` first). These are the URDF link frames, not PyBullet's inertial frames."""
        arm = self._need_arm()
        cid = self._client
        self.set_arm(q)
        out: dict[str, np.ndarray] = {}
        base_pos = self.arm_base
        base_orn = pybullet.getQuaternionFromEuler([0.0, 0.0, self.arm_base_yaw])
        out[self._link_names[-1]] = _pose_matrix(base_pos, base_orn)
        for j in sorted(i for i in self._link_names if i >= 0):
            st = pybullet.getLinkState(arm, j, computeForwardKinematics=True, physicsClientId=cid)
            out[self._link_names[j]] = _pose_matrix(st[4], st[5])
        return out

    def end_effector(self, q: Sequence[float]) -> np.ndarray:
        """World position of the tool point (origin of link ``panda_grasptarget``)."""
        arm = self._need_arm()
        self.set_arm(q)
        st = pybullet.getLinkState(arm, self._link_index[PANDA_TOOL_LINK], computeForwardKinematics=True,
                                   physicsClientId=self._client)
        return np.array(st[4], dtype=float)

    # ------------------------------------------------------------------ navigation disc
    @staticmethod
    def _check_radius(radius: Any) -> float:
        try:
            r = float(radius)
        except (TypeError, ValueError):
            raise InvalidProblemError(f"disc radius must be a number, got {radius!r}") from None
        if not (math.isfinite(r) and r > 0):
            raise InvalidProblemError(f"disc radius must be positive and finite, got {radius!r}")
        return r

    def _probe(self, radius: float) -> int:
        body = self._probes.get(radius)
        if body is None:
            cid = self._client
            z0, z1 = self._probe_z
            col = pybullet.createCollisionShape(pybullet.GEOM_CYLINDER, radius=radius, height=z1 - z0,
                                                physicsClientId=cid)
            body = pybullet.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col, baseVisualShapeIndex=-1,
                                            basePosition=[0.0, 0.0, (z0 + z1) / 2], physicsClientId=cid)
            pybullet.changeDynamics(body, -1, collisionMargin=0.0, physicsClientId=cid)
            self._probes[radius] = body
        return body

    def disc_collisions(self, xy: Sequence[float], radius: float | None = None, *, tolerance: float = 0.0) -> list[str]:
        """Ids of the obstacle objects whose footprint the disc of ``radius`` at ``xy`` touches.

        An object's footprint is its whole vertical extent: the disc is a PyBullet cylinder of
        that radius reaching from below the lowest to above the highest object, so a table top at
        0.7 m blocks the disc. ``radius`` defaults to ``nav_robot_radius``. A contact is a true
        distance ``< -tolerance``.
        """
        cid = self._cid()
        if radius is None:
            if self.nav_robot_radius is None:
                raise InvalidProblemError("disc_collisions needs a radius (or nav_robot_radius=... at construction)")
            r = self.nav_robot_radius
        else:
            r = self._check_radius(radius)
        p = _finite_vec(xy, 2, "disc position xy")
        tol = float(tolerance)
        if not math.isfinite(tol):
            raise SettingsError(f"tolerance must be finite, got {tolerance!r}")
        probe = self._probe(r)
        z0, z1 = self._probe_z
        pybullet.resetBasePositionAndOrientation(probe, [p[0], p[1], (z0 + z1) / 2], [0, 0, 0, 1], physicsClientId=cid)
        limit = -tol
        query = max(0.0, limit) + _AABB_SLACK
        pad = r + query
        hits = []
        for body, oid in self._obstacle_bodies:
            (lo, hi) = self._body_aabb[body]
            if p[0] < lo[0] - pad or p[0] > hi[0] + pad or p[1] < lo[1] - pad or p[1] > hi[1] + pad:
                continue
            pts = pybullet.getClosestPoints(probe, body, distance=query, physicsClientId=cid)
            if any(pt[8] < limit for pt in pts):
                hits.append(oid)
        return hits


def _pose_matrix(pos: Sequence[float], orn: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)
    m[:3, 3] = pos
    return m


def _as_path(path: Any, dof: int, what: str) -> np.ndarray:
    try:
        arr = np.asarray(path, dtype=float)
    except (TypeError, ValueError):
        raise InvalidProblemError(f"{what} must be an (m, {dof}) array of numbers") from None
    if arr.ndim != 2 or arr.shape[1] != dof or arr.shape[0] < 1:
        raise InvalidProblemError(f"{what} must have shape (m, {dof}) with m >= 1, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidProblemError(f"{what} must be finite")
    return arr


def _samples(path: np.ndarray, resolution: float):
    """(param, point) along the path every ``resolution`` (Euclidean, per segment), both ends
    included. ``param = i + t`` for the point at fraction t of segment i -> i+1."""
    try:
        res = float(resolution)
    except (TypeError, ValueError):
        raise SettingsError(f"resolution must be a number, got {resolution!r}") from None
    if not (math.isfinite(res) and res > 0):
        raise SettingsError(f"resolution must be positive and finite, got {resolution!r}")
    m = path.shape[0]
    for i in range(m - 1):
        a, b = path[i], path[i + 1]
        n = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / res)))
        for k in range(n):
            t = k / n
            yield i + t, a + t * (b - a)
    yield float(m - 1), path[m - 1]


def path_collisions_arm(world: PyBulletWorld, path: Any, resolution: float, **kwargs: Any) -> list[tuple[float, list[str]]]:
    """Re-check an arm path (``(m, dof)`` array) every ``resolution`` radians (Euclidean in joint
    space) along each segment. Returns ``[(param, names), ...]`` for the colliding samples only,
    ``param = i + t`` meaning fraction ``t`` of segment ``i``. ``kwargs`` go to
    :meth:`PyBulletWorld.arm_collisions` (``self_pairs``, ``support_ids``, ``tolerance``)."""
    arr = _as_path(path, world.dof, "arm path")
    out = []
    for param, q in _samples(arr, resolution):
        names = world.arm_collisions(q, **kwargs)
        if names:
            out.append((param, names))
    return out


def path_collisions_disc(world: PyBulletWorld, path: Any, resolution: float, radius: float | None = None,
                         *, tolerance: float = 0.0) -> list[tuple[float, list[str]]]:
    """Re-check a navigation path (``(m, 2)`` array of xy) every ``resolution`` metres. Returns
    ``[(param, names), ...]`` for the colliding samples (see :func:`path_collisions_arm`)."""
    arr = _as_path(path, 2, "disc path")
    out = []
    for param, xy in _samples(arr, resolution):
        names = world.disc_collisions(xy, radius, tolerance=tolerance)
        if names:
            out.append((param, names))
    return out


__all__ = ["PyBulletWorld", "path_collisions_arm", "path_collisions_disc", "URDF_HULL_MARGIN", "PANDA_NEUTRAL",
           "PANDA_URDF"]
