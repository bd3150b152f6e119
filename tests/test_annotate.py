"""Automatic ground truth: every kept instruction has a unique best candidate by its margin, the
instruction parses back to its preference, colour positions can be balanced, and human
annotation files are read with clear errors."""

import numpy as np
import pytest

import vlmplan
from vlmplan.annotate import annotate, colour_order, load_human_annotations
from vlmplan.preferences import RELATIVE_MARGIN, Preference, context, judge, parse


@pytest.fixture(scope="module")
def shown_flat():
    p = vlmplan.scenes.problem("two_room_flat/sofa_to_bed")
    return p, list(vlmplan.cluster(vlmplan.sample(p, 50, seed=0), k=6, seed=0))


def test_every_item_has_a_unique_best_by_margin(shown_flat):
    problem, shown = shown_flat
    items = annotate(problem, shown, seed=0)
    assert len(items) >= 3 and {g.type for g in items} == {"proximity", "style"}
    ctxs = [context(problem, c) for c in shown]
    for g in items:
        values = [g.preference.value(x) for x in ctxs]  # recomputed independently
        ranked = sorted((v, i) for i, v in enumerate(values) if v is not None)
        assert ranked[-1][1] == g.truth
        entry = g.preference.entry
        if len(ranked) > 1:  # else the truth is the only trail the rule can credit
            best, second, worst = ranked[-1][0], ranked[-2][0], ranked[0][0]
            assert best - second >= entry.margin[problem.task]
            assert best - second >= RELATIVE_MARGIN * (best - worst)
        assert judge(g.preference, ctxs).reason == ""
        assert g.preference in parse(g.instruction, problem.scene), g.instruction
    assert len({g.preference.kind for g in items}) == len(items)
    assert annotate(problem, shown, seed=0) == items  # deterministic
    assert len(annotate(problem, shown, seed=0, max_items=2)) == 2


def _line(*pts):
    return vlmplan.Candidate(0, np.array(pts, dtype=float), "test", "test", 0, 0.0, 0.0, 0, 0.0)


def test_ties_are_not_ground_truth():
    scene = vlmplan.Scene("open", ((0.0, 0.0), (12.0, 8.0)), [])
    problem = vlmplan.NavigationProblem(scene, start=(1.0, 4.0), goal=(9.0, 4.0), robot_radius=0.2)
    short = _line((1, 4), (5, 4.5), (9, 4))  # 8.06 m
    almost = _line((1, 4), (5, 4.9), (9, 4))  # 8.20 m: 0.14 m longer, not clearly
    longer = _line((1, 4), (5, 6.8), (9, 4))  # 9.76 m: the shortest is 17 % shorter (lengths compared by eye)
    far = _line((1, 4), (5, 7.5), (9, 4))  # 10.6 m
    ctxs = lambda cs: [context(problem, c) for c in cs]  # noqa: E731
    tie = judge(Preference("shortest"), ctxs([short, almost, far]))
    assert tie.truth is None and tie.reason.startswith("tie")
    clear = judge(Preference("shortest"), ctxs([short, longer, far]))
    assert clear.truth == 0 and clear.margin == pytest.approx(1.70, abs=0.01)
    eleven = judge(Preference("shortest"), ctxs([short, _line((1, 4), (5, 6.0), (9, 4)), far]))  # 8.94 m
    assert eleven.truth is None and "15% of the runner-up" in eleven.reason


def test_colour_order_puts_the_truth_where_asked_and_balances():
    rng = np.random.default_rng(0)
    positions = []
    for item in range(60):
        order = colour_order(6, truth=item % 4, target_position=item % 6, rng=rng)
        assert sorted(order) == list(range(6))
        positions.append(order.index(item % 4))
    assert np.bincount(positions, minlength=6).tolist() == [10] * 6


def test_human_annotations(tmp_path):
    csv_file = tmp_path / "a.csv"
    csv_file.write_text("problem_id,instruction,colour\np1,Stay away from the lamp,Red\n")
    assert load_human_annotations(csv_file)[0].colour == "red"
    jl = tmp_path / "a.jsonl"
    jl.write_text('{"problem_id": "p1", "instruction": "go straight", "colour": "blue"}\n{"problem_id": "p2"}\n')
    with pytest.raises(vlmplan.VlmplanError, match="line 2: field 'instruction'"):
        load_human_annotations(jl)
    with pytest.raises(vlmplan.VlmplanError, match="must be .csv or .jsonl"):
        load_human_annotations(tmp_path / "a.txt")


@pytest.mark.parametrize("name", vlmplan.scenes.problem_names())
def test_the_goal_is_never_also_the_preference_object(name):
    """'Head to the island, passing close to the island' says nothing every path does not do."""
    from vlmplan.annotate import candidate_preferences
    from vlmplan.preferences import goal_landmark

    problem = vlmplan.scenes.problem(name)
    goal = goal_landmark(problem)
    prefs = candidate_preferences(problem)
    assert prefs, name
    assert all(goal not in p.objects for p in prefs), (goal, [p for p in prefs if goal in p.objects])
    # the exclusion only drops the goal: other unique objects are still offered
    assert any(p.objects for p in prefs)
