"""Writes ``python/vlmplan/assets/panda_light/`` and ``husky_light/``: pybullet_data's Franka Panda and
Clearpath Husky with their visual meshes decimated, for rendering only (the collision meshes, joints
and links are pybullet_data's own).

The Panda's visual meshes have ~103k triangles; TinyRenderer transforms every one of them for every
image, which made a 640 x 480 arm image cost ~70 ms of which ~55 ms was the robot, and loading the
URDF (parsing 9 MB of OBJ text) ~80 ms per world. Quadric decimation (``fast-simplification``, the
pyvista project's) to :data:`KEEP` of the triangles keeps the silhouette at the images' sizes. The
original colours come from a texture (``colors.png``) through per-vertex UVs, which decimation
cannot keep: each face's colour is sampled from the texture, the faces of each material group are
split into light (the white shells) and dark (the grey joints), each part is decimated on its own
(its border kept, so the parts still meet) and gets its mean colour, drawn from a small palette
texture. The output is committed; rerun this script (it is deterministic)
only when the ratio or pybullet_data changes::

    pip install fast-simplification==0.2.0
    python tools/make_light_robots.py

The Panda's meshes are derived from franka_ros's (Apache License 2.0, (c) Franka Emika GmbH), as
shipped by pybullet_data; the licence is copied next to them. The Husky's (its wheels are 7,000
triangles each; the URDF colours them, by material) from Clearpath Robotics' husky_description (BSD;
the licence is in the URDF, copied unchanged).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pybullet_data

#: The share of each material group's triangles kept.
KEEP = 0.12
#: fast-simplification's aggressiveness (its default 7; lower keeps the shape closer).
AGG = 2.0
#: Groups with fewer triangles than this are kept whole.
SMALL = 200

SRC = Path(pybullet_data.getDataPath()) / "franka_panda"
ASSETS = Path(__file__).resolve().parents[1] / "python" / "vlmplan" / "assets"
OUT = ASSETS / "panda_light"
HUSKY_SRC = Path(pybullet_data.getDataPath()) / "husky"
HUSKY_OUT = ASSETS / "husky_light"


#: A face is "dark" when its texture colour's mean channel is below this.
DARK = 200
#: Palette texture: BLOCK x BLOCK texels per colour, GRID x GRID colours.
BLOCK, GRID = 8, 16

Group = tuple[list[str], list[tuple[int, int, int]], list[tuple[float, float, float]]]


def read_obj(path: Path, texture: np.ndarray) -> tuple[list[str], np.ndarray, list[Group]]:
    """(header lines, vertices, groups): each group its header lines (o/usemtl/s), triangles
    (0-based vertex indices; normals are recomputed) and each triangle's texture colour."""
    header: list[str] = []
    verts: list[list[float]] = []
    uvs: list[tuple[float, float]] = []
    groups: list[Group] = []
    pending: list[str] = []
    th, tw = texture.shape[:2]
    for line in path.read_text().splitlines():
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "v":
            verts.append([float(x) for x in tok[1:4]])
        elif tok[0] == "vt":
            uvs.append((float(tok[1]), float(tok[2])))
        elif tok[0] == "vn":
            continue
        elif tok[0] == "f":
            parts = [t.split("/") for t in tok[1:]]
            idx = [int(p[0]) - 1 for p in parts]
            face_uv = [uvs[int(p[1]) - 1] for p in parts if len(p) > 1 and p[1]]
            if face_uv:
                u, v = np.mean(face_uv, axis=0)
                colour = texture[int(round((1.0 - v % 1.0) * (th - 1))), int(round((u % 1.0) * (tw - 1)))]
            else:
                colour = np.array([255, 255, 255])
            if not groups or pending:
                groups.append((pending, [], []))
                pending = []
            for i in range(1, len(idx) - 1):  # fan-triangulate
                groups[-1][1].append((idx[0], idx[i], idx[i + 1]))
                groups[-1][2].append(tuple(float(c) for c in colour[:3]))
        elif tok[0] in ("o", "g", "usemtl", "s"):
            pending.append(line)
        elif tok[0] == "mtllib":
            header.append(line)
    return header, np.asarray(verts, dtype=np.float64), groups


def decimate(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import fast_simplification

    used = np.unique(faces)
    local = np.searchsorted(used, faces)
    pts = verts[used]
    if len(faces) < SMALL:
        return pts, local
    out_pts, out_faces = fast_simplification.simplify(
        pts, local.astype(np.int32), target_reduction=1.0 - KEEP, agg=AGG, preserve_border=True
    )
    return np.asarray(out_pts), np.asarray(out_faces)


def face_normals(tri: np.ndarray, degenerate: np.ndarray | float) -> np.ndarray:
    """Unit normals of triangles ``tri`` (n x 3 x 3), ``degenerate`` for those with no area."""
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(norm > 0, n / np.maximum(norm, 1e-300), degenerate)


#: A binary STL's triangle record.
STL_RECORD = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def write_obj(
    path: Path, header: list[str], groups: list[tuple[list[str], np.ndarray, np.ndarray, tuple[float, float]]]
) -> int:
    lines = [f"# decimated to {KEEP:.0%} of {path.name}'s triangles by tools/make_light_panda.py", *header]
    base_v = base_n = 0
    n_tris = 0
    for g, (head, pts, faces, uv) in enumerate(groups):
        lines += head
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in pts]
        lines.append(f"vt {uv[0]:.6f} {uv[1]:.6f}")
        n = face_normals(pts[faces], np.array([0.0, 0.0, 1.0]))
        lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in n]
        for fi, (i, j, k) in enumerate(faces):
            vn = base_n + fi + 1
            t = g + 1
            lines.append(f"f {base_v + i + 1}/{t}/{vn} {base_v + j + 1}/{t}/{vn} {base_v + k + 1}/{t}/{vn}")
        base_v += len(pts)
        base_n += len(faces)
        n_tris += len(faces)
    path.write_text("\n".join(lines) + "\n")
    return n_tris


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A binary STL's welded vertices and triangles."""
    data = path.read_bytes()
    n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    tris = np.frombuffer(data, dtype=STL_RECORD, count=n, offset=84)["v"].astype(np.float64)
    verts, inverse = np.unique(tris.reshape(-1, 3), axis=0, return_inverse=True)
    return verts, inverse.reshape(-1, 3)


def write_stl(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    tri = verts[faces]
    rec = np.zeros(len(faces), dtype=STL_RECORD)
    rec["normal"], rec["v"] = face_normals(tri, 0.0), tri
    header = b"decimated by vlmplan tools/make_light_robots.py".ljust(80, b" ")
    path.write_bytes(header + np.uint32(len(faces)).tobytes() + rec.tobytes())


#: The Husky's meshes are one colour each: decimated whole, as hard as keeps their extents to this.
HUSKY_EXTENT_TOL = 2e-3


def decimate_within(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The most aggressive decimation (of fast-simplification's ``agg`` 7, 5, 2) that keeps the
    mesh's bounding box to :data:`HUSKY_EXTENT_TOL`."""
    import fast_simplification

    for agg in (7.0, 5.0, AGG):
        pts, dec = fast_simplification.simplify(verts, faces.astype(np.int32), target_reduction=1.0 - KEEP, agg=agg)
        off = max(np.abs(pts.min(0) - verts.min(0)).max(), np.abs(pts.max(0) - verts.max(0)).max())
        if off <= HUSKY_EXTENT_TOL:
            return np.asarray(pts), np.asarray(dec)
    return verts, faces


def husky() -> tuple[int, int]:
    if HUSKY_OUT.exists():
        shutil.rmtree(HUSKY_OUT)
    (HUSKY_OUT / "meshes").mkdir(parents=True)
    shutil.copy(HUSKY_SRC / "husky.urdf", HUSKY_OUT / "husky.urdf")
    before = after = 0
    for src in sorted((HUSKY_SRC / "meshes").iterdir()):
        verts, faces = read_stl(src)
        pts, dec = decimate_within(verts, faces)
        write_stl(HUSKY_OUT / "meshes" / src.name, pts, dec)
        before, after = before + len(faces), after + len(dec)
    return before, after


def main() -> int:
    if OUT.exists():
        shutil.rmtree(OUT)
    (OUT / "meshes" / "visual").mkdir(parents=True)
    shutil.copytree(SRC / "meshes" / "collision", OUT / "meshes" / "collision")
    shutil.copy(SRC / "LICENSE.txt", OUT / "LICENSE.txt")
    shutil.copy(SRC / "panda.urdf", OUT / "panda.urdf")
    from PIL import Image

    texture = np.asarray(Image.open(SRC / "meshes" / "visual" / "colors.png").convert("RGB"))
    palette = np.full((GRID * BLOCK, GRID * BLOCK, 3), 255, dtype=np.uint8)
    n_colours = 0
    before = after = 0
    for src in sorted((SRC / "meshes" / "visual").iterdir()):
        dst = OUT / "meshes" / "visual" / src.name
        if src.suffix == ".mtl":  # every material draws the palette
            text = src.read_text().replace("map_Kd colors.png", "map_Kd palette.png")
            dst.write_text(text if "map_Kd" in text else text.replace("illum 2", "illum 2\nmap_Kd palette.png"))
            continue
        if src.suffix != ".obj":
            continue
        header, verts, groups = read_obj(src, texture)
        out = []
        for head, tris, colours in groups:
            faces, cols = np.asarray(tris, dtype=np.int64), np.asarray(colours)
            dark = cols.mean(axis=1) < DARK
            for part, sel in enumerate((~dark, dark)):
                if not sel.any():
                    continue
                pts, dec = decimate(verts, faces[sel])
                row, col = divmod(n_colours, GRID)
                if row >= GRID:
                    raise SystemExit("palette full: raise GRID")
                palette[row * BLOCK : (row + 1) * BLOCK, col * BLOCK : (col + 1) * BLOCK] = np.round(
                    cols[sel].mean(axis=0)
                ).astype(np.uint8)
                uv = ((col + 0.5) / GRID, 1.0 - (row + 0.5) / GRID)
                n_colours += 1
                out.append((head if part == 0 or not (~dark).any() else [], pts, dec, uv))
            before += len(tris)
        after += write_obj(dst, header, out)
    Image.fromarray(palette).save(OUT / "meshes" / "visual" / "palette.png")
    print(f"Panda: {before} -> {after} visual triangles ({after / before:.1%}), {n_colours} colours, in {OUT}")
    before, after = husky()
    print(f"Husky: {before} -> {after} mesh triangles ({after / before:.1%}) in {HUSKY_OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
