"""VLM answer parsing: scores and the final colour from JSON or free text; hallucinated colours
and unparseable answers are recorded, never raised."""

import time

import pytest

from vlmplan.render.palette import PALETTE
from vlmplan.scoring import Answer
from vlmplan.vlm import ALL_COLOUR_NAMES, parse_answer

SHOWN = ["red", "blue", "green", "yellow", "purple"]


def test_palette_names_match_the_renderer():
    assert ALL_COLOUR_NAMES == tuple(name for name, _ in PALETTE)


def test_the_scorers_own_answer_text_round_trips():
    a = Answer({"red": 85.0, "blue": 70.0, "green": 12.0}, "red")
    p = parse_answer(a.text, ["red", "blue", "green"])
    assert p.scores == a.scores and p.best == "red" and not p.hallucination
    assert p.to_answer() == Answer(a.scores, "red", understood=True, message="")


@pytest.mark.parametrize(
    "text, scores, best",
    [
        ('```json\n{"scores": {"Red": 85, "blue": "70/100"}, "best": "Blue"}\n```', {"red": 85, "blue": 70}, "blue"),
        ('{"red": 85, "green": 60}', {"red": 85, "green": 60}, "red"),
        (
            'Here you go: {"scores": [{"color": "yellow", "score": 40}, {"color": "purple", "score": 90}],'
            ' "final_answer": "the purple trajectory"} Hope it helps.',
            {"yellow": 40, "purple": 90},
            "purple",
        ),
        ("Red: 85/100\nBlue: 70/100\nThe color with the highest score is blue.", {"red": 85, "blue": 70}, "blue"),
        (
            "**Blue** - 70 out of 100\n- green (60/100)\n* Yellow — 55\nRed (85/100)",
            {"blue": 70, "green": 60, "yellow": 55, "red": 85},
            "red",
        ),
        ("1. RED: 8.5/10\n2. Blue: 90%\n\nBest: BLUE", {"red": 85, "blue": 90}, "blue"),
        ("| colour | score |\n|---|---|\n| red | 30 |\n| green | 75 |", {"red": 30, "green": 75}, "green"),
        ("The red trajectory scores 40 and the green path gets 65.", {"red": 40, "green": 65}, "green"),
        ("Answer: the purple trajectory", {}, "purple"),
        ("Green is the best; red avoids 2 boxes but is too long.", {}, "green"),
        ("Red: 40. Thinking again... Red: 95, Blue: 60", {"red": 95, "blue": 60}, "red"),
        ("Red: 85 (best), Blue: 70", {"red": 85, "blue": 70}, "red"),
        ("The best is the blue one, left of the white start ring.", {}, "blue"),
    ],
)
def test_scores_and_best(text, scores, best):
    p = parse_answer(text, SHOWN)
    assert p.scores == pytest.approx(scores)
    assert p.best == best and p.named == best
    assert not p.hallucination and not p.parse_failure
    assert p.to_answer().understood and p.to_answer().best == best


def test_a_colour_not_shown_is_a_hallucination():
    p = parse_answer("Red: 40\nViolet: 90\nThe best is violet.", SHOWN)
    assert p.hallucination and p.best is None and p.named == "violet"
    assert p.scores == {"red": 40} and p.unknown_colours == ("violet",)
    a = p.to_answer()
    assert not a.understood and a.best is None and "violet" in a.message
    # a palette colour that is not among this image's colours
    assert parse_answer("Best: orange", ["red", "blue"]).hallucination
    # the top score going to an unshown colour, with no statement
    assert parse_answer("red 10, teal 80", ["red", "blue"]).hallucination


def test_no_colour_is_a_parse_failure_and_a_tie_chooses_nothing():
    for text in ["I cannot see the image.", "redirect the greenish bluebird", ""]:
        p = parse_answer(text, SHOWN)
        assert p.parse_failure and p.best is None and not p.to_answer().understood
    tie = parse_answer("Red: 50, Blue: 50", SHOWN)
    assert not tie.parse_failure and tie.best is None and not tie.to_answer().understood
    undecided = parse_answer("I see red and blue lines but cannot decide.", SHOWN)
    assert not undecided.parse_failure and undecided.best is None


def test_colours_given_in_any_case_are_returned_as_given():
    p = parse_answer("RED: 10\nblue: 20", ["Red", "Blue"])
    assert p.scores == {"Red": 10, "Blue": 20} and p.best == "Blue"


@pytest.mark.parametrize(
    "text",
    [
        "",
        " ",
        "\x00\xff\ufffd" * 1000,
        "{",
        "```json\n{not json}\n```",
        "[[[[" * 10000,
        "{" * 5000 + "}" * 5000,
        "red: 1e309999",
        "red: 99999999999.999999/0",
        "🟥 red 🟦: ∞",
        "best best best answer answer " * 2000,
        "red: " + "9" * 100000,
        '{"scores": {"red": NaN, "blue": Infinity}, "best": 3}',
        '{"best": ["red"], "scores": null}',
    ],
)
def test_never_raises(text):
    p = parse_answer(text, SHOWN)
    assert isinstance(p.to_answer(), Answer)


def test_huge_answers_are_fast():
    text = "Red: 85/100, the best path **blue** - 70 out of 100; green (60/100)\n" * 20000
    t = time.perf_counter()
    p = parse_answer(text, SHOWN)
    assert time.perf_counter() - t < 10
    assert p.scores == {"red": 85, "blue": 70, "green": 60}


def test_non_strings_are_a_type_error():
    with pytest.raises(TypeError):
        parse_answer(None, SHOWN)
    with pytest.raises(TypeError):
        parse_answer(b"red: 80", SHOWN)


@pytest.mark.parametrize(
    "text",
    [
        "Red: 90/100\nBlue: 90/100\nThe best are red and blue.",
        "Red: 90/100\nBlue: 90/100\nThe best are blue and red.",
        "Red: 90/100\nBlue: 80/100\nRed and blue are the best.",
        "Either blue or red is the best.",
        "The colors with the highest score are red, green and blue.",
        "Red and blue tie for the highest score.",
        "Blue ties with red for the best.",
        "Best: red/blue",
        '{"scores": {"red": 90, "blue": 90}, "best": "red and blue"}',
        '{"scores": {"red": 95, "blue": 90}, "best": ["blue", "red"]}',
        "The best is red. On reflection, the best are red and blue.",
    ],
)
def test_several_colours_named_as_best_choose_nothing(text):
    p = parse_answer(text, SHOWN)
    assert p.best is None and {"red", "blue"} <= set(p.several), p
    assert not p.parse_failure and not p.hallucination
    a = p.to_answer()
    assert not a.understood and a.best is None and "several colours" in a.message


def test_a_choice_after_a_list_or_a_tie_is_still_a_choice():
    for text, best in [
        ("The best is red and blue is the worst.", "red"),  # the list goes on as a new clause
        ("The best is red, then blue.", "red"),  # a ranking, not a list
        ("The best are red and blue. On reflection, the best is blue.", "blue"),  # the last statement
        ("Red: 90/100\nBlue: 90/100\nThe color with the highest score is red.", "red"),  # the model broke its tie
        ("Best: the red one, left of the white and grey ring.", "red"),
    ]:
        p = parse_answer(text, SHOWN)
        assert p.best == best and not p.several, (text, p)
    # naming an unshown colour among the best is a hallucination too
    p = parse_answer("The best are red and violet.", SHOWN)
    assert p.best is None and p.several == ("red", "violet") and p.hallucination


def test_scores_keep_their_sign_and_scores_out_of_range_are_parse_failures():
    p = parse_answer("Red: 40\nBlue: 60\nGreen: 20", SHOWN)
    assert p.scores == {"red": 40, "blue": 60, "green": 20} and p.best == "blue" and not p.out_of_range
    assert parse_answer("**Blue** - 70 out of 100", SHOWN).scores == {"blue": 70}  # a dash, not a sign
    for text, scores, bad in [
        ("Red: -50\nBlue: -10", {"red": -50, "blue": -10}, {"red": -50, "blue": -10}),
        ("Red: \u221250\nBlue: 20", {"red": -50, "blue": 20}, {"red": -50}),  # U+2212 minus
        ("| red | -5 |\n| blue | 60 |", {"red": -5, "blue": 60}, {"red": -5}),
        ("Red: 250/100\nBlue: 95/100", {"red": 250, "blue": 95}, {"red": 250}),
        ("Red: 12/10\nBlue: 9/10\nThe best is red.", {"red": 120, "blue": 90}, {"red": 120}),
        ('{"scores": {"red": 100000, "blue": 95}}', {"red": 100000, "blue": 95}, {"red": 100000}),
        ('{"scores": {"red": -50, "blue": -90}, "best": "red"}', {"red": -50, "blue": -90}, {"red": -50, "blue": -90}),
        ('{"scores": {"red": "-50", "blue": "20/100"}}', {"red": -50, "blue": 20}, {"red": -50}),
    ]:
        p = parse_answer(text, SHOWN)
        assert p.scores == pytest.approx(scores), text
        assert dict(p.out_of_range) == pytest.approx(bad), text
        assert p.parse_failure and p.best is None, text  # never a choice, even with a final statement
        a = p.to_answer()
        assert not a.understood and a.best is None and "score out of range" in a.message
    edge = parse_answer("Red: 0/100\nBlue: 100/100", SHOWN)
    assert edge.best == "blue" and not edge.parse_failure  # 0 and 100 are on the scale
