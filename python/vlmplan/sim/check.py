"""An independent collision checker on PyBullet, for tests and benchmarks: the Rust core's answers
re-checked by other code.

:class:`PyBulletWorld` is a :class:`~vlmplan.sim.scene.PyBulletScene` that also answers collision
and distance queries. It is an independent check of the Rust collision core: the same scene declaration becomes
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
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from ..errors import InvalidProblemError, RobotModelError, SceneError, SettingsError
from ..scene import Scene
from .scene import PyBulletScene, finite_vec, pybullet

#: Collision margin (m) PyBullet gives convex hulls loaded from URDF (``gUrdfDefaultCollisionMargin``);
#: it cannot be changed after loading, so it is added back to every reported distance.
URDF_HULL_MARGIN = 0.001

_AABB_SLACK = 0.005  # extra metres around AABBs before the narrow phase (AABBs are conservative)


def _aabb_overlap(a: tuple, b: tuple, pad: float) -> bool:
    (alo, ahi), (blo, bhi) = a, b
    return (
        alo[0] - pad <= bhi[0]
        and blo[0] - pad <= ahi[0]
        and alo[1] - pad <= bhi[1]
        and blo[1] - pad <= ahi[1]
        and alo[2] - pad <= bhi[2]
        and blo[2] - pad <= ahi[2]
    )


class PyBulletWorld(PyBulletScene):
    """A :class:`PyBulletScene` that answers collision and distance queries (see the module docs).

    ``nav_robot_radius``: default disc radius for :meth:`disc_collisions` (its probe body is built
    up front).
    """

    def __init__(
        self,
        scene: Scene,
        *,
        arm_base: Sequence[float] | None = None,
        arm_base_yaw: float = 0.0,
        finger_opening: float = 0.0,
        nav_robot_radius: float | None = None,
    ) -> None:
        super().__init__(scene, arm_base=arm_base, arm_base_yaw=arm_base_yaw, finger_opening=finger_opening)
        cid = self.client
        self._obstacle_bodies = [
            (self.object_to_body[str(o.id)], str(o.id)) for o in scene.objects if o.obstacle
        ]  # obstacle=True only, scene order
        self._body_aabb = {b: pybullet.getAABB(b, -1, physicsClientId=cid) for b in self.body_to_object}
        zs = [o.z_range() for o in scene.objects] or [(0.0, 0.0)]
        self._probe_z = (min(-1.0, min(z[0] for z in zs) - 1.0), max(10.0, max(z[1] for z in zs) + 1.0))
        self._probes: dict[float, int] = {}
        self.nav_robot_radius = None
        if nav_robot_radius is not None:
            self.nav_robot_radius = self._check_radius(nav_robot_radius)
            self._probe(self.nav_robot_radius)

    def rebuild(self, scene: Scene, **kwargs: Any) -> bool:
        """Not for a checker (its obstacle tables and probes are built for its scene): False,
        and the world is unchanged; build a new :class:`PyBulletWorld`."""
        return False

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
            for b in links[a_i + 1 :]:
                if parent[a] == b or parent[b] == a:
                    continue
                if parent[a] is not None and parent[a] == parent[b]:
                    continue
                pairs.append((self._link_names[a], self._link_names[b]))
        return pairs

    def arm_collisions(
        self,
        q: Sequence[float],
        *,
        self_pairs: Iterable[tuple[str, str]] | None = None,
        support_ids: Iterable[str] = (),
        tolerance: float = 0.0,
    ) -> list[str]:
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
                    raise RobotModelError(
                        f"self pair {pair!r} must name two links of {sorted(self._link_index.values())}"
                    ) from None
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
                pts = pybullet.getClosestPoints(
                    arm, arm, distance=query, linkIndexA=ia, linkIndexB=ib, physicsClientId=cid
                )
                if any(pt[8] + 2 * URDF_HULL_MARGIN < limit for pt in pts):
                    hits.append(f"self:{a}|{b}")
        return hits

    def arm_distances(
        self, q: Sequence[float], *, support_ids: Iterable[str] = (), max_distance: float = 1.0
    ) -> dict[str, float]:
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
            col = pybullet.createCollisionShape(
                pybullet.GEOM_CYLINDER, radius=radius, height=z1 - z0, physicsClientId=cid
            )
            body = pybullet.createMultiBody(
                baseMass=0.0,
                baseCollisionShapeIndex=col,
                baseVisualShapeIndex=-1,
                basePosition=[0.0, 0.0, (z0 + z1) / 2],
                physicsClientId=cid,
            )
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
        p = finite_vec(xy, 2, "disc position xy")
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


def path_collisions_arm(
    world: PyBulletWorld, path: Any, resolution: float, **kwargs: Any
) -> list[tuple[float, list[str]]]:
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


def path_collisions_disc(
    world: PyBulletWorld, path: Any, resolution: float, radius: float | None = None, *, tolerance: float = 0.0
) -> list[tuple[float, list[str]]]:
    """Re-check a navigation path (``(m, 2)`` array of xy) every ``resolution`` metres. Returns
    ``[(param, names), ...]`` for the colliding samples (see :func:`path_collisions_arm`)."""
    arr = _as_path(path, 2, "disc path")
    out = []
    for param, xy in _samples(arr, resolution):
        names = world.disc_collisions(xy, radius, tolerance=tolerance)
        if names:
            out.append((param, names))
    return out


__all__ = ["PyBulletWorld", "path_collisions_arm", "path_collisions_disc", "URDF_HULL_MARGIN"]
