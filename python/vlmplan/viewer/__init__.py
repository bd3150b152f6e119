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
to the annotations file the dataset builder imports (:attr:`vlmplan.Dataset.annotations_file`:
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

Modules: :mod:`.data` (the dataset, runs and annotations, re-read when they change),
:mod:`.pages` (the HTML), :mod:`.server` (HTTP).
"""

from __future__ import annotations

from ..errors import ViewerError
from .data import PAGE_SIZE, Run, ViewerData, run_summary
from .server import ViewerServer, make_server

__all__ = ["ViewerData", "ViewerServer", "make_server", "run_summary", "Run", "ViewerError", "PAGE_SIZE"]
