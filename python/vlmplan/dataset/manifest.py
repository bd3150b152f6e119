"""The manifest of a built dataset: ``manifest.jsonl`` (one :class:`~vlmplan.records.Item` per line)
and ``manifest.parquet`` (the same rows), assembled at the end of every build from the item
records in stream order (navigation first), with human annotations merged in.

Human annotations (a CSV/JSONL file read by :func:`vlmplan.annotate.load_human_annotations`) are
matched by ``problem_id``; one whose instruction equals an automatic item's replaces that item's
truth (its ``source`` becomes ``"human"``), any other is appended to the problem's items as a
``"human"`` item with a stable id (:func:`human_item_id`); of two annotations of one problem with
the same instruction the later counts.
"""

from __future__ import annotations

import hashlib
import io
import json
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from ..errors import AnnotationError, DatasetError
from ..records import Item
from .storage import Storage, open_storage
from .tasks import items_rel

MANIFEST = "manifest.jsonl"
MANIFEST_PARQUET = "manifest.parquet"


def instruction_key(instruction: str) -> str:
    """An instruction as annotations are matched: case and runs of whitespace ignored."""
    return " ".join(instruction.split()).lower()


def human_item_id(key: str, instruction: str) -> str:
    """The id of a human item (an annotation with a new instruction): stable under edits and
    reordering of the annotations file, so eval records keep pointing at the same item."""
    digest = hashlib.sha1(instruction_key(instruction).encode()).hexdigest()[:8]
    return f"{key}_h{digest}"


def merge_human(items: list[Item], annotations: Iterable[Any], key: str) -> list[Item]:
    """A problem's items with its human annotations merged in (see the module docs)."""
    items = list(items)
    colours = items[0].colours
    by_text = {instruction_key(it.instruction): n for n, it in enumerate(items)}
    latest: dict[str, Any] = {}
    for a in annotations:  # the same instruction annotated twice: the later line wins (first place kept)
        latest[instruction_key(a.instruction)] = a
    for a in latest.values():
        if a.colour not in colours:
            raise AnnotationError(
                f"annotation for {a.problem_id}: colour '{a.colour}' is not shown; colours are {list(colours)}"
            )
        pos = colours.index(a.colour)
        hit = by_text.get(instruction_key(a.instruction))
        if hit is not None:
            items[hit] = items[hit].replace(truth_colour=a.colour, truth_position=pos, source="human")
            continue
        items.append(
            items[0].replace(
                id=human_item_id(key, a.instruction),
                preference_type="human",
                preference=None,
                instruction=a.instruction,
                truth_colour=a.colour,
                truth_position=pos,
                scores=(),
                margin=None,
                source="human",
            )
        )
    return items


def assemble(out: Path | Storage, keys: Sequence[str], human: Sequence[Any]) -> tuple[Path | str, int]:
    """Writes the manifest of the problems ``keys`` (in order) with ``human`` annotations merged
    into ``out`` (a directory or a :class:`~vlmplan.dataset.storage.Storage`); returns its path
    (local) or URL and the number of items."""
    storage = open_storage(out if isinstance(out, Storage) else str(out))
    rows: list[Item] = []
    by_pid: dict[str, list] = defaultdict(list)
    for h in human:
        by_pid[h.problem_id].append(h)
    seen_pids = set()
    for key in keys:
        rec = storage.read_json(items_rel(key))
        if rec is None:
            raise DatasetError(f"item record {key} is missing or unreadable; run the build again")
        items = [Item.from_record(i) for i in rec["items"]]
        if items and items[0].problem_id in by_pid:
            seen_pids.add(items[0].problem_id)
            items = merge_human(items, by_pid[items[0].problem_id], key)
        rows += items
    unknown = sorted(set(by_pid) - seen_pids)
    if unknown:
        raise AnnotationError(f"annotations name problem id(s) not in the dataset: {unknown[:5]}")
    records = [r.to_record() for r in rows]
    lines = "".join(json.dumps(r, ensure_ascii=False, separators=(",", ":")) + "\n" for r in records)
    storage.write_bytes(MANIFEST, lines.encode())
    import pyarrow as pa
    import pyarrow.parquet as pq

    buf = io.BytesIO()
    pq.write_table(pa.Table.from_pylist(records), buf)
    storage.write_bytes(MANIFEST_PARQUET, buf.getvalue())
    where = storage.path(MANIFEST) if storage.local is not None else f"{storage.spec().rstrip('/')}/{MANIFEST}"
    return where, len(rows)


def read_manifest(path: str | Path) -> list[Item]:
    """The items of a manifest (``manifest.jsonl``, or the dataset directory holding one)."""
    p = Path(path)
    if p.is_dir():
        p = p / MANIFEST
    try:
        lines = p.read_text().splitlines()
    except FileNotFoundError:
        raise DatasetError(
            f"no manifest at {p}; build the dataset with `vlmplan dataset build --out {p.parent}`"
        ) from None
    except OSError as e:
        raise DatasetError(f"cannot read manifest {p}: {e.strerror}") from None
    items = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            items.append(Item.from_record(json.loads(line)))
        except json.JSONDecodeError as e:
            raise DatasetError(f"{p} line {n}: not valid JSON ({e.msg}); rebuild the dataset") from None
        except DatasetError as e:
            raise DatasetError(f"{p} line {n}: {e}") from None
    return items


def load_manifest(path: str | Path) -> list[dict]:
    """The items of a manifest as plain dicts (the JSON lines; for ``datasets`` users and scripts)."""
    return [i.to_record() for i in read_manifest(path)]
