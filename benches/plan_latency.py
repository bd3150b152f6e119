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
* OMPL's range is our BiRRT step (0.5 m / 0.6 rad; ``--ompl-range default`` for OMPL's own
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
    python benches/plan_latency.py --mbm               # MotionBenchMaker per-family table only (~6 min)
    python benches/plan_latency.py --mbm --families box,cage --problems 10

MotionBenchMaker part (``--mbm``, or ``mbm`` in ``--tasks``): the Panda problems 21-100 of the seven
MBM families vendored in ``benches/data/mbm`` (``vlmplan.mbm``; fingers at 0.04 m). Per family it
counts the problems whose endpoints are free (and those with an endpoint closer than 5 mm to an
obstacle, which the old 5 mm motion margin could not plan); on every problem with free endpoints it
times one BiRRT plan (1 thread, several seeds), the default 50-candidate job on 1 and on all
threads, and ``ArmProblem.world`` (the world build). OMPL RRTConnect solves the first few problems
of each family twice: with PyBullet validity, and with vlmplan's own checks as its state checker and
motion validator (``ompl_peer.ompl_rrtconnect_world``, the fastest checking it can be given here).

The navigation and Panda jobs run OMPL both ways too: with a plain-Python (disc) or PyBullet (arm)
checker, and with vlmplan's checks; the ratio targets use the faster peer.

The OMPL wheel prints nanobind "leaked" warnings at interpreter exit; the script ends with
``os._exit`` after flushing to skip them (``--keep-exit-noise`` to let the interpreter exit normally).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import math
import os
import platform
import resource
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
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

#: Targets (2-core machine): issue 13 for navigation and the OMPL ratio, the earlier one for the
#: Panda tabletop job.
NAV_TARGET_MS = 2.0
PANDA_TARGET_MS = 50.0
OMPL_RATIO_TARGET = 25.0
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
            "label": self.label,
            "threads": self.threads,
            "repeats": len(self.times),
            "min_ms": self.min * 1e3,
            "median_ms": self.median * 1e3,
            "mean_ms": statistics.fmean(self.times) * 1e3,
            "candidates_per_s": n / self.median,
            "times_ms": [t * 1e3 for t in self.times],
            "secondary_median_ms": statistics.median(self.core_times) * 1e3 if self.core_times else None,
            "solved_min": min(self.counts),
            "solved_max": max(self.counts),
            "median_path_length": statistics.median(self.lengths) if self.lengths else None,
            "busy_threads_median": statistics.median(self.busy) if self.busy else None,
            "failures": self.failures,
            "settings": self.settings,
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
    rows = {
        c.key: Row(
            c.key, c.label, c.threads, settings={"planners": c.planners or "default mix", "birrt": c.birrt or {}}
        )
        for c in cfgs
    }
    _ = problem.world  # build the Rust world (URDF, hulls) before anything is timed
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
                row.failures.append(
                    f"seed {seed}: {len(c)}/{n} candidates; "
                    + "; ".join(f"run {f.index} {f.planner}:{f.cost_name} {f.status}" for f in c.failed)
                )
    return rows


def measure_ompl(
    job: Callable[..., list[dict[str, Any]]],
    n: int,
    repeats: int,
    settings: dict[str, Any],
    label: str = "OMPL RRTConnect, Python checker (unsimplified)",
) -> Row:
    row = Row("ompl", label, 1, settings=settings)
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
        lengths = [
            float(np.linalg.norm(np.diff(r["path"], axis=0), axis=1).sum()) for r in solved if len(r["path"]) > 1
        ]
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
        describe = (
            f"{name}: {x1 - x0:g} m x {y1 - y0:g} m floor plan, {len(obstacles)} obstacles "
            f"({walls} wall segments with doorways), disc robot r = {problem.robot_radius} m, "
            f"start {problem.start} -> goal {problem.goal}"
        )
        lower, upper = problem.world.limits
        extent = ompl_extent(lower, upper)
        step = DISC_CHECK_STEP
        our_step = DEFAULT_SETTINGS[problem.task].birrt.step_size
        range_ = our_step if args.ompl_range == "step" else None
        fraction = step / extent
        unit = "m"

        def job(n: int, seed: int) -> list[dict[str, Any]]:
            return ompl_peer.ompl_rrtconnect_disc(
                problem.scene,
                problem.start,
                problem.goal,
                problem.robot_radius,
                n=n,
                time_limit=DEFAULT_SETTINGS[problem.task].birrt.time_limit,
                range_=range_,
                resolution=fraction,
                seed=seed,
            )

        checker = "plain-Python disc-vs-footprint check (ompl_peer.footprint_checker)"
        ours_check = "exact swept-disc motion checks"
        world = problem.world
    else:
        problem = vlmplan.scenes.problem(PANDA_PROBLEM)
        name, repeats, target_ms = PANDA_PROBLEM, args.panda_repeats, PANDA_TARGET_MS
        world = problem.world
        blocked = not world.is_free_motion(list(problem.start), list(problem.goal))
        describe = (
            f"{name}: Franka Panda on a table, {sum(o.obstacle for o in problem.scene.objects)} obstacles, "
            f"straight joint-space line start -> goal blocked: {blocked}"
        )
        lower, upper = world.limits
        extent = ompl_extent(lower, upper)
        step = float(problem.resolution)
        our_step = DEFAULT_SETTINGS[problem.task].birrt.step_size
        range_ = our_step if args.ompl_range == "step" else None
        fraction = step / extent
        support = tuple(world.support_ids)
        unit = "rad"

        def job(n: int, seed: int) -> list[dict[str, Any]]:
            return ompl_peer.ompl_rrtconnect_panda(
                problem.scene,
                problem.base,
                problem.base_yaw,
                problem.start,
                problem.goal,
                n=n,
                time_limit=DEFAULT_SETTINGS[problem.task].birrt.time_limit,
                resolution=fraction,
                range_=range_,
                seed=seed,
                support_ids=support,
                finger_opening=problem.finger_opening,
            )

        checker = f"PyBullet arm_collisions (support_ids={list(support)}, self-collision among non-adjacent links)"
        ours_check = "certified motions (adaptive clearance bisection)"

    def fast_job(n: int, seed: int) -> list[dict[str, Any]]:
        return ompl_peer.ompl_rrtconnect_world(
            world,
            problem.start,
            problem.goal,
            n=n,
            time_limit=DEFAULT_SETTINGS[problem.task].birrt.time_limit,
            range_=range_,
            seed=seed,
        )

    ompl_settings = {
        "range": range_ if range_ is not None else 0.2 * extent,
        "range_source": "our BiRRT step_size" if range_ is not None else "OMPL default (0.2 x max extent)",
        "resolution_fraction": fraction,
        "max_extent": extent,
        "check_step": step,
        "unit": unit,
        "simplify": False,
        "time_limit_s": DEFAULT_SETTINGS[problem.task].birrt.time_limit,
        "checker": checker,
    }

    print(f"\n## {task}: {describe}", flush=True)
    print(
        f"- vlmplan: {ours_check}; BiRRT step {our_step} {unit}; {repeats} repetitions x 6 configurations", flush=True
    )
    print(
        f"- OMPL RRTConnect: validity = {checker}; range {ompl_settings['range']:.3g} {unit} "
        f"({ompl_settings['range_source']}); state validity checking resolution {fraction:.6g} x max extent "
        f"{extent:.4f} {unit} = {step:g} {unit}; unsimplified; {args.ompl_repeats} repetitions",
        flush=True,
    )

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
    rows["ompl_fast"] = measure_ompl(
        fast_job,
        n,
        args.ompl_repeats,
        {**ompl_settings, "checker": "vlmplan is_free + is_free_motion (MotionValidator)"},
        label="OMPL RRTConnect, vlmplan checks (unsimplified)",
    )
    cpu_ompl = cpu.stop()
    peak_ompl = peak_rss_mib()

    return {
        "task": task,
        "problem": name,
        "description": describe,
        "n": n,
        "target_ms": target_ms,
        "rows": rows,
        "ompl_settings": ompl_settings,
        "memory": {
            "peak_reset_supported": have_reset,
            "rss_at_start_mib": base_rss,
            "peak_vlmplan_mib": peak_vlm,
            "rss_before_ompl_mib": base_rss_ompl,
            "peak_ompl_mib": peak_ompl,
        },
        "cpu": {"vlmplan": cpu_vlm, "ompl": cpu_ompl},
    }


# --------------------------------------------------------------------------- MotionBenchMaker

#: Targets of issue 13 on the MotionBenchMaker problems (2 cores).
MBM_SINGLE_TARGET_MS = 1.5
MBM_JOB_TARGET_MS = 30.0
MBM_OMPL_RATIO_TARGET = 25.0
#: Endpoints closer than this to an obstacle are counted apart (the old 5 mm motion margin, under
#: which they could not be planned: issue 13 item 2).
MBM_NEAR_CONTACT = 0.005
#: A batch time limit (s) so that no MBM job can hang the benchmark (runs still going are reported).
MBM_JOB_TIME_LIMIT = 60.0


def _median(xs: Sequence[float]) -> float:
    return statistics.median(xs) if xs else float("nan")


def _ms(xs: Sequence[float], digits: int) -> str:
    """The median of ``xs`` with ``digits`` decimals, or "-" when nothing was measured."""
    return f"{statistics.median(xs):.{digits}f}" if xs else "-"


def _clearance(world: Any, q: Sequence[float]) -> float:
    """Exact distance (m) from the arm at ``q`` to the nearest obstacle."""
    return min((d for _, d in world.distances(list(q))), default=math.inf)


@contextlib.contextmanager
def _no_collections() -> Iterator[None]:
    """One garbage collection now, none until the block ends (timed calls back to back)."""
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def run_mbm(args: argparse.Namespace, cores: int) -> dict[str, Any]:
    """Per MBM family: endpoint validity, then on every problem whose endpoints are free: a single
    BiRRT plan (``--mbm-seeds`` seeds, 1 thread) and the default 50-candidate job on 1 and on
    ``cores`` threads; OMPL RRTConnect single plans on the first ``--mbm-ompl`` problems, once with
    PyBullet validity and once with vlmplan's own state and motion checks. World build: a fresh
    ``ArmProblem.world`` per problem."""
    import dataclasses

    import ompl_peer
    from vlmplan import mbm

    families = [f.strip() for f in args.families.split(",")] if args.families else list(mbm.FAMILIES)
    out: dict[str, Any] = {"families": {}, "n": args.n, "seeds": args.mbm_seeds, "ompl_problems": args.mbm_ompl}
    # warm-up: the URDF and hulls (read once per process), the thread pool, first allocations
    warm = mbm.load(args.mbm_data, families=[families[0]])[0].problem
    vlmplan.sample(warm, 4, seed=0, threads=cores)
    cpu = CpuMeter().start()
    for fam in families:
        problems = mbm.load(args.mbm_data, families=[fam])[: args.problems]
        f: dict[str, Any] = {
            "problems": len(problems),
            "contact": [],
            "near": [],
            "near_solved": 0,
            "planned": [],
            "build_ms": [],
            "single_ms": [],
            "single_raw_ms": [],
            "single_solved": 0,
            "single_runs": 0,
            "job_ms_1": [],
            "job_ms_n": [],
            "paths": [],
            "solved": 0,
            "full": 0,
            "free": 0,
            "ompl_pb_ms": [],
            "ompl_vc_ms": [],
            "ratio_pb": [],
            "ratio_vc": [],
            "failures": [],
        }
        print(f"- {fam}: {len(problems)} problems ...", flush=True)
        for p in problems:
            pr = dataclasses.replace(p.problem)  # a fresh problem: its world is not built yet
            gc.collect()
            t0 = time.perf_counter()
            world = pr.world
            f["build_ms"].append((time.perf_counter() - t0) * 1e3)
            if not (world.is_free(list(pr.start)) and world.is_free(list(pr.goal))):
                hits = sorted(set(world.collisions(list(pr.start))) | set(world.collisions(list(pr.goal))))
                f["contact"].append(f"{p.index} ({', '.join(hits) or 'joint limits'})")
                continue
            f["free"] += 1
            clear = min(_clearance(world, pr.start), _clearance(world, pr.goal))
            near = clear < MBM_NEAR_CONTACT
            if near:
                f["near"].append(f"{p.index} ({clear * 1e3:.1f} mm)")
            f["planned"].append(p.index)
            mine = []
            # The single plans run back to back like OMPL's solves below (one collection first,
            # none inside a timing): a collection before each plan would leave every one of them
            # to start with cold caches (measured: ~2x a warm plan's time on the box problems),
            # the peer's solves none.
            with _no_collections():
                for s in range(args.mbm_seeds):
                    f["single_runs"] += 1
                    # smoothed (the default), then unsmoothed: like for like with OMPL's unsimplified solves
                    for key, smooth in (("single_ms", True), ("single_raw_ms", False)):
                        t0 = time.perf_counter()
                        c = vlmplan.sample(pr, 1, seed=s, planners=["birrt"], threads=1, birrt={"smooth": smooth})
                        dt = time.perf_counter() - t0
                        if len(c):
                            f[key].append(dt * 1e3)
                            f["single_solved"] += smooth
                            if not smooth:
                                mine.append(dt * 1e3)
            order = (1, cores) if len(f["planned"]) % 2 == 1 else (cores, 1)
            for threads in order:
                gc.collect()
                t0 = time.perf_counter()
                c = vlmplan.sample(pr, args.n, seed=0, threads=threads, time_limit=MBM_JOB_TIME_LIMIT)
                dt = time.perf_counter() - t0
                f["job_ms_1" if threads == 1 else "job_ms_n"].append(dt * 1e3)
                if threads == cores:
                    f["paths"].append(len(c))
                    f["solved"] += bool(len(c))
                    f["full"] += len(c) == args.n
                    f["near_solved"] += near and bool(len(c))
                    if len(c) < args.n:
                        why = Counter(f"{x.planner}:{x.status}" for x in c.failed)
                        f["failures"].append(f"{p.index}: {len(c)}/{args.n} ({dict(why)})")
            if len(f["planned"]) <= args.mbm_ompl:
                birrt = DEFAULT_SETTINGS[pr.task].birrt
                lower, upper = world.limits
                # the peer's solves likewise: one collection first, none inside a timing
                with _no_collections():
                    res = ompl_peer.ompl_rrtconnect_panda(
                        pr.scene,
                        pr.base,
                        pr.base_yaw,
                        pr.start,
                        pr.goal,
                        n=args.mbm_seeds,
                        time_limit=birrt.time_limit,
                        resolution=float(pr.resolution) / ompl_extent(lower, upper),
                        range_=birrt.step_size,
                        seed=1 + 1000 * p.index,
                        support_ids=tuple(world.support_ids),
                        finger_opening=pr.finger_opening,
                    )
                pb = [r["time"] * 1e3 for r in res if r["solved"]]
                with _no_collections():
                    res = ompl_peer.ompl_rrtconnect_world(
                        world,
                        pr.start,
                        pr.goal,
                        n=args.mbm_seeds,
                        time_limit=birrt.time_limit,
                        range_=birrt.step_size,
                        seed=1 + 1000 * p.index,
                    )
                vc = [r["time"] * 1e3 for r in res if r["solved"]]
                f["ompl_pb_ms"] += pb
                f["ompl_vc_ms"] += vc
                if mine and pb:
                    f["ratio_pb"].append(_median(pb) / _median(mine))
                if mine and vc:
                    f["ratio_vc"].append(_median(vc) / _median(mine))
        out["families"][fam] = f
    out["cpu"] = cpu.stop()
    return out


def print_mbm(res: dict[str, Any], cores: int) -> list[dict[str, Any]]:
    n = res["n"]
    fams = res["families"]
    near_mm = f"{MBM_NEAR_CONTACT * 1e3:g}"
    print(
        "\n## MotionBenchMaker (Panda, problems 21-100 of each family; fingers 0.04 m; no margin: certified motions)\n"
    )
    print(
        f"| family | problems | endpoints free | of them < {near_mm} mm from an obstacle (solved) | solved | "
        f"{n}/{n} jobs | paths per {n}-job median (min) | 1 BiRRT plan ms | same, unsmoothed | {n}-job ms 1 thr | "
        f"{n}-job ms {cores} thr | world build ms | OMPL RRTC ms, PyBullet | OMPL RRTC ms, vlmplan checks |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    keys = (
        "single_ms",
        "single_raw_ms",
        "job_ms_1",
        "job_ms_n",
        "build_ms",
        "paths",
        "ompl_pb_ms",
        "ompl_vc_ms",
        "ratio_pb",
        "ratio_vc",
    )
    total: dict[str, list] = {k: [] for k in keys}
    sums = Counter()

    def row(name: str, f: dict[str, Any], near: int, planned: int) -> str:
        paths = f"{_median(f['paths']):.0f} ({min(f['paths'])})" if f["paths"] else "-"
        return (
            f"| {name} | {f['problems']} | {f['free']} | {near} ({f['near_solved']}) | {f['solved']} | "
            f"{f['full']}/{planned} | {paths} | {_ms(f['single_ms'], 1)} | {_ms(f['single_raw_ms'], 1)} | "
            f"{_ms(f['job_ms_1'], 0)} | "
            f"{_ms(f['job_ms_n'], 0)} | {_ms(f['build_ms'], 2)} | {_ms(f['ompl_pb_ms'], 0)} | "
            f"{_ms(f['ompl_vc_ms'], 1)} |"
        )

    for fam, f in fams.items():
        for k in total:
            total[k] += f[k]
        for k in ("problems", "free", "solved", "full", "near_solved"):
            sums[k] += f[k]
        sums["near"] += len(f["near"])
        sums["planned"] += len(f["planned"])
        print(row(fam, f, len(f["near"]), len(f["planned"])))
    print(row("**all**", {**total, **sums}, sums["near"], sums["planned"]))
    print(
        f"\nColumns: endpoints free = start and goal within the joint limits and collision-free (exact hulls); every "
        f"problem with free endpoints is planned (certified motions need no margin), those with an endpoint closer "
        f"than {near_mm} mm to an obstacle (the old margin, under which they could not be planned) are counted "
        f"apart; solved = the default {n}-job ({cores} threads, seed 0) returned >= 1 path; times are medians over "
        f"the planned problems (1 BiRRT plan: {res['seeds']} seeds each, solved runs, 1 thread, wall around "
        f"sample(), shortcut-smoothed, and the same unsmoothed, back to back with no garbage collection in "
        f"between, as the peer's solves); OMPL RRTConnect (range = our BiRRT step, "
        f"unsimplified; the ratios are against our unsmoothed plans, like for like): {res['seeds']} solves "
        f"on each of the first {res['ompl_problems']} planned problems per family, with PyBullet validity at the "
        f"0.02 rad resolution, and with vlmplan's is_free / certified is_free_motion as its state checker and "
        f"motion validator (the fastest checking it can be given here)."
    )
    for fam, f in fams.items():
        if f["contact"]:
            print(
                f"  {fam}: endpoints in contact: {len(f['contact'])}: "
                + "; ".join(f["contact"][:6])
                + (" ..." if len(f["contact"]) > 6 else "")
            )
        if f["near"]:
            print(
                f"  {fam}: near-contact endpoints: " + "; ".join(f["near"][:8]) + (" ..." if len(f["near"]) > 8 else "")
            )
        if f["single_runs"] != f["single_solved"]:
            print(f"  {fam}: single BiRRT plans solved {f['single_solved']}/{f['single_runs']}")
        for line in f["failures"][:5]:
            print(f"  {fam}: short job {line}")
        if len(f["failures"]) > 5:
            print(f"  {fam}: ... {len(f['failures']) - 5} more short jobs")
    c = res["cpu"]
    if c["other_cores"] is not None:
        print(
            f"CPU during the MBM part: {c['wall_s']:.1f} s wall, this process {c['self_cpu_s']:.1f} s CPU, other "
            f"processes {c['other_cpu_s']:.1f} s CPU (~{c['other_cores'] * 100:.0f}% of a core)."
        )
        if c["other_cores"] > 0.2:
            print("  ! another process was busy during the MBM part: its figures may be noisy")
    single, job = _median(total["single_ms"]), _median(total["job_ms_n"])

    def check(what: str, value: float, target: float, unit: str, higher: bool, primary: bool = True) -> dict[str, Any]:
        ok = value >= target if higher else value <= target
        return {
            "what": what,
            "value": value,
            "target": target,
            "unit": unit,
            "comparison": ">=" if higher else "<=",
            "pass": ok,
            "primary": primary,
        }

    checks = [
        check("MBM: single BiRRT plan, median", single, MBM_SINGLE_TARGET_MS, "ms", False),
        check(f"MBM: default {n}-job, {cores} threads, median", job, MBM_JOB_TARGET_MS, "ms", False),
        check("MBM: problems with free endpoints solved", sums["solved"] / max(1, sums["free"]), 1.0, "x", True),
        check(
            f"MBM: {n}/{n} candidates on every solved problem", sums["full"] / max(1, sums["solved"]), 1.0, "x", True
        ),
    ]
    if total["ratio_vc"]:
        checks.append(
            check(
                "MBM: OMPL RRTConnect (vlmplan checks) / vlmplan BiRRT unsmoothed, single plan, median per problem",
                _median(total["ratio_vc"]),
                MBM_OMPL_RATIO_TARGET,
                "x",
                True,
            )
        )
    if total["ratio_pb"]:
        checks.append(
            check(
                "MBM: OMPL RRTConnect (PyBullet) / vlmplan BiRRT unsmoothed, single plan, median per problem (info)",
                _median(total["ratio_pb"]),
                MBM_OMPL_RATIO_TARGET,
                "x",
                True,
                primary=False,
            )
        )
    res["summary"] = {
        "single_ms": single,
        "single_raw_ms": _median(total["single_raw_ms"]),
        "job_ms_n": job,
        "job_ms_1": _median(total["job_ms_1"]),
        "build_ms": _median(total["build_ms"]),
        "ratio_ompl_vlmplan_checks": _median(total["ratio_vc"]),
        "ratio_ompl_pybullet": _median(total["ratio_pb"]),
        **sums,
    }
    return checks


# --------------------------------------------------------------------------- report


def verdict(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def print_task(res: dict[str, Any]) -> dict[str, Any]:
    n, rows = res["n"], res["rows"]
    print()
    print(
        f"| {res['task']} ({n} paths per job) | threads | min ms | median ms | candidates/s | solved | "
        f"median length | core / wall-incl-setup median ms | busy threads |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for key in ("mix", "mix_1", "birrt", "birrt_1", "birrt_raw", "birrt_raw_1", "ompl", "ompl_fast"):
        r = rows[key]
        solved = f"{min(r.counts)}" if min(r.counts) == max(r.counts) else f"{min(r.counts)}-{max(r.counts)}"
        sec = statistics.median(r.core_times) * 1e3
        busy = f"{statistics.median(r.busy):.2f}" if r.busy else "-"
        print(
            f"| {r.label} | {r.threads} | {r.min * 1e3:.2f} | {r.median * 1e3:.2f} | {n / r.median:,.0f} | "
            f"{solved}/{n} | {statistics.median(r.lengths) if r.lengths else float('nan'):.2f} | {sec:.2f} | {busy} |"
        )

    mem, cpu = res["memory"], res["cpu"]
    note = "" if mem["peak_reset_supported"] else " (cumulative process peak: peak reset unsupported)"
    print(
        f"\nPeak RSS{note}: vlmplan part {mem['peak_vlmplan_mib']:.1f} MiB (RSS {mem['rss_at_start_mib']:.1f} MiB "
        f"at its start), OMPL part {mem['peak_ompl_mib']:.1f} MiB "
        f"(RSS {mem['rss_before_ompl_mib']:.1f} MiB at its start)."
    )
    for part in ("vlmplan", "ompl"):
        c = cpu[part]
        if c["other_cores"] is not None:
            print(
                f"CPU during the {part} part: {c['wall_s']:.1f} s wall, this process {c['self_cpu_s']:.1f} s CPU, "
                f"other processes {c['other_cpu_s']:.2f} s CPU (~{c['other_cores'] * 100:.0f}% of a core)."
            )
            if c["other_cores"] > 0.2:
                print(
                    f"  ! another process was busy during the {part} part: its figures may be noisy; "
                    "re-run on a quiet machine"
                )

    mix, mix1, bi, bi1, raw, raw1 = (rows[k] for k in ("mix", "mix_1", "birrt", "birrt_1", "birrt_raw", "birrt_raw_1"))
    # the faster of the two peers
    om = min(rows["ompl"], rows["ompl_fast"], key=lambda r: r.median)
    figures = {
        "median_ms_default_mix": mix.median * 1e3,
        "scaling_default_mix": mix1.median / mix.median,
        "scaling_birrt": bi1.median / bi.median,
        "scaling_birrt_no_smoothing": raw1.median / raw.median,
        "ompl_over_birrt": om.median / bi.median,
        "ompl_over_default_mix": om.median / mix.median,
        "ompl_over_birrt_no_smoothing": om.median / raw.median,
        "ompl_over_birrt_no_smoothing_1_thread": om.median / raw1.median,
        "ompl_python_checker_over_default_mix": rows["ompl"].median / mix.median,
        "ompl_peer": om.label,
    }
    for r in rows.values():
        for f in r.failures:
            print(f"  ! {r.label} ({r.threads} thr) {f}")
    return figures


def print_targets(
    results: list[dict[str, Any]], cores: int, extra: Sequence[dict[str, Any]] = ()
) -> list[dict[str, Any]]:
    checks: list[dict[str, Any]] = []

    def add(what: str, value: float, target: float, unit: str, higher_is_better: bool, primary: bool = True) -> None:
        ok = value >= target if higher_is_better else value <= target
        checks.append(
            {
                "what": what,
                "value": value,
                "target": target,
                "unit": unit,
                "comparison": ">=" if higher_is_better else "<=",
                "pass": ok,
                "primary": primary,
            }
        )

    for res in results:
        f, t = res["figures"], res["task"]
        short = "nav" if t == "navigation" else "Panda"
        add(
            f"{short}: 50 candidates, default mix, {cores} threads, median",
            f["median_ms_default_mix"],
            res["target_ms"],
            "ms",
            False,
        )
        add(
            f"{short}: OMPL RRTConnect with a Python checker / vlmplan default mix ({cores} thr; info)",
            f["ompl_python_checker_over_default_mix"],
            OMPL_RATIO_TARGET,
            "x",
            True,
            primary=False,
        )
        add(
            f"{short}: OMPL RRTConnect (faster peer) / vlmplan BiRRT-only ({cores} thr)",
            f["ompl_over_birrt"],
            OMPL_RATIO_TARGET,
            "x",
            True,
        )
        add(
            f"{short}: OMPL RRTConnect (faster peer) / vlmplan default mix ({cores} thr)",
            f["ompl_over_default_mix"],
            OMPL_RATIO_TARGET,
            "x",
            True,
        )
        add(
            f"{short}: OMPL / BiRRT no smoothing ({cores} thr; like-for-like, info)",
            f["ompl_over_birrt_no_smoothing"],
            OMPL_RATIO_TARGET,
            "x",
            True,
            primary=False,
        )
        add(
            f"{short}: OMPL / BiRRT no smoothing (1 thr; per core, info)",
            f["ompl_over_birrt_no_smoothing_1_thread"],
            OMPL_RATIO_TARGET,
            "x",
            True,
            primary=False,
        )
        add(
            f"{short}: thread scaling, default mix (1 vs {cores} thr)",
            f["scaling_default_mix"],
            SCALING_TARGET,
            "x",
            True,
        )
        add(f"{short}: thread scaling, BiRRT-only (1 vs {cores} thr)", f["scaling_birrt"], SCALING_TARGET, "x", True)
        add(
            f"{short}: thread scaling, BiRRT no smoothing (info)",
            f["scaling_birrt_no_smoothing"],
            SCALING_TARGET,
            "x",
            True,
            primary=False,
        )

    checks += list(extra)
    print(f"\n## Targets ({cores}-core machine)\n")
    print("| figure | value | target | |")
    print("|---|---:|---:|---|")
    for c in checks:
        val = f"{c['value']:.2f} {c['unit']}" if c["unit"] == "ms" else f"{c['value']:.2f}{c['unit']}"
        tgt = (
            f"{c['comparison']} {c['target']:g} {c['unit']}"
            if c["unit"] == "ms"
            else f"{c['comparison']} {c['target']:g}{c['unit']}"
        )
        mark = verdict(c["pass"]) if c["primary"] else f"({verdict(c['pass']).lower()})"
        print(f"| {c['what']} | {val} | {tgt} | {mark} |")
    return checks


# --------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=50, help="paths per job (default 50)")
    ap.add_argument("--repeats", type=int, default=None, help="repetitions of every vlmplan configuration (both tasks)")
    ap.add_argument("--nav-repeats", type=int, default=101, help="a nav job is ~2 ms: many repetitions")
    ap.add_argument("--panda-repeats", type=int, default=31)
    ap.add_argument("--ompl-repeats", type=int, default=5)
    ap.add_argument(
        "--tasks",
        default="navigation,manipulation",
        help="comma-separated: navigation, manipulation, mbm (default the first two)",
    )
    ap.add_argument("--mbm", action="store_true", help="only the MotionBenchMaker per-family table (--tasks mbm)")
    ap.add_argument("--families", default=None, help="MBM families, comma-separated (default all seven)")
    ap.add_argument("--problems", type=int, default=80, help="MBM problems per family (default all 80: 21-100)")
    ap.add_argument("--mbm-data", default=os.path.join(HERE, "data", "mbm"), help="converted MBM problems")
    ap.add_argument("--mbm-seeds", type=int, default=3, help="single BiRRT plans per MBM problem (seeds)")
    ap.add_argument(
        "--mbm-ompl", type=int, default=2, help="MBM problems per family OMPL RRTConnect solves as the peer (0: none)"
    )
    ap.add_argument(
        "--ompl-range",
        choices=("step", "default"),
        default="step",
        help="RRTConnect range: our BiRRT step (default) or OMPL's 0.2 x max extent",
    )
    ap.add_argument(
        "--quick", action="store_true", help="smoke run: 3 / 2 / 1 repetitions; MBM: 2 problems per family, 1 seed"
    )
    ap.add_argument("--json", metavar="FILE", help="also write the figures to FILE")
    ap.add_argument("--keep-exit-noise", action="store_true", help="exit normally (OMPL then prints 'leaked' lines)")
    args = ap.parse_args(argv)

    if args.repeats is not None:
        args.nav_repeats = args.panda_repeats = args.repeats
    if args.quick:
        args.nav_repeats, args.panda_repeats, args.ompl_repeats = 3, 2, 1
        args.problems, args.mbm_seeds, args.mbm_ompl = min(args.problems, 2), 1, min(args.mbm_ompl, 1)
    if args.mbm:
        args.tasks = "mbm"
    for what in ("n", "nav_repeats", "panda_repeats", "ompl_repeats", "problems", "mbm_seeds"):
        if getattr(args, what) < 1:
            ap.error(f"--{what.replace('_', '-')} must be >= 1")
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    aliases = {
        "nav": "navigation",
        "navigation": "navigation",
        "panda": "manipulation",
        "arm": "manipulation",
        "manipulation": "manipulation",
        "mbm": "mbm",
    }
    if not tasks or any(t not in aliases for t in tasks):
        ap.error(f"--tasks takes navigation, manipulation and/or mbm, got {args.tasks!r}")
    tasks = list(dict.fromkeys(aliases[t] for t in tasks))
    if args.mbm_ompl < 0:
        ap.error("--mbm-ompl must be >= 0")
    if "mbm" in tasks:
        from vlmplan import mbm

        fams = [f.strip() for f in (args.families or ",".join(mbm.FAMILIES)).split(",") if f.strip()]
        bad = [f for f in fams if f not in mbm.FAMILIES]
        if bad or not fams:
            ap.error(f"--families takes some of {', '.join(mbm.FAMILIES)}, got {args.families!r}")
        args.families = ",".join(fams)
        try:
            mbm.load(args.mbm_data, families=fams[:1], indices=[])
        except vlmplan.VlmplanError as e:
            ap.error(f"--mbm-data: {e}")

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
    print(
        f"{cpu_model}, {cores} cores available; load average {load0}; "
        + ", ".join(f"{k} {v}" for k, v in versions.items())
        + (
            f"; VLMPLAN_NUM_THREADS={os.environ['VLMPLAN_NUM_THREADS']} (ignored: threads are explicit)"
            if "VLMPLAN_NUM_THREADS" in os.environ
            else ""
        ),
        flush=True,
    )
    if cores < 2:
        print("! only one core available: thread scaling cannot be measured meaningfully", flush=True)

    results = []
    for task in tasks:
        if task == "mbm":
            continue
        res = run_task(task, args, cores)
        res["figures"] = print_task(res)
        results.append(res)
    mbm_res, mbm_checks = None, []
    if "mbm" in tasks:
        print(
            f"\n## MotionBenchMaker: {args.families} ({args.problems} problems per family from {args.mbm_data})",
            flush=True,
        )
        mbm_res = run_mbm(args, cores)
        mbm_checks = print_mbm(mbm_res, cores)
    checks = print_targets(results, cores, mbm_checks)

    total = time.perf_counter() - t_start
    load1 = loadavg()
    peak_all = max(
        [max(r["memory"]["peak_vlmplan_mib"], r["memory"]["peak_ompl_mib"]) for r in results] + [peak_rss_mib()]
    )
    print(f"\nProcess peak RSS {peak_all:.1f} MiB; total benchmark time {total:.1f} s; load average now {load1}.")
    if results:
        print(
            "Notes: times are per 50-path job (vlmplan: perf_counter around sample(); OMPL: sum of the 50 solve times, "
            "world/space setup excluded); candidates/s = n / median; thread scaling = median(1 thread) / "
            f"median({cores} threads); 'busy threads' = sum of per-run planning times / core wall time.",
            flush=True,
        )

    if args.json:
        out = {
            "n": args.n,
            "cores": cores,
            "cpu": cpu_model,
            "versions": versions,
            "repeats": {"navigation": args.nav_repeats, "manipulation": args.panda_repeats, "ompl": args.ompl_repeats},
            "loadavg_before": load0,
            "loadavg_after": load1,
            "total_seconds": total,
            "peak_rss_mib": peak_all,
            "targets": {
                "nav_ms": NAV_TARGET_MS,
                "panda_ms": PANDA_TARGET_MS,
                "ompl_ratio": OMPL_RATIO_TARGET,
                "thread_scaling": SCALING_TARGET,
            },
            "checks": checks,
            "tasks": {
                r["task"]: {
                    "problem": r["problem"],
                    "description": r["description"],
                    "rows": {k: row.as_dict(args.n) for k, row in r["rows"].items()},
                    "figures": r["figures"],
                    "ompl_settings": r["ompl_settings"],
                    "memory": r["memory"],
                    "cpu": r["cpu"],
                }
                for r in results
            },
        }
        if mbm_res is not None:
            out["mbm"] = mbm_res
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
