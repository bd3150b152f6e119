"""The main job: `vlmplan plan` plans, clusters, renders every layout and writes the outputs."""

import json

from PIL import Image

from vlmplan.cli import main


def test_plan_writes_every_layout(tmp_path, capsys):
    assert main(["plan", "-n", "12", "-k", "3", "--width", "320", "--height", "240", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "12 candidates" in out and "3 clusters shown" in out
    for name in ["single_perspective.png", "single_top.png", "multi_0.png", "multi_2.png", "gallery.png",
                 "candidates.png", "candidates.npz", "candidates.json"]:
        assert (tmp_path / name).exists(), name
        assert f"wrote {tmp_path / name}" in out
    assert not (tmp_path / "multi_3.png").exists()
    with Image.open(tmp_path / "single_top.png") as im:
        assert im.size == (320, 240)
    meta = json.loads((tmp_path / "candidates.json").read_text())
    shown = [c for c in meta["candidates"] if c["shown_as"]]
    assert len(shown) == 3 and sum(c["cluster_size"] for c in shown) == 12


def test_plan_arm_without_images(tmp_path, capsys):
    assert main(["plan", "--problem", "panda_tabletop/left_to_right", "-n", "6", "-k", "2", "--no-images",
                 "--out", str(tmp_path)]) == 0
    assert (tmp_path / "candidates.json").exists() and not (tmp_path / "single_top.png").exists()


def test_bad_problem_is_a_clear_error(tmp_path, capsys):
    assert main(["plan", "--problem", "nowhere/nothing", "--out", str(tmp_path)]) == 2
    assert "no built-in problem 'nowhere/nothing'" in capsys.readouterr().err


def test_import_prints_nothing():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import vlmplan"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout == "" and r.stderr == "", (r.stdout, r.stderr)
