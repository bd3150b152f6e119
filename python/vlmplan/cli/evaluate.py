"""``vlmplan eval``: run a scorer or VLM with a query method over a built dataset.

Exit status: 0 when every selected item has an answer (or, with ``--write-batch``, its requests
were written); 1 when items ended in error (they are recorded as errors and retried by the next
run), the run stopped at ``--max-errors``, or batch outputs lacked answers; 2 for bad input or an
unreachable or misconfigured server; 130 on Ctrl-C (the records so far are kept).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

from ..errors import SettingsError
from ..evaluate import run_eval, summarize, sweep
from ..scoring import scorer_names
from ..vlm.methods import METHODS
from ._common import int_list, non_negative_float, non_negative_int, positive_float, positive_int, writable_file


def _print_summary(records: Any) -> None:
    summary = summarize(records)
    for k, v in summary.items():
        if isinstance(v, float):
            why = "no answered items"
            if k.startswith("tokens") and summary.get("answered"):
                why = "the server reported no token usage"
            print(f"{k}: {v:.3f}" if v == v else f"{k}: n/a ({why})")
        elif isinstance(v, tuple):
            print(f"{k}: [{v[0]:.3f}, {v[1]:.3f}]")
        else:
            print(f"{k}: {v}")


def _outcome(run: Any, write_batch: Any) -> int:
    """Prints how the run ended beyond its figures; returns the exit status."""
    status = 0
    if run.errors:
        kinds = ", ".join(f"{k} x{n}" for k, n in run.error_kinds.most_common())
        print(
            f"{run.errors} items ended in error ({kinds}); last: {run.last_error}\n"
            f"they are recorded as errors, not answers; run the same command again to retry them",
            file=sys.stderr,
        )
        status = 1
    if run.stopped:
        print(run.stopped, file=sys.stderr)
        status = 1
    if write_batch is not None:
        print(
            f"wrote {run.batch_written} requests to {write_batch} ({run.pending} items wait for them): submit it "
            f"(OpenAI Batch API, or vLLM's run_batch), then run this command with --read-batch OUTPUT.jsonl"
        )
    elif run.pending:
        print(
            f"{run.pending} items need answers the batch outputs do not hold ({run.batch_missing} requests); "
            f"add --write-batch FILE to write those requests",
            file=sys.stderr,
        )
        status = 1
    return status


def cmd_eval(args: argparse.Namespace) -> int:
    budgets = args.max_image_tokens or []
    writable_file(args.out)
    if args.write_batch is not None:
        writable_file(args.write_batch, "--write-batch")
    common = dict(
        scorer=args.scorer,
        method=args.method,
        base_url=args.base_url,
        model=args.model,
        api_key_env=args.api_key_env,
        cache=args.cache,
        token_family=args.token_family,
        max_pixels=args.max_pixels,
        min_pixels=args.min_pixels,
        concurrency=args.concurrency,
        timeout=args.timeout,
        max_retries=args.max_retries,
        max_tokens=args.max_tokens,
        temperature=args.temperature,
        seed=args.seed,
        templates_dir=args.templates_dir,
        json_schema=args.json_schema,
        health_check=not args.no_health_check,
        max_errors=args.max_errors,
        max_response_bytes=args.max_response_bytes,
        read_batch=[p for group in args.read_batch or [] for p in group],
        write_batch=args.write_batch,
        progress=not args.no_progress,
        limit=args.limit,
    )
    try:
        if len(budgets) > 1:
            if args.write_batch is not None:
                raise SettingsError("--write-batch writes one budget's requests; give one --max-image-tokens")
            summary = sweep(args.dataset, args.out, budgets, **common)
            points = json.loads(summary.read_text())
            for p in points:
                acc = "no answers" if p["accuracy"] is None else f"accuracy {p['accuracy']:.3f}"
                print(
                    f"budget {p['budget']}: {acc} [{p['ci_low']:.3f}, {p['ci_high']:.3f}] (bootstrap over sets "
                    f"[{p['bootstrap_low']:.3f}, {p['bootstrap_high']:.3f}]), {p['prompt_tokens']:.0f} prompt "
                    f"tokens/query" + (f", {p['errors']} errors" if p["errors"] else "")
                )
            print(f"wrote {summary} and {summary.with_suffix('.png')}")
            errors = sum(p["errors"] for p in points)
            if errors:
                print(f"{errors} items ended in error; run the same command again to retry them", file=sys.stderr)
            return 1 if errors or any(p["pending"] for p in points) else 0
        run = run_eval(args.dataset, args.out, max_image_tokens=budgets[0] if budgets else None, **common)
    except KeyboardInterrupt:
        print(
            f"\nvlmplan eval: interrupted; the records so far are in {args.out}: run the same command to resume",
            file=sys.stderr,
        )
        raise
    if run.resumed + run.recorded:
        _print_summary(run.records)
    if run.dropped:
        print("resumed: " + ", ".join(f"{n} {why}" for why, n in run.dropped.items()), file=sys.stderr)
    print(f"wrote {run.records}")
    return _outcome(run, args.write_batch)


def add_commands(sub: Any) -> None:
    p = sub.add_parser(
        "eval",
        help="run a scorer or VLM with a query method over a built dataset",
        description="Run a scorer or a VLM with a query method over a built dataset. Records (JSONL) start "
        "with the run's manifest and get one line per item as it finishes; an existing file of the same "
        "configuration is resumed (items that ended in error are asked again), one of another is refused.",
    )
    p.add_argument("--dataset", required=True, help="a directory written by `vlmplan dataset build`")
    p.add_argument("--out", required=True, help="records file (JSONL); an existing one is resumed")
    p.add_argument("--scorer", default="geometric", choices=scorer_names())
    p.add_argument("--method", default="single", choices=METHODS)
    p.add_argument(
        "--limit", type=positive_int, help="a seeded subset of N items, stratified by task x preference type"
    )
    p.add_argument("--seed", type=int, help="seeds --limit and the random scorer (default 0); sent to a VLM as `seed`")
    p.add_argument("--no-progress", action="store_true")
    v = p.add_argument_group("VLM server (--scorer openai)")
    v.add_argument(
        "--base-url",
        default=os.environ.get("OPENAI_BASE_URL") or None,
        help="OpenAI-compatible server, e.g. http://127.0.0.1:8000/v1 (default: $OPENAI_BASE_URL)",
    )
    v.add_argument("--model")
    v.add_argument("--api-key-env", default="OPENAI_API_KEY", help="environment variable holding the API key")
    v.add_argument("--cache", help="SQLite answer cache (default: beside the records)")
    v.add_argument("--concurrency", type=positive_int, default=16, help="requests in flight at once (default 16)")
    v.add_argument("--timeout", type=positive_float, default=60.0, help="seconds per request attempt (default 60)")
    v.add_argument("--max-retries", type=non_negative_int, help="retries of a failed request (default 5)")
    v.add_argument("--max-errors", type=positive_int, help="stop once N items ended in error (a server that is down)")
    v.add_argument("--no-health-check", action="store_true", help="skip GET /v1/models (gateways without it)")
    v.add_argument(
        "--max-response-bytes",
        type=positive_int,
        help="the largest response body read (default 8388608 = 8 MiB); a larger one is an item error",
    )
    g = p.add_argument_group("generation and prompts")
    g.add_argument("--max-tokens", type=positive_int, help="max_tokens of each answer (default 512)")
    g.add_argument("--temperature", type=non_negative_float, help="sampling temperature (default 0)")
    g.add_argument("--templates-dir", help="a directory with your own prompt templates (<method>.txt)")
    g.add_argument(
        "--json-schema", action="store_true", help="ask for JSON admitting only the colours shown (response_format)"
    )
    i = p.add_argument_group("images")
    i.add_argument(
        "--max-image-tokens",
        type=int_list,
        help="resize images to this many image tokens first; a list (200,400,800) runs a sweep and plots "
        "accuracy against tokens used",
    )
    i.add_argument(
        "--token-family", default="qwen2.5-vl", help="token formula for --max-image-tokens: qwen2.5-vl or gpt-4o"
    )
    i.add_argument(
        "--max-pixels",
        type=positive_int,
        help="the server's image processor max_pixels (Qwen; default 12845056 = 16384x28x28, what `vllm serve` "
        "uses unless --mm-processor-kwargs sets it)",
    )
    i.add_argument("--min-pixels", type=positive_int, help="the server's min_pixels (Qwen; default 3136)")
    b = p.add_argument_group("batch files (OpenAI Batch API / vLLM run_batch)")
    b.add_argument(
        "--write-batch", metavar="FILE", help="write the requests not answered yet to FILE instead of sending"
    )
    b.add_argument(
        "--read-batch",
        metavar="FILE",
        nargs="+",
        action="append",
        help="grade batch output files (errors as errors) instead of sending",
    )
    p.set_defaults(func=cmd_eval)
