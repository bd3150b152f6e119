"""The viewer's data: a dataset (:class:`vlmplan.Dataset`), its eval runs and its annotations
file, re-read when they change; filters, per-run figures, and saving annotations atomically."""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import os
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..dataset import Dataset, instruction_key
from ..errors import DatasetError, RecordsError, ViewerError, VlmplanError
from ..records import EvalRecord, Item, RunManifest, scan_eval_run
from ..report import accuracy, label_runs

#: Items per page of the list.
PAGE_SIZE = 50
MAX_INSTRUCTION = 2000
MAX_ANNOTATOR = 100
#: Outcome filter values and their meaning for one run's record of an item.
OUTCOMES: dict[str, Callable[[EvalRecord | None], bool]] = {
    "correct": lambda r: r is not None and r.answered and r.correct,
    "wrong": lambda r: r is not None and r.answered and not r.correct,
    "hallucination": lambda r: r is not None and r.hallucination,
    "parse_failure": lambda r: r is not None and r.parse_failure,
    "error": lambda r: r is not None and not r.answered,
    "missing": lambda r: r is None,
}
#: Item filters read from the query string: name -> item field (None: handled specially).
ITEM_FILTERS = {"task": "task", "type": "preference_type", "scene": "scene", "source": "source"}
FILTER_KEYS = (*ITEM_FILTERS, "run", "method", "outcome", "q")


def field_of(item: Item, name: str) -> str:
    """An item's value of a filtered field as the filter menus show it."""
    v = getattr(item, name)
    return "auto" if v is None and name == "source" else str(v)


# ------------------------------------------------------------------ data


@dataclass
class Run:
    label: str
    model: str
    method: str
    run_id: str | None = None
    files: list[str] = field(default_factory=list)
    records: dict[str, EvalRecord] = field(default_factory=dict)
    unmatched: int = 0
    skipped_lines: int = 0
    stale: int = 0  # records graded against another truth than the manifest's (re-graded here)


def _looks_like_records(path: Path) -> bool:
    """Whether a .jsonl file's first line is a run manifest or an eval record (used to find runs
    by themselves)."""
    try:
        with open(path) as fh:
            for line in fh:
                if line.strip():
                    first = json.loads(line)
                    return RunManifest.is_manifest(first) or EvalRecord.is_record(first)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return False
    return False


def _stamp(paths: Iterable[Path]) -> tuple:
    out: list[tuple[str, int | None, int | None]] = []
    for p in paths:
        try:
            st = p.stat()
            out.append((str(p), st.st_mtime_ns, st.st_size))
        except OSError:
            out.append((str(p), None, None))
    return tuple(out)


class ViewerData:
    """A dataset directory, its eval runs and its annotations file, re-read when they change."""

    def __init__(
        self, dataset_dir: str | Path, runs: Sequence[str | Path] = (), annotations: str | Path | None = None
    ) -> None:
        try:
            self.dataset = Dataset(Path(dataset_dir).resolve())
        except DatasetError as e:
            raise ViewerError(str(e)) from None
        self.root = self.dataset.root
        self.manifest_path = self.dataset.manifest_path
        self.annotations_path = (
            Path(annotations).resolve() if annotations is not None else self.dataset.annotations_file
        )
        if self.annotations_path.suffix.lower() not in (".jsonl", ".csv"):
            raise ViewerError(f"annotations file {self.annotations_path} must be .jsonl or .csv")
        self.explicit_runs = [Path(p).resolve() for p in runs]
        for p in self.explicit_runs:
            if not p.is_file():
                raise ViewerError(f"runs file {p} does not exist")
        self.lock = threading.RLock()
        self._stamp: tuple | None = None
        self.items: list[Item] = []
        self.by_id: dict[str, Item] = {}
        self.runs: dict[str, Run] = {}
        self.file_stats: dict[str, tuple[int, int]] = {}
        self._sniffed: dict[Path, tuple[tuple, bool]] = {}  # path -> (its stamp, is eval records)
        self.annotations: list[dict] = []
        self.flags: dict[str, list[str]] = {}  # item id -> failed audit checks (vlmplan dataset audit)
        self.annotation_error: str | None = None
        self.builder_annotations = self.dataset.annotations_file.resolve()
        self.refresh()
        for p in self.explicit_runs:
            n, skipped = self.file_stats.get(str(p), (0, 0))
            if n == 0 and skipped > 0:  # an empty file is a run that has not written yet
                raise ViewerError(f"runs file {p} holds no eval records (written by `vlmplan eval`)")

    # -- loading
    def _run_files(self) -> list[Path]:
        found = list(self.explicit_runs)
        for d in (self.root, self.root / "runs"):
            if d.is_dir():
                for p in sorted(d.glob("*.jsonl")):
                    p = p.resolve()
                    if p in found or p == self.manifest_path or p == self.annotations_path:
                        continue
                    # sniffed once per version of the file, not on every request
                    key = _stamp([p])
                    if self._sniffed.get(p, (None, False))[0] != key:
                        self._sniffed[p] = (key, _looks_like_records(p))
                    if self._sniffed[p][1]:
                        found.append(p)
        return found

    def refresh(self) -> None:
        """Re-reads whatever changed since the last call (cheap when nothing did)."""
        with self.lock:
            files = self._run_files()
            stamp = _stamp([self.manifest_path, self.annotations_path, self.root / "audit" / "audit.jsonl", *files])
            if stamp == self._stamp:
                return
            self.dataset.reload()
            self.items = list(self.dataset)
            self.by_id = {i.id: i for i in self.items}
            runs: dict[tuple, Run] = {}
            configs: dict[str, dict] = {}
            self.file_stats = {}
            for p in files:
                try:
                    found, rows, skipped = scan_eval_run(p)
                except RecordsError as e:
                    raise ViewerError(f"cannot read runs file {p}: {e}") from None
                for rid, m in found.items():
                    configs.setdefault(rid, m.config)
                self.file_stats[str(p)] = (len(rows), skipped)
                for rec in rows:
                    key = (rec.label, rec.run_id)  # one run: one configuration (report.label_runs)
                    run = runs.setdefault(key, Run(rec.label, rec.model, rec.method, rec.run_id))
                    if str(p) not in run.files:
                        run.files.append(str(p))
                    if rec.id in run.records:
                        continue
                    item = self.by_id.get(rec.id)
                    if item is None:
                        run.unmatched += 1
                    else:
                        # graded against the manifest's truth now (a human annotation may have
                        # corrected it since the run)
                        graded = rec.regraded(item.truth_colour)
                        run.stale += graded is not rec
                        rec = graded
                    run.records[rec.id] = rec
                for run in runs.values():
                    if str(p) in run.files:
                        run.skipped_lines += skipped
            from ..dataset.audit import read_flags

            self.flags = read_flags(self.root)
            labels = label_runs(list(runs), configs)
            for key, run in runs.items():
                run.label = labels[key]
            self.runs = {run.label: run for run in runs.values()}
            self._load_annotations()
            self._stamp = stamp

    def _load_annotations(self) -> None:
        self.annotations, self.annotation_error = [], None
        try:
            self.annotations = read_annotation_rows(self.annotations_path)
        except VlmplanError as e:
            self.annotation_error = str(e)

    # -- queries
    def scenes(self) -> list[str]:
        return sorted({field_of(i, "scene") for i in self.items})

    def methods(self) -> list[str]:
        return sorted({r.method for r in self.runs.values()})

    def selected_runs(self, f: dict[str, str]) -> list[Run]:
        return [
            r
            for lab, r in self.runs.items()
            if (not f.get("run") or f["run"] == lab) and (not f.get("method") or f["method"] == r.method)
        ]

    def filter(self, f: dict[str, str]) -> list[Item]:
        """The items passing the filters ``f`` (query-string values; see the module docs)."""
        out = self.items
        for key, fld in ITEM_FILTERS.items():
            if f.get(key):
                out = [i for i in out if field_of(i, fld) == f[key]]
        if f.get("q"):
            q = f["q"].lower()
            out = [i for i in out if q in i.instruction.lower() or q in i.id.lower() or q in i.problem_id.lower()]
        if f.get("outcome"):
            test = OUTCOMES.get(f["outcome"])
            if test is None:
                raise ViewerError(f"unknown outcome '{f['outcome']}'; use one of {', '.join(OUTCOMES)}")
            runs = self.selected_runs(f)
            out = [i for i in out if any(test(r.records.get(i.id)) for r in runs)]
        return out

    def annotations_of(self, problem_id: str) -> list[dict]:
        return [a for a in self.annotations if a.get("problem_id") == problem_id]

    # -- writing
    def save_annotation(self, item_id: str, colour: str, instruction: str, annotator: str = "") -> dict:
        """Records a human annotation of item ``item_id``'s problem; returns the saved row."""
        with self.lock:
            self.refresh()
            item = self.by_id.get(item_id)
            if item is None:
                raise ViewerError(f"no item '{item_id}' in this dataset")
            colour = colour.strip().lower()
            if colour not in item.colours:
                raise ViewerError(
                    f"colour '{colour}' is not shown in item {item_id}; choose one of {', '.join(item.colours)}"
                )
            instruction = " ".join(instruction.split())
            if not instruction:
                raise ViewerError("the instruction is empty; write the instruction the chosen path follows")
            if len(instruction) > MAX_INSTRUCTION:
                raise ViewerError(f"the instruction is longer than {MAX_INSTRUCTION} characters")
            annotator = " ".join(annotator.split())[:MAX_ANNOTATOR]
            row = {
                "problem_id": item.problem_id,
                "instruction": instruction,
                "colour": colour,
                "item_id": item_id,
                "annotator": annotator,
                "saved_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            }
            target = self.annotations_path.resolve()  # through a symlink: the file it names
            with _file_lock(target):  # another viewer (process) on the same file waits here
                try:  # as it is on disk now: another process may have written since
                    rows = read_annotation_rows(target)
                except VlmplanError as e:
                    raise ViewerError(f"the annotations file does not parse, so it is left as it is: {e}") from None
                same = [
                    k
                    for k, a in enumerate(rows)
                    if a.get("problem_id") == row["problem_id"]
                    and instruction_key(str(a.get("instruction", ""))) == instruction_key(instruction)
                ]
                if same:  # replaced where it stood: human item ids and order do not move
                    rows[same[0]] = row
                    rows = [a for k, a in enumerate(rows) if k not in same[1:]]
                else:
                    rows.append(row)
                write_annotation_rows(target, rows)
            self._stamp = None
            self.refresh()
            return row


def read_annotation_rows(path: Path) -> list[dict]:
    """The rows of an annotations file (none if it does not exist), all their fields kept, once
    the builder's own reader (:func:`load_human_annotations`) accepts the file; else its error."""
    from ..annotate import load_human_annotations

    if not path.exists():
        return []
    load_human_annotations(path)
    text = path.read_text(encoding="utf-8-sig")
    if path.suffix.lower() == ".csv":
        # columns beyond the header (restkey None) are not ours to keep
        return [{k: v for k, v in r.items() if k is not None} for r in csv.DictReader(io.StringIO(text))]
    return [json.loads(line) for line in text.splitlines() if line.strip()]


class _file_lock:
    """An exclusive ``flock`` on ``<file>.lock`` beside the file (POSIX; elsewhere a no-op)."""

    def __init__(self, path: Path) -> None:
        self.path = path.with_name(f".{path.name}.lock")
        self.fh: Any = None

    def __enter__(self) -> _file_lock:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fh = open(self.path, "a")
        fcntl.flock(self.fh, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.fh is not None:
            self.fh.close()  # closing releases the lock


def write_annotation_rows(path: Path, rows: list[dict]) -> None:
    """Writes the annotations file atomically (a temporary file of this thread, fsync, rename),
    keeping the file's permissions."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".csv":
        names = ["problem_id", "instruction", "colour"]
        for r in rows:
            names += [k for k in r if k not in names]
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=names, restval="", lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        text = buf.getvalue()
    else:
        text = "".join(json.dumps(r, ensure_ascii=False) + "\n" for r in rows)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o7777)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# ------------------------------------------------------------------ figures


def run_summary(data: ViewerData, run: Run, items: Sequence[Item] | None = None) -> dict[str, Any]:
    """A run's figures over ``items`` (default: every dataset item it answered)."""
    ids = [i.id for i in (data.items if items is None else items)]
    every = [run.records[i] for i in ids if i in run.records]
    recs = [r for r in every if r.answered]  # an item that ended in error has no answer to grade
    n = len(recs)
    out: dict[str, Any] = {
        "label": run.label,
        "model": run.model,
        "method": run.method,
        "files": run.files,
        "answered": n,
        "errors": len(every) - n,
        "unmatched": run.unmatched,
        "skipped_lines": run.skipped_lines,
        "regraded": run.stale,
        "overall": accuracy([r.correct for r in recs]),
        "by": {},
    }
    for key in ("task", "preference_type"):
        groups: dict[str, list[EvalRecord]] = {}
        for r in recs:
            groups.setdefault(str(getattr(r, key)), []).append(r)
        out["by"][key] = {g: accuracy([r.correct for r in groups[g]]) for g in sorted(groups)}
    if n:
        out["tokens_per_query"] = sum(r.tokens for r in recs) / n
        out["hallucination_rate"] = sum(r.hallucination for r in recs) / n
        out["parse_failure_rate"] = sum(r.parse_failure for r in recs) / n
    return out


# ------------------------------------------------------------------ HTML
