"""The :class:`Renderer`: one problem's PyBullet world, its cached cameras and backgrounds, and the
images of candidate trails over it (see :mod:`vlmplan.render` for the layouts and conventions).

The task-specific parts (which robot, how it is posed, what the cameras keep in view) come from
:mod:`vlmplan.render.robots`; where the dots go from :mod:`vlmplan.render.screen`; the drawing
from :mod:`vlmplan.render.overlay`; the named layouts from :mod:`vlmplan.render.layouts`.
"""

from __future__ import annotations

import hashlib
import math
import weakref
from collections import OrderedDict
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from .._pybullet import pybullet
from ..errors import RenderError
from . import overlay as _ov
from . import screen as _sc
from .camera import PIXEL_OFFSET, Camera, top_camera
from .layouts import DEFAULT_GALLERY_WIDTH, DEFAULT_SIZE, LAYOUTS, image_size
from .palette import resolve_colors
from .robots import VIEWS, RobotView, Trail, view_for

SKY = (205, 214, 226)
GALLERY_BG = (244, 244, 244)
#: TinyRenderer lighting (a fixed light from above-left-front; no shadows).
LIGHT = {
    "lightDirection": [-2.0, -3.0, 6.0],
    "lightAmbientCoeff": 0.6,
    "lightDiffuseCoeff": 0.5,
    "lightSpecularCoeff": 0.05,
    "shadow": 0,
}


@dataclass
class Frame:
    """A rendered image before the overlay: RGB pixels, the depth of occluding scene geometry
    (metres along the viewing axis; ``inf`` where only floor, sky or the robot is) and the camera."""

    rgb: np.ndarray
    occluder_depth: np.ndarray
    camera: Camera
    robot_mask: np.ndarray | None = None  # True where the robot is
    seg: np.ndarray | None = None  # PyBullet body id per pixel (-1: sky)


def plane_hits(
    camera: Camera, half: Sequence[float], centre: Sequence[float], yaw: float = 0.0, *, depth: bool = True
) -> tuple[slice, slice, np.ndarray, np.ndarray | None] | None:
    """Where the camera sees the top face of a box (``half`` extents, ``centre``, ``yaw`` about
    z): ``(rows, cols, hit, depth)`` — a window of the image, which of its pixels' rays meet the
    face within the clip range, and (with ``depth``) the face's distance along the viewing axis
    there (metres, like :meth:`~vlmplan.render.camera.Camera.depth`) — or None when no pixel
    can, or when the eye is not above the face (TinyRenderer draws no face turned away from it).
    Pixel ``(col, row)`` samples the image point ``(col, row)`` minus
    :data:`~vlmplan.render.camera.PIXEL_OFFSET`, where TinyRenderer samples it: the face covers
    the pixels TinyRenderer's own face would but for a few along its edges.

    On the plane ``z = top`` clip coordinates are ``M @ (X, Y, 1)``; a pixel's ray meets it at the
    homogeneous point ``q = (M0 - x M3) x (M1 - y M3)``, affine in the pixel's NDC ``(x, y)``. Each
    test (in front of the eye, within the clip range, inside the face) is then, for either sign of
    ``q``'s last coordinate, a linear inequality in ``x`` along a row: a row's hits are an interval,
    found per row, and the window is only compared with its ends."""
    W, H = camera.width, camera.height
    hx, hy, hz = (float(v) for v in half)
    cx, cy, cz = (float(v) for v in centre)
    top = cz + hz
    if float(camera.eye[2]) <= top:  # seen from below (or edge-on): TinyRenderer culls such a face
        return None
    c, s = math.cos(float(yaw)), math.sin(float(yaw))
    pv = camera.pv
    # the window: the face's projected corners (the whole image when one is behind the eye)
    corners = np.array([[cx + c * a * hx - s * b * hy, cy + s * a * hx + c * b * hy, top, 1.0] for a, b in _CORNERS])
    clip = corners @ pv.T
    if np.all(clip[:, 3] > 1e-9):
        cu = (clip[:, 0] / clip[:, 3] + 1.0) / 2.0 * W + PIXEL_OFFSET[0]
        cv = (1.0 - clip[:, 1] / clip[:, 3]) / 2.0 * H + PIXEL_OFFSET[1]
        c0, c1 = max(math.floor(cu.min()) - 1, 0), min(math.ceil(cu.max()) + 2, W)
        r0, r1 = max(math.floor(cv.min()) - 1, 0), min(math.ceil(cv.max()) + 2, H)
        if c0 >= c1 or r0 >= r1:
            return None
    else:
        c0, c1, r0, r1 = 0, W, 0, H
    m = pv[:, [0, 1, 3]].copy()
    m[:, 2] += top * pv[:, 2]
    # q = K + x Kx + y Ky; a functional l of q has the coefficients l @ coef (constant, x, y)
    coef = np.column_stack([np.cross(m[0], m[1]), np.cross(m[1], m[3]), np.cross(m[3], m[0])])
    x = 2.0 * (np.arange(c0, c1, dtype=float) - PIXEL_OFFSET[0]) / W - 1.0
    y = 1.0 - 2.0 * (np.arange(r0, r1, dtype=float) - PIXEL_OFFSET[1]) / H
    q2 = np.array([0.0, 0.0, 1.0])
    lx = np.array([c, s, -(c * cx + s * cy)])  # box-frame x, times q2
    ly = np.array([-s, c, s * cx - c * cy])
    hit = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    for sign in (1.0, -1.0):  # q2 > 0, then q2 < 0: each test is then l . q >= 0 for an l
        w, sq = sign * m[3], sign * q2
        tests = np.stack([sq, w, w - m[2], w + m[2], hx * sq - lx, hx * sq + lx, hy * sq - ly, hy * sq + ly]) @ coef
        a = tests[:, 0][:, None] + tests[:, 2][:, None] * y[None, :]  # per test, per row: a + b x >= 0
        b = tests[:, 1][:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            root = -a / b
        lo = np.max(np.where(b > 0, root, -np.inf), axis=0)
        hi = np.min(np.where(b < 0, root, np.inf), axis=0)
        flat = np.all((b != 0) | (a >= 0), axis=0)  # tests independent of x must hold outright
        rows = flat & (lo <= hi)
        if rows.any():
            hit |= rows[:, None] & (x[None, :] >= lo[:, None]) & (x[None, :] <= hi[:, None])
    if not hit.any():
        return None
    dist = None
    if depth:  # in float32, like the depth buffer it is compared with
        kw, kq = m[3] @ coef, q2 @ coef
        x32 = x.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            num = (kw[0] + kw[2] * y).astype(np.float32)[:, None] + np.float32(kw[1]) * x32[None, :]
            dist = num / ((kq[0] + kq[2] * y).astype(np.float32)[:, None] + np.float32(kq[1]) * x32[None, :])
    return slice(r0, r1), slice(c0, c1), hit, dist


_CORNERS = ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0))


#: An open box's top face is filled in where TinyRenderer drew something farther than this
#: behind it (metres; the depth buffer's float precision): what stands on the face stays.
LID_DEPTH_SLACK = 1e-3


def floor_map(camera: Camera, floors: Sequence[tuple[Sequence[float], Sequence[float]]]) -> np.ndarray:
    """Per pixel, the index of the first of ``floors`` (axis-aligned boxes ``(half extents,
    centre)``; the one with the highest top wins) whose top face the pixel's ray meets within the
    camera's clip range (:func:`plane_hits`), or -1."""
    out = np.full((camera.height, camera.width), -1, dtype=np.int8)
    order = sorted(range(len(floors)), key=lambda i: -(floors[i][1][2] + floors[i][0][2]))
    for i in order:
        hits = plane_hits(camera, floors[i][0], floors[i][1], depth=False)
        if hits is None:
            continue
        rows, cols, hit, _ = hits
        window = out[rows, cols]
        window[hit & (window < 0)] = i
    return out


def _recall(cache: OrderedDict, key: Any) -> Any:
    """``cache[key]`` (now the most recently used) or None."""
    hit = cache.get(key)
    if hit is not None:
        cache.move_to_end(key)
    return hit


def _keep(cache: OrderedDict, key: Any, value: Any, size: int) -> Any:
    """Stores ``value`` as ``cache[key]``, dropping the least recently used beyond ``size``."""
    cache[key] = value
    while len(cache) > size:
        cache.popitem(last=False)
    return value


def _words(colours: Sequence[Sequence[int]]) -> np.ndarray:
    """RGB colours as opaque RGBA pixel words (the layout of TinyRenderer's buffer)."""
    rgba = np.array([[*c[:3], 255] for c in colours], dtype=np.uint8).reshape(-1, 4)
    return rgba.view(np.uint32)[:, 0]


_FLOOR_COLOURS: dict[tuple, tuple[int, int, int]] = {}


def floor_colour(rgba: Sequence[float]) -> tuple[int, int, int]:
    """The colour TinyRenderer gives an upward face of colour ``rgba`` under :data:`LIGHT` (the
    same over the whole face and from any view: a directional light and no visible highlight),
    read once per process from a probe render of such a face."""
    key = tuple(float(c) for c in rgba)
    hit = _FLOOR_COLOURS.get(key)
    if hit is None:
        cid = pybullet.connect(pybullet.DIRECT)
        try:
            vis = pybullet.createVisualShape(
                pybullet.GEOM_BOX, halfExtents=[5.0, 5.0, 0.002], rgbaColor=list(key), physicsClientId=cid
            )
            pybullet.createMultiBody(0.0, -1, vis, [0.0, 0.0, -0.002], physicsClientId=cid)
            cam = Camera((0.0, 0.0, 3.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 40.0, 0.05, 50.0, 8, 8)
            _, _, px, _, _ = pybullet.getCameraImage(
                8,
                8,
                list(cam.view),
                list(cam.projection),
                renderer=pybullet.ER_TINY_RENDERER,
                physicsClientId=cid,
                **LIGHT,
            )
            c = np.asarray(px, dtype=np.uint8).reshape(8, 8, 4)[4, 4, :3]
            hit = _FLOOR_COLOURS[key] = (int(c[0]), int(c[1]), int(c[2]))
        finally:
            pybullet.disconnect(physicsClientId=cid)
    return hit


def _marker_box(p: np.ndarray, style: Any, labelled: bool) -> tuple[float, float, float, float]:
    """A box around a start/goal marker and its label (either side of it), for tags to avoid."""
    r = style.marker_radius * 1.6
    reach = r + (4 + 3.2 * style.font_size if labelled else 0)
    return (float(p[0]) - reach, float(p[1]) - r, float(p[0]) + reach, float(p[1]) + r)


def _measured(drawn: tuple[Image.Image | None, list[float] | None]) -> list[float]:
    assert drawn[1] is not None  # measure=True
    return drawn[1]


def _drawn(drawn: tuple[Image.Image | None, list[float] | None]) -> Image.Image:
    assert drawn[0] is not None  # a frame with pixels
    return drawn[0]


def _config_path(c: Any) -> np.ndarray:
    path = c.path if hasattr(c, "path") else c
    arr = np.asarray(path, dtype=float)
    if arr.ndim != 2 or len(arr) < 1 or not np.all(np.isfinite(arr)):
        raise RenderError("a candidate's path must be a finite (m, dof) array")
    return arr


class Renderer:
    """Renders one problem: owns its PyBullet world and caches backgrounds and cameras.

    Use as a context manager (or call :meth:`close`)::

        with Renderer(problem) as r:
            images = r.render(candidates, layout="single")
    """

    def __init__(self, problem: Any, *, cache_size: int = 8, view: RobotView | None = None) -> None:
        """``view``: the :class:`RobotView` (PyBullet world, robot, floors) of an earlier renderer
        of a problem with the same scene and robot, to reuse instead of building one (see
        :func:`shared_renderer`); the renderer then does not close it."""
        self.problem = problem
        self.task = problem.task
        self._closed = False
        self._owns_view = view is None
        if view is None:
            view = view_for(problem)
        else:
            view.retarget(problem)
        self.view: RobotView = view
        self.world = self.view.world
        self.robot_body = self.view.robot_body
        cid = self.world.client
        tops = [pybullet.getAABB(b, -1, physicsClientId=cid)[1][2] for b in self.world.body_to_object]
        self._scene_top = float(max(tops)) if tops else 0.0
        # the floors are not bodies of the world: flat, uniformly lit faces, filled in per pixel
        # (:func:`floor_map`) where TinyRenderer drew nothing — what it would draw there itself
        self._floors = [
            (tuple(float(v) for v in half), tuple(float(v) for v in centre), floor_colour(rgba))
            for half, centre, rgba in self.view.floors()
        ]
        #: the colour (an RGBA word) a sky pixel gets, by floor index + 1 (0: no floor)
        self._sky_fill = _words([SKY] + [colour for _, _, colour in self._floors])
        # the top faces of the world's open boxes (:class:`~vlmplan.sim.scene.PyBulletScene`
        # ``open_boxes``), filled in per pixel in front of whatever TinyRenderer drew behind them
        self._lids = [
            (
                tuple(s / 2 for s in box.size),
                tuple(float(v) for v in box.center),
                float(box.yaw),
                _words([floor_colour(rgba)])[0],
                body,
            )
            for body, box, rgba in self.world.open_tops
        ]
        self._sky: OrderedDict[tuple, np.ndarray] = OrderedDict()  # _sky_words per camera
        self._lid_cache: OrderedDict[tuple, list] = OrderedDict()  # _lid_hits per camera
        self._bg: OrderedDict[tuple, Frame] = OrderedDict()
        self._seen: dict[str, float] | None = None  # what the last overlay left of each object
        self._segs: OrderedDict[int, tuple[np.ndarray, np.ndarray, dict]] = OrderedDict()  # _seg_index
        self._cams: OrderedDict[tuple, dict[str, Camera]] = OrderedDict()
        self._cache_size = int(cache_size)
        self.pose_robot(None)

    # ------------------------------------------------------------------ lifecycle
    @property
    def closed(self) -> bool:
        return self._closed or self.world.client < 0

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent); a borrowed view (``view=``) stays open
        for its owner, but this renderer draws no more (a pooled world may by then show
        another problem's scene)."""
        self._closed = True
        if self._owns_view:
            self.world.close()
        self._bg.clear()
        self._cams.clear()
        self._segs.clear()
        self._sky.clear()
        self._lid_cache.clear()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ robot and trails
    def pose_robot(self, config: Sequence[float] | None) -> None:
        """Put the robot at ``config``: ``(x, y)`` or ``(x, y, yaw)`` for the base, a joint vector
        for the arm; ``None`` is the start pose (the base facing the goal)."""
        self.view.pose_robot(config)

    def trail(self, candidate: Any) -> Trail:
        """The world polyline drawn for a candidate (a :class:`~vlmplan.Candidate` or a bare path)."""
        trail = getattr(candidate, "trail", None)
        return self.view.trail(_config_path(candidate), None if trail is None else np.asarray(trail, dtype=float))

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """World points of the start and goal markers."""
        return self.view.endpoints()

    def trail_colors(self, k: int, colors: Sequence[Any] | None = None) -> list[tuple[str, tuple[int, int, int]]]:
        """The ``(name, rgb)`` of each of ``k`` trails (``colors`` given, or :func:`palette_for`
        the scene and the robot)."""
        return resolve_colors(colors, self.problem.scene, k, extra_colors=self.view.robot_colors)

    def _trails(self, candidates: Iterable[Any]) -> list[Trail]:
        return [c if isinstance(c, Trail) else self.trail(c) for c in candidates]

    # ------------------------------------------------------------------ cameras
    def cameras(
        self, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1], candidates: Iterable[Any] | None = None
    ) -> dict[str, Camera]:
        """The camera presets (``"perspective"``, ``"top"``) for this image size, fitted so the
        start, the goal, the robot and the trails of ``candidates`` (if given) are in view. Cached."""
        trails = self._trails(candidates or [])
        digest = hashlib.sha1()
        for t in trails:
            digest.update(np.ascontiguousarray(t.points).tobytes())
            digest.update(b"|")
        # the fit depends on the aspect ratio only: other sizes of one aspect reuse it
        key = (round(width / height, 2), digest.hexdigest())
        hit = _recall(self._cams, key)
        if hit is not None:
            return {n: c if c.size == (width, height) else c.resized(width, height) for n, c in hit.items()}
        it = self.view.interest(trails)
        persp = self.view.perspective(it, width, height)
        top = top_camera(it["top"], width, height, up=it["up"], scene_top=self._scene_top)
        cams = _keep(self._cams, key, {"perspective": persp, "top": top}, 4 * self._cache_size)
        return dict(cams)

    def camera(self, camera: str | Camera, width: int, height: int, candidates: Iterable[Any] | None = None) -> Camera:
        """A preset by name (see :meth:`cameras`) or a given :class:`Camera` at this size."""
        if isinstance(camera, Camera):
            return camera if camera.size == (width, height) else camera.resized(width, height)
        cams = self.cameras(width, height, candidates)
        if camera not in cams:
            raise RenderError(f"unknown camera preset '{camera}'; presets: {sorted(cams)}")
        return cams[camera]

    # ------------------------------------------------------------------ rendering
    def _render(self, camera: Camera) -> Frame:
        cid = self.world.client
        if cid < 0 or self._closed:
            raise RenderError("this Renderer is closed")
        w, h = camera.width, camera.height
        _, _, rgba, depth, seg = pybullet.getCameraImage(
            w,
            h,
            list(camera.view),
            list(camera.projection),
            renderer=pybullet.ER_TINY_RENDERER,
            physicsClientId=cid,
            **LIGHT,
        )
        # the pixels as one RGBA word each (a copy: pybullet's buffer is not ours to paint)
        words = np.array(rgba, dtype=np.uint8).reshape(h, w, 4).view(np.uint32)[:, :, 0]
        seg = np.array(seg).reshape(h, w)
        depth = camera.linear_depth(np.asarray(depth, dtype=np.float32).reshape(h, w))
        for hits, (_, _, _, colour, body) in zip(self._lid_hits(camera), self._lids):
            if hits is None:
                continue
            rows, cols, hit, dist = hits
            assert dist is not None
            win_words, win_seg, win_depth = words[rows, cols], seg[rows, cols], depth[rows, cols]
            # in front of what was drawn there (the sky, the box's own far sides: never its
            # nearer sides, which end at the face's edge, nor what stands on it)
            paint = hit & ((win_seg < 0) | (win_depth > dist + LID_DEPTH_SLACK))
            win_words[paint] = colour
            win_seg[paint] = body
            win_depth[paint] = dist[paint]
        sky = seg < 0
        np.copyto(words, self._sky_words(camera), where=sky)
        robot = seg == self.robot_body
        np.copyto(depth, np.float32(np.inf), where=sky | robot)
        rgb = words.view(np.uint8).reshape(h, w, 4)[:, :, :3].copy()
        return Frame(rgb, depth, camera, robot, seg)

    def _lid_hits(self, camera: Camera) -> list[tuple[slice, slice, np.ndarray, np.ndarray | None] | None]:
        """:func:`plane_hits` of every open box's top face seen by ``camera``, cached per camera
        (a gallery renders many robot poses from one camera)."""
        hit = _recall(self._lid_cache, camera.key)
        if hit is None:
            hits = [plane_hits(camera, half, centre, yaw) for half, centre, yaw, _, _ in self._lids]
            hit = _keep(self._lid_cache, camera.key, hits, self._cache_size)
        return hit

    def _sky_words(self, camera: Camera) -> np.ndarray:
        """Per pixel, the colour (an RGBA word) a pixel where TinyRenderer drew nothing gets:
        the first floor whose top face the camera sees there (:func:`floor_map`), else the sky;
        cached per camera."""
        hit = _recall(self._sky, camera.key)
        if hit is None:
            fmap = floor_map(camera, [(half, centre) for half, centre, _ in self._floors])
            hit = _keep(self._sky, camera.key, self._sky_fill[fmap.astype(np.intp) + 1], self._cache_size)
        return hit

    def background(self, camera: Camera) -> Frame:
        """The scene with the robot at its start pose, seen by ``camera`` (rendered once, cached)."""
        hit = _recall(self._bg, camera.key)
        if hit is not None:
            return hit
        self.pose_robot(None)
        return _keep(self._bg, camera.key, self._render(camera), self._cache_size)

    def adopt_background(self, camera: Camera, frame: Frame) -> None:
        """Takes ``frame`` as :meth:`background` of ``camera``: a background this problem's scene
        rendered elsewhere (another process of the same build rendered it with the same world and
        camera, so its pixels are the ones :meth:`background` would render)."""
        if frame.rgb is None or frame.rgb.shape[:2] != (camera.height, camera.width):
            got = None if frame.rgb is None else frame.rgb.shape[:2][::-1]
            raise RenderError(f"a background for a {camera.width}x{camera.height} camera, got {got}")
        _keep(self._bg, camera.key, replace(frame, camera=camera), self._cache_size)

    def frame(self, camera: Camera, config: Sequence[float]) -> Frame:
        """A fresh render with the robot at ``config`` (not cached)."""
        self.pose_robot(config)
        try:
            return self._render(camera)
        finally:
            self.pose_robot(None)

    # ------------------------------------------------------------------ overlay
    def _overlay(
        self,
        frame: Frame,
        trails: Sequence[Trail],
        entries: Sequence[tuple[str, tuple[int, int, int]]],
        *,
        legend: bool,
        labels: bool = True,
        ring: tuple[np.ndarray, tuple[int, int, int]] | None = None,
        tag: str | None = None,
        show_start: bool = True,
        show_goal: bool = True,
        spare_robot: bool = False,
        order: Sequence[int] | None = None,
        tags: Sequence[str] = (),
        measure: bool = False,
    ) -> tuple[Image.Image | None, list[float] | None]:
        """Draws the trails (in the z-``order`` given, first at the bottom; default the given
        order), markers, object ``tags`` and legend over ``frame``; with ``measure`` also returns
        each trail's visible fraction (see :meth:`visibility`). ``frame.rgb`` None: measure only."""
        cam = frame.camera
        style = _ov.Style.for_size(cam.width, cam.height)
        img = Image.fromarray(frame.rgb) if frame.rgb is not None else None
        base = ImageDraw.Draw(img) if img is not None else None
        mask = _ov.owner_mask((cam.width, cam.height), len(trails)) if measure else None
        draw: Any = _ov.OwnerDraw(base, mask) if mask is not None else base
        k = len(trails)
        z = list(range(k)) if order is None else [int(i) for i in order]
        if sorted(z) != list(range(k)):
            raise RenderError(f"a draw order must be a permutation of 0..{k - 1}, got {list(order or [])}")
        screens = [_sc.ScreenTrail.of(cam, t.points) for t in trails]
        if not spare_robot and img is not None:  # lines own no pixel: nothing to measure
            for i in z:
                _ov.draw_line(draw, screens[i], entries[i][1], style.line_width)
        raw = _sc.trail_dots([screens[i] for i in z], style.dot_spacing)  # by rank in the z-order
        kept = _sc.place_dots([screens[i] for i in z], style.dot_spacing, style.dot_radius, raw=raw)
        avoid = [np.zeros((0, 2))]
        for rank, i in enumerate(z):
            xy, w = kept[rank]
            hidden = _sc.hidden_mask(xy, w, frame.occluder_depth)
            if spare_robot and frame.robot_mask is not None and len(xy):  # leave the robot uncovered
                keep = ~_sc.sample_mask(frame.robot_mask, xy)
                xy, hidden = xy[keep], hidden[keep]
            if mask is not None:
                draw.owner = i + 1
            _ov.draw_dots(draw, xy, hidden, entries[i][1], style.dot_radius)
            avoid.append(xy)
        if mask is not None:
            draw.owner = draw.overlay
        if ring is not None:
            p = cam.pixels(ring[0][None])[0]
            if np.all(np.isfinite(p)):
                _ov.draw_ring(draw, p, style.marker_radius * 1.6, ring[1])
        start, goal = self.endpoints()
        sp, gp = cam.pixels(np.vstack([start, goal]))
        taken: list[tuple[float, float, float, float]] = []  # boxes tags must not cover
        if show_goal and np.all(np.isfinite(gp)):
            _ov.draw_goal(draw, gp, style, cam.width, label=labels)
            avoid.append(gp[None])
            taken.append(_marker_box(gp, style, labels))
        if show_start and np.all(np.isfinite(sp)):
            _ov.draw_start(draw, sp, style, cam.width, label=labels, radius=self.view.footprint_px(cam, start))
            avoid.append(sp[None])
            taken.append(_marker_box(sp, style, labels))
        legend_box: tuple[float, float, float, float] | None = None
        if legend and entries:
            names = [n for n, _ in entries]
            measure_draw = draw if draw is not None else ImageDraw.Draw(Image.new("RGB", (1, 1)))
            bw, bh, _ = _ov.legend_size(measure_draw, names, style, cam.width - 8)
            # the legend keeps off the tagged objects' label points (each one's top centre, where
            # its tag goes) first, then off the dots (a named wardrobe under the legend was
            # unreadable in a top view)
            labels_at = None
            if tags:
                labels_at = np.array([self._label_point(cam, oid) for oid in tags])
                labels_at = labels_at[np.all(np.isfinite(labels_at), axis=1)]
            corner = _ov.best_corner((cam.width, cam.height), (bw, bh), np.vstack(avoid), 4, keep_clear=labels_at)
            _ov.draw_legend(draw, entries, style, corner, cam.width - 8)
            legend_box = (corner[0], corner[1], corner[0] + bw, corner[1] + bh)
            taken.append(legend_box)
        if measure:
            self._seen = self._objects_seen(frame, legend_box)
        for text, anchor in self._tag_anchors(cam, tags, frame, legend_box):
            tag_size = _ov.tag_box(draw, text, style)
            box = _ov.place_tag(anchor, tag_size, (cam.width, cam.height), np.vstack(avoid), taken)
            if box is not None:
                _ov.draw_tag(draw, box, text, style)
                taken.append(box)
        if tag:
            size = max(8, style.font_size)
            draw.text(
                (3, 2),
                tag,
                font=_ov.font(size),
                fill=_ov.OUTLINE,
                anchor="la",
                stroke_width=max(1, size // 7),
                stroke_fill=_ov.WHITE,
            )
        if mask is None:
            return img, None
        owners = _ov.owner_counts(mask, k)
        fractions = []
        for i in range(k):
            raw_xy, raw_w = raw[z.index(i)]
            if not len(raw_xy):
                fractions.append(0.0)
                continue
            inside = (
                (raw_xy[:, 0] >= 0) & (raw_xy[:, 0] < cam.width) & (raw_xy[:, 1] >= 0) & (raw_xy[:, 1] < cam.height)
            )
            hidden = _sc.hidden_mask(raw_xy, raw_w, frame.occluder_depth)
            alone = _ov.ink(raw_xy[inside], hidden[inside], style.dot_radius, (cam.width, cam.height))
            owned = int(owners[i + 1])
            fractions.append(min(1.0, owned / alone) * float(inside.mean()) if alone else 0.0)
        return img, fractions

    def _seg_index(self, seg: np.ndarray) -> tuple[np.ndarray, dict[int, tuple[np.ndarray, np.ndarray]]]:
        """Of a segmentation (a background's, measured again for every draw order): its pixels
        per body id (below the highest object body) and, filled in as asked, each body's pixel
        coordinates (row-major). Kept while the segmentation is among the last few."""
        hit = _recall(self._segs, id(seg))
        if hit is None or hit[0] is not seg:  # an id outlives its array: check it is this one
            top = max(self.world.object_to_body.values(), default=-1) + 1
            ids = seg[(seg >= 0) & (seg < top)]
            hit = _keep(self._segs, id(seg), (seg, np.bincount(ids.ravel(), minlength=top), {}), 2 * self._cache_size)
        return hit[1], hit[2]

    def _object_pixels(
        self, frame: Frame, oid: str, legend_box: tuple[float, float, float, float] | None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Where object ``oid`` shows in a rendered frame (not behind other objects, the robot or
        the legend): its pixels' rows and columns, row-major; None when the frame has no
        segmentation (a measure-only frame)."""
        if frame.seg is None:
            return None
        body = self.world.object_to_body.get(oid)
        if body is None:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        _, pixels = self._seg_index(frame.seg)
        if body not in pixels:
            rows, cols = np.nonzero(frame.seg == body)
            pixels[body] = (rows, cols)
        ys, xs = pixels[body]
        if legend_box is not None:
            x0, y0, x1, y1 = (max(int(round(v)), 0) for v in legend_box)
            keep = ~((xs >= x0) & (xs < x1) & (ys >= y0) & (ys < y1))
            ys, xs = ys[keep], xs[keep]
        return ys, xs

    def _objects_seen(
        self, frame: Frame, legend_box: tuple[float, float, float, float] | None
    ) -> dict[str, float] | None:
        """Each object's share of the image: its pixels in the segmentation, less those under
        the legend (one count over the image per segmentation, not one mask per object)."""
        if frame.seg is None:
            return None
        seg = frame.seg
        bodies = self.world.object_to_body
        top = max(bodies.values(), default=-1) + 1
        seen, _ = self._seg_index(seg)
        if legend_box is not None:
            x0, y0, x1, y1 = (int(round(v)) for v in legend_box)
            under = seg[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)]
            seen = seen - np.bincount(under[(under >= 0) & (under < top)].ravel(), minlength=top)
        area = float(seg.size)
        return {oid: float(seen[body]) / area for oid, body in bodies.items()}

    def _label_point(self, cam: Camera, oid: str) -> np.ndarray:
        """Where object ``oid``'s tag goes unless that point is covered: the top centre of its
        shape, in image pixels (NaN behind the eye)."""
        obj = self.problem.scene.object(oid)
        return cam.pixels(np.array([[obj.center[0], obj.center[1], obj.z_range()[1]]]))[0]

    def _tag_anchors(
        self,
        cam: Camera,
        tags: Sequence[str],
        frame: Frame | None = None,
        legend_box: tuple[float, float, float, float] | None = None,
    ) -> list[tuple[str, np.ndarray]]:
        """(text, image point) of each object to tag: its label at the top of its shape — or,
        when the render shows that point covered (by another object, the robot or the legend),
        at the object's visible pixel nearest it; an object the render does not show at all gets
        no tag in that image."""
        out = []
        for oid in tags:
            obj = self.problem.scene.object(oid)
            p = self._label_point(cam, oid)
            where = self._object_pixels(frame, str(obj.id), legend_box) if frame is not None else None
            if where is not None:
                ys, xs = where
                if not len(xs):
                    continue
                px = p if np.all(np.isfinite(p)) else np.array([cam.width / 2, cam.height / 2])
                i = int(np.argmin((xs - px[0]) ** 2 + (ys - px[1]) ** 2))
                row, col = int(round(px[1])), int(round(px[0]))
                shown = 0 <= row < cam.height and 0 <= col < cam.width and bool(np.any((ys == row) & (xs == col)))
                if not shown:
                    p = np.array([float(xs[i]), float(ys[i])])
                out.append((obj.label.replace("_", " "), p))
            elif np.all(np.isfinite(p)) and 0 <= p[0] < cam.width and 0 <= p[1] < cam.height:
                out.append((obj.label.replace("_", " "), p))
        return out

    def visibility(
        self,
        candidates: Iterable[Any],
        layout: str = "single",
        camera: str | Camera | None = None,
        width: int | None = None,
        height: int | None = None,
        order: Sequence[int] | None = None,
        tags: Sequence[str] = (),
        colors: Sequence[Any] | None = None,
        legend: bool = True,
        scene_depth: bool = False,
    ) -> list[list[float]]:
        """How much of each trail shows in each image of a layout (``single``, ``single_top``,
        ``multi``), without drawing the images: per image, per candidate drawn in it, the share
        of its dots' pixels that are on top once everything is drawn (trails drawn later, the
        markers, object tags and legend cover them; dots off the image or dropped where trails
        overlap count as hidden). With ``scene_depth`` the scene's depth is rendered (once per
        camera, cached) so dots behind scene objects are the hollow rings the images draw: the
        shares are then exactly those :meth:`render_and_measure` measures on the real images;
        without it no scene is rendered and such dots count as drawn in full."""
        trails, entries, frame, kind = self._measure_frame(
            candidates, layout, camera, width, height, colors, scene_depth
        )
        if kind == "single":
            return [
                _measured(self._overlay(frame, trails, entries, legend=legend, order=order, tags=tags, measure=True))
            ]
        return [
            _measured(self._overlay(frame, [t], [e], legend=legend, tags=tags, measure=True))
            for t, e in zip(trails, entries)
        ]

    def measure(
        self,
        candidates: Iterable[Any],
        layout: str = "single",
        camera: str | Camera | None = None,
        width: int | None = None,
        height: int | None = None,
        order: Sequence[int] | None = None,
        tags: Sequence[str] = (),
        colors: Sequence[Any] | None = None,
        legend: bool = True,
        scene_depth: bool = True,
    ) -> tuple[list[float], dict[str, float] | None]:
        """Of a single-image layout (``single``, ``single_top``), in one pass: each trail's
        visible share (:meth:`visibility`) and each object's share of the image
        (:meth:`object_visibility`; None without ``scene_depth``, when no scene is rendered)."""
        trails, entries, frame, kind = self._measure_frame(
            candidates, layout, camera, width, height, colors, scene_depth
        )
        if kind != "single":
            raise RenderError(f"trails and objects are measured in single-image layouts, not '{layout}'")
        fractions = _measured(
            self._overlay(frame, trails, entries, legend=legend, order=order, tags=tags, measure=True)
        )
        return fractions, (dict(self._seen) if self._seen is not None else None)

    def object_visibility(
        self,
        candidates: Iterable[Any],
        layout: str = "single",
        camera: str | Camera | None = None,
        width: int | None = None,
        height: int | None = None,
        order: Sequence[int] | None = None,
        tags: Sequence[str] = (),
        colors: Sequence[Any] | None = None,
        legend: bool = True,
    ) -> dict[str, float]:
        """How much of a single-image layout's picture (``single``, ``single_top``) each scene
        object shows in: the share of the image's pixels where the render sees it, not behind
        other objects or the robot, and not under the legend. An object the instruction names
        that shows in none cannot be found by anyone looking."""
        _, seen = self.measure(candidates, layout, camera, width, height, order, tags, colors, legend, True)
        assert seen is not None  # the scene was rendered
        return seen

    def _measure_frame(
        self,
        candidates: Iterable[Any],
        layout: str,
        camera: str | Camera | None,
        width: int | None,
        height: int | None,
        colors: Sequence[Any] | None,
        scene_depth: bool,
    ) -> tuple[list[Trail], list, Frame, str]:
        """What a measure draws on: the trails, their colours, the layout's kind and a frame with
        no pixels (the scene's depth and segmentation with ``scene_depth``, else none)."""
        trails = self._trails(candidates)
        entries = self.trail_colors(len(trails), colors)
        cam, kind = self._layout_camera(layout, camera, width, height, None, trails)
        bg = self.background(cam) if scene_depth else None
        frame = Frame(None, bg.occluder_depth if bg else None, cam, None, bg.seg if bg else None)  # type: ignore[arg-type]
        return trails, entries, frame, kind

    def _layout_camera(
        self,
        layout: str,
        camera: str | Camera | None,
        width: int | None,
        height: int | None,
        max_pixels: int | None,
        trails: list[Trail],
    ) -> tuple[Any, str]:
        """The camera (a :class:`Camera`, or for a gallery the preset name) and renderer kind of a
        layout at the asked size."""
        spec = LAYOUTS.get(layout)
        if spec is None:
            raise RenderError(f"unknown layout '{layout}'; use one of {sorted(LAYOUTS)}")
        kind = spec.kind
        if camera is None:
            camera = spec.camera or (self.view.gallery_camera if kind == "gallery" else "perspective")
        if camera == "follow" and kind != "gallery":
            raise RenderError("the 'follow' camera moves with the robot: use it with layout='gallery'")
        if kind == "gallery":
            return camera, kind
        if width is None and height is None:
            width, height = camera.size if isinstance(camera, Camera) else DEFAULT_SIZE
        elif width is None or height is None:
            base = camera.aspect if isinstance(camera, Camera) else DEFAULT_SIZE[0] / DEFAULT_SIZE[1]
            width = width if width is not None else int(round(height * base))  # type: ignore[operator]
            height = height if height is not None else int(round(width / base))
        w, h = image_size(width, height, max_pixels)
        return self.camera(camera, w, h, trails), kind

    def _draw_layout(
        self,
        candidates: Iterable[Any],
        layout: str,
        camera: str | Camera | None,
        width: int | None,
        height: int | None,
        max_pixels: int | None,
        colors: Sequence[Any] | None,
        frames: int,
        legend: bool,
        order: Sequence[int] | None,
        tags: Sequence[str],
        measure: bool,
    ) -> tuple[list[Image.Image], list[list[float]] | None]:
        """The images of a layout and, with ``measure`` (not for a gallery), each trail's visible
        fraction in each of them."""
        trails = self._trails(candidates)
        entries = self.trail_colors(len(trails), colors)
        cam, kind = self._layout_camera(layout, camera, width, height, max_pixels, trails)
        if kind == "gallery":
            return [self._gallery(trails, entries, cam, width, height, max_pixels, frames)], None
        bg = self.background(cam)
        if kind == "single":
            drawn = [self._overlay(bg, trails, entries, legend=legend, order=order, tags=tags, measure=measure)]
        else:
            drawn = [
                self._overlay(bg, [t], [e], legend=legend, tags=tags, measure=measure) for t, e in zip(trails, entries)
            ]
        images = [_drawn(d) for d in drawn]
        return images, ([f for _, f in drawn] if measure else None)  # type: ignore[misc]

    def render_and_measure(
        self,
        candidates: Iterable[Any],
        layout: str = "single",
        camera: str | Camera | None = None,
        width: int | None = None,
        height: int | None = None,
        max_pixels: int | None = None,
        colors: Sequence[Any] | None = None,
        frames: int = 4,
        legend: bool = True,
        order: Sequence[int] | None = None,
        tags: Sequence[str] = (),
    ) -> tuple[list[Image.Image], list[list[float]] | None]:
        """:meth:`render`, and how much of each trail shows in each image (as :meth:`visibility`
        measures, on the real images: dots behind objects are the hollow rings drawn); None for a
        gallery."""
        return self._draw_layout(
            candidates, layout, camera, width, height, max_pixels, colors, frames, legend, order, tags, True
        )

    def render(
        self,
        candidates: Iterable[Any],
        layout: str = "single",
        camera: str | Camera | None = None,
        width: int | None = None,
        height: int | None = None,
        max_pixels: int | None = None,
        colors: Sequence[Any] | None = None,
        frames: int = 4,
        legend: bool = True,
        order: Sequence[int] | None = None,
        tags: Sequence[str] = (),
    ) -> list[Image.Image]:
        """Images of ``candidates`` in a layout of :data:`~vlmplan.render.layouts.LAYOUTS` (see
        :func:`vlmplan.render.render`); ``order``: the trails' z-order in single images (first at
        the bottom; default the candidates' order); ``tags``: ids of objects to label."""
        return self._draw_layout(
            candidates, layout, camera, width, height, max_pixels, colors, frames, legend, order, tags, False
        )[0]

    def gallery_geometry(
        self, rows: int, frames: int, width: int | None, height: int | None, max_pixels: int | None
    ) -> dict[str, int]:
        """Sizes of a gallery: total ``width``/``height``, label column, gap, frame size."""
        if frames < 2:
            raise RenderError(f"a gallery row needs at least 2 frames, got {frames}")
        rows = max(rows, 1)
        W = int(width) if width is not None else DEFAULT_GALLERY_WIDTH

        def parts(W: int) -> tuple[int, int, int]:
            unit = max(0.45, W / 1024)
            label = max(56, int(round(W * 0.1)))
            gap = max(1, int(round(3 * unit)))
            fw = (W - label - gap * (frames + 1)) // frames
            return label, gap, fw

        label, gap, fw = parts(W)
        H = int(height) if height is not None else rows * int(round(fw * 0.75)) + gap * (rows + 1)
        W, H = image_size(W, H, max_pixels)
        label, gap, fw = parts(W)
        fh = (H - gap * (rows + 1)) // rows
        if fw < 16 or fh < 12:
            raise RenderError(
                f"a {W}x{H} gallery of {rows} rows x {frames} frames leaves frames of {fw}x{fh} px; "
                "make it larger or use fewer frames"
            )
        return {"width": W, "height": H, "label": label, "gap": gap, "frame_width": fw, "frame_height": fh}

    def _gallery(
        self,
        trails: list[Trail],
        entries: list,
        camera: str | Camera,
        width: int | None,
        height: int | None,
        max_pixels: int | None,
        frames: int,
    ) -> Image.Image:
        if not trails:
            raise RenderError("a gallery needs at least one candidate")
        g = self.gallery_geometry(len(trails), int(frames), width, height, max_pixels)
        W, H, fw, fh, gap, label = g["width"], g["height"], g["frame_width"], g["frame_height"], g["gap"], g["label"]
        canvas = Image.new("RGB", (W, H), GALLERY_BG)
        follow = camera == "follow"
        if follow and not hasattr(self.view, "follow"):
            raise RenderError("the 'follow' camera is for navigation problems")
        cam = None if follow else self.camera(camera, fw, fh, trails)
        label_size = max(10, int(round(min(label / 4.6, fh / 4.5))))
        renders: dict[tuple, Frame] = {}  # identical poses (every arm row starts and ends alike) render once
        for r, (trail, entry) in enumerate(zip(trails, entries)):
            y = gap + r * (fh + gap)
            _ov.draw_row_label(canvas, (0, y, label, y + fh), entry[0], entry[1], label_size)
            for j in range(int(frames)):
                s = trail.arc[-1] * j / (int(frames) - 1)
                pose, point = self.view.gallery_pose(trail, float(s))
                fcam = cam if cam is not None else self.view.follow(pose, fw, fh)  # type: ignore[attr-defined]
                key = (fcam.key, tuple(round(v, 9) for v in pose))
                frame = renders.get(key)
                if frame is None:
                    frame = renders[key] = self.frame(fcam, pose)
                # a ring marks the robot's point when the view is wide (in a follow view the robot is
                # big and in the middle); the start/goal marker under the robot is left out
                img, _ = self._overlay(
                    frame,
                    [trail],
                    [entry],
                    legend=False,
                    labels=False,
                    ring=None if follow else (point, entry[1]),
                    tag=str(j + 1),
                    show_start=j != 0 or not follow,
                    show_goal=j != int(frames) - 1 or not follow,
                    spare_robot=True,
                )
                assert img is not None  # a frame with pixels draws an image
                canvas.paste(img, (label + gap + j * (fw + gap), y))
        return canvas


# ------------------------------------------------------------------------------------ module API
_SHARED: OrderedDict[int, tuple[weakref.ref, Renderer]] = OrderedDict()
_SHARED_MAX = 4


def renderer_for(problem: Any) -> Renderer:
    """A :class:`Renderer` for ``problem`` kept in a small module cache (the last 4 problems, by
    object identity), so repeated :func:`render` calls on one problem reuse its world, cameras
    and background renders. :func:`clear_cache` closes them."""
    key = id(problem)
    hit = _SHARED.get(key)
    if hit is not None and hit[0]() is problem and not hit[1].closed:
        _SHARED.move_to_end(key)
        return hit[1]
    if hit is not None:
        hit[1].close()
    r = Renderer(problem)
    try:
        ref = weakref.ref(problem)
    except TypeError:  # not weak-referenceable: do not share
        return r
    _SHARED[key] = (ref, r)
    while len(_SHARED) > _SHARED_MAX:
        _, (_, old) = _SHARED.popitem(last=False)
        old.close()
    return r


def clear_cache() -> None:
    """Close the renderers kept by :func:`renderer_for` and the worlds kept by
    :func:`shared_renderer`."""
    while _SHARED:
        _, (_, r) = _SHARED.popitem()
        r.close()
    while _WORLDS:
        _, view = _WORLDS.popitem()
        view.world.close()


#: Robot views (PyBullet world, robot, floors) kept by :func:`shared_renderer`, by world key.
_WORLDS: OrderedDict[str, RobotView] = OrderedDict()
#: How many worlds :func:`shared_renderer` keeps. One: a world is ~31 MiB (a home and the Husky) to
#: ~35 MiB (a table and the light Panda; 130 MB with pybullet_data's full meshes), mostly the
#: PyBullet client itself, and the default config's problems cycle through 25 scenes, so only a
#: pool of all of them would hit (~0.8 GiB a worker for ~25 ms a problem). A problem of another
#: scene rebuilds the kept world in its client (:func:`_pool_miss`) instead of starting a client.
WORLD_POOL_SIZE = 1


def world_key(problem: Any) -> str:
    """What a problem's rendered world depends on: its scene and robot (everything of
    :func:`vlmplan.problems.problem_to_dict` but the start and goal)."""
    import json

    from ..problems import problem_to_dict

    d = problem_to_dict(problem)
    d.pop("start", None)
    d.pop("goal", None)
    return hashlib.sha1(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


@contextmanager
def shared_renderer(problem: Any) -> Iterator[Renderer]:
    """A :class:`Renderer` for ``problem`` on a PyBullet world this process keeps for its scene
    and robot (the last :data:`WORLD_POOL_SIZE` of them): rendering many problems of one scene
    (the jitters of a base problem differ only in start and goal) then builds the world (the
    scene's bodies, the Panda's meshes) once, not per problem.
    The renderer's own caches (cameras, backgrounds) are per problem and dropped on exit; what it
    draws is what a fresh :class:`Renderer` draws (the same world, bodies and poses)."""
    key = world_key(problem)
    view = _WORLDS.pop(key, None)
    if view is None or view.world.client < 0:
        view = _pool_miss(problem)  # owned by the pool, not by the renderer
    r = Renderer(problem, view=view)
    ok = False
    try:
        yield r
        ok = True
    finally:
        r.close()
        if ok:  # a renderer that failed midway may leave its world posed oddly: not kept
            r.view.pose_robot(None)
            _WORLDS[key] = r.view
            while len(_WORLDS) > WORLD_POOL_SIZE:
                _, old = _WORLDS.popitem(last=False)
                old.world.close()
        else:
            r.view.world.close()


def _pool_miss(problem: Any) -> RobotView:
    """A view of ``problem`` the pool does not hold: while the pool is full, its least recently
    used view of the same kind rebuilt for ``problem`` in its own PyBullet client (the world a
    new view would build, :meth:`~vlmplan.render.robots.RobotView.rebuild`), else a new one."""
    kind = VIEWS.get(str(getattr(problem, "task", "")))
    if len(_WORLDS) >= WORLD_POOL_SIZE:
        for key, old in _WORLDS.items():
            if type(old) is kind and old.open_boxes == old.opens_boxes:
                del _WORLDS[key]
                try:
                    rebuilt = old.rebuild(problem)
                except BaseException:  # half built: not to be kept
                    old.world.close()
                    raise
                if rebuilt:
                    return old
                old.world.close()
                break
    return view_for(problem)


def _renderer(problem_or_renderer: Any) -> Renderer:
    return problem_or_renderer if isinstance(problem_or_renderer, Renderer) else renderer_for(problem_or_renderer)


def render(
    problem_or_renderer: Any,
    candidates: Iterable[Any],
    layout: str = "single",
    camera: str | Camera | None = None,
    width: int | None = None,
    height: int | None = None,
    max_pixels: int | None = None,
    colors: Sequence[Any] | None = None,
    frames: int = 4,
    legend: bool = True,
) -> list[Image.Image]:
    """Render candidate trails over the problem's scene.

    ``problem_or_renderer``: a :class:`~vlmplan.NavigationProblem` / :class:`~vlmplan.ArmProblem`
    (a renderer is kept for it, :func:`renderer_for`) or a :class:`Renderer`.
    ``candidates``: :class:`~vlmplan.Candidate` objects (or bare configuration paths), in the order
    that gets the colours. ``layout``: a name of :data:`~vlmplan.render.layouts.LAYOUTS` —
    ``"single"`` → 1 image, ``"single_top"`` → 1 image from the top camera, ``"multi"`` → one per
    candidate, ``"gallery"`` → 1 image of one row per candidate and ``frames`` robot poses per row.
    ``camera``: ``"perspective"``, ``"top"``, a :class:`Camera`, or (navigation galleries only)
    ``"follow"``, a third-person view behind the robot in each frame (:func:`follow_camera`);
    ``None`` means the layout's camera (``"follow"`` for a navigation gallery, whose base is a few
    pixels wide in a view of the whole route). Size: ``width × height`` (default 640 × 480, or the
    Camera's own size; a gallery defaults to 1024 wide with 4:3 frames), scaled down to
    ``max_pixels`` if given. ``colors``: palette names, ``(name, rgb)`` pairs or RGB triples, one
    per candidate (default :func:`palette_for` the scene). ``legend``: the colour-name box on
    single/multi images.
    """
    return _renderer(problem_or_renderer).render(
        candidates,
        layout=layout,
        camera=camera,
        width=width,
        height=height,
        max_pixels=max_pixels,
        colors=colors,
        frames=frames,
        legend=legend,
    )


def camera_presets(
    problem_or_renderer: Any,
    width: int = DEFAULT_SIZE[0],
    height: int = DEFAULT_SIZE[1],
    candidates: Iterable[Any] | None = None,
) -> dict[str, Camera]:
    """The ``{"perspective": Camera, "top": Camera}`` presets of a problem at this size, fitted to
    the trails of ``candidates`` when given (what :func:`render` uses for those candidates)."""
    return _renderer(problem_or_renderer).cameras(width, height, candidates)


def trail_colors(
    problem_or_renderer: Any, k: int, colors: Sequence[Any] | None = None
) -> list[tuple[str, tuple[int, int, int]]]:
    """The ``(name, rgb)`` :func:`render` gives each of ``k`` candidates."""
    return _renderer(problem_or_renderer).trail_colors(k, colors)
