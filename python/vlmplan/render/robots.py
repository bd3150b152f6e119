"""What the renderer does differently per task: the robot it shows, how a configuration poses it,
where its trail is drawn, what the cameras must keep in view, and how a gallery frame poses it.

:class:`NavigationView` shows pybullet_data's Husky (scaled so its length is the robot's diameter,
repainted grey) on a floor, its trail the base path a few centimetres above the floor;
:class:`ArmView` shows the Franka Panda with its real meshes, its trail the tool point.
:func:`view_for` picks one by the problem's task. The trails themselves come from the problem
(:meth:`vlmplan.problems.NavigationProblem.trail`), so what is drawn is what is scored.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._pybullet import pybullet
from .._util import quiet_output
from ..errors import RenderError
from ..problems import densify
from ..sim.scene import PANDA_LIGHT_URDF, PyBulletScene
from .camera import Camera, arm_perspective, follow_camera, nav_perspective

#: Height (m) above the floor at which navigation trails are drawn.
TRAIL_HEIGHT = 0.05
#: Margin (m) around the start, goal and trails of the floor region the navigation cameras show.
NAV_REGION_MARGIN = 1.5
#: Margin (m) around the arm's trails within which object tops are kept in the arm cameras' view.
ARM_CONTEXT_MARGIN = 0.2
#: Points per trail whose visibility the camera presets ray-test.
VIS_SAMPLES = 30
#: Arc length (m) before and after a gallery frame's point over which the base's heading is taken.
HEADING_LOOKAHEAD = 1.0

FLOOR_RGBA = (0.93, 0.92, 0.89, 1.0)
GROUND_RGBA = (0.79, 0.78, 0.75, 1.0)

#: pybullet_data's Husky with its meshes decimated to ~27% of their triangles (each mesh's extent
#: kept to 2 mm; ``tools/make_light_robots.py``): its wheels were 7,000 triangles each, half of a
#: follow-camera gallery frame's render time. Links, joints and colours are pybullet_data's.
HUSKY_URDF = os.path.join(os.path.dirname(os.path.dirname(__file__)), "assets", "husky_light", "husky.urdf")
#: Length (m, bumper to bumper) of the unscaled Husky chassis, measured from its link AABBs.
HUSKY_LENGTH = 1.01
#: Husky repaint by link name: a dark chassis, light top plate, black wheels.
HUSKY_COLORS = {
    "base_link": (0.28, 0.29, 0.31, 1.0),
    "top_plate_link": (0.78, 0.79, 0.80, 1.0),
    "user_rail_link": (0.55, 0.56, 0.58, 1.0),
    "front_bumper_link": (0.55, 0.56, 0.58, 1.0),
    "rear_bumper_link": (0.55, 0.56, 0.58, 1.0),
}
HUSKY_WHEEL = (0.08, 0.08, 0.09, 1.0)


@dataclass(frozen=True)
class Trail:
    """A candidate prepared for drawing: world points of its trail, and for the gallery the
    configuration path with its cumulative arc length."""

    points: np.ndarray  # (n, 3) world xyz
    configs: np.ndarray  # (m, dof) configuration path (xy for navigation)
    arc: np.ndarray  # (m,) cumulative arc length of configs


def arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative arc length along a polyline, starting at 0."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1) if len(path) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(seg)])


def interpolate(path: np.ndarray, arc: np.ndarray, s: float) -> tuple[np.ndarray, int]:
    """The point at arc length ``s`` and the index of its segment."""
    if len(path) == 1 or arc[-1] <= 0:
        return path[0].copy(), 0
    s = min(max(s, 0.0), float(arc[-1]))
    i = int(np.searchsorted(arc, s, side="right") - 1)
    i = min(max(i, 0), len(path) - 2)
    seg = arc[i + 1] - arc[i]
    t = (s - arc[i]) / seg if seg > 0 else 0.0
    return path[i] + t * (path[i + 1] - path[i]), i


def _sample(points: np.ndarray, count: int) -> np.ndarray:
    return points[np.linspace(0, len(points) - 1, min(len(points), count)).round().astype(int)]


class RobotView:
    """The task-specific half of a :class:`~vlmplan.render.Renderer` (see the module docs)."""

    #: Colours the trail palette must stay away from (the robot's own).
    robot_colors: tuple[tuple[int, int, int], ...] = ()
    #: The camera a gallery uses when none is asked for.
    gallery_camera: str = "perspective"
    #: Whether boxes are drawn open, their tops filled in by the renderer (see ``__init__``):
    #: where box tops fill much of an image (an arm's table: 60-80 % of its pixels, ~40 of a
    #: 640 x 480 image's ~60 ms), not where many small tops each cost a fill (a home's walls).
    opens_boxes: bool = False

    def __init__(self, problem: Any, *, open_boxes: bool | None = None) -> None:
        """``open_boxes``: boxes drawn without their tops, which the renderer fills in per pixel
        (:class:`~vlmplan.sim.scene.PyBulletScene`), or whole by TinyRenderer; None: the view's
        :attr:`opens_boxes`."""
        self.problem = problem
        self.open_boxes = type(self).opens_boxes if open_boxes is None else bool(open_boxes)
        self.world = self.make_world()
        self.robot_body = self.load_robot()
        self.pose: tuple[float, ...] | None = None

    def retarget(self, problem: Any) -> None:
        """Shows ``problem`` in this view's world: a problem with the same scene and robot (see
        :func:`vlmplan.render.shared_renderer`) and another start and goal."""
        self.problem = problem
        self.pose = None

    def rebuild(self, problem: Any) -> bool:
        """Makes this view the one ``type(self)(problem, open_boxes=self.open_boxes)`` would be,
        in this view's PyBullet client (:meth:`~vlmplan.sim.scene.PyBulletScene.rebuild`: the same
        bodies, ids and pixels, without a new client). False when it cannot: the view is then to
        be closed."""
        if self.world.client < 0:
            return False
        self.problem = problem
        self.pose = None
        if not self.world.rebuild(problem.scene, **self.world_args()):
            return False
        self.robot_body = self.load_robot()
        return self.robot_body == len(problem.scene.objects)

    # -- set-up
    def world_args(self) -> dict[str, Any]:
        """The :class:`~vlmplan.sim.scene.PyBulletScene` arguments of this view's problem beside
        its scene (the arm's placement, if the world holds the robot)."""
        return {}

    def make_world(self) -> PyBulletScene:
        return PyBulletScene(self.problem.scene, open_boxes=self.open_boxes, **self.world_args())

    def load_robot(self) -> int:  # pragma: no cover - overridden
        raise NotImplementedError

    def floors(self) -> list[tuple[list[float], list[float], tuple[float, float, float, float]]]:
        """``(half extents, centre, rgba)`` of the floor boxes under the scene (drawn by the
        renderer where TinyRenderer drew nothing: :func:`vlmplan.render.renderer.floor_map`)."""
        (x0, y0), (x1, y1) = self.problem.scene.bounds
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        half = max(x1 - x0, y1 - y0) * 3 + 20.0
        return [([half, half, 0.002], [cx, cy, -0.006], GROUND_RGBA)]

    # -- posing and trails
    def pose_robot(self, config: Sequence[float] | None) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def trail(self, path: np.ndarray, trail: np.ndarray | None = None) -> Trail:  # pragma: no cover - overridden
        """The drawn trail of a configuration path: ``trail`` (a candidate's own) or the
        problem's :meth:`~vlmplan.problems.NavigationProblem.trail` of ``path``."""
        raise NotImplementedError

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - overridden
        raise NotImplementedError

    def gallery_pose(self, trail: Trail, s: float) -> tuple[tuple[float, ...], np.ndarray]:  # pragma: no cover
        """The robot's pose at arc length ``s`` along a trail, and the world point to ring."""
        raise NotImplementedError

    # -- cameras
    def interest(self, trails: Sequence[Trail]) -> dict[str, Any]:  # pragma: no cover - overridden
        """Points the camera presets fit (``fit``), ray-test for visibility (``vis``), the floor
        region (``region``), the top view's points (``top``) and its up vector (``up``)."""
        raise NotImplementedError

    def perspective(self, it: dict[str, Any], width: int, height: int) -> Camera:  # pragma: no cover
        raise NotImplementedError

    def footprint_px(self, cam: Camera, centre: np.ndarray) -> float | None:
        """Image radius (px) of the robot's footprint at ``centre`` for the start marker, or None."""
        return None


class NavigationView(RobotView):
    robot_colors = ((71, 74, 79), (199, 201, 204))
    gallery_camera = "follow"

    def load_robot(self) -> int:
        cid = self.world.client
        scale = 2.0 * float(self.problem.robot_radius) / HUSKY_LENGTH
        with quiet_output():  # the Husky URDF has links without inertia: Bullet prints a warning each
            body = pybullet.loadURDF(
                HUSKY_URDF, [0.0, 0.0, 0.0], useFixedBase=True, globalScaling=scale, physicsClientId=cid
            )
        if body < 0:  # pragma: no cover - pybullet_data ships it
            raise RenderError(f"PyBullet could not load {HUSKY_URDF}")
        names = {-1: pybullet.getBodyInfo(body, physicsClientId=cid)[0].decode()}
        for j in range(pybullet.getNumJoints(body, physicsClientId=cid)):
            names[j] = pybullet.getJointInfo(body, j, physicsClientId=cid)[12].decode()
        for link, name in names.items():
            rgba = HUSKY_WHEEL if "wheel" in name else HUSKY_COLORS.get(name)
            if rgba is not None:
                pybullet.changeVisualShape(body, link, rgbaColor=list(rgba), physicsClientId=cid)
        self.robot_height = 0.40 * scale
        return body

    def floors(self) -> list[tuple[list[float], list[float], tuple[float, float, float, float]]]:
        (x0, y0), (x1, y1) = self.problem.scene.bounds
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        # the floor inside the scene's bounds, a shade lighter than the ground around it
        return super().floors() + [([(x1 - x0) / 2, (y1 - y0) / 2, 0.002], [cx, cy, -0.002], FLOOR_RGBA)]

    def _start_yaw(self) -> float:
        sx, sy = self.problem.start
        gx, gy = self.problem.goal
        return math.atan2(gy - sy, gx - sx)

    def pose_robot(self, config: Sequence[float] | None) -> None:
        """``(x, y)`` or ``(x, y, yaw)``; ``None``: the start, facing the goal."""
        if config is None:
            x, y = self.problem.start
            yaw = self._start_yaw()
        else:
            x, y = float(config[0]), float(config[1])
            yaw = float(config[2]) if len(config) > 2 else self._start_yaw()
        pybullet.resetBasePositionAndOrientation(
            self.robot_body,
            [x, y, 0.0],
            pybullet.getQuaternionFromEuler([0.0, 0.0, yaw]),
            physicsClientId=self.world.client,
        )
        self.pose = (x, y, yaw)

    def trail(self, path: np.ndarray, trail: np.ndarray | None = None) -> Trail:
        if path.shape[1] < 2:
            raise RenderError(f"a navigation path must have x, y columns, got shape {path.shape}")
        xy = self.problem.trail(path) if trail is None else trail
        pts = np.column_stack([xy, np.full(len(xy), TRAIL_HEIGHT)])
        return Trail(pts, xy, arc_length(xy))

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        s, g = self.problem.start, self.problem.goal
        return np.array([s[0], s[1], TRAIL_HEIGHT]), np.array([g[0], g[1], TRAIL_HEIGHT])

    def gallery_pose(self, trail: Trail, s: float) -> tuple[tuple[float, ...], np.ndarray]:
        config, _ = interpolate(trail.configs, trail.arc, s)
        # heading: the path's direction over ±HEADING_LOOKAHEAD m around the point (a PRM path
        # often starts with a short step backwards to its first roadmap node)
        ahead = interpolate(trail.configs, trail.arc, s + HEADING_LOOKAHEAD)[0]
        behind = interpolate(trail.configs, trail.arc, s - HEADING_LOOKAHEAD)[0]
        d = ahead - behind
        yaw = math.atan2(d[1], d[0]) if np.hypot(*d) > 1e-9 else self._start_yaw()
        return (float(config[0]), float(config[1]), yaw), np.array([config[0], config[1], TRAIL_HEIGHT])

    def follow(self, pose: tuple[float, ...], width: int, height: int) -> Camera:
        return follow_camera(
            pose[0],
            pose[1],
            pose[2],
            width,
            height,
            client=self.world.client,
            ignore_bodies=[self.robot_body],
        )

    def interest(self, trails: Sequence[Trail]) -> dict[str, Any]:
        start, goal = self.endpoints()
        tpts = [t.points for t in trails]
        allp = np.vstack([start[None], goal[None]] + tpts)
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
            vis.append(_sample(densify(t, 0.25) if len(t) > 1 else t, VIS_SAMPLES))
        if not tpts:  # no trails: the straight line and a grid of the region
            vis.append(np.linspace(start, goal, 20))
            gx, gy = np.meshgrid(np.linspace(x0, x1, 7), np.linspace(y0, y1, 7))
            vis.append(np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, TRAIL_HEIGHT)]))
        return {"fit": fit, "vis": np.vstack(vis), "region": region, "top": fit, "up": (0.0, 1.0, 0.0)}

    def perspective(self, it: dict[str, Any], width: int, height: int) -> Camera:
        return nav_perspective(
            self.problem.scene.bounds,
            it["region"],
            it["fit"],
            it["vis"],
            width,
            height,
            client=self.world.client,
            ignore_bodies=[self.robot_body],
        )

    def footprint_px(self, cam: Camera, centre: np.ndarray) -> float | None:
        r = float(self.problem.robot_radius)
        ring = np.array(
            [
                [centre[0] + r * math.cos(a), centre[1] + r * math.sin(a), 0.0]
                for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)
            ]
        )
        uv = cam.pixels(ring)
        c = cam.pixels(np.array([[centre[0], centre[1], 0.0]]))[0]
        if not np.all(np.isfinite(uv)):
            return None
        return float(np.max(np.linalg.norm(uv - c, axis=1))) + 2.0


class ArmView(RobotView):
    robot_colors = ((235, 235, 235),)
    opens_boxes = True

    def world_args(self) -> dict[str, Any]:
        p = self.problem
        return dict(
            arm_base=p.base,
            arm_base_yaw=float(p.base_yaw),
            finger_opening=float(p.finger_opening),
            arm_urdf=PANDA_LIGHT_URDF,  # images draw the Panda's decimated visual meshes
        )

    def load_robot(self) -> int:
        return int(self.world.arm)  # type: ignore[arg-type]

    def pose_robot(self, config: Sequence[float] | None) -> None:
        """A joint vector; ``None``: the start."""
        q = self.problem.start if config is None else config
        self.world.set_arm(q)
        self.pose = tuple(float(v) for v in q)

    def trail(self, path: np.ndarray, trail: np.ndarray | None = None) -> Trail:
        if path.shape[1] != 7:
            raise RenderError(f"an arm path must have 7 joint columns, got shape {path.shape}")
        return Trail(self.problem.trail(path) if trail is None else trail, path, arc_length(path))

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        return self.problem.endpoints

    def gallery_pose(self, trail: Trail, s: float) -> tuple[tuple[float, ...], np.ndarray]:
        config, _ = interpolate(trail.configs, trail.arc, s)
        return tuple(float(v) for v in config), self.problem.workspace_point(config)

    def interest(self, trails: Sequence[Trail]) -> dict[str, Any]:
        start, goal = self.endpoints()
        tpts = [t.points for t in trails]
        allp = np.vstack([start[None], goal[None]] + tpts)
        cid = self.world.client
        self.pose_robot(None)
        # the top faces of the objects under and around the trails, clipped to a window 0.2 m
        # around them (a table shows as the part of its top the arm works over)
        m = ARM_CONTEXT_MARGIN
        wlo, whi = allp.min(axis=0) - m, allp.max(axis=0) + m
        tops = []
        for obj in self.problem.scene.objects:
            body = self.world.object_to_body[str(obj.id)]
            (olo, ohi) = pybullet.getAABB(body, -1, physicsClientId=cid)
            lx, hx = max(olo[0], wlo[0]), min(ohi[0], whi[0])
            ly, hy = max(olo[1], wlo[1]), min(ohi[1], whi[1])
            if lx <= hx and ly <= hy and ohi[2] <= whi[2] + 0.5:
                tops += [[x, y, ohi[2]] for x in (lx, hx) for y in (ly, hy)]
        context = [np.array(tops)] if tops else []
        # the views frame the trails and what they pass; the robot stands at the edge of the
        # view, partly out of it (fitting its whole arm shrank the trails into a thin band)
        fit = np.vstack([allp, *context])
        top = fit
        vis = np.vstack([start[None], goal[None]] + [_sample(t, VIS_SAMPLES) for t in tpts])
        yaw = float(self.problem.base_yaw)
        return {"fit": fit, "vis": vis, "region": None, "top": top, "up": (math.cos(yaw), math.sin(yaw), 0.0)}

    def perspective(self, it: dict[str, Any], width: int, height: int) -> Camera:
        self.pose_robot(None)
        return arm_perspective(
            self.problem.base,
            float(self.problem.base_yaw),
            it["fit"],
            it["vis"],
            width,
            height,
            client=self.world.client,
            ignore_bodies=[],
        )


VIEWS: dict[str, type[RobotView]] = {"navigation": NavigationView, "manipulation": ArmView}


def view_for(problem: Any, *, open_boxes: bool | None = None) -> RobotView:
    """The :class:`RobotView` of a problem's task (``open_boxes``: see :class:`RobotView`)."""
    cls = VIEWS.get(getattr(problem, "task", None))  # type: ignore[arg-type]
    if cls is None:
        raise RenderError(
            f"cannot render a problem of task {getattr(problem, 'task', None)!r}; known tasks: {sorted(VIEWS)}"
        )
    return cls(problem, open_boxes=open_boxes)
