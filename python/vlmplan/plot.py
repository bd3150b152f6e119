"""A top-down map of a scene and candidate paths (Pillow), for a quick look at what was planned.

Navigation candidates are drawn as base paths; arm candidates as the end effector's path seen
from above. (The camera images the VLM sees come from the rendering stage.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .scene import Box, Cylinder, Mesh, Scene, SceneObject, Sphere

#: Distinct, easily named trail colours (RGB).
PATH_COLORS: Sequence[tuple[int, int, int]] = (
    (230, 25, 75),
    (0, 130, 200),
    (60, 180, 75),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (0, 128, 128),
    (170, 110, 40),
)


def _to_rgb(color: tuple[float, ...] | None, default: tuple[int, int, int] = (150, 150, 150)) -> tuple[int, int, int]:
    if color is None:
        return default
    return tuple(int(round(255 * c)) for c in color[:3])  # type: ignore[return-value]


def _footprint(obj: SceneObject) -> list[tuple[float, float]] | tuple[float, float, float]:
    """A polygon (list of xy) or a circle (cx, cy, r) in world coordinates."""
    cx, cy, _ = obj.center
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    if isinstance(obj, Box):
        hx, hy = obj.size[0] / 2, obj.size[1] / 2
        return [(cx + c * x - s * y, cy + s * x + c * y) for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]
    if isinstance(obj, (Cylinder, Sphere)):
        return (cx, cy, obj.radius)
    assert isinstance(obj, Mesh), obj  # Scene validates the kinds
    pts = np.array([(cx + c * v[0] - s * v[1], cy + s * v[0] + c * v[1]) for v in obj.vertices])
    return [(float(p[0]), float(p[1])) for p in _hull_2d(pts)]


def _hull_2d(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain."""
    pts = sorted(set(map(tuple, np.round(points, 9))))
    if len(pts) <= 2:
        return np.array(pts)

    def half(seq: list) -> list:
        out: list = []
        for p in seq:
            while (
                len(out) >= 2
                and (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1]) - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])
                <= 0
            ):
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def draw_map(
    scene: Scene,
    paths: Sequence[np.ndarray],
    path: str | Path,
    *,
    width: int = 900,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    bounds: tuple[tuple[float, float], tuple[float, float]] | None = None,
) -> Path:
    """Writes a PNG: object footprints (labelled), each path (xy columns) in its own colour,
    start (circle) and goal (square). Returns the file path."""
    from PIL import Image, ImageDraw

    (x0, y0), (x1, y1) = bounds or scene.bounds
    margin = 20
    scale = (width - 2 * margin) / (x1 - x0)
    height = int(round((y1 - y0) * scale)) + 2 * margin

    def px(x: float, y: float) -> tuple[float, float]:
        return (margin + (x - x0) * scale, height - margin - (y - y0) * scale)

    img = Image.new("RGB", (width, height), (250, 250, 247))
    draw = ImageDraw.Draw(img)
    draw.rectangle([px(x0, y1), px(x1, y0)], outline=(60, 60, 60), width=2)
    for obj in scene.objects:
        fp = _footprint(obj)
        fill = _to_rgb(obj.color)
        if isinstance(fp, tuple):
            cx, cy, r = fp
            (a, b), (c, d) = px(cx - r, cy + r), px(cx + r, cy - r)
            box = [a, b, c, d]
            if obj.obstacle:
                draw.ellipse(box, fill=fill, outline=(40, 40, 40))
            else:
                draw.ellipse(box, outline=fill, width=2)
            label_at = px(cx, cy)
        else:
            poly = [px(x, y) for x, y in fp]
            if obj.obstacle:
                draw.polygon(poly, fill=fill, outline=(40, 40, 40))
            else:
                draw.polygon(poly, outline=fill, width=2)
            label_at = (sum(p[0] for p in poly) / len(poly), sum(p[1] for p in poly) / len(poly))
        if obj.label != "wall":
            draw.text(label_at, obj.label, fill=(0, 0, 0), anchor="mm")
    for i, p in enumerate(paths):
        pts = [px(float(x), float(y)) for x, y in np.asarray(p)[:, :2]]
        color = PATH_COLORS[i % len(PATH_COLORS)]
        if len(pts) >= 2:
            draw.line(pts, fill=color, width=2, joint="curve")
    r = 7
    if start is not None:
        sx, sy = px(start[0], start[1])
        draw.ellipse([sx - r, sy - r, sx + r, sy + r], fill=(0, 0, 0))
        draw.text((sx + 10, sy), "start", fill=(0, 0, 0), anchor="lm")
    if goal is not None:
        gx, gy = px(goal[0], goal[1])
        draw.rectangle([gx - r, gy - r, gx + r, gy + r], fill=(0, 0, 0))
        draw.text((gx + 10, gy), "goal", fill=(0, 0, 0), anchor="lm")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out, optimize=False)
    return out
