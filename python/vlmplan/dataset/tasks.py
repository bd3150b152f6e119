"""The unit of work of a build — one problem, in two steps, each a task of the executor:

1. :func:`plan_task`: ``sample`` ``n_candidates`` paths (``threads=1``), ``cluster`` them into
   ``k`` shown candidates, judge every preference, choose how they are shown (only when some
   preference was accepted: a problem no rule can ask about is never rendered), ``annotate`` them
   → ``records/plan/<key>.json`` (:class:`PlanRecord`);
2. :func:`render_task`: with the colour order chosen for the problem, render every layout, encode
   the PNGs under ``images/<key>/`` and the geometry, then ``records/items/<key>.json`` (the
   problem's items).

A task's files are written by :class:`~vlmplan.dataset.storage.Storage`, each atomically, PNGs
before the record that names them, so a killed build leaves either a whole record or none. Who
writes them is the ``sink`` argument: a storage spec (a local path or a URL the worker can reach)
and the worker writes them itself; None and the task returns them (``result["files"]``, a list of
``(relative path, bytes)`` in writing order) for the driver to write — how Ray workers on other
machines deliver their output through the object store. Tasks run in worker processes (or Ray
workers): they take and return picklable values, and a worker exits when the build that started
it dies.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..problems import problem_from_dict, problem_to_dict
from ..records import GroundTruth, ImageSet, Item, PlanRecord, ShownCandidate
from .config import DatasetConfig
from .variants import make_problem, stream_seed

#: The stages whose CPU time ``build_stats.json`` reports (summed over workers): ``plan`` =
#: sample, ``cluster``, ``judge`` = every preference rule on the drawn trails, ``showing`` = tags,
#: draw order, cameras and visibility (:mod:`.showing`), ``annotate`` = instructions, ``render``
#: = renderer set-up and every layout, ``write`` = PNG/geometry encoding and records.
STAGES = ("plan", "cluster", "judge", "showing", "annotate", "render", "write")
#: What the stage timers read: the worker's CPU time (a task runs on one thread), so the figures
#: mean the same on a busy machine.
clock = time.process_time
#: Seconds between a worker's checks that the build that started it is still alive.
PARENT_CHECK_S = 1.0

_WORKER_READY = False
#: The thread-pool variables a worker sets to 1 (the executor provides the parallelism).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _exit_with_parent(parent: int) -> None:
    """Makes this worker exit when process ``parent`` dies (a SIGKILLed build must not leave
    workers writing records): Linux's parent-death signal where available, and a watcher thread."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    if os.getppid() != parent:  # died before the signal was set
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_CHECK_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="vlmplan-parent-watch", daemon=True).start()


def init_worker(parent: int | None = None) -> None:
    """Once per worker process: one thread for numpy/sklearn (the executor provides the
    parallelism), and an exit when ``parent`` (the build's process id) dies."""
    global _WORKER_READY
    if _WORKER_READY:
        return
    # limits set before a thread pool's library loads bind it from the start; threadpoolctl only
    # reaches the libraries already loaded, so scikit-learn (its OpenMP runtime, scipy's BLAS) is
    # imported first: unlimited, K-means on 50 trails spun a second OpenMP thread per worker
    # (2x the CPU time of the cluster stage, and a core taken from the other worker)
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    try:
        import sklearn.cluster  # noqa: F401
        import threadpoolctl

        threadpoolctl.threadpool_limits(1)
    except Exception:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass
    if parent is not None and parent != os.getpid():
        _exit_with_parent(parent)
    _WORKER_READY = True


def plan_rel(key: str) -> str:
    """Where a problem's plan record goes, relative to the dataset root."""
    return f"records/plan/{key}.json"


def items_rel(key: str) -> str:
    """Where a problem's item record goes, relative to the dataset root."""
    return f"records/items/{key}.json"


def json_bytes(data: Any) -> bytes:
    """``data`` as the compact JSON every record is written as."""
    return json.dumps(data, separators=(",", ":")).encode()


_STORAGES: dict[str, Any] = {}


def _deliver(result: dict, files: list[tuple[str, bytes]], sink: str | None) -> dict:
    """Writes a task's ``files`` to the storage ``sink`` names, or returns them in ``result``."""
    if sink is None:
        result["files"] = files
        return result
    from .storage import open_storage

    storage = _STORAGES.get(sink)
    if storage is None:
        storage = _STORAGES[sink] = open_storage(sink)
    t0 = clock()
    storage.write_all(files)
    result["times"]["write"] += clock() - t0
    return result


def atomic_write(path: Path, data: Any) -> None:
    """``data`` as compact JSON at ``path``: a temporary file, fsync, then ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, separators=(",", ":"))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_json(path: Path) -> Any | None:
    """A JSON file's content, or None when it is absent or torn (a killed build of an older
    version): the caller redoes it."""
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def plan_path(out: Path, key: str) -> Path:
    return out / plan_rel(key)


def items_path(out: Path, key: str) -> Path:
    return out / items_rel(key)


def plan_task(cfg_dict: dict, task: str, j: int, key: str, sink: str | None, closed: tuple[str, ...] = ()) -> dict:
    """Step 1 of a problem: plan, cluster, judge every preference, choose how the candidates are
    shown (:mod:`.showing`), annotate; ``records/plan/<key>.json`` (see the module docs for
    ``sink``). ``closed``: the preference types whose quota earlier problems of the stream filled
    (:meth:`.stream.Stream.closed_before`): when every accepted preference is of one of them, the
    problem can give no item and is not shown (its accepted preferences are rejected as
    ``closed``)."""
    init_worker()
    from ..annotate import annotate, judge_all
    from ..cluster import cluster
    from ..planning import sample
    from .showing import camera_to_dict, hidden_reason, plan_showing

    cfg = DatasetConfig.from_dict(cfg_dict)
    times = dict.fromkeys(STAGES, 0.0)
    t0 = clock()
    pid, problem = make_problem(cfg, task, j)
    base = pid.split("@")[0]
    showing = None
    if problem is None:
        rec = PlanRecord(key, task, j, pid, base, "no collision-free jitter")
    else:
        seed = stream_seed(cfg, task, j, 0)
        cands = sample(problem, n=cfg.n_candidates, seed=seed, threads=1)
        t1 = clock()
        times["plan"] = t1 - t0
        where: dict[str, Any] = dict(
            scene=problem.scene.name,
            start=tuple(problem.start),
            goal=tuple(problem.goal),
            problem=problem_to_dict(problem),
        )
        if len(cands) < cfg.k:
            rec = PlanRecord(key, task, j, pid, base, f"only {len(cands)} candidates", **where)
        else:
            shown = cluster(cands, k=cfg.k, seed=seed)
            t2 = clock()
            times["cluster"] = t2 - t1
            judged = judge_all(problem, shown.candidates)
            t3 = clock()
            times["judge"] = t3 - t2
            rejected = [(pref.describe(), jd.reason) for pref, jd in judged if jd.truth is None]
            # how the candidates would be shown: only worth deciding (a renderer, cameras, the
            # trails' visibility) when some preference was accepted and an item may come of it
            if any(jd.truth is not None and pref.type not in closed for pref, jd in judged):
                showing = plan_showing(
                    problem,
                    shown.candidates,
                    judged,
                    layouts=cfg.layouts,
                    size=(cfg.width, cfg.height),
                    tag_mode=cfg.tags,
                    seed=stream_seed(cfg, task, j, 3),
                )
            t4 = clock()
            times["showing"] = t4 - t3
            kept = []
            for pref, jd in judged:
                if jd.truth is None:
                    continue
                if showing is None:  # every accepted preference's quota is filled
                    rejected.append((pref.describe(), f"closed: the {pref.type} quota was filled by earlier problems"))
                    continue
                named = [str(problem.scene.object(o).id) for o in pref.objects]
                why = hidden_reason(jd, showing, cfg.min_visible["truth"], cfg.min_visible["rival"], named)
                if why is None:
                    kept.append((pref, jd))
                else:
                    rejected.append((pref.describe(), why))
            # kept in judged order: annotate sees the accepted, visible preferences as before
            truths = annotate(problem, shown.candidates, seed=seed, judged=kept) if kept else []
            times["annotate"] = clock() - t4
            rec = PlanRecord(
                key,
                task,
                j,
                pid,
                base,
                "ok",
                **where,
                seed=seed,
                shown=tuple(
                    ShownCandidate(c.index, c.planner, c.cost_name, c.seed, c.length, c.planner_cost, n)
                    for c, n in zip(shown.candidates, shown.sizes)
                ),
                paths=tuple(c.path for c in shown.candidates),
                truths=tuple(
                    GroundTruth(g.type, g.preference.describe(), g.instruction, g.truth, g.scores, g.margin)
                    for g in truths
                ),
                draw_order=showing.order if showing else (),
                tags=showing.tags if showing else (),
                cameras={lay: camera_to_dict(cam) for lay, cam in showing.cameras.items()} if showing else {},
                visibility=showing.visibility if showing else {},
                objects_visible=showing.objects if showing else {},
                rejected=tuple(rejected),
            )
    t5 = clock()
    files = [(plan_rel(key), json_bytes(rec.to_record()))]
    times["write"] += clock() - t5
    result: dict[str, Any] = {"kind": "plan", "task": task, "index": j, "record": rec, "times": times}
    if rec.truths and showing is not None:  # the render step may draw on them (never stored)
        result["backgrounds"] = showing.backgrounds
    return _deliver(result, files, sink)


def render_task(
    cfg_dict: dict,
    rec: PlanRecord,
    order: list[int],
    chosen: list[int],
    sink: str | None,
    backgrounds: dict[str, Any] | None = None,
) -> dict:
    """Step 2 of a problem: render its layouts in colour ``order`` (the plan record's draw order,
    tags and cameras), encode the PNGs, the image set's geometry (``geometry.npz``) and
    ``records/items/<key>.json`` (the items ``chosen``: indices into the plan record's truths);
    see the module docs for ``sink``. ``backgrounds``: the scene renders the plan step measured on
    (layout -> frame, its result's ``"backgrounds"``), drawn on instead of rendered again; without
    them (a resumed build) they are rendered, to the same pixels."""
    init_worker()
    from ..planning import Candidate
    from ..render import encode_images, shared_renderer
    from .showing import camera_from_dict

    cfg = DatasetConfig.from_dict(cfg_dict)
    times = dict.fromkeys(STAGES, 0.0)
    img_dir = f"images/{rec.key}"
    problem = problem_from_dict(rec.problem)
    cands = [Candidate.from_path(problem, rec.paths[i], index=rec.shown[i].run) for i in order]
    # the z-order in colour positions: the plan's draw order (plan indices, bottom first)
    z = [order.index(i) for i in rec.draw_order] if rec.draw_order else None
    cams = {lay: camera_from_dict(d) for lay, d in rec.cameras.items()}
    settings = cfg.image_settings()
    t0 = clock()
    files: list[tuple[str, bytes]] = []
    names: dict[str, Any] = {}
    visibility: dict[str, tuple[float, ...]] = {}
    encode = 0.0
    with shared_renderer(problem) as r:
        for lay, frame in (backgrounds or {}).items():
            if lay in cams:
                r.adopt_background(cams[lay], frame)
        colours = tuple(name for name, _ in r.trail_colors(len(cands)))
        for lay in cfg.layouts:
            size: dict[str, Any] = {} if lay in cams or lay == "multi" and "single" in cams else settings.size_of(lay)
            cam = cams.get("single" if lay == "multi" else lay)
            if lay == "multi":  # the multi images' visibility is never used: drawn, not measured
                imgs, vis = r.render(cands, lay, camera=cam, tags=rec.tags, **size), None
            else:
                imgs, vis = r.render_and_measure(cands, lay, camera=cam, order=z, tags=rec.tags, **size)
            if vis is not None:
                visibility[lay] = tuple(vis[0])
            t1 = clock()
            encoded = encode_images(imgs, prefix=lay)
            encode += clock() - t1
            written = [f"{img_dir}/{name}" for name, _ in encoded]
            files += [(f"{img_dir}/{name}", data) for name, data in encoded]
            names[lay] = tuple(written) if lay == "multi" else written[0]
            del imgs
    images = ImageSet(**names)
    t2 = clock()
    times["render"] = t2 - t0 - encode  # renderer set-up (PyBullet world) included
    times["write"] += encode
    geometry = f"{img_dir}/geometry.npz"
    arrays: dict[str, np.ndarray] = {}
    for pos, c in enumerate(cands):
        arrays[f"path_{pos}"] = c.path
        arrays[f"trail_{pos}"] = np.asarray(c.trail)
    files.append((geometry, npz_bytes(arrays)))
    shown = tuple(rec.shown[i] for i in order)
    pos_of = {shown_i: pos for pos, shown_i in enumerate(order)}
    items = []
    for n, ti in enumerate(chosen):
        g = rec.truths[ti]
        pos = pos_of[g.truth]
        items.append(
            Item(
                id=f"{rec.key}_{n}",
                problem_id=rec.problem_id,
                problem_key=rec.key,
                scene=str(rec.scene),
                task=rec.task,
                start=rec.start,
                goal=rec.goal,
                preference_type=g.type,
                preference=g.preference,
                instruction=g.instruction,
                truth_colour=colours[pos],
                truth_position=pos,
                colours=colours,
                images=images,
                candidates=shown,
                scores=tuple(g.scores[i] for i in order),
                margin=g.margin,
                source="auto",
                geometry=geometry,
                visibility=visibility,
                tags=rec.tags,
            )
        )
    record = {"key": rec.key, "order": order, "chosen": chosen, "items": [i.to_record() for i in items]}
    files.append((items_rel(rec.key), json_bytes(record)))  # last: it names the files before it
    times["write"] += clock() - t2
    result = {"kind": "render", "task": rec.task, "index": rec.index, "n_items": len(items), "times": times}
    return _deliver(result, files, sink)


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """``arrays`` as an uncompressed .npz; the same arrays give the same bytes (no time stamps)."""
    import io
    import zipfile

    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            zf.writestr(info, buf.getvalue())
    return out.getvalue()
