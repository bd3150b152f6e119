"""Scorers answer like a VLM: scores per colour and the best colour; geometric agrees with the
automatic ground truth (a consistency check), random is near chance, and an instruction the
vocabulary does not know is reported, not guessed."""

import numpy as np
import pytest

import vlmplan
from vlmplan.annotate import annotate
from vlmplan.cli import main
from vlmplan.scoring import GeometricScorer, RandomScorer, Shown, get_scorer

COLOURS = ["red", "blue", "green", "yellow", "purple", "orange"]


@pytest.fixture(scope="module")
def shown_sets():
    out = []
    for name in [
        "two_room_flat/sofa_to_bed",
        "studio_apartment/sofa_to_fridge",
        "panda_tabletop/left_to_right",
        "l_shaped_flat/bed_to_fridge",
        "panda_desk/mug_to_book",
        "panda_kitchen_table/can_to_bowl",
    ]:
        p = vlmplan.scenes.problem(name)
        out.append((p, list(vlmplan.cluster(vlmplan.sample(p, 50, seed=0), k=6, seed=0))))
    return out


def test_geometric_agrees_with_ground_truth_and_random_is_near_chance(shown_sets):
    geo, rnd = GeometricScorer(), RandomScorer(seed=0)
    hits_geo = hits_rnd = total = 0
    for problem, shown in shown_sets:
        colours = COLOURS[: len(shown)]
        for g in annotate(problem, shown, seed=0):
            a = geo.answer(Shown(problem, shown, colours), g.instruction)
            assert a.understood and set(a.scores) == set(colours)
            hits_geo += a.best == colours[g.truth]
            for _ in range(20):
                hits_rnd += rnd.answer(Shown(problem, shown, colours), g.instruction).best == colours[g.truth]
            total += 1
    assert total >= 10
    assert hits_geo == total
    assert abs(hits_rnd / (20 * total) - 1 / 6) < 0.06


def test_unknown_instruction_is_reported(shown_sets):
    problem, shown = shown_sets[0]
    a = GeometricScorer().answer(Shown(problem, shown, COLOURS), "sing a song")
    assert not a.understood and a.best is None and "no known preference" in a.message
    assert "could not rate" in a.text


def test_answer_text_reads_like_the_prompt_asks(shown_sets):
    problem, shown = shown_sets[0]
    a = GeometricScorer().answer(Shown(problem, shown, COLOURS), "take the shortest path to the bed")
    assert a.text.splitlines()[-1] == f"The color with the highest score is {a.best}."
    assert max(a.scores.values()) == 100.0


def test_bad_scorer_and_colours(shown_sets):
    with pytest.raises(vlmplan.SettingsError, match="unknown scorer"):
        get_scorer("gpt-7")
    problem, shown = shown_sets[0]
    with pytest.raises(vlmplan.SettingsError):
        GeometricScorer().answer(Shown(problem, shown, COLOURS[:2]), "go straight")


def test_select_command_writes_the_choice(tmp_path, capsys):
    assert (
        main(
            [
                "select",
                "--instruction",
                "Go to the bed in a zigzag",
                "-n",
                "20",
                "-k",
                "4",
                "--width",
                "320",
                "--height",
                "240",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "read: zigzag" in out and "chosen:" in out
    assert (tmp_path / "choice.png").exists() and (tmp_path / "single_perspective.png").exists()
    assert (tmp_path / "gallery.png").exists() and (tmp_path / "choice.json").exists()
    chosen = np.load(tmp_path / "choice_path.npy")
    assert chosen.shape[1] == 2
    assert main(["select", "--instruction", "dance", "-n", "8", "-k", "2", "--out", str(tmp_path / "x")]) == 3
