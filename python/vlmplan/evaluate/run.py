"""Running an eval: the scorer over a dataset's items, records appended as items finish, resume.

Offline scorers answer one item after the other. A VLM scorer (anything with ``answer_async``)
runs on one event loop: a pool of item workers keeps every request of the run — all items, every
trail of ``multi``, both steps of ``context`` — in one bounded set of ``concurrency`` requests in
flight (the client's slots), so the server sees as many requests at once as it is allowed.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import sys
import time
from collections import Counter, OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from ..dataset import Dataset
from ..errors import SettingsError
from ..records import EvalRecord, Item, RunManifest, scan_eval_run
from ..scoring import Shown, close_scorer, get_scorer, scorer_names
from ..vlm.methods import METHOD_LAYOUTS, METHODS
from ..vlm.parse import parse_answer
from .manifest import check_resumable, run_manifest, template_hashes
from .subset import stratified_subset

#: Item workers per request slot: items prepare their images while others wait for answers.
WORKERS_PER_SLOT = 2
#: Seconds between progress-line updates.
PROGRESS_EVERY_S = 0.5


@dataclass
class EvalRun:
    """What an eval run did. ``errors``: items that ended in error in this run (recorded with
    their error, retried by the next run); ``pending``: items whose answers a batch has not given
    yet (not recorded); ``stopped``: why the run stopped early (``--max-errors``)."""

    records: Path
    manifest: RunManifest
    selected: int = 0
    resumed: int = 0
    recorded: int = 0
    errors: int = 0
    pending: int = 0
    batch_written: int = 0
    batch_missing: int = 0
    stopped: str | None = None
    error_kinds: Counter = field(default_factory=Counter)
    last_error: str | None = None
    dropped: dict[str, int] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.resumed + self.recorded - self.errors >= self.selected and not self.pending


# ------------------------------------------------------------------------------- scorers


def make_scorer(
    scorer: str, *, method: str = "single", records: Path | None = None, seed: int = 0, **vlm_options: Any
) -> Any:
    """The scorer an eval run uses: ``random`` seeded with ``seed``, ``openai`` with the query
    ``method`` and ``vlm_options`` (its cache beside ``records`` unless given; ``request_seed``
    is the requests' ``seed``), any other registered scorer as it is built."""
    if scorer not in scorer_names():
        raise SettingsError(f"unknown scorer '{scorer}'; use one of {', '.join(scorer_names())}")
    if method not in METHODS:
        raise SettingsError(f"unknown query method '{method}'; use one of {', '.join(METHODS)}")
    if scorer == "random":
        return get_scorer("random", seed=seed)
    if scorer == "openai":
        opts = {k: v for k, v in vlm_options.items() if v is not None}
        if "request_seed" in opts:
            opts["seed"] = opts.pop("request_seed")
        if "cache" not in opts and records is not None:
            opts["cache"] = records.with_suffix(".cache.sqlite")
        return get_scorer("openai", method=method, **opts)
    return get_scorer(scorer)


def _is_async(scorer: Any) -> bool:
    return callable(getattr(scorer, "answer_async", None))


def scorer_config(scorer_name: str, scorer: Any, method: str, model: str, seed: int) -> dict[str, Any]:
    """The part of a run's configuration that its scorer decides."""
    if not _is_async(scorer):
        cfg: dict[str, Any] = {"scorer": scorer_name, "model": model, "method": method}
        if scorer_name == "random":
            cfg["seed"] = int(seed)
        return cfg
    from ..vlm.scorer import SERVER_MAX_PIXELS, SERVER_MIN_PIXELS
    from ..vlm.tokens import _family

    client = scorer.config
    budget = scorer.budget
    qwen = budget is not None and _family(budget[0]) == "qwen2.5-vl"
    return {
        "scorer": scorer_name,
        "model": model,
        "method": method,
        "templates": template_hashes(scorer.templates(), scorer.method.templates_dir),
        "images": {
            "layout": scorer.layout,
            "max_image_tokens": None if budget is None else budget[1],
            "token_family": None if budget is None else _family(budget[0]),
            "max_pixels": (scorer.max_pixels or SERVER_MAX_PIXELS) if qwen else None,
            "min_pixels": (scorer.min_pixels or SERVER_MIN_PIXELS) if qwen else None,
        },
        "generation": {
            "max_tokens": client.max_tokens if client is not None else None,
            "temperature": client.temperature if client is not None else None,
            "seed": client.seed if client is not None else None,
            "json_schema": bool(scorer.json_schema),
        },
    }


# ------------------------------------------------------------------------------- items


class _Sets:
    """What items show, opened once per image set (the problem's world is costly to build)."""

    def __init__(self, ds: Dataset, size: int = 16) -> None:
        self.ds, self.size = ds, size
        self._shown: OrderedDict[tuple, Shown] = OrderedDict()

    def shown(self, item: Item) -> Shown:
        key = (item.problem_key, item.colours, tuple(c.run for c in item.candidates))
        hit = self._shown.get(key)
        if hit is None:
            hit = self.ds.shown(item)
            self._shown[key] = hit
            if len(self._shown) > self.size:
                self._shown.popitem(last=False)
        else:
            self._shown.move_to_end(key)
        return hit


class _View:
    """An item as a VLM scorer sees it: colours and images at once; the problem and candidates
    (``geometry`` only) opened when asked for."""

    def __init__(self, sets: _Sets, item: Item) -> None:
        self._sets, self.item = sets, item
        self.colours = item.colours

    def png(self, layout: str) -> list[bytes]:
        return self._sets.ds.images(self.item).png(layout)

    @property
    def problem(self) -> Any:
        return self._sets.shown(self.item).problem

    @property
    def candidates(self) -> Any:
        return self._sets.shown(self.item).candidates


def _base(item: Item, *, method: str, scorer: str, model: str, run_id: str) -> dict[str, Any]:
    return {
        "id": item.id,
        "problem_id": item.problem_id,
        "problem_key": item.problem_key,
        "task": item.task,
        "preference_type": item.preference_type,
        "method": method,
        "model": model,
        "scorer": scorer,
        "truth_colour": item.truth_colour,
        "run_id": run_id,
    }


def evaluate_item(
    ds: Dataset,
    item: Item,
    scorer: Any,
    *,
    method: str,
    scorer_name: str,
    model: str,
    run_id: str | None = None,
    shown: Shown | None = None,
) -> EvalRecord:
    """One item's record from an offline scorer: its answer to the item as the dataset shows it."""
    started = time.time()
    t = time.perf_counter()
    answer = scorer.answer(shown if shown is not None else ds.shown(item), item.instruction)
    parsed = parse_answer(answer.text, item.colours)
    return EvalRecord(
        **_base(item, method=method, scorer=scorer_name, model=model, run_id=run_id),  # type: ignore[arg-type]
        correct=answer.best == item.truth_colour,
        hallucination=bool(parsed.hallucination),
        parse_failure=bool(parsed.parse_failure),
        prompt_tokens=answer.prompt_tokens,
        completion_tokens=answer.completion_tokens,
        answer=answer.text,
        scores=answer.scores,
        best=answer.best,
        understood=answer.understood,
        requests=answer.requests,
        latency_s=round(time.perf_counter() - t, 4),
        started_at=started,
        finished_at=time.time(),
    )


def scored_record(item: Item, scored: Any, *, started: float, latency: float, **base: Any) -> EvalRecord:
    """One item's record from a VLM scorer's :class:`~vlmplan.vlm.scorer.Scored` outcome."""
    calls = scored.calls
    answered = [c for c in calls if c.error is None]
    billed = [c for c in answered if c.billed]
    attempts = sum(c.attempts for c in calls)
    common = dict(
        _base(item, **base),
        prompt_tokens=sum(c.prompt_tokens or 0 for c in answered),
        completion_tokens=sum(c.completion_tokens or 0 for c in answered),
        usage_known=all(c.usage_known for c in answered),
        billed_prompt_tokens=sum(c.prompt_tokens or 0 for c in billed),
        billed_completion_tokens=sum(c.completion_tokens or 0 for c in billed),
        requests=attempts,
        retries=sum(max(0, c.attempts - 1) for c in calls),
        calls=tuple(calls),
        latency_s=round(latency, 4),
        started_at=started,
        finished_at=time.time(),
    )
    if scored.answer is None:
        return EvalRecord(
            **common, correct=False, hallucination=False, parse_failure=False, understood=False, error=scored.error
        )
    a = scored.answer
    return EvalRecord(
        **common,
        correct=a.best is not None and a.best == item.truth_colour,
        hallucination=bool(scored.hallucination),
        parse_failure=bool(scored.parse_failure),
        answer=a.text,
        scores=dict(a.scores),
        best=a.best,
        understood=a.understood,
    )


# ------------------------------------------------------------------------------- records file


def _existing(
    path: Path, ours: RunManifest, truths: dict[str, str]
) -> tuple[list[EvalRecord], dict[str, int], RunManifest | None]:
    """The records of ``path`` a resumed run keeps, after checking the file's configuration:
    answered records of items graded against the truth the manifest holds now. Dropped (and so
    asked again): errors, records graded against a truth a human annotation has since corrected
    (answered again from the cache), repeated ids, torn lines. Also returns the file's manifest."""
    if not path.exists() or path.stat().st_size == 0:
        return [], {}, None
    found, rows, skipped = scan_eval_run(path)
    check_resumable(path, found, ours, len(rows))
    keep, seen = [], set()
    dropped: Counter = Counter()
    if skipped:
        dropped["unreadable lines"] += skipped
    for r in rows:
        if r.id in seen:
            dropped["repeated"] += 1
        elif r.error is not None:
            dropped["errors (retried)"] += 1
        elif r.id in truths and r.truth_colour != truths[r.id]:
            dropped["re-graded"] += 1
        else:
            seen.add(r.id)
            keep.append(r)
    return keep, dict(dropped), found.get(ours.run_id)


def _line(rec: Any) -> str:
    return json.dumps(rec.to_record()) + "\n"


def _open_records(path: Path, manifest: RunManifest, keep: Sequence[EvalRecord]) -> TextIO:
    """Rewrites ``path`` atomically as the manifest and the kept records, then opens it for
    appending."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(_line(manifest))
            fh.writelines(_line(r) for r in keep)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return open(path, "a", encoding="utf-8")


# ------------------------------------------------------------------------------- progress


class _Progress:
    def __init__(self, total: int, done: int, enabled: bool, backend: Any = None) -> None:
        self.total, self.base, self.enabled, self.backend = total, done, enabled, backend
        self.t0 = time.perf_counter()
        self.n = self.correct = self.graded = self.errors = self.tokens = self.requests = self.pending = 0
        self._last = 0.0

    def add(self, rec: EvalRecord | None) -> None:
        if rec is None:
            self.pending += 1
        else:
            self.n += 1
            self.requests += rec.requests
            self.tokens += rec.billed_tokens
            if rec.error is not None:
                self.errors += 1
            else:
                self.graded += 1
                self.correct += rec.correct
        self.show()

    def show(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < PROGRESS_EVERY_S:
            return
        self._last = now
        dt = max(now - self.t0, 1e-9)
        usage = getattr(self.backend, "usage", None)
        parts = [f"eval {self.base + self.n + self.pending}/{self.total}"]
        if usage is not None:
            parts.append(f"in flight {usage.in_flight}")
        parts.append(f"{self.n / dt:.1f} items/s")
        if usage is not None:
            parts.append(f"{usage.requests / dt:.1f} req/s")
        parts.append(f"tokens {self.tokens}")
        parts.append(f"errors {self.errors}")
        if self.pending:
            parts.append(f"pending {self.pending}")
        if self.graded:
            parts.append(f"accuracy {self.correct / self.graded:.1%}")
        print("\r" + "  ".join(parts) + "   ", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            self.show(force=True)
            print(file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------- running


def evaluate(dataset: str | Path, out: str | Path, **options: Any) -> Path:
    """Evaluates the items of a built dataset; returns the records file. Options: see
    :func:`run_eval` (``evaluate`` is ``run_eval(...).records``)."""
    return run_eval(dataset, out, **options).records


def run_eval(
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
    max_pixels: int | None = None,
    min_pixels: int | None = None,
    concurrency: int = 16,
    timeout: float = 60.0,
    max_retries: int | None = None,
    max_tokens: int | None = None,
    temperature: float | None = None,
    seed: int | None = None,
    templates_dir: str | Path | None = None,
    json_schema: bool = False,
    health_check: bool = True,
    max_errors: int | None = None,
    write_batch: str | Path | None = None,
    read_batch: Sequence[str | Path] = (),
    progress: bool = True,
    limit: int | None = None,
    max_response_bytes: int | None = None,
) -> EvalRun:
    """Evaluates the items of a built dataset (``limit``: a seeded subset stratified by task ×
    preference type, :func:`~vlmplan.evaluate.subset.stratified_subset`) into the records file
    ``out``, resuming it when it holds a run of the same configuration (another configuration is
    a :class:`RecordsError`). ``seed`` seeds the ``random`` scorer and the subset, and is sent as
    the request's ``seed`` to a VLM when given. ``max_errors``: stop once that many items ended in
    error. ``write_batch``/``read_batch``: batch files instead of HTTP (:mod:`vlmplan.vlm.batch`).
    ``max_response_bytes``: the largest response body read (default 8 MiB).

    The file's manifest records this invocation's selection (``info.selection``: the ``limit``,
    the seed and the selected item ids), and :func:`~vlmplan.evaluate.summary.summarize` counts
    exactly those items: records of other items (a larger ``--limit`` before) stay in the file,
    uncounted, and count again when a later invocation selects them."""
    if max_errors is not None and max_errors < 1:
        raise SettingsError(f"max_errors must be >= 1, got {max_errors}")
    ds = Dataset(dataset)
    items = stratified_subset(ds.items, limit, seed or 0)
    records = Path(out)
    batch = write_batch is not None or bool(read_batch)
    the_scorer = make_scorer(
        scorer,
        method=method,
        records=records,
        seed=seed or 0,
        base_url=base_url,
        model=model,
        api_key_env=api_key_env,
        cache=cache,
        max_image_tokens=max_image_tokens,
        token_family=token_family,
        max_pixels=max_pixels,
        min_pixels=min_pixels,
        concurrency=concurrency,
        timeout=timeout,
        max_retries=max_retries,
        max_tokens=max_tokens,
        temperature=temperature,
        request_seed=seed,
        templates_dir=templates_dir,
        json_schema=json_schema or None,
        health_check=False,  # checked on the run's own loop, below
        read_batch=list(read_batch) or None,
        write_batch=write_batch,
        max_response_bytes=max_response_bytes,
    )
    backend = getattr(the_scorer, "backend", None)
    try:
        is_vlm = _is_async(the_scorer)
        model_name = str(model) if scorer == "openai" else scorer
        if batch and not is_vlm:
            raise SettingsError("--write-batch and --read-batch need a VLM scorer (--scorer openai)")
        config = scorer_config(scorer, the_scorer, method, model_name, seed or 0)
        info: dict[str, Any] = {}
        if is_vlm:
            client_config = the_scorer.config
            info["transport"] = "batch" if batch else "http"
            info["host"] = "batch files" if batch else client_config.host
        manifest = run_manifest(config, ds, info)
        keep, dropped, theirs = _existing(records, manifest, {i.id: i.truth_colour for i in ds.items})
        if theirs is not None:  # the file's own manifest line stays (its start, the server's models then)
            manifest = theirs
        # what this invocation grades: the summary counts these items and no others
        manifest.info["selection"] = {"limit": limit, "seed": int(seed or 0), "items": [i.id for i in items]}
        done = {r.id for r in keep}
        todo = [i for i in items if i.id not in done]
        run = EvalRun(records, manifest, selected=len(items), resumed=len(items) - len(todo), dropped=dropped)
        if todo:
            layout = METHOD_LAYOUTS[method] if is_vlm else None
            if layout is not None:
                ds.images(todo[0]).paths(layout)  # a dataset without the method's images: say so now
        if is_vlm:
            asyncio.run(
                _run_async(
                    ds, todo, the_scorer, run, keep, health_check and not batch, max_errors, progress, len(items)
                )
            )
        else:
            _run_offline(ds, todo, the_scorer, run, keep, method, scorer, model_name, progress, len(items))
    finally:
        close_scorer(the_scorer)
    if batch and backend is not None:
        run.batch_written, run.batch_missing = backend.written, backend.missing
    return run


def _run_offline(
    ds: Dataset,
    todo: list[Item],
    scorer: Any,
    run: EvalRun,
    keep: list[EvalRecord],
    method: str,
    scorer_name: str,
    model: str,
    progress: bool,
    total: int,
) -> None:
    sets = _Sets(ds)
    bar = _Progress(total, run.resumed, progress)
    try:
        with _open_records(run.records, run.manifest, keep) as fh:
            for item in todo:
                rec = evaluate_item(
                    ds,
                    item,
                    scorer,
                    method=method,
                    scorer_name=scorer_name,
                    model=model,
                    run_id=run.manifest.run_id,
                    shown=sets.shown(item),
                )
                fh.write(_line(rec))
                fh.flush()
                run.recorded += 1
                bar.add(rec)
    finally:
        bar.close()


async def _run_async(
    ds: Dataset,
    todo: list[Item],
    scorer: Any,
    run: EvalRun,
    keep: list[EvalRecord],
    health_check: bool,
    max_errors: int | None,
    progress: bool,
    total: int,
) -> None:
    from ..vlm.batch import BatchPending

    try:
        if health_check and todo:
            models = await scorer.health_async()
            run.manifest.info.setdefault("server_models", models)
        config = scorer.config
        base = {
            "method": scorer.method.name,
            "scorer": "openai",
            "model": str(config.model) if config is not None else scorer.name,
            "run_id": run.manifest.run_id,
        }
        sets = _Sets(ds)
        fh = _open_records(run.records, run.manifest, keep)
        bar = _Progress(total, run.resumed, progress, scorer.loop_backend())
        stop = asyncio.Event()
        queue = iter(todo)

        async def one(item: Item) -> None:
            started, t0 = time.time(), time.perf_counter()
            try:
                scored = await scorer.answer_async(_View(sets, item), item.instruction)
            except BatchPending:
                run.pending += 1
                bar.add(None)
                return
            rec = scored_record(item, scored, started=started, latency=time.perf_counter() - t0, **base)
            fh.write(_line(rec))
            fh.flush()
            run.recorded += 1
            if rec.error is not None:
                run.errors += 1
                run.error_kinds[rec.error.kind if rec.error.status is None else f"HTTP {rec.error.status}"] += 1
                run.last_error = rec.error.describe()
                if max_errors is not None and run.errors >= max_errors and run.stopped is None:
                    run.stopped = f"stopped after {run.errors} items ended in error (--max-errors {max_errors})"
                    stop.set()
            bar.add(rec)

        async def worker() -> None:
            for item in queue:  # one shared iterator: each item is taken by one worker
                if stop.is_set():
                    return
                await one(item)

        slots = config.concurrency if config is not None else 16
        per_request = 1
        if scorer.method.name == "context":  # the items of a set share one description request
            per_request = 1 + math.ceil(len(todo) / max(1, len({i.problem_key for i in todo})))
        n = max(1, min(len(todo), WORKERS_PER_SLOT * slots * per_request))
        workers = [asyncio.ensure_future(worker()) for _ in range(n)]
        stopper = asyncio.ensure_future(stop.wait())
        try:
            running: set[asyncio.Future[Any]] = {*workers, stopper}
            while running - {stopper} and not stopper.done():
                done, running = await asyncio.wait(running, return_when=asyncio.FIRST_COMPLETED)
                for t in done:
                    failure = None if t is stopper else t.exception()
                    if failure is not None:
                        raise failure  # bad input (a missing image file) ends the run
        finally:
            for t in [*workers, stopper]:
                t.cancel()
            await asyncio.gather(*workers, stopper, return_exceptions=True)
            fh.close()
            bar.close()
    finally:
        await scorer.aclose()
