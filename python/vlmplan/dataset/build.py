"""Building a dataset: the main process (the driver) walks the task streams, keeps a window of
plan tasks in flight, selects items in stream order and submits render tasks (see
:mod:`vlmplan.dataset`). Everything it reads and writes goes through a
:class:`~vlmplan.dataset.storage.Storage` (a local directory or an fsspec URL); the driver alone
writes ``config.json``, the manifest and ``build_stats.json``, and, unless the workers can reach
the storage themselves (``write_from="workers"``), every file the tasks return."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

from ..errors import DatasetError, SettingsError, StorageError
from ..problems import TASKS
from ..records import PlanRecord
from .config import DatasetConfig, as_config
from .executors import EXECUTORS, Executor, Progress
from .manifest import assemble
from .storage import Storage, open_storage
from .stream import Stream
from .tasks import STAGES, items_rel, plan_rel, plan_task, read_json, render_task

#: The annotations file a dataset directory imports when its config names none (written by
#: ``vlmplan serve``).
ANNOTATIONS = "annotations.jsonl"
CONFIG = "config.json"
BUILD_STATS = "build_stats.json"
#: Version of the records' layout: a directory written with another one is not resumed
#: (5: plan records carry objects_visible and were judged by the stricter rules; 6: the arm's
#: top-view check is strict and independent of the trails' order; 7: smooth ignores the trails'
#: ends, a goal over another object is the marked goal; 8: arm trails densified by the core's
#: rule, the length summed in coordinate order, which cuts some segments one piece finer; the
#: candidates changed too: the arm's BiRRT vertex reduction, the PRM's guides, PRM roadmaps seeded
#: with unsmoothed BiRRT paths, for both tasks; 9: a zigzag must weave across the chord without
#: doubling back, the arm's between must be the only crossing of the gap seen from above, and a
#: home's curved trail turns at most 40 degrees at once and swings out clearly wider than any other;
#: 10: the legend keeps off the tagged objects, which moves it, and so the measured shares, in
#: some images; 11: no zigzag item when a trail that steps back weaves about as much).
RECORDS_FORMAT = 11
#: Who writes the tasks' files: the workers themselves, or the driver from what they return.
WRITE_FROM = ("workers", "driver")


def _fingerprint(cfg: DatasetConfig) -> dict:
    d = cfg.to_dict()
    ann = cfg.annotations_path()
    if ann is not None:
        d["annotations"] = str(ann.resolve())
    d["records_format"] = RECORDS_FORMAT
    return d


#: Config fields that change no problem, image or record: ``annotations`` only changes the
#: assembled manifest (re-done on every build), ``max_problems`` only how far a build may go.
RESUMABLE_CHANGES = ("annotations", "max_problems")


def _same_build(stored: Any, fp: dict) -> bool:
    """Whether a stored config builds the same problems and images: every field but
    :data:`RESUMABLE_CHANGES`."""
    strip = lambda d: {k: v for k, v in d.items() if k not in RESUMABLE_CHANGES}  # noqa: E731
    return isinstance(stored, dict) and strip(stored) == strip(fp)


def stored_config(dataset_dir: str | Path) -> DatasetConfig | None:
    """The config a dataset directory (or storage URL) was built from (its ``config.json``), or
    None."""
    stored = open_storage(str(dataset_dir)).read_json(CONFIG)
    if not isinstance(stored, dict):
        return None
    return DatasetConfig.from_dict({k: v for k, v in stored.items() if k != "records_format"})


def annotations_file(dataset_dir: str | Path) -> Path:
    """The human-annotations file the builder imports for ``dataset_dir``: the file its config
    names (stored resolved in ``config.json``), else ``<dataset_dir>/annotations.jsonl``."""
    stored = read_json(Path(dataset_dir) / CONFIG)
    if isinstance(stored, dict) and isinstance(stored.get("annotations"), str):
        return Path(stored["annotations"])
    return Path(dataset_dir) / ANNOTATIONS


def _count_rejections(counter: dict[str, int], rec: PlanRecord) -> None:
    """Adds a considered problem's rejected preferences to ``counter``, by kind of reason (the
    text before its first colon: moot, tie, hidden, ...) and preference; a problem that gave no
    candidates counts under its status."""
    if not rec.ok:
        key = f"problem: {rec.status}"
        counter[key] = counter.get(key, 0) + 1
        return
    for pref, reason in rec.rejected:
        key = f"{reason.split(':')[0]} ({pref.split('(')[0]})"
        counter[key] = counter.get(key, 0) + 1


def _human_annotations(cfg: DatasetConfig, storage: Storage) -> list:
    """The annotations a build merges: the config's file, else the storage's ``annotations.jsonl``."""
    from ..annotate import load_human_annotations

    if cfg.annotations_path() is not None:
        return load_human_annotations(cfg.annotations_path())  # type: ignore[arg-type]
    if storage.local is not None:
        p = storage.local / ANNOTATIONS
        return load_human_annotations(p) if p.is_file() else []
    data = storage.read_bytes(ANNOTATIONS)
    if data is None:
        return []
    with tempfile.TemporaryDirectory() as tmp:  # the reader takes a file
        p = Path(tmp) / ANNOTATIONS
        p.write_bytes(data)
        return load_human_annotations(p)


def resolve_write_from(write_from: str | None, executor: str, storage: Storage) -> str:
    """Who writes the tasks' files (:data:`WRITE_FROM`). By default the workers, except that Ray
    workers on a local path return their files to the driver (a cluster's other machines do not
    share the driver's disk); a ``memory://`` storage is only the driver's."""
    if write_from is not None and write_from not in WRITE_FROM:
        raise SettingsError(f"write_from must be one of {', '.join(WRITE_FROM)}, got {write_from!r}")
    if storage.process_local:
        if write_from == "workers":
            raise StorageError(
                f"{storage}: only this process can reach {storage.protocol}:// storage; use write_from='driver'"
            )
        return "driver"
    if write_from is not None:
        return write_from
    if executor == "ray" and storage.local is not None:
        return "driver"
    return "workers"


def build(
    config: Any = None,
    out_dir: str | Path | Storage = "dataset",
    executor: str = "process",
    workers: int | None = None,
    progress: bool = True,
    *,
    ray_address: str | None = None,
    write_from: str | None = None,
) -> Any:
    """Builds (or finishes building) the dataset ``config`` (a :class:`DatasetConfig`, a dict, a
    JSON file path, or None for the default) in ``out_dir`` — a local directory or an fsspec URL
    (``s3://bucket/ds``, ``memory://ds``, ...); returns the manifest's path (a :class:`Path` for a
    local directory, else its URL).

    ``executor``: ``process`` (a pool of ``workers`` processes), ``serial`` or ``ray``
    (``ray_address``, else ``RAY_ADDRESS``, names an existing cluster; otherwise a local Ray
    instance of ``workers`` CPUs on 127.0.0.1). ``write_from``: ``"workers"`` (each task writes
    its files to the storage itself) or ``"driver"`` (tasks return their files through the
    executor and this process writes them); default: see :func:`resolve_write_from`."""
    cfg = as_config(config)
    if executor not in EXECUTORS:
        raise SettingsError(f"unknown executor '{executor}'; use one of {', '.join(EXECUTORS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SettingsError(f"workers must be a positive integer, got {workers!r}")
    if ray_address is not None and executor != "ray":
        raise SettingsError(f"a Ray address is for executor 'ray', not '{executor}'")
    storage = out_dir if isinstance(out_dir, Storage) else Storage(str(out_dir))
    mode = resolve_write_from(write_from, executor, storage)
    human = _human_annotations(cfg, storage)
    storage.check_writable()
    fp = _fingerprint(cfg)
    stored = storage.read_json(CONFIG)
    if stored is not None and not _same_build(stored, fp):
        hint = (
            ""
            if isinstance(stored, dict) and stored.get("records_format") == RECORDS_FORMAT
            else " or by another version of vlmplan"
        )
        raise DatasetError(
            f"{storage} holds a dataset built from another config{hint}; "
            f"use a new --out directory (or delete {storage})"
        )
    if stored != fp:
        storage.write_json(CONFIG, fp)
    cfg_dict = cfg.to_dict()
    cfg_dict["annotations"] = None  # workers never read the annotations
    sink = storage.spec() if mode == "workers" else None
    streams = [Stream(cfg, t) for t in TASKS]
    times = dict.fromkeys(STAGES, 0.0)
    counts = {"planned": 0, "rendered": 0, "reused_plans": 0, "reused_renders": 0}
    rejections: dict[str, dict[str, int]] = {t: {} for t in TASKS}  # why preferences gave no item
    nodes: dict[str, int] = {}  # tasks per Ray node
    driver_write = 0.0
    total = sum(sum(cfg.quota(t).values()) for t in TASKS)
    t_start = time.perf_counter()
    ex = Executor(executor, workers or (os.cpu_count() or 1), ray_address=ray_address, explicit_workers=workers)
    workers = ex.workers
    bar = Progress(total, progress)
    window = max(2, 2 * workers)
    pending: dict[Any, tuple[str, Stream]] = {}
    ok = False
    try:
        while True:
            # 1. select in stream order; submit renders
            for s in streams:
                while s.active and s.next_select in s.plans:
                    rec = s.plans.pop(s.next_select)
                    backgrounds = s.backgrounds.pop(s.next_select, None)
                    s.next_select += 1
                    _count_rejections(rejections[s.task], rec)
                    sel = s.select(cfg, rec)
                    if sel is not None:
                        order, chosen = sel
                        s.selected.append(rec.key)
                        done = storage.read_json(items_rel(rec.key))
                        if done is not None and done.get("order") == order and done.get("chosen") == chosen:
                            counts["reused_renders"] += 1
                            bar.update(len(chosen))
                        else:
                            pending[ex.submit(render_task, cfg_dict, rec, order, chosen, sink, backgrounds)] = (
                                "render",
                                s,
                            )
                    stuck = s.unsolvable()
                    if s.filled:
                        s.active = False
                    elif stuck is not None:
                        raise DatasetError(stuck)
                    elif s.next_select >= cfg.max_problems:
                        raise DatasetError(
                            f"{s.task}: quotas not met after max_problems={cfg.max_problems} problems "
                            f"(still missing {s.remaining}); raise 'max_problems' (--max-problems N resumes the "
                            "build) or lower 'quotas'"
                        )
            # 2. keep the plan window full
            n_plan = sum(1 for kind, _ in pending.values() if kind == "plan")
            progressed = False
            for s in streams:
                while s.active and n_plan < window and s.next_submit < cfg.max_problems:
                    j = s.next_submit
                    if not s.can_submit(j):
                        break  # its closed quotas are not known yet: select first
                    raw = storage.read_json(plan_rel(s.key(j)))
                    if raw is None and progressed:
                        break  # select the reused plans first: they may fill the quotas
                    s.next_submit += 1
                    if raw is not None:
                        s.plans[j] = PlanRecord.from_record(raw)
                        counts["reused_plans"] += 1
                        progressed = True
                    else:
                        args = (cfg_dict, s.task, j, s.key(j), sink, s.closed_before(j))
                        pending[ex.submit(plan_task, *args)] = ("plan", s)
                        n_plan += 1
            if progressed:
                continue
            if not pending:
                break
            # 3. wait
            done_handles, _ = ex.wait(list(pending))
            for h in done_handles:
                kind, s = pending.pop(h)
                res = ex.result(h)
                if "files" in res:  # returned to the driver: written here, in their order
                    t0 = time.perf_counter()
                    storage.write_all(res.pop("files"))
                    driver_write += time.perf_counter() - t0
                if "node" in res:
                    nodes[res["node"]] = nodes.get(res["node"], 0) + 1
                for st, v in res["times"].items():
                    times[st] += v
                if kind == "plan":
                    counts["planned"] += 1
                    bar.planned(counts["planned"])
                    if s.active:
                        s.plans[res["index"]] = res["record"]
                        if "backgrounds" in res:
                            s.backgrounds[res["index"]] = res["backgrounds"]
                else:
                    counts["rendered"] += 1
                    bar.update(res["n_items"])
        ok = True
    finally:
        ex.close(cancel=not ok, pending=list(pending))
        bar.close()
    manifest, n_items = assemble(storage, [key for s in streams for key in s.selected], human)
    wall = time.perf_counter() - t_start
    stats = {
        "wall_seconds": wall,
        "executor": executor,
        "workers": workers,
        "write_from": mode,
        "stage_cpu_seconds": times,
        "driver_write_seconds": driver_write,
        "problems_with_items": {s.task: len(s.selected) for s in streams},
        "items": n_items,
        **counts,
        "rejections": {t: dict(sorted(r.items(), key=lambda kv: -kv[1])) for t, r in rejections.items()},
    }
    if nodes:
        stats["ray_nodes"] = dict(sorted(nodes.items()))
    storage.write_json(BUILD_STATS, stats)
    return manifest
