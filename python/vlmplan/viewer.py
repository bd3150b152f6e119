"""``vlmplan serve DIR``: a local web viewer for a built dataset and its evaluation runs.

    vlmplan serve out/dataset                       # http://127.0.0.1:8000/
    vlmplan serve out/dataset --runs qwen.jsonl gpt.jsonl --port 0

What it shows
-------------
- ``/``: the items, filtered by task, preference type, scene, source, run (``model/method``),
  query method, outcome (correct / wrong / hallucination / parse failure / not answered) and text
  in the instruction; a thumbnail, the instruction, the true colour and every run's chosen colour
  per item; above the list, each run's accuracy (Wilson 95 %) *on the filtered items*.
- ``/item/<id>``: every image layout of the item, the instruction, the truth, the geometric score
  and planner of every shown candidate, each run's answer (scores, choice, raw text, tokens), the
  human annotations recorded for the problem, and a form that records a new one.
- ``/runs``: one row per run: items answered, accuracy, by task and preference type, tokens,
  hallucination and parse-failure rates, and how many records name items not in this dataset.
- ``/api/items`` (same filters as ``/``), ``/api/runs``, ``/api/annotations``: the same as JSON.

Runs are the records files given with ``--runs`` plus, found by themselves, every ``*.jsonl``
eval-records file in ``DIR`` and ``DIR/runs/``; records are grouped by ``model/method`` as
``vlmplan report`` groups them (a repeated item id counts once, the first time). Files are re-read
when they change, so a running ``vlmplan eval`` shows up as it goes; a torn last line is skipped.

Annotations
-----------
The form appends ``{"problem_id", "instruction", "colour", "item_id", "annotator", "saved_at"}``
to the annotations file the dataset builder imports (:func:`vlmplan.dataset.annotations_file`:
the file the dataset's config names, else ``DIR/annotations.jsonl``; ``--annotations`` overrides).
An annotation of the same problem and instruction replaces the earlier line in place. Writes are
atomic (temporary file, fsync, rename) under an exclusive lock on ``.<file>.lock``, re-reading the
file first, so a crash never leaves a torn file and two viewers never drop each other's lines; a
file that does not parse is never overwritten (the viewer says which line to fix). Re-run
``vlmplan dataset build --out DIR`` to merge the annotations into the manifest: an annotation with
an item's own instruction replaces that item's truth, a new instruction becomes a new ``"human"``
item with a stable id (:func:`vlmplan.dataset.human_item_id`).

Records are graded against the manifest's current truth (``correct`` is recomputed from ``best``;
the record's own truth is kept as ``record_truth`` and such records are counted as re-graded).

Bound to a loopback address (the default 127.0.0.1), the server answers only requests whose
``Host`` is a loopback name with its port (no DNS rebinding); a form post must carry an ``Origin``
equal to its ``Host`` (when the browser sends one), and pages may not be framed, so other web
pages cannot post annotations.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import errno
import html
import io
import json
import math
import mimetypes
import os
import sys
import threading
import traceback
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, Iterable, Sequence
from urllib.parse import parse_qs, quote, unquote, urlencode, urlsplit

from .dataset import instruction_key
from .errors import VlmplanError
from .report import accuracy

#: Items per page of the list.
PAGE_SIZE = 50
#: Largest accepted form body (bytes).
MAX_BODY = 64 * 1024
MAX_INSTRUCTION = 2000
MAX_ANNOTATOR = 100
#: Outcome filter values and their meaning for one run's record of an item.
OUTCOMES = {
    "correct": lambda r: r is not None and bool(r["correct"]),
    "wrong": lambda r: r is not None and not r["correct"],
    "hallucination": lambda r: r is not None and bool(r["hallucination"]),
    "parse_failure": lambda r: r is not None and bool(r["parse_failure"]),
    "missing": lambda r: r is None,
}
#: Item filters read from the query string: name -> item field (None: handled specially).
ITEM_FILTERS = {"task": "task", "type": "preference_type", "scene": "scene", "source": "source"}
FILTER_KEYS = (*ITEM_FILTERS, "run", "method", "outcome", "q")


def _field(item: dict, name: str) -> str:
    """An item's value of a filtered field as the filter menus show it."""
    v = item.get(name)
    return "auto" if v is None and name == "source" else str(v)


class ViewerError(VlmplanError):
    """Bad viewer input: a dataset directory without a manifest, a bad runs file, a bad form."""


# ------------------------------------------------------------------ data

@dataclass
class Run:
    label: str
    model: str
    method: str
    files: list[str] = field(default_factory=list)
    records: dict[str, dict] = field(default_factory=dict)
    unmatched: int = 0
    skipped_lines: int = 0
    stale: int = 0  # records graded against another truth than the manifest's (re-graded here)


def _read_jsonl_tolerant(path: Path) -> tuple[list[dict], int]:
    """The JSON-object lines of a file and how many lines were skipped (torn, not JSON, not records)."""
    from .report import REQUIRED

    rows, skipped = [], 0
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise ViewerError(f"cannot read runs file {path}: {e.strerror}") from None
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            skipped += 1
            continue
        if not isinstance(rec, dict) or any(k not in rec for k in REQUIRED):
            skipped += 1
            continue
        rows.append(rec)
    return rows, skipped


def _looks_like_records(path: Path) -> bool:
    """Whether a .jsonl file's first line is an eval record (used to find runs by themselves)."""
    from .report import REQUIRED

    try:
        with open(path) as fh:
            for line in fh:
                if line.strip():
                    rec = json.loads(line)
                    return isinstance(rec, dict) and all(k in rec for k in REQUIRED)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return False
    return False


def _stamp(paths: Iterable[Path]) -> tuple:
    out = []
    for p in paths:
        try:
            st = p.stat()
            out.append((str(p), st.st_mtime_ns, st.st_size))
        except OSError:
            out.append((str(p), None, None))
    return tuple(out)


class ViewerData:
    """A dataset directory, its eval runs and its annotations file, re-read when they change."""

    def __init__(self, dataset_dir: str | Path, runs: Sequence[str | Path] = (),
                 annotations: str | Path | None = None) -> None:
        from .dataset import MANIFEST, annotations_file

        root = Path(dataset_dir)
        if not root.is_dir():
            raise ViewerError(f"dataset directory {root} does not exist; build one with "
                              f"`vlmplan dataset build --out {root}`")
        self.root = root.resolve()
        self.manifest_path = self.root / MANIFEST
        if not self.manifest_path.is_file():
            raise ViewerError(f"{root} has no {MANIFEST}; build the dataset with `vlmplan dataset build --out {root}`")
        self.annotations_path = Path(annotations).resolve() if annotations is not None else annotations_file(self.root)
        if self.annotations_path.suffix.lower() not in (".jsonl", ".csv"):
            raise ViewerError(f"annotations file {self.annotations_path} must be .jsonl or .csv")
        self.explicit_runs = [Path(p).resolve() for p in runs]
        for p in self.explicit_runs:
            if not p.is_file():
                raise ViewerError(f"runs file {p} does not exist")
        self.lock = threading.RLock()
        self._stamp: tuple | None = None
        self.items: list[dict] = []
        self.by_id: dict[str, dict] = {}
        self.runs: dict[str, Run] = {}
        self.file_stats: dict[str, tuple[int, int]] = {}
        self._sniffed: dict[Path, tuple[tuple, bool]] = {}  # path -> (its stamp, is eval records)
        self.annotations: list[dict] = []
        self.annotation_error: str | None = None
        self.builder_annotations = annotations_file(self.root).resolve()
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
            stamp = _stamp([self.manifest_path, self.annotations_path, *files])
            if stamp == self._stamp:
                return
            from .dataset import load_manifest

            self.items = load_manifest(self.manifest_path)
            self.by_id = {i["id"]: i for i in self.items}
            from .report import label_of, regrade

            runs: dict[str, Run] = {}
            self.file_stats = {}
            for p in files:
                rows, skipped = _read_jsonl_tolerant(p)
                self.file_stats[str(p)] = (len(rows), skipped)
                for rec in rows:
                    lab = label_of(rec)
                    run = runs.setdefault(lab, Run(lab, str(rec["model"]), str(rec["method"])))
                    if str(p) not in run.files:
                        run.files.append(str(p))
                    rid = str(rec["id"])
                    if rid in run.records:
                        continue
                    item = self.by_id.get(rid)
                    if item is None:
                        run.unmatched += 1
                    else:
                        # graded against the manifest's truth now (a human annotation may have
                        # corrected it since the run)
                        graded = regrade(rec, item["truth_colour"])
                        run.stale += graded is not rec
                        rec = graded
                    run.records[rid] = rec
                for run in runs.values():
                    if str(p) in run.files:
                        run.skipped_lines += skipped
            self.runs = runs
            self._load_annotations()
            self._stamp = stamp

    def _load_annotations(self) -> None:
        self.annotations, self.annotation_error = [], None
        try:
            self.annotations = _read_annotation_rows(self.annotations_path)
        except VlmplanError as e:
            self.annotation_error = str(e)

    # -- queries
    def scenes(self) -> list[str]:
        return sorted({_field(i, "scene") for i in self.items})

    def methods(self) -> list[str]:
        return sorted({r.method for r in self.runs.values()})

    def selected_runs(self, f: dict[str, str]) -> list[Run]:
        return [r for lab, r in self.runs.items()
                if (not f.get("run") or f["run"] == lab) and (not f.get("method") or f["method"] == r.method)]

    def filter(self, f: dict[str, str]) -> list[dict]:
        """The items passing the filters ``f`` (query-string values; see the module docs)."""
        out = self.items
        for key, fld in ITEM_FILTERS.items():
            if f.get(key):
                out = [i for i in out if _field(i, fld) == f[key]]
        if f.get("q"):
            q = f["q"].lower()
            out = [i for i in out if q in i["instruction"].lower() or q in i["id"].lower()
                   or q in i["problem_id"].lower()]
        if f.get("outcome"):
            test = OUTCOMES.get(f["outcome"])
            if test is None:
                raise ViewerError(f"unknown outcome '{f['outcome']}'; use one of {', '.join(OUTCOMES)}")
            runs = self.selected_runs(f)
            out = [i for i in out if any(test(r.records.get(i["id"])) for r in runs)]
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
            if colour not in item["colours"]:
                raise ViewerError(f"colour '{colour}' is not shown in item {item_id}; choose one of "
                                  f"{', '.join(item['colours'])}")
            instruction = " ".join(instruction.split())
            if not instruction:
                raise ViewerError("the instruction is empty; write the instruction the chosen path follows")
            if len(instruction) > MAX_INSTRUCTION:
                raise ViewerError(f"the instruction is longer than {MAX_INSTRUCTION} characters")
            annotator = " ".join(annotator.split())[:MAX_ANNOTATOR]
            row = {"problem_id": item["problem_id"], "instruction": instruction, "colour": colour,
                   "item_id": item_id, "annotator": annotator,
                   "saved_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
            target = self.annotations_path.resolve()  # through a symlink: the file it names
            with _file_lock(target):  # another viewer (process) on the same file waits here
                try:  # as it is on disk now: another process may have written since
                    rows = _read_annotation_rows(target)
                except VlmplanError as e:
                    raise ViewerError(f"the annotations file does not parse, so it is left as it is: {e}") from None
                same = [k for k, a in enumerate(rows) if a.get("problem_id") == row["problem_id"]
                        and instruction_key(str(a.get("instruction", ""))) == instruction_key(instruction)]
                if same:  # replaced where it stood: human item ids and order do not move
                    rows[same[0]] = row
                    rows = [a for k, a in enumerate(rows) if k not in same[1:]]
                else:
                    rows.append(row)
                _write_annotation_rows(target, rows)
            self._stamp = None
            self.refresh()
            return row


def _read_annotation_rows(path: Path) -> list[dict]:
    """The rows of an annotations file (none if it does not exist), all their fields kept, once
    the builder's own reader (:func:`load_human_annotations`) accepts the file; else its error."""
    from .annotate import load_human_annotations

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

    def __enter__(self) -> "_file_lock":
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


def _write_annotation_rows(path: Path, rows: list[dict]) -> None:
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

def _count(v: Any) -> float:
    """A token count from a record; anything not a number counts 0."""
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else 0.0


def _fmt(v: Any, spec: str) -> str:
    """A number formatted with ``spec``; anything else (a null from a hand-made file) as text."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return format(v, spec)
    return "" if v is None else _e(v)


def run_summary(data: ViewerData, run: Run, items: Sequence[dict] | None = None) -> dict[str, Any]:
    """A run's figures over ``items`` (default: every dataset item it answered)."""
    ids = [i["id"] for i in (data.items if items is None else items)]
    recs = [run.records[i] for i in ids if i in run.records]
    n = len(recs)
    out: dict[str, Any] = {"label": run.label, "model": run.model, "method": run.method, "files": run.files,
                           "answered": n, "unmatched": run.unmatched, "skipped_lines": run.skipped_lines,
                           "regraded": run.stale,
                           "overall": accuracy(recs), "by": {}}
    for key in ("task", "preference_type"):
        groups: dict[str, list[dict]] = {}
        for r in recs:
            groups.setdefault(str(r[key]), []).append(r)
        out["by"][key] = {g: accuracy(groups[g]) for g in sorted(groups)}
    if n:
        out["tokens_per_query"] = sum(_count(r.get("prompt_tokens")) + _count(r.get("completion_tokens")) for r in recs) / n
        out["hallucination_rate"] = sum(bool(r["hallucination"]) for r in recs) / n
        out["parse_failure_rate"] = sum(bool(r["parse_failure"]) for r in recs) / n
    return out


# ------------------------------------------------------------------ HTML

CSS = """
body{font-family:system-ui,sans-serif;margin:0;color:#222;background:#fafafa}
header{background:#263238;color:#fff;padding:8px 16px;display:flex;gap:20px;align-items:baseline}
header a{color:#fff;text-decoration:none}header h1{font-size:18px;margin:0}
main{padding:12px 16px}table{border-collapse:collapse;background:#fff}
td,th{border:1px solid #ddd;padding:4px 6px;vertical-align:top;font-size:14px}th{background:#eceff1;text-align:left}
.sw{display:inline-block;width:12px;height:12px;border:1px solid #555;border-radius:2px;vertical-align:middle;margin-right:3px}
.ok{color:#1b7f2a;font-weight:bold}.bad{color:#b71c1c;font-weight:bold}.muted{color:#888}
form.filters{display:flex;flex-wrap:wrap;gap:8px;align-items:end;margin-bottom:10px}
form.filters label{display:flex;flex-direction:column;font-size:12px}
.banner{padding:8px 12px;margin:8px 0;border-radius:4px}.saved{background:#e8f5e9;border:1px solid #81c784}
.error{background:#ffebee;border:1px solid #e57373}.imgs img{max-width:100%;border:1px solid #ccc;margin:2px}
.multi{display:flex;flex-wrap:wrap;gap:6px}.multi figure{margin:0}.multi figcaption{font-size:12px}
pre{white-space:pre-wrap;background:#f5f5f5;padding:6px;margin:4px 0;font-size:12px}
.pager a,.pager span{margin-right:8px}
.row{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}.row>div{flex:1 1 480px}
.row figure{margin:0;flex:1 1 420px;max-width:660px}.row figcaption{font-size:12px;color:#555}
"""


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _swatch(colour: Any) -> str:
    if not colour:
        return '<span class="muted">none</span>'
    from .render.palette import PALETTE

    colour = colour if isinstance(colour, str) else json.dumps(colour)
    rgb = dict(PALETTE).get(colour)
    fill = f"rgb{tuple(rgb)}" if rgb else "transparent"
    return f'<span class="sw" style="background:{fill}"></span>{_e(colour)}'


def _pct(a: dict) -> str:
    if not a["n"]:
        return '<span class="muted">–</span>'
    return (f'{a["accuracy"]:.1%} <span class="muted">[{a["ci_low"]:.0%}, {a["ci_high"]:.0%}]</span> '
            f'<span class="muted">({a["correct"]}/{a["n"]})</span>')


def _page(title: str, body: str) -> bytes:
    return (f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>{_e(title)} · vlmplan</title>'
            f'<style>{CSS}</style></head><body><header><h1><a href="/">vlmplan viewer</a></h1>'
            f'<a href="/">items</a><a href="/runs">runs</a></header><main>{body}</main></body></html>').encode()


def _file_url(rel: str | None) -> str:
    return "/files/" + quote(rel) if rel else ""


def _select(name: str, label: str, options: Sequence[str], current: str, all_label: str = "all") -> str:
    opts = [f'<option value=""{" selected" if not current else ""}>{_e(all_label)}</option>']
    opts += [f'<option value="{_e(o)}"{" selected" if o == current else ""}>{_e(o)}</option>' for o in options]
    return (f'<label>{_e(label)}<select name="{name}" id="f-{name}" onchange="this.form.submit()">'
            f'{"".join(opts)}</select></label>')


def _filters_form(data: ViewerData, f: dict[str, str]) -> str:
    parts = [
        _select("task", "task", sorted({_field(i, "task") for i in data.items}), f.get("task", "")),
        _select("type", "preference type", sorted({_field(i, "preference_type") for i in data.items}), f.get("type", "")),
        _select("scene", "scene", data.scenes(), f.get("scene", "")),
        _select("source", "source", sorted({_field(i, "source") for i in data.items}), f.get("source", "")),
        _select("run", "run", list(data.runs), f.get("run", ""), "all runs"),
        _select("method", "method", data.methods(), f.get("method", ""), "all methods"),
        _select("outcome", "outcome (any selected run)", list(OUTCOMES), f.get("outcome", ""), "any"),
        f'<label>instruction contains<input name="q" id="f-q" value="{_e(f.get("q", ""))}"></label>',
        '<button type="submit" id="apply">filter</button> <a href="/">clear</a>',
    ]
    return f'<form class="filters" method="get" action="/">{"".join(parts)}</form>'


def _qs(f: dict[str, str], **extra: Any) -> str:
    d = {k: v for k, v in f.items() if v and k in FILTER_KEYS}
    d.update({k: v for k, v in extra.items() if v not in (None, "")})
    return urlencode(d)


def _answer_cell(rec: dict | None) -> str:
    if rec is None:
        return '<td class="muted">–</td>'
    mark = '<span class="ok">✓</span>' if rec["correct"] else '<span class="bad">✗</span>'
    if rec.get("record_truth") not in (None, rec["truth_colour"]):
        mark += '<span class="muted" title="re-graded against the corrected truth">*</span>'
    flags = (" <span class='bad' title='hallucinated colour'>H</span>" if rec["hallucination"] else "") + \
            (" <span class='bad' title='parse failure'>?</span>" if rec["parse_failure"] else "")
    return f'<td class="answer" data-correct="{int(bool(rec["correct"]))}">{mark} {_swatch(rec.get("best"))}{flags}</td>'


def page_index(data: ViewerData, f: dict[str, str], page_size: int = PAGE_SIZE) -> bytes:
    items = data.filter(f)
    runs = data.selected_runs(f)
    try:
        page = max(1, int(f.get("page") or 1))
    except ValueError:
        page = 1
    pages = max(1, math.ceil(len(items) / page_size))
    page = min(page, pages)
    shown = items[(page - 1) * page_size: page * page_size]
    body = [_filters_form(data, f)]
    if data.annotation_error:
        body.append(f'<div class="banner error">annotations file: {_e(data.annotation_error)}</div>')
    body.append(f'<p id="count"><b>{len(items)}</b> of {len(data.items)} items match.</p>')
    if runs:
        rows = "".join(f'<tr><td>{_e(r.label)}</td><td class="acc">{_pct(run_summary(data, r, items)["overall"])}</td></tr>'
                       for r in runs)
        body.append(f'<table id="run-accuracy"><tr><th>run</th><th>accuracy on these items</th></tr>{rows}</table><br>')
    head = "".join(f"<th>{_e(r.label)}</th>" for r in runs)
    rows = []
    for it in shown:
        thumb = it["images"].get("single") or it["images"].get("single_top") or ""
        img = f'<img src="{_file_url(thumb)}" width="160" loading="lazy" alt="">' if thumb else ""
        link = f'/item/{quote(it["id"])}?{_qs(f)}'
        rows.append(
            f'<tr class="item" data-id="{_e(it["id"])}"><td><a href="{link}">{img}</a></td>'
            f'<td><a href="{link}">{_e(it["id"])}</a><br><span class="muted">{_e(it["scene"])}</span></td>'
            f'<td>{_e(it["task"])}<br>{_e(it["preference_type"])}'
            f'{"<br><b>human</b>" if it.get("source") == "human" else ""}</td>'
            f'<td>{_e(it["instruction"])}</td><td>{_swatch(it["truth_colour"])}</td>'
            + "".join(_answer_cell(r.records.get(it["id"])) for r in runs) + "</tr>")
    body.append(f'<table id="items"><tr><th></th><th>item</th><th>type</th><th>instruction</th><th>truth</th>{head}</tr>'
                f'{"".join(rows)}</table>')
    if pages > 1:
        links = [f'<a href="/?{_qs(f, page=p)}">{p}</a>' if p != page else f"<span>[{p}]</span>"
                 for p in range(1, pages + 1)]
        body.append(f'<p class="pager">page {"".join(links)}</p>')
    return _page("items", "".join(body))


def page_item(data: ViewerData, item_id: str, f: dict[str, str], saved: bool = False, error: str | None = None) -> bytes:
    it = data.by_id[item_id]
    items = data.filter(f)
    ids = [i["id"] for i in items]
    nav = [f'<a href="/?{_qs(f)}">← list</a>']
    if item_id in ids:
        k = ids.index(item_id)
        if k > 0:
            nav.append(f'<a id="prev" href="/item/{quote(ids[k - 1])}?{_qs(f)}">previous</a>')
        if k + 1 < len(ids):
            nav.append(f'<a id="next" href="/item/{quote(ids[k + 1])}?{_qs(f)}">next</a>')
    body = [f'<p>{" · ".join(nav)}</p><h2 id="title">{_e(it["id"])}</h2>']
    if saved:
        if data.annotations_path.resolve() == data.builder_annotations:
            how = f'Run <code>vlmplan dataset build --out {_e(data.root)}</code> to merge it into the manifest.'
        else:
            how = (f'The builder imports {_e(data.builder_annotations)} for this dataset, not this file: set the '
                   f'config\'s <code>"annotations"</code> to it and run <code>vlmplan dataset build --config '
                   f'CONFIG --out {_e(data.root)}</code>.')
        body.append(f'<div class="banner saved" id="saved">Annotation saved to {_e(data.annotations_path)}. {how}</div>')
    if error:
        body.append(f'<div class="banner error" id="error">{_e(error)}</div>')
    if data.annotation_error:
        body.append(f'<div class="banner error">annotations file: {_e(data.annotation_error)}</div>')
    margin = it.get("margin")
    info = (
        f'<table><tr><th>instruction</th><td id="instruction">{_e(it["instruction"])}</td></tr>'
        f'<tr><th>truth</th><td id="truth">{_swatch(it["truth_colour"])} (position {it["truth_position"]}, '
        f'source {_e(it.get("source", "auto"))})</td></tr>'
        f'<tr><th>preference</th><td>{_e(it.get("preference"))} ({_e(it["preference_type"])})'
        f'{"" if margin is None else ", margin " + _fmt(margin, ".3g")}</td></tr>'
        f'<tr><th>problem</th><td>{_e(it["problem_id"])} · {_e(it["task"])} · scene {_e(it["scene"])}</td></tr></table>')
    cand_rows = []
    scores = it.get("scores") or []
    for pos, (c, cand) in enumerate(zip(it["colours"], it.get("candidates", []))):
        sc = _fmt(scores[pos], ".3g") if pos < len(scores) else ""
        cand_rows.append(f'<tr><td>{pos}</td><td>{_swatch(c)}</td><td>{sc}</td><td>{_e(cand.get("planner"))} / '
                         f'{_e(cand.get("cost"))}</td><td>{_fmt(cand.get("length"), ".2f")}</td>'
                         f'<td>{_fmt(cand.get("cluster_size"), "d")}</td></tr>')
    cands = ('<h3>Shown candidates</h3><table id="candidates"><tr><th>#</th><th>colour</th><th>geometric score</th>'
             f'<th>planner / cost</th><th>length</th><th>cluster size</th></tr>{"".join(cand_rows)}</table>')
    imgs = it["images"]
    top = "".join(f'<figure><figcaption>{lay}</figcaption><img id="img-{lay}" src="{_file_url(imgs[lay])}" alt="{lay}">'
                  '</figure>' for lay in ("single", "single_top") if imgs.get(lay))
    body.append(f'<div class="row imgs">{top}</div>')
    gallery = []
    if imgs.get("multi"):
        figs = "".join(f'<figure><img src="{_file_url(p)}" class="multi-img" alt="multi {j}">'
                       f'<figcaption>{_swatch(it["colours"][j] if j < len(it["colours"]) else "")}</figcaption></figure>'
                       for j, p in enumerate(imgs["multi"]))
        gallery.append(f'<h3>multi</h3><div class="multi">{figs}</div>')
    if imgs.get("gallery"):
        gallery.append(f'<h3>gallery</h3><img id="img-gallery" src="{_file_url(imgs["gallery"])}" alt="gallery">')
    answers = []
    for r in data.runs.values():
        rec = r.records.get(item_id)
        if rec is None:
            answers.append(f'<tr><td>{_e(r.label)}</td><td colspan="4" class="muted">not answered</td></tr>')
            continue
        sc = rec.get("scores") or {}
        sc_txt = ", ".join(f"{_e(c)} {_fmt(v, 'g')}" for c, v in sc.items()) if isinstance(sc, dict) else _e(sc)
        flags = []
        if rec["hallucination"]:
            flags.append("hallucinated colour")
        if rec["parse_failure"]:
            flags.append("parse failure")
        if rec.get("record_truth") not in (None, rec["truth_colour"]):
            flags.append(f"re-graded: the run was graded against {_e(rec['record_truth'])}")
        answers.append(
            f'<tr class="run-answer" data-run="{_e(r.label)}"><td>{_e(r.label)}</td>{_answer_cell(rec)}'
            f'<td>{sc_txt}</td><td>{_fmt(rec["prompt_tokens"], "g")} + {_fmt(rec["completion_tokens"], "g")}'
            f'{"<br>" + ", ".join(flags) if flags else ""}</td>'
            f'<td><details><summary>answer text</summary><pre>{_e(rec.get("answer", ""))}</pre></details></td></tr>')
    answers_html = ""
    if answers:
        answers_html = ('<h3>Answers</h3><table id="answers"><tr><th>run</th><th>choice</th><th>scores</th>'
                    f'<th>tokens (prompt + completion)</th><th>raw</th></tr>{"".join(answers)}</table>')
    existing = data.annotations_of(it["problem_id"])
    existing_html = ""
    if existing:
        rows = "".join(f'<tr><td>{_e(a.get("instruction"))}</td><td>{_swatch(str(a.get("colour")))}</td>'
                       f'<td>{_e(a.get("annotator", ""))}</td><td>{_e(a.get("saved_at", ""))}</td></tr>' for a in existing)
        existing_html = (f'<h3>Human annotations of this problem</h3><table id="annotations"><tr><th>instruction</th>'
                         f'<th>colour</th><th>annotator</th><th>saved</th></tr>{rows}</table>')
    radios = "".join(f'<label style="margin-right:10px;white-space:nowrap"><input type="radio" name="colour" value="{_e(c)}" '
                     f'id="colour-{_e(c)}" required>{_swatch(c)}</label>' for c in it["colours"])
    form = (
        f'<h3>Record a human annotation</h3><form method="post" action="/annotate" id="annotate">'
        f'<input type="hidden" name="item_id" value="{_e(item_id)}"><input type="hidden" name="back" value="{_e(_qs(f))}">'
        f'<p>Which path follows the instruction? {radios}</p>'
        f'<p><label>instruction<br><textarea name="instruction" id="ann-instruction" rows="2" cols="80" required>'
        f'{_e(it["instruction"])}</textarea></label><br><span class="muted">keep it to correct this item\'s truth; '
        f'write another to add a new item for this problem</span></p>'
        f'<p><label>annotator <input name="annotator" id="ann-annotator" maxlength="{MAX_ANNOTATOR}"></label></p>'
        f'<button type="submit" id="save">save annotation</button> '
        f'<span class="muted">to {_e(data.annotations_path)}</span></form>')
    body.append(f'<div class="row"><div>{info}{form}{existing_html}</div><div>{cands}{answers_html}</div></div>')
    body.append(f'<div class="imgs">{"".join(gallery)}</div>')
    return _page(it["id"], "".join(body))


def page_runs(data: ViewerData) -> bytes:
    if not data.runs:
        return _page("runs", f'<p>No eval runs found in {_e(data.root)} or {_e(data.root / "runs")}. '
                     'Write one with <code>vlmplan eval --dataset DIR --out DIR/runs/NAME.jsonl</code> '
                     'or pass <code>--runs FILE</code>.</p>')
    rows = []
    for r in data.runs.values():
        s = run_summary(data, r)
        by = lambda key: "<br>".join(f"{_e(g)}: {_pct(a)}" for g, a in s["by"][key].items())  # noqa: E731
        warn = []
        if s["unmatched"]:
            warn.append(f'{s["unmatched"]} records name items not in this dataset')
        if s["skipped_lines"]:
            warn.append(f'{s["skipped_lines"]} unreadable lines skipped')
        if s["regraded"]:
            warn.append(f'{s["regraded"]} records re-graded against corrected truths (re-run `vlmplan eval` '
                        'on the same --out to update the file)')
        rows.append(
            f'<tr><td><a href="/?{urlencode({"run": r.label})}">{_e(r.label)}</a><br>'
            f'<span class="muted">{"<br>".join(_e(p) for p in r.files)}</span></td>'
            f'<td>{s["answered"]} / {len(data.items)}</td><td>{_pct(s["overall"])}</td>'
            f'<td>{by("task")}</td><td>{by("preference_type")}</td>'
            f'<td>{s.get("tokens_per_query", 0):.0f}</td><td>{s.get("hallucination_rate", 0):.1%}</td>'
            f'<td>{s.get("parse_failure_rate", 0):.1%}</td><td class="bad">{"<br>".join(_e(w) for w in warn)}</td></tr>')
    return _page("runs", '<table id="runs"><tr><th>run</th><th>answered</th><th>accuracy</th><th>by task</th>'
                 '<th>by preference type</th><th>tokens / query</th><th>hallucination</th><th>parse failure</th>'
                 f'<th>warnings</th></tr>{"".join(rows)}</table>'
                 '<p class="muted">For plots and the full breakdown run <code>vlmplan report RUN... --out DIR '
                 '--dataset DATASET</code>.</p>')


#: Names of this machine on the loopback interface.
LOOPBACK_NAMES = {"127.0.0.1", "localhost", "::1"}


def _split_host(netloc: str, default_port: int) -> tuple[str, int] | None:
    """``("host", port)`` of a Host header or URL netloc, lower-cased, brackets of IPv6 removed."""
    try:
        parts = urlsplit("//" + netloc.strip())
        return (parts.hostname or "").lower(), parts.port or default_port
    except ValueError:
        return None


def _error_page(status: int, message: str) -> bytes:
    return _page(str(status), f'<div class="banner error" id="error">{_e(message)}</div><p><a href="/">back to the list</a></p>')


# ------------------------------------------------------------------ HTTP

class _Handler(BaseHTTPRequestHandler):
    server: "ViewerServer"
    timeout = 30  # a stalled client frees its thread
    server_version = "vlmplan-viewer"

    def log_message(self, fmt: str, *args: Any) -> None:  # quiet unless asked
        if self.server.verbose:
            super().log_message(fmt, *args)

    # -- helpers
    def _send(self, status: int, body: bytes, ctype: str = "text/html; charset=utf-8",
              headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("X-Frame-Options", "DENY")  # no framing: a framed form would carry our Origin
        self.send_header("Content-Security-Policy", "frame-ancestors 'none'")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, obj: Any, status: int = 200) -> None:
        self._send(status, json.dumps(obj, ensure_ascii=False).encode(), "application/json")

    def _host_ok(self) -> bool:
        """Bound to loopback, the Host must name loopback and our port (no DNS rebinding); bound
        to another address, the user chose to be reachable by any name."""
        if not self.server.loopback:
            return True
        host = _split_host(self.headers.get("Host") or "", 80)
        return host is not None and host[0] in LOOPBACK_NAMES and host[1] == self.server.server_address[1]

    def _origin_ok(self) -> bool:
        """A form post must come from a page of this server: Origin (sent by browsers on POST)
        equal to the Host the request was sent to."""
        origin = self.headers.get("Origin")
        if origin is None:
            return True  # not a browser (curl, scripts)
        parts = urlsplit(origin)
        if parts.scheme not in ("http", "https"):
            return False  # "null" (sandboxed frames, file://) and other schemes
        default = 443 if parts.scheme == "https" else 80
        return _split_host(parts.netloc, default) == _split_host(self.headers.get("Host") or "", 80)

    def _filters(self, query: str) -> dict[str, str]:
        q = parse_qs(query, keep_blank_values=False)
        return {k: v[-1] for k, v in q.items() if k in FILTER_KEYS or k in ("page", "saved")}

    def _guard(self, fn: Any) -> None:
        try:
            if not self._host_ok():
                self._send(HTTPStatus.FORBIDDEN, _error_page(403, "unexpected Host header; open the viewer at "
                                                             f"{self.server.url}"))
                return
            self.server.data.refresh()
            fn()
        except ViewerError as e:
            self._send(HTTPStatus.BAD_REQUEST, _error_page(400, str(e)))
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as e:  # noqa: BLE001 - a page must not kill the server; say what broke
            traceback.print_exc(file=sys.stderr)
            self._send(HTTPStatus.INTERNAL_SERVER_ERROR, _error_page(500, f"internal error: {type(e).__name__}: {e}"))

    # -- routes
    def do_HEAD(self) -> None:
        self.do_GET()

    def do_GET(self) -> None:
        self._guard(self._get)

    def do_POST(self) -> None:
        self._guard(self._post)

    def _get(self) -> None:
        url = urlsplit(self.path)
        path, f = unquote(url.path), self._filters(url.query)
        data = self.server.data
        if path == "/":
            self._send(200, page_index(data, f, self.server.page_size))
        elif path.startswith("/item/"):
            item_id = path[len("/item/"):]
            if item_id not in data.by_id:
                self._send(HTTPStatus.NOT_FOUND, _error_page(404, f"no item '{item_id}' in this dataset"))
                return
            self._send(200, page_item(data, item_id, f, saved=f.get("saved") == "1"))
        elif path == "/runs":
            self._send(200, page_runs(data))
        elif path.startswith("/files/"):
            self._file(path[len("/files/"):])
        elif path == "/api/items":
            items = data.filter(f)
            runs = data.selected_runs(f)
            self._json({"total": len(items), "items": [
                {**{k: it[k] for k in ("id", "problem_id", "scene", "task", "preference_type", "instruction",
                                       "truth_colour", "colours")},
                 "answers": {r.label: {"best": r.records[it["id"]].get("best"), "correct": r.records[it["id"]]["correct"]}
                             for r in runs if it["id"] in r.records}} for it in items]})
        elif path == "/api/runs":
            self._json([run_summary(data, r) for r in data.runs.values()])
        elif path == "/api/annotations":
            self._json({"path": str(data.annotations_path), "error": data.annotation_error,
                        "annotations": data.annotations})
        elif path == "/favicon.ico":
            self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
        else:
            self._send(HTTPStatus.NOT_FOUND, _error_page(404, f"no page {path}"))

    def _file(self, rel: str) -> None:
        root = self.server.data.root
        try:
            target = (root / rel).resolve()
            found = target.is_relative_to(root) and target.is_file()
        except (ValueError, OSError):  # a NUL byte, a name too long
            found = False
        if not found:
            self._send(HTTPStatus.NOT_FOUND, _error_page(404, f"no file {rel} in the dataset"))
            return
        body = target.read_bytes()
        ctype = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        self._send(200, body, ctype, {"Cache-Control": "max-age=60"})

    def _post(self) -> None:
        if urlsplit(self.path).path != "/annotate":
            self._send(HTTPStatus.NOT_FOUND, _error_page(404, f"no form at {self.path}"))
            return
        if not self._origin_ok():
            self._send(HTTPStatus.FORBIDDEN, _error_page(403, "annotations are only accepted from the viewer's own pages"))
            return
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            length = -1
        if length < 0 or length > MAX_BODY:
            self._send(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, _error_page(413, f"form body must be 0..{MAX_BODY} bytes"))
            return
        form = {k: v[-1] for k, v in parse_qs(self.rfile.read(length).decode("utf-8", "replace")).items()}
        data = self.server.data
        item_id = form.get("item_id", "")
        back = _qs(self._filters(form.get("back", "")))  # only our filters, re-encoded: no header injection
        if item_id not in data.by_id:
            raise ViewerError(f"no item '{item_id}' in this dataset")
        try:
            data.save_annotation(item_id, form.get("colour", ""), form.get("instruction", ""), form.get("annotator", ""))
        except ViewerError as e:
            f = self._filters(back)
            self._send(HTTPStatus.BAD_REQUEST, page_item(data, item_id, f, error=str(e)))
            return
        location = f"/item/{quote(item_id)}?{back + '&' if back else ''}saved=1"
        self._send(HTTPStatus.SEE_OTHER, b"", headers={"Location": location})


class ViewerServer(ThreadingHTTPServer):
    """The viewer's HTTP server (threads per request; ``serve_forever`` / ``shutdown``)."""

    daemon_threads = True

    def __init__(self, data: ViewerData, host: str = "127.0.0.1", port: int = 8000, verbose: bool = False,
                 page_size: int = PAGE_SIZE) -> None:
        import ipaddress
        import socket

        self.data = data
        self.verbose = verbose
        self.page_size = max(1, int(page_size))
        if ":" in host:
            self.address_family = socket.AF_INET6
        try:
            self.loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
        except ValueError:
            self.loopback = False
        try:
            super().__init__((host, port), _Handler)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                raise ViewerError(f"port {port} on {host} is in use; pass another --port (0 picks a free one)") from None
            raise ViewerError(f"cannot serve on {host}:{port}: {e.strerror or e}") from None
        p = self.server_address[1]
        self.url = f"http://{host if ':' not in host else f'[{host}]'}:{p}/"


def make_server(dataset_dir: str | Path, runs: Sequence[str | Path] = (), annotations: str | Path | None = None,
                host: str = "127.0.0.1", port: int = 8000, verbose: bool = False,
                page_size: int = PAGE_SIZE) -> ViewerServer:
    """A viewer server for ``dataset_dir`` (not yet serving: call ``serve_forever()``, e.g. in a thread)."""
    return ViewerServer(ViewerData(dataset_dir, runs, annotations), host, port, verbose, page_size)


def _cmd_serve(args: argparse.Namespace) -> int:
    try:
        server = make_server(args.dataset, args.runs or (), args.annotations, args.host, args.port, args.verbose)
    except VlmplanError as e:
        print(f"vlmplan: error: {e}", file=sys.stderr)
        return 2
    d = server.data
    if not server.loopback:
        print(f"vlmplan serve: warning: serving on {args.host}; anyone who can reach it can read the dataset "
              "and write annotations (there is no login)", file=sys.stderr)
    print(f"vlmplan serve: {server.url}  ({len(d.items)} items, {len(d.runs)} run{'s' * (len(d.runs) != 1)}; annotations -> "
          f"{d.annotations_path}; Ctrl-C to stop)", flush=True)
    if args.open:
        import webbrowser

        webbrowser.open(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("vlmplan serve: stopped", file=sys.stderr)
    finally:
        server.server_close()
    return 0


def add_cli(subparsers: Any) -> None:
    p = subparsers.add_parser("serve", help="browse a dataset and its eval runs in a local web viewer; record annotations")
    p.add_argument("dataset", metavar="DIR", help="a directory written by `vlmplan dataset build`")
    p.add_argument("--runs", nargs="+", metavar="RUN", help="eval records files (also found by themselves in DIR "
                   "and DIR/runs)")
    p.add_argument("--annotations", help="annotations file to write (.jsonl or .csv; default: the one the dataset "
                   "builder imports for DIR)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, this machine only)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks a free one)")
    p.add_argument("--open", action="store_true", help="open the viewer in the default web browser")
    p.add_argument("--verbose", action="store_true", help="log every request")
    p.set_defaults(func=_cmd_serve)
