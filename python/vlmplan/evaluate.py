"""Evaluation: run a scorer with a query method over a built dataset and record every answer.

``vlmplan eval --dataset DIR --scorer geometric|random|openai [--method single] --out FILE``

- ``geometric`` / ``random``: the offline scorers (no model; ``geometric`` on generated data is a
  consistency check, not a result);
- ``openai``: any OpenAI-compatible server (vLLM, SGLang, Ollama, LM Studio, OpenAI) through
  :class:`vlmplan.vlm.scorer.VLMScorer` (``--base-url``, ``--model``, ``--api-key-env``), with the
  query method's images and prompts, answers cached in SQLite (``--cache``, default beside the
  records), ``--max-image-tokens`` resizing images to a token budget first;
- any scorer registered with :func:`vlmplan.scoring.register_scorer`.

Every item is shown to the scorer as the dataset holds it (:meth:`vlmplan.Dataset.shown`: the
problem, the shown candidates in colour order and the item's image files). Records
(:class:`vlmplan.records.EvalRecord`, JSONL, one per item) are appended as each item finishes, so a
killed run resumes where it stopped — items already recorded are skipped, and cached answers are
not paid for twice.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .dataset import Dataset
from .errors import SettingsError
from .records import EvalRecord, Item, read_eval_records
from .scoring import close_scorer, get_scorer, scorer_names
from .vlm.methods import METHODS
from .vlm.parse import parse_answer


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


def make_scorer(
    scorer: str, *, method: str = "single", records: Path | None = None, seed: int = 0, **vlm_options: Any
) -> Any:
    """The scorer an eval run uses: ``random`` seeded with ``seed``, ``openai`` with the query
    ``method`` and ``vlm_options`` (its cache beside ``records`` unless given), any other
    registered scorer as it is built."""
    if scorer not in scorer_names():
        raise SettingsError(f"unknown scorer '{scorer}'; use one of {', '.join(scorer_names())}")
    if method not in METHODS:
        raise SettingsError(f"unknown query method '{method}'; use one of {', '.join(METHODS)}")
    if scorer == "random":
        return get_scorer("random", seed=seed)
    if scorer == "openai":
        opts = {k: v for k, v in vlm_options.items() if v is not None}
        if "cache" not in opts and records is not None:
            opts["cache"] = records.with_suffix(".cache.sqlite")
        return get_scorer("openai", method=method, **opts)
    return get_scorer(scorer)


def evaluate_item(ds: Dataset, item: Item, scorer: Any, *, method: str, scorer_name: str, model: str) -> EvalRecord:
    """One item's record: the scorer's answer to the item as the dataset shows it."""
    t = time.perf_counter()
    answer = scorer.answer(ds.shown(item), item.instruction)
    parsed = parse_answer(answer.text, item.colours)
    return EvalRecord(
        id=item.id,
        problem_id=item.problem_id,
        task=item.task,
        preference_type=item.preference_type,
        method=method,
        model=model,
        correct=answer.best == item.truth_colour,
        hallucination=bool(parsed.hallucination),
        parse_failure=bool(parsed.parse_failure),
        prompt_tokens=answer.prompt_tokens,
        completion_tokens=answer.completion_tokens,
        scorer=scorer_name,
        answer=answer.text,
        scores=answer.scores,
        best=answer.best,
        truth_colour=item.truth_colour,
        understood=answer.understood,
        requests=answer.requests,
        latency_s=round(time.perf_counter() - t, 4),
    )


def evaluate(
    dataset: str | Path,
    out: str | Path,
    *,
    scorer: str = "geometric",
    method: str = "single",
    base_url: str | None = None,
    model: str | None = None,
    api_key_env: str = "OPENAI_API_KEY",
    cache: str | Path | None = None,
    max_image_tokens: int | None = None,
    token_family: str = "qwen2.5-vl",
    concurrency: int = 16,
    timeout: float = 60.0,
    seed: int = 0,
    progress: bool = True,
    limit: int | None = None,
) -> Path:
    """Evaluates every item of a built dataset; returns the records file."""
    ds = Dataset(dataset)
    items = ds.items[:limit]
    records = Path(out)
    the_scorer = make_scorer(
        scorer,
        method=method,
        records=records,
        seed=seed,
        base_url=base_url,
        model=model,
        api_key_env=api_key_env,
        cache=cache,
        max_image_tokens=max_image_tokens,
        token_family=token_family,
        concurrency=concurrency,
        timeout=timeout,
    )
    try:
        records.parent.mkdir(parents=True, exist_ok=True)
        done = _done_ids(records, {i.id: i.truth_colour for i in items})
        todo = [i for i in items if i.id not in done]
        model_name = model if scorer == "openai" else scorer
        t0, n_ok, spent = time.perf_counter(), 0, 0
        with open(records, "a") as fh:
            for k, item in enumerate(todo, 1):
                rec = evaluate_item(ds, item, the_scorer, method=method, scorer_name=scorer, model=str(model_name))
                fh.write(json.dumps(rec.to_record()) + "\n")
                fh.flush()
                n_ok += rec.correct
                spent += rec.tokens
                if progress:
                    rate = k / max(time.perf_counter() - t0, 1e-9)
                    print(
                        f"\reval {len(done) + k}/{len(items)}  {rate:.1f} items/s  accuracy {n_ok / k:.1%}  "
                        f"tokens {spent}",
                        end="",
                        file=sys.stderr,
                        flush=True,
                    )
    finally:
        close_scorer(the_scorer)
        if progress:
            print(file=sys.stderr)
    return records


def summarize(records: str | Path) -> dict[str, Any]:
    """Accuracy overall and by task and preference type, hallucination and parse-failure rates."""
    rows = read_eval_records(records)

    def acc(sel: list[EvalRecord]) -> float:
        return sum(r.correct for r in sel) / len(sel) if sel else float("nan")

    out: dict[str, Any] = {
        "items": len(rows),
        "accuracy": acc(rows),
        "hallucination_rate": sum(r.hallucination for r in rows) / len(rows),
        "parse_failure_rate": sum(r.parse_failure for r in rows) / len(rows),
        "tokens_per_item": sum(r.tokens for r in rows) / len(rows),
    }
    for key in ("task", "preference_type"):
        for v in sorted({getattr(r, key) for r in rows}):
            out[f"accuracy[{key}={v}]"] = acc([r for r in rows if getattr(r, key) == v])
    return out


def sweep(dataset: str | Path, out: str | Path, budgets: Sequence[int], **kwargs: Any) -> Path:
    """Token-budget sweep: one eval run per image-token budget (records ``<out>_tokens<B>.jsonl``,
    cached answers shared), then ``<out>_sweep.json`` and ``<out>_sweep.png``: accuracy (Wilson 95%)
    against the prompt tokens actually used per query."""
    from .report import plot_sweep, wilson

    if not budgets or any(int(b) < 1 for b in budgets):
        raise SettingsError(f"token budgets must be positive integers, got {list(budgets)}")
    stem = Path(out).with_suffix("")
    points = []
    for b in budgets:
        rec = evaluate(dataset, f"{stem}_tokens{int(b)}.jsonl", max_image_tokens=int(b), **kwargs)
        rows = read_eval_records(rec)
        k = sum(r.correct for r in rows)
        lo, hi = wilson(k, len(rows))
        points.append(
            {
                "budget": int(b),
                "records": rec.name,
                "n": len(rows),
                "accuracy": k / len(rows),
                "ci_low": lo,
                "ci_high": hi,
                "prompt_tokens": sum(r.prompt_tokens for r in rows) / len(rows),
            }
        )
    summary = Path(f"{stem}_sweep.json")
    summary.write_text(json.dumps(points, indent=2))
    plot_sweep(points, Path(f"{stem}_sweep.png"))
    return summary
