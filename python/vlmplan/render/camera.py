"""Cameras: PyBullet view/projection matrices, the matching point projection, and presets.

PyBullet's matrices are OpenGL-style and come as flat, **column-major** 16-tuples, so the row-major
matrix is ``np.array(flat).reshape(4, 4).T``. A world point ``p`` maps to

    clip = P · V · [x, y, z, 1];   ndc = clip.xyz / clip.w
    u = (ndc_x + 1) / 2 · W;       v = (1 − ndc_y) / 2 · H

(:meth:`Camera.project`), continuous image coordinates with (0, 0) the top-left corner of the
image. TinyRenderer rasterises a point at the pixel with column index ``u`` and row index ``v − 1``
(measured: small spheres' pixel centroids land at ``(u, v − 1)`` to within 0.1 px at several
image sizes); :meth:`Camera.pixels` returns those pixel-index coordinates, which is where the
overlay draws (Pillow addresses pixel centres by integer coordinates).

Presets (:func:`camera_presets`): ``"perspective"`` — a person's view of the route: for
navigation the eye stands at a corner or side of the floor at 1.7 m and is raised (2.5, 3.5, 5, 7 m)
only until ≥ 90 % of the route is in sight (ray tests against the scene) and the floor region does
not collapse into a sliver; for the arm, from the front-side of the table at eye height (base + 0.75
m, i.e. 1.5 m for a 0.75 m table). ``"top"`` — straight down with a narrow (12°) field of view,
close to a floor plan, +x to the right and +y up (navigation) or the arm's forward direction up
(manipulation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from .._pybullet import pybullet
from ..errors import RenderError

#: Pixel-index offset of TinyRenderer's raster from :meth:`Camera.project` (see module docstring).
PIXEL_OFFSET = (0.0, -1.0)

#: Eye heights tried, in order, by the navigation "perspective" preset (metres).
NAV_EYE_HEIGHTS = (1.7, 2.5, 3.5, 5.0, 7.0)
#: The navigation perspective is accepted once this share of the route is visible ...
NAV_MIN_VISIBLE = 0.9
#: ... and the floor region covers this share of the image (not a sliver at the horizon).
NAV_MIN_COVERAGE = 0.3
#: ... and its scale is this even (smallest / largest image size of equal floor squares).
NAV_MIN_UNIFORMITY = 0.3
#: Field of view of the navigation perspective's orbit eyes (degrees).
NAV_FOV = 55.0
#: Widest vertical field of view a preset may use (degrees).
MAX_FOV = 75.0
#: Field of view of the top-down preset (degrees): narrow, so close to an orthographic plan.
TOP_FOV = 12.0
#: Eye height of the arm's perspective preset above the arm's base (m): a standing person's eye
#: over a table top (1.5 m squeezes the end-effector trails, which run 0.2–0.4 m above the table,
#: into a thin band; 1.75 m separates them).
ARM_EYE_ABOVE_BASE = 1.0
#: Field of view of the arm's perspective preset (degrees).
ARM_FOV = 45.0


def _smallest_fitting(fov_at, fov: float, lo: float, hi: float, *, grow: float, steps: int) -> float:
    """The smallest distance (to bisection precision) at which the field of view the points need,
    ``fov_at(d)`` (decreasing in d), fits within ``fov``: grow ``hi`` until it fits, then bisect."""
    while fov_at(hi) > fov:
        lo, hi = hi, hi * grow
    for _ in range(steps):
        mid = (lo + hi) / 2
        if fov_at(mid) > fov:
            lo = mid
        else:
            hi = mid
    return hi


def _vec3(v: Sequence[float]) -> tuple[float, float, float]:
    a = tuple(float(x) for x in v)
    if len(a) != 3 or not all(math.isfinite(x) for x in a):
        raise RenderError(f"expected 3 finite numbers, got {v!r}")
    return (a[0], a[1], a[2])


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: eye, target, up vector, vertical field of view (degrees), clip planes and
    image size. ``view`` / ``projection`` are PyBullet's flat column-major matrices, built with
    ``pybullet.computeViewMatrix`` and ``pybullet.computeProjectionMatrixFOV``."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov: float = 60.0
    near: float = 0.05
    far: float = 50.0
    width: int = 640
    height: int = 480
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "eye", _vec3(self.eye))
        object.__setattr__(self, "target", _vec3(self.target))
        object.__setattr__(self, "up", _vec3(self.up))
        if not (0.0 < float(self.fov) < 180.0):
            raise RenderError(f"fov must be in (0, 180) degrees, got {self.fov}")
        if not (0.0 < float(self.near) < float(self.far)):
            raise RenderError(f"need 0 < near < far, got near={self.near}, far={self.far}")
        if int(self.width) < 1 or int(self.height) < 1:
            raise RenderError(f"image size must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def size(self) -> tuple[int, int]:
        return (self.width, self.height)

    @cached_property
    def view(self) -> tuple[float, ...]:
        """``pybullet.computeViewMatrix(eye, target, up)`` (column-major 16-tuple)."""
        return tuple(pybullet.computeViewMatrix(list(self.eye), list(self.target), list(self.up)))

    @cached_property
    def projection(self) -> tuple[float, ...]:
        """``pybullet.computeProjectionMatrixFOV(fov, W/H, near, far)`` (column-major 16-tuple)."""
        return tuple(
            pybullet.computeProjectionMatrixFOV(float(self.fov), self.aspect, float(self.near), float(self.far))
        )

    @cached_property
    def pv(self) -> np.ndarray:
        """The 4 x 4 projection-times-view matrix (row-major): clip coordinates of ``(x, y, z, 1)``."""
        v = np.array(self.view, dtype=float).reshape(4, 4).T
        p = np.array(self.projection, dtype=float).reshape(4, 4).T
        return p @ v

    @property
    def key(self) -> tuple[Any, ...]:
        """What determines the rendered image (for caches)."""
        return (self.view, self.projection, self.width, self.height)

    def resized(self, width: int, height: int) -> Camera:
        """The same eye, target and vertical field of view at another image size."""
        return replace(self, width=int(width), height=int(height))

    def clip(self, points: Any) -> np.ndarray:
        """Clip coordinates ``P·V·[x, y, z, 1]`` of ``(n, 3)`` points, shape ``(n, 4)``."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        h = np.hstack([pts, np.ones((len(pts), 1))])
        return h @ self.pv.T

    def project(self, points: Any) -> np.ndarray:
        """``(n, 2)`` image coordinates ``(u, v)`` of world points (see module docstring). Points
        behind the eye (``clip.w <= 0``) get NaN."""
        c = self.clip(points)
        w = c[:, 3]
        out = np.full((len(c), 2), np.nan)
        ok = w > 1e-9
        ndc = c[ok, :2] / w[ok, None]
        out[ok, 0] = (ndc[:, 0] + 1.0) / 2.0 * self.width
        out[ok, 1] = (1.0 - ndc[:, 1]) / 2.0 * self.height
        return out

    def pixels(self, points: Any) -> np.ndarray:
        """Pixel-index coordinates (column, row; floats) where TinyRenderer draws the points:
        :meth:`project` plus :data:`PIXEL_OFFSET`."""
        return self.project(points) + np.array(PIXEL_OFFSET)

    def depth(self, points: Any) -> np.ndarray:
        """Distance of the points along the viewing axis (``clip.w``; metres, > 0 in front)."""
        return self.clip(points)[:, 3]

    def linear_depth(self, buffer: np.ndarray) -> np.ndarray:
        """Metric depth along the viewing axis from PyBullet's non-linear depth buffer, in the
        buffer's precision (float32 for a float32 buffer: ~1e-6 m at a few metres, far finer than
        the buffer's own steps)."""
        buf = np.asarray(buffer)
        if buf.dtype != np.float32:
            buf = buf.astype(float)
        n, f = buf.dtype.type(self.near), buf.dtype.type(self.far)
        return f * n / (f - (f - n) * buf)


# ---------------------------------------------------------------------------------------- fitting
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / math.sqrt(float(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))


def _basis(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f = _unit(target - eye)
    r = _cross(f, up)
    if float(np.dot(r, r)) < 1e-18:  # looking along up: pick any right vector
        r = _cross(f, np.array([0.0, 1.0, 0.0]) if abs(f[1]) < 0.9 else np.array([1.0, 0.0, 0.0]))
    r = _unit(r)
    u = _cross(r, f)
    return f, r, u


def fit_view(
    eye: Sequence[float] | np.ndarray,
    points: np.ndarray,
    aspect: float,
    *,
    up: Sequence[float] = (0, 0, 1),
    margin: float = 0.06,
    target: Sequence[float] | np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Aim a camera at ``eye`` so that ``points`` fill the image (``margin`` of the half-extent left
    free on each side). Returns ``(target, vertical fov in degrees)``; the fov is ``inf`` when some
    point lies behind or beside the eye."""
    e = np.asarray(eye, dtype=float)
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    upv = np.asarray(up, dtype=float)
    t = np.asarray(target, dtype=float) if target is not None else pts.mean(axis=0)
    dist = float(np.linalg.norm(t - e))
    if dist < 1e-9:
        return t, math.inf
    for _ in range(6):  # centre the angular extent of the points
        f, r, u = _basis(e, t, upv)
        d = pts - e
        z = d @ f
        if np.any(z <= 1e-6):
            return t, math.inf
        ax = np.arctan2(d @ r, z)
        ay = np.arctan2(d @ u, z)
        cx, cy = (ax.min() + ax.max()) / 2, (ay.min() + ay.max()) / 2
        if abs(cx) < 1e-6 and abs(cy) < 1e-6:
            break
        # turn the forward direction by the centre angles (yaw about u, then pitch about r)
        fwd = f * math.cos(cx) + r * math.sin(cx)
        fwd = fwd * math.cos(cy) + u * math.sin(cy)
        t = e + fwd * dist
    f, r, u = _basis(e, t, upv)
    d = pts - e
    z = d @ f
    if np.any(z <= 1e-6):
        return t, math.inf
    tx = np.abs(d @ r) / z
    ty = np.abs(d @ u) / z
    half = max(float(ty.max()), float(tx.max()) / aspect) * (1.0 + margin)
    return t, math.degrees(2.0 * math.atan(half))


def _clip_planes(eye: np.ndarray, target: np.ndarray, pts: np.ndarray, scene_extent: float) -> tuple[float, float]:
    f = (target - eye) / np.linalg.norm(target - eye)
    z = (pts - eye) @ f
    far = float(max(z.max(), 1.0) + 2.0 * scene_extent + 2.0)
    near = float(max(0.02, min(0.5, 0.5 * max(z.min(), 0.04))))
    return near, far


def top_camera(
    points: np.ndarray,
    width: int,
    height: int,
    *,
    up: Sequence[float] = (0, 1, 0),
    fov: float = TOP_FOV,
    margin: float = 0.06,
    ground_z: float = 0.0,
    scene_top: float | None = None,
) -> Camera:
    """A straight-down camera over the xy bounding box of ``points`` that keeps them all in view;
    the near plane stays above ``scene_top`` (the highest point of the scene)."""
    pts = hull_points(np.asarray(points, dtype=float).reshape(-1, 3))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cx, cy = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    aspect = width / height
    top = float(hi[2])

    def fov_at(h: float) -> float:
        eye = np.array([cx, cy, h])
        return fit_view(eye, pts, aspect, up=up, margin=margin, target=np.array([cx, cy, ground_z]))[1]

    hi_h = _smallest_fitting(fov_at, fov, top + 0.1, top + 1.0, grow=2.0, steps=30)
    eye = (cx, cy, hi_h)
    near = max(0.05, hi_h - max(top, scene_top if scene_top is not None else top) - 0.5)
    far = hi_h - min(float(lo[2]), ground_z) + 2.0
    return Camera(eye, (cx, cy, ground_z), _vec3(up), fov, near, far, width, height, name="top")


def _visible_fraction(client: int | None, eye: np.ndarray, pts: np.ndarray, ignore: set[int]) -> float:
    if client is None or len(pts) == 0:
        return 1.0
    ok = 0
    n = len(pts)
    for s in range(0, n, 8000):
        chunk = pts[s : s + 8000]
        res = pybullet.rayTestBatch([eye.tolist()] * len(chunk), chunk.tolist(), physicsClientId=client)
        for (body, _link, frac, *_rest), p in zip(res, chunk):
            if body < 0 or body in ignore:
                ok += 1
            else:
                dist = float(np.linalg.norm(p - eye))
                if frac * dist > dist - 0.03:  # the hit is at the point itself
                    ok += 1
    return ok / n


def _floor_coverage(cam: Camera, region: np.ndarray) -> float:
    """Share of the image covered by the projected floor polygon ``region`` (4 corners, z = 0)."""
    uv = cam.project(region)
    if np.any(~np.isfinite(uv)):
        return 0.0
    x, y = uv[:, 0], uv[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    return min(1.0, area / (cam.width * cam.height))


def _uniformity(cam: Camera, region: np.ndarray, n: int = 6, size: float = 0.25) -> float:
    """How evenly the floor region is scaled in the image: the smallest over the largest image
    size (square root of the projected area) of small floor squares spread over the region."""
    (x0, y0), (x1, y1) = region[:, :2].min(axis=0), region[:, :2].max(axis=0)
    xs, ys = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    c = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    h = size / 2
    corners = [c + np.array(d) for d in ((-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0))]
    uv = [cam.project(q) for q in corners]
    x = np.stack([u[:, 0] for u in uv], axis=1)
    y = np.stack([u[:, 1] for u in uv], axis=1)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return 0.0
    area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - y * np.roll(x, -1, axis=1), axis=1))
    scale = np.sqrt(area)
    return float(scale.min() / scale.max()) if scale.max() > 0 else 0.0


@dataclass(frozen=True)
class ViewScore:
    """How a candidate navigation view does: share of the route visible, share of the image the
    floor region covers, evenness of its scale."""

    visible: float
    coverage: float
    uniformity: float

    @property
    def ok(self) -> bool:
        return (
            self.visible >= NAV_MIN_VISIBLE
            and self.coverage >= NAV_MIN_COVERAGE
            and self.uniformity >= NAV_MIN_UNIFORMITY
        )

    @property
    def value(self) -> float:
        return (
            min(self.visible / NAV_MIN_VISIBLE, 1.0)
            + min(self.coverage / NAV_MIN_COVERAGE, 1.0)
            + min(self.uniformity / NAV_MIN_UNIFORMITY, 1.0)
            + 0.1 * (self.visible + self.coverage + self.uniformity)
        )


def hull_points(points: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of ``points`` (what decides whether a point set fits a
    perspective view: projection keeps convexity in front of the eye), or all points without
    scipy / for a flat set."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) <= 16:
        return pts
    try:
        from scipy.spatial import ConvexHull

        return pts[np.sort(ConvexHull(pts).vertices)]  # no joggling: deterministic
    except Exception:
        return pts


def _orbit_eye(
    centre: np.ndarray, azimuth: float, height: float, fit_points: np.ndarray, aspect: float, fov: float
) -> np.ndarray:
    """The eye at ``height`` in direction ``azimuth`` from ``centre``, as close as it can be with
    every point within a field of view of ``fov``."""
    d = np.array([math.cos(azimuth), math.sin(azimuth)])

    def eye_at(dist: float) -> np.ndarray:
        return np.array([centre[0] + d[0] * dist, centre[1] + d[1] * dist, height])

    # the needed half-angle shrinks roughly like 1/distance: fixed-point iterations on that
    dist = 2.0 * float(np.max(np.linalg.norm(fit_points[:, :2] - centre[:2], axis=1))) + 1.0
    want = math.tan(math.radians(fov) / 2)
    for _ in range(8):
        f = fit_view(eye_at(dist), fit_points, aspect)[1]
        if not math.isfinite(f):
            dist *= 2.0
            continue
        if abs(f - fov) < 0.25:
            break
        dist = max(0.05, dist * math.tan(math.radians(min(f, 179.0)) / 2) / want)
    return eye_at(dist)


def _nav_eyes(
    bounds: tuple[tuple[float, float], tuple[float, float]],
    region: np.ndarray,
    fit_points: np.ndarray,
    width: int,
    height: int,
    h: float,
) -> list[tuple[np.ndarray, Camera, float, float]]:
    """The candidate views of :func:`nav_perspective` at eye height ``h``, in the order tried:
    ``(eye, camera, floor coverage, uniformity)`` (their route visibility is ray-tested apart,
    only where it can matter)."""
    (x0, y0), (x1, y1) = bounds
    aspect = width / height
    extent = math.hypot(x1 - x0, y1 - y0)
    centre = (region.min(axis=0) + region.max(axis=0)) / 2
    eyes = [_orbit_eye(centre, math.radians(a), h, fit_points, aspect, NAV_FOV) for a in range(-90, 270, 45)]
    eyes += [
        np.array([cx, cy, h])
        for cx, cy in ((x0 + 0.3, y0 + 0.3), (x1 - 0.3, y0 + 0.3), (x1 - 0.3, y1 - 0.3), (x0 + 0.3, y1 - 0.3))
    ]
    out = []
    for eye in eyes:
        target, fov = fit_view(eye, fit_points, aspect)
        if not (fov <= MAX_FOV):
            continue
        near, far = _clip_planes(eye, target, fit_points, extent)
        cam = Camera(tuple(eye), tuple(target), (0, 0, 1), fov, near, far, width, height, name="perspective")
        out.append((eye, cam, _floor_coverage(cam, region), _uniformity(cam, region)))
    return out


def nav_views(
    bounds: tuple[tuple[float, float], tuple[float, float]],
    region: np.ndarray,
    fit_points: np.ndarray,
    vis_points: np.ndarray,
    width: int,
    height: int,
    *,
    client: int | None = None,
    ignore_bodies: Sequence[int] = (),
    heights: Sequence[float] = NAV_EYE_HEIGHTS,
) -> list[tuple[float, ViewScore, Camera]]:
    """Every candidate view of :func:`nav_perspective` with its score, in the order tried."""
    ignore = set(ignore_bodies)
    return [
        (h, ViewScore(_visible_fraction(client, eye, vis_points, ignore), cov, uni), cam)
        for h in heights
        for eye, cam, cov, uni in _nav_eyes(bounds, region, fit_points, width, height, h)
    ]


def nav_perspective(
    bounds: tuple[tuple[float, float], tuple[float, float]],
    region: np.ndarray,
    fit_points: np.ndarray,
    vis_points: np.ndarray,
    width: int,
    height: int,
    *,
    client: int | None = None,
    ignore_bodies: Sequence[int] = (),
) -> Camera:
    """The navigation "perspective" preset (see the module docstring).

    ``region``: the floor quadrilateral of interest (4 × 3, z = 0), ``fit_points``: what must be in
    the frame, ``vis_points``: samples of the route whose visibility is ray-tested in ``client``.
    Eyes tried at each height of :data:`NAV_EYE_HEIGHTS`, lowest first: 8 directions around the
    region (south first, then every 45° counter-clockwise), each as near as a :data:`NAV_FOV` field
    of view allows, and the 4 corners of ``bounds`` 0.3 m inside (wider fields of view, up to
    :data:`MAX_FOV`). The first height at which some eye passes all three thresholds of
    :class:`ViewScore` wins (the best-scoring eye there; ties keep the earlier one), else the
    best-scoring eye overall (:func:`nav_views` scores them all). The route's visibility, a ray
    test per sample, is measured only for eyes that pass the other two thresholds, until no
    height has a passing eye: the others' cannot make them pass.
    """
    fit_points = hull_points(fit_points)
    ignore = set(ignore_bodies)
    views: list[tuple[np.ndarray, Camera, float, float, ViewScore | None]] = []
    for h in NAV_EYE_HEIGHTS:
        level = []
        for eye, cam, cov, uni in _nav_eyes(bounds, region, fit_points, width, height, h):
            could = ViewScore(1.0, cov, uni).ok  # passes unless its route visibility fails
            score = ViewScore(_visible_fraction(client, eye, vis_points, ignore), cov, uni) if could else None
            level.append((eye, cam, cov, uni, score))
        ok = [(s.value, i) for i, (*_, s) in enumerate(level) if s is not None and s.ok]
        if ok:
            best = max(ok, key=lambda t: (t[0], -t[1]))[1]
            return level[best][1]
        views += level
    if not views:  # nothing fits (degenerate input): look down from above
        return replace(top_camera(fit_points, width, height, fov=60.0), name="perspective")
    scores = [
        s if s is not None else ViewScore(_visible_fraction(client, eye, vis_points, ignore), cov, uni)
        for eye, _, cov, uni, s in views
    ]
    best = max(range(len(views)), key=lambda i: (scores[i].value, -i))
    return views[best][1]


def arm_perspective(
    base: Sequence[float],
    base_yaw: float,
    fit_points: np.ndarray,
    vis_points: np.ndarray,
    width: int,
    height: int,
    *,
    client: int | None = None,
    ignore_bodies: Sequence[int] = (),
    eye_height: float | None = None,
    fov: float = ARM_FOV,
) -> Camera:
    """The arm "perspective" preset: from the front-side of the table, at ``eye_height`` (default
    base z + :data:`ARM_EYE_ABOVE_BASE`, 1.75 m for a 0.75 m table), 35° to either side of the arm's
    forward direction (the side that sees more of
    the trails wins; ties take the right-hand side, -y of the base), far enough back that the
    field of view is ``fov``."""
    bx, by, bz = (float(v) for v in base)
    z = bz + ARM_EYE_ABOVE_BASE if eye_height is None else float(eye_height)
    pts = hull_points(np.asarray(fit_points, dtype=float))
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
    aspect = width / height
    cands = []
    for side in (-1.0, 1.0):
        az = base_yaw + side * math.radians(35.0)
        d = np.array([math.cos(az), math.sin(az)])

        def fov_at(dist: float, d: np.ndarray = d) -> float:
            eye = np.array([centre[0] + d[0] * dist, centre[1] + d[1] * dist, z])
            return fit_view(eye, pts, aspect)[1]

        hi_d = _smallest_fitting(fov_at, fov, 0.3, 2.0, grow=1.5, steps=24)
        eye = np.array([centre[0] + d[0] * hi_d, centre[1] + d[1] * hi_d, z])
        target, f = fit_view(eye, pts, aspect)
        near, far = _clip_planes(eye, target, pts, float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))))
        cam = Camera(tuple(eye), tuple(target), (0, 0, 1), f, near, far, width, height, name="perspective")
        cands.append((_visible_fraction(client, eye, vis_points, set(ignore_bodies)), cam))
    return cands[0][1] if cands[0][0] >= cands[1][0] else cands[1][1]


#: The "follow" camera (navigation galleries): metres behind the robot, eye height, metres ahead
#: it looks at, vertical field of view.
FOLLOW_BACK, FOLLOW_HEIGHT, FOLLOW_AHEAD, FOLLOW_FOV = 3.0, 4.0, 1.5, 60.0


def follow_camera(
    x: float,
    y: float,
    yaw: float,
    width: int,
    height: int,
    *,
    client: int | None = None,
    ignore_bodies: Sequence[int] = (),
    back: float = FOLLOW_BACK,
    up: float = FOLLOW_HEIGHT,
    ahead: float = FOLLOW_AHEAD,
    fov: float = FOLLOW_FOV,
) -> Camera:
    """A third-person camera behind and above a mobile base at ``(x, y)`` heading ``yaw``, looking
    a little ahead of it. If a wall stands between the robot and that eye (ray test in
    ``client``), the eye moves in along the ray to just in front of the wall."""
    d = np.array([math.cos(yaw), math.sin(yaw)])
    target = np.array([x + d[0] * ahead, y + d[1] * ahead, 0.2])
    eye = np.array([x - d[0] * back, y - d[1] * back, up])
    if client is not None:
        origin = np.array([x, y, 0.5])
        res = pybullet.rayTestBatch([origin.tolist()], [eye.tolist()], physicsClientId=client)[0]
        if res[0] >= 0 and res[0] not in set(ignore_bodies):
            frac = max(0.15, float(res[2]) - 0.1)
            eye = origin + (eye - origin) * frac
    near = 0.05
    far = 40.0
    return Camera(tuple(eye), tuple(target), (0, 0, 1), fov, near, far, width, height, name="follow")
