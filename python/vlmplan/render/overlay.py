"""Drawing the 2D overlay on rendered images with Pillow: dotted trails, start/goal markers, labels,
legends. Where things go on the image is decided by :mod:`vlmplan.render.screen` (projection and
dot placement); this module only draws.

Everything here is deterministic (float maths in numpy, Pillow's rasteriser, the font embedded in
Pillow), so the same inputs give the same pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .screen import ScreenTrail

RGB = tuple[int, int, int]

OUTLINE: RGB = (20, 20, 20)
WHITE: RGB = (255, 255, 255)


@lru_cache(maxsize=32)
def font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    """Pillow's embedded font (the same on every machine) at ``size`` px."""
    size = max(6, int(size))
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # pragma: no cover - Pillow without FreeType
        return ImageFont.load_default()


@dataclass(frozen=True)
class Style:
    """Sizes of the overlay in pixels, scaled to the image (``unit`` = 1 at 480 px short side)."""

    unit: float

    @classmethod
    def for_size(cls, width: int, height: int) -> Style:
        return cls(max(0.45, min(width, height) / 480.0))

    @property
    def dot_radius(self) -> float:
        return min(9.0, max(2.2, 3.6 * self.unit))

    @property
    def dot_spacing(self) -> float:
        return 3.1 * self.dot_radius

    @property
    def line_width(self) -> int:
        return max(1, int(round(1.2 * self.unit)))

    @property
    def marker_radius(self) -> float:
        return max(4.0, 8.0 * self.unit)

    @property
    def font_size(self) -> int:
        return max(9, int(round(15 * self.unit)))


# ---------------------------------------------------------------------------------------- drawing
def draw_line(draw: ImageDraw.ImageDraw, trail: ScreenTrail, color: RGB, width: int) -> None:
    """A thin solid line under the dots, so a trail can be followed through gaps."""
    pix = np.asarray(trail.pix, dtype=float)
    if not len(pix):
        return
    finite = np.isfinite(pix).all(axis=1)
    # runs of finite points, split where a point is not (behind the camera)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], finite.astype(np.int8), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a >= 2:
            draw.line([(float(x), float(y)) for x, y in pix[a:b]], fill=color, width=width, joint="curve")


def draw_dots(draw: ImageDraw.ImageDraw, xy: np.ndarray, hidden: np.ndarray, color: RGB, radius: float) -> None:
    """Filled dots with a thin dark outline; hidden ones (behind an object) as hollow rings."""
    ow = max(1, int(round(radius / 3.5)))
    for (x, y), hid in zip(xy, hidden):
        box = [x - radius, y - radius, x + radius, y + radius]
        if hid:
            draw.ellipse(box, fill=None, outline=OUTLINE, width=ow + 2)
            inner = [x - radius + 1, y - radius + 1, x + radius - 1, y + radius - 1]
            draw.ellipse(inner, fill=None, outline=color, width=max(1, ow + 1))
        else:
            draw.ellipse(box, fill=color, outline=OUTLINE, width=ow)


def _text(
    draw: ImageDraw.ImageDraw,
    xy: tuple[float, float],
    text: str,
    size: int,
    fill: RGB = OUTLINE,
    stroke: RGB = WHITE,
    anchor: str = "lm",
) -> None:
    draw.text(xy, text, font=font(size), fill=fill, anchor=anchor, stroke_width=max(1, size // 7), stroke_fill=stroke)


def _label_beside(draw: ImageDraw.ImageDraw, x: float, y: float, r: float, text: str, size: int, width: int) -> None:
    f = font(size)
    tw = draw.textlength(text, font=f)
    if x + r + 4 + tw < width - 2:
        _text(draw, (x + r + 4, y), text, size, anchor="lm")
    else:
        _text(draw, (x - r - 4, y), text, size, anchor="rm")


def draw_start(
    draw: ImageDraw.ImageDraw,
    xy: Sequence[float],
    style: Style,
    width: int,
    label: bool = True,
    radius: float | None = None,
) -> None:
    """The start: a white ring with black edges (hollow, so the robot standing there shows through)
    and a black centre point, labelled "start". ``radius`` defaults to the style's marker radius."""
    x, y = float(xy[0]), float(xy[1])
    r = max(style.marker_radius, radius or 0.0)
    t = max(2.0, r / 3.2)  # ring thickness
    draw.ellipse([x - r, y - r, x + r, y + r], fill=None, outline=OUTLINE, width=int(round(t + 2)))
    draw.ellipse([x - r + 1, y - r + 1, x + r - 1, y + r - 1], fill=None, outline=WHITE, width=int(round(t)))
    # the centre point is pixel-aligned: a (2c+1)-pixel square disc centred on the start's pixel
    xi, yi = int(round(x)), int(round(y))
    c = max(1, int(round(style.marker_radius / 4)))
    draw.ellipse([xi - c - 1, yi - c - 1, xi + c + 1, yi + c + 1], fill=WHITE)
    draw.ellipse([xi - c, yi - c, xi + c, yi + c], fill=OUTLINE)
    if label:
        _label_beside(draw, x, y, r, "start", style.font_size, width)


def _star(x: float, y: float, r: float) -> list[tuple[float, float]]:
    pts = []
    for i in range(10):
        rad = r if i % 2 == 0 else r * 0.45
        a = -math.pi / 2 + i * math.pi / 5
        pts.append((x + rad * math.cos(a), y + rad * math.sin(a)))
    return pts


def draw_goal(draw: ImageDraw.ImageDraw, xy: Sequence[float], style: Style, width: int, label: bool = True) -> None:
    """The goal: a white star with a black outline, labelled "goal"."""
    x, y = float(xy[0]), float(xy[1])
    r = style.marker_radius * 1.45
    draw.polygon(_star(x, y, r), fill=WHITE, outline=OUTLINE, width=max(2, int(round(r / 6))))
    if label:
        _label_beside(draw, x, y, r, "goal", style.font_size, width)


def draw_ring(draw: ImageDraw.ImageDraw, xy: Sequence[float], r: float, color: RGB) -> None:
    """A ring in the trail's colour (dark-edged) around the robot's current point in a gallery frame."""
    x, y = float(xy[0]), float(xy[1])
    w = max(2, int(round(r / 5)))
    draw.ellipse([x - r - 1, y - r - 1, x + r + 1, y + r + 1], outline=OUTLINE, width=w + 2)
    draw.ellipse([x - r, y - r, x + r, y + r], outline=color, width=w)


def legend_size(
    draw: ImageDraw.ImageDraw, names: Sequence[str], style: Style, max_width: int
) -> tuple[int, int, list[list[int]]]:
    """Size of the legend box and its rows (indices into ``names``), wrapping at ``max_width``."""
    f = font(style.font_size)
    pad = int(round(5 * style.unit)) + 2
    sw = int(round(2 * style.dot_radius)) + 4
    widths = [sw + int(math.ceil(draw.textlength(n, font=f))) + pad for n in names]
    rows: list[list[int]] = [[]]
    cur = pad
    for i, wdt in enumerate(widths):
        if rows[-1] and cur + wdt > max_width - pad:
            rows.append([])
            cur = pad
        rows[-1].append(i)
        cur += wdt
    line_h = int(round(style.font_size * 1.35))
    box_w = max(pad + sum(widths[i] for i in row) for row in rows)
    box_h = pad + line_h * len(rows) + pad // 2
    return box_w, box_h, rows


def draw_legend(
    draw: ImageDraw.ImageDraw, entries: Sequence[tuple[str, RGB]], style: Style, corner: tuple[int, int], max_width: int
) -> tuple[int, int, int, int]:
    """A white box listing each colour as a dot and its name; ``corner`` is its top-left pixel.
    Returns the box."""
    names = [n for n, _ in entries]
    bw, bh, rows = legend_size(draw, names, style, max_width)
    x0, y0 = corner
    draw.rectangle([x0, y0, x0 + bw - 1, y0 + bh - 1], fill=WHITE, outline=(90, 90, 90), width=1)
    f = font(style.font_size)
    pad = int(round(5 * style.unit)) + 2
    r = style.dot_radius
    line_h = int(round(style.font_size * 1.35))
    for ri, row in enumerate(rows):
        cy = y0 + pad + line_h * ri + line_h / 2 - 1
        cx: float = x0 + pad
        for i in row:
            name, color = entries[i]
            draw.ellipse(
                [cx, cy - r, cx + 2 * r, cy + r], fill=color, outline=OUTLINE, width=max(1, int(round(r / 3.5)))
            )
            tx = cx + 2 * r + 4
            draw.text((tx, cy), name, font=f, fill=OUTLINE, anchor="lm")
            cx = tx + int(math.ceil(draw.textlength(name, font=f))) + pad
    return (x0, y0, x0 + bw - 1, y0 + bh - 1)


def best_corner(
    size: tuple[int, int], box: tuple[int, int], avoid: np.ndarray, margin: int, keep_clear: np.ndarray | None = None
) -> tuple[int, int]:
    """The image corner (top-left, top-right, bottom-left, bottom-right, in that order of
    preference) where a ``box`` covers the fewest of the ``keep_clear`` points (a named object's
    label point), and of those the fewest of the ``avoid`` points."""
    W, H = size
    bw, bh = box
    corners = [
        (margin, margin),
        (W - bw - margin, margin),
        (margin, H - bh - margin),
        (W - bw - margin, H - bh - margin),
    ]

    def covered(points: np.ndarray | None, c: tuple[int, int]) -> int:
        if points is None or not len(points):
            return 0
        inside = (
            (points[:, 0] >= c[0] - 6)
            & (points[:, 0] <= c[0] + bw + 6)
            & (points[:, 1] >= c[1] - 6)
            & (points[:, 1] <= c[1] + bh + 6)
        )
        return int(inside.sum())

    best, best_n = corners[0], None
    for c in corners:
        n = (covered(keep_clear, c), covered(avoid, c))
        if best_n is None or n < best_n:
            best, best_n = c, n
    return (int(best[0]), int(best[1]))


def draw_row_label(img: Image.Image, box: tuple[int, int, int, int], name: str, color: RGB, style_size: int) -> None:
    """The colour name written in that colour (dark outline) in ``box``, with a dot above it."""
    draw = ImageDraw.Draw(img)
    x0, y0, x1, y1 = box
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    f = font(style_size)
    while style_size > 8 and draw.textlength(name, font=f) > (x1 - x0) - 6:
        style_size -= 1
        f = font(style_size)
    r = max(4.0, style_size * 0.45)
    draw.ellipse(
        [cx - r, cy - style_size * 0.9 - r, cx + r, cy - style_size * 0.9 + r],
        fill=color,
        outline=OUTLINE,
        width=max(1, int(round(r / 4))),
    )
    draw.text(
        (cx, cy + style_size * 0.35),
        name,
        font=f,
        fill=color,
        anchor="mm",
        stroke_width=max(1, style_size // 8),
        stroke_fill=OUTLINE,
    )


# ------------------------------------------------------------------------------- object tags
def tag_box(draw: Any, text: str, style: Style) -> tuple[int, int]:
    """Width and height of an object's tag (its label in a small white box)."""
    size = max(8, int(round(style.font_size * 0.85)))
    w = int(math.ceil(draw.textlength(text, font=font(size)))) + 6
    return w, size + 5


def draw_tag(draw: Any, box: tuple[float, float, float, float], text: str, style: Style) -> None:
    """An object's label in a small white box with a thin dark edge (``box``: x0, y0, x1, y1)."""
    size = max(8, int(round(style.font_size * 0.85)))
    draw.rectangle(list(box), fill=WHITE, outline=(90, 90, 90), width=1)
    draw.text(((box[0] + box[2]) / 2, (box[1] + box[3]) / 2), text, font=font(size), fill=OUTLINE, anchor="mm")


def place_tag(
    anchor: Sequence[float] | np.ndarray,
    size: tuple[int, int],
    image: tuple[int, int],
    avoid: np.ndarray,
    taken: Sequence[tuple[float, float, float, float]],
) -> tuple[float, float, float, float] | None:
    """Where an object's tag goes: of the boxes just above, below, left and right of the object's
    anchor point (and diagonally), the one inside the image that covers the fewest ``avoid`` points
    (trail dots) and no tag already placed; None when none fits."""
    w, h = size
    x, y = float(anchor[0]), float(anchor[1])
    W, H = image
    gap = 4.0
    offsets = [
        (-w / 2, -h - gap),
        (-w / 2, gap),
        (gap, -h / 2),
        (-w - gap, -h / 2),
        (gap, -h - gap),
        (-w - gap, -h - gap),
        (gap, gap),
        (-w - gap, gap),
    ]
    best, best_n = None, None
    for dx, dy in offsets:
        x0, y0 = x + dx, y + dy
        box = (x0, y0, x0 + w, y0 + h)
        if x0 < 1 or y0 < 1 or box[2] > W - 1 or box[3] > H - 1:
            continue
        if any(not (box[2] < t[0] or t[2] < box[0] or box[3] < t[1] or t[3] < box[1]) for t in taken):
            continue
        n = 0
        if len(avoid):
            n = int(
                (
                    (avoid[:, 0] >= x0 - 4)
                    & (avoid[:, 0] <= box[2] + 4)
                    & (avoid[:, 1] >= y0 - 4)
                    & (avoid[:, 1] <= box[3] + 4)
                ).sum()
            )
        if best_n is None or n < best_n:
            best, best_n = box, n
    return best


# ---------------------------------------------------------------------------- owner masks
def owner_mask(size: tuple[int, int], owners: int) -> Image.Image:
    """An empty owner mask for trail ids ``1..owners``: 8-bit while the ids and
    :func:`overlay_owner` fit (the drawn pixels are the same in either mode; an 8-bit mask is
    counted in one pass, :func:`owner_counts`), 32-bit beyond."""
    return Image.new("L" if owners < 255 else "I", size, 0)


def overlay_owner(mask: Image.Image) -> int:
    """The id everything drawn on top that is not a trail (markers, legend, tags) owns pixels
    of ``mask`` with."""
    return 255 if mask.mode == "L" else -1


def owner_counts(mask: Image.Image, owners: int) -> np.ndarray:
    """Pixels of ``mask`` per id ``0..owners``: the trails' ids ``1..owners`` (and 0, which in a
    32-bit mask also counts the overlay's own pixels)."""
    if mask.mode == "L":
        return np.asarray(mask.histogram()[: owners + 1], dtype=np.int64)
    return np.bincount(np.asarray(mask).ravel().clip(0, owners + 1), minlength=owners + 2)[: owners + 1]


class OwnerDraw:
    """Draws what the overlay draws twice: in colour on the image (``draw``), and as the id of
    its owner on an integer mask of the same size (``mask``, :func:`owner_mask`), so that after
    drawing, every mask pixel says who is on top there. Set :attr:`owner` before drawing a
    trail's dots (:attr:`overlay` after them); lines are drawn under all dots and never own a
    pixel; text owns its bounding box."""

    def __init__(self, draw: ImageDraw.ImageDraw | None, mask: Image.Image) -> None:
        self.draw = draw
        self.mask = ImageDraw.Draw(mask)
        #: the id of what is not a trail
        self.overlay = overlay_owner(mask)
        self.owner = self.overlay
        self._probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))

    def textlength(self, *args: Any, **kwargs: Any) -> float:
        return float((self.draw or self._probe).textlength(*args, **kwargs))

    def _own(self, value: Any) -> int | None:
        return None if value is None else self.owner

    def line(self, xy: Any, fill: Any = None, width: int = 0, joint: str | None = None) -> None:
        if self.draw is not None:
            self.draw.line(xy, fill=fill, width=width, joint=joint)

    def ellipse(self, xy: Any, fill: Any = None, outline: Any = None, width: int = 1) -> None:
        if self.draw is not None:
            self.draw.ellipse(xy, fill=fill, outline=outline, width=width)
        self.mask.ellipse(xy, fill=self._own(fill), outline=self._own(outline), width=width)

    def polygon(self, xy: Any, fill: Any = None, outline: Any = None, width: int = 1) -> None:
        if self.draw is not None:
            self.draw.polygon(xy, fill=fill, outline=outline, width=width)
        self.mask.polygon(xy, fill=self._own(fill), outline=self._own(outline), width=width)

    def rectangle(self, xy: Any, fill: Any = None, outline: Any = None, width: int = 1) -> None:
        if self.draw is not None:
            self.draw.rectangle(xy, fill=fill, outline=outline, width=width)
        self.mask.rectangle(xy, fill=self._own(fill), outline=self._own(outline), width=width)

    def text(self, xy: Any, text: str, **kwargs: Any) -> None:
        if self.draw is not None:
            self.draw.text(xy, text, **kwargs)
        box = self._probe.textbbox(
            xy, text, font=kwargs.get("font"), anchor=kwargs.get("anchor"), stroke_width=kwargs.get("stroke_width", 0)
        )
        self.mask.rectangle(box, fill=self.owner)


def ink(xy: np.ndarray, hidden: np.ndarray, radius: float, size: tuple[int, int]) -> int:
    """How many pixels a trail's dots cover when drawn alone (the visibility denominator)."""
    if not len(xy):
        return 0
    # drawn on the part of the image the dots can touch, shifted by a whole number of pixels
    # (exact in floating point, so each dot covers the same pixels as on the whole image)
    pad = int(math.ceil(radius)) + 2
    x0 = max(0, int(math.floor(float(np.min(xy[:, 0])))) - pad)
    y0 = max(0, int(math.floor(float(np.min(xy[:, 1])))) - pad)
    x1 = min(size[0], int(math.ceil(float(np.max(xy[:, 0])))) + pad + 1)
    y1 = min(size[1], int(math.ceil(float(np.max(xy[:, 1])))) + pad + 1)
    if x1 <= x0 or y1 <= y0:
        return 0
    mask = owner_mask((x1 - x0, y1 - y0), 1)
    d = OwnerDraw(None, mask)
    d.owner = 1
    draw_dots(d, xy - np.array([x0, y0], dtype=float), hidden, (0, 0, 0), radius)  # type: ignore[arg-type]
    return int(np.count_nonzero(np.asarray(mask)))  # only ids 0 and 1: ~10x faster than a histogram
