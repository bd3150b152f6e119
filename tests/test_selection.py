"""Bring-your-own candidates: vlmplan.select over paths from other planners (OMPL's RRTConnect),
offline or with a VLM served over HTTP on 127.0.0.1."""

import os
import subprocess
import sys

import numpy as np
import pytest

import vlmplan
from vlm_server import Ok, VLMTestServer
from vlmplan.vlm import ClientConfig, VLMClient
from vlmplan.vlm.scorer import VLMScorer

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benches"))


@pytest.fixture(scope="module")
def problem():
    return vlmplan.scenes.problem("two_room_flat/sofa_to_bed")


def test_select_among_ompl_paths(problem):
    from ompl_peer import ompl_rrtconnect_disc

    runs = ompl_rrtconnect_disc(problem.scene, problem.start, problem.goal, problem.robot_radius, n=8, simplify=True)
    paths = [r["path"] for r in runs if r["solved"]]
    assert len(paths) == 8
    result = vlmplan.select(problem, paths, "Take the shortest path to the bed", k=4)
    assert result.chosen is not None and any(
        result.chosen.path is p or np.array_equal(result.chosen.path, p) for p in paths
    )
    shown_lengths = [c.length for c in result.shown]
    assert result.chosen.length == min(shown_lengths)
    assert len(result.images) == 1 and result.images[0].size == (640, 480)
    assert set(result.collisions) == set(range(8))


def test_ties_and_a_colliding_choice_are_said(problem):
    """An independent user's probe: four trails 100/100 for "stay away from the window" gave a
    choice with no notice, and a path through the sofa could be chosen with no warning."""
    planned = [c.path for c in vlmplan.sample(problem, 3, seed=0)]
    # every path ends at the bed, 1.5 m from the window, as close as any gets: a tie
    clear, same = planned[0], planned[1]
    through_sofa = np.vstack([planned[2][:1], [[1.0, 2.0]], planned[2]])  # into the sofa and back
    result = vlmplan.select(problem, [clear, same], "Go to the bed, staying away from the window", k=2, render=False)
    assert "2 trails tie at" in result.answer.message and result.answer.best is not None
    with pytest.warns(UserWarning, match="collides"):
        result = vlmplan.select(problem, [through_sofa], "Go to the bed, passing close to the sofa", k=1, render=False)
    assert result.collisions[0] > 0


def test_bad_paths_are_clear_errors(problem):
    with pytest.raises(vlmplan.InvalidProblemError, match="shape"):
        vlmplan.select(problem, [np.zeros((5, 3))], "go straight")
    with pytest.raises(vlmplan.InvalidProblemError, match="NaN"):
        vlmplan.select(problem, [np.array([[1.0, 1.0], [np.nan, 2.0]])], "go straight")
    with pytest.raises(vlmplan.InvalidProblemError, match="at least one"):
        vlmplan.select(problem, [], "go straight")


def test_select_with_a_vlm_over_http(problem):
    paths = [c.path for c in vlmplan.sample(problem, 12, seed=0)]
    with (
        VLMTestServer(default=Ok("Red: 10/100\nBlue: 95/100\nThe color with the highest score is blue.")) as srv,
        VLMClient(ClientConfig(base_url=srv.base_url, model=srv.model)) as client,
    ):
        result = vlmplan.select(
            problem, paths, "Go to the bed in a zigzag", k=3, width=160, height=120, scorer=VLMScorer(client, "single")
        )
        body = srv.requests[-1].body
    assert result.answer.best == "blue" and result.chosen is result.shown[result.colours.index("blue")]
    content = body["messages"][-1]["content"]
    assert any(part.get("type") == "image_url" for part in content)


def test_the_example_runs():
    r = subprocess.run(
        [sys.executable, os.path.join(ROOT, "examples", "ompl_rrtconnect_select.py")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=os.environ.get("TMPDIR", "/tmp"),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "OMPL paths" in r.stdout and "chosen:" in r.stdout
