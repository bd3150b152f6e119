"""Dataset build: time and peak memory of the default 558-item dataset, per-stage breakdown, and
problems per second against the number of worker processes.

1. ``full``: ``vlmplan.dataset.build(default config)`` into a fresh temporary directory with the
   process executor on ``--workers`` (default: all cores). Reported: wall time, peak RSS (the
   whole process tree — the main process plus every worker — summed, sampled every 50 ms with
   psutil), problems planned/rendered, and the per-stage breakdown (plan = ``sample``, cluster,
   annotate, render = TinyRenderer + overlays, write = PNG encoding + records), as seconds summed
   over workers and as a share of the total.
2. ``scaling``: the same build restricted to a quarter of the quotas (≈ 35 problems), once per
   worker count in ``--scaling`` (default 1 and all cores), each into a fresh directory
   (process start-up included): problems per second = problems with items / wall time.

Targets (from the issue): the default dataset in ≤ 3 min on 2 cores, peak RSS ≤ 2 GiB.

Usage::

    python benches/dataset_build.py                 # ~4 minutes on 2 cores
    python benches/dataset_build.py --skip-full     # the scaling part only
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

from vlmplan.dataset import DEFAULT_CONFIG, STAGES, build

TARGET_SECONDS = 180.0
TARGET_RSS = 2 * 1024**3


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
            t0 = time.perf_counter()
            manifest = build(config, tmp, executor=executor, workers=workers, progress=False)
            wall = time.perf_counter() - t0
        stats = json.loads((Path(tmp) / "build_stats.json").read_text())
        n_items = sum(1 for _ in open(manifest))
        size = sum(p.stat().st_size for p in Path(tmp).rglob("*") if p.is_file())
    problems = sum(stats["problems_with_items"].values())
    return {
        "workers": workers,
        "wall_seconds": wall,
        "peak_rss_bytes": mem.peak,
        "items": n_items,
        "problems_with_items": problems,
        "problems_planned": stats["planned"],
        "problems_per_second": problems / wall,
        "stage_seconds": stats["stage_seconds"],
        "output_bytes": size,
    }


def quarter_config() -> dict:
    cfg = copy.deepcopy(DEFAULT_CONFIG)
    cfg["quotas"] = {t: {k: v // 4 for k, v in q.items()} for t, q in cfg["quotas"].items()}
    return cfg


def main() -> int:
    cores = os.cpu_count() or 1
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=cores)
    ap.add_argument("--scaling", type=int, nargs="*", default=sorted({1, cores}))
    ap.add_argument("--skip-full", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {cores} cores, Python {platform.python_version()}")
    result: dict = {"cores": cores}
    if not args.skip_full:
        r = timed_build(DEFAULT_CONFIG, args.workers)
        result["full"] = r
        ok_t = "ok" if r["wall_seconds"] <= TARGET_SECONDS else "MISSED"
        ok_m = "ok" if r["peak_rss_bytes"] <= TARGET_RSS else "MISSED"
        print(
            f"\ndefault dataset ({r['items']} items, {r['problems_with_items']} problems with items, "
            f"{r['problems_planned']} planned) on {args.workers} workers:"
        )
        print(f"  wall time  {r['wall_seconds']:7.1f} s    (target <= {TARGET_SECONDS:.0f} s: {ok_t})")
        print(f"  peak RSS   {r['peak_rss_bytes'] / 2**20:7.0f} MiB  (main + workers; target <= 2048 MiB: {ok_m})")
        print(f"  output     {r['output_bytes'] / 2**20:7.1f} MiB")
        total = sum(r["stage_seconds"].values()) or 1.0
        print("  per stage (seconds summed over workers):")
        for st in STAGES:
            v = r["stage_seconds"][st]
            print(f"    {st:<9} {v:7.1f} s  {100 * v / total:5.1f} %")
    result["scaling"] = []
    if args.scaling:
        cfg = quarter_config()
        n = sum(sum(q.values()) for q in cfg["quotas"].values())
        print(f"\nscaling (quarter quotas, {n} items, fresh process pool each):")
        print("  workers   wall s   problems   problems/s   speed-up")
        base = None
        for w in args.scaling:
            r = timed_build(cfg, w)
            result["scaling"].append(r)
            base = base or r["problems_per_second"]
            print(
                f"  {w:>7}  {r['wall_seconds']:7.1f}  {r['problems_with_items']:>9}  "
                f"{r['problems_per_second']:11.2f}  {r['problems_per_second'] / base:8.2f}x"
            )
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
