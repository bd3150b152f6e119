"""Fine-tuning export: split by problem, balanced test types, files that `datasets` loads, and
every expected answer parses back to its truth."""

import json

import pytest

from vlmplan.cli import main
from vlmplan.dataset import build, load_manifest
from vlmplan.vlm.parse import parse_answer

SMALL = {
    "name": "sft",
    "seed": 1,
    "n_candidates": 16,
    "k": 4,
    "quotas": {"navigation": {"proximity": 14, "style": 8}, "manipulation": {"proximity": 1, "style": 1}},
    "layouts": ["single"],
    "width": 96,
    "height": 72,
    # thumbnails this small cannot show every trail clearly; the visibility gate is tested at
    # full size (tests/test_showing.py)
    "min_visible": {"truth": 0.0, "rival": 0.0},
}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("sftds")
    build(SMALL, out, executor="serial", progress=False)
    return out


def test_export_splits_by_problem_and_answers_parse_back(dataset, tmp_path):
    assert main(["export-sft", "--dataset", str(dataset), "--out", str(tmp_path), "--train", "14", "--test", "8"]) == 0
    lf = tmp_path / "llamafactory"
    info = json.loads((lf / "dataset_info.json").read_text())
    assert info["vlmplan_train"]["formatting"] == "sharegpt"
    train, test = (json.loads((lf / f"{n}.json").read_text()) for n in ("train", "test"))
    assert 0 < len(test) <= 8 and 0 < len(train) <= 14
    trl = [json.loads(x) for x in (tmp_path / "trl" / "test.jsonl").read_text().splitlines()]
    problems = lambda rows: {r["id"].rsplit("_", 1)[0] for r in rows}  # noqa: E731
    assert not problems(train) & problems(test)  # no problem (image set) in both splits
    bases = {i["id"]: i["problem_id"].split("@")[0] for i in load_manifest(dataset)}
    # no jitter of a test problem in train: the base problems are apart too
    assert not {bases[r["id"]] for r in train} & {bases[r["id"]] for r in trl}
    types = [r["preference_type"] for r in trl]
    assert types.count("proximity") == types.count("style") == 4  # the study's balance: half and half
    for row in trl:
        answer = row["messages"][1]["content"][0]["text"]
        colours = [line.split(":")[0].lower() for line in answer.splitlines()[:-1]]
        assert parse_answer(answer, colours).best == row["truth_colour"]
        assert (tmp_path / "trl" / row["images"][0]).resolve().is_file()
    for row in train:
        assert row["messages"][0]["content"].startswith("<image>This picture shows a robot")
    datasets = pytest.importorskip("datasets")
    ds = datasets.load_dataset("json", data_files=str(tmp_path / "trl" / "train.jsonl"))["train"]
    assert len(ds) == len(train)


def test_export_errors(dataset, tmp_path, capsys):
    assert main(["export-sft", "--dataset", str(dataset), "--out", str(tmp_path), "--layout", "gallery"]) == 2
    assert "no 'gallery' image" in capsys.readouterr().err
