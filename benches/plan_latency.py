"""Latency benchmark: 50 candidate paths from vlmplan against OMPL's RRTConnect, same run.

Two jobs, each "plan 50 collision-free paths from start to goal":

* ``two_room_flat/sofa_to_bed`` — a disc robot (r = 0.3 m) on a 10 m x 8 m floor plan with walls,
  two doorways and furniture (>= 12 obstacles);
* ``panda_tabletop/left_to_right`` — the Franka Panda on a table, its straight joint-space line
  blocked by a box.

For each job it times ``vlmplan.sample(problem, 50)`` (the default mix: half BiRRT, half PRM over
three costs) and BiRRT only, on all cores and on one thread, and the same 50-path job done by OMPL's
RRTConnect (PyPI wheel, via ``benches/ompl_peer.py``) whose validity checker calls a plain-Python
disc check of the same geometry (navigation) or PyBullet (Panda). It prints min / median wall time
per 50-path job, candidates per second, peak RSS, thread scaling and the OMPL ratios, each next to
its target with PASS / MISS.

Method:

* ``problem.world`` is built first and every configuration gets one untimed warm-up call;
* repetition ``i`` uses seed ``i + 1`` for every vlmplan configuration (vlmplan gives the same
  candidates whatever ``threads`` is, so 1 thread and all cores do identical work); the
  configurations are interleaved round-robin (order rotated each repetition) so slow drifts of the
  machine hit them alike;
* a vlmplan job's time is ``time.perf_counter()`` around the whole ``sample()`` call (what a user
  waits for, Python post-processing included); the Rust core's own ``wall_time`` is shown too;
* an OMPL job's time is the sum of its 50 solve times (planner construction + ``setup()`` +
  ``solve()`` each; OMPL is single-threaded with Python callbacks, solves run back to back). The
  one-off state-space / PyBullet world construction is excluded, as vlmplan's world building is;
  OMPL's paths are not simplified (ours are shortcut-smoothed by default, so a "no smoothing" BiRRT
  row is the like-for-like one);
* OMPL's range is our BiRRT step (0.5 m / 0.4 rad; ``--ompl-range default`` for OMPL's own
  0.2 x maximum extent) and its validity-checking resolution, a fraction of the space's maximum
  extent, is chosen to give ~1 cm for the disc (our disc motions are checked exactly) and 0.02 rad
  for the Panda (our ``ArmProblem.resolution``; both Euclidean in joint space);
* peak memory is the process' peak RSS (``VmHWM``, reset through ``/proc/self/clear_refs`` before
  each part so vlmplan and OMPL get their own peaks; ``ru_maxrss`` elsewhere);
* "other CPU" is the CPU time the rest of the machine used during a part (``/proc/stat`` minus this
  process), to spot a noisy neighbour.

Usage::

    python benches/plan_latency.py                 # full run (~1 minute on 2 cores)
    python benches/plan_latency.py --quick         # smoke run (a few seconds)
    python benches/plan_latency.py --json out.json

The OMPL wheel prints nanobind "leaked" warnings at interpreter exit; the script ends with
``os._exit`` after flushing to skip them (``--keep-exit-noise`` to let the interpreter exit normally).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import resource
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))
try:
    import vlmplan  # noqa: F401
except ImportError:  # running from a checkout without installing
    sys.path.insert(0, os.path.join(HERE, "..", "python"))
    import vlmplan  # noqa: F401
sys.path.insert(0, HERE)

import numpy as np

from vlmplan.planning import DEFAULT_SETTINGS

NAV_PROBLEM = "two_room_flat/sofa_to_bed"
PANDA_PROBLEM = "panda_tabletop/left_to_right"

#: Targets of the issue (2-core machine).
NAV_TARGET_MS = 5.0
PANDA_TARGET_MS = 50.0
OMPL_RATIO_TARGET = 20.0
SCALING_TARGET = 1.8

#: OMPL's state validity checking resolution, in metres (disc) / radians (Panda).
DISC_CHECK_STEP = 0.01


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


# --------------------------------------------------------------------------- machine probes


def _proc_status_kib(key: str) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def rss_mib() -> float | None:
    kib = _proc_status_kib("VmRSS")
    if kib is not None:
        return kib / 1024
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except ImportError:
        return None


def peak_rss_mib() -> float:
    kib = _proc_status_kib("VmHWM")
    if kib is not None:
        return kib / 1024
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024  # bytes on macOS, KiB elsewhere


def reset_peak_rss() -> bool:
    """Resets the kernel's peak-RSS mark to the current RSS (Linux >= 4.0); False if impossible."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


class CpuMeter:
    """CPU used by this process and by everything else between ``start()`` and ``stop()``."""

    def __init__(self) -> None:
        self.tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
        self.t0 = self.busy0 = self.self0 = 0.0

    @staticmethod
    def _busy_jiffies() -> float | None:
        try:
            with open("/proc/stat") as f:
                parts = f.readline().split()[1:]
        except OSError:
            return None
        v = [float(x) for x in parts]
        idle = v[3] + (v[4] if len(v) > 4 else 0.0)  # idle + iowait
        return sum(v[:8]) - idle  # user nice system idle iowait irq softirq steal (guest is in user)

    @staticmethod
    def _self_cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    def start(self) -> CpuMeter:
        self.t0 = time.perf_counter()
        self.busy0 = self._busy_jiffies() or 0.0
        self.self0 = self._self_cpu()
        return self

    def stop(self) -> dict[str, float | None]:
        wall = time.perf_counter() - self.t0
        busy1 = self._busy_jiffies()
        mine = self._self_cpu() - self.self0
        out: dict[str, float | None] = {"wall_s": wall, "self_cpu_s": mine, "other_cpu_s": None, "other_cores": None}
        if busy1 is not None:
            other = max(0.0, (busy1 - self.busy0) / self.tick - mine)
            out["other_cpu_s"] = other
            out["other_cores"] = other / wall if wall > 0 else 0.0
        return out


def loadavg() -> tuple[float, float, float] | None:
    try:
        return os.getloadavg()
    except OSError:  # pragma: no cover
        return None


# --------------------------------------------------------------------------- measurements


@dataclass
class Row:
    """One configuration's repeated 50-path jobs."""

    key: str
    label: str
    threads: int
    times: list[float] = field(default_factory=list)  # seconds per job (what the figures use)
    core_times: list[float] = field(default_factory=list)  # vlmplan: Rust core wall; OMPL: wall incl. setup
    counts: list[int] = field(default_factory=list)  # solved paths per job
    lengths: list[float] = field(default_factory=list)  # median path length per job
    busy: list[float] = field(default_factory=list)  # vlmplan: sum of run times / core wall
    failures: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def min(self) -> float:
        return min(self.times)

    @property
    def median(self) -> float:
        return statistics.median(self.times)

    def as_dict(self, n: int) -> dict[str, Any]:
        return {
            "label": self.label, "threads": self.threads, "repeats": len(self.times),
            "min_ms": self.min * 1e3, "median_ms": self.median * 1e3,
            "mean_ms": statistics.fmean(self.times) * 1e3,
            "candidates_per_s": n / self.median,
            "times_ms": [t * 1e3 for t in self.times],
            "secondary_median_ms": statistics.median(self.core_times) * 1e3 if self.core_times else None,
            "solved_min": min(self.counts), "solved_max": max(self.counts),
            "median_path_length": statistics.median(self.lengths) if self.lengths else None,
            "busy_threads_median": statistics.median(self.busy) if self.busy else None,
            "failures": self.failures, "settings": self.settings,
        }


@dataclass(frozen=True)
class VlmConfig:
    key: str
    label: str
    threads: int
    planners: Sequence[str] | None = None
    birrt: dict[str, Any] | None = None


def vlm_configs(cores: int) -> list[VlmConfig]:
    return [
        VlmConfig("mix", "vlmplan default mix", cores),
        VlmConfig("mix_1", "vlmplan default mix", 1),
        VlmConfig("birrt", "vlmplan BiRRT-only", cores, ["birrt"]),
        VlmConfig("birrt_1", "vlmplan BiRRT-only", 1, ["birrt"]),
        VlmConfig("birrt_raw", "vlmplan BiRRT-only, no smoothing", cores, ["birrt"], {"smooth": False}),
        VlmConfig("birrt_raw_1", "vlmplan BiRRT-only, no smoothing", 1, ["birrt"], {"smooth": False}),
    ]


def run_vlmplan(problem: Any, cfg: VlmConfig, n: int, seed: int) -> tuple[float, Any]:
    gc.collect()
    t0 = time.perf_counter()
    c = vlmplan.sample(problem, n, seed=seed, planners=cfg.planners, threads=cfg.threads, birrt=cfg.birrt)
    return time.perf_counter() - t0, c


def measure_vlmplan(problem: Any, n: int, repeats: int, cores: int) -> dict[str, Row]:
    cfgs = vlm_configs(cores)
    rows = {c.key: Row(c.key, c.label, c.threads, settings={"planners": c.planners or "default mix",
                                                               "birrt": c.birrt or {}}) for c in cfgs}
    problem.world  # build the Rust world (URDF, hulls) before anything is timed
    for cfg in cfgs:  # warm-up: thread pool, allocator, caches
        run_vlmplan(problem, cfg, n, seed=0)
    for rep in range(repeats):
        seed = rep + 1
        k = rep % len(cfgs)
        for cfg in cfgs[k:] + cfgs[:k]:
            dt, c = run_vlmplan(problem, cfg, n, seed)
            row = rows[cfg.key]
            row.times.append(dt)
            row.core_times.append(c.wall_time)
            row.counts.append(len(c))
            if len(c):
                row.lengths.append(float(np.median([x.length for x in c])))
            run_time = sum(x.planning_time for x in c) + sum(f.planning_time for f in c.failed)
            row.busy.append(run_time / c.wall_time if c.wall_time > 0 else float("nan"))
            if len(c) != n or c.failed:
                row.failures.append(f"seed {seed}: {len(c)}/{n} candidates; "
                                    + "; ".join(f"run {f.index} {f.planner}:{f.cost_name} {f.status}" for f in c.failed))
    return rows


def measure_ompl(job: Callable[..., list[dict[str, Any]]], n: int, repeats: int, settings: dict[str, Any]) -> Row:
    row = Row("ompl", "OMPL RRTConnect (unsimplified)", 1, settings=settings)
    job(n=min(n, 3), seed=10**6)  # warm-up (imports, first allocations); untimed
    for rep in range(repeats):
        seed = 1 + rep * n  # solve k of repetition rep uses seed 1 + rep * n + k: no solve repeats
        gc.collect()
        t0 = time.perf_counter()
        res = job(n=n, seed=seed)
        wall = time.perf_counter() - t0
        row.times.append(sum(r["time"] for r in res))
        row.core_times.append(wall)
        solved = [r for r in res if r["solved"]]
        row.counts.append(len(solved))
        lengths = [float(np.linalg.norm(np.diff(r["path"], axis=0), axis=1).sum()) for r in solved if len(r["path"]) > 1]
        if lengths:
            row.lengths.append(float(np.median(lengths)))
        if len(solved) != n:
            bad = [f"solve {i} {r['status']}" for i, r in enumerate(res) if not r["solved"]]
            row.failures.append(f"seed {seed}: {len(solved)}/{n} solved; " + "; ".join(bad))
    return row


# --------------------------------------------------------------------------- tasks


def ompl_extent(lower: Sequence[float], upper: Sequence[float]) -> float:
    """OMPL's ``getMaximumExtent()`` of a ``RealVectorStateSpace`` with these bounds (asked of OMPL)."""
    from ompl_peer import real_vector_space

    return float(real_vector_space(lower, upper).getMaximumExtent())


def run_task(task: str, args: argparse.Namespace, cores: int) -> dict[str, Any]:
    import ompl_peer

    n = args.n
    if task == "navigation":
        problem = vlmplan.scenes.problem(NAV_PROBLEM)
        name, repeats, target_ms = NAV_PROBLEM, args.nav_repeats, NAV_TARGET_MS
        scene = problem.scene
        obstacles = [o for o in scene.objects if o.obstacle]
        (x0, y0), (x1, y1) = scene.bounds
        walls = sum(1 for o in obstacles if o.label == "wall")
        describe = (f"{name}: {x1 - x0:g} m x {y1 - y0:g} m floor plan, {len(obstacles)} obstacles "
                    f"({walls} wall segments with doorways), disc robot r = {problem.robot_radius} m, "
                    f"start {problem.start} -> goal {problem.goal}")
        lower, upper = problem.world.limits
        extent = ompl_extent(lower, upper)
        step = DISC_CHECK_STEP
        our_step = DEFAULT_SETTINGS[problem.task].birrt.step_size
        range_ = our_step if args.ompl_range == "step" else None
        fraction = step / extent
        unit = "m"

        def job(n: int, seed: int) -> list[dict[str, Any]]:
            return ompl_peer.ompl_rrtconnect_disc(problem.scene, problem.start, problem.goal, problem.robot_radius,
                                                  n=n, time_limit=DEFAULT_SETTINGS[problem.task].birrt.time_limit,
                                                  range_=range_, resolution=fraction, seed=seed)

        checker = "plain-Python disc-vs-footprint check (ompl_peer.footprint_checker)"
        ours_check = "exact swept-disc motion checks"
    else:
        problem = vlmplan.scenes.problem(PANDA_PROBLEM)
        name, repeats, target_ms = PANDA_PROBLEM, args.panda_repeats, PANDA_TARGET_MS
        world = problem.world
        blocked = not world.is_free_motion(list(problem.start), list(problem.goal))
        describe = (f"{name}: Franka Panda on a table, {sum(o.obstacle for o in problem.scene.objects)} obstacles, "
                    f"straight joint-space line start -> goal blocked: {blocked}")
        lower, upper = world.limits
        extent = ompl_extent(lower, upper)
        step = float(problem.resolution)
        our_step = DEFAULT_SETTINGS[problem.task].birrt.step_size
        range_ = our_step if args.ompl_range == "step" else None
        fraction = step / extent
        support = tuple(world.support_ids)
        unit = "rad"

        def job(n: int, seed: int) -> list[dict[str, Any]]:
            return ompl_peer.ompl_rrtconnect_panda(problem.scene, problem.base, problem.base_yaw, problem.start,
                                                   problem.goal, n=n,
                                                   time_limit=DEFAULT_SETTINGS[problem.task].birrt.time_limit,
                                                   resolution=fraction, range_=range_, seed=seed,
                                                   support_ids=support, finger_opening=problem.finger_opening)

        checker = f"PyBullet arm_collisions (support_ids={list(support)}, self-collision among non-adjacent links)"
        ours_check = (f"motion checked every {problem.resolution} rad with a {problem.margin} m link margin "
                      f"in between")

    ompl_settings = {
        "range": range_ if range_ is not None else 0.2 * extent,
        "range_source": "our BiRRT step_size" if range_ is not None else "OMPL default (0.2 x max extent)",
        "resolution_fraction": fraction, "max_extent": extent, "check_step": step, "unit": unit,
        "simplify": False, "time_limit_s": DEFAULT_SETTINGS[problem.task].birrt.time_limit, "checker": checker,
    }

    print(f"\n## {task}: {describe}", flush=True)
    print(f"- vlmplan: {ours_check}; BiRRT step {our_step} {unit}; {repeats} repetitions x 6 configurations", flush=True)
    print(f"- OMPL RRTConnect: validity = {checker}; range {ompl_settings['range']:.3g} {unit} "
          f"({ompl_settings['range_source']}); state validity checking resolution {fraction:.6g} x max extent "
          f"{extent:.4f} {unit} = {step:g} {unit}; unsimplified; {args.ompl_repeats} repetitions", flush=True)

    have_reset = reset_peak_rss()
    base_rss = rss_mib()
    cpu = CpuMeter().start()
    rows = measure_vlmplan(problem, n, repeats, cores)
    cpu_vlm = cpu.stop()
    peak_vlm = peak_rss_mib()

    reset_peak_rss()
    base_rss_ompl = rss_mib()
    cpu = CpuMeter().start()
    rows["ompl"] = measure_ompl(job, n, args.ompl_repeats, ompl_settings)
    cpu_ompl = cpu.stop()
    peak_ompl = peak_rss_mib()

    return {"task": task, "problem": name, "description": describe, "n": n, "target_ms": target_ms,
            "rows": rows, "ompl_settings": ompl_settings,
            "memory": {"peak_reset_supported": have_reset, "rss_at_start_mib": base_rss, "peak_vlmplan_mib": peak_vlm,
                       "rss_before_ompl_mib": base_rss_ompl, "peak_ompl_mib": peak_ompl},
            "cpu": {"vlmplan": cpu_vlm, "ompl": cpu_ompl}}


# --------------------------------------------------------------------------- report


def verdict(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def print_task(res: dict[str, Any]) -> dict[str, Any]:
    n, rows = res["n"], res["rows"]
    print()
    print(f"| {res['task']} ({n} paths per job) | threads | min ms | median ms | candidates/s | solved | "
          f"median length | core / wall-incl-setup median ms | busy threads |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for key in ("mix", "mix_1", "birrt", "birrt_1", "birrt_raw", "birrt_raw_1", "ompl"):
        r = rows[key]
        solved = f"{min(r.counts)}" if min(r.counts) == max(r.counts) else f"{min(r.counts)}-{max(r.counts)}"
        sec = statistics.median(r.core_times) * 1e3
        busy = f"{statistics.median(r.busy):.2f}" if r.busy else "-"
        print(f"| {r.label} | {r.threads} | {r.min * 1e3:.2f} | {r.median * 1e3:.2f} | {n / r.median:,.0f} | "
              f"{solved}/{n} | {statistics.median(r.lengths) if r.lengths else float('nan'):.2f} | {sec:.2f} | {busy} |")

    mem, cpu = res["memory"], res["cpu"]
    note = "" if mem["peak_reset_supported"] else " (cumulative process peak: peak reset unsupported)"
    print(f"\nPeak RSS{note}: vlmplan part {mem['peak_vlmplan_mib']:.1f} MiB (RSS {mem['rss_at_start_mib']:.1f} MiB "
          f"at its start), OMPL part {mem['peak_ompl_mib']:.1f} MiB (RSS {mem['rss_before_ompl_mib']:.1f} MiB at its start).")
    for part in ("vlmplan", "ompl"):
        c = cpu[part]
        if c["other_cores"] is not None:
            print(f"CPU during the {part} part: {c['wall_s']:.1f} s wall, this process {c['self_cpu_s']:.1f} s CPU, "
                  f"other processes {c['other_cpu_s']:.2f} s CPU (~{c['other_cores'] * 100:.0f}% of a core).")
            if c["other_cores"] > 0.2:
                print(f"  ! another process was busy during the {part} part: its figures may be noisy; re-run on a quiet machine")

    mix, mix1, bi, bi1, raw, raw1, om = (rows[k] for k in ("mix", "mix_1", "birrt", "birrt_1", "birrt_raw", "birrt_raw_1", "ompl"))
    figures = {
        "median_ms_default_mix": mix.median * 1e3,
        "scaling_default_mix": mix1.median / mix.median,
        "scaling_birrt": bi1.median / bi.median,
        "scaling_birrt_no_smoothing": raw1.median / raw.median,
        "ompl_over_birrt": om.median / bi.median,
        "ompl_over_default_mix": om.median / mix.median,
        "ompl_over_birrt_no_smoothing": om.median / raw.median,
        "ompl_over_birrt_no_smoothing_1_thread": om.median / raw1.median,
    }
    for r in rows.values():
        for f in r.failures:
            print(f"  ! {r.label} ({r.threads} thr) {f}")
    return figures


def print_targets(results: list[dict[str, Any]], cores: int) -> list[dict[str, Any]]:
    checks: list[dict[str, Any]] = []

    def add(what: str, value: float, target: float, unit: str, higher_is_better: bool, primary: bool = True) -> None:
        ok = value >= target if higher_is_better else value <= target
        checks.append({"what": what, "value": value, "target": target, "unit": unit,
                       "comparison": ">=" if higher_is_better else "<=", "pass": ok, "primary": primary})

    for res in results:
        f, t = res["figures"], res["task"]
        short = "nav" if t == "navigation" else "Panda"
        add(f"{short}: 50 candidates, default mix, {cores} threads, median", f["median_ms_default_mix"],
            res["target_ms"], "ms", False)
        add(f"{short}: OMPL RRTConnect / vlmplan BiRRT-only ({cores} thr)", f["ompl_over_birrt"], OMPL_RATIO_TARGET, "x", True)
        add(f"{short}: OMPL RRTConnect / vlmplan default mix ({cores} thr)", f["ompl_over_default_mix"], OMPL_RATIO_TARGET, "x", True)
        add(f"{short}: OMPL / BiRRT no smoothing ({cores} thr; like-for-like, info)", f["ompl_over_birrt_no_smoothing"],
            OMPL_RATIO_TARGET, "x", True, primary=False)
        add(f"{short}: OMPL / BiRRT no smoothing (1 thr; per core, info)", f["ompl_over_birrt_no_smoothing_1_thread"],
            OMPL_RATIO_TARGET, "x", True, primary=False)
        add(f"{short}: thread scaling, default mix (1 vs {cores} thr)", f["scaling_default_mix"], SCALING_TARGET, "x", True)
        add(f"{short}: thread scaling, BiRRT-only (1 vs {cores} thr)", f["scaling_birrt"], SCALING_TARGET, "x", True)
        add(f"{short}: thread scaling, BiRRT no smoothing (info)", f["scaling_birrt_no_smoothing"], SCALING_TARGET, "x",
            True, primary=False)

    print(f"\n## Targets ({cores}-core machine)\n")
    print("| figure | value | target | |")
    print("|---|---:|---:|---|")
    for c in checks:
        val = f"{c['value']:.2f} {c['unit']}" if c["unit"] == "ms" else f"{c['value']:.2f}{c['unit']}"
        tgt = f"{c['comparison']} {c['target']:g} {c['unit']}" if c["unit"] == "ms" else f"{c['comparison']} {c['target']:g}{c['unit']}"
        mark = verdict(c["pass"]) if c["primary"] else f"({verdict(c['pass']).lower()})"
        print(f"| {c['what']} | {val} | {tgt} | {mark} |")
    return checks


# --------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=50, help="paths per job (default 50)")
    ap.add_argument("--repeats", type=int, default=None, help="repetitions of every vlmplan configuration (both tasks)")
    ap.add_argument("--nav-repeats", type=int, default=21)
    ap.add_argument("--panda-repeats", type=int, default=11)
    ap.add_argument("--ompl-repeats", type=int, default=5)
    ap.add_argument("--tasks", default="navigation,manipulation",
                    help="comma-separated: navigation, manipulation (default both)")
    ap.add_argument("--ompl-range", choices=("step", "default"), default="step",
                    help="RRTConnect range: our BiRRT step (default) or OMPL's 0.2 x max extent")
    ap.add_argument("--quick", action="store_true", help="smoke run: 3 / 2 / 1 repetitions")
    ap.add_argument("--json", metavar="FILE", help="also write the figures to FILE")
    ap.add_argument("--keep-exit-noise", action="store_true", help="exit normally (OMPL then prints 'leaked' lines)")
    args = ap.parse_args(argv)

    if args.repeats is not None:
        args.nav_repeats = args.panda_repeats = args.repeats
    if args.quick:
        args.nav_repeats, args.panda_repeats, args.ompl_repeats = 3, 2, 1
    for what in ("n", "nav_repeats", "panda_repeats", "ompl_repeats"):
        if getattr(args, what) < 1:
            ap.error(f"--{what.replace('_', '-')} must be >= 1")
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    aliases = {"nav": "navigation", "navigation": "navigation", "panda": "manipulation", "arm": "manipulation",
               "manipulation": "manipulation"}
    if not tasks or any(t not in aliases for t in tasks):
        ap.error(f"--tasks takes navigation and/or manipulation, got {args.tasks!r}")
    tasks = list(dict.fromkeys(aliases[t] for t in tasks))

    try:  # fail early when the bench extra is missing
        import ompl  # noqa: F401
        import pybullet  # noqa: F401
    except ImportError as e:
        ap.error(f"{e.name} is missing: pip install 'vlmplan[bench]' (OMPL's PyPI wheel) and pybullet")

    cores = _cores()
    cpu_model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu_model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu_model)
    except OSError:
        pass
    versions = {"python": platform.python_version(), "vlmplan": vlmplan.__version__, "numpy": np.__version__}
    for mod in ("ompl", "pybullet", "psutil"):
        try:
            from importlib.metadata import version

            versions[mod] = version(mod)
        except Exception:
            versions[mod] = "?"
    load0 = loadavg()
    t_start = time.perf_counter()
    print(f"# vlmplan plan latency: {args.n} paths per job", flush=True)
    print(f"{cpu_model}, {cores} cores available; load average {load0}; "
          + ", ".join(f"{k} {v}" for k, v in versions.items())
          + (f"; VLMPLAN_NUM_THREADS={os.environ['VLMPLAN_NUM_THREADS']} (ignored: threads are explicit)"
             if "VLMPLAN_NUM_THREADS" in os.environ else ""), flush=True)
    if cores < 2:
        print("! only one core available: thread scaling cannot be measured meaningfully", flush=True)

    results = []
    for task in tasks:
        res = run_task(task, args, cores)
        res["figures"] = print_task(res)
        results.append(res)
    checks = print_targets(results, cores)

    total = time.perf_counter() - t_start
    load1 = loadavg()
    peak_all = max(max(r["memory"]["peak_vlmplan_mib"], r["memory"]["peak_ompl_mib"]) for r in results)
    print(f"\nProcess peak RSS {peak_all:.1f} MiB; total benchmark time {total:.1f} s; load average now {load1}.")
    print("Notes: times are per 50-path job (vlmplan: perf_counter around sample(); OMPL: sum of the 50 solve times, "
          "world/space setup excluded); candidates/s = n / median; thread scaling = median(1 thread) / "
          f"median({cores} threads); 'busy threads' = sum of per-run planning times / core wall time.", flush=True)

    if args.json:
        out = {
            "n": args.n, "cores": cores, "cpu": cpu_model, "versions": versions,
            "repeats": {"navigation": args.nav_repeats, "manipulation": args.panda_repeats, "ompl": args.ompl_repeats},
            "loadavg_before": load0, "loadavg_after": load1, "total_seconds": total, "peak_rss_mib": peak_all,
            "targets": {"nav_ms": NAV_TARGET_MS, "panda_ms": PANDA_TARGET_MS, "ompl_ratio": OMPL_RATIO_TARGET,
                        "thread_scaling": SCALING_TARGET},
            "checks": checks,
            "tasks": {r["task"]: {"problem": r["problem"], "description": r["description"],
                                  "rows": {k: row.as_dict(args.n) for k, row in r["rows"].items()},
                                  "figures": r["figures"], "ompl_settings": r["ompl_settings"],
                                  "memory": r["memory"], "cpu": r["cpu"]} for r in results},
        }
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2, default=float)
        print(f"Figures written to {args.json}.")
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    if "--keep-exit-noise" in sys.argv:
        sys.exit(code)
    try:  # flush C stdio too (pybullet prints its build time through it)
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except Exception:
        pass
    os._exit(code)  # skip the OMPL wheel's nanobind "leaked" warnings at interpreter exit
