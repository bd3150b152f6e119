"""vlmplan eval over a built dataset: offline scorers, an OpenAI-compatible model served by a
real HTTP server on 127.0.0.1, records, resume after a kill without paying twice."""

import json

import pytest

from vlm_server import Ok, VLMTestServer
from vlmplan.cli import main
from vlmplan.dataset import build
from vlmplan.evaluate import evaluate, summarize

TINY = {
    "name": "tiny-eval",
    "seed": 5,
    "n_candidates": 16,
    "k": 4,
    "quotas": {"navigation": {"proximity": 3, "style": 2}, "manipulation": {"proximity": 2, "style": 1}},
    "max_items_per_problem": 3,
    "layouts": ["single", "multi", "gallery"],
    "width": 96,
    "height": 72,
    "gallery_width": 192,
    "gallery_frames": 2,
}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    build(TINY, out, executor="serial", progress=False)
    return out


def _rows(path):
    """The eval records of a records file (its first line is the run's manifest)."""
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    assert rows[0]["kind"] == "vlmplan.eval.run"
    return rows[1:]


def test_offline_scorers(dataset, tmp_path):
    geo = summarize(evaluate(dataset, tmp_path / "geo.jsonl", scorer="geometric", progress=False))
    assert geo["items"] == 8 and geo["accuracy"] == 1.0  # consistency check: shares the truth's scores
    rnd = summarize(evaluate(dataset, tmp_path / "rnd.jsonl", scorer="random", progress=False))
    assert rnd["accuracy"] < 1.0 and rnd["parse_failure_rate"] == 0.0


def test_model_over_http_records_tokens_and_resumes_from_cache(dataset, tmp_path):
    out = tmp_path / "vlm.jsonl"
    with VLMTestServer(
        default=Ok(
            "Red: 90/100\nBlue: 10/100\nThe color with the highest score is red.",
            prompt_tokens=700,
            completion_tokens=20,
        )
    ) as srv:
        evaluate(dataset, out, scorer="openai", method="single", base_url=srv.base_url, model=srv.model, progress=False)
        rows = _rows(out)
        assert len(rows) == 8 and srv.chat_count == 8
        assert all(r["best"] == "red" and r["prompt_tokens"] == 700 for r in rows)
        assert sum(r["correct"] for r in rows) == sum(r["truth_colour"] == "red" for r in rows)
        first = srv.requests[-1].body
        assert first["temperature"] == 0 and first["messages"][-1]["content"][0]["type"] in ("text", "image_url")
        # a kill after 3 items: the records file keeps its manifest and 3 records (one cut off);
        # the rerun redoes the rest from the cache, so the server sees no new request
        lines = out.read_text().splitlines()
        out.write_text("\n".join(lines[:4]) + "\n" + lines[4][:20])
        evaluate(dataset, out, scorer="openai", method="single", base_url=srv.base_url, model=srv.model, progress=False)
        assert srv.chat_count == 8
        again = _rows(out)  # every line parses again
        assert sorted(r["id"] for r in again) == sorted(r["id"] for r in rows)
        assert [r["best"] for r in again] == ["red"] * 8


def test_multi_and_hallucination(dataset, tmp_path):
    with VLMTestServer(default=Ok("It is violet. Score: 50/100")) as srv:
        out = evaluate(
            dataset,
            tmp_path / "m.jsonl",
            scorer="openai",
            method="multi",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
            limit=2,
            max_image_tokens=16,
        )
        rows = _rows(out)
        assert srv.chat_count == 2 * 4  # one query per trail image
        assert all(not r["correct"] and r["best"] is None for r in rows)  # a 4-way tie is no answer
    with VLMTestServer(default=Ok("The color with the highest score is violet.")) as srv:
        rows = _rows(
            evaluate(
                dataset,
                tmp_path / "h.jsonl",
                scorer="openai",
                base_url=srv.base_url,
                model=srv.model,
                progress=False,
                limit=3,
            )
        )
        assert all(r["hallucination"] and not r["correct"] for r in rows)


def test_geometry_method_sends_the_named_objects_clearances(dataset, tmp_path):
    from vlmplan.dataset import load_manifest
    from vlmplan.preferences import parse
    from vlmplan.scenes import load

    items = [i for i in load_manifest(dataset) if i["preference_type"] == "proximity"]
    assert items
    with VLMTestServer() as srv:
        evaluate(
            dataset,
            tmp_path / "g.jsonl",
            scorer="openai",
            method="geometry",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
        )
        sent = {}
        for req in srv.requests:
            text = json.dumps(req.body)
            sent.update({i["id"]: text for i in items if json.dumps(i["instruction"])[1:-1] in text})
    assert len(sent) == len(items)  # every proximity item's request, found by its instruction
    for item in items:
        obj = parse(item["instruction"], load(item["scene"]))[0].objects[0]
        assert f"clearance to {obj}" in sent[item["id"]] and "length" in sent[item["id"]]


def test_cli_and_errors(dataset, tmp_path, capsys):
    assert main(["eval", "--dataset", str(dataset), "--out", str(tmp_path / "c.jsonl"), "--no-progress"]) == 0
    assert "accuracy: 1.000" in capsys.readouterr().out
    assert (
        main(
            [
                "eval",
                "--dataset",
                str(dataset),
                "--out",
                str(tmp_path / "d.jsonl"),
                "--scorer",
                "openai",
                "--no-progress",
            ]
        )
        == 2
    )
    assert "needs --base-url and --model" in capsys.readouterr().err


def test_token_budget_sweep_hits_its_budgets(dataset, tmp_path):
    import base64
    import io

    from PIL import Image

    from vlmplan.evaluate import sweep
    from vlmplan.vlm.tokens import image_tokens

    with VLMTestServer() as srv:
        summary = sweep(
            dataset,
            tmp_path / "s.jsonl",
            [8, 20],
            scorer="openai",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
            limit=2,
        )
        sent = []
        for req in srv.requests:
            for part in req.body["messages"][-1]["content"]:
                if part.get("type") == "image_url":
                    data = base64.b64decode(part["image_url"]["url"].split(",", 1)[1])
                    with Image.open(io.BytesIO(data)) as im:
                        sent.append(im.size)
    points = json.loads(summary.read_text())
    assert [p["budget"] for p in points] == [8, 20] and all(p["n"] == 2 for p in points)
    assert (tmp_path / "s_sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(sent) == 4
    for (w, h), budget in zip(sent, [8, 8, 20, 20]):
        assert image_tokens("qwen2.5-vl", w, h) <= budget
