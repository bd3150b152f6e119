"""Bring your own planner: 20 paths from OMPL's RRTConnect (its PyPI wheel, `pip install ompl`),
chosen among by vlmplan against a language instruction.

    python examples/ompl_rrtconnect_select.py "Go to the bed, staying away from the lamp"
"""

import os
import sys

import vlmplan

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benches"))
from ompl_peer import ompl_rrtconnect_disc  # noqa: E402  (a thin wrapper over ompl.geometric.RRTConnect)


def main() -> None:
    instruction = sys.argv[1] if len(sys.argv) > 1 else "Go to the bed, staying away from the lamp"
    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    runs = ompl_rrtconnect_disc(problem.scene, problem.start, problem.goal, problem.robot_radius, n=20, simplify=True)
    paths = [r["path"] for r in runs if r["solved"]]
    result = vlmplan.select(problem, paths, instruction, k=6)
    print(
        f"{len(paths)} OMPL paths, {result.shown.k} shown; collisions on re-check: "
        f"{sum(1 for v in result.collisions.values() if v)}"
    )
    print(result.answer.text)
    if result.chosen is not None:
        out = "ompl_choice.png"
        result.images[0].save(out)
        print(f"chosen: {result.answer.best} (OMPL run {result.chosen.index}); image: {out}")


if __name__ == "__main__":
    main()
