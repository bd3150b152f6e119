"""vlmplan report: figures recomputed by hand from hand-written records, Wilson intervals against
known values, PNG plots, several runs side by side, and bad input."""

import json
import random

import pytest

from vlmplan import VlmplanError
from vlmplan.report import report, wilson

COLOURS = ["red", "blue", "green", "orange", "purple", "cyan"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _records(model, method, n, seed, p_correct):
    rng = random.Random(seed)
    rows = []
    for i in range(n):
        task = ("navigation", "manipulation")[i % 2]
        pref = ("proximity", "style")[(i // 2) % 2]
        scene = ("two_room_flat", "kitchen", "office")[i % 3]
        truth = COLOURS[i % len(COLOURS)]
        correct = rng.random() < p_correct
        parse_failure = not correct and rng.random() < 0.3
        best = None if parse_failure else (truth if correct else COLOURS[(i + 1) % len(COLOURS)])
        rows.append(
            {
                "id": f"item{i}",
                "problem_id": f"{scene}/problem{i % 4}@{i % 2}",
                "task": task,
                "preference_type": pref,
                "method": method,
                "scorer": "openai",
                "model": model,
                "answer": "...",
                "scores": {c: float(j) for j, c in enumerate(COLOURS)},
                "best": best,
                "truth_colour": truth,
                "correct": correct,
                "hallucination": (not correct) and rng.random() < 0.2,
                "parse_failure": parse_failure,
                "understood": True,
                "prompt_tokens": 600 + i,
                "completion_tokens": 20 + (i % 5),
                "requests": 1,
                "latency_s": 0.1,
            }
        )
    return rows


def _item(id, colours, truth_position=None, truth_colour=None, scene="lab"):
    """A manifest line (vlmplan.records.Item) with the fields a report reads and plain others."""
    if truth_position is None:
        truth_position = colours.index(truth_colour)
    return {
        "id": id,
        "problem_id": f"{scene}/p@0",
        "problem_key": "nav_0000",
        "scene": scene,
        "task": "navigation",
        "start": [0.0, 0.0],
        "goal": [1.0, 1.0],
        "preference_type": "proximity",
        "preference": "x",
        "instruction": "Go.",
        "truth_colour": colours[truth_position],
        "truth_position": truth_position,
        "colours": colours,
        "images": {},
        "candidates": [],
    }


def _write(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


@pytest.fixture
def two_runs(tmp_path):
    a = _write(tmp_path / "a.jsonl", _records("qwen", "single", 40, 1, 0.7))
    b = _write(tmp_path / "b.jsonl", _records("gpt", "multi", 30, 2, 0.4))
    return a, b


def test_wilson_known_values():
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.490, abs=1e-3) and hi == pytest.approx(0.943, abs=1e-3)
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.278, abs=1e-3)
    lo, hi = wilson(10, 10)
    assert hi == 1.0 and lo == pytest.approx(0.722, abs=1e-3)
    assert wilson(0, 0) == (0.0, 1.0)
    lo, hi = wilson(50, 100)  # symmetric about 1/2
    assert lo == pytest.approx(1 - hi) and lo == pytest.approx(0.4038, abs=1e-3)
    with pytest.raises(VlmplanError):
        wilson(3, 2)


def test_figures_match_a_hand_count(two_runs, tmp_path):
    md = report(list(two_runs), tmp_path / "out")
    out = md.parent
    summary = json.loads((out / "report.json").read_text())
    assert summary["labels"] == ["qwen/single", "gpt/multi"]
    for path, label in zip(two_runs, summary["labels"]):
        rows = [json.loads(line) for line in path.read_text().splitlines()]
        res = summary["results"][label]
        assert res["overall"]["n"] == len(rows)
        assert res["overall"]["accuracy"] == pytest.approx(sum(r["correct"] for r in rows) / len(rows))
        for key in ("task", "preference_type"):
            for value in {r[key] for r in rows}:
                sel = [r for r in rows if r[key] == value]
                got = res["by"][key][value]
                assert got["n"] == len(sel) and got["correct"] == sum(r["correct"] for r in sel)
                assert got["accuracy"] == pytest.approx(got["correct"] / len(sel))
                assert (got["ci_low"], got["ci_high"]) == pytest.approx(wilson(got["correct"], len(sel)))
                assert got["chance"] == pytest.approx(1 / 6)  # six score keys, no dataset
        scenes = {r["problem_id"].split("/")[0] for r in rows}
        assert set(res["by"]["scene"]) == scenes
        for s in scenes:
            sel = [r for r in rows if r["problem_id"].startswith(s + "/")]
            assert res["by"]["scene"][s]["correct"] == sum(r["correct"] for r in sel)
        tokens = sum(r["prompt_tokens"] + r["completion_tokens"] for r in rows) / len(rows)
        assert res["tokens_per_query"] == pytest.approx(tokens)
        assert res["hallucination_rate"] == pytest.approx(sum(r["hallucination"] for r in rows) / len(rows))
        assert res["parse_failure_rate"] == pytest.approx(sum(r["parse_failure"] for r in rows) / len(rows))
    # the CSV carries the same numbers
    lines = (out / "report.csv").read_text().splitlines()
    assert lines[0].startswith("run,model,method,breakdown,group,n,correct")
    overall = [line.split(",") for line in lines[1:] if line.split(",")[3] == "overall"]
    assert [(c[0], c[2], int(c[5])) for c in overall] == [("qwen/single", "single", 40), ("gpt/multi", "multi", 30)]
    text = md.read_text()
    assert "qwen/single" in text and "gpt/multi" in text and "accuracy_task.png" in text


def test_plots_are_pngs_and_deterministic(two_runs, tmp_path):
    report(list(two_runs), tmp_path / "o1")
    report(list(two_runs), tmp_path / "o2")
    names = [
        "accuracy_method.png",
        "accuracy_preference_type.png",
        "accuracy_task.png",
        "accuracy_scene.png",
        "tokens.png",
        "failures.png",
    ]
    for name in names:
        data = (tmp_path / "o1" / name).read_bytes()
        assert data[:8] == PNG_MAGIC
        assert data == (tmp_path / "o2" / name).read_bytes(), name
    assert not (tmp_path / "o1" / "confusion.png").exists()  # needs the dataset's colours


def test_one_file_with_two_runs_and_duplicates(tmp_path):
    rows = _records("m", "single", 10, 3, 0.5) + _records("m", "context", 12, 4, 0.5)
    path = _write(tmp_path / "both.jsonl", rows)
    report([path, path], tmp_path / "out")  # the same file twice: counted once
    summary = json.loads((tmp_path / "out" / "report.json").read_text())
    assert summary["labels"] == ["m/single", "m/context"]
    assert summary["duplicates_skipped"] == 22
    assert set(summary["results"]["m/single"]["by"]["method"]) == {"single"}
    assert summary["results"]["m/context"]["overall"]["n"] == 12


def test_dataset_gives_scene_chance_and_confusion(tmp_path):
    rows = _records("m", "single", 12, 5, 0.5)
    items = []
    for i, r in enumerate(rows):
        k = 4 if i % 2 else 6
        colours = COLOURS[:k]
        r["truth_colour"] = colours[i % k]
        if r["best"] is not None:
            r["best"] = r["truth_colour"] if r["correct"] else colours[(i + 1) % k]
        items.append(_item(r["id"], colours, truth_position=i % k))
    ds = tmp_path / "ds"
    ds.mkdir()
    _write(ds / "manifest.jsonl", items)
    run = _write(tmp_path / "run.jsonl", rows)
    report([run], tmp_path / "out", dataset=ds)
    res = json.loads((tmp_path / "out" / "report.json").read_text())["results"]["m/single"]
    assert list(res["by"]["scene"]) == ["lab"]
    assert res["overall"]["chance"] == pytest.approx((6 * (1 / 4) + 6 * (1 / 6)) / 12)
    c = res["confusion"]
    assert c["k"] == 6 and len(c["matrix"]) == 6
    diag = sum(c["matrix"][i][i] for i in range(6))
    assert diag == sum(r["correct"] for r in rows)
    assert sum(map(sum, c["matrix"])) + sum(c["unanswered"]) == len(rows)
    assert sum(c["unanswered"]) == sum(r["best"] is None for r in rows)
    assert (tmp_path / "out" / "confusion.png").read_bytes()[:8] == PNG_MAGIC


def test_bad_input(tmp_path):
    with pytest.raises(VlmplanError, match="does not exist"):
        report([tmp_path / "missing.jsonl"], tmp_path / "out")
    empty = tmp_path / "empty.jsonl"
    empty.write_text("\n")
    with pytest.raises(VlmplanError, match="no records"):
        report([empty], tmp_path / "out")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"id": "x"}\n')
    with pytest.raises(VlmplanError, match="line 1: not an eval record"):
        report([bad], tmp_path / "out")
    bad.write_text("{not json\n")
    with pytest.raises(VlmplanError, match="not valid JSON"):
        report([bad], tmp_path / "out")
    with pytest.raises(VlmplanError, match="at least one"):
        report([], tmp_path / "out")
    good = _write(tmp_path / "good.jsonl", _records("m", "single", 4, 0, 0.5))
    with pytest.raises(VlmplanError, match="cannot read manifest"):
        report([good], tmp_path / "out", dataset=tmp_path / "nods")


def test_cli_parser(two_runs, tmp_path, capsys):
    from vlmplan.cli import main

    assert main(["report", str(two_runs[0]), str(two_runs[1]), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "report.md").exists()
    assert main(["report", str(tmp_path / "nope.jsonl"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_dataset_truth_corrected_after_the_run_is_used(tmp_path):
    rows = _records("m", "single", 10, 3, 1.0)  # every answer right against the record's truth
    items = [_item(r["id"], COLOURS, truth_colour=r["truth_colour"]) for r in rows]
    corrected = next(c for c in COLOURS if c != rows[0]["best"])  # a human corrected it
    items[0].update(truth_colour=corrected, truth_position=COLOURS.index(corrected))
    ds = tmp_path / "ds"
    ds.mkdir()
    _write(ds / "manifest.jsonl", items)
    run = _write(tmp_path / "run.jsonl", rows)
    report([run], tmp_path / "out", dataset=ds)
    out = json.loads((tmp_path / "out" / "report.json").read_text())
    assert out["regraded"] == 1
    assert out["results"]["m/single"]["overall"]["correct"] == 9
    report([run], tmp_path / "plain")  # without the dataset the records' own grading stands
    assert (
        json.loads((tmp_path / "plain" / "report.json").read_text())["results"]["m/single"]["overall"]["correct"] == 10
    )


def _manifest(run_id, budget):
    """A records file's first line: the run manifest (vlmplan.records.RunManifest) of a budget run."""
    config = {"scorer": "openai", "model": "qwen", "method": "single", "images": {"max_image_tokens": budget}}
    return {"kind": "vlmplan.eval.run", "format": 1, "run_id": run_id, "config": config, "info": {}}


def test_runs_group_by_configuration_and_errors_are_not_graded(tmp_path):
    a_rows = _records("qwen", "single", 20, 7, 0.6)
    b_rows = _records("qwen", "single", 20, 8, 0.3)
    for r in a_rows:
        r["run_id"] = "aaaa"
    for r in b_rows:
        r["run_id"] = "bbbb"
    for r in b_rows[:5]:  # five items of the second run ended in error: no answer
        r.update(correct=False, best=None, error={"kind": "http", "status": 503, "message": "down", "attempts": 6})
    a = _write(tmp_path / "a.jsonl", [_manifest("aaaa", 200), *a_rows])
    b = _write(tmp_path / "b.jsonl", [_manifest("bbbb", 800), *b_rows])
    md = report([a, b], tmp_path / "out")
    summary = json.loads((tmp_path / "out" / "report.json").read_text())
    assert summary["labels"] == ["qwen/single (max_image_tokens=200)", "qwen/single (max_image_tokens=800)"]
    assert summary["duplicates_skipped"] == 0 and summary["errors"] == 5
    second = summary["results"]["qwen/single (max_image_tokens=800)"]
    assert second["errors"] == 5 and second["overall"]["n"] == 15
    assert second["overall"]["correct"] == sum(r["correct"] for r in b_rows[5:])
    assert second["differs"] == {"images.max_image_tokens": 800}
    text = md.read_text()
    assert "What differs between the runs" in text and "`images.max_image_tokens` = 800" in text


def test_bootstrap_over_image_sets():
    from vlmplan.report import bootstrap_interval

    correct = [True, False] * 20
    independent = bootstrap_interval(correct, [f"s{i}" for i in range(40)])
    assert independent == bootstrap_interval(correct, [f"s{i}" for i in range(40)])  # seeded
    lo, hi = wilson(20, 40)
    assert abs(independent[0] - lo) < 0.06 and abs(independent[1] - hi) < 0.06  # close to Wilson's
    # the same 40 answers from 8 sets whose items all agree: far less is known
    clustered = bootstrap_interval([i % 10 < 5 for i in range(40)], [f"s{i // 5}" for i in range(40)])
    assert clustered[1] - clustered[0] > 1.4 * (independent[1] - independent[0])
    assert bootstrap_interval([True, True, False], ["one"] * 3) == pytest.approx((2 / 3, 2 / 3))
    assert bootstrap_interval([], []) == (0.0, 1.0)
