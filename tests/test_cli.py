"""The main job: `vlmplan plan` plans, clusters, renders every layout and writes the outputs."""

import json

from PIL import Image

from vlmplan.cli import main


def test_plan_writes_every_layout(tmp_path, capsys):
    assert main(["plan", "-n", "12", "-k", "3", "--width", "320", "--height", "240", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "12 candidates" in out and "3 clusters shown" in out
    for name in [
        "single_perspective.png",
        "single_top.png",
        "multi_0.png",
        "multi_2.png",
        "gallery.png",
        "candidates.png",
        "candidates.npz",
        "candidates.json",
    ]:
        assert (tmp_path / name).exists(), name
        assert f"wrote {tmp_path / name}" in out
    assert not (tmp_path / "multi_3.png").exists()
    with Image.open(tmp_path / "single_top.png") as im:
        assert im.size == (320, 240)
    meta = json.loads((tmp_path / "candidates.json").read_text())
    shown = [c for c in meta["candidates"] if c["shown_as"]]
    assert len(shown) == 3 and sum(c["cluster_size"] for c in shown) == 12


def test_plan_arm_without_images(tmp_path, capsys):
    assert (
        main(
            [
                "plan",
                "--problem",
                "panda_tabletop/left_to_right",
                "-n",
                "6",
                "-k",
                "2",
                "--no-images",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    assert (tmp_path / "candidates.json").exists() and not (tmp_path / "single_top.png").exists()


def test_bad_problem_is_a_clear_error(tmp_path, capsys):
    assert main(["plan", "--problem", "nowhere/nothing", "--out", str(tmp_path)]) == 2
    assert "no built-in problem 'nowhere/nothing'" in capsys.readouterr().err


def test_import_prints_nothing():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import vlmplan"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout == "" and r.stderr == "", (r.stdout, r.stderr)


import os  # noqa: E402

import pytest  # noqa: E402


def _one_line_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (code, err)
    assert len(lines) == 1 and lines[0].startswith("vlmplan: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(
    "argv, says",
    [
        (["plan", "--width", "0", "--no-images"], "width"),
        (["plan", "--height", "-3"], "height"),
        (["plan", "--start", "1", "1"], "--start"),
        (["plan", "--goal", "1", "1", "--start", "2", "2"], "--start and --goal"),
        (["plan", "--radius", "0.4"], "--radius"),
        (["plan", "-n", "0"], "positive integer"),
        (["plan", "--threads", "x"], "positive integer"),
        (["plan", "--time-limit", "nan"], "positive number"),
        (["select", "--instruction", "go", "--scorer", "gpt-9"], "unknown scorer"),
        (["dataset", "build", "--out", "x", "--workers", "0"], "positive integer"),
        (["eval", "--dataset", "x", "--out", "y.jsonl", "--concurrency", "0"], "positive integer"),
        (["eval", "--dataset", "x", "--out", "y.jsonl", "--max-image-tokens", "abc"], "positive integers"),
        (["serve", "x", "--port", "99999"], "port"),
        (["nonsense"], "invalid choice"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(tmp_path, capsys, argv, says):
    os.chdir(tmp_path)
    assert says in _one_line_error(capsys, argv)


def test_a_goal_at_the_start_and_a_shape_without_its_size_are_errors(tmp_path, capsys):
    """An independent user's probe: both ran and exited 0 (50 candidates of length 0; a box with
    no size became a 1 m cube)."""
    import vlmplan

    scene = vlmplan.scenes.two_room_flat().to_dict()
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    argv = ["plan", "--scene-file", str(path), "--out", str(tmp_path / "out"), "--no-images"]
    says = _one_line_error(capsys, argv + ["--start", "1.0", "3.6", "--goal", "1.0", "3.6"])
    assert "is the start: nothing to plan" in says
    del scene["objects"][3]["size" if "size" in scene["objects"][3] else "radius"]
    path.write_text(json.dumps(scene))
    says = _one_line_error(capsys, argv + ["--start", "1", "3.6", "--goal", "8.5", "5"])
    assert "objects[3]" in says and "needs '" in says


def test_a_reader_that_goes_away_loses_no_output(tmp_path):
    """`vlmplan plan | head -1` ended with "cannot write or read: Broken pipe" and no
    candidates.json (an independent user's probe)."""
    import subprocess
    import sys

    out = tmp_path / "o"
    p = subprocess.Popen(
        [sys.executable, "-m", "vlmplan", "plan", "-n", "8", "-k", "3", "--no-images", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert p.stdout is not None and p.stdout.readline()
    p.stdout.close()  # the reader goes away after one line
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0 and err == b"", err
    assert json.loads((out / "candidates.json").read_text())["candidates"]


def test_an_unreachable_goal_says_so(tmp_path, capsys):
    """A wall across the whole floor: every run ends at its limit, and the one line says the goal
    may be unreachable (it said "no candidates to cluster (every planner run failed?)")."""
    scene = {
        "name": "closed",
        "bounds": [[0, 0], [6, 4]],
        "objects": [{"kind": "box", "label": "wall", "center": [3.0, 2.0, 0.5], "size": [0.2, 4.0, 1.0]}],
    }
    path = tmp_path / "closed.json"
    path.write_text(json.dumps(scene))
    argv = ["plan", "--scene-file", str(path), "--start", "1", "2", "--goal", "5", "2", "--no-images"]
    says = _one_line_error(capsys, argv + ["--out", str(tmp_path / "o"), "--time-limit", "0.5", "-n", "4"])
    assert "no planner run reached the goal (4 of 4: 4 limit_reached)" in says and "unreachable" in says


def test_an_output_that_cannot_be_written_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert "not a directory" in _one_line_error(capsys, ["plan", "-n", "4", "-k", "2", "--out", str(blocker)])
    assert "is a directory" in _one_line_error(capsys, ["eval", "--dataset", str(tmp_path), "--out", str(tmp_path)])
    if os.geteuid() != 0:  # root may write anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert "permission denied" in _one_line_error(capsys, ["plan", "-n", "4", "-k", "2", "--out", str(locked)])
