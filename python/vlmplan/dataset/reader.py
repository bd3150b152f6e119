"""Reading a built dataset: :class:`Dataset` — its items, problems, shown candidates (joint paths
and workspace trails), images, config and human annotations. ``vlmplan eval``, ``report``,
``serve`` and ``export-sft`` read datasets only through it."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DatasetError, SettingsError
from ..planning import Candidate
from ..problems import Problem, problem_from_dict
from ..records import ImageSet, Item, PlanRecord
from ..scoring import Shown
from .build import annotations_file, stored_config
from .config import DatasetConfig
from .manifest import MANIFEST, read_manifest
from .tasks import plan_path, read_json


class DatasetImages:
    """The image files of one item (:class:`vlmplan.scoring.ImageSource`): ``png(layout)`` reads
    them; ``path(layout)`` gives their paths."""

    def __init__(self, root: Path, images: ImageSet) -> None:
        self.root, self.set = root, images

    def paths(self, layout: str) -> list[Path]:
        files = self.set.get(layout)
        if not files:
            raise SettingsError(
                f"this dataset has no '{layout}' images; build it with '{layout}' in the config's 'layouts'"
            )
        return [self.root / f for f in ((files,) if isinstance(files, str) else files)]

    def png(self, layout: str) -> list[bytes]:
        out = []
        for p in self.paths(layout):
            try:
                out.append(p.read_bytes())
            except OSError as e:
                raise DatasetError(f"cannot read image {p}: {e.strerror}; rebuild the dataset") from None
        return out


class Dataset:
    """A dataset directory written by ``vlmplan dataset build`` (or its ``manifest.jsonl``).

    ``len(ds)``, ``for item in ds``, ``ds[item_id]`` give :class:`~vlmplan.records.Item` objects;
    :meth:`problem`, :meth:`candidates`, :meth:`shown` and :meth:`images` open what an item shows.
    """

    def __init__(self, path: str | Path) -> None:
        root = Path(path)
        if root.name == MANIFEST and root.is_file():
            root = root.parent
        if not root.is_dir():
            raise DatasetError(
                f"cannot read manifest {root / MANIFEST}: the dataset directory {root} does not exist; "
                f"build one with `vlmplan dataset build --out {root}`"
            )
        if not (root / MANIFEST).is_file():
            raise DatasetError(
                f"cannot read manifest {root / MANIFEST}: {root} has no {MANIFEST}; build the dataset "
                f"with `vlmplan dataset build --out {root}`"
            )
        self.root = root
        self._items: list[Item] | None = None
        self._by_id: dict[str, Item] = {}
        self._plan = lru_cache(maxsize=64)(self._read_plan)
        # one problem object per key: its collision world (~35 ms to build for the Panda) is built once
        self._problem = lru_cache(maxsize=64)(self._read_problem)

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, {len(self)} items)"

    # -- items
    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    @property
    def items(self) -> list[Item]:
        if self._items is None:
            self._items = read_manifest(self.manifest_path)
            self._by_id = {i.id: i for i in self._items}
        return self._items

    def reload(self) -> None:
        """Forget what was read (the manifest was rebuilt)."""
        self._items = None
        self._plan.cache_clear()
        self._problem.cache_clear()

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self) -> Iterator[Item]:
        return iter(self.items)

    def _index(self) -> dict[str, Item]:
        self.items  # noqa: B018 - reads the manifest once
        return self._by_id

    def __contains__(self, item_id: object) -> bool:
        return item_id in self._index()

    def __getitem__(self, item_id: str) -> Item:
        by_id = self._index()
        try:
            return by_id[item_id]
        except KeyError:
            raise DatasetError(f"no item '{item_id}' in {self.root}") from None

    def fingerprint(self) -> str:
        """sha256 of the manifest's bytes: two runs on one fingerprint saw the same items and truths."""
        return hashlib.sha256(self.manifest_path.read_bytes()).hexdigest()

    # -- build inputs
    @property
    def config(self) -> DatasetConfig | None:
        """The config the dataset was built from (None for a directory without one)."""
        return stored_config(self.root)

    @property
    def annotations_file(self) -> Path:
        """The human-annotations file the builder imports for this dataset."""
        return annotations_file(self.root)

    def annotations(self) -> list[Any]:
        """The human annotations of :attr:`annotations_file` (none when it does not exist)."""
        from ..annotate import load_human_annotations

        p = self.annotations_file
        return load_human_annotations(p) if p.exists() else []

    # -- what an item shows
    def _read_plan(self, key: str) -> PlanRecord:
        raw = read_json(plan_path(self.root, key))
        if raw is None:
            raise DatasetError(f"plan record {key} of {self.root} is missing or unreadable; run the build again")
        return PlanRecord.from_record(raw)

    def plan(self, key: str) -> PlanRecord:
        """The plan record of a problem key (``nav_0007``)."""
        return self._plan(key)

    def _read_problem(self, key: str) -> Problem:
        rec = self.plan(key)
        if rec.problem is None:
            raise DatasetError(f"plan record {rec.key} holds no problem ({rec.status})")
        return problem_from_dict(rec.problem, f"plan record {rec.key}: problem")

    def problem(self, item: Item | str) -> Problem:
        """The planning problem of an item (or of a problem key); the same object for the items of
        one image set (so its collision world is built once)."""
        return self._problem(item.problem_key if isinstance(item, Item) else item)

    def geometry(self, item: Item) -> dict[str, list[np.ndarray]]:
        """The item's shown geometry in colour order, as stored with its image set:
        ``{"paths": [joint/base path per colour], "trails": [drawn workspace trail per colour]}``."""
        if item.geometry is None:
            raise DatasetError(f"item {item.id} has no geometry file; rebuild the dataset with this version")
        p = self.root / item.geometry
        try:
            with np.load(p, allow_pickle=False) as z:
                paths = [z[f"path_{i}"] for i in range(item.k)]
                trails = [z[f"trail_{i}"] for i in range(item.k)]
        except (OSError, KeyError, ValueError) as e:
            raise DatasetError(f"cannot read geometry {p}: {e}; rebuild the dataset") from None
        return {"paths": paths, "trails": trails}

    def candidates(self, item: Item) -> list[Candidate]:
        """The item's shown candidates in its colour order, with their joint paths and the very
        trails the images draw (read from its geometry file)."""
        g = self.geometry(item)
        return [
            Candidate(
                c.run,
                path,
                c.planner,
                c.cost,
                c.seed,
                float(c.length or 0.0),
                0.0,
                0,
                float(c.planner_cost or 0.0),
                trail,
            )
            for c, path, trail in zip(item.candidates, g["paths"], g["trails"])
        ]

    def images(self, item: Item) -> DatasetImages:
        """The item's image files."""
        return DatasetImages(self.root, item.images)

    def shown(self, item: Item) -> Shown:
        """What a scorer is shown for the item: problem, candidates, colours and images."""
        return Shown(self.problem(item), tuple(self.candidates(item)), item.colours, self.images(item))

    def file(self, relative: str) -> Path:
        """A file of the dataset by its path relative to the root (as items name images)."""
        return self.root / relative
