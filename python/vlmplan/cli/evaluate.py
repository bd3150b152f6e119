"""``vlmplan eval``: run a scorer or VLM with a query method over a built dataset."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..evaluate import evaluate, summarize, sweep
from ..scoring import scorer_names
from ..vlm.methods import METHODS
from ._common import int_list, positive_float, positive_int, writable_file


def cmd_eval(args: argparse.Namespace) -> int:
    budgets = args.max_image_tokens or []
    writable_file(args.out)
    common = dict(
        scorer=args.scorer,
        method=args.method,
        base_url=args.base_url,
        model=args.model,
        api_key_env=args.api_key_env,
        cache=args.cache,
        token_family=args.token_family,
        concurrency=args.concurrency,
        timeout=args.timeout,
        seed=args.seed,
        progress=not args.no_progress,
        limit=args.limit,
    )
    if len(budgets) > 1:
        summary = sweep(args.dataset, args.out, budgets, **common)
        for p in json.loads(summary.read_text()):
            print(
                f"budget {p['budget']}: accuracy {p['accuracy']:.3f} [{p['ci_low']:.3f}, {p['ci_high']:.3f}], "
                f"{p['prompt_tokens']:.0f} prompt tokens/query"
            )
        print(f"wrote {summary} and {summary.with_suffix('.png')}")
        return 0
    records = evaluate(args.dataset, args.out, max_image_tokens=budgets[0] if budgets else None, **common)
    for k, v in summarize(records).items():
        print(f"{k}: {v:.3f}" if isinstance(v, float) else f"{k}: {v}")
    print(f"wrote {records}")
    return 0


def add_commands(sub: Any) -> None:
    p = sub.add_parser("eval", help="run a scorer or VLM with a query method over a built dataset")
    p.add_argument("--dataset", required=True, help="a directory written by `vlmplan dataset build`")
    p.add_argument("--out", required=True, help="records file (JSONL); an existing one is resumed")
    p.add_argument("--scorer", default="geometric", choices=scorer_names())
    p.add_argument("--method", default="single", choices=METHODS)
    p.add_argument("--base-url", help="OpenAI-compatible server, e.g. http://127.0.0.1:8000/v1")
    p.add_argument("--model")
    p.add_argument("--api-key-env", default="OPENAI_API_KEY", help="environment variable holding the API key")
    p.add_argument("--cache", help="SQLite answer cache (default: beside the records)")
    p.add_argument(
        "--max-image-tokens",
        type=int_list,
        help="resize images to this many image tokens first; a list "
        "(200,400,800) runs a sweep and plots accuracy against tokens used",
    )
    p.add_argument(
        "--token-family", default="qwen2.5-vl", help="token formula for --max-image-tokens: qwen2.5-vl or gpt-4o"
    )
    p.add_argument("--concurrency", type=positive_int, default=16)
    p.add_argument("--timeout", type=positive_float, default=60.0, help="seconds per request attempt")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limit", type=positive_int, help="only the first N items")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_eval)
