"""Shared fixtures of the planning-stage tests.

Planning is cheap (a 50-candidate navigation batch takes tens of milliseconds), so the session
fixtures below exist mainly to plan each reference batch once and re-check the same candidates
from several tests (Rust re-check, PyBullet re-check, shape statistics).
"""

from __future__ import annotations

from pathlib import Path

import pytest

import vlmplan
from vlmplan import Box, NavigationProblem, Scene

#: The repository root (tests/ lives directly below it).
REPO_ROOT = Path(__file__).resolve().parents[1]
#: Data vendored from other projects (each folder with its source and licence).
TEST_DATA = Path(__file__).resolve().parent / "data"

#: Planner limits so large that only the batch ``time_limit`` or Ctrl-C can stop a run.
HUGE_LIMITS = {
    "birrt": {"max_iterations": 10**9, "time_limit": 1e6},
    "prm": {"max_samples": 10**9, "time_limit": 1e6},
}


def split_floor_scene() -> Scene:
    """A 6 m x 4 m floor cut in two by a wall spanning its whole depth: no path between halves."""
    return Scene("split", ((0.0, 0.0), (6.0, 4.0)), [Box("wall", (3.0, 2.0, 1.0), size=(0.2, 4.0, 2.0))])


def unreachable_problem() -> NavigationProblem:
    return NavigationProblem(split_floor_scene(), start=(1.0, 2.0), goal=(5.0, 2.0), robot_radius=0.3)


@pytest.fixture(scope="session")
def peer_dir() -> Path:
    """OMPL's circles environment, vendored in tests/data/ompl-circles2d (BSD-3-Clause)."""
    return TEST_DATA / "ompl-circles2d"


@pytest.fixture(scope="session")
def nav_problem() -> NavigationProblem:
    return vlmplan.scenes.problem("two_room_flat/sofa_to_bed")


@pytest.fixture(scope="session")
def arm_problem() -> vlmplan.ArmProblem:
    return vlmplan.scenes.problem("panda_tabletop/left_to_right")


@pytest.fixture(scope="session")
def nav_candidates(nav_problem) -> vlmplan.Candidates:
    """The default 50-candidate batch (half BiRRT, half PRM) of the main navigation problem."""
    return vlmplan.sample(nav_problem, n=50, seed=0)


@pytest.fixture(scope="session")
def arm_candidates(arm_problem) -> vlmplan.Candidates:
    """The default 50-candidate batch of the tabletop arm problem."""
    return vlmplan.sample(arm_problem, n=50, seed=0)
