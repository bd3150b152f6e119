"""The ``vlmplan`` command.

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
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from . import scenes
from .errors import VlmplanError
from .planning import NavigationProblem, Problem, sample
from .cluster import Clusters, cluster
from .plot import draw_map


def _problem_from_args(args: argparse.Namespace) -> Problem:
    if args.scene_file is None:
        return scenes.problem(args.problem)
    if args.start is None or args.goal is None:
        raise VlmplanError("--scene-file needs --start X Y and --goal X Y")
    scene = scenes.load_file(args.scene_file)
    return NavigationProblem(scene, start=tuple(args.start), goal=tuple(args.goal), robot_radius=args.radius)


def _write_outputs(problem: Problem, candidates, clusters: Clusters, colors: list[str], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if problem.task == "navigation":
        trails = candidates.paths
        start, goal = problem.start, problem.goal
    else:
        trails = candidates.ee_paths
        start = problem.world.end_effector(list(problem.start))
        goal = problem.world.end_effector(list(problem.goal))
    written.append(draw_map(problem.scene, trails, out / "candidates.png", start=start, goal=goal))
    arrays = {f"path_{c.index:03d}": c.path for c in candidates}
    if problem.task == "manipulation":
        arrays.update({f"ee_path_{c.index:03d}": c.ee_path for c in candidates})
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
            {"index": c.index, "planner": c.planner, "cost": c.cost_name, "seed": c.seed, "length": c.length,
             "waypoints": len(c.path), "planning_time_s": c.planning_time,
             "shown_as": shown.get(c.index, (None, 0))[0], "cluster_size": shown.get(c.index, (None, 0))[1]}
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


def _render_layouts(r, clusters: Clusters, out: Path, width: int, height: int) -> list[Path]:
    """Every layout of the shown candidates, written as PNGs (``r`` is a vlmplan.render.Renderer)."""
    from .render import save_images

    paths: list[Path] = []
    paths += save_images(r.render(clusters, "single", camera="perspective", width=width, height=height),
                         out, prefix="single_perspective")
    paths += save_images(r.render(clusters, "single", camera="top", width=width, height=height),
                         out, prefix="single_top")
    paths += save_images(r.render(clusters, "multi", camera="perspective", width=width, height=height),
                         out, prefix="multi")
    paths += save_images(r.render(clusters, "gallery"), out, prefix="gallery")
    return paths


def _plan_and_render(args: argparse.Namespace, problem: Problem, r) -> tuple:
    """The main job's common part: plan, cluster, print, render every layout (unless
    ``--no-images``), write the outputs. Returns (candidates, clusters, colours, written paths)."""
    candidates = sample(problem, n=args.n, seed=args.seed, threads=args.threads, time_limit=args.time_limit)
    name = args.problem if args.scene_file is None else f"{args.scene_file}"
    print(f"{problem.task} problem {name}: start {tuple(round(v, 3) for v in problem.start)} → "
          f"goal {tuple(round(v, 3) for v in problem.goal)}")
    print(candidates.summary())
    clusters = cluster(candidates, k=args.k, seed=args.seed)
    out = Path(args.out)
    images: list[Path] = []
    colours = [f"trail_{i}" for i in range(clusters.k)]
    if r is not None:
        colours = [name for name, _ in r.trail_colors(clusters.k)]
        images = _render_layouts(r, clusters, out, args.width, args.height)
    print(f"{clusters.k} clusters shown: " + ", ".join(
        f"{colour} = {c.planner}:{c.cost_name} run {c.index} (stands for {n})"
        for colour, c, n in zip(colours, clusters, clusters.sizes)))
    return candidates, clusters, colours, images + _write_outputs(problem, candidates, clusters, colours, out)


def cmd_plan(args: argparse.Namespace) -> int:
    from .render import Renderer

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

    from .render import Renderer, save_images
    from .scoring import get_scorer

    problem = _problem_from_args(args)
    scorer = get_scorer(args.scorer)
    out = Path(args.out)
    with Renderer(problem) as r:
        _, clusters, colours, written = _plan_and_render(args, problem, r)
        palette = r.trail_colors(clusters.k)
        answer = scorer.answer(problem, list(clusters), colours, args.instruction)
        print(f"instruction: {args.instruction}")
        print(f"scorer {scorer.name}" + (f" read: {', '.join(answer.preferences)}" if answer.preferences else ""))
        print(answer.text)
        if answer.best is None:
            for path in written:
                print(f"wrote {path}")
            return 3
        chosen = colours.index(answer.best)
        view = r.camera("perspective", args.width, args.height, list(clusters))  # the single image's view
        marked = r.render([clusters[chosen]], "single", camera=view, colors=[palette[chosen]])[0]
        draw = ImageDraw.Draw(marked)
        score = answer.scores.get(answer.best)
        label = f"chosen: {answer.best}" + (f" ({score:.0f}/100)" if score is not None else "") + f" - {args.instruction}"
        draw.rectangle([0, marked.height - 22, marked.width, marked.height], fill=(255, 255, 255))
        draw.text((6, marked.height - 17), label[:110], fill=palette[chosen][1])
        written += save_images([marked], out, prefix="choice")
    c = clusters[chosen]
    print(f"chosen: {answer.best} = {c.planner}:{c.cost_name} run {c.index}, length {c.length:.2f}")
    np.save(out / "choice_path.npy", c.path)
    (out / "choice.json").write_text(json.dumps({
        "instruction": args.instruction, "scorer": scorer.name, "preferences": list(answer.preferences),
        "scores": answer.scores, "chosen_colour": answer.best, "chosen_run": c.index}, indent=2))
    for path in written + [out / "choice_path.npy", out / "choice.json"]:
        print(f"wrote {path}")
    return 0


def cmd_problems(args: argparse.Namespace) -> int:
    for name in scenes.problem_names():
        p = scenes.problem(name)
        print(f"{name:34s} {p.task:13s} start {tuple(round(v, 2) for v in p.start)} goal {tuple(round(v, 2) for v in p.goal)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vlmplan", description="Robot motion planning with language preferences.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan diverse candidate paths, cluster them and render the images")
    p.add_argument("--problem", default=scenes.DEFAULT_PROBLEM, help=f"built-in problem (default {scenes.DEFAULT_PROBLEM}); see `vlmplan problems`")
    p.add_argument("--scene-file", help="a scene JSON file (navigation) instead of a built-in problem")
    p.add_argument("--start", type=float, nargs=2, metavar=("X", "Y"))
    p.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"))
    p.add_argument("--radius", type=float, default=0.3, help="robot radius for --scene-file (m)")
    p.add_argument("-n", type=int, default=50, help="number of planner runs (default 50)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None, help="worker threads (default: all cores)")
    p.add_argument("--time-limit", type=float, default=None, help="seconds for the whole batch")
    p.add_argument("-k", type=int, default=6, help="clusters, i.e. trails shown in the images (default 6)")
    p.add_argument("--width", type=int, default=640, help="single/multi image width in pixels (default 640)")
    p.add_argument("--height", type=int, default=480, help="single/multi image height in pixels (default 480)")
    p.add_argument("--no-images", action="store_true", help="skip rendering (plan and cluster only)")
    p.add_argument("--out", default="vlmplan-out", help="output folder (default ./vlmplan-out)")
    p.set_defaults(func=cmd_plan)
    sel = sub.add_parser("select", help="plan, cluster, render, and choose the path that matches an instruction")
    sel.add_argument("--instruction", required=True, help='e.g. "go to the bed, staying away from the lamp"')
    sel.add_argument("--problem", default=scenes.DEFAULT_PROBLEM, help="built-in problem (see `vlmplan problems`)")
    sel.add_argument("--scene-file", help="a scene JSON file (navigation) instead of a built-in problem")
    sel.add_argument("--start", type=float, nargs=2, metavar=("X", "Y"))
    sel.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"))
    sel.add_argument("--radius", type=float, default=0.3)
    sel.add_argument("--scorer", default="geometric", help="geometric (default, offline) or random")
    sel.add_argument("-n", type=int, default=50)
    sel.add_argument("-k", type=int, default=6)
    sel.add_argument("--seed", type=int, default=0)
    sel.add_argument("--threads", type=int, default=None)
    sel.add_argument("--time-limit", type=float, default=None)
    sel.add_argument("--width", type=int, default=640)
    sel.add_argument("--height", type=int, default=480)
    sel.add_argument("--out", default="vlmplan-out")
    sel.set_defaults(func=cmd_select, no_images=False)
    from .dataset import add_cli as _add_dataset_cli

    _add_dataset_cli(sub)
    from .evaluate import add_cli as _add_eval_cli

    _add_eval_cli(sub)
    from .report import add_cli as _add_report_cli

    _add_report_cli(sub)
    from .export import add_cli as _add_export_cli

    _add_export_cli(sub)
    from .viewer import add_cli as _add_viewer_cli

    _add_viewer_cli(sub)
    q = sub.add_parser("problems", help="list the built-in problems")
    q.set_defaults(func=cmd_problems)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except VlmplanError as e:
        print(f"vlmplan: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vlmplan: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
