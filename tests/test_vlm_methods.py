"""Query methods build the study's prompts with the right images and combine answers."""

import pytest

import vlmplan
from vlmplan.vlm.methods import METHODS, QueryMethod, run_method, single_score

COLOURS = ["red", "blue", "green"]
IMAGES = {"single": b"S", "multi": [b"M0", b"M1", b"M2"], "gallery": b"G"}
INSTR = "Go to the bed, staying away from the lamp"


def _fake_vlm(answers):
    """A stand-in model: returns the scripted answer texts and records what it was sent."""
    sent = []

    def send(requests):
        sent.append(requests)
        return [answers(r) for r in requests]

    return send, sent


def test_single_uses_the_study_prompt_and_one_image():
    send, sent = _fake_vlm(
        lambda r: "Red: 20/100\nBlue: 90/100\nGreen: 40/100\nThe color with the highest score is blue."
    )
    answer, requests = run_method(QueryMethod("single"), INSTR, COLOURS, IMAGES, send)
    assert answer.best == "blue" and answer.scores["red"] == 20.0
    assert len(requests) == 1 and requests[0].images == (b"S",)
    assert requests[0].prompt.startswith("This picture shows a robot in a simulated environment.")
    assert f"User instruction: {INSTR}." in requests[0].prompt


def test_multi_asks_once_per_trail_and_compares_scores():
    scores = {"red": 30, "blue": 55, "green": 80}
    send, sent = _fake_vlm(lambda r: f"This path keeps away from the lamp. Score: {scores[r.colour]}/100")
    answer, requests = run_method(QueryMethod("multi"), INSTR, COLOURS, IMAGES, send)
    assert [r.images for r in requests] == [(b"M0",), (b"M1",), (b"M2",)]
    assert all(r.colour in r.prompt for r in requests)
    assert answer.best == "green" and answer.scores == {"red": 30.0, "blue": 55.0, "green": 80.0}
    send, _ = _fake_vlm(lambda r: "Score: 50/100")
    assert run_method(QueryMethod("multi"), INSTR, COLOURS, IMAGES, send)[0].best is None  # a tie


def test_context_describes_then_rates_with_the_description():
    def answers(r):
        return '{"objects": ["lamp near the bed"]}' if r.role == "describe" else "Best: red"

    send, sent = _fake_vlm(answers)
    answer, requests = run_method(QueryMethod("context"), INSTR, COLOURS, IMAGES, send)
    assert len(sent) == 2 and sent[0][0].role == "describe"
    assert "lamp near the bed" in sent[1][0].prompt and answer.best == "red"


def test_gallery_and_geometry():
    send, _ = _fake_vlm(lambda r: "Row green is best. The color with the highest score is green.")
    answer, requests = run_method(QueryMethod("gallery"), INSTR, COLOURS, IMAGES, send)
    assert requests[0].images == (b"G",) and answer.best == "green"
    feats = [(c, {"length": "8.1 m", "nearest lamp": "0.4 m"}) for c in COLOURS]
    send, _ = _fake_vlm(lambda r: "The color with the highest score is red.")
    answer, requests = run_method(QueryMethod("geometry"), INSTR, COLOURS, IMAGES, send, features=feats)
    assert "- blue: length 8.1 m, nearest lamp 0.4 m" in requests[0].prompt and answer.best == "red"


def test_a_hallucinated_colour_is_not_an_answer():
    send, _ = _fake_vlm(lambda r: "The color with the highest score is violet.")
    answer, _ = run_method(QueryMethod("single"), INSTR, COLOURS, IMAGES, send)
    assert answer.best is None and not answer.understood


def test_bad_method_template_and_images(tmp_path):
    with pytest.raises(vlmplan.SettingsError, match="unknown query method"):
        QueryMethod("telepathy")
    with pytest.raises(vlmplan.SettingsError, match="cannot read prompt template"):
        QueryMethod("single", templates_dir=tmp_path).first_step(INSTR, COLOURS, IMAGES)
    (tmp_path / "single.txt").write_text("Mine: {instruction}")
    assert (
        QueryMethod("single", templates_dir=tmp_path).first_step(INSTR, COLOURS, IMAGES)[0].prompt == f"Mine: {INSTR}"
    )
    with pytest.raises(vlmplan.SettingsError, match="needs the 'gallery'"):
        QueryMethod("gallery").first_step(INSTR, COLOURS, {"single": b"S"})
    assert set(METHODS) == {"single", "multi", "context", "gallery", "geometry"}


def test_single_score_reading():
    assert single_score("I'd say Score: 85/100") == 85.0
    assert single_score("It earns 70 out of 100.") == 70.0
    assert single_score("no number here") is None


@pytest.mark.parametrize("name", sorted(METHODS))
def test_an_instruction_ending_in_a_full_stop_reads_once_in_every_prompt(name):
    """Dataset instructions are sentences ("... the lamp."); the templates add their own full stop."""
    send, sent = _fake_vlm(lambda r: "Score: 50/100\nRed: 90/100\nThe color with the highest score is red.")
    feats = [(c, {"length": 1.0}) for c in COLOURS]
    run_method(QueryMethod(name), INSTR + ".", COLOURS, IMAGES, send, features=feats)
    prompts = [r.prompt for batch in sent for r in batch if "User instruction" in r.prompt]
    assert prompts and all(f"User instruction: {INSTR}. Give" in p and ".." not in p for p in prompts)


def test_single_score_keeps_the_sign_and_the_range():
    assert single_score("Score: -20/100") is None  # not 20
    assert single_score("It gets \u221220 out of 100") is None
    assert single_score("Score: 150/100") is None
    send, _ = _fake_vlm(lambda r: "Score: -90/100" if r.colour == "red" else "Score: 40/100")
    answer, _ = run_method(QueryMethod("multi"), INSTR, COLOURS, IMAGES, send)
    assert "red" not in answer.scores  # an out-of-range score never decides
