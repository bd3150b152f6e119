"""Image token predictions (Qwen2.5-VL smart_resize, GPT-4o tiles) and resizing to a budget."""

import math

import pytest
from PIL import Image

from vlmplan.errors import SettingsError
from vlmplan.vlm import gpt4o_resize, image_tokens, qwen25vl_resize, resize_to_budget, size_for_budget
from vlmplan.vlm.tokens import _scaled


def test_gpt4o_known_values():
    # OpenAI's vision pricing examples
    assert gpt4o_resize(1024, 1024) == (768, 768)
    assert image_tokens("gpt-4o", 1024, 1024) == 765
    assert gpt4o_resize(2048, 4096) == (768, 1536)
    assert image_tokens("gpt-4o", 2048, 4096) == 1105
    assert image_tokens("gpt-4o", 4096, 8192, detail="low") == 85
    assert image_tokens("gpt-4o", 512, 512) == 255  # one tile, no upscaling
    assert image_tokens("gpt-4o", 513, 100) == 425


def test_qwen_known_values():
    assert qwen25vl_resize(640, 480) == (644, 476)  # 23 × 17 blocks of 28 px
    assert image_tokens("qwen2.5-vl", 640, 480) == 391
    assert qwen25vl_resize(28, 28) == (56, 56)  # min_pixels = 56*56: 4 tokens at least
    assert image_tokens("qwen", 10, 10) == 4
    # above max_pixels (1280 tokens): scaled down by sqrt(h*w/max_pixels) and floored
    assert qwen25vl_resize(1920, 1080) == (1316, 728) and image_tokens("qwen", 1920, 1080) == 1222
    assert image_tokens("qwen", 1920, 1080, max_pixels=16384 * 28 * 28) == 69 * 39
    with pytest.raises(SettingsError):
        qwen25vl_resize(20100, 100)  # aspect ratio over 200


SIZES = [(640, 480), (1920, 1080), (1080, 1920), (3000, 1000), (4096, 4096), (1234, 567)]


@pytest.mark.parametrize(
    "family, budget",
    [("qwen2.5-vl", 100), ("qwen2.5-vl", 391), ("qwen", 700), ("gpt-4o", 255), ("gpt-4o", 600), ("gpt-4o", 900)],
)
@pytest.mark.parametrize("size", SIZES)
def test_budgets_are_respected_tight_and_keep_the_aspect(family, budget, size):
    w, h = size
    bw, bh = size_for_budget(family, w, h, budget)
    assert image_tokens(family, bw, bh) <= budget
    assert bw <= w and bh <= h
    if (bw, bh) != (w, h):
        assert image_tokens(family, *_scaled(w, h, max(bw, bh) + 1)) > budget
        # aspect kept to the rounding of the short side
        assert abs(bw / bh - w / h) <= (w / h) * (1 / min(bw, bh) + 1e-9)
    else:
        assert image_tokens(family, w, h) <= budget


def test_a_fitting_image_keeps_its_size_and_an_impossible_budget_is_an_error():
    assert size_for_budget("gpt-4o", 300, 200, 255) == (300, 200)
    with pytest.raises(SettingsError):
        size_for_budget("gpt-4o", 1000, 800, 200)
    with pytest.raises(SettingsError):
        size_for_budget("llava", 100, 100, 1000)


def test_resize_to_budget_is_deterministic():
    img = Image.linear_gradient("L").resize((1600, 900)).convert("RGB")
    a, b = resize_to_budget(img, "qwen2.5-vl", 256), resize_to_budget(img, "qwen2.5-vl", 256)
    assert a.size == b.size and a.tobytes() == b.tobytes()
    assert image_tokens("qwen2.5-vl", *a.size) <= 256 < image_tokens("qwen2.5-vl", *img.size)
    assert math.isclose(a.width / a.height, 16 / 9, rel_tol=0.01)
    small = Image.new("RGB", (100, 80))
    assert resize_to_budget(small, "gpt-4o", 255).size == (100, 80)
