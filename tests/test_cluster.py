"""Clustering: real candidates come back, deterministically, one per cluster, with k capped by
the number of distinct trails; clearly separated groups of paths are told apart."""

import numpy as np
import pytest

import vlmplan
from vlmplan.cluster import resample
from vlmplan.planning import Candidate


def _candidate(i, path):
    path = np.asarray(path, dtype=float)
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    return Candidate(i, path, "prm", "shortest", i, length, 0.0, 0, length)


def _arc(side, bulge, n=7, noise=0.0, rng=None):
    x = np.linspace(1.0, 9.0, n)
    y = 4.0 + side * bulge * np.sin(np.pi * (x - 1.0) / 8.0)
    if noise:
        y[1:-1] += rng.normal(0, noise, n - 2)
    return np.column_stack([x, y])


def test_resample_is_even_by_arc_length_and_keeps_the_ends():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0]])  # length 4
    r = resample(pts, 5)
    assert np.allclose(r[0], pts[0]) and np.allclose(r[-1], pts[-1])
    steps = np.linalg.norm(np.diff(r, axis=0), axis=1)
    assert np.allclose(r[1], [1.0, 0.0]) and np.allclose(r[3], [3.0, 0.0])
    assert steps.max() <= 1.0 + 1e-12
    assert np.allclose(resample(pts[:1], 4), np.repeat(pts[:1], 4, axis=0))


def test_separated_groups_get_one_representative_each():
    rng = np.random.default_rng(0)
    groups = [(+1, 2.5), (-1, 2.5), (+1, 0.0)]  # upper arc, lower arc, straight
    cands = [_candidate(i, _arc(s, b, noise=0.05, rng=rng)) for i, (s, b) in enumerate(groups * 5)]
    cl = vlmplan.cluster(cands, k=3, seed=0)
    assert cl.k == 3 and sorted(cl.sizes) == [5, 5, 5]
    group_of = {c.index: c.index % 3 for c in cands}
    assert sorted(group_of[c.index] for c in cl.candidates) == [0, 1, 2]
    for rep in cl.candidates:
        assert any(rep is c for c in cands)  # a real candidate, not a centroid
    # every candidate's label is its group's representative's label
    for c, lab in zip(cands, cl.labels):
        assert group_of[cl.candidates[lab].index] == group_of[c.index]


def test_k_is_capped_by_distinct_trails():
    same = [_candidate(i, _arc(1, 1.0)) for i in range(4)]
    other = [_candidate(4, _arc(-1, 1.0))]
    cl = vlmplan.cluster(same + other, k=5)
    assert cl.k == 2 and sorted(cl.sizes) == [1, 4]
    assert vlmplan.cluster(same, k=3).k == 1


def test_planned_candidates_cluster_deterministically():
    problem = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    cands = vlmplan.sample(problem, 50, seed=0)
    a = vlmplan.cluster(cands, k=6, seed=0)
    b = vlmplan.cluster(vlmplan.sample(problem, 50, seed=0), k=6, seed=0)
    assert a.k == 6 and sum(a.sizes) == len(cands) == len(a.labels)
    assert [c.index for c in a] == [c.index for c in b]
    assert [c.index for c in a] == sorted(c.index for c in a)
    assert len({c.index for c in a}) == 6
    # each representative is in its own cluster
    pos = {c.index: i for i, c in enumerate(cands)}
    for lab, rep in enumerate(a.candidates):
        assert a.labels[pos[rep.index]] == lab


def test_arm_candidates_cluster_on_end_effector_paths():
    problem = vlmplan.scenes.problem("panda_tabletop/left_to_right")
    cands = vlmplan.sample(problem, 12, seed=1)
    cl = vlmplan.cluster(cands, k=4, seed=0)
    assert 1 <= cl.k <= 4 and sum(cl.sizes) == len(cands)
    assert all(c.ee_path.shape[1] == 3 for c in cl)


@pytest.mark.parametrize("kwargs", [{"k": 0}, {"k": 2.5}, {"seed": -1}, {"waypoints": 1}])
def test_bad_arguments(kwargs):
    cands = [_candidate(i, _arc(1, 0.5 * i)) for i in range(3)]
    with pytest.raises(vlmplan.SettingsError):
        vlmplan.cluster(cands, **kwargs)


def test_no_candidates_is_a_clear_error():
    with pytest.raises(vlmplan.SettingsError, match="no candidates"):
        vlmplan.cluster([])
