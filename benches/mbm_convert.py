"""Converts MotionBenchMaker's Panda problems (VAMP's ``resources/panda/problems.tar.bz2``) into
the files vlmplan vendors:

* ``benches/data/mbm/<family>.json.gz`` — problems 21–100 of every family (the benchmark's set);
* ``tests/data/mbm/<family>.json.gz`` — the tests' subset (problems 21–25 of every family);
* ``tests/data/mbm/source-subset.tar.bz2`` — MBM's own YAML files of that subset, unchanged, so
  the tests convert the source themselves and compare.

Problems 1–20 of each family are reserved for independent checks and are neither read nor
written. The output is byte-identical from run to run. Usage (PyYAML needed)::

    python benches/mbm_convert.py /path/to/vamp/resources/panda/problems.tar.bz2
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import tarfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
try:
    from vlmplan import mbm
except ImportError:  # a checkout without installing
    sys.path.insert(0, os.path.join(ROOT, "python"))
    from vlmplan import mbm

BENCH_DIR = os.path.join(HERE, "data", "mbm")
TESTS_DIR = os.path.join(ROOT, "tests", "data", "mbm")
TEST_INDICES = range(21, 26)


def write_source_subset(archive: str, out: str, indices: range) -> int:
    """Copies the scene/request YAML of ``indices`` of every family from ``archive`` into a new
    bz2 tarball (fixed owner, mode and mtime: reproducible). Returns the number of files."""
    wanted = {
        f"problems/{fam}_panda/{kind}{i:04d}.yaml"
        for fam in mbm.FAMILIES
        for i in indices
        for kind in ("scene", "request")
    }
    files = {}
    with tarfile.open(archive, "r:*") as tar:
        for m in tar.getmembers():
            if m.isfile() and m.name in wanted:
                f = tar.extractfile(m)
                assert f is not None
                files[m.name] = f.read()
    missing = wanted - set(files)
    if missing:
        raise SystemExit(f"{archive} lacks {sorted(missing)[:3]}...")
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:bz2") as out_tar:
        for name in sorted(files):
            info = tarfile.TarInfo(name)
            info.size, info.mtime, info.mode, info.uname, info.gname = len(files[name]), 0, 0o644, "", ""
            out_tar.addfile(info, io.BytesIO(files[name]))
    with open(out, "wb") as f:
        f.write(buf.getvalue())
    return len(files)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("archive", help="VAMP's resources/panda/problems.tar.bz2")
    ap.add_argument("--bench-dir", default=BENCH_DIR)
    ap.add_argument("--tests-dir", default=TESTS_DIR)
    args = ap.parse_args(argv)
    problems = mbm.read_source(args.archive, indices=mbm.BENCH_INDICES)
    for f in mbm.save(problems, args.bench_dir):
        print(f"{f}: {os.path.getsize(f):,} bytes")
    subset = [p for p in problems if p.index in TEST_INDICES]
    for f in mbm.save(subset, args.tests_dir):
        print(f"{f}: {os.path.getsize(f):,} bytes")
    out = os.path.join(args.tests_dir, "source-subset.tar.bz2")
    n = write_source_subset(args.archive, out, TEST_INDICES)
    print(f"{out}: {n} YAML files, {os.path.getsize(out):,} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
