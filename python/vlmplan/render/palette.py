"""Trail colours: a fixed palette of easily named colours, and a pick that avoids the scene's own.

Colours are compared in CIELAB (D65) with the CIE76 distance ΔE*ab (about 2.3 is a just noticeable
difference; two colours a person names alike are typically within ~20).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from ..errors import RenderError
from ..scene import Scene

RGB = tuple[int, int, int]

#: The trail palette, in order of preference: (name, sRGB). Vivid, easy to name, far apart from
#: each other (pairwise ΔE*ab ≥ 37, the closest pair blue–purple) and from white, the colour of
#: the start/goal markers (ΔE*ab ≥ 47). Black and brown come last: dark furniture and wood are
#: common, and :func:`palette_for` usually skips them.
PALETTE: list[tuple[str, RGB]] = [
    ("red", (230, 25, 35)),
    ("blue", (20, 100, 255)),
    ("green", (0, 185, 55)),
    ("yellow", (255, 225, 0)),
    ("purple", (145, 35, 200)),
    ("orange", (255, 135, 0)),
    ("cyan", (0, 220, 235)),
    ("magenta", (240, 0, 190)),
    ("pink", (255, 160, 200)),
    ("lime", (175, 245, 50)),
    ("black", (25, 25, 25)),
    ("brown", (135, 75, 20)),
]

#: Palette colours closer than this (ΔE*ab) to a scene object's colour are skipped by
#: :func:`palette_for` while enough others remain.
MIN_SCENE_DELTA_E = 25.0


def srgb_to_lab(rgb: np.ndarray | Sequence[float]) -> np.ndarray:
    """CIELAB (D65) of sRGB colours given as 0–255 values, shape (..., 3)."""
    c = np.asarray(rgb, dtype=float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    m = np.array(
        [[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750], [0.0193339, 0.1191920, 0.9503041]]
    )
    xyz = lin @ m.T / np.array([0.95047, 1.0, 1.08883])
    eps, kappa = 216 / 24389, 24389 / 27
    f = np.where(xyz > eps, np.cbrt(xyz), (kappa * xyz + 16) / 116)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)


def delta_e(a: np.ndarray | Sequence[float], b: np.ndarray | Sequence[float]) -> np.ndarray:
    """CIE76 colour difference between sRGB colours (0–255), broadcasting."""
    return np.linalg.norm(srgb_to_lab(a) - srgb_to_lab(b), axis=-1)


def scene_colors(scene: Scene) -> list[RGB]:
    """The distinct sRGB colours (0–255) of the scene's objects (objects without a colour render grey)."""
    out: list[RGB] = []
    for obj in scene.objects:
        rgba = obj.color if obj.color is not None else (0.6, 0.6, 0.6, 1.0)
        c = tuple(int(round(255 * v)) for v in rgba[:3])
        if c not in out:
            out.append(c)  # type: ignore[arg-type]
    return out


def palette_for(
    scene: Scene | None, k: int, *, extra_colors: Iterable[Sequence[int]] = (), min_delta_e: float = MIN_SCENE_DELTA_E
) -> list[tuple[str, RGB]]:
    """``k`` palette entries for trails drawn over ``scene``.

    Palette colours within ``min_delta_e`` of a scene object's colour (or of ``extra_colors``, e.g.
    the robot's) are skipped; if that leaves fewer than ``k``, the skipped ones come back in order of
    their distance to the scene (farthest first). More than ``len(PALETTE)`` trails reuse colours
    cyclically. Deterministic: same scene, same answer.
    """
    if k < 0:
        raise RenderError(f"k must be >= 0, got {k}")
    avoid = list(scene_colors(scene)) if scene is not None else []
    avoid += [(int(c[0]), int(c[1]), int(c[2])) for c in extra_colors]
    rgb = np.array([c for _, c in PALETTE], dtype=float)
    if avoid:
        dist = delta_e(rgb[:, None, :], np.array(avoid, dtype=float)[None, :, :]).min(axis=1)
    else:
        dist = np.full(len(PALETTE), np.inf)
    keep = [i for i in range(len(PALETTE)) if dist[i] >= min_delta_e]
    skipped = sorted((i for i in range(len(PALETTE)) if dist[i] < min_delta_e), key=lambda i: (-dist[i], i))
    order = keep + skipped
    return [PALETTE[order[j % len(order)]] for j in range(k)]


def resolve_colors(
    colors: Sequence[str | Sequence[int]] | None,
    scene: Scene | None,
    k: int,
    extra_colors: Iterable[Sequence[int]] = (),
) -> list[tuple[str, RGB]]:
    """``colors`` given by the caller (palette names, or ``(name, (r, g, b))`` pairs, or bare RGB
    triples named ``"colour i"``) or, when ``None``, :func:`palette_for`."""
    if colors is None:
        return palette_for(scene, k, extra_colors=extra_colors)
    names = dict(PALETTE)
    out: list[tuple[str, RGB]] = []
    for i, c in enumerate(colors):
        if isinstance(c, str):
            if c not in names:
                raise RenderError(f"unknown colour name '{c}'; palette names: {[n for n, _ in PALETTE]}")
            out.append((c, names[c]))
        elif len(c) == 2 and isinstance(c[0], str):
            name, rgb = c
            out.append((str(name), (int(rgb[0]), int(rgb[1]), int(rgb[2]))))
        else:
            vals = tuple(int(v) for v in c)
            if len(vals) != 3 or not all(0 <= v <= 255 for v in vals):
                raise RenderError(f"colour {c!r} must be a palette name, (name, (r, g, b)) or (r, g, b) in 0..255")
            out.append((f"colour {i + 1}", (vals[0], vals[1], vals[2])))
    if len(out) < k:
        raise RenderError(f"{k} trails need {k} colours, got {len(out)}")
    return out[:k]
