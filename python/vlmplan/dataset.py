"""Dataset regeneration: problems × candidates × clusters × images × instructions, from seeds.

    from vlmplan.dataset import DatasetConfig, build, load_manifest
    manifest = build(DatasetConfig.default(), "out/dataset")        # or a config file path
    items = load_manifest(manifest)                                  # list of dicts
    # or: datasets.load_dataset("json", data_files=str(manifest))["train"]

CLI: ``vlmplan dataset build [--config FILE] --out DIR [--executor process|serial|ray] [--workers N]``
(also ``python -m vlmplan.dataset build ...``).

How a build works
-----------------
Problems come in two streams, one per task. Stream position ``j`` of a task uses the built-in
problem ``bases[j % n]`` (the task's base problems, interleaved round-robin over scenes) as
variant ``j // n``: variant 0 is the built-in problem itself, later variants jitter its start and
goal (navigation: up to ``jitter.position`` m in x and y; arm: up to ``jitter.angle`` rad per
joint) with an rng seeded from ``(seed, task, j)``, keeping only collision-free ones.

The unit of work is one problem, in two steps, each a task of the executor:

1. *plan*: ``sample`` ``n_candidates`` paths (``threads=1``), ``cluster`` them into ``k`` shown
   candidates, ``annotate`` them → ``records/plan/<key>.json`` (problem, shown paths, ground truths);
2. *render*: with the colour order chosen for the problem, render every layout and write the PNGs
   under ``images/<key>/``, then ``records/items/<key>.json``.

Between the two, the main process walks each stream *in order* and (a) takes the problem's ground
truths, in annotate's seeded order, up to ``max_items_per_problem`` and only of the types whose
quota is still open, until the task's quotas are filled; (b) picks the problem's one colour order
(all its items share its images, so an image set is seen by at most ``max_items_per_problem``
items): the problem's true candidates (most-used first) go to the palette positions least used so
far by the task's items, the other candidates fill the other positions in a seeded order — so true
colour positions stay balanced over the dataset (max − min count is at most a problem's largest
number of items sharing one true candidate). Both depend only on earlier problems of the stream,
so the build is deterministic whatever the executor, number of workers or completion order.

Records are written atomically (temporary file, then ``os.replace``), PNGs before the record that
names them; a restarted build reads the records that exist and only does the rest (the output
directory remembers its config in ``config.json``; another config is refused). Workers return only
small dicts, so memory stays bounded. ``manifest.jsonl`` (and ``manifest.parquet`` when pyarrow is
installed) is assembled at the end from the item records in stream order (navigation first), with
human annotations (config ``annotations``) merged in, and ``build_stats.json`` holds timings.

Manifest schema (one JSON object per line; image paths relative to the manifest's directory)
-------------------------------------------------------------------------------------------
=================  ======================================================================
id                 str, ``"<key>_<n>"``, e.g. ``"nav_0007_2"``; a human item with a new
                   instruction: ``"<key>_h<8 hex digits of its instruction's hash>"``
problem_id         str, ``"<built-in problem>@<variant>"``, e.g. ``"two_room_flat/sofa_to_bed@2"``
problem_key        str, ``"nav_0007"`` / ``"arm_0012"`` (image directory name)
scene              str, scene name
task               str, ``"navigation"`` or ``"manipulation"``
start, goal        list[float], the problem's start and goal configuration
preference_type    str, ``"proximity"``, ``"style"`` (or ``"human"`` for imported annotations)
preference         str or null, e.g. ``"away_from(lamp)"``, ``"straight"``
instruction        str
truth_colour       str, colour name of the true path (e.g. ``"red"``)
truth_position     int, its position in ``colours`` (= index of its ``multi`` image)
colours            list[str], colour names of the shown candidates, in order
images             {single: str, single_top: str, multi: list[str], gallery: str} (layouts
                   not in the config's ``layouts`` are null / empty)
candidates         list of {run: int, planner: str, cost: str, seed: str (a u64 run seed, decimal:
                   too large for int64 readers), length: float,
                   planner_cost: float, cluster_size: int}, in colour order
scores             list[float], the preference's geometric score per shown candidate, colour order
                   (empty for human items)
margin             float, best minus runner-up score (null for human items)
source             str, ``"auto"`` or ``"human"``
=================  ======================================================================

Human annotations (``annotations``: a CSV/JSONL file read by
:func:`vlmplan.annotate.load_human_annotations`, path relative to the config file; when the config
names none, ``<out>/annotations.jsonl`` if it exists — the file ``vlmplan serve`` writes) are
matched by ``problem_id``; one whose instruction equals an automatic item's replaces that item's
truth (its ``source`` becomes ``"human"``), any other is appended to the problem's items as a
``"human"`` item; of two annotations of one problem with the same instruction the later counts.
Annotations never invalidate planned or rendered records: re-running ``vlmplan dataset build
--out DIR`` (which reuses the directory's own config) only re-assembles the manifest.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import os
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .errors import VlmplanError

TASKS = ("navigation", "manipulation")
TYPES = ("proximity", "style")
TASK_KEY = {"navigation": "nav", "manipulation": "arm"}
LAYOUT_NAMES = ("single", "single_top", "multi", "gallery")
STAGES = ("plan", "cluster", "annotate", "render", "write")
MANIFEST = "manifest.jsonl"
#: The annotations file a dataset directory imports when its config names none (written by
#: ``vlmplan serve``).
ANNOTATIONS = "annotations.jsonl"

#: The reference study's composition: 126 navigation items (90 proximity, 36 style) over the five
#: homes and 432 manipulation items (258 proximity, 174 style) over the three tables.
DEFAULT_CONFIG: dict[str, Any] = {
    "name": "default",
    "seed": 0,
    "n_candidates": 50,
    "k": 6,
    "quotas": {"navigation": {"proximity": 90, "style": 36},
               "manipulation": {"proximity": 258, "style": 174}},
    "max_items_per_problem": 6,
    "problems": None,
    "max_problems": 400,
    "jitter": {"position": 0.5, "angle": 0.15},
    "layouts": ["single", "single_top", "multi", "gallery"],
    "width": 640,
    "height": 480,
    "gallery_width": 1024,
    "gallery_frames": 4,
    "annotations": None,
}


class DatasetConfigError(VlmplanError, ValueError):
    """A dataset config that cannot be used (the message names the field)."""


# ------------------------------------------------------------------ config

def _int(v: Any, name: str, lo: int = 0) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise DatasetConfigError(f"config field '{name}' must be an integer >= {lo}, got {v!r}")
    return v


def _num(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise DatasetConfigError(f"config field '{name}' must be a finite number >= 0, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class DatasetConfig:
    """What to build (see :data:`DEFAULT_CONFIG` for the defaults and the module docs)."""

    name: str = "default"
    seed: int = 0
    n_candidates: int = 50
    k: int = 6
    quotas: dict = field(default_factory=lambda: copy.deepcopy(DEFAULT_CONFIG["quotas"]))
    max_items_per_problem: int = 6
    problems: list | None = None          # built-in problem names used as bases (None: all)
    max_problems: int = 400               # per task: give up (error) if quotas unmet by then
    jitter: dict = field(default_factory=lambda: dict(DEFAULT_CONFIG["jitter"]))
    layouts: list = field(default_factory=lambda: list(DEFAULT_CONFIG["layouts"]))
    width: int = 640
    height: int = 480
    gallery_width: int = 1024
    gallery_frames: int = 4
    annotations: str | None = None
    base_dir: str | None = field(default=None, compare=False)  # resolves a relative annotations path

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise DatasetConfigError(f"config field 'name' must be a non-empty string, got {self.name!r}")
        _int(self.seed, "seed")
        _int(self.n_candidates, "n_candidates", 2)
        _int(self.k, "k", 2)
        if self.k > self.n_candidates:
            raise DatasetConfigError(f"config field 'k' ({self.k}) must not exceed 'n_candidates' ({self.n_candidates})")
        if not isinstance(self.quotas, dict):
            raise DatasetConfigError("config field 'quotas' must be an object {task: {type: count}}")
        for task, q in self.quotas.items():
            if task not in TASKS:
                raise DatasetConfigError(f"config field 'quotas' has unknown task '{task}'; use {list(TASKS)}")
            if not isinstance(q, dict):
                raise DatasetConfigError(f"config field 'quotas.{task}' must be an object {{type: count}}")
            for t, n in q.items():
                if t not in TYPES:
                    raise DatasetConfigError(f"config field 'quotas.{task}' has unknown type '{t}'; use {list(TYPES)}")
                _int(n, f"quotas.{task}.{t}")
        if sum(n for q in self.quotas.values() for n in q.values()) == 0:
            raise DatasetConfigError("config field 'quotas' asks for no items")
        _int(self.max_items_per_problem, "max_items_per_problem", 1)
        _int(self.max_problems, "max_problems", 1)
        if self.problems is not None:
            from . import scenes
            if not isinstance(self.problems, list) or not all(isinstance(p, str) for p in self.problems) or not self.problems:
                raise DatasetConfigError("config field 'problems' must be null or a non-empty list of built-in problem names")
            known = set(scenes.problem_names())
            for p in self.problems:
                if p not in known:
                    raise DatasetConfigError(f"config field 'problems': no built-in problem '{p}'; choose from {sorted(known)}")
        if not isinstance(self.jitter, dict):
            raise DatasetConfigError("config field 'jitter' must be an object {position, angle}")
        for key, v in self.jitter.items():
            if key not in ("position", "angle"):
                raise DatasetConfigError(f"config field 'jitter' has unknown key '{key}'; use position, angle")
            _num(v, f"jitter.{key}")
        if not isinstance(self.layouts, list) or not self.layouts:
            raise DatasetConfigError(f"config field 'layouts' must be a non-empty list of {list(LAYOUT_NAMES)}")
        for lay in self.layouts:
            if lay not in LAYOUT_NAMES:
                raise DatasetConfigError(f"config field 'layouts' has unknown layout {lay!r}; use {list(LAYOUT_NAMES)}")
        for key in ("width", "height", "gallery_width"):
            _int(getattr(self, key), key, 16)
        _int(self.gallery_frames, "gallery_frames", 2)
        if self.annotations is not None and not isinstance(self.annotations, str):
            raise DatasetConfigError(f"config field 'annotations' must be null or a file path, got {self.annotations!r}")

    # -- construction
    @classmethod
    def default(cls) -> "DatasetConfig":
        return cls.from_dict(DEFAULT_CONFIG)

    @classmethod
    def from_dict(cls, d: Any, base_dir: str | None = None) -> "DatasetConfig":
        if not isinstance(d, dict):
            raise DatasetConfigError(f"a dataset config must be a JSON object, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)} - {"base_dir"}
        unknown = sorted(set(d) - names)
        if unknown:
            raise DatasetConfigError(f"unknown config field(s) {unknown}; known fields: {sorted(names)}")
        d = copy.deepcopy(d)
        if isinstance(d.get("jitter"), dict):
            d["jitter"] = {**DEFAULT_CONFIG["jitter"], **d["jitter"]}
        return cls(**d, base_dir=base_dir)

    @classmethod
    def from_file(cls, path: str | Path) -> "DatasetConfig":
        from ._util import read_json_file

        p = Path(path)
        d = read_json_file(p, "dataset config", DatasetConfigError)
        return cls.from_dict(d, base_dir=str(p.resolve().parent))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("base_dir")
        return d

    def annotations_path(self) -> Path | None:
        if self.annotations is None:
            return None
        p = Path(self.annotations)
        if not p.is_absolute() and self.base_dir is not None:
            p = Path(self.base_dir) / p
        return p

    def quota(self, task: str) -> dict[str, int]:
        q = self.quotas.get(task, {})
        return {t: int(q.get(t, 0)) for t in TYPES}


def _as_config(config: Any) -> DatasetConfig:
    if config is None:
        return DatasetConfig.default()
    if isinstance(config, DatasetConfig):
        return config
    if isinstance(config, dict):
        return DatasetConfig.from_dict(config)
    return DatasetConfig.from_file(config)


# ------------------------------------------------------------------ problems

def _bases(cfg: DatasetConfig, task: str) -> list[str]:
    """The task's base problems, interleaved round-robin over scenes."""
    from . import scenes
    names = cfg.problems if cfg.problems is not None else scenes.problem_names()
    by_scene: dict[str, list[str]] = defaultdict(list)
    for n in sorted(names):
        if scenes.problem(n).task == task:
            by_scene[n.split("/")[0]].append(n)
    out: list[str] = []
    groups = [by_scene[s] for s in sorted(by_scene)]
    for i in range(max((len(g) for g in groups), default=0)):
        out += [g[i] for g in groups if i < len(g)]
    return out


def _seed(cfg: DatasetConfig, task: str, j: int, salt: int) -> int:
    ss = np.random.SeedSequence([cfg.seed, TASKS.index(task), j, salt])
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


def make_problem(cfg: DatasetConfig, task: str, j: int):
    """``(problem_id, problem)`` at stream position ``j`` of ``task`` (``problem`` None when no
    collision-free jitter was found)."""
    from . import scenes
    bases = _bases(cfg, task)
    base_name = bases[j % len(bases)]
    variant = j // len(bases)
    base = scenes.problem(base_name)
    pid = f"{base_name}@{variant}"
    if variant == 0:
        return pid, base
    rng = np.random.default_rng(_seed(cfg, task, j, 1))
    scale = cfg.jitter["position"] if task == "navigation" else cfg.jitter["angle"]
    world = base.world
    for _ in range(100):
        s = np.asarray(base.start) + rng.uniform(-scale, scale, len(base.start))
        g = np.asarray(base.goal) + rng.uniform(-scale, scale, len(base.goal))
        if world.is_free(list(map(float, s))) and world.is_free(list(map(float, g))):
            return pid, dataclasses.replace(base, start=tuple(map(float, s)), goal=tuple(map(float, g)))
    return pid, None


def _problem_from_record(rec: dict):
    from . import scenes
    base = scenes.problem(rec["base"])
    return dataclasses.replace(base, start=tuple(rec["start"]), goal=tuple(rec["goal"]))


# ------------------------------------------------------------------ worker tasks

_WORKER_READY = False


def _init_worker() -> None:
    """One thread per worker for numpy/sklearn (the executor provides the parallelism)."""
    global _WORKER_READY
    if _WORKER_READY:
        return
    try:
        import threadpoolctl
        threadpoolctl.threadpool_limits(1)
    except Exception:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass
    _WORKER_READY = True


def _atomic_write(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, separators=(",", ":"))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def plan_task(cfg_dict: dict, task: str, j: int, out_dir: str) -> dict:
    """Step 1 of a problem: plan, cluster, annotate; writes ``records/plan/<key>.json``."""
    _init_worker()
    import vlmplan
    from .annotate import annotate

    cfg = DatasetConfig.from_dict(cfg_dict)
    key = f"{TASK_KEY[task]}_{j:04d}"
    times = dict.fromkeys(STAGES, 0.0)
    t0 = time.perf_counter()
    pid, problem = make_problem(cfg, task, j)
    rec: dict[str, Any] = {"key": key, "task": task, "index": j, "problem_id": pid,
                           "base": pid.split("@")[0], "status": "ok"}
    if problem is None:
        rec["status"] = "no collision-free jitter"
    else:
        rec.update(scene=problem.scene.name, start=list(problem.start), goal=list(problem.goal))
        seed = _seed(cfg, task, j, 0)
        cands = vlmplan.sample(problem, n=cfg.n_candidates, seed=seed, threads=1)
        t1 = time.perf_counter()
        times["plan"] = t1 - t0
        if len(cands) < cfg.k:
            rec["status"] = f"only {len(cands)} candidates"
        else:
            shown = vlmplan.cluster(cands, k=cfg.k, seed=seed)
            t2 = time.perf_counter()
            times["cluster"] = t2 - t1
            truths = annotate(problem, shown.candidates, seed=seed)
            times["annotate"] = time.perf_counter() - t2
            rec["seed"] = seed
            rec["shown"] = [{"run": int(c.index), "planner": c.planner, "cost": c.cost_name, "seed": str(int(c.seed)),
                             "length": float(c.length), "planner_cost": float(c.planner_cost),
                             "cluster_size": int(n), "path": np.asarray(c.path, dtype=float).tolist()}
                            for c, n in zip(shown.candidates, shown.sizes)]
            rec["truths"] = [{"type": g.type, "preference": g.preference.describe(), "instruction": g.instruction,
                              "truth": int(g.truth), "scores": list(g.scores), "margin": float(g.margin)}
                             for g in truths]
    t3 = time.perf_counter()
    _atomic_write(Path(out_dir) / "records" / "plan" / f"{key}.json", rec)
    times["write"] += time.perf_counter() - t3
    return {"kind": "plan", "task": task, "index": j, "record": rec, "times": times}


def render_task(cfg_dict: dict, plan_rec: dict, order: list[int], chosen: list[int], out_dir: str) -> dict:
    """Step 2 of a problem: render its layouts in colour ``order``, write the PNGs and
    ``records/items/<key>.json`` (the items ``chosen``: indices into the plan record's truths)."""
    _init_worker()
    from .render import Renderer, save_images

    cfg = DatasetConfig.from_dict(cfg_dict)
    times = dict.fromkeys(STAGES, 0.0)
    key = plan_rec["key"]
    out = Path(out_dir)
    img_dir = out / "images" / key
    problem = _problem_from_record(plan_rec)
    paths = [np.asarray(plan_rec["shown"][i]["path"], dtype=float) for i in order]
    t0 = time.perf_counter()
    images: dict[str, Any] = {"single": None, "single_top": None, "multi": [], "gallery": None}
    with Renderer(problem) as r:
        colours = [name for name, _ in r.trail_colors(len(paths))]
        for lay in cfg.layouts:
            if lay == "single":
                imgs = r.render(paths, "single", camera="perspective", width=cfg.width, height=cfg.height)
            elif lay == "single_top":
                imgs = r.render(paths, "single", camera="top", width=cfg.width, height=cfg.height)
            elif lay == "multi":
                imgs = r.render(paths, "multi", camera="perspective", width=cfg.width, height=cfg.height)
            else:
                imgs = r.render(paths, "gallery", width=cfg.gallery_width, frames=cfg.gallery_frames)
            t1 = time.perf_counter()
            written = [p.relative_to(out).as_posix() for p in save_images(imgs, img_dir, prefix=lay)]
            times["write"] += time.perf_counter() - t1
            images[lay] = written if lay == "multi" else written[0]
            del imgs
    t2 = time.perf_counter()
    times["render"] = t2 - t0 - times["write"]  # renderer set-up (PyBullet world) included
    shown = [{k: v for k, v in plan_rec["shown"][i].items() if k != "path"} for i in order]
    pos_of = {shown_i: pos for pos, shown_i in enumerate(order)}
    items = []
    for n, ti in enumerate(chosen):
        g = plan_rec["truths"][ti]
        pos = pos_of[g["truth"]]
        items.append({
            "id": f"{key}_{n}", "problem_id": plan_rec["problem_id"], "problem_key": key,
            "scene": plan_rec["scene"], "task": plan_rec["task"],
            "start": plan_rec["start"], "goal": plan_rec["goal"],
            "preference_type": g["type"], "preference": g["preference"], "instruction": g["instruction"],
            "truth_colour": colours[pos], "truth_position": pos, "colours": colours, "images": images,
            "candidates": shown, "scores": [g["scores"][i] for i in order], "margin": g["margin"],
            "source": "auto",
        })
    _atomic_write(out / "records" / "items" / f"{key}.json", {"key": key, "order": order, "chosen": chosen, "items": items})
    times["write"] += time.perf_counter() - t2
    return {"kind": "render", "task": plan_rec["task"], "index": plan_rec["index"], "n_items": len(items),
            "times": times}


# ------------------------------------------------------------------ executors

class _Done:
    def __init__(self, fn: Callable, args: tuple) -> None:
        self._value = fn(*args)

    def result(self) -> Any:
        return self._value


class _Executor:
    """submit(fn, *args) → handle; wait(handles) → (done handles, pending); result(handle)."""

    def __init__(self, kind: str, workers: int) -> None:
        self.kind, self.workers = kind, workers
        self._ray_started = False
        if kind == "process":
            import concurrent.futures as cf
            import multiprocessing as mp
            self._cf = cf
            self._pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                                initializer=_init_worker)
        elif kind == "ray":
            try:
                import ray
            except ImportError:
                raise VlmplanError("executor 'ray' needs Ray: pip install 'vlmplan[ray]'") from None
            self._ray = ray
            if not ray.is_initialized():
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
                self._ray_started = True
            self._remote = {fn: ray.remote(num_cpus=1)(fn) for fn in (plan_task, render_task)}
        elif kind == "serial":
            _init_worker()
        else:
            raise VlmplanError(f"unknown executor '{kind}'; use process, serial or ray")

    def submit(self, fn: Callable, *args: Any) -> Any:
        if self.kind == "process":
            return self._pool.submit(fn, *args)
        if self.kind == "ray":
            return self._remote[fn].remote(*args)
        return _Done(fn, args)

    def wait(self, handles: list) -> tuple[list, list]:
        if self.kind == "process":
            done, pending = self._cf.wait(handles, return_when=self._cf.FIRST_COMPLETED)
            return [h for h in handles if h in done], [h for h in handles if h in pending]
        if self.kind == "ray":
            done, pending = self._ray.wait(handles, num_returns=1)
            return done, pending
        return list(handles), []

    def result(self, h: Any) -> Any:
        if self.kind == "ray":
            return self._ray.get(h)
        return h.result()

    def close(self, cancel: bool = False) -> None:
        if self.kind == "process":
            self._pool.shutdown(wait=True, cancel_futures=cancel)
        elif self.kind == "ray" and self._ray_started:
            self._ray.shutdown()


class _Progress:
    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.n, self.enabled, self._bar = total, 0, enabled, None
        if enabled:
            try:
                from tqdm import tqdm
                self._bar = tqdm(total=total, unit="item", desc="dataset", file=sys.stderr)
            except ImportError:
                pass

    def update(self, n: int) -> None:
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
        elif self.enabled:
            print(f"\rdataset: {self.n}/{self.total} items", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        elif self.enabled:
            print(file=sys.stderr)


# ------------------------------------------------------------------ selection

class _Stream:
    """One task's problem stream: selection state in stream order."""

    def __init__(self, cfg: DatasetConfig, task: str) -> None:
        self.task = task
        self.remaining = cfg.quota(task)
        self.positions = [0] * cfg.k
        self.next_submit = 0
        self.next_select = 0
        self.plans: dict[int, dict] = {}
        self.selected: list[str] = []   # keys with items, in order
        self.active = sum(self.remaining.values()) > 0 and bool(_bases(cfg, task))
        if sum(self.remaining.values()) > 0 and not _bases(cfg, task):
            raise DatasetConfigError(f"config asks for {task} items but field 'problems' has no {task} problem")

    @property
    def filled(self) -> bool:
        return all(v == 0 for v in self.remaining.values())

    def select(self, cfg: DatasetConfig, rec: dict) -> tuple[list[int], list[int]] | None:
        """(colour order, chosen truth indices) of the next problem, or None if it gives no items."""
        if rec["status"] != "ok":
            return None
        chosen: list[int] = []
        for i, g in enumerate(rec["truths"]):
            if len(chosen) >= cfg.max_items_per_problem:
                break
            if self.remaining.get(g["type"], 0) > 0:
                self.remaining[g["type"]] -= 1
                chosen.append(i)
        if not chosen:
            return None
        k = len(rec["shown"])
        mult: dict[int, int] = defaultdict(int)
        for i in chosen:
            mult[rec["truths"][i]["truth"]] += 1
        rng = np.random.default_rng(_seed(cfg, self.task, rec["index"], 2))
        order: list[int | None] = [None] * k
        for cand in sorted(mult, key=lambda c: (-mult[c], c)):
            free = [p for p in range(k) if order[p] is None]
            low = min(self.positions[p] for p in free)
            best = [p for p in free if self.positions[p] == low]
            pos = best[int(rng.integers(len(best)))]
            order[pos] = cand
            self.positions[pos] += mult[cand]
        others = [c for c in range(k) if c not in mult]
        rng.shuffle(others)
        it = iter(others)
        return [c if c is not None else next(it) for c in order], chosen


# ------------------------------------------------------------------ build

def _fingerprint(cfg: DatasetConfig) -> dict:
    d = cfg.to_dict()
    ann = cfg.annotations_path()
    if ann is not None:
        d["annotations"] = str(ann.resolve())
    return d


def _same_build(stored: dict, fp: dict) -> bool:
    """Whether a stored config builds the same problems and images: every field but
    ``annotations``, which only changes the assembled manifest (re-done on every build)."""
    strip = lambda d: {k: v for k, v in d.items() if k != "annotations"}  # noqa: E731
    return isinstance(stored, dict) and strip(stored) == strip(fp)


def stored_config(dataset_dir: str | Path) -> DatasetConfig | None:
    """The config a dataset directory was built from (its ``config.json``), or None."""
    stored = _read_json(Path(dataset_dir) / "config.json")
    return DatasetConfig.from_dict(stored) if isinstance(stored, dict) else None


def annotations_file(dataset_dir: str | Path) -> Path:
    """The human-annotations file the builder imports for ``dataset_dir``: the file its config
    names (stored resolved in ``config.json``), else ``<dataset_dir>/annotations.jsonl``."""
    stored = _read_json(Path(dataset_dir) / "config.json")
    if isinstance(stored, dict) and isinstance(stored.get("annotations"), str):
        return Path(stored["annotations"])
    return Path(dataset_dir) / ANNOTATIONS


def instruction_key(instruction: str) -> str:
    """An instruction as annotations are matched: case and runs of whitespace ignored."""
    return " ".join(instruction.split()).lower()


def human_item_id(key: str, instruction: str) -> str:
    """The id of a human item (an annotation with a new instruction): stable under edits and
    reordering of the annotations file, so eval records keep pointing at the same item."""
    import hashlib

    digest = hashlib.sha1(instruction_key(instruction).encode()).hexdigest()[:8]
    return f"{key}_h{digest}"


def _read_json(path: Path) -> Any | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # absent, or a torn write from a killed build of an older version: redo


def build(config: Any = None, out_dir: str | Path = "dataset", executor: str = "process",
          workers: int | None = None, progress: bool = True) -> Path:
    """Builds (or finishes building) the dataset ``config`` (a :class:`DatasetConfig`, a dict, a
    JSON file path, or None for the default) in ``out_dir``; returns the manifest path."""
    cfg = _as_config(config)
    if executor not in ("process", "serial", "ray"):
        raise VlmplanError(f"unknown executor '{executor}'; use process, serial or ray")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise VlmplanError(f"workers must be a positive integer, got {workers!r}")
    workers = workers or (os.cpu_count() or 1)
    out = Path(out_dir)
    human = []
    ann_path = cfg.annotations_path() or (out / ANNOTATIONS)
    if cfg.annotations_path() is not None or ann_path.is_file():
        from .annotate import load_human_annotations
        human = load_human_annotations(ann_path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise VlmplanError(f"cannot create the output directory {out}: {e.strerror}") from None
    fp = _fingerprint(cfg)
    stored = _read_json(out / "config.json")
    if stored is not None and not _same_build(stored, fp):
        raise VlmplanError(f"{out} holds a dataset built from another config; use a new --out directory "
                           f"(or delete {out})")
    if stored != fp:
        _atomic_write(out / "config.json", fp)
    cfg_dict = cfg.to_dict()
    cfg_dict["annotations"] = None  # workers never read the annotations
    streams = [_Stream(cfg, t) for t in TASKS]
    times = dict.fromkeys(STAGES, 0.0)
    counts = {"planned": 0, "rendered": 0, "reused_plans": 0, "reused_renders": 0}
    total = sum(sum(cfg.quota(t).values()) for t in TASKS)
    bar = _Progress(total, progress)
    t_start = time.perf_counter()
    ex = _Executor(executor, workers)
    window = max(2, 2 * workers)
    pending: dict[Any, tuple[str, _Stream]] = {}
    ok = False
    try:
        while True:
            # 1. select in stream order; submit renders
            for s in streams:
                while s.active and s.next_select in s.plans:
                    rec = s.plans.pop(s.next_select)
                    s.next_select += 1
                    sel = s.select(cfg, rec)
                    if sel is not None:
                        order, chosen = sel
                        s.selected.append(rec["key"])
                        done = _read_json(out / "records" / "items" / f"{rec['key']}.json")
                        if done is not None and done.get("order") == order and done.get("chosen") == chosen:
                            counts["reused_renders"] += 1
                            bar.update(len(chosen))
                        else:
                            pending[ex.submit(render_task, cfg_dict, rec, order, chosen, str(out))] = ("render", s)
                    if s.filled:
                        s.active = False
                    elif s.next_select >= cfg.max_problems:
                        raise VlmplanError(
                            f"{s.task}: quotas not met after max_problems={cfg.max_problems} problems "
                            f"(still missing {s.remaining}); raise 'max_problems' or lower 'quotas'")
            # 2. keep the plan window full
            n_plan = sum(1 for kind, _ in pending.values() if kind == "plan")
            progressed = False
            for s in streams:
                while s.active and n_plan < window and s.next_submit < cfg.max_problems:
                    j = s.next_submit
                    rec = _read_json(out / "records" / "plan" / f"{TASK_KEY[s.task]}_{j:04d}.json")
                    if rec is None and progressed:
                        break  # select the reused plans first: they may fill the quotas
                    s.next_submit += 1
                    if rec is not None:
                        s.plans[j] = rec
                        counts["reused_plans"] += 1
                        progressed = True
                    else:
                        pending[ex.submit(plan_task, cfg_dict, s.task, j, str(out))] = ("plan", s)
                        n_plan += 1
            if progressed:
                continue
            if not pending:
                break
            # 3. wait
            done, _ = ex.wait(list(pending))
            for h in done:
                kind, s = pending.pop(h)
                res = ex.result(h)
                for st, v in res["times"].items():
                    times[st] += v
                if kind == "plan":
                    counts["planned"] += 1
                    if s.active:
                        s.plans[res["index"]] = res["record"]
                else:
                    counts["rendered"] += 1
                    bar.update(res["n_items"])
        ok = True
    finally:
        ex.close(cancel=not ok)
        bar.close()
    manifest = _assemble(out, streams, human)
    wall = time.perf_counter() - t_start
    stats = {"wall_seconds": wall, "executor": executor, "workers": workers, "stage_seconds": times,
             "problems_with_items": {s.task: len(s.selected) for s in streams}, **counts}
    _atomic_write(out / "build_stats.json", stats)
    return manifest


def _assemble(out: Path, streams: list[_Stream], human: list) -> Path:
    rows: list[dict] = []
    by_pid: dict[str, list] = defaultdict(list)
    for h in human:
        by_pid[h.problem_id].append(h)
    seen_pids = set()
    for s in streams:
        for key in s.selected:
            rec = _read_json(out / "records" / "items" / f"{key}.json")
            if rec is None:
                raise VlmplanError(f"item record {key} is missing or unreadable; run the build again")
            items = rec["items"]
            if items and items[0]["problem_id"] in by_pid:
                items = _merge_human(items, by_pid[items[0]["problem_id"]], key)
                seen_pids.add(items[0]["problem_id"])
            rows += items
    unknown = sorted(set(by_pid) - seen_pids)
    if unknown:
        raise VlmplanError(f"annotations name problem id(s) not in the dataset: {unknown[:5]}")
    tmp = out / f".{MANIFEST}.tmp"
    with open(tmp, "w") as f:
        for r in rows:
            f.write(json.dumps(r, ensure_ascii=False, separators=(",", ":")) + "\n")
    os.replace(tmp, out / MANIFEST)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        pass
    else:
        tmp = out / ".manifest.parquet.tmp"
        pq.write_table(pa.Table.from_pylist(rows), tmp)
        os.replace(tmp, out / "manifest.parquet")
    return out / MANIFEST


def _merge_human(items: list[dict], annotations: list, key: str) -> list[dict]:
    items = [dict(i) for i in items]
    colours = items[0]["colours"]
    by_text = {instruction_key(i["instruction"]): i for i in items}
    latest: dict[str, Any] = {}
    for a in annotations:  # the same instruction annotated twice: the later line wins (first place kept)
        latest[instruction_key(a.instruction)] = a
    for a in latest.values():
        if a.colour not in colours:
            raise VlmplanError(f"annotation for {a.problem_id}: colour '{a.colour}' is not shown; colours are {colours}")
        pos = colours.index(a.colour)
        hit = by_text.get(instruction_key(a.instruction))
        if hit is not None:
            hit.update(truth_colour=a.colour, truth_position=pos, source="human")
            continue
        new = dict(items[0])
        new.update(id=human_item_id(key, a.instruction), preference_type="human", preference=None, instruction=a.instruction,
                   truth_colour=a.colour, truth_position=pos, scores=[], margin=None, source="human")
        items.append(new)
    return items


def load_manifest(path: str | Path) -> list[dict]:
    """The items of a manifest (``manifest.jsonl``, or the dataset directory)."""
    p = Path(path)
    if p.is_dir():
        p = p / MANIFEST
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise VlmplanError(f"cannot read manifest {p}: {e.strerror}") from None
    return [json.loads(line) for line in lines if line.strip()]


# ------------------------------------------------------------------ CLI

def _cmd_build(args: argparse.Namespace) -> int:
    try:
        config = args.config
        if config is None:  # re-running a built directory (e.g. to import annotations): its own config
            config = stored_config(args.out)
        manifest = build(config, args.out, executor=args.executor, workers=args.workers,
                         progress=not args.no_progress)
    except VlmplanError as e:
        print(f"vlmplan: error: {e}", file=sys.stderr)
        return 2
    stats = json.loads((Path(args.out) / "build_stats.json").read_text())
    print(f"wrote {manifest} ({len(load_manifest(manifest))} items) in {stats['wall_seconds']:.1f} s")
    return 0


def add_cli(subparsers: Any) -> None:
    """Registers ``dataset build --config FILE --out DIR [--executor] [--workers]``."""
    p = subparsers.add_parser("dataset", help="build the evaluation dataset (problems, images, instructions)")
    sub = p.add_subparsers(dest="dataset_command", required=True)
    b = sub.add_parser("build", help="build (or resume building) a dataset from a config")
    b.add_argument("--config", default=None, help="dataset config JSON (default: the config --out was built "
                   "from, else the built-in 558-item config)")
    b.add_argument("--out", required=True, help="output directory (re-run to resume)")
    b.add_argument("--executor", choices=("process", "serial", "ray"), default="process")
    b.add_argument("--workers", type=int, default=None, help="parallel workers (default: all cores)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_cmd_build)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vlmplan.dataset")
    add_cli(parser.add_subparsers(dest="command", required=True))
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] != ["dataset"]:
        argv = ["dataset"] + argv  # python -m vlmplan.dataset build ...
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
