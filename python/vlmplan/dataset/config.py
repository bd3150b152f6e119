"""What a dataset build makes: :class:`DatasetConfig` (validated, every field named in its errors)
and :data:`DEFAULT_CONFIG`, the reference study's composition."""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import DatasetConfigError
from ..problems import TASKS
from ..render.layouts import LAYOUTS, ImageSettings

#: Preference types a quota can ask for.
TYPES = ("proximity", "style")


#: The reference study's composition: 126 navigation items (90 proximity, 36 style) over the five
#: homes and 432 manipulation items (258 proximity, 174 style) over the three tables.
DEFAULT_CONFIG: dict[str, Any] = {
    "name": "default",
    "seed": 0,
    "n_candidates": 50,
    "k": 6,
    "quotas": {"navigation": {"proximity": 90, "style": 36}, "manipulation": {"proximity": 258, "style": 174}},
    "max_items_per_problem": 6,
    "problems": None,
    "max_problems": 2000,
    "jitter": {"position": 0.5, "angle": 0.15},
    "layouts": ["single", "single_top", "multi", "gallery"],
    "width": 640,
    "height": 480,
    "gallery_width": 1024,
    "gallery_frames": 4,
    "tags": "named",
    "min_visible": {"truth": 0.7, "rival": 0.5},
    "annotations": None,
}


def _int(v: Any, name: str, lo: int = 0) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise DatasetConfigError(f"config field '{name}' must be an integer >= {lo}, got {v!r}")
    return v


def _num(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise DatasetConfigError(f"config field '{name}' must be a finite number >= 0, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class DatasetConfig:
    """What to build (see :data:`DEFAULT_CONFIG` for the defaults and the module docs)."""

    name: str = "default"
    seed: int = 0
    n_candidates: int = 50
    k: int = 6
    quotas: dict = field(default_factory=lambda: copy.deepcopy(DEFAULT_CONFIG["quotas"]))
    max_items_per_problem: int = 6
    problems: list | None = None  # built-in problem names used as bases (None: all)
    max_problems: int = 2000  # per task: give up (error) if quotas unmet by then
    jitter: dict = field(default_factory=lambda: dict(DEFAULT_CONFIG["jitter"]))
    layouts: list = field(default_factory=lambda: list(DEFAULT_CONFIG["layouts"]))
    width: int = 640
    height: int = 480
    gallery_width: int = 1024
    gallery_frames: int = 4
    tags: str = "named"  # object labels drawn in the images: named | all | none
    #: an item's true trail / runner-up must keep these shares of their dots on top (see showing)
    min_visible: dict = field(default_factory=lambda: dict(DEFAULT_CONFIG["min_visible"]))
    annotations: str | None = None
    base_dir: str | None = field(default=None, compare=False)  # resolves a relative annotations path

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise DatasetConfigError(f"config field 'name' must be a non-empty string, got {self.name!r}")
        _int(self.seed, "seed")
        _int(self.n_candidates, "n_candidates", 2)
        _int(self.k, "k", 2)
        if self.k > self.n_candidates:
            raise DatasetConfigError(
                f"config field 'k' ({self.k}) must not exceed 'n_candidates' ({self.n_candidates})"
            )
        if not isinstance(self.quotas, dict):
            raise DatasetConfigError("config field 'quotas' must be an object {task: {type: count}}")
        for task, q in self.quotas.items():
            if task not in TASKS:
                raise DatasetConfigError(f"config field 'quotas' has unknown task '{task}'; use {list(TASKS)}")
            if not isinstance(q, dict):
                raise DatasetConfigError(f"config field 'quotas.{task}' must be an object {{type: count}}")
            for t, n in q.items():
                if t not in TYPES:
                    raise DatasetConfigError(f"config field 'quotas.{task}' has unknown type '{t}'; use {list(TYPES)}")
                _int(n, f"quotas.{task}.{t}")
        if sum(n for q in self.quotas.values() for n in q.values()) == 0:
            raise DatasetConfigError("config field 'quotas' asks for no items")
        _int(self.max_items_per_problem, "max_items_per_problem", 1)
        _int(self.max_problems, "max_problems", 1)
        if self.problems is not None:
            if not isinstance(self.problems, list) or not self.problems:
                raise DatasetConfigError(
                    "config field 'problems' must be null or a non-empty list of built-in problem names "
                    "and problem objects ({scene_file or scene, start, goal, ...})"
                )
            names = [problem_spec_name(p, i) for i, p in enumerate(self.problems)]
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise DatasetConfigError(f"config field 'problems' names {dup} more than once")
        if not isinstance(self.jitter, dict):
            raise DatasetConfigError("config field 'jitter' must be an object {position, angle}")
        for key, v in self.jitter.items():
            if key not in ("position", "angle"):
                raise DatasetConfigError(f"config field 'jitter' has unknown key '{key}'; use position, angle")
            _num(v, f"jitter.{key}")
        if not isinstance(self.layouts, list) or not self.layouts:
            raise DatasetConfigError(f"config field 'layouts' must be a non-empty list of {list(LAYOUTS)}")
        for lay in self.layouts:
            if lay not in LAYOUTS:
                raise DatasetConfigError(f"config field 'layouts' has unknown layout {lay!r}; use {list(LAYOUTS)}")
        for key in ("width", "height", "gallery_width"):
            _int(getattr(self, key), key, 16)
        _int(self.gallery_frames, "gallery_frames", 2)
        if not isinstance(self.min_visible, dict) or set(self.min_visible) - {"truth", "rival"}:
            raise DatasetConfigError("config field 'min_visible' must be an object {truth, rival} of shares in [0, 1]")
        for key, v in self.min_visible.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
                raise DatasetConfigError(f"config field 'min_visible.{key}' must be a share in [0, 1], got {v!r}")
        if self.tags not in ("named", "all", "none"):
            raise DatasetConfigError(f"config field 'tags' must be named, all or none, got {self.tags!r}")
        if self.annotations is not None and not isinstance(self.annotations, str):
            raise DatasetConfigError(
                f"config field 'annotations' must be null or a file path, got {self.annotations!r}"
            )

    # -- construction
    @classmethod
    def default(cls) -> DatasetConfig:
        return cls.from_dict(DEFAULT_CONFIG)

    @classmethod
    def from_dict(cls, d: Any, base_dir: str | None = None) -> DatasetConfig:
        if not isinstance(d, dict):
            raise DatasetConfigError(f"a dataset config must be a JSON object, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)} - {"base_dir"}
        unknown = sorted(set(d) - names)
        if unknown:
            raise DatasetConfigError(f"unknown config field(s) {unknown}; known fields: {sorted(names)}")
        d = copy.deepcopy(d)
        if isinstance(d.get("problems"), list):  # user problems: checked, their scenes read in
            d["problems"] = [resolve_problem_spec(p, i, base_dir) for i, p in enumerate(d["problems"])]
        if isinstance(d.get("jitter"), dict):
            d["jitter"] = {**DEFAULT_CONFIG["jitter"], **d["jitter"]}
        if isinstance(d.get("min_visible"), dict):
            d["min_visible"] = {**DEFAULT_CONFIG["min_visible"], **d["min_visible"]}
        return cls(**d, base_dir=base_dir)

    @classmethod
    def from_file(cls, path: str | Path) -> DatasetConfig:
        from .._util import read_json_file

        p = Path(path)
        d = read_json_file(p, "dataset config", DatasetConfigError)
        return cls.from_dict(d, base_dir=str(p.resolve().parent))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("base_dir")
        return d

    def annotations_path(self) -> Path | None:
        if self.annotations is None:
            return None
        p = Path(self.annotations)
        if not p.is_absolute() and self.base_dir is not None:
            p = Path(self.base_dir) / p
        return p

    def quota(self, task: str) -> dict[str, int]:
        q = self.quotas.get(task, {})
        return {t: int(q.get(t, 0)) for t in TYPES}

    def image_settings(self) -> ImageSettings:
        """The layouts' sizes."""
        return ImageSettings(self.width, self.height, self.gallery_width, self.gallery_frames)


#: Fields of a user problem in a config's ``problems``.
SPEC_FIELDS = {
    "navigation": {"name", "task", "scene", "scene_file", "start", "goal", "robot_radius"},
    "manipulation": {
        "name",
        "task",
        "scene",
        "scene_file",
        "start",
        "goal",
        "base",
        "base_yaw",
        "finger_opening",
        "resolution",
        "margin",
    },
}


def problem_spec_name(spec: Any, index: int) -> str:
    """The name a config's problem goes by (a built-in's own, or a user problem's ``name``)."""
    if isinstance(spec, str):
        return spec
    if isinstance(spec, dict):
        return str(spec.get("name") or f"{(spec.get('scene') or {}).get('name', 'scene')}/problem_{index}")
    raise DatasetConfigError(f"config field 'problems[{index}]' must be a built-in problem name or an object")


def resolve_problem_spec(spec: Any, index: int, base_dir: str | None) -> Any:
    """A config problem checked: a built-in name that exists, or a user problem
    ``{"scene_file" | "scene", "start", "goal", ...}`` (navigation: ``robot_radius``; arm:
    ``"task": "manipulation"``, ``base``, ``base_yaw``, ...) whose scene file is read in (so the
    stored config holds the scene itself) and whose start and goal are collision-free."""
    from .. import scenes
    from ..errors import VlmplanError
    from ..problems import PROBLEM_CLASSES, problem_from_dict

    where = f"config field 'problems[{index}]'"
    if isinstance(spec, str):
        if spec not in set(scenes.problem_names()):
            raise DatasetConfigError(
                f"{where}: no built-in problem '{spec}'; choose from {scenes.problem_names()} "
                "or give a problem object with a scene file"
            )
        return spec
    if not isinstance(spec, dict):
        raise DatasetConfigError(f"{where} must be a built-in problem name or an object, got {spec!r}")
    task = spec.get("task", "navigation")
    if task not in SPEC_FIELDS:
        raise DatasetConfigError(f"{where}.task must be one of {list(SPEC_FIELDS)}, got {task!r}")
    unknown = sorted(set(spec) - SPEC_FIELDS[task])
    if unknown:
        raise DatasetConfigError(f"{where} ({task}) has unknown fields {unknown}; known: {sorted(SPEC_FIELDS[task])}")
    out = dict(spec, task=task)
    if "scene_file" in out:
        path = Path(out.pop("scene_file"))
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        try:
            out["scene"] = scenes.load_file(path).to_dict()
        except VlmplanError as e:
            raise DatasetConfigError(f"{where}: {e}") from None
    if "scene" not in out:
        raise DatasetConfigError(f"{where} needs a 'scene_file' (or an inline 'scene')")
    for key in ("start", "goal"):
        if key not in out:
            raise DatasetConfigError(f"{where} needs '{key}'")
    out.setdefault("name", problem_spec_name(out, index))
    fields = {k: v for k, v in out.items() if k not in ("name",)}
    try:
        problem = problem_from_dict(fields, where)
        for key in ("start", "goal"):
            q = getattr(problem, key)
            if not problem.is_free(q):
                hit = problem.world.collisions(list(q))
                what = f"is in collision with {', '.join(hit)}" if hit else "is out of bounds"
                raise DatasetConfigError(f"{where}: the {key} {list(q)} {what}")
    except DatasetConfigError:
        raise
    except VlmplanError as e:
        raise DatasetConfigError(f"{where}: {e}") from None
    assert task in PROBLEM_CLASSES
    return out


def as_config(config: Any) -> DatasetConfig:
    """A :class:`DatasetConfig` from a config, a dict, a JSON file path, or None (the default)."""
    if config is None:
        return DatasetConfig.default()
    if isinstance(config, DatasetConfig):
        return config
    if isinstance(config, dict):
        return DatasetConfig.from_dict(config)
    return DatasetConfig.from_file(config)
