"""Writes MotionBenchMaker problems as plain text for the Rust profiling harness
(``rust/vlmplan-core/examples/mbm_profile.rs``), so the planners can be profiled (perf,
callgrind) without Python in the process::

    python benches/mbm_dump.py /tmp/mbm.txt --families box,cage --problems 10
    PYBULLET_DATA=$(python -c 'import pybullet_data;print(pybullet_data.getDataPath())') \\
        cargo run --release --example mbm_profile -- /tmp/mbm.txt both 2

One block per problem: ``problem <family> <index> <objects> <finger opening>``, one line per
object (``id kind obstacle cx cy cz yaw n_params params... n_vertices vertices...``), then
``start q...`` and ``goal q...``.
"""

from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
try:
    from vlmplan import mbm
except ImportError:  # running from a checkout without installing
    sys.path.insert(0, os.path.join(HERE, "..", "python"))
    from vlmplan import mbm


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="text file to write")
    ap.add_argument("--families", default=",".join(mbm.FAMILIES), help="comma-separated (default all seven)")
    ap.add_argument("--problems", type=int, default=80, help="problems per family (default all 80)")
    ap.add_argument("--data", default=os.path.join(HERE, "data", "mbm"), help="converted MBM problems")
    args = ap.parse_args(argv)
    fams = [f.strip() for f in args.families.split(",") if f.strip()]
    bad = [f for f in fams if f not in mbm.FAMILIES]
    if bad or not fams:
        ap.error(f"--families takes some of {', '.join(mbm.FAMILIES)}, got {args.families!r}")
    with open(args.out, "w") as out:
        for fam in fams:
            for p in mbm.load(args.data, families=[fam])[: args.problems]:
                pr = p.problem
                objs = pr.scene.core_objects()
                out.write(f"problem {fam} {p.index} {len(objs)} {pr.finger_opening!r}\n")
                for oid, _label, kind, c, yaw, params, verts, obstacle in objs:
                    vs = [repr(x) for v in (verts or []) for x in v]
                    fields = [oid, kind, str(int(obstacle)), *map(repr, c), repr(yaw), str(len(params))]
                    fields += [*map(repr, params), str(len(verts or [])), *vs]
                    out.write(" ".join(fields) + "\n")
                out.write("start " + " ".join(map(repr, pr.start)) + "\n")
                out.write("goal " + " ".join(map(repr, pr.goal)) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
