"""vlmplan eval over a built dataset: offline scorers, an OpenAI-compatible model served by a
real HTTP server on 127.0.0.1, records, resume after a kill without paying twice."""

import json

import pytest

from vlm_server import Ok, VLMTestServer
from vlmplan.cli import main
from vlmplan.dataset import build, load_manifest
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
    # thumbnails this small cannot show every trail clearly; the visibility gate is tested at
    # full size (tests/test_showing.py)
    "min_visible": {"truth": 0.0, "rival": 0.0},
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
        shown = {i["id"]: i["colours"] for i in load_manifest(dataset)}
        # the server always answers red: chosen where red is shown, a hallucination where it is not
        assert all(r["best"] == ("red" if "red" in shown[r["id"]] else None) for r in rows)
        assert all(r["hallucination"] == ("red" not in shown[r["id"]]) for r in rows)
        assert all(r["prompt_tokens"] == 700 for r in rows)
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
        assert {r["id"]: r["best"] for r in again} == {r["id"]: r["best"] for r in rows}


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


# ------------------------------------------------------------------ errors are not answers, one pool


def _body_key(body) -> str:
    import hashlib

    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _answered_bodies(srv) -> list[str]:
    """Keys of the request bodies the server answered with a chat completion (this server's log)."""
    return [_body_key(r.body) for r in srv.requests if getattr(r, "ok", True)]


def test_outage_mid_run_then_resume_retries_the_errors_and_resends_nothing(dataset, tmp_path):
    from vlm_server import Status
    from vlmplan.evaluate import run_eval

    out = tmp_path / "outage.jsonl"
    answered: list[str] = []

    def outage(n, body):  # the server answers four requests, then is down
        if n <= 4:
            answered.append(_body_key(body))
            return Ok("Red: 90/100\nThe color with the highest score is red.")
        return Status(503, retry_after="0")

    opts = dict(scorer="openai", method="single", progress=False, concurrency=1, max_retries=1, timeout=5.0)
    with VLMTestServer(respond=outage) as srv:
        run = run_eval(dataset, out, base_url=srv.base_url, model=srv.model, **opts)
        assert srv.chat_count == 4 + 4 * 2  # four answers, then four items of two attempts each
    assert (run.recorded, run.errors) == (8, 4) and run.error_kinds == {"HTTP 503": 4}
    rows = _rows(out)
    errors = [r for r in rows if r["error"]]
    assert len(errors) == 4
    for r in errors:  # an error is not an answer: not a parse failure, not graded, no tokens
        assert r["error"]["kind"] == "http" and r["error"]["status"] == 503 and r["error"]["attempts"] == 2
        assert not r["parse_failure"] and not r["hallucination"] and not r["correct"] and r["best"] is None
        assert r["requests"] == 2 and r["retries"] == 1 and r["prompt_tokens"] == 0
    s = summarize(out)
    assert (s["items"], s["answered"], s["errors"], s["parse_failure_rate"]) == (8, 4, 4, 0.0)
    # the server is back: the resumed run asks again for the four errors only
    with VLMTestServer(default=Ok("The color with the highest score is blue.")) as srv:
        run = run_eval(dataset, out, base_url=srv.base_url, model=srv.model, **opts)
        again = [_body_key(r.body) for r in srv.requests]
    assert (run.resumed, run.recorded, run.errors) == (4, 4, 0) and run.dropped == {"errors (retried)": 4}
    assert len(again) == 4 and not set(again) & set(answered)  # nothing answered before is sent again
    rows = _rows(out)
    assert len(rows) == 8 and all(r["error"] is None for r in rows)
    assert summarize(out)["errors"] == 0


def test_401_is_an_error_and_the_command_says_so(dataset, tmp_path, capsys):
    from vlm_server import Status

    out = tmp_path / "denied.jsonl"
    cli = ["eval", "--dataset", str(dataset), "--out", str(out), "--scorer", "openai", "--no-progress"]
    with VLMTestServer(models_status=401) as srv:  # the health check says so first, in one line
        assert main([*cli, "--base-url", srv.base_url, "--model", srv.model]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "HTTP 401" in err and "API key" in err
        assert srv.chat_count == 0 and not out.exists()
    with VLMTestServer(default=Status(401, body='{"error": "bad key"}')) as srv:
        assert main([*cli, "--base-url", srv.base_url, "--model", srv.model, "--no-health-check"]) == 1
        assert srv.chat_count == 8  # not retried
    captured = capsys.readouterr()
    assert "8 items ended in error (HTTP 401 x8)" in captured.err
    assert "answered: 0" in captured.out and "parse_failure_rate: n/a" in captured.out
    assert all(r["error"]["status"] == 401 and not r["parse_failure"] for r in _rows(out))
    with VLMTestServer() as srv:  # the key is fixed: every item is asked again
        assert main([*cli, "--base-url", srv.base_url, "--model", srv.model]) == 0
        assert srv.chat_count == 8
    assert all(r["error"] is None for r in _rows(out))


def test_answers_without_usage_say_so_in_the_summary(dataset, tmp_path, capsys):
    """Answered items whose server reported no token counts printed "tokens_per_item: n/a (no
    answered items)", which was not so."""
    from vlm_server import Ok

    out = tmp_path / "nousage.jsonl"
    cli = ["eval", "--dataset", str(dataset), "--out", str(out), "--scorer", "openai", "--no-progress"]
    with VLMTestServer(default=Ok("Red: 90/100\nBlue: 10/100\nThe best is red.", usage=False)) as srv:
        assert main([*cli, "--base-url", srv.base_url, "--model", srv.model, "--limit", "2"]) == 0
    text = capsys.readouterr().out
    assert "answered: 2" in text and "tokens_per_item: n/a (the server reported no token usage)" in text


def test_truncated_and_garbled_bodies_are_errors(dataset, tmp_path):
    from vlm_server import Drop, Raw
    from vlmplan.evaluate import run_eval

    opts = dict(scorer="openai", progress=False, concurrency=2, max_retries=1, limit=4)
    with VLMTestServer(default=Drop()) as srv:  # the connection closes mid-body: retried, then an error
        run = run_eval(dataset, tmp_path / "drop.jsonl", base_url=srv.base_url, model=srv.model, **opts)
        assert srv.chat_count == 8
    assert run.errors == 4 and run.error_kinds == {"connection": 4}
    with VLMTestServer(default=Raw(b'{"id": "chatcmpl-1", "choices": [{"ind')) as srv:  # not retried
        run = run_eval(dataset, tmp_path / "raw.jsonl", base_url=srv.base_url, model=srv.model, **opts)
        assert srv.chat_count == 4
    rows = _rows(tmp_path / "raw.jsonl")
    assert run.errors == 4 and {r["error"]["kind"] for r in rows} == {"bad_response"}
    assert not any(r["parse_failure"] for r in rows)


def test_one_pool_keeps_the_concurrency_in_flight_across_items(dataset, tmp_path):
    from vlmplan.evaluate import run_eval

    with VLMTestServer(latency=0.2, default=Ok("Score: 70/100")) as srv:
        run_eval(
            dataset,
            tmp_path / "m.jsonl",
            scorer="openai",
            method="multi",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
            concurrency=16,
        )
        assert srv.chat_count == 8 * 4 and srv.max_in_flight == 16  # every trail of every item in one pool
        assert srv.mean_in_flight() > 12
        srv.reset_stats()
        run_eval(
            dataset,
            tmp_path / "s.jsonl",
            scorer="openai",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
            concurrency=6,
        )
        assert srv.chat_count == 8 and srv.max_in_flight == 6  # items of a one-request method, 6 at once


def test_context_describes_each_image_set_once_and_bills_it_once(dataset, tmp_path):

    sets = {i["problem_key"] for i in load_manifest(dataset)}
    with VLMTestServer(latency=0.05, default=Ok("Best: red", prompt_tokens=300, completion_tokens=30)) as srv:
        out = evaluate(
            dataset,
            tmp_path / "c.jsonl",
            scorer="openai",
            method="context",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
            concurrency=16,
        )
        describes = [r for r in srv.requests if "Describe this picture" in json.dumps(r.body)]
        assert len(describes) == len(sets) and srv.chat_count == len(sets) + 8
    rows = _rows(out)
    assert all(r["prompt_tokens"] == 600 and len(r["calls"]) == 2 for r in rows)  # attributed: both steps
    assert sum(r["billed_prompt_tokens"] for r in rows) == 300 * (len(sets) + 8)  # billed: as sent
    shared = [c for r in rows for c in r["calls"] if c["shared"] or c["cached"]]
    assert len(shared) == 8 - len(sets) and all(c["role"] == "describe" and c["attempts"] == 0 for c in shared)


def test_multi_flags_look_at_every_trail_and_a_failed_trail_fails_the_item(dataset, tmp_path):
    from vlm_server import Status

    first = load_manifest(dataset)[0]["colours"][0]

    def answers(n, body):
        text = json.dumps(body)
        if f"trajectory of {first} dots" in text:
            return Ok("The color with the highest score is violet. Score: 40/100")  # the first trail only
        return Ok("Score: 60/100")

    with VLMTestServer(respond=answers) as srv:
        rows = _rows(
            evaluate(
                dataset,
                tmp_path / "m.jsonl",
                scorer="openai",
                method="multi",
                base_url=srv.base_url,
                model=srv.model,
                progress=False,
            )
        )
    firsts = [r for r in rows if r["scores"] and first in r["scores"]]
    assert firsts and all(r["hallucination"] for r in firsts)  # not only the last trail's answer counts
    assert all(not r["parse_failure"] for r in rows)

    def one_fails(n, body):
        return Status(400) if f"trajectory of {first} dots" in json.dumps(body) else Ok("Score: 60/100")

    with VLMTestServer(respond=one_fails) as srv:
        rows = _rows(
            evaluate(
                dataset,
                tmp_path / "f.jsonl",
                scorer="openai",
                method="multi",
                base_url=srv.base_url,
                model=srv.model,
                progress=False,
            )
        )
    hit = [r for r in rows if any(c["colour"] == first for c in r["calls"])]
    assert hit and all(r["error"]["status"] == 400 and r["best"] is None for r in hit)  # no silent dropping
    assert all(len(r["calls"]) == 4 for r in hit)  # the other trails were still asked (and cached)


def test_retries_usage_and_finish_reason_are_recorded(dataset, tmp_path):
    from vlm_server import Status

    with VLMTestServer() as srv:
        srv.push(
            Status(429, headers={"retry-after-ms": "150"}, retry_after="30"),
            Ok("Best: red", usage=False, finish_reason="length"),
        )
        out = evaluate(
            dataset,
            tmp_path / "u.jsonl",
            scorer="openai",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
            limit=1,
            concurrency=1,
        )
        gap = srv.requests[1].time - srv.requests[0].time
    assert 0.14 <= gap < 5.0  # retry-after-ms (150 ms) wins over Retry-After (30 s)
    (rec,) = _rows(out)
    (call,) = rec["calls"]
    assert (rec["requests"], rec["retries"], call["attempts"]) == (2, 1, 2)
    assert call["finish_reason"] == "length" and call["prompt_tokens"] is None
    assert rec["usage_known"] is False and call["started_at"] <= call["ended_at"]
    assert summarize(out)["usage_unknown"] == 1


def test_controls_reach_the_request_and_the_key_stays_out_of_files(dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("VLMPLAN_TEST_KEY", "sk-secret-test-key-42")
    tpl = tmp_path / "tpl"
    tpl.mkdir()
    (tpl / "single.txt").write_text("Mine: {instruction} ({colours})")
    out = tmp_path / "ctl.jsonl"
    with VLMTestServer() as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)  # no --base-url: the environment's
        argv = [
            "eval",
            "--dataset",
            str(dataset),
            "--out",
            str(out),
            "--scorer",
            "openai",
            "--model",
            srv.model,
            "--api-key-env",
            "VLMPLAN_TEST_KEY",
            "--max-tokens",
            "77",
            "--temperature",
            "0.5",
            "--seed",
            "3",
            "--json-schema",
            "--templates-dir",
            str(tpl),
            "--limit",
            "1",
            "--no-progress",
        ]
        assert main(argv) == 0
        (req,) = srv.requests
    body = req.body
    assert (body["max_tokens"], body["temperature"], body["seed"]) == (77, 0.5, 3)
    assert body["messages"][-1]["content"][0]["text"].startswith("Mine: ")
    (rec,) = _rows(out)
    schema = body["response_format"]["json_schema"]["schema"]
    from vlmplan.dataset import Dataset

    assert schema["properties"]["best"]["enum"] == list(Dataset(dataset)[rec["id"]].colours)  # the colours shown
    assert req.headers["Authorization"] == "Bearer sk-secret-test-key-42"
    manifest = json.loads(out.read_text().splitlines()[0])
    assert manifest["config"]["generation"] == {"json_schema": True, "max_tokens": 77, "seed": 3, "temperature": 0.5}
    assert manifest["info"]["host"] == srv.base_url.split("//")[1].split("/")[0]
    for f in tmp_path.iterdir():
        if f.is_file():
            assert b"sk-secret-test-key-42" not in f.read_bytes(), f


def test_resume_refuses_another_configuration(dataset, tmp_path, capsys):
    from vlmplan.errors import RecordsError

    out = tmp_path / "r.jsonl"
    with VLMTestServer() as srv:
        evaluate(dataset, out, scorer="openai", base_url=srv.base_url, model=srv.model, progress=False)
        before = out.read_bytes()
        for other in ({"method": "context"}, {"max_image_tokens": 40}, {"temperature": 0.7}, {"model": "other"}):
            opts = dict(scorer="openai", base_url=srv.base_url, model=srv.model, progress=False, health_check=False)
            with pytest.raises(RecordsError, match="another configuration") as e:
                evaluate(dataset, out, **{**opts, **other})
            assert "use a new --out" in str(e.value)
        assert out.read_bytes() == before and srv.chat_count == 8  # untouched, nothing sent
        argv = ["eval", "--dataset", str(dataset), "--out", str(out), "--scorer", "openai", "--no-progress"]
        assert main([*argv, "--base-url", srv.base_url, "--model", srv.model, "--method", "multi"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and 'method: "single" in the file, "multi" now' in err
        evaluate(dataset, out, scorer="openai", base_url=srv.base_url, model=srv.model, progress=False)
        assert srv.chat_count == 8  # the same configuration resumes: nothing left to ask
    legacy = tmp_path / "legacy.jsonl"
    legacy.write_text("".join(json.dumps(r) + "\n" for r in _rows(out)))  # records without a manifest
    with pytest.raises(RecordsError, match="without a run manifest"):
        evaluate(dataset, legacy, scorer="geometric", progress=False)


def test_batch_files_round_trip(dataset, tmp_path):
    import urllib.request

    from vlmplan.errors import SettingsError
    from vlmplan.evaluate import run_eval

    def run_batch(requests, srv, fail_first=False):
        """What the OpenAI Batch API (or vLLM's run_batch) does: every line's body POSTed."""
        lines = []
        for n, line in enumerate(requests.read_text().splitlines()):
            req = json.loads(line)
            assert req["method"] == "POST" and req["url"] == "/v1/chat/completions"
            if fail_first and n == 0:
                lines.append(
                    {
                        "id": f"b{n}",
                        "custom_id": req["custom_id"],
                        "response": None,
                        "error": {"code": "server_error", "message": "the batch lost it"},
                    }
                )
                continue
            http = urllib.request.Request(
                srv.base_url + "/chat/completions", data=json.dumps(req["body"]).encode(), method="POST"
            )
            with urllib.request.urlopen(http) as resp:
                body = json.loads(resp.read())
            lines.append(
                {
                    "id": f"b{n}",
                    "custom_id": req["custom_id"],
                    "response": {"status_code": 200, "request_id": f"r{n}", "body": body},
                    "error": None,
                }
            )
        out = requests.with_name(requests.stem + "_output.jsonl")
        out.write_text("".join(json.dumps(x) + "\n" for x in lines))
        return out

    out = tmp_path / "b.jsonl"
    opts = dict(scorer="openai", model="test-vlm", progress=False)
    run = run_eval(dataset, out, write_batch=tmp_path / "req.jsonl", **opts)  # no server needed
    assert (run.pending, run.batch_written, run.recorded) == (8, 8, 0)
    with VLMTestServer(default=Ok("The color with the highest score is red.")) as srv:
        output = run_batch(tmp_path / "req.jsonl", srv, fail_first=True)
    run = run_eval(dataset, out, read_batch=[output], **opts)
    rows = _rows(out)
    assert (run.recorded, run.errors, run.pending) == (8, 1, 0)
    assert [r["error"]["message"] for r in rows if r["error"]] == [
        "the batch reported an error (server_error): the batch lost it"
    ]
    shown = {i["id"]: i["colours"] for i in load_manifest(dataset)}
    assert all(r["best"] == ("red" if "red" in shown[r["id"]] else None) for r in rows if not r["error"])
    assert all(r["hallucination"] == ("red" not in shown[r["id"]]) for r in rows if not r["error"])
    with VLMTestServer() as srv:  # the failed one over HTTP; the rest come from the cache the batch filled
        run_eval(dataset, out, base_url=srv.base_url, **opts)
        assert srv.chat_count == 1
    # two steps (context): the descriptions first, then the questions that need them
    out2, req1, req2 = tmp_path / "c.jsonl", tmp_path / "req1.jsonl", tmp_path / "req2.jsonl"
    opts = dict(scorer="openai", model="test-vlm", progress=False, method="context", cache=tmp_path / "c.sqlite")
    with VLMTestServer(default=Ok("Best: blue")) as srv:
        first = run_eval(dataset, out2, write_batch=req1, **opts)
        out1 = run_batch(req1, srv)
        second = run_eval(dataset, out2, read_batch=[out1], write_batch=req2, **opts)
        out_2 = run_batch(req2, srv)
        last = run_eval(dataset, out2, read_batch=[out1, out_2], **opts)

    n_sets = len({i["problem_key"] for i in load_manifest(dataset)})
    assert first.batch_written == n_sets and second.batch_written == 8 and last.recorded == 8
    assert all(r["best"] == "blue" and len(r["calls"]) == 2 for r in _rows(out2))
    bad = tmp_path / "bad.jsonl"
    bad.write_text("not json\n")
    with pytest.raises(SettingsError, match="bad.jsonl line 1: not valid JSON"):
        run_eval(dataset, tmp_path / "x.jsonl", read_batch=[bad], **opts)


def test_limit_is_a_seeded_stratified_subset(dataset):
    from collections import Counter

    from vlmplan.dataset import Dataset
    from vlmplan.evaluate import stratified_subset

    items = Dataset(dataset).items
    strata = Counter((i.task, i.preference_type) for i in items)
    four = stratified_subset(items, 4, seed=0)
    assert len({(i.task, i.preference_type) for i in four}) >= 3  # shares 1.5, 1, 1, 0.5 of 4 items
    assert [i.id for i in four] == [i.id for i in stratified_subset(items, 4, seed=0)]  # seeded
    assert any(
        [i.id for i in stratified_subset(items, 4, seed=s)] != [i.id for i in four] for s in range(1, 6)
    )  # another seed, another subset
    for n in range(1, len(items)):
        small, big = stratified_subset(items, n, 3), stratified_subset(items, n + 1, 3)
        assert {i.id for i in small} <= {i.id for i in big}  # nested: raising --limit only adds items
        got = Counter((i.task, i.preference_type) for i in small)
        for s, total in strata.items():
            assert abs(got[s] - n * total / len(items)) <= 1.0 + 1e-9  # each stratum its share, +-1
    assert stratified_subset(items, None) == list(items) and stratified_subset(items, 99) == list(items)


def test_sweep_never_crashes_at_0_or_1_or_without_answers(dataset, tmp_path):
    from vlm_server import Status
    from vlmplan.evaluate import sweep
    from vlmplan.report import plot_sweep, wilson

    assert wilson(0, 11)[0] == 0.0 and wilson(11, 11)[1] == 1.0  # exact ends, not 2.8e-17
    points = [
        {"budget": 100, "accuracy": 0.0, "ci_low": wilson(0, 11)[0], "ci_high": wilson(0, 11)[1], "prompt_tokens": 10},
        {"budget": 200, "accuracy": 1.0, "ci_low": wilson(11, 11)[0], "ci_high": 1.0, "prompt_tokens": 20},
        {"budget": 300, "accuracy": None, "ci_low": 0.0, "ci_high": 1.0, "prompt_tokens": 0.0},
    ]
    plot_sweep(points, tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for seed in range(4):  # the repro, at this dataset's size: random scores over a sweep
        summary = sweep(dataset, tmp_path / f"r{seed}.jsonl", [100, 200], scorer="random", seed=seed, progress=False)
        assert [p["n"] for p in json.loads(summary.read_text())] == [8, 8]
    with VLMTestServer(default=Status(500)) as srv:  # every item an error: a point without accuracy
        summary = sweep(
            dataset,
            tmp_path / "e.jsonl",
            [30],
            scorer="openai",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
            max_retries=0,
        )
    (p,) = json.loads(summary.read_text())
    assert p["accuracy"] is None and p["errors"] == 8 and (tmp_path / "e_sweep.png").exists()


def test_budgets_assume_the_servers_max_pixels(tmp_path):
    import io

    from PIL import Image

    from vlmplan.vlm.scorer import budget_png
    from vlmplan.vlm.tokens import image_tokens

    buf = io.BytesIO()
    Image.new("RGB", (1024, 1024), (10, 200, 30)).save(buf, format="PNG")
    png = buf.getvalue()
    # a plain `vllm serve` (max_pixels 16384*28*28) sees 1369 tokens: resized under the budget
    small = Image.open(io.BytesIO(budget_png(png, ("qwen2.5-vl", 1300))))
    assert small.size != (1024, 1024) and image_tokens("qwen", *small.size, max_pixels=16384 * 784) <= 1300
    # a server started with --mm-processor-kwargs '{"max_pixels": 1003520}' shrinks it itself
    assert budget_png(png, ("qwen2.5-vl", 1300), max_pixels=1280 * 784) == png


def test_ctrl_c_stops_cleanly_with_the_records_intact(dataset, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "int.jsonl"
    with VLMTestServer(latency=0.5) as srv:
        argv = [
            sys.executable,
            "-m",
            "vlmplan",
            "eval",
            "--dataset",
            str(dataset),
            "--out",
            str(out),
            "--scorer",
            "openai",
            "--base-url",
            srv.base_url,
            "--model",
            srv.model,
            "--concurrency",
            "2",
        ]
        env = dict(os.environ, PYTHONWARNINGS="always")
        proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        deadline = time.monotonic() + 20
        while srv.chat_count < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 130, err
        for noise in ("Traceback", "Event loop is closed", "Task was destroyed", "Unclosed", "never retrieved"):
            assert noise not in err, err
        assert "run the same command to resume" in err
        done = _rows(out)  # every line whole
        assert 1 <= len(done) < 8
        sent = srv.chat_count
        evaluate(dataset, out, scorer="openai", base_url=srv.base_url, model=srv.model, progress=False)
        assert srv.chat_count - sent == 8 - len(done)
    assert len(_rows(out)) == 8


def test_unreachable_servers_are_one_line(dataset, tmp_path, capsys):
    with VLMTestServer() as srv:
        url = srv.base_url  # stopped: nothing listens there any more
    for base in (url, url.replace("http://", "https://")):
        argv = ["eval", "--dataset", str(dataset), "--out", str(tmp_path / "u.jsonl"), "--scorer", "openai"]
        assert main([*argv, "--base-url", base, "--model", "m"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "cannot reach" in err and "SSLContext" not in err


def test_bad_options_are_one_line(dataset, tmp_path, capsys):
    import shutil

    no_gallery = tmp_path / "ng"
    shutil.copytree(dataset, no_gallery)
    manifest = no_gallery / "manifest.jsonl"
    rows = [json.loads(line) for line in manifest.read_text().splitlines()]
    for r in rows:
        r["images"]["gallery"] = None  # a dataset built without the gallery layout
    manifest.write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = str(tmp_path / "x.jsonl")
    with VLMTestServer() as srv:
        vlm = ["--scorer", "openai", "--base-url", srv.base_url, "--model", srv.model, "--no-progress"]
        cases = [
            (["--dataset", str(no_gallery), "--method", "gallery", *vlm], "no 'gallery' images"),
            (["--dataset", str(dataset), "--concurrency", "0", *vlm], "positive integer"),
            (["--dataset", str(dataset), "--max-image-tokens", "abc", *vlm], "positive integers"),
            (["--dataset", str(dataset), "--temperature", "-1", *vlm], "number >= 0"),
            (["--dataset", str(dataset), "--max-pixels", "100", "--min-pixels", "200", *vlm], "min_pixels"),
            (["--dataset", str(dataset), "--templates-dir", str(tmp_path), *vlm], "cannot read prompt template"),
            (["--dataset", str(dataset), "--write-batch", str(tmp_path / "b.jsonl")], "need a VLM scorer"),
            (["--dataset", str(dataset), "--read-batch", str(tmp_path / "none.jsonl"), *vlm], "cannot read batch"),
        ]
        for argv, message in cases:
            assert main(["eval", "--out", out, *argv]) == 2, argv
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and message in err and "Traceback" not in err, (argv, err)
        assert srv.chat_count == 0


# ------------------------------------------------------------------ answers that are not picks, bad replies


def test_truncated_answers_choose_nothing_and_are_counted_apart(dataset, tmp_path, capsys):
    out = tmp_path / "len.jsonl"
    cut = Ok("Red: 90/100\nBlue: 80/100\nThe color with the highest score is red.", finish_reason="length")
    with VLMTestServer(default=cut) as srv:
        cli = ["eval", "--dataset", str(dataset), "--out", str(out), "--scorer", "openai", "--no-progress"]
        assert main([*cli, "--base-url", srv.base_url, "--model", srv.model, "--limit", "4"]) == 0
    rows = _rows(out)
    assert len(rows) == 4 and all(r["error"] is None for r in rows)  # answered (a model's fault, not the server's)
    assert all(r["best"] is None and not r["correct"] and not r["understood"] for r in rows)  # never a pick
    s = summarize(out)
    assert (s["answered"], s["truncated"], s["accuracy"]) == (4, 4, 0.0)
    assert "truncated: 4" in capsys.readouterr().out
    with VLMTestServer() as srv:  # a full answer: no truncated figure
        ok = evaluate(
            dataset,
            tmp_path / "ok.jsonl",
            scorer="openai",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
            limit=2,
        )
    assert "truncated" not in summarize(ok)


def test_several_best_colours_and_scores_out_of_range_are_not_picks(dataset, tmp_path):
    for text in ("Red: 90/100\nBlue: 90/100\nThe best are red and blue.", "Red: -50\nBlue: -10"):
        with VLMTestServer(default=Ok(text)) as srv:
            out = evaluate(
                dataset,
                tmp_path / "x.jsonl",
                scorer="openai",
                base_url=srv.base_url,
                model=srv.model,
                progress=False,
                cache=tmp_path / f"{len(text)}.sqlite",
            )
        rows = _rows(out)
        assert len(rows) == 8 and all(r["best"] is None and not r["correct"] for r in rows), text
        if "-50" in text:
            assert all(r["parse_failure"] for r in rows) and all(r["scores"].get("red", -50) == -50 for r in rows)
        out.unlink()


def test_empty_answers_are_errors_not_cached_and_asked_again(dataset, tmp_path, capsys):
    out = tmp_path / "empty.jsonl"
    cli = ["eval", "--dataset", str(dataset), "--out", str(out), "--scorer", "openai", "--no-progress"]
    with VLMTestServer(default=Ok("   \n  ")) as srv:
        assert main([*cli, "--base-url", srv.base_url, "--model", srv.model, "--limit", "3"]) == 1
        assert srv.chat_count == 3
    captured = capsys.readouterr()
    assert "3 items ended in error (bad_response x3)" in captured.err and "answered: 0" in captured.out
    assert all(r["error"]["kind"] == "bad_response" and "empty" in r["error"]["message"] for r in _rows(out))
    with VLMTestServer() as srv:  # nothing was cached: every item is asked again
        assert main([*cli, "--base-url", srv.base_url, "--model", srv.model, "--limit", "3"]) == 0
        assert srv.chat_count == 3
    assert summarize(out)["errors"] == 0 and summarize(out)["answered"] == 3


@pytest.mark.parametrize(
    "bad, options",
    [
        ({"body": b"\x1f\x8b\x08\x00garbagegarbage", "headers": {"Content-Encoding": "gzip"}}, {}),  # bad gzip
        ({"body": b"[" * 200000 + b"]" * 200000}, {}),  # nested too deep for json
        ({"body": b"x" * 5000}, {"max_response_bytes": 4096}),  # larger than the cap
    ],
)
def test_malformed_replies_are_item_errors_and_the_run_goes_on(dataset, tmp_path, bad, options):
    from vlm_server import Raw
    from vlmplan.evaluate import run_eval

    def respond(n, body):
        return Raw(**bad) if n == 2 else Ok("The color with the highest score is red.")

    with VLMTestServer(respond=respond) as srv:
        run = run_eval(
            dataset,
            tmp_path / "bad.jsonl",
            scorer="openai",
            base_url=srv.base_url,
            model=srv.model,
            progress=False,
            concurrency=1,
            limit=4,
            **options,
        )
    assert (run.recorded, run.errors, dict(run.error_kinds)) == (4, 1, {"bad_response": 1})
    rows = _rows(tmp_path / "bad.jsonl")
    assert sum(r["error"] is None for r in rows) == 3


def test_the_cli_caps_the_response_body(dataset, tmp_path, capsys):
    from vlm_server import Raw

    out = tmp_path / "cap.jsonl"
    cli = ["eval", "--dataset", str(dataset), "--out", str(out), "--scorer", "openai", "--no-progress", "--limit", "2"]
    with VLMTestServer(default=Raw(b"x" * 5000)) as srv:
        assert main([*cli, "--base-url", srv.base_url, "--model", srv.model, "--max-response-bytes", "4096"]) == 1
    rows = _rows(out)
    assert len(rows) == 2 and all(r["error"]["kind"] == "bad_response" for r in rows)
    assert all("larger than max_response_bytes (4096 bytes" in r["error"]["message"] for r in rows), rows
    assert "2 items ended in error (bad_response x2)" in capsys.readouterr().err
    assert main([*cli, "--base-url", "http://127.0.0.1:1/v1", "--model", "m", "--max-response-bytes", "0"]) == 2
    assert "--max-response-bytes" in capsys.readouterr().err


def test_usage_that_is_not_a_count_keeps_the_answer(dataset, tmp_path):
    from vlm_server import Raw

    body = (
        b'{"choices": [{"message": {"content": "The color with the highest score is red."}, "finish_reason": "stop"}],'
        b' "usage": {"prompt_tokens": %s, "completion_tokens": -3}}'
    )
    for value in (b"NaN", b"1e400", b"-5"):
        with VLMTestServer(default=Raw(body % value)) as srv:
            out = evaluate(
                dataset,
                tmp_path / "u.jsonl",
                scorer="openai",
                base_url=srv.base_url,
                model=srv.model,
                progress=False,
                limit=2,
                cache=tmp_path / f"{value.decode()}.sqlite",
            )
        rows = _rows(out)
        assert all(r["error"] is None and r["usage_known"] is False for r in rows), value
        assert all(c["prompt_tokens"] is None and c["completion_tokens"] is None for r in rows for c in r["calls"])
        assert summarize(out)["usage_unknown"] == 2
        out.unlink()


def test_a_smaller_limit_summarises_only_its_own_items(dataset, tmp_path, capsys):
    out = tmp_path / "lim.jsonl"
    with VLMTestServer() as srv:
        cli = ["eval", "--dataset", str(dataset), "--out", str(out), "--scorer", "openai", "--no-progress"]
        cli += ["--base-url", srv.base_url, "--model", srv.model]
        assert main(cli) == 0
        assert "items: 8" in capsys.readouterr().out
        assert main([*cli, "--limit", "3"]) == 0
        assert srv.chat_count == 8  # nothing new to ask
        printed = capsys.readouterr().out
    assert "items: 3" in printed and "answered: 3" in printed
    assert len(_rows(out)) == 8  # the other records stay in the file
    from vlmplan.dataset import Dataset
    from vlmplan.evaluate import stratified_subset

    three = {i.id for i in stratified_subset(Dataset(dataset).items, 3, 0)}
    s = summarize(out)
    rows = {r["id"]: r for r in _rows(out)}
    assert s["items"] == 3 and s["accuracy"] == pytest.approx(sum(rows[i]["correct"] for i in three) / 3)
    # the report of the file counts what that summary counted, and says what it left out
    from vlmplan.report import report

    md = report([out], tmp_path / "rep3")
    rep = json.loads((tmp_path / "rep3" / "report.json").read_text())
    (overall,) = [f["overall"] for f in rep["results"].values()]
    assert overall["n"] == 3 and overall["accuracy"] == pytest.approx(s["accuracy"]) and rep["unselected"] == 5
    assert "5 records of items outside their run's last `vlmplan eval` selection are left out" in md.read_text()
    with VLMTestServer() as srv:
        evaluate(dataset, out, scorer="openai", base_url=srv.base_url, model=srv.model, progress=False)
        assert srv.chat_count == 0
    assert summarize(out)["items"] == 8  # all of them again
    report([out], tmp_path / "rep8")
    rep = json.loads((tmp_path / "rep8" / "report.json").read_text())
    assert [f["overall"]["n"] for f in rep["results"].values()] == [8] and rep["unselected"] == 0


def test_each_run_of_a_file_counts_its_own_selection(dataset, tmp_path):
    from vlmplan.report import report

    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    evaluate(dataset, a, scorer="random", seed=1, progress=False)  # all 8 items
    evaluate(dataset, b, scorer="random", seed=2, progress=False, limit=3)
    for order in ((a, b), (b, a)):  # one file holding both runs, in either order
        both = tmp_path / "both.jsonl"
        both.write_text("".join(p.read_text() for p in order))
        report([both], tmp_path / "rep")
        rep = json.loads((tmp_path / "rep" / "report.json").read_text())
        assert sorted(f["overall"]["n"] for f in rep["results"].values()) == [3, 8], rep["results"].keys()
        assert rep["unselected"] == 0
        assert summarize(both)["items"] == 11


def test_bad_base_urls_are_one_line(dataset, tmp_path, capsys):
    argv = ["eval", "--dataset", str(dataset), "--out", str(tmp_path / "u.jsonl"), "--scorer", "openai"]
    for base, message in (("http://127.0.0.1:99999/v1", "port 99999"), ("http://[::1", "not a valid URL")):
        assert main([*argv, "--base-url", base, "--model", "m", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err and "Traceback" not in err, err
