"""Rendering a dataset's image sets: CPU seconds per image set and per layout, as the dataset
build renders them.

It builds (or reads, ``--dataset DIR``) a small dataset with the default image settings (640×480
single/multi images, 1024-px galleries of 4 frames, k = 6), then re-renders every image set of
it in this process, ``--reps`` times, measuring **CPU time** (``time.process_time``: what a
worker spends, whatever else the machine runs):

* ``image set``: the build's render step itself (``vlmplan.dataset.tasks.render_task``: renderer
  set-up, every layout, PNG encoding, geometry and item record), output to a temporary directory,
  rendering every background itself (as a resumed build does); ``in a build``: the same step given
  the two backgrounds the plan step rendered for its measures (what a build does since the plan
  step hands them over; timed only on versions that take them);
* per layout (``single``, ``single_top``, ``multi``, ``gallery``): the renderer call the build
  makes for it plus the PNG encoding of its images, on a fresh :class:`~vlmplan.render.Renderer`;
  ``set-up``: building that renderer (its PyBullet world: the scene and the robot).

Figures are means per image set (navigation and manipulation separately) and the median per
set. Every image is also hashed: the digest of all PNGs is printed, so two versions (or two
runs) can be compared for identical output.

The peer is the package as it was before a change: run this script with ``PYTHONPATH`` pointing
at an older checkout (with its built extension) on the same ``--dataset`` directory.

Usage::

    python benches/render_sets.py                       # builds a 30-item dataset first (~1-2 min)
    python benches/render_sets.py --dataset DIR --reps 2 --json out.json
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import inspect
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

#: A small dataset at the default image settings: 8 navigation + 16 manipulation items.
SMALL = {"quotas": {"navigation": {"proximity": 5, "style": 3}, "manipulation": {"proximity": 9, "style": 7}}}
LAYOUTS = ("single", "single_top", "multi", "gallery")


def _sets(root: Path) -> list[tuple[dict, dict]]:
    """(plan record, item record) of every rendered image set of a built dataset."""
    out = []
    for p in sorted((root / "records" / "items").glob("*.json")):
        items = json.loads(p.read_text())
        plan = json.loads((root / "records" / "plan" / p.name).read_text())
        out.append((plan, items))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", type=Path, help="a built dataset (default: build a small one in a temporary dir)")
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    import vlmplan
    from vlmplan.dataset import DEFAULT_CONFIG, build
    from vlmplan.dataset.config import DatasetConfig
    from vlmplan.dataset.showing import camera_from_dict
    from vlmplan.dataset.tasks import render_task
    from vlmplan.planning import Candidate
    from vlmplan.problems import problem_from_dict
    from vlmplan.records import PlanRecord
    from vlmplan.render import Renderer, png_bytes, shared_renderer

    tmp = tempfile.TemporaryDirectory(prefix="vlmplan-render-sets-")
    root = args.dataset
    if root is None:
        root = Path(tmp.name) / "ds"
        cfg0 = copy.deepcopy(DEFAULT_CONFIG)
        cfg0.update(SMALL)
        t0 = time.perf_counter()
        build(cfg0, root, executor="process", progress=False)
        print(
            f"built a {sum(sum(q.values()) for q in SMALL['quotas'].values())}-item dataset in {root} "
            f"({time.perf_counter() - t0:.0f} s)"
        )
    cfg = DatasetConfig.from_dict(
        {k: v for k, v in json.loads((root / "config.json").read_text()).items() if k != "records_format"}
    )
    cfg_dict = cfg.to_dict()
    cfg_dict["annotations"] = None
    settings = cfg.image_settings()
    sets = _sets(root)
    print(f"{len(sets)} image sets ({vlmplan.__file__})")

    per_set: dict[str, list[float]] = {"navigation": [], "manipulation": []}
    per_layout: dict[str, dict[str, list[float]]] = {t: {k: [] for k in ("set-up", *LAYOUTS)} for t in per_set}
    digest = hashlib.sha256()
    # a version whose render step takes the plan step's backgrounds is timed both ways
    handover = "backgrounds" in inspect.signature(render_task).parameters
    per_handover: dict[str, list[float]] = {t: [] for t in per_set}
    handover_digest = hashlib.sha256()
    for rep in range(args.reps):
        for plan, items in sets:
            rec = PlanRecord.from_record(plan)
            order, chosen = items["order"], items["chosen"]
            ways = [(per_set, digest, ())]
            if handover:  # the build's render step: drawn on the backgrounds the plan step rendered
                with shared_renderer(problem_from_dict(rec.problem)) as r:
                    bgs = {lay: r.background(camera_from_dict(d)) for lay, d in rec.cameras.items()}
                ways.append((per_handover, handover_digest, (bgs,)))
            for times, hashed, extra in ways:
                with tempfile.TemporaryDirectory() as out:
                    c0 = time.process_time()
                    render_task(cfg_dict, rec, order, chosen, out, *extra)
                    times[rec.task].append(time.process_time() - c0)
                    if rep == 0:
                        for p in sorted(Path(out).rglob("*.png")):
                            hashed.update(p.relative_to(out).as_posix().encode() + p.read_bytes())
            # per layout, the calls the build makes
            problem = problem_from_dict(rec.problem)
            cands = [Candidate.from_path(problem, rec.paths[i], index=rec.shown[i].run) for i in order]
            z = [order.index(i) for i in rec.draw_order] if rec.draw_order else None
            cams = {lay: camera_from_dict(d) for lay, d in rec.cameras.items()}
            c0 = time.process_time()
            with Renderer(problem) as r:
                per_layout[rec.task]["set-up"].append(time.process_time() - c0)
                for lay in cfg.layouts:
                    cam = cams.get("single" if lay == "multi" else lay)
                    size = {} if cam is not None else settings.size_of(lay)
                    c0 = time.process_time()
                    if lay == "multi":
                        imgs = r.render(cands, lay, camera=cam, tags=rec.tags, **size)
                    else:
                        imgs, _ = r.render_and_measure(cands, lay, camera=cam, order=z, tags=rec.tags, **size)
                    for img in imgs:
                        png_bytes(img)
                    per_layout[rec.task][lay].append(time.process_time() - c0)

    result: dict = {"sets": len(sets), "reps": args.reps, "png_sha256": digest.hexdigest(), "tasks": {}}
    print(f"\nCPU seconds per image set (mean; median in brackets), {args.reps} rep(s):")
    print(f"  {'':<14}" + "".join(f"{t:>24}" for t in per_set))
    rows = [("image set", {t: per_set[t] for t in per_set})]
    if handover:
        rows.append(("  in a build", per_handover))
    rows += [(k, {t: per_layout[t][k] for t in per_set}) for k in ("set-up", *LAYOUTS)]
    for name, by_task in rows:
        cells = []
        for t in per_set:
            v = by_task[t]
            cells.append(f"{statistics.mean(v):9.3f} ({statistics.median(v):.3f})" if v else f"{'-':>19}")
        print(f"  {name:<14}" + "".join(f"{c:>24}" for c in cells))
    for t in per_set:
        result["tasks"][t] = {
            "sets": len(per_set[t]) // max(args.reps, 1),
            "image_set_mean": statistics.mean(per_set[t]) if per_set[t] else None,
            "image_set_median": statistics.median(per_set[t]) if per_set[t] else None,
            "in_build_mean": statistics.mean(per_handover[t]) if per_handover[t] else None,
            **{f"{k}_mean": statistics.mean(v) if v else None for k, v in per_layout[t].items()},
        }
    print(f"\nPNG digest (all images, first rep): {result['png_sha256'][:16]}")
    if handover:
        same = handover_digest.hexdigest() == result["png_sha256"]
        print(f"  drawn on the plan step's backgrounds: {handover_digest.hexdigest()[:16]} (the same: {same})")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
