"""MotionBenchMaker problems as vlmplan arm problems.

MotionBenchMaker (Chamzas, Quintero-Peña, Kingston, Orthey, Rakita, Gleicher, Toussaint, Kavraki:
"MotionBenchMaker: A Tool to Generate and Benchmark Motion Planning Datasets", IEEE RA-L 2022;
BSD-3-Clause, © Rice University) publishes Franka Panda problems in seven families —
``bookshelf_small``, ``bookshelf_tall``, ``bookshelf_thin``, ``box``, ``cage``, ``table_pick``,
``table_under_pick`` — each a MoveIt planning scene (boxes, cylinders and spheres with full 3-D
poses) and a motion-plan request (a start state and a joint-space goal). VAMP ships them as
``resources/panda/problems.tar.bz2``; this module reads that archive and turns each problem into
an :class:`~vlmplan.ArmProblem`::

    from vlmplan import mbm
    for p in mbm.load("benches/data/mbm", families=["box"]):
        print(p.family, p.index, p.problem.world.is_free(p.problem.start))

What the conversion keeps and what it changes:

* the robot stands where MBM puts it: ``panda_link0`` at the world origin (the planning scene's
  virtual joint is the identity; a scene that moves it is refused), ``base_yaw = 0``;
* a box with one axis vertical becomes a :class:`~vlmplan.Box` with that yaw (its sizes permuted
  if another axis than its own z is vertical); any other box (the ``box`` family's tilted lid)
  becomes a :class:`~vlmplan.Mesh`, the convex hull of its 8 corners, exactly the same solid;
* an upright cylinder becomes a :class:`~vlmplan.Cylinder` (all of MBM's Panda cylinders are
  upright); a tilted one would become a Mesh, a :data:`CYLINDER_SIDES`-sided prism circumscribing
  it (conservative: it contains the cylinder);
* spheres become :class:`~vlmplan.Sphere`;
* object ids are MBM's ids (``Can1``, ``side_cap``), labels the ids in words (``can``, ``side cap``);
* **the fingers**: MBM opens each finger 0.065 m, beyond the 0.04 m limit of the Panda URDF that
  vlmplan (and pybullet_data) use, so every problem uses ``finger_opening = 0.04`` — the fingers
  sit 2.5 cm further in than in MBM;
* the planning scene has no floor and neither has :class:`~vlmplan.ArmProblem` (objects stand
  below the base in several families); the scene's ``bounds`` are the obstacles' footprint with the
  base, padded by :data:`BOUNDS_PAD` (used for rendering only). MBM checks every object against
  every link; so does vlmplan except against the base's *support* (an obstacle whose top is within
  1 cm of the base height and whose bounding box covers the base point): in problems 21–100 that
  rule names one object, the wall ``side_front`` of ``box`` problem 72, 9 cm from ``panda_link0``;
* ``table_pick`` problem 49's goal has ``panda_joint4 = 0.0166``, inside MBM's URDF limit (0.0873)
  but above the limit of the URDF vlmplan uses (0.0): vlmplan rejects that goal;
* self-collision pairs are vlmplan's (the URDF's non-adjacent links), not MBM's allowed-collision
  matrix.

Problems 1–20 of each family are reserved for independent checks: :func:`read_source` converts
:data:`BENCH_INDICES` (21–100) unless told otherwise, and the repository vendors only those.
Reading the MoveIt YAML needs PyYAML (``pip install pyyaml``); loading converted files does not.
"""

from __future__ import annotations

import gzip
import io
import json
import math
import re
import tarfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import SceneError
from .problems import ArmProblem
from .scene import Box, Cylinder, Mesh, Scene, SceneObject, Sphere

#: The Panda families, in MBM's order.
FAMILIES = ("bookshelf_small", "bookshelf_tall", "bookshelf_thin", "box", "cage", "table_pick", "table_under_pick")
#: Problems of each family used by vlmplan's tests and benchmark; 1–20 are reserved.
BENCH_INDICES = range(21, 101)
RESERVED_INDICES = range(1, 21)
#: Each finger's opening (m): the URDF's limit (MBM uses 0.065, beyond it).
FINGER_OPENING = 0.04
#: The planned joints, in order.
JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
#: A primitive counts as upright when its axis is this close (radians) to vertical.
UPRIGHT_TOLERANCE = 1e-6
#: Sides of the prism standing in for a tilted cylinder.
CYLINDER_SIDES = 32
#: Margin (m) of the scene bounds around the obstacles' footprint and the base.
BOUNDS_PAD = 0.1
#: Format tag of the converted files.
FORMAT = "vlmplan.mbm/1"
SOURCE = (
    "MotionBenchMaker (Chamzas et al., RA-L 2022), Franka Panda problems as shipped by VAMP "
    "(github.com/KavrakiLab/vamp, resources/panda/problems.tar.bz2); BSD-3-Clause, (c) Rice University"
)

_NAME = re.compile(r"^(?:.*/)?(?P<family>[a-z_]+)_panda/(?P<kind>scene|request)(?P<index>\d+)\.yaml$")


@dataclass(frozen=True)
class MbmProblem:
    """One MotionBenchMaker problem: its family, its index (1-based, as in MBM's file names), the
    vlmplan problem, and what the source held (``objects``: collision objects; ``fingers``: MBM's
    finger joint positions)."""

    family: str
    index: int
    problem: ArmProblem
    source: Mapping[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"{self.family}/{self.index:04d}"


# --------------------------------------------------------------------------- geometry


def quaternion_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of the quaternion ``(x, y, z, w)`` (ROS order), normalised first."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(n) and n > 0):
        raise SceneError(f"orientation {list(q)} is not a valid quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _pose(p: Mapping[str, Any], where: str) -> np.ndarray:
    try:
        t = np.asarray(p["position"], dtype=float).reshape(3)
        r = quaternion_matrix(p["orientation"])
    except (KeyError, TypeError, ValueError):
        raise SceneError(f"{where}: a pose needs position [x, y, z] and orientation [x, y, z, w]") from None
    if not np.all(np.isfinite(t)):
        raise SceneError(f"{where}: position must be finite")
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, t
    return m


def _vertical_axis(r: np.ndarray) -> int | None:
    """The column of ``r`` that is vertical (up or down), if any."""
    for c in range(3):
        if abs(r[2, c]) >= math.cos(UPRIGHT_TOLERANCE):
            return c
    return None


def _label(oid: str) -> str:
    words = re.sub(r"\d+$", "", oid).replace("_", " ").strip().lower()
    return words or oid


def _v3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def convert_primitive(oid: str, kind: str, dims: Sequence[float], pose: np.ndarray) -> SceneObject:
    """One MoveIt primitive (``box`` dims = full sizes, ``cylinder`` dims = [height, radius],
    ``sphere`` dims = [radius]) at the 4x4 world ``pose`` as a vlmplan object."""
    where = f"object '{oid}'"
    try:
        d = [float(v) for v in dims]
    except (TypeError, ValueError):
        raise SceneError(f"{where}: dimensions must be numbers, got {dims!r}") from None
    r, c = pose[:3, :3], _v3(pose[:3, 3])
    label = _label(oid)
    if kind == "sphere":
        if len(d) != 1:
            raise SceneError(f"{where}: a sphere has 1 dimension (radius), got {len(d)}")
        return Sphere(label, center=c, radius=d[0], id=oid)
    if kind == "box":
        if len(d) != 3:
            raise SceneError(f"{where}: a box has 3 dimensions, got {len(d)}")
        up = _vertical_axis(r)
        if up is None:  # tilted: the hull of its corners
            half = np.array(d) / 2
            corners = [
                r @ (half * np.array(s)) for s in [(sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
            ]
            return Mesh(label, center=c, vertices=[_v3(p) for p in corners], id=oid)
        a, b = [k for k in range(3) if k != up]
        yaw = math.atan2(r[1, a], r[0, a])
        return Box(label, center=c, size=(d[a], d[b], d[up]), yaw=yaw, id=oid)
    if kind == "cylinder":
        if len(d) != 2:
            raise SceneError(f"{where}: a cylinder has 2 dimensions (height, radius), got {len(d)}")
        height, radius = d
        if abs(r[2, 2]) >= math.cos(UPRIGHT_TOLERANCE):
            return Cylinder(label, center=c, radius=radius, height=height, yaw=math.atan2(r[1, 0], r[0, 0]), id=oid)
        # tilted: a prism circumscribing the cylinder (its sides touch the cylinder)
        out = radius / math.cos(math.pi / CYLINDER_SIDES)
        verts = []
        for z in (-height / 2, height / 2):
            for k in range(CYLINDER_SIDES):
                t = 2 * math.pi * (k + 0.5) / CYLINDER_SIDES
                verts.append(_v3(r @ np.array([out * math.cos(t), out * math.sin(t), z])))
        return Mesh(label, center=c, vertices=verts, id=oid)
    raise SceneError(f"{where}: unsupported primitive type {kind!r} (box, cylinder and sphere are)")


def _is_identity(tf: Mapping[str, Any]) -> bool:
    t = np.asarray(tf.get("translation", [0, 0, 0]), dtype=float)
    q = np.asarray(tf.get("rotation", [0, 0, 0, 1]), dtype=float)
    return bool(
        np.allclose(t, 0.0, atol=1e-12)
        and (np.allclose(q, [0, 0, 0, 1], atol=1e-12) or np.allclose(q, [0, 0, 0, -1], atol=1e-12))
    )


def convert_scene(data: Mapping[str, Any], name: str) -> Scene:
    """A MoveIt planning scene (the parsed YAML of an MBM ``sceneNNNN.yaml``) as a :class:`Scene`."""
    try:
        objects_in = data["world"]["collision_objects"]
    except (KeyError, TypeError):
        raise SceneError(f"{name}: not a MoveIt planning scene (no world.collision_objects)") from None
    robot_state = data.get("robot_state") or {}
    for tf in (robot_state.get("multi_dof_joint_state") or {}).get("transforms") or []:
        if not _is_identity(tf):
            raise SceneError(
                f"{name}: the robot's virtual joint is not the identity ({tf}); "
                "only scenes with the Panda's base at the origin are supported"
            )
    for ft in data.get("fixed_frame_transforms") or []:
        if not _is_identity(ft.get("transform") or {}):
            raise SceneError(f"{name}: fixed frame '{ft.get('child_frame_id')}' is not the identity")
    objects: list[SceneObject] = []
    for co in objects_in:
        oid = str(co.get("id") or "").strip()
        if not oid:
            raise SceneError(f"{name}: a collision object has no id")
        if co.get("meshes") or co.get("planes"):
            raise SceneError(f"{name}: object '{oid}' has meshes or planes; only primitives are supported")
        base = _pose(co["pose"], f"{name}: object '{oid}'") if "pose" in co else np.eye(4)
        prims, poses = co.get("primitives") or [], co.get("primitive_poses") or []
        if not prims or len(prims) != len(poses):
            raise SceneError(f"{name}: object '{oid}' needs as many primitive_poses as primitives (>= 1)")
        for k, (prim, ppose) in enumerate(zip(prims, poses)):
            pid = oid if len(prims) == 1 else f"{oid}.{k}"
            pose = base @ _pose(ppose, f"{name}: object '{pid}'")
            objects.append(convert_primitive(pid, str(prim.get("type")), prim.get("dimensions") or [], pose))
    return Scene(name, bounds=scene_bounds(objects), objects=objects)


def _footprint(obj: SceneObject) -> tuple[np.ndarray, np.ndarray]:
    c = np.array(obj.center[:2])
    if isinstance(obj, Box):
        cy, sy = math.cos(obj.yaw), math.sin(obj.yaw)
        hx, hy = obj.size[0] / 2, obj.size[1] / 2
        ext = np.array([abs(cy) * hx + abs(sy) * hy, abs(sy) * hx + abs(cy) * hy])
        return c - ext, c + ext
    if isinstance(obj, (Cylinder, Sphere)):
        return c - obj.radius, c + obj.radius
    pts = np.array(obj.vertices)[:, :2]  # type: ignore[attr-defined]
    cy, sy = math.cos(obj.yaw), math.sin(obj.yaw)
    pts = pts @ np.array([[cy, sy], [-sy, cy]]) + c
    return pts.min(axis=0), pts.max(axis=0)


def scene_bounds(objects: Iterable[SceneObject]) -> tuple[tuple[float, float], tuple[float, float]]:
    """The obstacles' xy footprint together with the base point, padded by :data:`BOUNDS_PAD`."""
    lo, hi = np.zeros(2), np.zeros(2)
    for o in objects:
        a, b = _footprint(o)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    lo, hi = lo - BOUNDS_PAD, hi + BOUNDS_PAD
    return (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))


def convert_request(data: Mapping[str, Any], name: str) -> tuple[tuple[float, ...], tuple[float, ...], list[float]]:
    """(start, goal, source finger positions) of a MoveIt motion-plan request (an MBM
    ``requestNNNN.yaml``): the 7 arm joints by name; the goal must be one joint-space constraint set."""
    try:
        js = data["start_state"]["joint_state"]
        names, positions = list(js["name"]), [float(v) for v in js["position"]]
        goals = data["goal_constraints"]
    except (KeyError, TypeError, ValueError):
        raise SceneError(
            f"{name}: not a MoveIt motion-plan request (start_state.joint_state, goal_constraints)"
        ) from None
    missing = [j for j in JOINTS if j not in names]
    if missing:
        raise SceneError(f"{name}: the start state lacks joints {missing}")
    start = tuple(positions[names.index(j)] for j in JOINTS)
    fingers = [positions[i] for i, n in enumerate(names) if "finger" in n]
    if len(goals) != 1:
        raise SceneError(f"{name}: {len(goals)} goal constraint sets; one joint-space goal is supported")
    jc = {c["joint_name"]: float(c["position"]) for c in goals[0].get("joint_constraints") or []}
    missing = [j for j in JOINTS if j not in jc]
    if missing:
        raise SceneError(f"{name}: the goal lacks joint constraints for {missing} (pose goals are not supported)")
    goal = tuple(jc[j] for j in JOINTS)
    return start, goal, fingers


def make_problem(scene: Scene, start: Sequence[float], goal: Sequence[float], **kwargs: Any) -> ArmProblem:
    """The :class:`ArmProblem` of an MBM problem: base at the origin, fingers at
    :data:`FINGER_OPENING`; ``kwargs`` (``margin``, ``resolution``) go to ArmProblem."""
    return ArmProblem(
        scene, base=(0.0, 0.0, 0.0), start=tuple(start), goal=tuple(goal), finger_opening=FINGER_OPENING, **kwargs
    )


# --------------------------------------------------------------------------- the MBM archive


def _yaml_load(text: bytes | str, where: str) -> Any:
    try:
        import yaml
    except ImportError:
        raise SceneError("reading MotionBenchMaker's YAML needs PyYAML: pip install pyyaml") from None
    try:
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
        return yaml.load(text, Loader=loader)
    except yaml.YAMLError as e:
        raise SceneError(f"{where} is not valid YAML: {e}") from None


def _source_files(path: Path, wanted: set[tuple[str, int]]) -> dict[tuple[str, int, str], tuple[str, bytes]]:
    """(family, index, "scene"|"request") -> (file name, bytes) of the wanted problems of an
    archive or directory (other problems are not read)."""
    out: dict[tuple[str, int, str], tuple[str, bytes]] = {}
    if path.is_dir():
        for f in sorted(path.rglob("*.yaml")):
            m = _NAME.match(f.relative_to(path).as_posix())
            if m and (m["family"], int(m["index"])) in wanted:
                out[(m["family"], int(m["index"]), m["kind"])] = (f.relative_to(path).as_posix(), f.read_bytes())
        return out
    try:
        with tarfile.open(path, "r:*") as tar:
            for member in tar.getmembers():
                m = _NAME.match(member.name)
                if member.isfile() and m and (m["family"], int(m["index"])) in wanted:
                    fh = tar.extractfile(member)
                    if fh is not None:
                        out[(m["family"], int(m["index"]), m["kind"])] = (member.name, fh.read())
    except (OSError, tarfile.TarError) as e:
        raise SceneError(f"cannot read the MotionBenchMaker archive {path}: {e}") from None
    return out


def read_source(
    path: str | Path, families: Sequence[str] | str | None = None, indices: Iterable[int] = BENCH_INDICES, **kwargs: Any
) -> list[MbmProblem]:
    """Converts MBM's Panda problems from VAMP's ``problems.tar.bz2`` (or a directory holding its
    ``<family>_panda/sceneNNNN.yaml`` and ``requestNNNN.yaml`` files): the given families (default
    all) and indices (default 21–100), in family then index order. ``kwargs`` go to every
    :class:`ArmProblem`. Needs PyYAML."""
    p = Path(path)
    if not p.exists():
        raise SceneError(f"no MotionBenchMaker archive or directory at {p}")
    fams = _check_families(families)
    wanted = sorted(set(int(i) for i in indices))
    files = _source_files(p, {(f, i) for f in fams for i in wanted})
    out = []
    for fam in fams:
        for i in wanted:
            if (fam, i, "scene") not in files or (fam, i, "request") not in files:
                raise SceneError(
                    f"{p} has no problem {i} of family '{fam}' (scene{i:04d}.yaml and request{i:04d}.yaml)"
                )
            scene_name, scene_bytes = files[(fam, i, "scene")]
            req_name, req_bytes = files[(fam, i, "request")]
            scene_data = _yaml_load(scene_bytes, scene_name)
            scene = convert_scene(scene_data, f"mbm_{fam}_{i:04d}")
            start, goal, fingers = convert_request(_yaml_load(req_bytes, req_name), req_name)
            source = {"scene": scene_name, "objects": len(scene_data["world"]["collision_objects"]), "fingers": fingers}
            out.append(MbmProblem(fam, i, make_problem(scene, start, goal, **kwargs), source))
    return out


def _check_families(families: Sequence[str] | str | None) -> list[str]:
    if families is None:
        return list(FAMILIES)
    if isinstance(families, str):
        families = [families]
    bad = [f for f in families if f not in FAMILIES]
    if bad:
        raise SceneError(f"unknown MotionBenchMaker families {bad}; choose from {list(FAMILIES)}")
    return list(dict.fromkeys(families))


# --------------------------------------------------------------------------- converted files


def to_dict(problems: Sequence[MbmProblem]) -> dict[str, Any]:
    """The converted problems of one family as the JSON document :func:`save` writes."""
    fams = {p.family for p in problems}
    if len(fams) != 1:
        raise SceneError(f"a converted file holds one family, got {sorted(fams)}")
    return {
        "format": FORMAT,
        "family": problems[0].family,
        "robot": "panda",
        "source": SOURCE,
        "licence": "BSD-3-Clause, (c) Rice University (see LICENSE next to this file)",
        "changes": {
            "finger_opening": FINGER_OPENING,
            "source_finger_opening": "see each problem's source.fingers",
            "tilted boxes": "convex meshes of their 8 corners",
            "base": [0.0, 0.0, 0.0],
        },
        "problems": [
            {
                "index": p.index,
                "start": list(p.problem.start),
                "goal": list(p.problem.goal),
                "source": dict(p.source),
                "scene": p.problem.scene.to_dict(),
            }
            for p in problems
        ],
    }


def save(problems: Sequence[MbmProblem], directory: str | Path) -> list[Path]:
    """Writes ``<family>.json.gz`` per family into ``directory`` (byte-identical for the same
    problems: no timestamp in the gzip header). Returns the files written."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    by_family: dict[str, list[MbmProblem]] = {}
    for p in problems:
        by_family.setdefault(p.family, []).append(p)
    written = []
    for fam in FAMILIES:
        if fam not in by_family:
            continue
        text = json.dumps(to_dict(sorted(by_family[fam], key=lambda p: p.index)), separators=(",", ":"))
        out = d / f"{fam}.json.gz"
        buf = io.BytesIO()
        with gzip.GzipFile(filename="", mode="wb", fileobj=buf, mtime=0, compresslevel=9) as g:
            g.write(text.encode())
        out.write_bytes(buf.getvalue())
        written.append(out)
    return written


def from_dict(data: Mapping[str, Any], where: str = "MotionBenchMaker file", **kwargs: Any) -> list[MbmProblem]:
    """The problems of a document :func:`to_dict` made; ``kwargs`` go to :class:`ArmProblem`."""
    if not isinstance(data, Mapping) or data.get("format") != FORMAT:
        raise SceneError(f"{where} is not a converted MotionBenchMaker file (format {FORMAT!r})")
    fam = data.get("family")
    if fam not in FAMILIES:
        raise SceneError(f"{where}: unknown family {fam!r}")
    out = []
    for k, raw in enumerate(data.get("problems") or []):
        try:
            index = int(raw["index"])
            scene = Scene.from_dict(raw["scene"])
            problem = make_problem(scene, raw["start"], raw["goal"], **kwargs)
        except (KeyError, TypeError, ValueError) as e:
            raise SceneError(f"{where}: problems[{k}] is malformed: {e}") from None
        out.append(MbmProblem(fam, index, problem, dict(raw.get("source") or {})))
    return out


def load(
    path: str | Path, families: Sequence[str] | str | None = None, indices: Iterable[int] | None = None, **kwargs: Any
) -> list[MbmProblem]:
    """Converted problems from a ``<family>.json.gz`` (or ``.json``) file, or from a directory of
    them (``families``: which, default every file there), keeping ``indices`` (default all), in
    family then index order. ``kwargs`` (``margin=``, ``resolution=``) go to every
    :class:`ArmProblem`."""
    p = Path(path)
    if p.is_dir():
        fams = _check_families(families) if families is not None else [f for f in FAMILIES if _family_file(p, f)]
        files = []
        for fam in fams:
            f = _family_file(p, fam)
            if f is None:
                raise SceneError(f"{p} has no {fam}.json.gz")
            files.append(f)
        if not files:
            raise SceneError(f"{p} holds no converted MotionBenchMaker files (<family>.json.gz)")
    elif p.exists():
        files = [p]
    else:
        raise SceneError(f"no converted MotionBenchMaker file or directory at {p}")
    keep = None if indices is None else {int(i) for i in indices}
    out: list[MbmProblem] = []
    for f in files:
        try:
            raw = f.read_bytes()
            text = gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else raw
            data = json.loads(text)
        except (OSError, EOFError, gzip.BadGzipFile) as e:
            raise SceneError(f"cannot read {f}: {e}") from None
        except json.JSONDecodeError as e:
            raise SceneError(f"{f} is not valid JSON (line {e.lineno}: {e.msg})") from None
        probs = from_dict(data, str(f), **kwargs)
        if families is not None and not p.is_dir() and probs and probs[0].family not in _check_families(families):
            continue
        out += [q for q in sorted(probs, key=lambda q: q.index) if keep is None or q.index in keep]
    return out


def _family_file(d: Path, family: str) -> Path | None:
    for name in (f"{family}.json.gz", f"{family}.json"):
        if (d / name).is_file():
            return d / name
    return None


__all__ = [
    "FAMILIES",
    "BENCH_INDICES",
    "RESERVED_INDICES",
    "FINGER_OPENING",
    "MbmProblem",
    "convert_scene",
    "convert_request",
    "convert_primitive",
    "scene_bounds",
    "make_problem",
    "read_source",
    "save",
    "load",
    "from_dict",
    "to_dict",
    "quaternion_matrix",
]
