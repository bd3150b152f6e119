"""Tests of vlmplan.render: projection, markers, layouts, sizes, colours, determinism.

Headless (PyBullet DIRECT + TinyRenderer). Images are kept small where the size does not matter,
so the whole module runs in a few seconds.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

pytest.importorskip("pybullet")
pytest.importorskip("PIL")

import vlmplan  # noqa: E402
from vlmplan import Box, NavigationProblem, Scene, Sphere  # noqa: E402
from vlmplan.render import (  # noqa: E402
    PALETTE,
    TRAIL_HEIGHT,
    Camera,
    Renderer,
    camera_presets,
    delta_e,
    image_size,
    palette_for,
    render,
    save_images,
    scene_colors,
    trail_colors,
)
from vlmplan.render.overlay import OUTLINE  # noqa: E402
from vlmplan.render.robots import view_for  # noqa: E402
from vlmplan.render.screen import ScreenTrail, dots_along, place_dots  # noqa: E402

K = 4  # trails per test image


def _pick(candidates, k=K):
    """k candidates spread over the batch (stand-in for clustering, which these tests do not need)."""
    items = list(candidates)
    step = max(1, len(items) // k)
    return items[::step][:k]


@pytest.fixture(scope="module")
def nav_renderer(nav_problem):
    with Renderer(nav_problem) as r:
        yield r


@pytest.fixture(scope="module")
def arm_renderer(arm_problem):
    with Renderer(arm_problem) as r:
        yield r


@pytest.fixture(scope="module")
def nav_shown(nav_candidates):
    return _pick(nav_candidates)


@pytest.fixture(scope="module")
def arm_shown(arm_candidates):
    return _pick(arm_candidates)


def _pixels(img) -> np.ndarray:
    return np.asarray(img.convert("RGB"))


def _count(arr: np.ndarray, rgb) -> int:
    return int(np.all(arr == np.array(rgb, dtype=np.uint8), axis=-1).sum())


# ------------------------------------------------------------------------------------ camera maths


def test_project_formula_and_pybullet_matrices():
    cam = Camera(
        eye=(0.0, 0.0, 5.0),
        target=(0.0, 0.0, 0.0),
        up=(0.0, 1.0, 0.0),
        fov=90.0,
        near=0.1,
        far=20.0,
        width=200,
        height=100,
    )
    # the look-at point is the image centre; +x is to the right and +y up for this camera
    uv = cam.project([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert uv[0] == pytest.approx([100.0, 50.0])
    assert uv[1][0] > 100.0 and uv[1][1] == pytest.approx(50.0)
    assert uv[2][1] < 50.0 and uv[2][0] == pytest.approx(100.0)
    # hand-written clip = P·V·p from PyBullet's column-major tuples
    v = np.array(cam.view).reshape(4, 4).T
    p = np.array(cam.projection).reshape(4, 4).T
    pt = np.array([0.3, -0.7, 1.2, 1.0])
    clip = p @ v @ pt
    ndc = clip[:3] / clip[3]
    want = [(ndc[0] + 1) / 2 * 200, (1 - ndc[1]) / 2 * 100]
    assert cam.project(pt[:3])[0] == pytest.approx(want)
    # a point 5 m in front at 45° is on the image's top edge (fov 90°)
    assert cam.project([[0.0, 5.0, 0.0]])[0][1] == pytest.approx(0.0, abs=1e-4)  # PyBullet matrices are float32
    # behind the eye: NaN
    assert np.all(np.isnan(cam.project([[0.0, 0.0, 6.0]])))


def test_tinyrenderer_draws_points_where_pixels_says():
    """A small red ball rendered by TinyRenderer is centred on ``Camera.pixels`` of its centre."""
    centre = (2.3, 1.7, 0.08)
    scene = Scene("probe", ((0.0, 0.0), (5.0, 4.0)), [Sphere("ball", centre, radius=0.04, color=(1.0, 0.0, 0.0, 1.0))])
    problem = NavigationProblem(scene, start=(0.6, 0.6), goal=(4.4, 3.4), robot_radius=0.2)
    with Renderer(problem) as r:
        for size in ((640, 480), (333, 211)):
            for name in ("perspective", "top"):
                cam = r.cameras(*size)[name]
                rgb = r.background(cam).rgb.astype(int)
                red = (rgb[:, :, 0] > 120) & (rgb[:, :, 1] < 60) & (rgb[:, :, 2] < 60)
                assert red.sum() >= 4, (size, name)
                rows, cols = np.nonzero(red)
                want = cam.pixels([centre])[0]
                assert cols.mean() == pytest.approx(want[0], abs=0.75), (size, name)
                assert rows.mean() == pytest.approx(want[1], abs=0.75), (size, name)


def test_start_marker_lands_on_projected_start(nav_renderer, arm_renderer, nav_shown, arm_shown):
    for r, shown in ((nav_renderer, nav_shown), (arm_renderer, arm_shown)):
        img = _pixels(r.render(shown, "single", width=480, height=360, legend=False)[0])
        cam = r.cameras(480, 360, shown)["perspective"]
        start, goal = r.endpoints()
        if r.task == "navigation":
            assert start == pytest.approx([*r.problem.start, TRAIL_HEIGHT])
        else:
            assert start == pytest.approx(r.problem.world.end_effector(list(r.problem.start)))
        x, y = (int(round(v)) for v in cam.pixels([start])[0])
        # the marker's black centre point sits on the projected pixel, inside a white ring
        assert np.all(img[y - 1 : y + 2, x - 1 : x + 2] == np.array(OUTLINE, dtype=np.uint8))
        assert _count(img[y - 12 : y + 13, x - 12 : x + 13], (255, 255, 255)) > 20


# ------------------------------------------------------------------------------------------ layouts


@pytest.mark.parametrize("which", ["nav", "arm"])
def test_single_and_multi_sizes_and_colours(which, nav_renderer, arm_renderer, nav_shown, arm_shown):
    r, shown = (nav_renderer, nav_shown) if which == "nav" else (arm_renderer, arm_shown)
    colours = r.trail_colors(len(shown))
    for camera in ("perspective", "top"):
        single = r.render(shown, "single", camera=camera, width=400, height=300)
        assert len(single) == 1 and single[0].size == (400, 300) and single[0].mode == "RGB"
        px = _pixels(single[0])
        for name, rgb in colours:
            assert _count(px, rgb) > 30, (camera, name)
        multi = r.render(shown, "multi", camera=camera, width=400, height=300)
        assert len(multi) == len(shown)
        for i, img in enumerate(multi):
            assert img.size == (400, 300)
            px = _pixels(img)
            assert _count(px, colours[i][1]) > 30
            for j, (_, other) in enumerate(colours):
                if j != i:
                    assert _count(px, other) < 5, (camera, i, j)


@pytest.mark.parametrize("which", ["nav", "arm"])
def test_gallery_size_rows_and_colours(which, nav_renderer, arm_renderer, nav_shown, arm_shown):
    r, shown = (nav_renderer, nav_shown) if which == "nav" else (arm_renderer, arm_shown)
    shown = shown[:3]
    colours = r.trail_colors(len(shown))
    (img,) = r.render(shown, "gallery", width=600, frames=4)
    g = r.gallery_geometry(len(shown), 4, 600, None, None)
    assert img.size == (600, g["height"])
    assert g["frame_width"] * 4 + g["label"] <= 600
    px = _pixels(img)
    for i, (name, rgb) in enumerate(colours):
        y0 = g["gap"] + i * (g["frame_height"] + g["gap"])
        band = px[y0 : y0 + g["frame_height"]]
        label, frames = band[:, : g["label"]], band[:, g["label"] :]
        assert _count(label, rgb) > 20, name  # the row label is written in the row's colour
        assert _count(frames, rgb) > 30, name  # and the row's trail is drawn on its frames
        for j, (_, other) in enumerate(colours):
            if j != i:
                assert _count(frames, other) < 5
    # an explicit size is exact
    (fixed,) = r.render(shown, "gallery", width=640, height=400, frames=5)
    assert fixed.size == (640, 400)


def test_max_pixels_budget(nav_renderer, arm_renderer, nav_shown, arm_shown):
    assert image_size(640, 480, 100_000) == (365, 273)
    assert image_size(640, 480, None) == (640, 480)
    assert image_size(640, 480, 10**6) == (640, 480)
    for r, shown in ((nav_renderer, nav_shown), (arm_renderer, arm_shown)):
        (img,) = r.render(shown, "single", max_pixels=100_000)
        w, h = img.size
        assert w * h <= 100_000 and (w, h) == (365, 273)
        (gal,) = r.render(shown[:2], "gallery", width=800, max_pixels=150_000)
        gw, gh = gal.size
        assert gw * gh <= 150_000 and gw < 800


def test_render_function_and_presets(nav_problem, nav_shown):
    imgs = render(nav_problem, nav_shown, layout="multi", width=320, height=240)
    assert [im.size for im in imgs] == [(320, 240)] * len(nav_shown)
    cams = camera_presets(nav_problem, 320, 240, candidates=nav_shown)
    assert set(cams) == {"perspective", "top"}
    top = cams["top"]
    assert top.eye[0] == pytest.approx(top.target[0]) and top.eye[1] == pytest.approx(top.target[1])
    assert top.eye[2] > 10.0  # high up with a narrow field of view: close to a floor plan
    persp = cams["perspective"]
    assert 1.7 <= persp.eye[2] <= 7.0 and persp.fov <= 75.0
    assert [n for n, _ in trail_colors(nav_problem, 3)] == [
        n for n, _ in palette_for(nav_problem.scene, 3, extra_colors=[(71, 74, 79), (199, 201, 204)])
    ]
    # a Camera object can be passed and keeps its own size
    (im,) = render(nav_problem, nav_shown, camera=top.resized(300, 200))
    assert im.size == (300, 200)


def test_bad_arguments(nav_renderer, arm_renderer, nav_shown, arm_shown):
    with pytest.raises(ValueError, match="layout"):
        nav_renderer.render(nav_shown, "mosaic")
    with pytest.raises(ValueError, match="preset"):
        nav_renderer.render(nav_shown, camera="ceiling")
    with pytest.raises(ValueError, match="gallery"):
        nav_renderer.render(nav_shown, "single", camera="follow")
    with pytest.raises(ValueError, match="navigation"):
        arm_renderer.render(arm_shown, "gallery", camera="follow")
    with pytest.raises(ValueError, match="2 frames"):
        nav_renderer.render(nav_shown, "gallery", frames=1)
    with pytest.raises(ValueError, match="colour"):
        nav_renderer.render(nav_shown, colors=["red"])
    with pytest.raises(ValueError, match="colour name"):
        nav_renderer.render(nav_shown[:1], colors=["chartreuse-ish"])


# ----------------------------------------------------------------------------------- determinism


def test_same_inputs_same_bytes(nav_problem, arm_problem, nav_shown, arm_shown, tmp_path):
    digests = []
    for run in range(2):
        out = []
        for problem, shown in ((nav_problem, nav_shown), (arm_problem, arm_shown)):
            with Renderer(problem) as r:  # a fresh world each run
                images = (
                    r.render(shown, "single", width=320, height=240)
                    + r.render(shown, "multi", camera="top", width=320, height=240)
                    + r.render(shown[:2], "gallery", width=480)
                )
            paths = save_images(images, tmp_path / f"run{run}", prefix=problem.task)
            out.append([hashlib.sha256(p.read_bytes()).hexdigest() for p in paths])
        digests.append(out)
    assert digests[0] == digests[1]
    names = sorted(p.name for p in (tmp_path / "run0").iterdir())
    assert names[0] == "manipulation_0.png" and "navigation_5.png" in names and len(names) == 12


def test_save_images_naming(tmp_path, nav_renderer, nav_shown):
    (one,) = nav_renderer.render(nav_shown, width=64, height=48)
    assert [p.name for p in save_images([one], tmp_path, "solo")] == ["solo.png"]
    many = save_images([one] * 11, tmp_path, "m")
    assert many[0].name == "m_00.png" and many[-1].name == "m_10.png"


def test_png_bytes_decode_to_the_same_pixels_in_every_mode(nav_renderer, nav_shown):
    import io

    from PIL import Image

    from vlmplan.render import png_bytes

    (img,) = nav_renderer.render(nav_shown, width=64, height=48)
    rng = np.random.default_rng(0)
    noise = Image.fromarray(rng.integers(0, 256, (37, 53, 4), dtype=np.uint8), "RGBA")  # odd sizes, alpha
    for src in (img, noise):
        for mode in ("RGB", "RGBA", "L", "LA", "P", "1", "I;16"):
            x = src.convert(mode)
            data = png_bytes(x)
            assert data.startswith(b"\x89PNG\r\n\x1a\n") and png_bytes(x) == data  # deterministic
            back = Image.open(io.BytesIO(data))
            back.load()
            assert back.size == x.size and not back.info.get("dpi")
            want = "RGBA" if mode == "P" else mode
            assert back.mode == want, mode
            assert back.tobytes() == x.convert(want).tobytes(), mode


def test_the_legend_keeps_off_a_named_object():
    """A second independent look at built items: a named wardrobe or painting under the top view's
    legend could not be read there. With the object tagged, the legend takes another corner."""
    p = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    shown = list(vlmplan.cluster(vlmplan.sample(p, 12, seed=0), k=4, seed=0))
    with Renderer(p) as r:
        untagged = r.object_visibility(shown, "single_top", width=320, height=240, tags=[])
        tagged = r.object_visibility(shown, "single_top", width=320, height=240, tags=["painting"])
    assert untagged["painting"] == 0.0  # the legend's usual corner covers the painting ...
    assert tagged["painting"] > 0.001  # ... and keeps off it once it is named


def test_png_encode_rejects_what_it_cannot_write():
    from vlmplan import _core
    from vlmplan.errors import SettingsError

    assert _core.png_encode(bytes(12), 2, 2, 3, 3).startswith(b"\x89PNG")
    for args, message in (
        ((bytes(11), 2, 2, 3, 3), "has 12 bytes, got 11"),
        ((bytes(10), 2, 1, 5, 3), "1 to 4 channels, got 5"),
        ((b"", 0, 2, 3, 3), "1 to 2147483647 pixels a side, got 0x2"),
        ((b"", 2**31, 1, 1, 3), "got 2147483648x1"),
        ((bytes(12), 2, 2, 3, 300), "level must be 1 to 9, got 300"),
        ((bytes(12), -1, 2, 3, 3), "got -1x2"),
        ((bytes(12), 2, 2, 3, 0), "level must be 1 to 9, got 0"),
    ):
        with pytest.raises(SettingsError, match=message):
            _core.png_encode(*args)


# ------------------------------------------------------------------------------------ overlay bits


def test_dots_evenly_spaced_along_a_two_waypoint_path():
    cam = Camera((0.0, 0.0, 10.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 60.0, 1.0, 20.0, 400, 300)
    trail = ScreenTrail.of(cam, np.array([[-2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]))
    xy, w = dots_along(trail, spacing=10.0)
    gaps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert len(xy) > 10
    assert np.allclose(gaps[:-1], 10.0) and 6.5 <= gaps[-1] <= 16.5  # the last dot is the end point
    assert np.allclose(w, 10.0)


def test_overlapping_trails_take_turns():
    cam = Camera((0.0, 0.0, 10.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 60.0, 1.0, 20.0, 400, 300)
    pts = np.array([[-2.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    trails = [ScreenTrail.of(cam, pts) for _ in range(3)]  # three identical trails
    dots = place_dots(trails, spacing=10.0, radius=3.5)
    counts = [len(xy) for xy, _ in dots]
    assert min(counts) >= 0.25 * sum(counts)  # every colour keeps a fair share of the dots
    allxy = np.vstack([xy for xy, _ in dots])
    d = np.linalg.norm(allxy[:, None] - allxy[None], axis=-1) + np.eye(len(allxy)) * 1e9
    assert d.min() >= 1.8 * 3.5 - 1e-9  # and no dot covers another


def test_palette_names_and_scene_avoidance():
    names = [n for n, _ in PALETTE]
    assert len(names) >= 8 and len(set(names)) == len(names)
    assert {"red", "blue", "green", "yellow", "purple", "orange"} <= set(names)
    rgb = np.array([c for _, c in PALETTE], dtype=float)
    d = delta_e(rgb[:, None], rgb[None]) + np.eye(len(rgb)) * 1e9
    assert d.min() > 25.0  # every pair clearly apart
    table = vlmplan.scenes.load("panda_tabletop")
    chosen = palette_for(table, 6)
    assert len({n for n, _ in chosen}) == 6
    scene = np.array(scene_colors(table), dtype=float)
    # the mug is red: red is skipped while enough other colours remain
    assert "red" not in [n for n, _ in chosen]
    for _, c in chosen:
        assert delta_e(np.array(c, float)[None], scene).min() >= 25.0
    # more trails than palette colours: cycle, never fail
    assert len(palette_for(table, 30)) == 30
    # deterministic
    assert palette_for(table, 6) == chosen


def test_hidden_dots_behind_a_wall_are_rings():
    """A trail running behind a wall (seen from the other side) is drawn with hollow rings there."""
    scene = Scene(
        "wall",
        ((0.0, 0.0), (6.0, 4.0)),
        [Box("wall", (3.0, 2.0, 1.0), size=(0.2, 2.0, 2.0), color=(0.8, 0.8, 0.8, 1.0))],
    )
    problem = NavigationProblem(scene, start=(4.0, 0.5), goal=(4.0, 3.5), robot_radius=0.2)
    path = np.array([[4.0, 0.5], [4.0, 3.5]])
    cam = Camera((0.0, 2.0, 1.0), (4.0, 2.0, 0.0), (0.0, 0.0, 1.0), 70.0, 0.1, 20.0, 320, 240)
    with Renderer(problem) as r:
        frame = r.background(cam)
        screen = ScreenTrail.of(cam, r.trail(path).points)
        from vlmplan.render.screen import hidden_mask

        xy, w = dots_along(screen, 8.0)
        hidden = hidden_mask(xy, w, frame.occluder_depth)
    assert hidden.any() and (~hidden).any()  # the middle is behind the wall, the ends are not
    assert not hidden[0] and not hidden[-1]


def test_gallery_poses_follow_the_path(arm_renderer, arm_shown):
    """Gallery frames are real renders of the robot along its path: the first and last frame of
    an arm row differ (the arm moved), and start/goal frames are shared between rows."""
    r = arm_renderer
    shown = arm_shown[:2]
    cam = r.cameras(160, 120, shown)["perspective"]
    first = r.frame(cam, r.trail(shown[0]).configs[0]).rgb
    last = r.frame(cam, r.trail(shown[0]).configs[-1]).rgb
    assert np.abs(first.astype(int) - last.astype(int)).sum() > 1000
    assert np.array_equal(first, r.background(cam).rgb)  # the start pose is the background's


def test_navigation_robot_is_a_husky_of_the_robot_size(nav_renderer):
    import pybullet

    r = nav_renderer
    lo, hi = np.array(pybullet.getAABB(r.robot_body, 0, physicsClientId=r.world.client))
    length = max(hi[0] - lo[0], hi[1] - lo[1])
    assert length == pytest.approx(2 * r.problem.robot_radius, rel=0.1)
    assert math.isfinite(length)


@pytest.mark.parametrize("which", ["nav", "arm"])
def test_floors_drawn_per_pixel_match_tinyrenderers_own(which, nav_problem, arm_problem, nav_shown, arm_shown):
    """The floors are not bodies of the renderer's world: the pixels where TinyRenderer drew
    nothing get the floor colour wherever the pixel's ray meets a floor's top face. The same
    scene with real floor boxes (and whole boxes, not open ones with tops filled in), rendered by
    TinyRenderer, differs on edge pixels only."""
    from vlmplan._pybullet import pybullet
    from vlmplan.render.renderer import LIGHT, SKY, floor_colour

    problem, shown = (nav_problem, nav_shown) if which == "nav" else (arm_problem, arm_shown)
    with Renderer(problem) as mine_r:
        views = [mine_r.cameras(640, 480, shown)["perspective"], mine_r.cameras(640, 480, shown)["top"]]
        if which == "nav":
            views.append(mine_r.view.follow((*problem.start, 0.4), 226, 170))
        ours = [mine_r.background(cam).rgb.copy() for cam in views]
    # the reference: TinyRenderer's own boxes (their tops too) and floors
    view = view_for(problem, open_boxes=False)
    with Renderer(problem, view=view) as r:
        cid = r.world.client
        floors = r.view.floors()
        assert floors, "every scene stands on a floor"
        for half, centre, rgba in floors:  # what the renderer drew before: real boxes
            box = dict(halfExtents=half, rgbaColor=list(rgba), physicsClientId=cid)
            vis = pybullet.createVisualShape(pybullet.GEOM_BOX, **box)
            pybullet.createMultiBody(0.0, -1, vis, centre, physicsClientId=cid)
        for cam, mine in zip(views, ours):
            _, _, rgba, _, seg = pybullet.getCameraImage(
                cam.width, cam.height, list(cam.view), list(cam.projection),
                renderer=pybullet.ER_TINY_RENDERER, physicsClientId=cid, **LIGHT,
            )  # fmt: skip
            ref = np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)[:, :, :3].copy()
            ref[np.asarray(seg).reshape(cam.height, cam.width) < 0] = SKY
            differ = int(np.any(ref != mine, axis=-1).sum())
            floor_px = sum(int(np.all(mine == floor_colour(c), axis=-1).sum()) for _, _, c in floors)
            assert floor_px > 0.02 * cam.width * cam.height  # the floor is in view at all
            assert differ <= 0.001 * cam.width * cam.height, (cam.name, differ)
    view.world.close()


def test_the_drawn_husky_is_pybullet_datas_with_lighter_meshes():
    """The Husky images draw is pybullet_data's URDF, unchanged, over meshes decimated to fewer
    triangles within 2 mm of each mesh's extent (``tools/make_light_robots.py``)."""
    import struct
    import xml.etree.ElementTree as ET
    from pathlib import Path

    import pybullet_data

    from vlmplan.render.robots import HUSKY_URDF

    original = Path(pybullet_data.getDataPath()) / "husky" / "husky.urdf"
    assert Path(HUSKY_URDF).read_bytes() == original.read_bytes()

    def triangles(stl: Path) -> np.ndarray:
        data = stl.read_bytes()
        (n,) = struct.unpack_from("<I", data, 80)
        rec = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
        return np.frombuffer(data, dtype=rec, count=n, offset=84)["v"].reshape(-1, 3)

    meshes = {m.get("filename") for m in ET.parse(original).getroot().iterfind("link/visual/geometry/mesh")}
    assert len(meshes) == 5
    full = light = 0
    for name in sorted(meshes):
        a, b = triangles(original.parent / name), triangles(Path(HUSKY_URDF).parent / name)
        full, light = full + len(a), light + len(b)
        np.testing.assert_allclose(b.min(0), a.min(0), atol=2e-3, err_msg=name)
        np.testing.assert_allclose(b.max(0), a.max(0), atol=2e-3, err_msg=name)
    assert light < 0.35 * full


@pytest.mark.parametrize("which", ["nav", "arm"])
def test_open_boxes_with_filled_in_tops_render_like_whole_boxes(which, nav_problem, arm_problem, nav_shown, arm_shown):
    """The renderer's world draws boxes without their tops and fills the tops in per pixel, in
    front of whatever TinyRenderer drew behind them: the colours, the segmentation and the
    occluders' depth equal a world of whole boxes but for a few pixels along the tops' edges."""
    problem, shown = (nav_problem, nav_shown) if which == "nav" else (arm_problem, arm_shown)
    whole, opened = view_for(problem, open_boxes=False), view_for(problem, open_boxes=True)
    assert view_for(problem).open_boxes == (which == "arm")  # what images use: the arm's table
    with Renderer(problem, view=opened) as r, Renderer(problem, view=whole) as ref:
        assert r.world.open_tops and not ref.world.open_tops
        tops = {body for body, _, _ in r.world.open_tops}
        cams = r.cameras(640, 480, shown)
        for cam in (cams["perspective"], cams["top"]):
            a, b = r.background(cam), ref.background(cam)
            n = cam.width * cam.height
            assert a.seg is not None and b.seg is not None
            assert int((a.seg != b.seg).sum()) <= 0.0005 * n, cam.name
            assert int(np.any(a.rgb != b.rgb, axis=-1).sum()) <= 0.0005 * n, cam.name
            on_tops = np.isin(b.seg, list(tops))
            assert on_tops.sum() > 0.01 * n  # the boxes are in view (the table fills an arm image)
            both = np.isfinite(a.occluder_depth) & np.isfinite(b.occluder_depth)
            assert int((np.isfinite(a.occluder_depth) != np.isfinite(b.occluder_depth)).sum()) <= 0.0005 * n
            assert float(np.abs(a.occluder_depth[both] - b.occluder_depth[both]).max()) < 0.005
    whole.world.close()
    opened.world.close()


def test_plane_hits_match_a_direct_ray_plane_test():
    """:func:`plane_hits` (per-row intervals of affine tests) against intersecting each pixel's
    ray with the plane and testing the point: the same pixels but for rounding at the edges, and
    the same depth — for turned boxes, boxes partly behind the eye and boxes out of view."""
    from vlmplan.render.camera import PIXEL_OFFSET, Camera
    from vlmplan.render.renderer import plane_hits

    rng = np.random.default_rng(5)
    checked = below = 0
    for _ in range(60):
        eye = rng.uniform([-3, -3, 0.2], [3, 3, 4])
        target = rng.uniform([-1, -1, 0], [1, 1, 0.5])
        cam = Camera(tuple(eye), tuple(target), (0.0, 0.0, 1.0), float(rng.uniform(40, 80)), 0.05, 20.0, 160, 120)
        half = rng.uniform([0.05, 0.05, 0.05], [2.0, 1.5, 0.6])
        centre = rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 0.8])
        yaw = float(rng.uniform(-math.pi, math.pi))
        # direct: the pixel's ray (through its NDC point at the near and far planes) meets z = top
        W, H = cam.width, cam.height
        u = np.arange(W) - PIXEL_OFFSET[0]
        v = np.arange(H) - PIXEL_OFFSET[1]
        x, y = np.meshgrid(2.0 * u / W - 1.0, 1.0 - 2.0 * v / H)
        inv = np.linalg.inv(cam.pv)
        ends = []
        for zn in (-1.0, 1.0):
            p = np.stack([x, y, np.full_like(x, zn), np.ones_like(x)], axis=-1) @ inv.T
            ends.append(p[..., :3] / p[..., 3:])
        top = centre[2] + half[2]
        t = (top - ends[0][..., 2]) / (ends[1][..., 2] - ends[0][..., 2])
        pt = ends[0] + t[..., None] * (ends[1] - ends[0])
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = pt[..., 0] - centre[0], pt[..., 1] - centre[1]
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        want = (t >= 0) & (t <= 1) & (np.abs(lx) <= half[0]) & (np.abs(ly) <= half[1])
        got = np.zeros((H, W), dtype=bool)
        depth = np.full((H, W), np.nan)
        hits = plane_hits(cam, half, centre, yaw)
        if hits is not None:
            rows, cols, hit, dist = hits
            got[rows, cols] = hit
            depth[rows, cols] = np.where(hit, dist, np.nan)
        if cam.eye[2] <= centre[2] + half[2]:  # from below: TinyRenderer draws no top, nor do we
            want[:] = False
        assert int((got != want).sum()) <= 2 + 0.01 * want.sum()
        below += int(cam.eye[2] <= centre[2] + half[2])
        if want.any():
            checked += 1
            both = got & want
            assert np.allclose(depth[both], cam.depth(pt[both]), rtol=1e-6, atol=1e-6)
    assert checked >= 10 and below >= 3


def test_owner_masks_count_the_same_in_8_and_32_bits():
    """Owner masks are 8-bit while the trail ids fit and 32-bit beyond: the same drawing gives the
    same pixels per owner either way (the overlay's own id counted for nobody)."""
    from PIL import Image

    from vlmplan.render.overlay import OwnerDraw, draw_dots, owner_counts, owner_mask

    rng = np.random.default_rng(2)
    small, big = owner_mask((120, 90), 6), owner_mask((120, 90), 300)
    assert small.mode == "L" and big.mode == "I"
    wide = Image.new("I", (120, 90), 0)  # the reference: ids 1..6 drawn into a 32-bit mask
    for mask in (small, big, wide):
        d = OwnerDraw(None, mask)
        for owner in range(1, 7):
            d.owner = owner
            xy = rng.uniform([0, 0], [120, 90], size=(15, 2))
            draw_dots(d, xy, rng.random(15) < 0.3, (0, 0, 0), 4.0)  # type: ignore[arg-type]
        d.owner = d.overlay
        d.rectangle([10, 10, 40, 30], fill=(0, 0, 0))
        rng = np.random.default_rng(2)  # the same dots in every mask
    counts = [owner_counts(m, 6) for m in (small, big)]
    ref = np.bincount(np.asarray(wide).ravel().clip(0, 7), minlength=8)[:7]
    assert counts[0][1:].tolist() == counts[1][1:].tolist() == ref[1:].tolist()
    assert counts[0][1:].sum() > 0 and d.overlay in (255, -1)


def test_nav_perspective_is_the_view_the_full_scoring_would_choose(nav_problem, nav_shown):
    """nav_perspective ray-tests the route only for eyes that pass the coverage and uniformity
    thresholds: it still picks the eye the documented rule picks from every view's full score
    (:func:`nav_views`): the first height with a passing eye, the best there, else the best
    overall — for the fixture's route, and for one no eye sees (the fallback)."""
    from vlmplan.render.camera import NAV_EYE_HEIGHTS, hull_points, nav_perspective, nav_views

    with Renderer(nav_problem) as r:
        trails = r._trails(nav_shown)
        interests = [r.view.interest(trails)]
        it = dict(interests[0])  # a "route" inside the obstacles: no eye sees it, the fallback decides
        it["vis"] = np.array([[*o.center[:2], sum(o.z_range()) / 2] for o in nav_problem.scene.objects if o.obstacle])
        interests.append(it)
        fallbacks = 0
        for it in interests:
            args = (nav_problem.scene.bounds, it["region"], hull_points(it["fit"]), it["vis"], 640, 480)
            kw = dict(client=r.world.client, ignore_bodies=[r.robot_body])
            views = nav_views(*args, **kw)
            want = None
            for h in NAV_EYE_HEIGHTS:
                level = [(s.value, -i, cam) for i, (hh, s, cam) in enumerate(views) if hh == h and s.ok]
                if level:
                    want = max(level, key=lambda t: (t[0], t[1]))[2]
                    break
            if want is None:
                fallbacks += 1
                want = max(((s.value, -i, cam) for i, (_, s, cam) in enumerate(views)), key=lambda t: (t[0], t[1]))[2]
            assert nav_perspective(*args, **kw) == want
        assert fallbacks == 1


def test_pooled_worlds_rebuilt_for_other_scenes_draw_what_fresh_ones_draw():
    """shared_renderer keeps one world per worker and, for a problem of another scene, rebuilds it
    in the same PyBullet client (a new client costs ~20 ms): every body removed and created again
    with the same ids. Over problems of three scenes per task, in an order that revisits one, the
    pooled world's backgrounds, segmentation and depth equal a fresh renderer's and its images are
    byte-identical (what keeps images the same whatever a worker rendered before)."""
    from vlmplan.render import renderer as R

    names = [
        "panda_desk/mug_to_book",
        "panda_kitchen_table/can_to_bowl",
        "panda_desk/laptop_to_book",
        "panda_tabletop/ball_to_mug",
        "two_room_flat/sofa_to_bed",
        "l_shaped_flat/bed_to_fridge",
        "two_room_flat/fridge_to_tv",
    ]
    R.clear_cache()
    views: dict[str, list] = {"navigation": [], "manipulation": []}  # kept alive: compared by identity
    for name in names:
        problem = vlmplan.scenes.problem(name)
        path = np.vstack([np.asarray(problem.start, float), np.asarray(problem.goal, float)])
        cands = [vlmplan.Candidate.from_path(problem, path, index=0)]
        outs = []
        with R.shared_renderer(problem) as pooled:
            views[problem.task].append(pooled.view)
            outs.append(_world_render(pooled, cands))
        assert pooled.closed  # a closed renderer draws no more, though its pooled world lives on
        with pytest.raises(vlmplan.RenderError):
            pooled.background(pooled.cameras(320, 240, cands)["top"].resized(64, 48))
        with Renderer(problem) as fresh:
            outs.append(_world_render(fresh, cands))
        (fa, ia), (fb, ib) = outs
        for a, b in zip(fa, fb):
            assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.seg, b.seg), name
            assert np.array_equal(a.occluder_depth, b.occluder_depth), name
        assert ia == ib, name
    # one view per task, its world rebuilt (a new view per scene would be a new object each)
    assert all(v is seen[0] for seen in views.values() for v in seen) and all(views.values())
    R.clear_cache()


def _world_render(r, cands):
    cams = r.cameras(320, 240, cands)
    frames = [r.background(cams["perspective"]), r.background(cams["top"])]
    images = [img.tobytes() for lay in ("single", "gallery") for img in r.render(cands, lay, width=320, height=240)]
    return frames, images
