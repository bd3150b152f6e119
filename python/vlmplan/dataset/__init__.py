"""Dataset regeneration: problems × candidates × clusters × images × instructions, from seeds.

    from vlmplan.dataset import Dataset, DatasetConfig, build
    manifest = build(DatasetConfig.default(), "out/dataset")        # or a config file path
    ds = vlmplan.Dataset("out/dataset")                              # items, problems, candidates, images
    item = ds.items[0]; ds.problem(item); ds.candidates(item); ds.images(item).png("single")
    # or: datasets.load_dataset("json", data_files=str(manifest))["train"]

CLI: ``vlmplan dataset build [--config FILE] --out DIR|URL [--executor process|serial|ray] [--workers N]
[--ray-address ADDR] [--write-from workers|driver]``; ``vlmplan dataset export-hub DIR OUT``
(:mod:`vlmplan.hub`).

Modules: :mod:`.config` (what to build), :mod:`.variants` (the problem streams), :mod:`.tasks`
(the worker tasks and record files), :mod:`.executors` (process pool, serial, Ray; progress),
:mod:`.storage` (where the files go: a local directory or an fsspec URL),
:mod:`.stream` (choosing items and colour orders), :mod:`.manifest` (assembling the manifest,
merging human annotations), :mod:`.build` (the build loop), :mod:`.reader` (:class:`Dataset`).
The record schemas are :mod:`vlmplan.records`.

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
items, each with another true candidate): the problem's true candidates go to the palette
positions least used so far by the task's items, the other candidates fill the other positions in
a seeded order — so true colour positions stay balanced over the dataset (max − min count ≤ 1).
Both depend only on earlier problems of the stream, so the build is deterministic whatever the
executor, number of workers or completion order.

Records are written atomically (:class:`.storage.Storage`: a temporary file, then ``os.replace``
locally; one PUT on an object store), PNGs before the record that names them; a restarted build
reads the records that exist and only does the rest, on every storage (the output remembers its
config in ``config.json``; another config is refused). Workers write their files to the storage
themselves or return them to the main process (``write_from``; Ray workers on other machines), one
problem's worth at a time, so memory stays bounded. ``manifest.jsonl`` and ``manifest.parquet`` are assembled
at the end from the item records in stream order (navigation first), with
human annotations (config ``annotations``) merged in, and ``build_stats.json`` holds timings.

Manifest schema: :class:`vlmplan.records.Item` (one JSON object per line; image paths relative
to the manifest's directory).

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

from .build import ANNOTATIONS, annotations_file, build, stored_config
from .config import DEFAULT_CONFIG, TYPES, DatasetConfig, as_config
from .executors import EXECUTORS
from .manifest import MANIFEST, human_item_id, instruction_key, load_manifest, read_manifest
from .reader import Dataset, DatasetImages
from .tasks import STAGES

__all__ = [
    "Dataset",
    "DatasetImages",
    "DatasetConfig",
    "DEFAULT_CONFIG",
    "TYPES",
    "build",
    "as_config",
    "stored_config",
    "annotations_file",
    "load_manifest",
    "read_manifest",
    "instruction_key",
    "human_item_id",
    "MANIFEST",
    "ANNOTATIONS",
    "STAGES",
    "EXECUTORS",
]
