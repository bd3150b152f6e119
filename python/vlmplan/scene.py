"""Scenes, declared once as plain data.

A :class:`Scene` is a floor rectangle and a list of labelled objects. The same declaration feeds
the Rust collision world (through :func:`Scene.core_objects`) and, later, PyBullet for rendering,
so a table is never described twice.

Conventions: metres and radians; ``center`` is the geometric centre of the shape, ``size`` its
full extents, cylinders stand upright along z, ``yaw`` turns the object about z. A :class:`Mesh`
is the convex hull of its ``vertices`` (given relative to ``center``, before ``yaw``).

Labels are the words users say ("table", "chair"); a label may repeat, and objects then get
distinct ids (``chair_1``, ``chair_2``) unless ids are given.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .errors import SceneError

Vec3 = tuple[float, float, float]
RGBA = tuple[float, float, float, float]


def _vec(value: Any, n: int, where: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise SceneError(f"{where} must be {n} numbers, got {value!r}") from None
    if len(out) != n:
        raise SceneError(f"{where} must be {n} numbers, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise SceneError(f"{where} must be finite, got {value!r}")
    return out


def _positive(value: Any, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SceneError(f"{where} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise SceneError(f"{where} must be positive and finite, got {value!r}")
    return v


@dataclass
class SceneObject:
    """Fields common to every object. Use the concrete classes :class:`Box`, :class:`Cylinder`,
    :class:`Sphere` and :class:`Mesh`."""

    label: str
    center: Vec3
    yaw: float = 0.0
    color: RGBA | None = None
    obstacle: bool = True
    id: str | None = None

    kind: ClassVar[str] = ""

    def _check_common(self, where: str) -> None:
        if not isinstance(self.label, str) or not self.label.strip():
            raise SceneError(f"{where}: label must be a non-empty string, got {self.label!r}")
        if self.id is not None and (not isinstance(self.id, str) or not self.id.strip()):
            raise SceneError(f"{where}.id must be a non-empty string (or omitted), got {self.id!r}")
        if not isinstance(self.obstacle, (bool, np.bool_)):
            raise SceneError(f"{where}.obstacle must be true or false, got {self.obstacle!r}")
        self.center = _vec(self.center, 3, f"{where}.center")  # type: ignore[assignment]
        try:
            self.yaw = float(self.yaw)
        except (TypeError, ValueError):
            raise SceneError(f"{where}.yaw must be a number, got {self.yaw!r}") from None
        if not math.isfinite(self.yaw):
            raise SceneError(f"{where}.yaw must be finite")
        if self.color is not None:
            if isinstance(self.color, (str, bytes)) or not hasattr(self.color, "__iter__"):
                raise SceneError(f"{where}.color must be 4 numbers (RGBA in [0, 1]), got {self.color!r}")
            c = _vec(self.color, 4, f"{where}.color")
            if not all(0.0 <= v <= 1.0 for v in c):
                raise SceneError(f"{where}.color must be RGBA in [0, 1], got {self.color!r}")
            self.color = c  # type: ignore[assignment]
        self.obstacle = bool(self.obstacle)

    def check(self, where: str) -> None:
        self._check_common(where)

    def shape_fields(self) -> dict[str, Any]:
        raise NotImplementedError

    def half_height(self) -> tuple[float, float]:  # pragma: no cover - overridden
        """How far the shape reaches below and above its centre (metres)."""
        raise NotImplementedError

    def half_width(self, direction: tuple[float, float]) -> float:  # pragma: no cover - overridden
        """How far the object reaches from its centre along a unit planar ``direction`` (the
        larger of the two sides; what the top view shows of it across a line)."""
        raise NotImplementedError

    def z_range(self) -> tuple[float, float]:
        """The lowest and highest z the object occupies (metres)."""
        below, above = self.half_height()
        return self.center[2] - below, self.center[2] + above

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "kind": self.kind,
            "id": self.id,
            "label": self.label,
            "center": list(self.center),
            "yaw": self.yaw,
        }
        d.update(self.shape_fields())
        d["color"] = list(self.color) if self.color is not None else None
        d["obstacle"] = self.obstacle
        return d


@dataclass
class Box(SceneObject):
    """A box with full extents ``size`` (x, y, z before yaw)."""

    size: Vec3 = (1.0, 1.0, 1.0)
    kind: ClassVar[str] = "box"

    def check(self, where: str) -> None:
        self._check_common(where)
        self.size = tuple(_positive(v, f"{where}.size") for v in _vec(self.size, 3, f"{where}.size"))  # type: ignore[assignment]

    def shape_fields(self) -> dict[str, Any]:
        return {"size": list(self.size)}

    def half_height(self) -> tuple[float, float]:
        return self.size[2] / 2, self.size[2] / 2

    def half_width(self, direction: tuple[float, float]) -> float:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        u, v = direction
        return abs(u * c + v * s) * self.size[0] / 2 + abs(-u * s + v * c) * self.size[1] / 2


@dataclass
class Cylinder(SceneObject):
    """An upright cylinder."""

    radius: float = 0.5
    height: float = 1.0
    kind: ClassVar[str] = "cylinder"

    def check(self, where: str) -> None:
        self._check_common(where)
        self.radius = _positive(self.radius, f"{where}.radius")
        self.height = _positive(self.height, f"{where}.height")

    def shape_fields(self) -> dict[str, Any]:
        return {"radius": self.radius, "height": self.height}

    def half_height(self) -> tuple[float, float]:
        return self.height / 2, self.height / 2

    def half_width(self, direction: tuple[float, float]) -> float:
        return self.radius


@dataclass
class Sphere(SceneObject):
    """A ball."""

    radius: float = 0.5
    kind: ClassVar[str] = "sphere"

    def check(self, where: str) -> None:
        self._check_common(where)
        self.radius = _positive(self.radius, f"{where}.radius")

    def shape_fields(self) -> dict[str, Any]:
        return {"radius": self.radius}

    def half_height(self) -> tuple[float, float]:
        return self.radius, self.radius

    def half_width(self, direction: tuple[float, float]) -> float:
        return self.radius


@dataclass
class Mesh(SceneObject):
    """The convex hull of ``vertices`` (relative to ``center``, before ``yaw``)."""

    vertices: Sequence[Vec3] = field(default_factory=list)
    kind: ClassVar[str] = "mesh"

    def check(self, where: str) -> None:
        self._check_common(where)
        try:
            verts = [_vec(v, 3, f"{where}.vertices[{i}]") for i, v in enumerate(self.vertices)]
        except TypeError:
            raise SceneError(f"{where}.vertices must be a list of (x, y, z) points") from None
        if len(verts) < 4:
            raise SceneError(f"{where}.vertices must hold at least 4 points spanning a volume, got {len(verts)}")
        self.vertices = verts  # type: ignore[assignment]

    def shape_fields(self) -> dict[str, Any]:
        return {"vertices": [list(v) for v in self.vertices]}

    def half_height(self) -> tuple[float, float]:
        zs = [v[2] for v in self.vertices]
        return -min(zs), max(zs)

    def half_width(self, direction: tuple[float, float]) -> float:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        u, v = direction
        return max(abs((x * c - y * s) * u + (x * s + y * c) * v) for x, y, _ in self.vertices)


ObjectType = Box | Cylinder | Sphere | Mesh
_KINDS: dict[str, type[SceneObject]] = {c.kind: c for c in (Box, Cylinder, Sphere, Mesh)}
#: The fields a scene file must give for each kind (the Python classes have defaults; a file
#: missing one is a mistake).
_SHAPE_FIELDS: dict[str, tuple[str, ...]] = {
    "box": ("size",),
    "cylinder": ("radius", "height"),
    "sphere": ("radius",),
    "mesh": ("vertices",),
}


@dataclass
class Scene:
    """A floor rectangle ``bounds = ((xmin, ymin), (xmax, ymax))`` and its objects."""

    name: str
    bounds: tuple[tuple[float, float], tuple[float, float]]
    objects: list[SceneObject] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise SceneError(f"scene name must be a non-empty string, got {self.name!r}")
        try:
            lo, hi = self.bounds
        except (TypeError, ValueError):
            raise SceneError(
                f"scene '{self.name}': bounds must be ((xmin, ymin), (xmax, ymax)), got {self.bounds!r}"
            ) from None
        lo = _vec(lo, 2, f"scene '{self.name}': bounds[0]")  # type: ignore[assignment]
        hi = _vec(hi, 2, f"scene '{self.name}': bounds[1]")  # type: ignore[assignment]
        if not (hi[0] > lo[0] and hi[1] > lo[1]):
            raise SceneError(f"scene '{self.name}': bounds must have xmax > xmin and ymax > ymin, got {self.bounds!r}")
        self.bounds = ((lo[0], lo[1]), (hi[0], hi[1]))
        self.objects = list(self.objects)
        (x0, y0), (x1, y1) = self.bounds
        for i, obj in enumerate(self.objects):
            if not isinstance(obj, SceneObject) or type(obj) is SceneObject:
                raise SceneError(
                    f"scene '{self.name}': objects[{i}] must be a Box, Cylinder, Sphere or Mesh, "
                    f"got {type(obj).__name__}"
                )
            obj.check(f"scene '{self.name}': objects[{i}] ('{obj.label}')")
            # an object wholly off the floor is almost surely a typo in its centre or the bounds
            hx, hy = obj.half_width((1.0, 0.0)), obj.half_width((0.0, 1.0))
            cx, cy = obj.center[0], obj.center[1]
            if cx + hx < x0 or cx - hx > x1 or cy + hy < y0 or cy - hy > y1:
                raise SceneError(
                    f"scene '{self.name}': objects[{i}] ('{obj.label}') at ({cx:g}, {cy:g}) lies wholly outside "
                    f"the floor bounds x {x0:g}..{x1:g}, y {y0:g}..{y1:g}: move it onto the floor or widen the bounds"
                )
        self._assign_ids()

    def _assign_ids(self) -> None:
        counts: dict[str, int] = {}
        for obj in self.objects:
            counts[obj.label] = counts.get(obj.label, 0) + 1
        taken = {obj.id for obj in self.objects if obj.id is not None}
        seen: dict[str, int] = {}
        for obj in self.objects:
            if obj.id is not None:
                continue
            if counts[obj.label] == 1 and obj.label not in taken:
                obj.id = obj.label
            else:
                n = seen.get(obj.label, 0)
                while True:
                    n += 1
                    candidate = f"{obj.label}_{n}"
                    if candidate not in taken:
                        break
                seen[obj.label] = n
                obj.id = candidate
            taken.add(obj.id)
        ids = [str(obj.id) for obj in self.objects]
        dup = {i for i in ids if ids.count(i) > 1}
        if dup:
            raise SceneError(f"scene '{self.name}': object ids must be unique, repeated: {sorted(dup)}")

    # ------------------------------------------------------------------ lookup
    def object(self, id_or_label: str) -> SceneObject:
        """The object with this id, or the only one with this label."""
        for obj in self.objects:
            if obj.id == id_or_label:
                return obj
        matches = [o for o in self.objects if o.label == id_or_label]
        if len(matches) == 1:
            return matches[0]
        if matches:
            raise SceneError(
                f"label '{id_or_label}' names {len(matches)} objects; use an id: {[o.id for o in matches]}"
            )
        raise SceneError(f"scene '{self.name}' has no object '{id_or_label}'; ids: {[o.id for o in self.objects]}")

    @property
    def labels(self) -> list[str]:
        return sorted({o.label for o in self.objects})

    # ------------------------------------------------------------------ conversion
    def core_objects(self) -> list[tuple[Any, ...]]:
        """The plain tuples the Rust core takes: (id, label, kind, center, yaw, params, vertices, obstacle)."""
        out = []
        for o in self.objects:
            if isinstance(o, Box):
                params, verts = list(o.size), None
            elif isinstance(o, Cylinder):
                params, verts = [o.radius, o.height], None
            elif isinstance(o, Sphere):
                params, verts = [o.radius], None
            elif isinstance(o, Mesh):
                params, verts = [], [list(v) for v in o.vertices]
            else:  # pragma: no cover - Scene validates the kinds
                raise SceneError(f"object '{o.id}' has an unknown kind {type(o).__name__}")
            out.append((o.id, o.label, o.kind, list(o.center), o.yaw, params, verts, o.obstacle))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "bounds": [list(self.bounds[0]), list(self.bounds[1])],
            "objects": [o.to_dict() for o in self.objects],
        }

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scene:
        if not isinstance(data, dict):
            raise SceneError(f"a scene must be a JSON object, got {type(data).__name__}")
        for key in ("name", "bounds"):
            if key not in data:
                raise SceneError(f"scene is missing the field '{key}'")
        unknown_top = set(data) - {"name", "bounds", "objects"}
        if unknown_top:
            raise SceneError(f"scene has unknown fields {sorted(unknown_top)}; allowed: bounds, name, objects")
        raw_objects = data.get("objects", [])
        if not isinstance(raw_objects, list):
            raise SceneError("scene field 'objects' must be a list")
        objects = []
        for i, raw in enumerate(raw_objects):
            where = f"objects[{i}]"
            if not isinstance(raw, dict):
                raise SceneError(f"{where} must be an object")
            kind = raw.get("kind")
            if kind not in _KINDS:
                raise SceneError(f"{where}.kind must be one of {sorted(_KINDS)}, got {kind!r}")
            obj_cls = _KINDS[kind]
            known = set(obj_cls.__dataclass_fields__)
            unknown = set(raw) - known - {"kind"}
            if unknown:
                raise SceneError(f"{where} ({kind}) has unknown fields {sorted(unknown)}; allowed: {sorted(known)}")
            if "label" not in raw or "center" not in raw:
                raise SceneError(f"{where} needs 'label' and 'center'")
            missing = [f for f in _SHAPE_FIELDS[kind] if f not in raw]
            if missing:  # a file states its shapes: no default size a typo would silently give
                raise SceneError(f"{where} ({kind}) needs {', '.join(repr(f) for f in missing)}")
            kwargs = {k: v for k, v in raw.items() if k != "kind"}
            objects.append(obj_cls(**kwargs))
        return cls(name=data["name"], bounds=data["bounds"], objects=objects)

    @classmethod
    def from_json(cls, text: str) -> Scene:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise SceneError(f"scene JSON is not valid JSON: {e}") from None
        return cls.from_dict(data)
