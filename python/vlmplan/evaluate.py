"""Evaluation: run a scorer with a query method over a built dataset and record every answer.

``vlmplan eval --dataset DIR --scorer geometric|random|openai [--method single] --out FILE``

- ``geometric`` / ``random``: the offline scorers (no model; ``geometric`` on generated data is a
  consistency check, not a result);
- ``openai``: any OpenAI-compatible server (vLLM, SGLang, Ollama, LM Studio, OpenAI) through
  :class:`vlmplan.vlm.VLMClient` (``--base-url``, ``--model``, ``--api-key-env``), with the
  query method's images and prompts, answers cached in SQLite (``--cache``, default beside the
  records), ``--max-image-tokens`` resizing images to a token budget first.

Records (JSONL, one per item; appended as each item finishes, so a killed run resumes where it
stopped — items already recorded are skipped, and cached answers are not paid for twice):
``id, problem_id, task, preference_type, method, scorer, model, answer (text), scores, best,
truth_colour, correct, hallucination, parse_failure, understood, prompt_tokens,
completion_tokens, requests, latency_s``.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .dataset import load_manifest
from .errors import SettingsError, VlmplanError
from .vlm.methods import METHOD_LAYOUTS

SCORERS = ("geometric", "random", "openai")


def item_candidates(dataset_dir: Path, item: dict) -> tuple[Any, list]:
    """The problem and the shown candidates of a dataset item, in its colour order."""
    from .dataset import _problem_from_record
    from .planning import Candidate

    rec = json.loads((dataset_dir / "records" / "plan" / f"{item['problem_key']}.json").read_text())
    problem = _problem_from_record(rec)
    by_run = {s["run"]: s for s in rec["shown"]}
    cands = []
    for c in item["candidates"]:
        path = np.asarray(by_run[c["run"]]["path"], dtype=float)
        ee = problem.world.end_effector_path(path) if problem.task == "manipulation" else None
        cands.append(Candidate(c["run"], path, c["planner"], c["cost"], int(c["seed"]), c["length"], 0.0, 0,
                               c["planner_cost"], ee))
    return problem, cands


def _png(path: Path, budget: tuple[str, int] | None) -> bytes:
    if budget is None:
        return path.read_bytes()
    from PIL import Image

    from .vlm.tokens import resize_to_budget

    with Image.open(path) as im:
        small = resize_to_budget(im.convert("RGB"), budget[0], budget[1])
    buf = io.BytesIO()
    small.save(buf, format="PNG")
    return buf.getvalue()


def _features(problem: Any, cands: Sequence, colours: Sequence[str], instruction: str = "") -> list[tuple[str, dict[str, str]]]:
    """The geometry method's table: length, turning, and the clearance to the objects the
    instruction names (or, when it names none, to the three objects nearest each trail)."""
    from .preferences import InstructionError, context, parse

    try:
        named = [o for p in parse(instruction, problem.scene) for o in p.objects]
    except InstructionError:
        named = []
    rows = []
    for colour, c in zip(colours, cands):
        ctx = context(problem, c)
        f = {"length": f"{ctx.features['length']:.2f} m",
             "turning": f"{np.degrees(ctx.features['total_turning']):.0f} deg"}
        if named:
            f.update({f"clearance to {o}": f"{ctx.clearance(o):.2f} m" for o in dict.fromkeys(named)})
        else:
            near = sorted((v["min"], k) for k, v in ctx.clearances.items() if not k.startswith("wall"))[:3]
            f.update({f"clearance to {k}": f"{d:.2f} m" for d, k in near})
        rows.append((colour, f))
    return rows


def _done_ids(records: Path, truths: dict[str, str]) -> set[str]:
    """Ids already recorded; a last line cut off by a kill is dropped from the file (its item is
    redone, from the answer cache), and so is a record graded against another truth than the
    manifest's ``truths`` now holds (a human annotation corrected it: the item is re-graded)."""
    if not records.exists():
        return set()
    done, keep = set(), []
    for line in records.read_text().splitlines():
        try:
            rec = json.loads(line)
            rid = rec["id"]
            if rid in truths and rec.get("truth_colour") != truths[rid]:
                continue
            done.add(rid)
            keep.append(line)
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    records.write_text("".join(line + "\n" for line in keep))
    return done


def evaluate(dataset: str | Path, out: str | Path, *, scorer: str = "geometric", method: str = "single",
             base_url: str | None = None, model: str | None = None, api_key_env: str = "OPENAI_API_KEY",
             cache: str | Path | None = None, max_image_tokens: int | None = None, token_family: str = "qwen2.5-vl",
             concurrency: int = 16, timeout: float = 60.0, seed: int = 0, progress: bool = True,
             limit: int | None = None) -> Path:
    """Evaluates every item of a built dataset; returns the records file."""
    from .scoring import get_scorer
    from .vlm.methods import QueryMethod, run_method
    from .vlm.parse import parse_answer

    if scorer not in SCORERS:
        raise SettingsError(f"unknown scorer '{scorer}'; use one of {', '.join(SCORERS)}")
    qmethod = QueryMethod(method)
    ds = Path(dataset)
    items = load_manifest(ds)[:limit]
    records = Path(out)
    records.parent.mkdir(parents=True, exist_ok=True)
    done = _done_ids(records, {i["id"]: i["truth_colour"] for i in items})
    todo = [i for i in items if i["id"] not in done]
    budget = (token_family, int(max_image_tokens)) if max_image_tokens else None
    client = offline = None
    if scorer == "openai":
        if not base_url or not model:
            raise SettingsError("--scorer openai needs --base-url and --model")
        from .vlm import ClientConfig, ResponseCache, VLMClient

        cache_db = ResponseCache(cache or records.with_suffix(".cache.sqlite"))
        client = VLMClient(ClientConfig(base_url=base_url, model=model, api_key_env=api_key_env,
                                        concurrency=concurrency, timeout=timeout), cache=cache_db)
        client.health()
    else:
        offline = get_scorer(scorer, **({"seed": seed} if scorer == "random" else {}))
    t0, n_ok, spent = time.perf_counter(), 0, 0
    try:
        with open(records, "a") as fh:
            for k, item in enumerate(todo, 1):
                rec = _evaluate_item(ds, item, qmethod, client, offline, budget, parse_answer, run_method)
                rec.update(method=method, scorer=scorer, model=model if client else scorer)
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
                n_ok += rec["correct"]
                spent += rec["prompt_tokens"] + rec["completion_tokens"]
                if progress:
                    rate = k / max(time.perf_counter() - t0, 1e-9)
                    print(f"\reval {len(done) + k}/{len(items)}  {rate:.1f} items/s  accuracy {n_ok / k:.1%}  "
                          f"tokens {spent}", end="", file=sys.stderr, flush=True)
    finally:
        if client is not None:
            client.close()
            cache_db.close()
        if progress:
            print(file=sys.stderr)
    return records


def _evaluate_item(ds: Path, item: dict, qmethod: Any, client: Any, offline: Any, budget: Any,
                   parse_answer: Any, run_method: Any) -> dict:
    colours, truth = item["colours"], item["truth_colour"]
    usage = {"prompt_tokens": 0, "completion_tokens": 0, "requests": 0}
    t = time.perf_counter()
    if offline is not None:
        problem, cands = item_candidates(ds, item)
        answer = offline.answer(problem, cands, colours, item["instruction"])
        text = answer.text
        parsed = parse_answer(text, colours)
    else:
        from .vlm import Query

        imgs = item["images"]
        layout = METHOD_LAYOUTS[qmethod.name]
        images: dict[str, Any] = {}
        if layout == "multi":
            images["multi"] = [_png(ds / p, budget) for p in imgs["multi"]]
        else:
            images[layout] = _png(ds / imgs[layout], budget)
        features = None
        if qmethod.name == "geometry":
            problem, cands = item_candidates(ds, item)
            features = _features(problem, cands, colours, item["instruction"])
        texts_all: list[str] = []

        def send(requests: list) -> list[str]:
            results = client.complete_many([Query(r.prompt, images=list(r.images)) for r in requests])
            out = []
            for res in results:
                if isinstance(res, Exception):
                    out.append("")
                    continue
                usage["prompt_tokens"] += res.prompt_tokens or 0
                usage["completion_tokens"] += res.completion_tokens or 0
                usage["requests"] += 0 if res.cached else 1
                out.append(res.text)
            texts_all.extend(out)
            return out

        answer, _ = run_method(qmethod, item["instruction"], colours, images, send, features=features)
        text = texts_all[-1] if texts_all else ""
        parsed = parse_answer(text, colours)
    return {
        "id": item["id"], "problem_id": item["problem_id"], "task": item["task"],
        "preference_type": item["preference_type"], "answer": text, "scores": answer.scores, "best": answer.best,
        "truth_colour": truth, "correct": answer.best == truth, "hallucination": bool(parsed.hallucination),
        "parse_failure": bool(parsed.parse_failure), "understood": answer.understood,
        "latency_s": round(time.perf_counter() - t, 4), **usage,
    }


def summarize(records: str | Path) -> dict[str, Any]:
    """Accuracy overall and by task and preference type, hallucination and parse-failure rates."""
    rows = [json.loads(line) for line in Path(records).read_text().splitlines() if line.strip()]
    if not rows:
        raise VlmplanError(f"no records in {records}")

    def acc(sel: list[dict]) -> float:
        return sum(r["correct"] for r in sel) / len(sel) if sel else float("nan")

    out: dict[str, Any] = {"items": len(rows), "accuracy": acc(rows),
                           "hallucination_rate": sum(r["hallucination"] for r in rows) / len(rows),
                           "parse_failure_rate": sum(r["parse_failure"] for r in rows) / len(rows),
                           "tokens_per_item": sum(r["prompt_tokens"] + r["completion_tokens"] for r in rows) / len(rows)}
    for key in ("task", "preference_type"):
        for v in sorted({r[key] for r in rows}):
            out[f"accuracy[{key}={v}]"] = acc([r for r in rows if r[key] == v])
    return out


def sweep(dataset: str | Path, out: str | Path, budgets: Sequence[int], **kwargs: Any) -> Path:
    """Token-budget sweep: one eval run per image-token budget (records ``<out>_tokens<B>.jsonl``,
    cached answers shared), then ``<out>_sweep.json`` and ``<out>_sweep.png``: accuracy (Wilson 95%)
    against the prompt tokens actually used per query."""
    from .report import _figure, _save, wilson

    if not budgets or any(int(b) < 1 for b in budgets):
        raise SettingsError(f"token budgets must be positive integers, got {list(budgets)}")
    base = Path(out)
    stem = base.with_suffix("")
    points = []
    for b in budgets:
        rec = evaluate(dataset, f"{stem}_tokens{int(b)}.jsonl", max_image_tokens=int(b), **kwargs)
        rows = [json.loads(x) for x in rec.read_text().splitlines() if x.strip()]
        k = sum(r["correct"] for r in rows)
        lo, hi = wilson(k, len(rows))
        points.append({"budget": int(b), "records": rec.name, "n": len(rows), "accuracy": k / len(rows),
                       "ci_low": lo, "ci_high": hi,
                       "prompt_tokens": sum(r["prompt_tokens"] for r in rows) / len(rows)})
    summary = Path(f"{stem}_sweep.json")
    summary.write_text(json.dumps(points, indent=2))
    fig = _figure(6.0, 4.0)
    ax = fig.add_subplot(111)
    xs = [p["prompt_tokens"] if p["prompt_tokens"] > 0 else p["budget"] for p in points]
    ys = [p["accuracy"] for p in points]
    err = [[y - p["ci_low"] for y, p in zip(ys, points)], [p["ci_high"] - y for y, p in zip(ys, points)]]
    ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3)
    for x, y, p in zip(xs, ys, points):
        ax.annotate(f"{p['budget']}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel("prompt tokens per query (image budget labelled)")
    ax.set_ylabel("accuracy")
    ax.set_ylim(0, 1)
    ax.set_title("accuracy vs image-token budget")
    _save(fig, Path(f"{stem}_sweep.png"))
    return summary


def _cmd_eval(args: argparse.Namespace) -> int:
    budgets = [int(b) for b in str(args.max_image_tokens).split(",")] if args.max_image_tokens else []
    if len(budgets) > 1:
        try:
            summary = sweep(args.dataset, args.out, budgets, scorer=args.scorer, method=args.method,
                            base_url=args.base_url, model=args.model, api_key_env=args.api_key_env, cache=args.cache,
                            token_family=args.token_family, concurrency=args.concurrency, seed=args.seed,
                            progress=not args.no_progress, limit=args.limit)
        except VlmplanError as e:
            print(f"vlmplan: error: {e}", file=sys.stderr)
            return 2
        for p in json.loads(summary.read_text()):
            print(f"budget {p['budget']}: accuracy {p['accuracy']:.3f} [{p['ci_low']:.3f}, {p['ci_high']:.3f}], "
                  f"{p['prompt_tokens']:.0f} prompt tokens/query")
        print(f"wrote {summary} and {summary.with_suffix('.png')}")
        return 0
    try:
        records = evaluate(args.dataset, args.out, scorer=args.scorer, method=args.method, base_url=args.base_url,
                           model=args.model, api_key_env=args.api_key_env, cache=args.cache,
                           max_image_tokens=budgets[0] if budgets else None, token_family=args.token_family,
                           concurrency=args.concurrency, seed=args.seed, progress=not args.no_progress,
                           limit=args.limit)
        for k, v in summarize(records).items():
            print(f"{k}: {v:.3f}" if isinstance(v, float) else f"{k}: {v}")
        print(f"wrote {records}")
    except VlmplanError as e:
        print(f"vlmplan: error: {e}", file=sys.stderr)
        return 2
    return 0


def add_cli(subparsers: Any) -> None:
    p = subparsers.add_parser("eval", help="run a scorer or VLM with a query method over a built dataset")
    p.add_argument("--dataset", required=True, help="a directory written by `vlmplan dataset build`")
    p.add_argument("--out", required=True, help="records file (JSONL); an existing one is resumed")
    p.add_argument("--scorer", default="geometric", choices=SCORERS)
    p.add_argument("--method", default="single", choices=sorted(METHOD_LAYOUTS))
    p.add_argument("--base-url", help="OpenAI-compatible server, e.g. http://127.0.0.1:8000/v1")
    p.add_argument("--model")
    p.add_argument("--api-key-env", default="OPENAI_API_KEY", help="environment variable holding the API key")
    p.add_argument("--cache", help="SQLite answer cache (default: beside the records)")
    p.add_argument("--max-image-tokens", help="resize images to this many image tokens first; a list "
                   "(200,400,800) runs a sweep and plots accuracy against tokens used")
    p.add_argument("--token-family", default="qwen2.5-vl", help="token formula for --max-image-tokens: qwen2.5-vl or gpt-4o")
    p.add_argument("--concurrency", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limit", type=int, help="only the first N items")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_eval)

