"""``vlmplan plan``, ``select`` and ``problems``.

``vlmplan plan`` (the main job) plans n candidates for a built-in problem (default
``two_room_flat/sofa_to_bed``) or for a scene file, clusters them to k, renders every image
layout (single image from the perspective and top cameras, one image per trail, the screenshot
gallery) and writes the PNGs, a top-down map of all candidates (``candidates.png``), the paths
(``candidates.npz``) and a JSON summary (``candidates.json``) to an output folder.
``vlmplan select --instruction "..."`` does the same and then scores the shown candidates against
the instruction (``--scorer geometric``, offline, or ``random``) and writes the chosen path's image.
``vlmplan problems`` lists the built-in problems.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenes
from ..cluster import Clusters, cluster
from ..errors import InstructionError, SettingsError
from ..planning import sample
from ..plot import draw_map
from ..preferences import TAG_MODES, objects_to_tag, parse
from ..problems import NavigationProblem, Problem
from ..render.layouts import ImageSettings
from ._common import positive_float, positive_int, writable_dir

#: The main job's images: layout → file prefix.
MAIN_JOB_IMAGES = {"single": "single_perspective", "single_top": "single_top", "multi": "multi", "gallery": "gallery"}


def _problem_from_args(args: argparse.Namespace) -> Problem:
    if args.scene_file is None:
        given = [name for name, v in (("--start", args.start), ("--goal", args.goal)) if v is not None]
        if given:
            raise SettingsError(
                f"{' and '.join(given)} only apply with --scene-file; a built-in problem "
                f"({args.problem}) has its own start and goal"
            )
        if args.radius is not None:
            raise SettingsError("--radius only applies with --scene-file; a built-in problem has its own robot")
        return scenes.problem(args.problem)
    if args.start is None or args.goal is None:
        raise SettingsError("--scene-file needs --start X Y and --goal X Y")
    scene = scenes.load_file(args.scene_file)
    return NavigationProblem(
        scene, start=tuple(args.start), goal=tuple(args.goal), robot_radius=0.3 if args.radius is None else args.radius
    )


def _write_outputs(problem: Problem, candidates, clusters: Clusters, colors: list[str], out: Path) -> list[Path]:
    written = []
    start, goal = problem.endpoints
    written.append(
        draw_map(
            problem.scene, [c.trail for c in candidates], out / "candidates.png", start=tuple(start), goal=tuple(goal)
        )
    )
    arrays = {f"path_{c.index:03d}": c.path for c in candidates}
    arrays.update({f"ee_path_{c.index:03d}": c.ee_path for c in candidates if c.ee_path is not None})
    np.savez(out / "candidates.npz", **arrays)
    written.append(out / "candidates.npz")
    shown = {c.index: (colors[i], clusters.sizes[i]) for i, c in enumerate(clusters)}
    meta = {
        "task": problem.task,
        "scene": problem.scene.to_dict(),
        "start": list(problem.start),
        "goal": list(problem.goal),
        "wall_time_s": candidates.wall_time,
        "candidates": [
            {
                "index": c.index,
                "planner": c.planner,
                "cost": c.cost_name,
                "seed": c.seed,
                "length": c.length,
                "waypoints": len(c.path),
                "planning_time_s": c.planning_time,
                "shown_as": shown.get(c.index, (None, 0))[0],
                "cluster_size": shown.get(c.index, (None, 0))[1],
            }
            for c in candidates
        ],
        "failed": [
            {"index": f.index, "planner": f.planner, "cost": f.cost_name, "seed": f.seed, "status": f.status}
            for f in candidates.failed
        ],
    }
    (out / "candidates.json").write_text(json.dumps(meta, indent=2))
    written.append(out / "candidates.json")
    return written


def _tags(args: argparse.Namespace, problem: Problem) -> tuple[str, ...]:
    """The objects whose labels the images show (``--tags``; "named": the instruction's and the goal's)."""
    named: set[str] = set()
    instruction = getattr(args, "instruction", None)
    if instruction:
        try:
            named = {o for p in parse(instruction, problem.scene) for o in p.objects}
        except InstructionError:
            pass
    return objects_to_tag(problem, named, args.tags)


def _render_layouts(r, clusters: Clusters, out: Path, settings: ImageSettings, tags: tuple[str, ...]) -> list[Path]:
    """Every layout of the shown candidates, written as PNGs (``r`` is a vlmplan.render.Renderer)."""
    from ..render import render_layouts, save_images

    images = render_layouts(r, list(clusters), MAIN_JOB_IMAGES, settings, tags=tags)
    return [p for name, prefix in MAIN_JOB_IMAGES.items() for p in save_images(images[name], out, prefix=prefix)]


def _plan_and_render(args: argparse.Namespace, problem: Problem, r) -> tuple:
    """The main job's common part: plan, cluster, print, render every layout (unless
    ``--no-images``), write the outputs. Returns (candidates, clusters, colours, written paths)."""
    settings = ImageSettings(width=args.width, height=args.height)
    out = writable_dir(args.out)
    candidates = sample(problem, n=args.n, seed=args.seed, threads=args.threads, time_limit=args.time_limit)
    name = args.problem if args.scene_file is None else f"{args.scene_file}"
    print(
        f"{problem.task} problem {name}: start {tuple(round(v, 3) for v in problem.start)} → "
        f"goal {tuple(round(v, 3) for v in problem.goal)}"
    )
    print(candidates.summary())
    clusters = cluster(candidates, k=args.k, seed=args.seed)
    images: list[Path] = []
    colours = [f"trail_{i}" for i in range(clusters.k)]
    if r is not None:
        colours = [name for name, _ in r.trail_colors(clusters.k)]
        images = _render_layouts(r, clusters, out, settings, _tags(args, problem))
    print(
        f"{clusters.k} clusters shown: "
        + ", ".join(
            f"{colour} = {c.planner}:{c.cost_name} run {c.index} (stands for {n})"
            for colour, c, n in zip(colours, clusters, clusters.sizes)
        )
    )
    return candidates, clusters, colours, images + _write_outputs(problem, candidates, clusters, colours, out)


def cmd_plan(args: argparse.Namespace) -> int:
    from ..render import Renderer

    problem = _problem_from_args(args)
    if args.no_images:
        written = _plan_and_render(args, problem, None)[3]
    else:
        with Renderer(problem) as r:
            written = _plan_and_render(args, problem, r)[3]
    for path in written:
        print(f"wrote {path}")
    return 0


def cmd_select(args: argparse.Namespace) -> int:
    from PIL import ImageDraw

    from ..render import Renderer, save_images
    from ..scoring import Shown, get_scorer

    problem = _problem_from_args(args)
    if args.scorer not in ("geometric", "random"):
        raise SettingsError(
            f"unknown scorer '{args.scorer}' for select; use geometric or random "
            "(a VLM: vlmplan.select(..., scorer='openai') from Python, or vlmplan eval)"
        )
    scorer = get_scorer(args.scorer)
    out = Path(args.out)
    with Renderer(problem) as r:
        _, clusters, colours, written = _plan_and_render(args, problem, r)
        palette = r.trail_colors(clusters.k)
        answer = scorer.answer(Shown(problem, tuple(clusters), tuple(colours)), args.instruction)
        print(f"instruction: {args.instruction}")
        print(f"scorer {scorer.name}" + (f" read: {', '.join(answer.preferences)}" if answer.preferences else ""))
        print(answer.text)
        if answer.best is not None and answer.message:
            print(f"note: {answer.message}")
        if answer.best is None:
            for path in written:
                print(f"wrote {path}")
            return 3
        chosen = colours.index(answer.best)
        view = r.camera("perspective", args.width, args.height, list(clusters))  # the single image's view
        marked = r.render(
            [clusters[chosen]], "single", camera=view, colors=[palette[chosen]], tags=_tags(args, problem)
        )[0]
        draw = ImageDraw.Draw(marked)
        score = answer.scores.get(answer.best)
        label = (
            f"chosen: {answer.best}" + (f" ({score:.0f}/100)" if score is not None else "") + f" - {args.instruction}"
        )
        draw.rectangle([0, marked.height - 22, marked.width, marked.height], fill=(255, 255, 255))
        draw.text((6, marked.height - 17), label[:110], fill=palette[chosen][1])
        written += save_images([marked], out, prefix="choice")
    c = clusters[chosen]
    print(f"chosen: {answer.best} = {c.planner}:{c.cost_name} run {c.index}, length {c.length:.2f}")
    np.save(out / "choice_path.npy", c.path)
    (out / "choice.json").write_text(
        json.dumps(
            {
                "instruction": args.instruction,
                "scorer": scorer.name,
                "preferences": list(answer.preferences),
                "scores": answer.scores,
                "chosen_colour": answer.best,
                "chosen_run": c.index,
            },
            indent=2,
        )
    )
    for path in written + [out / "choice_path.npy", out / "choice.json"]:
        print(f"wrote {path}")
    return 0


def cmd_problems(args: argparse.Namespace) -> int:
    for name in scenes.problem_names():
        p = scenes.problem(name)
        print(
            f"{name:34s} {p.task:13s} start {tuple(round(v, 2) for v in p.start)} "
            f"goal {tuple(round(v, 2) for v in p.goal)}"
        )
    return 0


def _problem_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--problem",
        default=scenes.DEFAULT_PROBLEM,
        help=f"built-in problem (default {scenes.DEFAULT_PROBLEM}); see `vlmplan problems`",
    )
    p.add_argument("--scene-file", help="a scene JSON file (navigation) instead of a built-in problem")
    p.add_argument("--start", type=float, nargs=2, metavar=("X", "Y"), help="start with --scene-file")
    p.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"), help="goal with --scene-file")
    p.add_argument("--radius", type=positive_float, default=None, help="robot radius for --scene-file (m, default 0.3)")
    p.add_argument("-n", type=positive_int, default=50, help="number of planner runs (default 50)")
    p.add_argument("-k", type=positive_int, default=6, help="clusters, i.e. trails shown in the images (default 6)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=positive_int, default=None, help="worker threads (default: all cores)")
    p.add_argument("--time-limit", type=positive_float, default=None, help="seconds for the whole batch")
    p.add_argument("--width", type=int, default=640, help="single/multi image width in pixels (default 640)")
    p.add_argument("--height", type=int, default=480, help="single/multi image height in pixels (default 480)")
    p.add_argument("--out", default="vlmplan-out", help="output folder (default ./vlmplan-out)")


def add_commands(sub: Any) -> None:
    p = sub.add_parser("plan", help="plan diverse candidate paths, cluster them and render the images")
    _problem_args(p)
    p.add_argument("--no-images", action="store_true", help="skip rendering (plan and cluster only)")
    p.add_argument(
        "--tags",
        choices=TAG_MODES,
        default="all",
        help="label the objects in the images: all (default), named (the goal's), none",
    )
    p.set_defaults(func=cmd_plan)
    sel = sub.add_parser("select", help="plan, cluster, render, and choose the path that matches an instruction")
    sel.add_argument("--instruction", required=True, help='e.g. "go to the bed, staying away from the lamp"')
    _problem_args(sel)
    sel.add_argument("--scorer", default="geometric", help="geometric (default, offline) or random")
    sel.add_argument(
        "--tags",
        choices=TAG_MODES,
        default="named",
        help="label the objects in the images: named (default: the instruction's and the goal's), all, none",
    )
    sel.set_defaults(func=cmd_select, no_images=False)
    q = sub.add_parser("problems", help="list the built-in problems")
    q.set_defaults(func=cmd_problems)
