"""Endpoint validity of the vendored MotionBenchMaker problems, by vlmplan's world and by PyBullet.

For every problem of ``benches/data/mbm`` (21-100 of each family): is the start / goal free for
``ArmProblem.world`` (joint limits + exact hulls), does PyBullet (``vlmplan.sim.PyBulletWorld``,
every object against every link as in MBM, vlmplan's self-collision pairs) find a contact, and is
it closer than 5 mm to an obstacle (the old motion margin, under which it could not be planned).
Prints one row per family and every disagreement. ~1-2 minutes for all 560 problems::

    python benches/mbm_endpoints.py [--families box,cage] [--problems N]
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter

HERE = os.path.dirname(os.path.abspath(__file__))
try:
    from vlmplan import mbm
except ImportError:  # a checkout without installing
    sys.path.insert(0, os.path.join(HERE, "..", "python"))
    from vlmplan import mbm
from vlmplan.errors import SceneError
from vlmplan.sim import PyBulletWorld

#: PyBullet's margin compensation is good to 1e-4 m (tests/test_sim.py): below that is touching.
TOLERANCE = 1e-4
#: Endpoints closer than this to an obstacle are counted as near contact.
NEAR = 0.005


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(HERE, "data", "mbm"))
    ap.add_argument("--families", default=",".join(mbm.FAMILIES))
    ap.add_argument("--problems", type=int, default=80, help="problems per family")
    args = ap.parse_args(argv)
    fams = [f.strip() for f in args.families.split(",") if f.strip()]
    try:
        by_family = {f: mbm.load(args.data, families=[f])[: args.problems] for f in fams}
    except SceneError as e:
        ap.error(str(e))
    print(
        "| family | endpoints | free (ours) | in contact (ours) | outside joint limits (ours) | "
        "in contact (PyBullet) | agree | free but < 5 mm from an obstacle |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    disagreements, notes = [], []
    for fam, problems in by_family.items():
        c: Counter = Counter()
        for p in problems:
            pr, w = p.problem, p.problem.world
            lo, hi = w.limits
            with PyBulletWorld(pr.scene, arm_base=pr.base, finger_opening=pr.finger_opening) as pb:
                for end in ("start", "goal"):
                    q = list(getattr(pr, end))
                    c["endpoints"] += 1
                    ours = w.is_free(q)
                    hits = w.collisions(q)
                    limits = any(v < a or v > b for v, a, b in zip(q, lo, hi))
                    theirs = pb.arm_collisions(q, self_pairs=w.self_collision_pairs, tolerance=TOLERANCE)
                    c["free"] += ours
                    c["contact"] += bool(hits)
                    c["limits"] += limits
                    c["pb_contact"] += bool(theirs)
                    agree = sorted(hits) == sorted(theirs)
                    c["agree"] += agree
                    if not agree:
                        disagreements.append(f"{p.name} {end}: ours {hits}, PyBullet {theirs}")
                    if limits:
                        notes.append(f"{p.name} {end} is outside the URDF's joint limits: {[round(v, 4) for v in q]}")
                    if ours and min(d for _, d in w.distances(q)) < NEAR:
                        c["near"] += 1
        print(
            f"| {fam} | {c['endpoints']} | {c['free']} | {c['contact']} | {c['limits']} | {c['pb_contact']} | "
            f"{c['agree']} | {c['near']} |",
            flush=True,
        )
    for line in notes:
        print("  note:", line)
    for line in disagreements:
        print("  disagreement:", line)
    print(f"{len(disagreements)} disagreements between vlmplan's world and PyBullet on contacts.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
