"""Each preference's geometric score ranks hand-made paths the way the words mean, instructions
written from the templates parse back to their preference, and unknown instructions are clear
errors."""

import numpy as np
import pytest

import vlmplan
from vlmplan.planning import Candidate
from vlmplan.preferences import (
    VOCABULARY,
    InstructionError,
    Preference,
    context,
    judge,
    parse,
    score_candidates,
    write_instruction,
)

SCENE = vlmplan.Scene(
    "room",
    ((0.0, 0.0), (10.0, 8.0)),
    [
        vlmplan.Cylinder("lamp", center=(5.0, 4.0, 0.8), radius=0.2, height=1.6),
        vlmplan.Box("sofa", center=(5.0, 1.0, 0.4), size=(2.0, 0.8, 0.8)),
        vlmplan.Box("shelf", center=(5.0, 7.0, 1.0), size=(2.0, 0.5, 2.0)),
        vlmplan.Box("rug", center=(2.5, 4.0, 0.005), size=(1.0, 1.0, 0.01), obstacle=False),
    ],
)
PROBLEM = vlmplan.NavigationProblem(SCENE, start=(1.0, 4.0), goal=(9.0, 4.0), robot_radius=0.2)


def _cand(i, pts):
    pts = np.asarray(pts, dtype=float)
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    return Candidate(i, pts, "test", "test", i, length, 0.0, 0, length)


def _arc(bulge, n=21):
    x = np.linspace(1.0, 9.0, n)
    return np.column_stack([x, 4.0 + bulge * np.sin(np.pi * (x - 1.0) / 8.0)])


HUG_LAMP_ABOVE = _arc(0.5)  # passes 0.5 m north of the lamp (lamp on its right)
FAR_ABOVE = _arc(2.2)  # swings wide north, between lamp and shelf
BELOW = _arc(-1.6)  # passes south of the lamp, between lamp and sofa
ZIGZAG = np.column_stack(
    [np.linspace(1, 9, 17), 4.0 + np.where(np.arange(17) % 2, 1.3, -1.3) * (np.arange(17) % 16 != 0)]
)
ZIGZAG[0], ZIGZAG[-1] = (1.0, 4.0), (9.0, 4.0)
AROUND_STRAIGHTISH = np.array([[1.0, 4.0], [4.0, 4.0], [5.0, 4.6], [6.0, 4.0], [9.0, 4.0]])


def _best(pref, paths):
    cands = [_cand(i, p) for i, p in enumerate(paths)]
    return int(np.argmax(score_candidates(PROBLEM, cands, [pref])))


def test_away_from_and_close_to_the_lamp():
    paths = [HUG_LAMP_ABOVE, FAR_ABOVE]
    assert _best(Preference("away_from", ("lamp",)), paths) == 1
    assert _best(Preference("close_to", ("lamp",)), paths) == 0


def test_left_and_right_of_the_lamp_as_seen_along_the_motion():
    # moving east (+x): passing north of the lamp keeps it on the right = going left of it
    paths = [HUG_LAMP_ABOVE, BELOW]
    assert _best(Preference("left_of", ("lamp",)), paths) == 0
    assert _best(Preference("right_of", ("lamp",)), paths) == 1


def test_between_two_objects():
    paths = [FAR_ABOVE, BELOW]  # FAR_ABOVE crosses the lamp-shelf gap, BELOW the lamp-sofa gap
    assert _best(Preference("between", ("lamp", "shelf")), paths) == 0
    assert _best(Preference("between", ("lamp", "sofa")), paths) == 1


def test_not_over_the_rug():
    over = np.array([[1.0, 4.0], [2.5, 4.0], [4.0, 5.0], [9.0, 4.0]])
    around = np.array([[1.0, 4.0], [2.5, 5.5], [4.0, 5.0], [9.0, 4.0]])
    assert _best(Preference("not_over", ("rug",)), [over, around]) == 1


def test_style_preferences():
    paths = [AROUND_STRAIGHTISH, FAR_ABOVE, ZIGZAG]
    assert _best(Preference("zigzag"), paths) == 2
    assert _best(Preference("straight"), paths) == 0
    assert _best(Preference("shortest"), paths) == 0
    assert _best(Preference("longest"), paths) == 2
    assert _best(Preference("curved"), paths) == 1
    assert _best(Preference("smooth"), [FAR_ABOVE, ZIGZAG]) == 0


@pytest.mark.parametrize("kind", sorted(k for k in VOCABULARY if k != "not_over"))
def test_written_instructions_parse_back(kind):
    entry = VOCABULARY[kind]
    objs = ("lamp", "shelf")[: entry.objects]
    rng = np.random.default_rng(0)
    for _ in range(8):
        text = write_instruction(Preference(kind, objs), PROBLEM, rng)
        parsed = parse(text, SCENE)
        assert parsed == [Preference(kind, objs)], (text, parsed)  # exactly that one preference


def test_goal_is_named_by_its_nearest_object_only_when_it_is_near():
    near_shelf = vlmplan.NavigationProblem(SCENE, start=(1.0, 4.0), goal=(5.0, 6.2), robot_radius=0.2)
    text = write_instruction(Preference("straight"), near_shelf, np.random.default_rng(1))
    assert "the shelf" in text and not text.endswith("..")
    # the goal (9, 4) is 4 m from the nearest object: it is called by the marker the images show
    text = write_instruction(Preference("straight"), PROBLEM, np.random.default_rng(1))
    assert "marked goal" in text and not any(w in text for w in ("lamp", "shelf", "sofa"))


@pytest.mark.parametrize(
    "text",
    [
        "Go to the shelf but don't go near the lamp",
        "go to the shelf, do not pass close to the lamp",
        "go to the shelf without going near the lamp",
        "never get close to the lamp on the way",
        "go to the shelf, not near the lamp",
        "go to the shelf and avoid going near the lamp",
    ],
)
def test_a_negated_close_to_is_read_as_away_from(text):
    """An independent user's "Go to the oven but don't go near the table" was read as
    close_to(table), and the trail closest to the table chosen."""
    assert parse(text, SCENE) == [Preference("away_from", ("lamp",))]


@pytest.mark.parametrize(
    "text, expected",
    [
        ("Avoid the sofa, pass close to the lamp", [("away_from", "sofa"), ("close_to", "lamp")]),
        ("Avoid the sofa; pass close to the lamp", [("away_from", "sofa"), ("close_to", "lamp")]),
        ("Without hurrying, pass close to the lamp", [("close_to", "lamp")]),
        ("Don't rush. Go near the lamp.", [("close_to", "lamp")]),
        ("No, go near the lamp", [("close_to", "lamp")]),
        ("Don't let the robot get near the lamp", [("away_from", "lamp")]),
        ("Don\u2019t go near the lamp", [("away_from", "lamp")]),
        ("You shouldn't go near the lamp", [("away_from", "lamp")]),
    ],
)
def test_a_negation_reaches_its_own_clause_only(text, expected):
    """A review of the first negation reading: a negation in an earlier clause flipped a later
    one ("Avoid the sofa, pass close to the table" gave away_from(table)), and one 5 words back,
    a curly apostrophe or "shouldn't" were missed."""
    assert parse(text, SCENE) == [Preference(k, (o,)) for k, o in expected]


def test_negations_without_a_meaning_are_errors_and_mentions_all_count():
    for text in ("go to the shelf, not in a zigzag", "go avoiding zigzags", "Don't go in a straight line"):
        with pytest.raises(InstructionError, match="negates"):
            parse(text, SCENE)
    with pytest.raises(InstructionError, match="negates 'between the lamp and the shelf'"):
        parse("go but don't pass between the lamp and the shelf", SCENE)
    both = parse("go, passing close to the lamp and not near the sofa", SCENE)
    assert both == [Preference("close_to", ("lamp",)), Preference("away_from", ("sofa",))]
    with pytest.raises(InstructionError, match="both close to and away from the lamp"):
        parse("go near the lamp, but stay away from the lamp", SCENE)
    assert parse("go without moving the hand over the sofa", SCENE) == [Preference("not_over", ("sofa",))]
    for text in ("Don't stay away from the lamp", "Do not avoid the lamp"):  # not away: unstated
        with pytest.raises(InstructionError, match="negates"):
            parse(text, SCENE)
    with pytest.raises(InstructionError, match="no known preference"):  # "never" inside "whenever"
        parse("Whenever possible, pass over the sofa", SCENE)


def test_unknown_instruction_and_object_are_clear_errors():
    with pytest.raises(InstructionError, match="no known preference"):
        parse("do a little dance", SCENE)
    with pytest.raises(InstructionError):
        parse("stay away from the piano", SCENE)
    assert issubclass(InstructionError, vlmplan.VlmplanError)


def test_planned_candidates_can_be_scored():
    cands = vlmplan.sample(PROBLEM, 12, seed=0)
    scores = score_candidates(PROBLEM, list(cands), parse("Go to the shelf, staying away from the lamp.", SCENE))
    assert scores.shape == (len(cands),) and scores.max() == 100.0 and scores.min() == 0.0


def test_self_crossings_counts_every_crossing_once():
    from vlmplan.preferences import self_crossings

    star = np.array([[np.cos(a), np.sin(a)] for a in np.pi / 2 + 4 * np.pi / 5 * np.arange(6)])
    assert self_crossings(star) == 5  # a pentagram drawn in one stroke
    assert self_crossings(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)) == 0
    eight = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float)
    assert self_crossings(eight) == 1
    assert self_crossings(np.zeros((0, 2))) == self_crossings(np.zeros((2, 2))) == 0

    def brute(xy):
        def orient(a, b, c):
            return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

        n = len(xy) - 1
        return sum(
            orient(xy[j], xy[j + 1], xy[i]) * orient(xy[j], xy[j + 1], xy[i + 1]) < 0
            and orient(xy[i], xy[i + 1], xy[j]) * orient(xy[i], xy[i + 1], xy[j + 1]) < 0
            for i in range(n)
            for j in range(i + 2, n)
        )

    rng = np.random.default_rng(0)
    for n in (12, 30, 120):
        walk = rng.normal(size=(n, 2)).cumsum(axis=0)
        assert self_crossings(walk) == brute(walk) > 0


def test_a_weave_that_steps_back_once_leaves_a_weaker_zigzag_undecided():
    """A review: a clear 5-sided weave after a 0.6 m step back under the start marker scored 0,
    and a 3-sided weave beside it became the truth; a person would pick the clearer one."""

    def weave(n_sides, back=0.0):
        xs = np.linspace(1.8, 8.2, n_sides + 2)[1:-1]
        pts = [(1.0, 4.0)] + ([(1.0 - back, 4.0), (1.0, 4.0)] if back else [])
        pts += [(x, 4.0 + 1.3 * (1 if k % 2 == 0 else -1)) for k, x in enumerate(xs)]
        return np.array(pts + [(9.0, 4.0)])

    line = np.array([[1.0, 4.0], [9.0, 4.0]])
    stepping = [_cand(i, p) for i, p in enumerate([weave(5, back=0.6), weave(3), line])]
    j = judge(Preference("zigzag"), [context(PROBLEM, c) for c in stepping])
    assert j.truth is None and "steps back" in j.reason
    clean = [_cand(i, p) for i, p in enumerate([weave(5), weave(3), line])]
    assert judge(Preference("zigzag"), [context(PROBLEM, c) for c in clean]).truth == 0
