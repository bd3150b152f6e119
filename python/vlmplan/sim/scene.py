"""A headless PyBullet world built from a :class:`vlmplan.scene.Scene`: the same declaration the
Rust collision world is built from becomes static PyBullet bodies (exact geometry, no collision
margin), and the Franka Panda comes from ``pybullet_data``'s ``franka_panda/panda.urdf``.

:class:`PyBulletScene` builds and poses; the renderer draws it. The independent collision checker
built on it is :class:`vlmplan.sim.check.PyBulletWorld`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._pybullet import pybullet, pybullet_data
from ..errors import InvalidProblemError, RobotModelError, SceneError
from ..scene import Box, Cylinder, Mesh, Scene, SceneObject, Sphere

#: Neutral ("ready") configuration of the Panda.
PANDA_NEUTRAL = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)

PANDA_URDF = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
#: The same Panda (pybullet_data's URDF: its links, joints and collision meshes) with visual meshes
#: decimated to ~13% of their triangles (``tools/make_light_panda.py``): what images draw. TinyRenderer
#: transforms every visual triangle for every image; the full meshes (~100k triangles) cost ~55 ms of
#: a 640 x 480 arm image and ~80 ms of loading a world.
PANDA_LIGHT_URDF = os.path.join(os.path.dirname(os.path.dirname(__file__)), "assets", "panda_light", "panda.urdf")
PANDA_TOOL_LINK = "panda_grasptarget"
PANDA_FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
PANDA_FINGER_MAX = 0.04

_GREY = (0.6, 0.6, 0.6, 1.0)
#: How many times :meth:`PyBulletScene.rebuild` reuses a client: PyBullet keeps ~0.4 MiB of every
#: robot loaded in a client until it disconnects (a worker rebuilding its world for every problem
#: grew ~300 MiB over a default build); 32 bounds that to ~13 MiB and keeps ~97 % of the saving.
MAX_REBUILDS = 32
_AABB_SLACK = 0.005  # extra metres around AABBs before the narrow phase (AABBs are conservative)


def finite_vec(value: Any, n: int | None, what: str, error: type[Exception] = InvalidProblemError) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(f"{what} must be numbers, got {value!r}") from None
    if n is not None and arr.shape[0] != n:
        raise error(f"{what} must have {n} values, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{what} must be finite, got {arr.tolist()}")
    return arr


#: The faces of an open box (:class:`PyBulletScene` ``open_boxes``): outward normal axis and sign
#: of its four sides and its bottom; no top.
_OPEN_BOX_FACES = ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, -1.0))


def open_box_mesh(half: Sequence[float]) -> tuple[list[list[float]], list[int], list[list[float]]]:
    """Vertices, triangle indices and per-vertex normals of a box of half extents ``half`` without
    its top face: its four sides and its bottom, each two triangles wound counter-clockwise seen
    from outside (TinyRenderer draws nothing of a face turned away from the camera)."""
    h = [float(v) for v in half]
    verts: list[list[float]] = []
    normals: list[list[float]] = []
    tris: list[int] = []
    for axis, sign in _OPEN_BOX_FACES:
        u, v = (a for a in range(3) if a != axis)
        n = [0.0, 0.0, 0.0]
        n[axis] = sign
        base = len(verts)
        for a, b in ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)):
            p = [0.0, 0.0, 0.0]
            p[axis], p[u], p[v] = sign * h[axis], a * h[u], b * h[v]
            verts.append(p)
            normals.append(list(n))
        for tri in ((base, base + 1, base + 2), (base, base + 2, base + 3)):
            pa, pb, pc = (np.array(verts[i]) for i in tri)
            if float(np.dot(np.cross(pb - pa, pc - pa), n)) < 0:
                tri = (tri[0], tri[2], tri[1])
            tris += list(tri)
    return verts, tris, normals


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


class PyBulletScene:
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
    arm_urdf:
        The Panda's URDF: :data:`PANDA_URDF` (pybullet_data's, the default) or
        :data:`PANDA_LIGHT_URDF` (the same robot with lighter visual meshes, for images).
    open_boxes:
        For images: draw each box without its top face (:func:`open_box_mesh`; its collision
        shape stays the whole box), listed in :attr:`open_tops` for the renderer to fill in per
        pixel (:func:`vlmplan.render.renderer.plane_hits`). TinyRenderer shades every pixel a
        face covers (~150 ns each) and a table's top covers most of an arm image: drawn by the
        renderer, an image costs a third of the time and differs only in a few pixels along the
        tops' edges.

    Each world has its own client id, so several worlds coexist. Use as a context manager or call
    :meth:`close`.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        arm_base: Sequence[float] | None = None,
        arm_base_yaw: float = 0.0,
        finger_opening: float = 0.0,
        arm_urdf: str = PANDA_URDF,
        open_boxes: bool = False,
    ) -> None:
        if not isinstance(scene, Scene):
            raise SceneError(f"PyBulletScene needs a vlmplan Scene, got {type(scene).__name__}")
        self.scene = scene
        self._client = -1
        self._client = pybullet.connect(pybullet.DIRECT)
        if self._client < 0:
            raise RobotModelError("could not start a PyBullet DIRECT client")

        #: body id -> object id, and back.
        self.body_to_object: dict[int, str] = {}
        self.object_to_body: dict[str, int] = {}
        #: ``(body, box, rgba)`` of every box drawn without its top face (``open_boxes``), in body
        #: order.
        self.open_tops: list[tuple[int, Box, tuple[float, ...]]] = []
        self._open_boxes = bool(open_boxes)
        #: times :meth:`rebuild` has made this client another world
        self.rebuilds = 0
        self.arm: int | None = None
        self._populate(scene, arm_base, arm_base_yaw, finger_opening, arm_urdf)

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

    def __enter__(self) -> PyBulletScene:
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
            raise InvalidProblemError("this PyBullet world is closed")
        return self._client

    def rebuild(
        self,
        scene: Scene,
        *,
        arm_base: Sequence[float] | None = None,
        arm_base_yaw: float = 0.0,
        finger_opening: float = 0.0,
        arm_urdf: str = PANDA_URDF,
    ) -> bool:
        """Makes this world the one ``PyBulletScene(scene, ...)`` with these arguments (and this
        world's ``open_boxes``) would build, in the same client: every body is removed and the
        scene and the arm are created again in the same order, with the same body ids (PyBullet
        hands freed ids out again), so TinyRenderer draws the same pixels; a new client would
        cost ~20 ms more. Bodies added since (a robot of the renderer's) go too. False when the
        ids come out otherwise, or after :data:`MAX_REBUILDS` rebuilds (a client keeps ~0.4 MiB
        of every robot loaded in it, freed only when it disconnects): build a new world then."""
        if not isinstance(scene, Scene):
            raise SceneError(f"PyBulletScene needs a vlmplan Scene, got {type(scene).__name__}")
        cid = self._cid()
        if self.rebuilds >= MAX_REBUILDS:
            return False
        self.rebuilds += 1
        for i in reversed(range(pybullet.getNumBodies(physicsClientId=cid))):
            pybullet.removeBody(pybullet.getBodyUniqueId(i, physicsClientId=cid), physicsClientId=cid)
        self.body_to_object.clear()
        self.object_to_body.clear()
        self.open_tops.clear()
        self.arm = None
        self.scene = scene
        self._populate(scene, arm_base, arm_base_yaw, finger_opening, arm_urdf)
        n = len(scene.objects)
        return sorted(self.body_to_object) == list(range(n)) and self.arm in (None, n)

    # ------------------------------------------------------------------ scene bodies
    def _populate(
        self, scene: Scene, arm_base: Sequence[float] | None, yaw: float, finger_opening: float, urdf: str
    ) -> None:
        """The bodies of a world, in their order: the scene's objects, then the arm (if any)."""
        for obj in scene.objects:
            body = self._create_object(obj)
            self.body_to_object[body] = obj.id  # type: ignore[assignment]
            self.object_to_body[obj.id] = body  # type: ignore[index]
        if arm_base is not None:
            self._load_arm(arm_base, yaw, finger_opening, urdf)

    def _create_object(self, obj: SceneObject) -> int:
        cid = self._client
        rgba = list(obj.color) if obj.color is not None else list(_GREY)
        vis = -1
        if isinstance(obj, Box):
            half = [s / 2 for s in obj.size]
            col = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            if self._open_boxes:
                box_verts, box_tris, normals = open_box_mesh(half)
                vis = pybullet.createVisualShape(
                    pybullet.GEOM_MESH,
                    vertices=box_verts,
                    indices=box_tris,
                    normals=normals,
                    rgbaColor=rgba,
                    physicsClientId=cid,
                )
            else:
                vis = pybullet.createVisualShape(
                    pybullet.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=cid
                )
        elif isinstance(obj, Cylinder):
            col = pybullet.createCollisionShape(
                pybullet.GEOM_CYLINDER, radius=obj.radius, height=obj.height, physicsClientId=cid
            )
            # createVisualShape calls the cylinder's height "length"
            vis = pybullet.createVisualShape(
                pybullet.GEOM_CYLINDER, radius=obj.radius, length=obj.height, rgbaColor=rgba, physicsClientId=cid
            )
        elif isinstance(obj, Sphere):
            col = pybullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=obj.radius, physicsClientId=cid)
            vis = pybullet.createVisualShape(
                pybullet.GEOM_SPHERE, radius=obj.radius, rgbaColor=rgba, physicsClientId=cid
            )
        elif isinstance(obj, Mesh):
            verts = [list(v) for v in obj.vertices]
            # a non-concave GEOM_MESH built from vertices is a btConvexHullShape of those points
            col = pybullet.createCollisionShape(pybullet.GEOM_MESH, vertices=verts, physicsClientId=cid)
            tris = _hull_triangles(verts)
            if tris:
                vis = pybullet.createVisualShape(
                    pybullet.GEOM_MESH, vertices=verts, indices=tris, rgbaColor=rgba, physicsClientId=cid
                )
        else:  # pragma: no cover - Scene validates kinds
            raise SceneError(f"object '{obj.id}': unsupported kind {type(obj).__name__}")
        if col < 0:
            raise SceneError(f"object '{obj.id}': PyBullet could not create its collision shape")
        body = pybullet.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=list(obj.center),
            baseOrientation=pybullet.getQuaternionFromEuler([0.0, 0.0, obj.yaw]),
            physicsClientId=cid,
        )
        # exact geometry: no rounded corners, no inflated hulls
        pybullet.changeDynamics(body, -1, collisionMargin=0.0, physicsClientId=cid)
        if isinstance(obj, Box) and self._open_boxes:
            self.open_tops.append((body, obj, tuple(float(v) for v in rgba)))
        return body

    # ------------------------------------------------------------------ arm
    def _load_arm(self, base: Sequence[float], yaw: float, finger_opening: float, urdf: str) -> None:
        cid = self._client
        base_v = finite_vec(base, 3, "arm_base", SceneError)
        try:
            yaw = float(yaw)
            finger_opening = float(finger_opening)
        except (TypeError, ValueError):
            raise SceneError("arm_base_yaw and finger_opening must be numbers") from None
        if not math.isfinite(yaw):
            raise SceneError("arm_base_yaw must be finite")
        if not (math.isfinite(finger_opening) and 0.0 <= finger_opening <= PANDA_FINGER_MAX):
            raise RobotModelError(f"finger_opening must be in [0, {PANDA_FINGER_MAX}] m, got {finger_opening!r}")
        if not os.path.exists(urdf):
            raise RobotModelError(f"Panda URDF not found at {urdf}")
        self.arm_base = tuple(float(v) for v in base_v)
        self.arm_base_yaw = yaw
        self.finger_opening = finger_opening
        self.arm = pybullet.loadURDF(
            urdf,
            basePosition=list(base_v),
            baseOrientation=pybullet.getQuaternionFromEuler([0.0, 0.0, yaw]),
            useFixedBase=True,
            flags=0,
            physicsClientId=cid,
        )
        if self.arm < 0:
            raise RobotModelError(f"PyBullet could not load {urdf}")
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
        self._collision_links = [
            i for i in sorted(self._link_names) if pybullet.getCollisionShapeData(arm, i, physicsClientId=cid)
        ]
        self._q: np.ndarray | None = None

    def _need_arm(self) -> int:
        self._cid()
        if self.arm is None:
            raise RobotModelError("this PyBullet world has no arm; pass arm_base=(x, y, z)")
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

    def _check_q(self, q: Any) -> np.ndarray:
        return finite_vec(q, len(self._joint_indices), "arm configuration q")

    def set_arm(self, q: Sequence[float]) -> None:
        """Set the 7 planned joints (radians) with ``resetJointState`` (limits are not enforced)."""
        arm = self._need_arm()
        qv = self._check_q(q)
        cid = self._client
        pybullet.resetJointStatesMultiDof(arm, self._joint_indices, [[float(v)] for v in qv], physicsClientId=cid)
        self._q = qv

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
        st = pybullet.getLinkState(
            arm, self._link_index[PANDA_TOOL_LINK], computeForwardKinematics=True, physicsClientId=self._client
        )
        return np.array(st[4], dtype=float)

    # ------------------------------------------------------------------ navigation disc


def _pose_matrix(pos: Sequence[float], orn: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)
    m[:3, 3] = pos
    return m
