"""Figures of one records file (:func:`summarize`) and the image-token budget sweep (:func:`sweep`)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import SettingsError
from ..records import EvalRecord, read_eval_run, selected
from .run import EvalRun, run_eval


def _rate(n: int, of: int) -> float:
    return n / of if of else float("nan")


def selected_records(records: str | Path) -> list[EvalRecord]:
    """The records of the items the file's last ``vlmplan eval`` selected
    (:func:`vlmplan.records.selected`)."""
    return selected(*read_eval_run(records))


def truncated(rec: EvalRecord) -> bool:
    """Whether an answered record's answer was cut off at ``max_tokens`` (a rating call ended with
    ``finish_reason`` ``length``): it chooses nothing."""
    return rec.answered and any(c.role == "rate" and c.error is None and c.finish_reason == "length" for c in rec.calls)


def summarize(records: str | Path) -> dict[str, Any]:
    """Accuracy overall (with its Wilson and image-set bootstrap 95 % intervals) and by task and
    preference type, hallucination and parse-failure rates, tokens per item, over the *answered*
    records of the items the last run selected (:func:`selected_records`); items that ended in
    error are counted apart (``errors``) and graded nowhere. ``truncated`` (when any) counts the
    answers cut off at ``max_tokens``: answered, graded as no choice (wrong)."""
    from ..report import bootstrap_interval, wilson

    rows = selected_records(records)
    answered = [r for r in rows if r.answered]
    known = [r for r in answered if r.usage_known]

    def acc(sel: list[EvalRecord]) -> float:
        return _rate(sum(r.correct for r in sel), len(sel))

    k = sum(r.correct for r in answered)
    out: dict[str, Any] = {
        "items": len(rows),
        "answered": len(answered),
        "errors": len(rows) - len(answered),
        "accuracy": acc(answered),
        "accuracy_wilson95": wilson(k, len(answered)),
        "accuracy_bootstrap95": bootstrap_interval([r.correct for r in answered], [r.set_key for r in answered]),
        "image_sets": len({r.set_key for r in answered}),
        "hallucination_rate": _rate(sum(r.hallucination for r in answered), len(answered)),
        "parse_failure_rate": _rate(sum(r.parse_failure for r in answered), len(answered)),
        "tokens_per_item": _rate(sum(r.tokens for r in known), len(known)),
        "billed_tokens": sum(r.billed_tokens for r in rows),
    }
    if len(known) < len(answered):
        out["usage_unknown"] = len(answered) - len(known)
    cut = sum(truncated(r) for r in answered)
    if cut:
        out["truncated"] = cut
    for key in ("task", "preference_type"):
        for v in sorted({getattr(r, key) for r in answered}):
            out[f"accuracy[{key}={v}]"] = acc([r for r in answered if getattr(r, key) == v])
    return out


def sweep_point(budget: int, run: EvalRun) -> dict[str, Any]:
    """One budget's point of a sweep: accuracy with Wilson and bootstrap intervals over the
    answered records (``accuracy`` None when none was answered), prompt tokens per query."""
    from ..report import bootstrap_interval, wilson

    rows = selected_records(run.records)
    answered = [r for r in rows if r.answered]
    known = [r for r in answered if r.usage_known]
    n = len(answered)
    k = sum(r.correct for r in answered)
    lo, hi = wilson(k, n)
    blo, bhi = bootstrap_interval([r.correct for r in answered], [r.set_key for r in answered])
    return {
        "budget": int(budget),
        "records": run.records.name,
        "n": n,
        "errors": len(rows) - n,
        "pending": run.pending,
        "accuracy": k / n if n else None,
        "ci_low": lo,
        "ci_high": hi,
        "bootstrap_low": blo,
        "bootstrap_high": bhi,
        "prompt_tokens": sum(r.prompt_tokens for r in known) / len(known) if known else 0.0,
    }


def sweep(dataset: str | Path, out: str | Path, budgets: Sequence[int], **kwargs: Any) -> Path:
    """Token-budget sweep: one eval run per image-token budget (records ``<out>_tokens<B>.jsonl``,
    cached answers shared), then ``<out>_sweep.json`` and ``<out>_sweep.png``: accuracy (Wilson 95%)
    against the prompt tokens actually used per query. A budget whose items all ended in error is
    a point without accuracy (left out of the plot), never a crash."""
    from ..report import plot_sweep

    if not budgets or any(int(b) < 1 for b in budgets):
        raise SettingsError(f"token budgets must be positive integers, got {list(budgets)}")
    stem = Path(out).with_suffix("")
    points = []
    for b in budgets:
        run = run_eval(dataset, f"{stem}_tokens{int(b)}.jsonl", max_image_tokens=int(b), **kwargs)
        points.append(sweep_point(int(b), run))
    summary = Path(f"{stem}_sweep.json")
    summary.write_text(json.dumps(points, indent=2, allow_nan=False))
    plot_sweep(points, Path(f"{stem}_sweep.png"))
    return summary
