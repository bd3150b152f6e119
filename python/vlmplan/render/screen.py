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
    ``phase`` pixels in, restarting after a stretch behind the near plane, the trail's last point
    always included, no two closer than 0.65 · ``spacing``). Returns ``(xy (m, 2), w (m,))``;
    ``w`` is interpolated perspective-correctly (1/w is linear on screen)."""
    pix, w = trail.pix, trail.w
    n = len(pix)
    finite = np.all(np.isfinite(pix), axis=1) if n else np.zeros(0, dtype=bool)
    if n == 1 and finite[0]:
        return pix.copy(), w.copy()
    out_xy: list[np.ndarray] = []
    out_w: list[np.ndarray] = []
    ok = np.nonzero(finite[:-1] & finite[1:])[0] if n > 1 else np.zeros(0, dtype=int)
    if len(ok):
        cut = np.nonzero(np.diff(ok) > 1)[0] + 1
        for segs in np.split(ok, cut):  # runs of consecutive drawable segments
            p0, p1 = pix[segs], pix[segs + 1]
            length = np.hypot(*(p1 - p0).T)
            cum = np.concatenate([[0.0], np.cumsum(length)])
            if phase > cum[-1] + 1e-9:
                continue
            pos = phase + spacing * np.arange(int(np.floor((cum[-1] + 1e-9 - phase) / spacing)) + 1)
            k = np.clip(np.searchsorted(cum, pos, side="right") - 1, 0, len(segs) - 1)
            seg = length[k]
            t = np.where(seg > 0, (pos - cum[k]) / np.where(seg > 0, seg, 1.0), 0.0)
            out_xy.append(p0[k] + t[:, None] * (p1[k] - p0[k]))
            out_w.append(1.0 / ((1 - t) / w[segs[k]] + t / w[segs[k] + 1]))
    xy = np.vstack(out_xy) if out_xy else np.zeros((0, 2))
    ww = np.concatenate(out_w) if out_w else np.zeros(0)
    if n and finite[-1]:  # end exactly on the trail's end point
        last = pix[-1]
        if len(xy) and float(np.hypot(*(xy[-1] - last))) < 0.65 * spacing:
            xy, ww = xy[:-1], ww[:-1]
        xy = np.vstack([xy, last[None]])
        ww = np.concatenate([ww, [float(w[-1])]])
    return xy, ww


def trail_dots(trails: Sequence[ScreenTrail], spacing: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every dot of each of several trails before any is dropped (:func:`dots_along`, trail ``i``
    phase-shifted by ``i / k`` of the spacing): what :func:`place_dots` chooses from."""
    k = len(trails)
    return [dots_along(t, spacing, phase=(i / max(k, 1)) * spacing) for i, t in enumerate(trails)]


def place_dots(
    trails: Sequence[ScreenTrail],
    spacing: float,
    radius: float,
    raw: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Dots for several trails such that every colour stays visible where trails overlap.

    Each trail gets dots every ``spacing`` px (phase-shifted by ``i / k`` of the spacing). The dots
    are then admitted round-robin by their index along the trail; a dot closer than ~1.8 radii to
    an admitted dot of *another* trail is dropped, and the trail that lost a dot goes first at the
    next index. On a stretch that several trails share, the colours therefore take turns (red,
    blue, green, red, ...) instead of the last one drawn covering the rest. Returns, per trail, the
    kept dot positions and their depths. ``raw``: the trails' :func:`trail_dots`, when computed
    already.
    """
    k = len(trails)
    if raw is None:
        raw = trail_dots(trails, spacing)
    if k <= 1:
        return list(raw)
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
