"""The image layouts, named once: what each shows, which renderer kind draws it and from which
camera. The dataset builder, the CLI, the query methods and :func:`vlmplan.select` all name
layouts from :data:`LAYOUTS`; :func:`render_layouts` renders several at the sizes of one
:class:`ImageSettings`; :func:`save_images` / :func:`png_bytes` write them deterministically.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from PIL import Image

from .._core import png_encode
from ..errors import RenderError

#: Default size of single and multi images.
DEFAULT_SIZE = (640, 480)
#: Default width of a gallery (its height follows from 4:3 frames).
DEFAULT_GALLERY_WIDTH = 1024
#: Default robot frames per gallery row.
DEFAULT_GALLERY_FRAMES = 4
#: What the renderer can draw: every trail in one image, one image per trail, a gallery.
KINDS = ("single", "multi", "gallery")


@dataclass(frozen=True)
class Layout:
    """A named layout: the renderer ``kind`` that draws it and its default ``camera`` (None: the
    task's gallery camera)."""

    name: str
    kind: str
    camera: str | None
    description: str


#: Every layout, by name.
LAYOUTS: dict[str, Layout] = {
    lay.name: lay
    for lay in (
        Layout("single", "single", "perspective", "every trail in one image, from the perspective camera"),
        Layout("single_top", "single", "top", "every trail in one image, seen from straight above"),
        Layout("multi", "multi", "perspective", "one image per trail, from the perspective camera"),
        Layout("gallery", "gallery", None, "one row of robot frames along each trail"),
    )
}


def layout(name: str) -> Layout:
    """The layout called ``name`` (:class:`RenderError` naming the choices otherwise)."""
    if name not in LAYOUTS:
        raise RenderError(f"unknown layout '{name}'; use one of {', '.join(LAYOUTS)}")
    return LAYOUTS[name]


@dataclass(frozen=True)
class ImageSettings:
    """Sizes of the layouts: single/multi images ``width × height``, galleries ``gallery_width``
    wide with ``gallery_frames`` frames per row."""

    width: int = DEFAULT_SIZE[0]
    height: int = DEFAULT_SIZE[1]
    gallery_width: int = DEFAULT_GALLERY_WIDTH
    gallery_frames: int = DEFAULT_GALLERY_FRAMES

    def __post_init__(self) -> None:
        for name in ("width", "height", "gallery_width"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 16:
                raise RenderError(f"image {name.replace('_', ' ')} must be an integer of at least 16 pixels, got {v!r}")
        if isinstance(self.gallery_frames, bool) or not isinstance(self.gallery_frames, int) or self.gallery_frames < 2:
            raise RenderError(f"a gallery needs at least 2 frames per row, got {self.gallery_frames!r}")

    def size_of(self, name: str) -> dict[str, int]:
        """The size arguments of :meth:`Renderer.render` for layout ``name``."""
        if layout(name).kind == "gallery":
            return {"width": self.gallery_width, "frames": self.gallery_frames}
        return {"width": self.width, "height": self.height}


def render_layouts(
    renderer: Any,
    candidates: Sequence[Any],
    names: Iterable[str],
    settings: ImageSettings | None = None,
    colors: Sequence[Any] | None = None,
    tags: Sequence[str] = (),
) -> dict[str, list[Image.Image]]:
    """The images of each layout in ``names`` (a list of images per layout; ``multi`` has one per
    candidate), drawn by a :class:`~vlmplan.render.Renderer` at ``settings``' sizes, with the
    objects ``tags`` names labelled in the single and multi images."""
    settings = settings or ImageSettings()
    out = {}
    for name in names:
        extra = {"tags": tags} if tags and layout(name).kind != "gallery" else {}
        out[name] = renderer.render(candidates, name, colors=colors, **settings.size_of(name), **extra)
    return out


def image_size(width: int, height: int, max_pixels: int | None = None) -> tuple[int, int]:
    """``(width, height)``, or scaled down with the aspect kept (floored) so that
    ``width · height <= max_pixels``."""
    w, h = int(width), int(height)
    if w < 1 or h < 1:
        raise RenderError(f"image size must be positive, got {width}x{height}")
    if max_pixels is None or w * h <= max_pixels:
        return w, h
    if max_pixels < 1:
        raise RenderError(f"max_pixels must be positive, got {max_pixels}")
    s = math.sqrt(max_pixels / (w * h))
    w2, h2 = max(1, int(math.floor(w * s))), max(1, int(math.floor(h * s)))
    while w2 * h2 > max_pixels:
        if w2 >= h2 and w2 > 1:
            w2 -= 1
        else:
            h2 -= 1
    return w2, h2


def _clean(img: Image.Image) -> Image.Image:
    return Image.frombytes(img.mode, img.size, img.tobytes())  # drop any info/metadata


#: Deflate level of every PNG written (see :func:`png_bytes`).
PNG_COMPRESS_LEVEL = 3
#: Channels of each 8-bit mode :func:`png_bytes` encodes in the core's binding.
_PNG_CHANNELS = {"L": 1, "LA": 2, "RGB": 3, "RGBA": 4}


def png_bytes(img: Image.Image) -> bytes:
    """An image as PNG bytes, written as :func:`save_images` writes files: no metadata, and the
    same pixels give the same bytes on every machine. 8-bit L, LA, RGB and RGBA images are
    encoded by the Rust ``png`` crate (its deflate pinned with the wheel, not a zlib of the
    machine), filter "none" on every row, level :data:`PNG_COMPRESS_LEVEL`: the renders are flat
    colours, for which Pillow's per-row adaptive filter choice was most of the encoding time (on
    150 built 640 x 480 images: 2.9 against 8.6 ms per image at Pillow's level 4, files 10 %
    smaller); palette images as RGBA; other modes (1-bit, 16-bit) are Pillow's."""
    if img.mode in ("P", "PA"):  # the palette is the pixels' meaning: written as colours
        img = img.convert("RGBA")
    channels = _PNG_CHANNELS.get(img.mode)
    if channels is None:
        buf = io.BytesIO()
        _clean(img).save(buf, format="PNG", optimize=False, compress_level=PNG_COMPRESS_LEVEL)
        return buf.getvalue()
    w, h = img.size
    return png_encode(img.tobytes(), w, h, channels, PNG_COMPRESS_LEVEL)


def image_names(n: int, prefix: str = "render") -> list[str]:
    """The file names of ``n`` images: ``<prefix>.png`` for one, else ``<prefix>_<i>.png`` with the
    index zero-padded to a common width."""
    digits = max(1, len(str(n - 1)))
    return [f"{prefix}.png"] if n == 1 else [f"{prefix}_{i:0{digits}d}.png" for i in range(n)]


def encode_images(images: Sequence[Image.Image], prefix: str = "render") -> list[tuple[str, bytes]]:
    """``(file name, PNG bytes)`` of each image, named as :func:`save_images` names them."""
    return list(zip(image_names(len(images), prefix), (png_bytes(img) for img in images)))


def save_images(images: Sequence[Image.Image], out_dir: str | Path, prefix: str = "render") -> list[Path]:
    """Write ``images`` as ``<out_dir>/<prefix>_<i>.png`` (index zero-padded to a common width;
    a single image is ``<prefix>.png``). PNGs carry no metadata (no time stamps), so identical
    images give identical files. Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, data in encode_images(images, prefix):
        p = out / name
        p.write_bytes(data)
        paths.append(p)
    return paths


class RenderedImages:
    """The images of one set of shown candidates, rendered on first use and kept: ``images(name)``
    the PIL images of a layout, ``png(name)`` their PNG bytes (the
    :class:`vlmplan.scoring.ImageSource` a scorer reads). Every layout is rendered at most once,
    in the candidates' colours, at ``settings``' sizes."""

    def __init__(
        self,
        renderer: Any,
        candidates: Sequence[Any],
        colors: Sequence[Any] | None = None,
        settings: ImageSettings | None = None,
        tags: Sequence[str] = (),
    ) -> None:
        self.renderer = renderer
        self.candidates = list(candidates)
        self.colors = colors
        self.settings = settings or ImageSettings()
        self.tags = tuple(tags)
        self._images: dict[str, list[Image.Image]] = {}
        self._png: dict[str, list[bytes]] = {}

    def images(self, name: str) -> list[Image.Image]:
        if name not in self._images:
            self._images.update(
                render_layouts(self.renderer, self.candidates, [name], self.settings, self.colors, self.tags)
            )
        return self._images[name]

    def png(self, name: str) -> list[bytes]:
        if name not in self._png:
            self._png[name] = [png_bytes(img) for img in self.images(name)]
        return self._png[name]
