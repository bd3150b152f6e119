"""Rendering latency: camera images of candidate trails (PyBullet TinyRenderer + Pillow overlay).

For a navigation problem (``two_room_flat/sofa_to_bed``: Husky in a 10 m x 8 m flat) and a
manipulation problem (``panda_tabletop/left_to_right``: the Franka Panda with its real meshes) it
plans 50 candidates, keeps k = 6 (``vlmplan.cluster(candidates, k=6, seed=0)`` when the package
has it, else the first 6 candidates — the script says which) and times, as medians over
``--reps`` repetitions:

* ``renderer``: building a :class:`vlmplan.render.Renderer` (PyBullet DIRECT world, floor, robot);
* ``first single``: the first single image at 640x480 on a fresh renderer — camera preset fit
  (ray tests), the background render (TinyRenderer) and the overlay;
* ``TinyRenderer frame``: one 640x480 background render alone (what the cache saves);
* ``extra single`` / ``extra multi (per image)``: further images of the same problem, camera and
  size — a copy of the cached background plus the 2D overlay;
* ``gallery``: one gallery (6 rows x 4 frames, 1024 px wide; every frame a full render, except
  that identical poses — every arm row starts and ends alike — render once);
* ``end to end``: ``sample(n=50)`` → cluster → fresh renderer → single + multi + gallery
  (perspective camera), seed ``i + 1`` in repetition ``i``.

Targets (from the issue): ≤ 30 ms per extra single/multi image, ≤ 1 s end to end per problem.
The process is warmed up first (one untimed end-to-end run per problem: imports, the OS file cache
for the meshes, the Rust worlds), so the figures are steady-state ones.

Usage::

    python benches/render_latency.py            # ~1 minute on 2 cores
    python benches/render_latency.py --quick    # smoke run
    python benches/render_latency.py --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import vlmplan
from vlmplan.render import Renderer

PROBLEMS = {"navigation": "two_room_flat/sofa_to_bed", "manipulation": "panda_tabletop/left_to_right"}
K = 6
N = 50
SIZE = (640, 480)
TARGET_EXTRA_MS = 30.0
TARGET_E2E_S = 1.0


def pick(candidates: Any, k: int, seed: int = 0) -> tuple[list, str]:
    if hasattr(vlmplan, "cluster"):
        return list(vlmplan.cluster(candidates, k=k, seed=seed)), f"vlmplan.cluster(k={k}, seed={seed})"
    return list(candidates)[:k], f"first {k} candidates (vlmplan.cluster not available)"


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def bench_problem(name: str, reps: int) -> dict[str, Any]:
    problem = vlmplan.scenes.problem(name)
    candidates = vlmplan.sample(problem, n=N, seed=0)
    shown, how = pick(candidates, K)

    def end_to_end(seed: int) -> None:
        c = vlmplan.sample(problem, n=N, seed=seed)
        s, _ = pick(c, K)
        with Renderer(problem) as r:
            r.render(s, "single", width=SIZE[0], height=SIZE[1])
            r.render(s, "multi", width=SIZE[0], height=SIZE[1])
            r.render(s, "gallery")

    end_to_end(0)  # warm-up (imports, mesh files, Rust world)

    rows: dict[str, list[float]] = {
        k: []
        for k in (
            "renderer",
            "first single",
            "TinyRenderer frame",
            "extra single",
            "extra multi (per image)",
            "gallery",
            "end to end",
        )
    }
    for i in range(reps):
        dt, r = timed(lambda: Renderer(problem))
        rows["renderer"].append(dt)
        with r:
            dt, _ = timed(lambda: r.render(shown, "single", width=SIZE[0], height=SIZE[1]))
            rows["first single"].append(dt)
            cam = r.cameras(*SIZE, shown)["perspective"]
            dt, _ = timed(lambda: r._render(cam))
            rows["TinyRenderer frame"].append(dt)
            for _ in range(3):
                dt, _ = timed(lambda: r.render(shown, "single", width=SIZE[0], height=SIZE[1]))
                rows["extra single"].append(dt)
            dt, imgs = timed(lambda: r.render(shown, "multi", width=SIZE[0], height=SIZE[1]))
            rows["extra multi (per image)"].append(dt / len(imgs))
            dt, _ = timed(lambda: r.render(shown, "gallery"))
            rows["gallery"].append(dt)
        dt, _ = timed(lambda: end_to_end(i + 1))
        rows["end to end"].append(dt)
    return {
        "problem": name,
        "shown": how,
        "k": len(shown),
        "median_s": {k: statistics.median(v) for k, v in rows.items()},
        "min_s": {k: min(v) for k, v in rows.items()},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=7, help="repetitions per measurement (default 7)")
    ap.add_argument("--quick", action="store_true", help="2 repetitions")
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = ap.parse_args(argv)
    reps = 2 if args.quick else max(1, args.reps)

    results = {task: bench_problem(name, reps) for task, name in PROBLEMS.items()}

    print(
        f"vlmplan {vlmplan.__version__} render latency — {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, median of {reps}; images {SIZE[0]}x{SIZE[1]}, k = {K} of {N} candidates"
    )
    for task, res in results.items():
        print(f"  {task}: {res['problem']}, shown = {res['shown']}")
    print()
    header = f"{'':28s} {'navigation':>12s} {'manipulation':>13s}   target"
    print(header)
    print("-" * len(header))
    targets = {
        "extra single": ("≤ 30 ms", TARGET_EXTRA_MS / 1000),
        "extra multi (per image)": ("≤ 30 ms", TARGET_EXTRA_MS / 1000),
        "end to end": ("≤ 1 s", TARGET_E2E_S),
    }
    ok_all = True
    for key in results["navigation"]["median_s"]:
        nav = results["navigation"]["median_s"][key]
        arm = results["manipulation"]["median_s"][key]
        line = f"{key:28s} {nav * 1000:9.1f} ms {arm * 1000:10.1f} ms"
        if key in targets:
            label, limit = targets[key]
            ok = nav <= limit and arm <= limit
            ok_all &= ok
            line += f"   {label} {'PASS' if ok else 'MISS'}"
        print(line)
    print()
    print("end to end = sample(50) + cluster + Renderer + single + multi (6) + gallery (6 x 4 frames)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"reps": reps, "size": SIZE, "results": results}, f, indent=2)
    sys.stdout.flush()
    return 0 if ok_all else 1


if __name__ == "__main__":
    raise SystemExit(main())
