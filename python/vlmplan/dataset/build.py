"""Building a dataset: the main process walks the task streams, keeps a window of plan tasks in
flight, selects items in stream order and submits render tasks (see :mod:`vlmplan.dataset`)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from ..errors import DatasetError, SettingsError
from ..problems import TASKS
from ..records import PlanRecord
from .config import DatasetConfig, as_config
from .executors import EXECUTORS, Executor, Progress
from .manifest import assemble
from .stream import Stream
from .tasks import STAGES, atomic_write, items_path, plan_path, plan_task, read_json, render_task

#: The annotations file a dataset directory imports when its config names none (written by
#: ``vlmplan serve``).
ANNOTATIONS = "annotations.jsonl"
CONFIG = "config.json"
BUILD_STATS = "build_stats.json"
#: Version of the records' layout: a directory written with another one is not resumed.
RECORDS_FORMAT = 5


def _fingerprint(cfg: DatasetConfig) -> dict:
    d = cfg.to_dict()
    ann = cfg.annotations_path()
    if ann is not None:
        d["annotations"] = str(ann.resolve())
    d["records_format"] = RECORDS_FORMAT
    return d


def _same_build(stored: Any, fp: dict) -> bool:
    """Whether a stored config builds the same problems and images: every field but
    ``annotations``, which only changes the assembled manifest (re-done on every build)."""
    strip = lambda d: {k: v for k, v in d.items() if k != "annotations"}  # noqa: E731
    return isinstance(stored, dict) and strip(stored) == strip(fp)


def stored_config(dataset_dir: str | Path) -> DatasetConfig | None:
    """The config a dataset directory was built from (its ``config.json``), or None."""
    stored = read_json(Path(dataset_dir) / CONFIG)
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


def build(
    config: Any = None,
    out_dir: str | Path = "dataset",
    executor: str = "process",
    workers: int | None = None,
    progress: bool = True,
) -> Path:
    """Builds (or finishes building) the dataset ``config`` (a :class:`DatasetConfig`, a dict, a
    JSON file path, or None for the default) in ``out_dir``; returns the manifest path."""
    cfg = as_config(config)
    if executor not in EXECUTORS:
        raise SettingsError(f"unknown executor '{executor}'; use one of {', '.join(EXECUTORS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SettingsError(f"workers must be a positive integer, got {workers!r}")
    workers = workers or (os.cpu_count() or 1)
    out = Path(out_dir)
    human = []
    ann_path = cfg.annotations_path() or (out / ANNOTATIONS)
    if cfg.annotations_path() is not None or ann_path.is_file():
        from ..annotate import load_human_annotations

        human = load_human_annotations(ann_path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test.{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise DatasetError(f"cannot write to the output directory {out}: {e.strerror}") from None
    fp = _fingerprint(cfg)
    stored = read_json(out / CONFIG)
    if stored is not None and not _same_build(stored, fp):
        hint = (
            ""
            if isinstance(stored, dict) and stored.get("records_format") == RECORDS_FORMAT
            else " or by another version of vlmplan"
        )
        raise DatasetError(
            f"{out} holds a dataset built from another config{hint}; use a new --out directory (or delete {out})"
        )
    if stored != fp:
        atomic_write(out / CONFIG, fp)
    cfg_dict = cfg.to_dict()
    cfg_dict["annotations"] = None  # workers never read the annotations
    streams = [Stream(cfg, t) for t in TASKS]
    times = dict.fromkeys(STAGES, 0.0)
    counts = {"planned": 0, "rendered": 0, "reused_plans": 0, "reused_renders": 0}
    rejections: dict[str, dict[str, int]] = {t: {} for t in TASKS}  # why preferences gave no item
    total = sum(sum(cfg.quota(t).values()) for t in TASKS)
    bar = Progress(total, progress)
    t_start = time.perf_counter()
    ex = Executor(executor, workers)
    window = max(2, 2 * workers)
    pending: dict[Any, tuple[str, Stream]] = {}
    ok = False
    try:
        while True:
            # 1. select in stream order; submit renders
            for s in streams:
                while s.active and s.next_select in s.plans:
                    rec = s.plans.pop(s.next_select)
                    s.next_select += 1
                    _count_rejections(rejections[s.task], rec)
                    sel = s.select(cfg, rec)
                    if sel is not None:
                        order, chosen = sel
                        s.selected.append(rec.key)
                        done = read_json(items_path(out, rec.key))
                        if done is not None and done.get("order") == order and done.get("chosen") == chosen:
                            counts["reused_renders"] += 1
                            bar.update(len(chosen))
                        else:
                            pending[ex.submit(render_task, cfg_dict, rec, order, chosen, str(out))] = ("render", s)
                    if s.filled:
                        s.active = False
                    elif s.next_select >= cfg.max_problems:
                        raise DatasetError(
                            f"{s.task}: quotas not met after max_problems={cfg.max_problems} problems "
                            f"(still missing {s.remaining}); raise 'max_problems' or lower 'quotas'"
                        )
            # 2. keep the plan window full
            n_plan = sum(1 for kind, _ in pending.values() if kind == "plan")
            progressed = False
            for s in streams:
                while s.active and n_plan < window and s.next_submit < cfg.max_problems:
                    j = s.next_submit
                    raw = read_json(plan_path(out, s.key(j)))
                    if raw is None and progressed:
                        break  # select the reused plans first: they may fill the quotas
                    s.next_submit += 1
                    if raw is not None:
                        s.plans[j] = PlanRecord.from_record(raw)
                        counts["reused_plans"] += 1
                        progressed = True
                    else:
                        pending[ex.submit(plan_task, cfg_dict, s.task, j, s.key(j), str(out))] = ("plan", s)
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
    manifest, n_items = assemble(out, [key for s in streams for key in s.selected], human)
    wall = time.perf_counter() - t_start
    stats = {
        "wall_seconds": wall,
        "executor": executor,
        "workers": workers,
        "stage_seconds": times,
        "problems_with_items": {s.task: len(s.selected) for s in streams},
        "items": n_items,
        **counts,
        "rejections": {t: dict(sorted(r.items(), key=lambda kv: -kv[1])) for t, r in rejections.items()},
    }
    atomic_write(out / BUILD_STATS, stats)
    return manifest
