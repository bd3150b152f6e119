"""Rendering stage: camera images of a problem's scene with candidate trails drawn on top.

    import vlmplan
    from vlmplan.render import Renderer, render, save_images

    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    shown = vlmplan.cluster(vlmplan.sample(problem, n=50, seed=0), k=6, seed=0)
    with Renderer(problem) as r:                       # one PyBullet world, cached backgrounds
        single = r.render(shown, "single")             # [1 image, 640 x 480]
        top = r.render(shown, "single_top")            # [1 image, seen from above]
        multi = r.render(shown, "multi", camera="top") # [6 images]
        gallery = r.render(shown, "gallery", max_pixels=1_000_000)
        names = r.trail_colors(len(shown))             # [("red", (230, 25, 35)), ...] in candidate order
    save_images(single + multi + gallery, "out", prefix="sofa_to_bed")

A :class:`Renderer` owns one headless PyBullet world (:class:`vlmplan.sim.PyBulletWorld`, a
``DIRECT`` client) built from the problem's scene and the robot: the Franka Panda
with its real meshes for arm problems, pybullet_data's Husky (scaled so its length is the robot's
diameter ``2 · robot_radius``, repainted grey so it clashes with no trail colour) for navigation.
Images come from PyBullet's CPU ``ER_TINY_RENDERER``; the trails are drawn afterwards in 2D with
Pillow, at the pixels the same view/projection matrices give (:mod:`vlmplan.render.camera`, which
also describes the camera presets ``"perspective"`` and ``"top"``). The floor (and the ground
around a home) is not a body of the world: TinyRenderer shades every pixel of every face it
draws, and the floor boxes were most of a navigation image's pixels (and most of its render
time); they are flat and uniformly lit, so the renderer fills the pixels where TinyRenderer drew
nothing with the colour TinyRenderer gives such a face (read from a probe render) wherever the
pixel's ray meets a floor's top face (:func:`~vlmplan.render.renderer.floor_map`) — the same image
but for a few pixels along the floor's edges, at a third of the cost for a home's 640×480 view.

Layouts (:data:`vlmplan.render.layouts.LAYOUTS`, the one table every stage names them from):

* ``"single"`` — one image, every trail a dotted line in its own named colour (:data:`PALETTE`,
  skipping colours close to the scene's own, :func:`palette_for`), start (a white ring around the
  robot's start, with a black centre point) and goal (a white star) marked and labelled, a legend
  naming the colours in the image corner that covers the fewest dots;
* ``"single_top"`` — the same from the ``"top"`` camera;
* ``"multi"`` — one such image per trail (same camera and background for all);
* ``"gallery"`` — one row per trail, labelled with its colour name written in that colour, each
  row ``frames`` (≥ 2, default 4) renders of the robot posed at evenly spaced points along its
  path (by arc length: metres for the base, radians in joint space for the arm; frame 1 is the
  start, the last the goal), the row's trail drawn on each and the robot's point ringed. For
  navigation the default gallery camera is ``"follow"`` (behind and above the robot, which is a
  few pixels wide in a view of the whole route); for the arm it is ``"perspective"``.

Trails: the problem's own workspace trail (:meth:`vlmplan.problems.NavigationProblem.trail`):
navigation → the base path, drawn :data:`TRAIL_HEIGHT` above the floor; manipulation → the tool
point along the joint path densified to :data:`~vlmplan.problems.ARM_TRAIL_STEP` rad (forward
kinematics, so the dots follow the real curve between waypoints). Dots are spaced evenly along the trail in
image space (so a smoothed path with few waypoints still gets a full dotted line); where trails
overlap the colours take turns (:func:`vlmplan.render.screen.place_dots`); dots behind an object
(depth test against the rendered depth buffer; the robot itself never counts) are drawn as hollow
rings.

Size: ``width × height`` exactly, or scaled down (aspect kept, sizes floored) until
``width · height ≤ max_pixels``; images are *rendered* at the final size, never resampled.

Cost: the background (scene + robot at its start pose, no trails) is rendered once per camera and
size and cached in the :class:`Renderer`; every further single/multi image is a copy of it plus
the overlay (a few ms). Camera presets are fitted to the trails given (cached per aspect ratio),
so all images of one candidate set share one camera and background. Gallery frames are full
renders (the robot moves); identical poses within a gallery (every arm row starts and ends at the
same configuration) are rendered once. :func:`render` given a problem keeps a renderer for it
(:func:`renderer_for`), so repeated calls reuse all of this too. :func:`shared_renderer` keeps the
last PyBullet world itself (per scene and robot), so problems of one scene rendered one after
another build the world (the Panda's meshes) once.

Determinism: TinyRenderer, numpy and Pillow are deterministic and :func:`save_images` writes PNGs
without metadata, so the same inputs give the same bytes (checked across processes).

Modules: :mod:`~vlmplan.render.renderer` (the :class:`Renderer`), :mod:`~vlmplan.render.robots`
(what differs per task), :mod:`~vlmplan.render.camera` (cameras and presets),
:mod:`~vlmplan.render.screen` (projection and dot placement), :mod:`~vlmplan.render.overlay`
(drawing), :mod:`~vlmplan.render.palette` (trail colours), :mod:`~vlmplan.render.layouts`
(the layout table, sizes, PNG writing).
"""

from __future__ import annotations

from .camera import PIXEL_OFFSET, Camera, fit_view, follow_camera, top_camera
from .layouts import (
    DEFAULT_GALLERY_WIDTH,
    DEFAULT_SIZE,
    KINDS,
    LAYOUTS,
    ImageSettings,
    Layout,
    RenderedImages,
    encode_images,
    image_names,
    image_size,
    layout,
    png_bytes,
    render_layouts,
    save_images,
)
from .palette import MIN_SCENE_DELTA_E, PALETTE, delta_e, palette_for, resolve_colors, scene_colors, srgb_to_lab
from .renderer import (
    Frame,
    Renderer,
    camera_presets,
    clear_cache,
    render,
    renderer_for,
    shared_renderer,
    trail_colors,
)
from .robots import TRAIL_HEIGHT, Trail

__all__ = [
    "Renderer",
    "render",
    "camera_presets",
    "trail_colors",
    "save_images",
    "png_bytes",
    "encode_images",
    "image_names",
    "shared_renderer",
    "renderer_for",
    "clear_cache",
    "render_layouts",
    "RenderedImages",
    "ImageSettings",
    "Layout",
    "layout",
    "LAYOUTS",
    "KINDS",
    "DEFAULT_SIZE",
    "DEFAULT_GALLERY_WIDTH",
    "image_size",
    "Camera",
    "Frame",
    "Trail",
    "PALETTE",
    "palette_for",
    "resolve_colors",
    "scene_colors",
    "delta_e",
    "srgb_to_lab",
    "MIN_SCENE_DELTA_E",
    "TRAIL_HEIGHT",
    "PIXEL_OFFSET",
    "fit_view",
    "top_camera",
    "follow_camera",
]
