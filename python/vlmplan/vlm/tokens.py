"""Image token accounting: predict how many tokens an image costs a VLM before sending it, and
resize images to a token budget.

* **Qwen2.5-VL** (:func:`qwen25vl_resize`): the image is resized so each side is a multiple of 28
  and the pixel count lies within ``[min_pixels, max_pixels]`` (Qwen's ``smart_resize`` from
  ``qwen_vl_utils``); each 28×28 block is one token (14-px patches merged 2×2). The count is the
  image's pad tokens only; the ``<|vision_start|>``/``<|vision_end|>`` pair adds 2 more.
* **GPT-4o**, ``detail="high"`` (:func:`gpt4o_resize`): the image is scaled to fit within
  2048×2048, then down so its shortest side is 768 (never up); it costs 85 + 170 per 512-px tile.
  ``detail="low"`` costs 85 whatever the size.
"""

from __future__ import annotations

import math

from PIL import Image

from ..errors import SettingsError

QWEN_FACTOR = 28
QWEN_MIN_PIXELS = 56 * 56  # = 4 * 28 * 28, qwen_vl_utils' MIN_PIXELS
# The Qwen2.5-VL model card's suggested cap (1280 tokens); qwen_vl_utils' own default is
# 16384 * 28 * 28 — pass max_pixels to match a server configured otherwise.
QWEN_MAX_PIXELS = 28 * 28 * 1280
QWEN_MAX_RATIO = 200

GPT4O_BASE, GPT4O_PER_TILE, GPT4O_TILE = 85, 170, 512
GPT4O_MAX_SIDE, GPT4O_SHORT_SIDE = 2048, 768

FAMILIES = {
    "qwen2.5-vl": "qwen2.5-vl",
    "qwen25vl": "qwen2.5-vl",
    "qwen2.5vl": "qwen2.5-vl",
    "qwen2_5_vl": "qwen2.5-vl",
    "qwen": "qwen2.5-vl",
    "gpt-4o": "gpt-4o",
    "gpt4o": "gpt-4o",
}


def _family(name: str) -> str:
    key = str(name).strip().lower()
    if key not in FAMILIES:
        raise SettingsError(f"unknown model family '{name}'; available: qwen2.5-vl, gpt-4o")
    return FAMILIES[key]


def _check_size(width: int, height: int) -> None:
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise SettingsError(f"an image size must be positive integers, got {width}×{height}")


def qwen25vl_resize(
    width: int,
    height: int,
    min_pixels: int = QWEN_MIN_PIXELS,
    max_pixels: int = QWEN_MAX_PIXELS,
    factor: int = QWEN_FACTOR,
) -> tuple[int, int]:
    """The ``(width, height)`` Qwen2.5-VL resizes an image to (``qwen_vl_utils.smart_resize``;
    note that function takes and returns height first).

    Written from qwen_vl_utils: round each side to the factor; above ``max_pixels`` scale by
    ``beta = sqrt(h*w/max_pixels)`` and floor to the factor, below ``min_pixels`` scale by
    ``sqrt(min_pixels/(h*w))`` and ceil. The ``max(factor, …)`` guards against a zero side are in
    recent qwen_vl_utils versions (older ones lack them; they only matter for sides < 14 px).
    Python's ``round`` (half to even) is what Qwen's code uses too."""
    _check_size(width, height)
    if max(width, height) / min(width, height) > QWEN_MAX_RATIO:
        raise SettingsError(
            f"absolute aspect ratio must be smaller than {QWEN_MAX_RATIO}, "
            f"got {max(width, height) / min(width, height)}"
        )
    h_bar = max(factor, round(height / factor) * factor)
    w_bar = max(factor, round(width / factor) * factor)
    if h_bar * w_bar > max_pixels:
        beta = math.sqrt(height * width / max_pixels)
        h_bar = max(factor, math.floor(height / beta / factor) * factor)
        w_bar = max(factor, math.floor(width / beta / factor) * factor)
    elif h_bar * w_bar < min_pixels:
        beta = math.sqrt(min_pixels / (height * width))
        h_bar = math.ceil(height * beta / factor) * factor
        w_bar = math.ceil(width * beta / factor) * factor
    return w_bar, h_bar


def gpt4o_resize(width: int, height: int) -> tuple[int, int]:
    """The ``(width, height)`` GPT-4o (``detail="high"``) scales an image to before tiling: fit
    within 2048×2048, then shortest side 768 if larger. OpenAI does not say how it rounds the
    scaled sides; this rounds to the nearest pixel."""
    _check_size(width, height)
    w, h = float(width), float(height)
    if max(w, h) > GPT4O_MAX_SIDE:
        s = GPT4O_MAX_SIDE / max(w, h)
        w, h = w * s, h * s
    if min(w, h) > GPT4O_SHORT_SIDE:
        s = GPT4O_SHORT_SIDE / min(w, h)
        w, h = w * s, h * s
    return max(1, math.floor(w + 0.5)), max(1, math.floor(h + 0.5))


def image_tokens(model_family: str, width: int, height: int, **kw) -> int:
    """The tokens an image of ``width``×``height`` costs. Keywords: Qwen's ``min_pixels``,
    ``max_pixels``, ``factor``; GPT-4o's ``detail`` (``"high"``, the default, or ``"low"``)."""
    family = _family(model_family)
    if family == "qwen2.5-vl":
        factor = kw.get("factor", QWEN_FACTOR)
        w, h = qwen25vl_resize(width, height, **kw)
        return (w // factor) * (h // factor)
    detail = kw.pop("detail", "high")
    if kw:
        raise SettingsError(f"unknown GPT-4o options: {', '.join(kw)}")
    _check_size(width, height)
    if detail == "low":
        return GPT4O_BASE
    if detail not in ("high", "auto"):  # "auto" is charged as high for any image above 512 px
        raise SettingsError(f"unknown GPT-4o detail '{detail}'; use 'high' or 'low'")
    w, h = gpt4o_resize(width, height)
    return GPT4O_BASE + GPT4O_PER_TILE * math.ceil(w / GPT4O_TILE) * math.ceil(h / GPT4O_TILE)


def _scaled(width: int, height: int, long_side: int) -> tuple[int, int]:
    if width >= height:
        return long_side, max(1, math.floor(long_side * height / width + 0.5))
    return max(1, math.floor(long_side * width / height + 0.5)), long_side


def size_for_budget(model_family: str, width: int, height: int, max_tokens: int, **kw) -> tuple[int, int]:
    """The largest size, at most the original and with the same aspect ratio (the short side
    rounded to the nearest pixel), whose predicted tokens are ≤ ``max_tokens``: a binary search on
    the long side. One pixel more on the long side would exceed the budget (unless the original
    size already fits, which is returned as is). Raises :class:`SettingsError` when even a 1-px
    long side does not fit (Qwen costs at least 4 tokens, GPT-4o high detail 255)."""
    _check_size(width, height)
    if image_tokens(model_family, width, height, **kw) <= max_tokens:
        return int(width), int(height)
    lo, hi = 1, max(width, height)  # tokens(hi) > budget
    if image_tokens(model_family, *_scaled(width, height, lo), **kw) > max_tokens:
        raise SettingsError(f"no {width}×{height}-shaped image fits in {max_tokens} tokens for {model_family}")
    while hi - lo > 1:  # invariant: tokens(lo) ≤ budget < tokens(hi)
        mid = (lo + hi) // 2
        if image_tokens(model_family, *_scaled(width, height, mid), **kw) <= max_tokens:
            lo = mid
        else:
            hi = mid
    return _scaled(width, height, lo)


def resize_to_budget(image: Image.Image, family: str, max_tokens: int, **kw) -> Image.Image:
    """``image`` resized (Lanczos, deterministic) to :func:`size_for_budget`; a copy when it
    already fits."""
    size = size_for_budget(family, image.width, image.height, max_tokens, **kw)
    if size == image.size:
        return image.copy()
    return image.resize(size, Image.Resampling.LANCZOS)
