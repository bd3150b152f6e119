"""A built dataset as a Hugging Face Hub dataset: parquet shards with the images embedded, and a
dataset card.

``vlmplan dataset export-hub DIR OUT [--shard-items 200] [--task navigation] [--seed 0]``

``OUT`` (a new directory) gets one config per task (``navigation``, ``manipulation``), each with
a ``train`` and a ``test`` split in shards of at most ``shard_items`` rows
(``<task>/<split>-00000-of-00002.parquet``), and ``README.md``: the Hub's YAML metadata
(configs and their data files, features, split sizes, licence, tags) and a card saying what the
items are, how they were generated (the build's config, counts and rejections) and how they
differ from the study they follow. Nothing is uploaded: ``huggingface-cli upload`` (or
``HfApi().upload_folder``) sends the folder as it is.

Rows are the manifest's items (:class:`vlmplan.records.Item`) with the images embedded as
``datasets.Image`` features — ``image_single``, ``image_single_top``, ``image_gallery`` and the list
``image_multi`` (one per colour) — so ``datasets.load_dataset("parquet", data_dir=OUT/<task>)`` or
``load_dataset(OUT, "<task>")`` yields PIL images with no other files; plus each shown
candidate's joint/base ``path`` and drawn ``trail`` (``geometry.npz``), so the truth can be
re-checked without vlmplan.

Splits are by base problem, exactly as ``vlmplan export-sft`` makes them
(:func:`vlmplan.export.split_by_problem`): the test split takes whole base problems (every jitter
of their start and goal) and half proximity, half style items from them — the study's 28 (14 +
14) for the 126 navigation items, the same share of any other task's items; ``train`` takes every
item of the other base problems. Items of a test base problem beyond the test split's count are
in neither split (they would leak its images), and the card says how many.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

from .errors import SettingsError, StorageError
from .export import split_by_problem
from .records import Item

#: The study's navigation test split (14 proximity + 14 style of 126 items) sets the test share.
STUDY_TEST, STUDY_ITEMS = 28, 126
LICENSE = "apache-2.0"
LAYOUT_COLUMNS = {"single": "image_single", "single_top": "image_single_top", "gallery": "image_gallery"}


def _features(datasets: Any) -> Any:
    V, Image = datasets.Value, datasets.Image
    return datasets.Features(
        {
            "id": V("string"),
            "problem_id": V("string"),
            "base_problem": V("string"),
            "scene": V("string"),
            "task": V("string"),
            "preference_type": V("string"),
            "preference": V("string"),
            "instruction": V("string"),
            "colours": [V("string")],
            "truth_colour": V("string"),
            "truth_position": V("int32"),
            "scores": [V("float64")],
            "margin": V("float64"),
            "source": V("string"),
            "start": [V("float64")],
            "goal": [V("float64")],
            "image_single": Image(),
            "image_single_top": Image(),
            "image_multi": [Image()],
            "image_gallery": Image(),
            "visibility_single": [V("float64")],
            "visibility_single_top": [V("float64")],
            "tags": [V("string")],
            "candidates": [
                {
                    "run": V("int64"),
                    "planner": V("string"),
                    "cost": V("string"),
                    "seed": V("uint64"),
                    "length": V("float64"),
                    "planner_cost": V("float64"),
                    "cluster_size": V("int64"),
                }
            ],
            "paths": [[[V("float64")]]],
            "trails": [[[V("float64")]]],
        }
    )


def _row(ds: Any, item: Item, base: str) -> dict[str, Any]:
    def image(layout: str) -> Any:
        files = item.images.get(layout)
        if not files:
            return None
        paths = ds.images(item).paths(layout)
        return [{"bytes": p.read_bytes(), "path": p.name} for p in paths]

    single = {lay: image(lay) for lay in LAYOUT_COLUMNS}
    geometry = ds.geometry(item)
    rec = item.to_record()
    return {
        "id": item.id,
        "problem_id": item.problem_id,
        "base_problem": base,
        "scene": item.scene,
        "task": item.task,
        "preference_type": item.preference_type,
        "preference": item.preference,
        "instruction": item.instruction,
        "colours": list(item.colours),
        "truth_colour": item.truth_colour,
        "truth_position": int(item.truth_position),
        "scores": [None if v is None else float(v) for v in item.scores],
        "margin": None if item.margin is None else float(item.margin),
        "source": item.source,
        "start": [float(v) for v in item.start],
        "goal": [float(v) for v in item.goal],
        **{col: (single[lay][0] if single[lay] else None) for lay, col in LAYOUT_COLUMNS.items()},
        "image_multi": image("multi") or [],
        "visibility_single": list(item.visibility.get("single", ())),
        "visibility_single_top": list(item.visibility.get("single_top", ())),
        "tags": list(item.tags),
        "candidates": [
            {
                "run": int(c["run"]),
                "planner": str(c["planner"]),
                "cost": str(c["cost"]),
                "seed": int(c["seed"]),  # a u64, kept as text in the JSON records
                "length": float(c["length"]),
                "planner_cost": None if c.get("planner_cost") is None else float(c["planner_cost"]),
                "cluster_size": int(c["cluster_size"]),
            }
            for c in rec["candidates"]
        ],
        "paths": [p.tolist() for p in geometry["paths"]],
        "trails": [t.tolist() for t in geometry["trails"]],
    }


def test_size(n_items: int) -> int:
    """The test split's size for a task of ``n_items``: the study's 28 of 126, even (half
    proximity, half style)."""
    n = int(round(n_items * STUDY_TEST / STUDY_ITEMS))
    return max(2, n - n % 2) if n_items >= 4 else 0


def export_hub(
    dataset: str | Path,
    out: str | Path,
    *,
    shard_items: int = 200,
    task: str | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Writes the Hub folder (see the module docs); returns ``{"splits": {config/split: rows},
    "shards": n, "held_out": {task: items in neither split}}``."""
    try:
        import datasets
    except ImportError:
        raise SettingsError("export-hub needs the datasets package: pip install 'vlmplan[hub]'") from None
    from .dataset import Dataset
    from .dataset.build import BUILD_STATS
    from .export import base_problem

    dest = Path(out)
    if dest.exists():
        raise StorageError(f"{dest} exists; export-hub writes a new directory (remove it or choose another OUT)")
    if isinstance(shard_items, bool) or not isinstance(shard_items, int) or shard_items < 1:
        raise SettingsError(f"shard_items must be a positive integer, got {shard_items!r}")
    ds = Dataset(dataset)
    tasks = sorted({i.task for i in ds if task is None or i.task == task}, key=("navigation", "manipulation").index)
    if not tasks:
        raise SettingsError(f"the dataset has no {task or ''} items to export")
    import pyarrow as pa
    import pyarrow.parquet as pq

    features = _features(datasets)
    schema = features.arrow_schema
    summary: dict[str, Any] = {"splits": {}, "shards": 0, "held_out": {}}
    configs, infos, split_counts = [], [], {}
    tmp = dest.with_name(f".{dest.name}.partial")
    if tmp.exists():
        import shutil

        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for t in tasks:
        items = [i for i in ds if i.task == t]
        train, test = split_by_problem(items, len(items), test_size(len(items)), seed)
        summary["held_out"][t] = len(items) - len(train) - len(test)
        files, split_info = [], []
        for split, rows in (("train", train), ("test", test)):
            n_shards = max(1, -(-len(rows) // shard_items))
            n_bytes = 0
            for s in range(n_shards):
                chunk = rows[s * shard_items : (s + 1) * shard_items]
                # pyarrow with the features' schema (its metadata tells `datasets` the features)
                table = pa.Table.from_pylist([_row(ds, it, base_problem(it)) for it in chunk], schema=schema)
                path = tmp / t / f"{split}-{s:05d}-of-{n_shards:05d}.parquet"
                path.parent.mkdir(parents=True, exist_ok=True)
                pq.write_table(table, path)
                n_bytes += int(table.nbytes)
                summary["shards"] += 1
            files.append({"split": split, "path": f"{t}/{split}-*.parquet"})
            split_info.append({"name": split, "num_bytes": n_bytes, "num_examples": len(rows)})
            summary["splits"][f"{t}/{split}"] = len(rows)
            split_counts[(t, split)] = Counter(i.preference_type for i in rows)
        configs.append({"config_name": t, "data_files": files, **({"default": True} if t == tasks[0] else {})})
        infos.append({"config_name": t, "features": features._to_yaml_list(), "splits": split_info})
    stats_path = ds.root / BUILD_STATS
    stats = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
    (tmp / "README.md").write_text(_card(ds, configs, infos, split_counts, summary, stats))
    tmp.rename(dest)
    return summary


def _card(ds: Any, configs: list, infos: list, split_counts: dict, summary: dict, stats: dict) -> str:
    import yaml

    from ._core import __version__

    n = len(ds)
    size = "n<1K" if n < 1000 else "1K<n<10K" if n < 10_000 else "10K<n<100K"
    meta = {
        "license": LICENSE,
        "pretty_name": f"vlmplan motion preferences ({(ds.config.name if ds.config else 'dataset')})",
        "language": ["en"],
        "task_categories": ["visual-question-answering", "image-text-to-text"],
        "tags": ["robotics", "motion-planning", "vision-language-models", "synthetic", "preferences"],
        "size_categories": [size],
        "configs": configs,
        "dataset_info": infos,
    }
    cfg = ds.config.to_dict() if ds.config else {}
    comp = Counter((i.task, i.preference_type) for i in ds)
    lines = ["---", yaml.safe_dump(meta, sort_keys=False).strip(), "---", ""]
    lines += [
        f"# {meta['pretty_name']}",
        "",
        'Robot motion planning with language preferences: each row is one instruction ("Go to the bed, '
        'staying away from the lamp") over one image set of **k candidate paths drawn as dotted trails in '
        "named colours**, and the colour of the path the instruction asks for. A vision-language model is "
        "asked to score the trails and name the best colour; `truth_colour` is the answer.",
        "",
        f"Generated by vlmplan {__version__} (`vlmplan dataset build`, then "
        "`vlmplan dataset export-hub`); nothing here was labelled by hand unless `source` is `human`.",
        "",
        "## Composition",
        "",
        "| config | split | rows | proximity | style |",
        "|---|---|---:|---:|---:|",
    ]
    for (t, split), c in split_counts.items():
        lines.append(f"| {t} | {split} | {sum(c.values())} | {c.get('proximity', 0)} | {c.get('style', 0)} |")
    lines += [
        "",
        "Whole dataset: "
        + ", ".join(f"{t} {p} {v}" for (t, p), v in sorted(comp.items()))
        + f" ({n} items). Splits are **by base problem** (as `vlmplan export-sft`): every jitter of a test "
        "problem's start and goal, and so every image of it, is in the test split only; the test split is half "
        "proximity, half style. Items of a test base problem beyond the test split's count are in neither split: "
        + ", ".join(f"{t} {v}" for t, v in summary["held_out"].items())
        + ".",
        "",
        "## Columns",
        "",
        "- `image_single` (all trails, perspective camera), `image_single_top` (from above), `image_multi` "
        "(one image per trail, in colour order), `image_gallery` (one row of robot frames per trail): PNG, "
        "embedded (`datasets.Image`, decoded to PIL images).",
        "- `instruction`, `preference` (the rule, e.g. `away_from(lamp_1)`), `preference_type` (`proximity` or "
        "`style`), `colours` (trail colours, in palette order), `truth_colour` / `truth_position`, `scores` (the "
        "rule's score per colour; null: the rule cannot credit that trail), `margin` (how far the truth is ahead).",
        "- `candidates` (per colour: planner run, planner, cost, seed, length, cluster size), `paths` (joint or "
        "base path per colour) and `trails` (the drawn workspace trail per colour: what the rule judged), "
        "`visibility_single` / `visibility_single_top` (share of each trail's dots on top in those images), "
        "`tags` (objects labelled in the images), `start`, `goal`, `scene`, `problem_id`, `base_problem`.",
        "",
        "## How it was generated",
        "",
        "Per problem (a built-in problem or a seeded jitter of its start and goal): "
        f"{cfg.get('n_candidates', '?')} candidate paths from BiRRT and PRM planners (Rust), K-means "
        f"clustering to k = {cfg.get('k', '?')} shown candidates (one real path per cluster), every preference "
        "rule judged on the drawn trails (a rule that is moot or tied gives no item), the trails' z-order, "
        "object tags and cameras chosen, and each trail's visible share measured: an item whose true trail shows "
        f"under {cfg.get('min_visible', {}).get('truth', 0.7):.0%} (its runner-up under "
        f"{cfg.get('min_visible', {}).get('rival', 0.5):.0%}) in a single image is dropped. Images are rendered "
        "with PyBullet's TinyRenderer (Pillow overlay); true colours are balanced over palette positions.",
        "",
        "Build config:",
        "",
        "```json",
        json.dumps({k: v for k, v in cfg.items() if k not in ("problems", "annotations")}, indent=1),
        "```",
    ]
    if stats:
        rej = stats.get("rejections", {})
        lines += [
            "",
            f"The build planned {stats.get('planned', '?')} problems for "
            + ", ".join(f"{v} {t}" for t, v in stats.get("problems_with_items", {}).items())
            + " image sets with items. Preferences rejected, by reason (top 5 per task): "
            + "; ".join(f"{t}: " + ", ".join(f"{k} {v}" for k, v in list(r.items())[:5]) for t, r in rej.items())
            + ".",
        ]
    lines += [
        "",
        "## Differences from the study",
        "",
        "The composition follows *Evaluating VLMs' Spatial Reasoning Over Robot Motion: A Step Towards Robot "
        "Planning with Motion Preferences* (558 items: 126 "
        "navigation, 90 proximity + 36 style, over five homes; 432 manipulation, 258 + 174, over tabletops; "
        "fine-tuning on 98 navigation items, testing on 14 + 14). Where this dataset differs:",
        "",
        "- **Scenes**: the study rendered iGibson homes with BEHAVIOR objects (realistic furniture); these are "
        "vlmplan's built-in floor plans and tables of boxes and cylinders, rendered by PyBullet's TinyRenderer, "
        "so the objects an instruction names carry drawn label tags.",
        "- **Truth**: each item's true path is the one a geometric rule picks on the drawn trails, with absolute "
        "and relative margins; moot, tied and hidden cases are dropped rather than labelled.",
        "- **Candidates**: vlmplan's planners and clustering, seeded; every item can be regenerated exactly "
        "(`vlmplan dataset build` with the config above).",
        "- **Splits**: the study's 98 / 28 fine-tuning split is navigation only; here every task has a train and "
        "a test split by base problem, the test share the study's (28 of 126).",
        "- **Models**: no model answers are included; the study's zero-shot accuracies (Qwen2.5-VL-72B 71.4% "
        "navigation, 65.5% manipulation, single image) are for its images, not these.",
        "",
        "## Loading",
        "",
        "```python",
        "from datasets import load_dataset",
        'ds = load_dataset("parquet", data_files={"train": "navigation/train-*.parquet", '
        '"test": "navigation/test-*.parquet"})',
        'ds["test"][0]["image_single"]  # a PIL image',
        "```",
        "",
        f"Licence: {LICENSE} (the code that generated it is vlmplan's, Apache-2.0; the scenes and images are "
        "generated, the Franka Panda and Husky models come from pybullet_data).",
        "",
    ]
    return "\n".join(lines)
