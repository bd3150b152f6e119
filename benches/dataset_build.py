"""Dataset build: wall time, CPU time and peak memory of the default 558-item dataset, the time
by stage, linear scaling to 10x the items, and problems per second against the number of workers.

1. ``full``: ``vlmplan.dataset.build(config)`` into a fresh temporary directory with the process
   executor on ``--workers`` (default: all cores); ``--config`` is ``default`` (the 558 items),
   ``quarter`` or ``eighth`` (a quarter or an eighth of each quota: 138 or 68 items). Reported:
   wall time, CPU time of the whole process tree (main process + workers, from psutil: what the
   build cost whatever else ran), peak RSS (the tree's summed RSS, sampled every 50 ms),
   problems planned/rendered, and the CPU seconds by stage (``build_stats.json``: plan =
   sample, cluster, judge = the preference rules, showing = tags/draw order/cameras/visibility,
   annotate, render = renderer set-up + every layout, write = PNG/geometry encoding + records),
   summed over workers, with shares.
2. ``--scale N``: the same config with every quota (and ``max_problems``) times N, built once;
   its wall and CPU time against N times the 1x build's (target: within 10%), peak RSS (target:
   <= 1 GiB, flat).
3. ``scaling`` (``--scaling 1 2``): the quarter config once per worker count, each into a fresh
   directory (process start-up included): problems per second = problems with items / wall time.

Targets (issue 14): the default dataset in <= 60 s on 2 cores, 10x the default in time within
10% of 10x the default's, peak RSS <= 1 GiB.

Usage::

    python benches/dataset_build.py                          # the default config, ~5-10 min on 2 cores
    python benches/dataset_build.py --config quarter --scale 10   # 138 then 1,380 items
    python benches/dataset_build.py --config eighth --scale 10    # 68 then 680 items
    python benches/dataset_build.py --skip-full --scaling 1 2
    python benches/dataset_build.py --json out.json
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

from vlmplan.dataset import DEFAULT_CONFIG, build

TARGET_SECONDS = 60.0
TARGET_RSS = 1024**3
TARGET_LINEAR = 0.10


class PeakRSS:
    """Peak summed RSS of this process and all its descendants, sampled in a thread."""

    def __init__(self, interval: float = 0.05) -> None:
        self.interval, self.peak, self._stop = interval, 0, threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _sample(self) -> int:
        me = psutil.Process()
        total = 0
        for p in [me, *me.children(recursive=True)]:
            try:
                total += p.memory_info().rss
            except psutil.Error:
                pass
        return total

    def cpu(self) -> float:
        """CPU seconds (user + system) of this process and its descendants, living and reaped."""
        me = psutil.Process()
        t = me.cpu_times()
        total = t.user + t.system + t.children_user + t.children_system
        for p in me.children(recursive=True):
            try:
                c = p.cpu_times()
                total += c.user + c.system
            except psutil.Error:
                pass
        return total

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self._sample())
            self._stop.wait(self.interval)

    def __enter__(self) -> PeakRSS:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._sample())


def timed_build(config: dict, workers: int, executor: str = "process") -> dict:
    with tempfile.TemporaryDirectory(prefix="vlmplan-bench-") as tmp:
        with PeakRSS() as mem:
            c0 = mem.cpu()
            t0 = time.perf_counter()
            manifest = build(config, tmp, executor=executor, workers=workers, progress=False)
            wall = time.perf_counter() - t0
            cpu = mem.cpu() - c0
        stats = json.loads((Path(tmp) / "build_stats.json").read_text())
        n_items = sum(1 for _ in open(manifest))
        size = sum(p.stat().st_size for p in Path(tmp).rglob("*") if p.is_file())
    problems = sum(stats["problems_with_items"].values())
    return {
        "workers": workers,
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "peak_rss_bytes": mem.peak,
        "items": n_items,
        "problems_with_items": problems,
        "problems_planned": stats["planned"],
        "problems_per_second": problems / wall,
        "stage_seconds": stats.get("stage_cpu_seconds") or stats["stage_seconds"],
        "output_bytes": size,
    }


def scaled_config(base: dict, factor: float) -> dict:
    cfg = copy.deepcopy(base)
    cfg["quotas"] = {t: {k: int(v * factor) for k, v in q.items()} for t, q in cfg["quotas"].items()}
    if factor > 1:
        cfg["max_problems"] = int(cfg.get("max_problems", 1000) * factor)
    return cfg


def quarter_config() -> dict:
    cfg = copy.deepcopy(DEFAULT_CONFIG)
    cfg["quotas"] = {t: {k: v // 4 for k, v in q.items()} for t, q in cfg["quotas"].items()}
    return cfg


def _report(name: str, r: dict, workers: int) -> None:
    print(
        f"\n{name} ({r['items']} items, {r['problems_with_items']} problems with items, "
        f"{r['problems_planned']} planned) on {workers} workers:"
    )
    print(f"  wall time  {r['wall_seconds']:7.1f} s")
    print(f"  CPU time   {r['cpu_seconds']:7.1f} s   (main + workers)")
    print(f"  peak RSS   {r['peak_rss_bytes'] / 2**20:7.0f} MiB  (main + workers)")
    print(f"  output     {r['output_bytes'] / 2**20:7.1f} MiB")
    total = sum(r["stage_seconds"].values()) or 1.0
    print("  per stage (CPU seconds summed over workers):")
    for st, v in r["stage_seconds"].items():
        print(f"    {st:<9} {v:7.1f} s  {100 * v / total:5.1f} %")


def main() -> int:
    cores = os.cpu_count() or 1
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=cores)
    ap.add_argument("--config", choices=("default", "quarter", "eighth"), default="default")
    ap.add_argument("--scale", type=int, default=0, help="also build N times the config and compare")
    ap.add_argument("--scaling", type=int, nargs="*", default=[])
    ap.add_argument("--skip-full", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"machine: {platform.processor() or platform.machine()}, {cores} cores, Python {platform.python_version()}, "
        f"load average {load:.1f}"
    )
    base = {"default": DEFAULT_CONFIG, "quarter": quarter_config(), "eighth": scaled_config(DEFAULT_CONFIG, 1 / 8)}[
        args.config
    ]
    result: dict = {"cores": cores, "config": args.config}
    if not args.skip_full:
        r = timed_build(base, args.workers)
        result["full"] = r
        _report(f"{args.config} dataset", r, args.workers)
        if args.config == "default":
            ok_t = "ok" if r["wall_seconds"] <= TARGET_SECONDS else "MISSED"
            print(f"  target: <= {TARGET_SECONDS:.0f} s: {ok_t}")
        if args.scale > 1:
            big = timed_build(scaled_config(base, args.scale), args.workers)
            result["scaled"] = {"factor": args.scale, **big}
            _report(f"{args.scale}x the {args.config} dataset", big, args.workers)
            for what in ("wall_seconds", "cpu_seconds"):
                ratio = big[what] / (args.scale * r[what])
                # the target bounds the cost of scale: faster than linear (quotas fill with fewer
                # problems per item at scale) passes
                ok = "ok" if ratio <= 1 + TARGET_LINEAR else "MISSED"
                print(f"  {what.split('_')[0]}: {big[what]:.0f} s = {ratio:.3f} x {args.scale} x 1x ({ok}: <= 1.10)")
            ok_m = "ok" if big["peak_rss_bytes"] <= TARGET_RSS else "MISSED"
            print(
                f"  peak RSS {big['peak_rss_bytes'] / 2**20:.0f} MiB vs {r['peak_rss_bytes'] / 2**20:.0f} MiB at 1x "
                f"(target <= 1024 MiB: {ok_m})"
            )
    result["scaling"] = []
    if args.scaling:
        cfg = quarter_config()
        n = sum(sum(q.values()) for q in cfg["quotas"].values())
        print(f"\nscaling (quarter quotas, {n} items, fresh process pool each):")
        print("  workers   wall s   problems   problems/s   speed-up")
        first = None
        for w in args.scaling:
            r = timed_build(cfg, w)
            result["scaling"].append(r)
            first = first or r["problems_per_second"]
            print(
                f"  {w:>7}  {r['wall_seconds']:7.1f}  {r['problems_with_items']:>9}  "
                f"{r['problems_per_second']:11.2f}  {r['problems_per_second'] / first:8.2f}x"
            )
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
