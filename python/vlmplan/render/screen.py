"""Projection of trails into an image: screen-space polylines, evenly spaced dots that keep every
colour visible where trails overlap, and which dots are hidden behind scene geometry.

This is geometry only (numpy); :mod:`vlmplan.render.overlay` draws what it returns. Everything is
deterministic, so the same inputs give the same dots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .camera import Camera


@dataclass
class ScreenTrail:
    """A world polyline projected into an image: pixel coordinates and clip ``w`` per vertex (NaN
    for vertices behind the near plane)."""

    pix: np.ndarray  # (n, 2) pixel-index coordinates
    w: np.ndarray  # (n,) distance along the viewing axis

    @classmethod
    def of(cls, camera: Camera, points: np.ndarray) -> ScreenTrail:
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        w = camera.depth(pts)
        pix = camera.pixels(pts)
        bad = w <= camera.near
        pix[bad] = np.nan
        w = np.where(bad, np.nan, w)
        return cls(pix, w)


def dots_along(trail: ScreenTrail, spacing: float, phase: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` pixels of image-space arc length along the trail (starting
    ``phase`` pixels in, the trail's last point always included, no two closer than 0.65 ·
    ``spacing``). Returns ``(xy (m, 2), w (m,))``;
    ``w`` is interpolated perspective-correctly (1/w is linear on screen)."""
    pix, w = trail.pix, trail.w
    out_xy: list[np.ndarray] = []
    out_w: list[float] = []
    carry = phase
    n = len(pix)
    if n == 1 and np.all(np.isfinite(pix[0])):
        return pix.copy(), w.copy()
    for i in range(n - 1):
        a, b = pix[i], pix[i + 1]
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            carry = phase
            continue
        seg = float(np.hypot(*(b - a)))
        s = carry
        while s <= seg + 1e-9:
            t = s / seg if seg > 0 else 0.0
            out_xy.append(a + t * (b - a))
            inv = (1 - t) / w[i] + t / w[i + 1]
            out_w.append(1.0 / inv)
            s += spacing
        carry = s - seg
    if n and np.all(np.isfinite(pix[-1])):  # end exactly on the trail's end point
        last = pix[-1]
        if out_xy and float(np.hypot(*(out_xy[-1] - last))) < 0.65 * spacing:
            out_xy.pop()
            out_w.pop()
        out_xy.append(last.copy())
        out_w.append(float(w[-1]))
    if not out_xy:
        return np.zeros((0, 2)), np.zeros(0)
    return np.array(out_xy), np.array(out_w)


def place_dots(trails: Sequence[ScreenTrail], spacing: float, radius: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Dots for several trails such that every colour stays visible where trails overlap.

    Each trail gets dots every ``spacing`` px (phase-shifted by ``i / k`` of the spacing). The dots
    are then admitted round-robin by their index along the trail; a dot closer than ~1.8 radii to
    an admitted dot of *another* trail is dropped, and the trail that lost a dot goes first at the
    next index. On a stretch that several trails share, the colours therefore take turns (red,
    blue, green, red, ...) instead of the last one drawn covering the rest. Returns, per trail, the
    kept dot positions and their depths.
    """
    k = len(trails)
    raw = [dots_along(t, spacing, phase=(i / max(k, 1)) * spacing) for i, t in enumerate(trails)]
    if k <= 1:
        return raw
    min_d = 1.8 * radius
    cell = max(min_d, 1.0)
    grid: dict[tuple[int, int], list[tuple[float, float, int]]] = {}
    kept: list[list[int]] = [[] for _ in range(k)]
    debt = [0] * k
    longest = max(len(xy) for xy, _ in raw)
    for j in range(longest):
        order = sorted(range(k), key=lambda i: (-debt[i], i))
        for i in order:
            xy = raw[i][0]
            if j >= len(xy):
                continue
            x, y = float(xy[j, 0]), float(xy[j, 1])
            gx, gy = int(math.floor(x / cell)), int(math.floor(y / cell))
            clash = False
            for ox in (-1, 0, 1):
                for oy in (-1, 0, 1):
                    for px, py, owner in grid.get((gx + ox, gy + oy), ()):
                        if owner != i and (px - x) ** 2 + (py - y) ** 2 < min_d * min_d:
                            clash = True
                            break
                    if clash:
                        break
                if clash:
                    break
            if clash:
                debt[i] += 1
                continue
            debt[i] = 0
            kept[i].append(j)
            grid.setdefault((gx, gy), []).append((x, y, i))
    return [(raw[i][0][kept[i]], raw[i][1][kept[i]]) for i in range(k)]


def hidden_mask(xy: np.ndarray, w: np.ndarray, occluder_depth: np.ndarray | None) -> np.ndarray:
    """True for dots behind scene geometry: the occluder depth buffer (metres along the viewing
    axis, ``inf`` where nothing but the floor, sky or robot is) is nearer than the dot by more than
    5 cm + 2 % of its distance."""
    if occluder_depth is None or len(xy) == 0:
        return np.zeros(len(xy), dtype=bool)
    h, wd = occluder_depth.shape
    cols = np.clip(np.round(xy[:, 0]).astype(int), 0, wd - 1)
    rows = np.clip(np.round(xy[:, 1]).astype(int), 0, h - 1)
    occ = occluder_depth[rows, cols]
    return occ < w - (0.05 + 0.02 * w)


def sample_mask(mask: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """``mask`` at the (rounded) pixels ``xy``; points outside the image read False."""
    h, w = mask.shape
    cols = np.round(xy[:, 0]).astype(int)
    rows = np.round(xy[:, 1]).astype(int)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    out = np.zeros(len(xy), dtype=bool)
    out[inside] = mask[rows[inside], cols[inside]]
    return out
