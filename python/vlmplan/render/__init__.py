"""Rendering stage: camera images of a problem's scene with candidate trails drawn on top.

    import vlmplan
    from vlmplan.render import Renderer, render, save_images

    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    shown = vlmplan.cluster(vlmplan.sample(problem, n=50, seed=0), k=6, seed=0)
    with Renderer(problem) as r:                       # one PyBullet world, cached backgrounds
        single = r.render(shown, "single")             # [1 image, 640 x 480]
        multi = r.render(shown, "multi", camera="top") # [6 images]
        gallery = r.render(shown, "gallery", max_pixels=1_000_000)
        names = r.trail_colors(len(shown))             # [("red", (230, 25, 35)), ...] in candidate order
    save_images(single + multi + gallery, "out", prefix="sofa_to_bed")

A :class:`Renderer` owns one headless PyBullet world (:class:`vlmplan.sim.PyBulletWorld`, a
``DIRECT`` client) built from the problem's scene, plus a floor, and the robot: the Franka Panda
with its real meshes for arm problems, pybullet_data's Husky (scaled so its length is the robot's
diameter ``2 · robot_radius``, repainted grey so it clashes with no trail colour) for navigation.
Images come from PyBullet's CPU ``ER_TINY_RENDERER``; the trails are drawn afterwards in 2D with
Pillow, at the pixels the same view/projection matrices give (:mod:`vlmplan.render.camera`, which
also describes the camera presets ``"perspective"`` and ``"top"``).

Layouts (:func:`render`):

* ``"single"`` — one image, every trail a dotted line in its own named colour (:data:`PALETTE`,
  skipping colours close to the scene's own, :func:`palette_for`), start (a white ring around the
  robot's start, with a black centre point) and goal (a white star) marked and labelled, a legend
  naming the colours in the image corner that covers the fewest dots;
* ``"multi"`` — one such image per trail (same camera and background for all);
* ``"gallery"`` — one row per trail, labelled with its colour name written in that colour, each
  row ``frames`` (≥ 2, default 4) renders of the robot posed at evenly spaced points along its
  path (by arc length: metres for the base, radians in joint space for the arm; frame 1 is the
  start, the last the goal), the row's trail drawn on each and the robot's point ringed. For
  navigation the default gallery camera is ``"follow"`` (behind and above the robot, which is a
  few pixels wide in a view of the whole route); for the arm it is ``"perspective"``.

Trails: navigation → the base path at :data:`TRAIL_HEIGHT` above the floor; manipulation → the
end-effector path (the joint path densified to :data:`ARM_TRAIL_STEP` rad, then forward kinematics,
so the dots follow the real curve between waypoints). Dots are spaced evenly along the trail in
image space (so a smoothed path with few waypoints still gets a full dotted line); where trails
overlap the colours take turns (:func:`vlmplan.render.overlay.place_dots`); dots behind an object
(depth test against the rendered depth buffer; the robot itself never counts) are drawn as hollow
rings.

Size: ``width × height`` exactly, or scaled down (aspect kept, sizes floored) until
``width · height ≤ max_pixels``; images are *rendered* at the final size, never resampled.

Cost: the background (scene + robot at its start pose, no trails) is rendered once per camera and
size and cached in the :class:`Renderer`; every further single/multi image is a copy of it plus
the overlay (a few ms). Camera presets are fitted to the trails given (cached per aspect ratio),
so all images of one candidate set share one camera and background. Gallery frames are full
renders (the robot moves); identical poses within a gallery (every arm row starts and ends at the
same configuration) are rendered once. :func:`render` given a problem keeps a renderer for it
(:func:`renderer_for`), so repeated calls reuse all of this too.

Determinism: TinyRenderer, numpy and Pillow are deterministic and :func:`save_images` writes PNGs
without metadata, so the same inputs give the same bytes (checked across processes).

"""

from __future__ import annotations

import hashlib
import math
import os
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import pybullet
import pybullet_data
from PIL import Image, ImageDraw

from .._util import quiet_output
from ..scene import Scene
from ..sim import PyBulletWorld
from . import overlay as _ov
from .camera import PIXEL_OFFSET, Camera, arm_perspective, fit_view, follow_camera, nav_perspective, top_camera
from .palette import MIN_SCENE_DELTA_E, PALETTE, delta_e, palette_for, resolve_colors, scene_colors, srgb_to_lab

LAYOUTS = ("single", "multi", "gallery")
#: Height (m) above the floor at which navigation trails are drawn.
TRAIL_HEIGHT = 0.05
#: Joint-space step (rad) to which arm paths are densified before forward kinematics.
ARM_TRAIL_STEP = 0.03
#: Margin (m) around the start, goal and trails of the floor region the navigation cameras show.
NAV_REGION_MARGIN = 1.5
#: Margin (m) around the arm's trails within which object tops are kept in the arm cameras' view.
ARM_CONTEXT_MARGIN = 0.2
#: Points per trail whose visibility the camera presets ray-test.
VIS_SAMPLES = 30
#: Arc length (m) before and after a gallery frame's point over which the base's heading is taken.
HEADING_LOOKAHEAD = 1.0
#: Default size of single and multi images.
DEFAULT_SIZE = (640, 480)
#: Default width of a gallery (its height follows from 4:3 frames).
DEFAULT_GALLERY_WIDTH = 1024

SKY = (205, 214, 226)
FLOOR_RGBA = (0.93, 0.92, 0.89, 1.0)
GROUND_RGBA = (0.79, 0.78, 0.75, 1.0)
GALLERY_BG = (244, 244, 244)
#: TinyRenderer lighting (a fixed light from above-left-front; no shadows).
LIGHT = {"lightDirection": [-2.0, -3.0, 6.0], "lightAmbientCoeff": 0.6, "lightDiffuseCoeff": 0.5,
         "lightSpecularCoeff": 0.05, "shadow": 0}

HUSKY_URDF = os.path.join(pybullet_data.getDataPath(), "husky", "husky.urdf")
#: Length (m, bumper to bumper) of the unscaled Husky chassis, measured from its link AABBs.
HUSKY_LENGTH = 1.01
#: Husky repaint by link name: a dark chassis, light top plate, black wheels.
HUSKY_COLORS = {"base_link": (0.28, 0.29, 0.31, 1.0), "top_plate_link": (0.78, 0.79, 0.80, 1.0),
                "user_rail_link": (0.55, 0.56, 0.58, 1.0), "front_bumper_link": (0.55, 0.56, 0.58, 1.0),
                "rear_bumper_link": (0.55, 0.56, 0.58, 1.0)}
HUSKY_WHEEL = (0.08, 0.08, 0.09, 1.0)


@dataclass
class Frame:
    """A rendered image before the overlay: RGB pixels, the depth of occluding scene geometry
    (metres along the viewing axis; ``inf`` where only floor, sky or the robot is) and the camera."""

    rgb: np.ndarray
    occluder_depth: np.ndarray
    camera: Camera
    robot_mask: np.ndarray | None = None  # True where the robot is


@dataclass(frozen=True)
class Trail:
    """A candidate prepared for drawing: world points of its trail, and for the gallery the
    configuration path with its cumulative arc length."""

    points: np.ndarray  # (n, 3) world xyz
    configs: np.ndarray  # (m, dof) configuration path (xy for navigation)
    arc: np.ndarray  # (m,) cumulative arc length of configs


def image_size(width: int, height: int, max_pixels: int | None = None) -> tuple[int, int]:
    """``(width, height)``, or scaled down with the aspect kept (floored) so that
    ``width · height <= max_pixels``."""
    w, h = int(width), int(height)
    if w < 1 or h < 1:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    if max_pixels is None or w * h <= max_pixels:
        return w, h
    if max_pixels < 1:
        raise ValueError(f"max_pixels must be positive, got {max_pixels}")
    s = math.sqrt(max_pixels / (w * h))
    w2, h2 = max(1, int(math.floor(w * s))), max(1, int(math.floor(h * s)))
    while w2 * h2 > max_pixels:
        if w2 >= h2 and w2 > 1:
            w2 -= 1
        else:
            h2 -= 1
    return w2, h2


def _config_path(c: Any) -> np.ndarray:
    path = c.path if hasattr(c, "path") else c
    arr = np.asarray(path, dtype=float)
    if arr.ndim != 2 or len(arr) < 1 or not np.all(np.isfinite(arr)):
        raise ValueError("a candidate's path must be a finite (m, dof) array")
    return arr


def _arc(path: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1) if len(path) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(seg)])


def _interp(path: np.ndarray, arc: np.ndarray, s: float) -> tuple[np.ndarray, int]:
    """The point at arc length ``s`` and the index of its segment."""
    if len(path) == 1 or arc[-1] <= 0:
        return path[0].copy(), 0
    s = min(max(s, 0.0), float(arc[-1]))
    i = int(np.searchsorted(arc, s, side="right") - 1)
    i = min(max(i, 0), len(path) - 2)
    seg = arc[i + 1] - arc[i]
    t = (s - arc[i]) / seg if seg > 0 else 0.0
    return path[i] + t * (path[i + 1] - path[i]), i


def _densify(path: np.ndarray, step: float) -> np.ndarray:
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / step)))
        t = (np.arange(1, n + 1) / n)[:, None]
        out.append(a + t * (b - a))
    return np.vstack(out)


class Renderer:
    """Renders one problem: owns its PyBullet world and caches backgrounds and cameras.

    Use as a context manager (or call :meth:`close`)::

        with Renderer(problem) as r:
            images = r.render(candidates, layout="single")
    """

    def __init__(self, problem: Any, *, cache_size: int = 8) -> None:
        self.problem = problem
        self.task = problem.task
        if self.task not in ("navigation", "manipulation"):
            raise ValueError(f"unknown task {self.task!r}")
        scene: Scene = problem.scene
        if self.task == "manipulation":
            self.world = PyBulletWorld(scene, arm_base=problem.base, arm_base_yaw=float(problem.base_yaw),
                                       finger_opening=float(problem.finger_opening))
            self.robot_body = int(self.world.arm)  # type: ignore[arg-type]
        else:
            self.world = PyBulletWorld(scene)
            self.robot_body = self._load_husky(float(problem.robot_radius))
        self._cid = self.world.client
        tops = [pybullet.getAABB(b, -1, physicsClientId=self._cid)[1][2] for b in self.world.body_to_object]
        self._scene_top = float(max(tops)) if tops else 0.0
        self._floor_bodies = self._add_floor()
        self._bg: OrderedDict[tuple, Frame] = OrderedDict()
        self._cams: OrderedDict[tuple, dict[str, Camera]] = OrderedDict()
        self._cache_size = int(cache_size)
        self._pose = None
        self.pose_robot(None)

    # ------------------------------------------------------------------ lifecycle
    @property
    def closed(self) -> bool:
        return self.world.client < 0

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        self.world.close()
        self._bg.clear()

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ world set-up
    def _load_husky(self, radius: float) -> int:
        cid = self.world.client
        scale = 2.0 * radius / HUSKY_LENGTH
        with quiet_output():  # the Husky URDF has links without inertia: Bullet prints a warning each
            body = pybullet.loadURDF(HUSKY_URDF, [0.0, 0.0, 0.0], useFixedBase=True, globalScaling=scale,
                                     physicsClientId=cid)
        if body < 0:  # pragma: no cover - pybullet_data ships it
            raise RuntimeError(f"PyBullet could not load {HUSKY_URDF}")
        names = {-1: pybullet.getBodyInfo(body, physicsClientId=cid)[0].decode()}
        for j in range(pybullet.getNumJoints(body, physicsClientId=cid)):
            names[j] = pybullet.getJointInfo(body, j, physicsClientId=cid)[12].decode()
        for link, name in names.items():
            rgba = HUSKY_WHEEL if "wheel" in name else HUSKY_COLORS.get(name)
            if rgba is not None:
                pybullet.changeVisualShape(body, link, rgbaColor=list(rgba), physicsClientId=cid)
        self.robot_height = 0.40 * scale
        return body

    def _add_floor(self) -> list[int]:
        cid = self.world.client
        (x0, y0), (x1, y1) = self.problem.scene.bounds
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        ext = max(x1 - x0, y1 - y0)
        bodies = []
        half = ext * 3 + 20.0
        vis = pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=[half, half, 0.002], rgbaColor=list(GROUND_RGBA),
                                         physicsClientId=cid)
        bodies.append(pybullet.createMultiBody(0.0, -1, vis, [cx, cy, -0.006], physicsClientId=cid))
        if self.task == "navigation":  # the floor inside the scene's bounds, a shade lighter
            vis = pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=[(x1 - x0) / 2, (y1 - y0) / 2, 0.002],
                                             rgbaColor=list(FLOOR_RGBA), physicsClientId=cid)
            bodies.append(pybullet.createMultiBody(0.0, -1, vis, [cx, cy, -0.002], physicsClientId=cid))
        return bodies

    # ------------------------------------------------------------------ robot
    def _start_yaw(self) -> float:
        sx, sy = self.problem.start
        gx, gy = self.problem.goal
        return math.atan2(gy - sy, gx - sx)

    def pose_robot(self, config: Sequence[float] | None) -> None:
        """Put the robot at ``config``: ``(x, y)`` or ``(x, y, yaw)`` for the base, a joint vector
        for the arm; ``None`` is the start pose (the base facing the goal)."""
        cid = self.world.client
        if self.task == "manipulation":
            q = self.problem.start if config is None else config
            self.world.set_arm(q)
            self._pose = tuple(float(v) for v in q)
            return
        if config is None:
            x, y = self.problem.start
            yaw = self._start_yaw()
        else:
            x, y = float(config[0]), float(config[1])
            yaw = float(config[2]) if len(config) > 2 else self._start_yaw()
        pybullet.resetBasePositionAndOrientation(self.robot_body, [x, y, 0.0],
                                                 pybullet.getQuaternionFromEuler([0.0, 0.0, yaw]), physicsClientId=cid)
        self._pose = (x, y, yaw)

    def end_effector(self, q: Sequence[float]) -> np.ndarray:
        """Tool point of the arm at ``q`` (the Rust core's forward kinematics, as in ``ee_path``)."""
        return np.asarray(self.problem.world.end_effector(list(map(float, q))), dtype=float)

    # ------------------------------------------------------------------ trails
    def trail(self, candidate: Any) -> Trail:
        """The world polyline drawn for a candidate (a :class:`~vlmplan.Candidate` or a bare path)."""
        path = _config_path(candidate)
        if self.task == "navigation":
            if path.shape[1] < 2:
                raise ValueError(f"a navigation path must have x, y columns, got shape {path.shape}")
            xy = path[:, :2]
            pts = np.column_stack([xy, np.full(len(xy), TRAIL_HEIGHT)])
            return Trail(pts, xy, _arc(xy))
        if path.shape[1] != 7:
            raise ValueError(f"an arm path must have 7 joint columns, got shape {path.shape}")
        dense = _densify(path, ARM_TRAIL_STEP)
        ee = np.asarray(self.problem.world.end_effector_path(np.ascontiguousarray(dense)), dtype=float)
        return Trail(ee, path, _arc(path))

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """World points of the start and goal markers."""
        if self.task == "navigation":
            s, g = self.problem.start, self.problem.goal
            return np.array([s[0], s[1], TRAIL_HEIGHT]), np.array([g[0], g[1], TRAIL_HEIGHT])
        return self.end_effector(self.problem.start), self.end_effector(self.problem.goal)

    def trail_colors(self, k: int, colors: Sequence[Any] | None = None) -> list[tuple[str, tuple[int, int, int]]]:
        """The ``(name, rgb)`` of each of ``k`` trails (``colors`` given, or :func:`palette_for`
        the scene and the robot)."""
        robot = [(71, 74, 79), (199, 201, 204)] if self.task == "navigation" else [(235, 235, 235)]
        return resolve_colors(colors, self.problem.scene, k, extra_colors=robot)

    # ------------------------------------------------------------------ cameras
    def _interest(self, trails: Sequence[Trail]) -> dict[str, Any]:
        start, goal = self.endpoints()
        tpts = [t.points for t in trails]
        allp = np.vstack([start[None], goal[None]] + tpts)
        if self.task == "navigation":
            (bx0, by0), (bx1, by1) = self.problem.scene.bounds
            m = NAV_REGION_MARGIN
            x0, y0 = max(bx0, allp[:, 0].min() - m), max(by0, allp[:, 1].min() - m)
            x1, y1 = min(bx1, allp[:, 0].max() + m), min(by1, allp[:, 1].max() + m)
            region = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
            r = float(self.problem.robot_radius)
            h = self.robot_height
            robot = np.array([[start[0] + dx, start[1] + dy, z] for dx in (-r, r) for dy in (-r, r) for z in (0.0, h)])
            fit = np.vstack([region, robot] + tpts)
            vis = [start[None], goal[None]]
            for t in tpts:
                d = _densify(t, 0.25) if len(t) > 1 else t
                vis.append(d[np.linspace(0, len(d) - 1, min(len(d), VIS_SAMPLES)).round().astype(int)])
            if not tpts:  # no trails: the straight line and a grid of the region
                vis.append(np.linspace(start, goal, 20))
                gx, gy = np.meshgrid(np.linspace(x0, x1, 7), np.linspace(y0, y1, 7))
                vis.append(np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, TRAIL_HEIGHT)]))
            return {"fit": fit, "vis": np.vstack(vis), "region": region, "top": fit, "up": (0.0, 1.0, 0.0)}
        cid = self.world.client
        arm = self.robot_body
        self.pose_robot(None)
        boxes = [pybullet.getAABB(arm, i, physicsClientId=cid) for i in range(-1, pybullet.getNumJoints(arm, physicsClientId=cid))]
        lo = np.min([b[0] for b in boxes], axis=0)
        hi = np.max([b[1] for b in boxes], axis=0)
        arm_box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        # the top faces of the objects under and around the trails, clipped to a window 0.2 m
        # around them (a table shows as the part of its top the arm works over)
        m = ARM_CONTEXT_MARGIN
        wlo, whi = allp.min(axis=0) - m, allp.max(axis=0) + m
        tops = []
        for obj in self.problem.scene.objects:
            body = self.world.object_to_body[obj.id]  # type: ignore[index]
            (olo, ohi) = pybullet.getAABB(body, -1, physicsClientId=cid)
            lx, hx = max(olo[0], wlo[0]), min(ohi[0], whi[0])
            ly, hy = max(olo[1], wlo[1]), min(ohi[1], whi[1])
            if lx <= hx and ly <= hy and ohi[2] <= whi[2] + 0.5:
                tops += [[x, y, ohi[2]] for x in (lx, hx) for y in (ly, hy)]
        fit = np.vstack([allp, arm_box] + ([np.array(tops)] if tops else []))
        vis = np.vstack([start[None], goal[None]]
                        + [t[np.linspace(0, len(t) - 1, min(len(t), VIS_SAMPLES)).round().astype(int)] for t in tpts])
        yaw = float(self.problem.base_yaw)
        return {"fit": fit, "vis": vis, "region": None, "top": fit, "up": (math.cos(yaw), math.sin(yaw), 0.0)}

    def cameras(self, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1],
                candidates: Iterable[Any] | None = None) -> dict[str, Camera]:
        """The camera presets (``"perspective"``, ``"top"``) for this image size, fitted so the
        start, the goal, the robot and the trails of ``candidates`` (if given) are in view. Cached."""
        trails = [c if isinstance(c, Trail) else self.trail(c) for c in (candidates or [])]
        digest = hashlib.sha1()
        for t in trails:
            digest.update(np.ascontiguousarray(t.points).tobytes())
            digest.update(b"|")
        # the fit depends on the aspect ratio only: other sizes of one aspect reuse it
        key = (round(width / height, 2), digest.hexdigest())
        hit = self._cams.get(key)
        if hit is not None:
            self._cams.move_to_end(key)
            return {n: c if c.size == (width, height) else c.resized(width, height) for n, c in hit.items()}
        it = self._interest(trails)
        if self.task == "navigation":
            persp = nav_perspective(self.problem.scene.bounds, it["region"], it["fit"], it["vis"], width, height,
                                    client=self.world.client, ignore_bodies=[self.robot_body, *self._floor_bodies])
        else:
            self.pose_robot(None)
            persp = arm_perspective(self.problem.base, float(self.problem.base_yaw), it["fit"], it["vis"], width, height,
                                    client=self.world.client, ignore_bodies=self._floor_bodies)
        top = top_camera(it["top"], width, height, up=it["up"], scene_top=self._scene_top)
        cams = {"perspective": persp, "top": top}
        self._cams[key] = cams
        while len(self._cams) > 4 * self._cache_size:
            self._cams.popitem(last=False)
        return dict(cams)

    def camera(self, camera: str | Camera, width: int, height: int, candidates: Iterable[Any] | None = None) -> Camera:
        """A preset by name (see :meth:`cameras`) or a given :class:`Camera` at this size."""
        if isinstance(camera, Camera):
            return camera if camera.size == (width, height) else camera.resized(width, height)
        cams = self.cameras(width, height, candidates)
        if camera not in cams:
            raise ValueError(f"unknown camera preset '{camera}'; presets: {sorted(cams)}")
        return cams[camera]

    # ------------------------------------------------------------------ rendering
    def _render(self, camera: Camera) -> Frame:
        cid = self.world.client
        if cid < 0:
            raise RuntimeError("this Renderer is closed")
        w, h = camera.width, camera.height
        _, _, rgba, depth, seg = pybullet.getCameraImage(w, h, list(camera.view), list(camera.projection),
                                                         renderer=pybullet.ER_TINY_RENDERER, physicsClientId=cid,
                                                         **LIGHT)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
        seg = np.asarray(seg).reshape(h, w)
        depth = camera.linear_depth(np.asarray(depth, dtype=np.float32).reshape(h, w)).astype(np.float32)
        sky = seg < 0
        rgb[sky] = SKY
        free = sky | (seg == self.robot_body)
        for b in self._floor_bodies:
            free |= seg == b
        robot = seg == self.robot_body
        depth[free] = np.inf
        return Frame(rgb, depth, camera, robot)

    def background(self, camera: Camera) -> Frame:
        """The scene with the robot at its start pose, seen by ``camera`` (rendered once, cached)."""
        key = camera.key
        hit = self._bg.get(key)
        if hit is not None:
            self._bg.move_to_end(key)
            return hit
        self.pose_robot(None)
        frame = self._render(camera)
        self._bg[key] = frame
        while len(self._bg) > self._cache_size:
            self._bg.popitem(last=False)
        return frame

    def frame(self, camera: Camera, config: Sequence[float]) -> Frame:
        """A fresh render with the robot at ``config`` (not cached)."""
        self.pose_robot(config)
        try:
            return self._render(camera)
        finally:
            self.pose_robot(None)

    # ------------------------------------------------------------------ overlay
    def _overlay(self, frame: Frame, trails: Sequence[Trail], entries: Sequence[tuple[str, tuple[int, int, int]]], *,
                 legend: bool, labels: bool = True, ring: tuple[np.ndarray, tuple[int, int, int]] | None = None,
                 tag: str | None = None, show_start: bool = True, show_goal: bool = True,
                 spare_robot: bool = False) -> Image.Image:
        cam = frame.camera
        style = _ov.Style.for_size(cam.width, cam.height)
        img = Image.fromarray(frame.rgb)
        draw = ImageDraw.Draw(img)
        screens = [_ov.ScreenTrail.of(cam, t.points) for t in trails]
        if not spare_robot:
            for s, (_, c) in zip(screens, entries):
                _ov.draw_line(draw, s, c, style.line_width)
        dots = _ov.place_dots(screens, style.dot_spacing, style.dot_radius)
        avoid = [np.zeros((0, 2))]
        for (xy, w), (_, c) in zip(dots, entries):
            hidden = _ov.hidden_mask(xy, w, frame.occluder_depth)
            if spare_robot and frame.robot_mask is not None and len(xy):  # leave the robot uncovered
                keep = ~_ov.sample_mask(frame.robot_mask, xy)
                xy, hidden = xy[keep], hidden[keep]
            _ov.draw_dots(draw, xy, hidden, c, style.dot_radius)
            avoid.append(xy)
        if ring is not None:
            p = cam.pixels(ring[0][None])[0]
            if np.all(np.isfinite(p)):
                _ov.draw_ring(draw, p, style.marker_radius * 1.6, ring[1])
        start, goal = self.endpoints()
        sp, gp = cam.pixels(np.vstack([start, goal]))
        if show_goal and np.all(np.isfinite(gp)):
            _ov.draw_goal(draw, gp, style, cam.width, label=labels)
            avoid.append(gp[None])
        if show_start and np.all(np.isfinite(sp)):
            _ov.draw_start(draw, sp, style, cam.width, label=labels, radius=self._footprint_px(cam, start))
            avoid.append(sp[None])
        if legend and entries:
            names = [n for n, _ in entries]
            bw, bh, _ = _ov.legend_size(draw, names, style, cam.width - 8)
            corner = _ov.best_corner((cam.width, cam.height), (bw, bh), np.vstack(avoid), 4)
            _ov.draw_legend(draw, entries, style, corner, cam.width - 8)
        if tag:
            size = max(8, style.font_size)
            draw.text((3, 2), tag, font=_ov.font(size), fill=_ov.OUTLINE, anchor="la",
                      stroke_width=max(1, size // 7), stroke_fill=_ov.WHITE)
        return img

    def _footprint_px(self, cam: Camera, centre: np.ndarray) -> float | None:
        """Image radius (px) of the navigation robot's disc at ``centre`` (+ 2 px), else None."""
        if self.task != "navigation":
            return None
        r = float(self.problem.robot_radius)
        ring = np.array([[centre[0] + r * math.cos(a), centre[1] + r * math.sin(a), 0.0]
                         for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)])
        uv = cam.pixels(ring)
        c = cam.pixels(np.array([[centre[0], centre[1], 0.0]]))[0]
        if not np.all(np.isfinite(uv)):
            return None
        return float(np.max(np.linalg.norm(uv - c, axis=1))) + 2.0

    def _trails(self, candidates: Iterable[Any]) -> list[Trail]:
        return [c if isinstance(c, Trail) else self.trail(c) for c in candidates]

    def render(self, candidates: Iterable[Any], layout: str = "single", camera: str | Camera | None = None,
               width: int | None = None, height: int | None = None, max_pixels: int | None = None,
               colors: Sequence[Any] | None = None, frames: int = 4, legend: bool = True) -> list[Image.Image]:
        """Images of ``candidates`` (see :func:`render`)."""
        if layout not in LAYOUTS:
            raise ValueError(f"unknown layout '{layout}'; use one of {LAYOUTS}")
        if camera is None:
            camera = "follow" if (layout == "gallery" and self.task == "navigation") else "perspective"
        if camera == "follow" and layout != "gallery":
            raise ValueError("the 'follow' camera moves with the robot: use it with layout='gallery'")
        trails = self._trails(candidates)
        entries = self.trail_colors(len(trails), colors)
        if layout == "gallery":
            return [self._gallery(trails, entries, camera, width, height, max_pixels, frames)]
        if width is None and height is None:
            width, height = camera.size if isinstance(camera, Camera) else DEFAULT_SIZE
        elif width is None or height is None:
            base = camera.aspect if isinstance(camera, Camera) else DEFAULT_SIZE[0] / DEFAULT_SIZE[1]
            width = width if width is not None else int(round(height * base))  # type: ignore[operator]
            height = height if height is not None else int(round(width / base))
        w, h = image_size(width, height, max_pixels)
        cam = self.camera(camera, w, h, trails)
        bg = self.background(cam)
        if layout == "single":
            return [self._overlay(bg, trails, entries, legend=legend)]
        return [self._overlay(bg, [t], [e], legend=legend) for t, e in zip(trails, entries)]

    def gallery_geometry(self, rows: int, frames: int, width: int | None, height: int | None,
                         max_pixels: int | None) -> dict[str, int]:
        """Sizes of a gallery: total ``width``/``height``, label column, gap, frame size."""
        if frames < 2:
            raise ValueError(f"a gallery row needs at least 2 frames, got {frames}")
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
            raise ValueError(f"a {W}x{H} gallery of {rows} rows x {frames} frames leaves frames of {fw}x{fh} px; "
                             "make it larger or use fewer frames")
        return {"width": W, "height": H, "label": label, "gap": gap, "frame_width": fw, "frame_height": fh}

    def _gallery(self, trails: list[Trail], entries: list, camera: str | Camera, width: int | None,
                 height: int | None, max_pixels: int | None, frames: int) -> Image.Image:
        if not trails:
            raise ValueError("a gallery needs at least one candidate")
        g = self.gallery_geometry(len(trails), int(frames), width, height, max_pixels)
        W, H, fw, fh, gap, label = g["width"], g["height"], g["frame_width"], g["frame_height"], g["gap"], g["label"]
        canvas = Image.new("RGB", (W, H), GALLERY_BG)
        follow = camera == "follow"
        if follow and self.task != "navigation":
            raise ValueError("the 'follow' camera is for navigation problems")
        cam = None if follow else self.camera(camera, fw, fh, trails)
        label_size = max(10, int(round(min(label / 4.6, fh / 4.5))))
        renders: dict[tuple, Frame] = {}  # identical poses (every arm row starts and ends alike) render once
        for r, (trail, entry) in enumerate(zip(trails, entries)):
            y = gap + r * (fh + gap)
            _ov.draw_row_label(canvas, (0, y, label, y + fh), entry[0], entry[1], label_size)
            for j in range(int(frames)):
                s = trail.arc[-1] * j / (int(frames) - 1)
                config, _ = _interp(trail.configs, trail.arc, float(s))
                if self.task == "navigation":
                    # heading: the path's direction over ±HEADING_LOOKAHEAD m around the point (a PRM
                    # path often starts with a short step backwards to its first roadmap node)
                    ahead = _interp(trail.configs, trail.arc, float(s) + HEADING_LOOKAHEAD)[0]
                    behind = _interp(trail.configs, trail.arc, float(s) - HEADING_LOOKAHEAD)[0]
                    d = ahead - behind
                    yaw = math.atan2(d[1], d[0]) if np.hypot(*d) > 1e-9 else self._start_yaw()
                    pose = (float(config[0]), float(config[1]), yaw)
                    point = np.array([config[0], config[1], TRAIL_HEIGHT])
                else:
                    pose = tuple(float(v) for v in config)
                    point = self.end_effector(config)
                fcam = cam if cam is not None else follow_camera(
                    pose[0], pose[1], pose[2], fw, fh, client=self.world.client,
                    ignore_bodies=[self.robot_body, *self._floor_bodies])
                key = (fcam.key, tuple(round(v, 9) for v in pose))
                frame = renders.get(key)
                if frame is None:
                    frame = renders[key] = self.frame(fcam, pose)
                # a ring marks the robot's point when the view is wide (in a follow view the robot is
                # big and in the middle); the start/goal marker under the robot is left out
                img = self._overlay(frame, [trail], [entry], legend=False, labels=False,
                                    ring=None if follow else (point, entry[1]), tag=str(j + 1),
                                    show_start=j != 0 or not follow, show_goal=j != int(frames) - 1 or not follow,
                                    spare_robot=True)
                canvas.paste(img, (label + gap + j * (fw + gap), y))
        return canvas


# ------------------------------------------------------------------------------------ module API
_SHARED: "OrderedDict[int, tuple[weakref.ref, Renderer]]" = OrderedDict()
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
    """Close the renderers kept by :func:`renderer_for`."""
    while _SHARED:
        _, (_, r) = _SHARED.popitem()
        r.close()


def render(problem_or_renderer: Any, candidates: Iterable[Any], layout: str = "single",
           camera: str | Camera | None = None, width: int | None = None, height: int | None = None,
           max_pixels: int | None = None, colors: Sequence[Any] | None = None, frames: int = 4,
           legend: bool = True) -> list[Image.Image]:
    """Render candidate trails over the problem's scene.

    ``problem_or_renderer``: a :class:`~vlmplan.NavigationProblem` / :class:`~vlmplan.ArmProblem`
    (a renderer is kept for it, :func:`renderer_for`) or a :class:`Renderer`.
    ``candidates``: :class:`~vlmplan.Candidate` objects (or bare configuration paths), in the order
    that gets the colours. ``layout``: ``"single"`` → 1 image, ``"multi"`` → one per candidate,
    ``"gallery"`` → 1 image of one row per candidate and ``frames`` robot poses per row.
    ``camera``: ``"perspective"``, ``"top"``, a :class:`Camera`, or (navigation galleries only)
    ``"follow"``, a third-person view behind the robot in each frame (:func:`follow_camera`);
    ``None`` means ``"follow"`` for a navigation gallery (the base is a few pixels wide in a view
    of the whole route) and ``"perspective"`` otherwise. Size: ``width × height``
    (default 640 × 480, or the Camera's own size; a gallery defaults to 1024 wide with 4:3
    frames), scaled down to ``max_pixels`` if given. ``colors``: palette names, ``(name, rgb)``
    pairs or RGB triples, one per candidate (default :func:`palette_for` the scene). ``legend``:
    the colour-name box on single/multi images.
    """
    r = problem_or_renderer if isinstance(problem_or_renderer, Renderer) else renderer_for(problem_or_renderer)
    return r.render(candidates, layout=layout, camera=camera, width=width, height=height, max_pixels=max_pixels,
                    colors=colors, frames=frames, legend=legend)


def camera_presets(problem_or_renderer: Any, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1],
                   candidates: Iterable[Any] | None = None) -> dict[str, Camera]:
    """The ``{"perspective": Camera, "top": Camera}`` presets of a problem at this size, fitted to
    the trails of ``candidates`` when given (what :func:`render` uses for those candidates)."""
    r = problem_or_renderer if isinstance(problem_or_renderer, Renderer) else renderer_for(problem_or_renderer)
    return r.cameras(width, height, candidates)


def trail_colors(problem_or_renderer: Any, k: int, colors: Sequence[Any] | None = None) -> list[tuple[str, tuple[int, int, int]]]:
    """The ``(name, rgb)`` :func:`render` gives each of ``k`` candidates."""
    r = problem_or_renderer if isinstance(problem_or_renderer, Renderer) else renderer_for(problem_or_renderer)
    return r.trail_colors(k, colors)


def save_images(images: Sequence[Image.Image], out_dir: str | Path, prefix: str = "render") -> list[Path]:
    """Write ``images`` as ``<out_dir>/<prefix>_<i>.png`` (index zero-padded to a common width;
    a single image is ``<prefix>.png``). PNGs carry no metadata (no time stamps), so identical
    images give identical files. Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    n = len(images)
    digits = max(1, len(str(n - 1)))
    for i, img in enumerate(images):
        name = f"{prefix}.png" if n == 1 else f"{prefix}_{i:0{digits}d}.png"
        p = out / name
        clean = Image.frombytes(img.mode, img.size, img.tobytes())  # drop any info/metadata
        clean.save(p, format="PNG", optimize=False, compress_level=6)
        paths.append(p)
    return paths


__all__ = [
    "Renderer", "render", "camera_presets", "trail_colors", "save_images", "renderer_for", "clear_cache",
    "image_size", "Camera", "Frame", "Trail", "PALETTE", "palette_for", "scene_colors", "delta_e", "srgb_to_lab",
    "MIN_SCENE_DELTA_E", "LAYOUTS", "TRAIL_HEIGHT", "PIXEL_OFFSET", "fit_view", "top_camera",
]
