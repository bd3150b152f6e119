"""The records vlmplan writes and reads, one schema each, documented here.

Every record is a frozen dataclass with ``to_record()`` (a JSON-ready dict, keys in a fixed
order, so the same record always gives the same bytes) and ``from_record(d)`` (which checks the
fields it needs and says which is missing). Readers never index raw dicts of another module.

Dataset (written by ``vlmplan dataset build``, read through :class:`vlmplan.Dataset`):

- :class:`Item` — one line of ``manifest.jsonl``: an instruction over one image set, and its truth;
- :class:`ImageSet` — the image files of an item's problem (paths relative to the dataset root);
- :class:`ShownCandidate` — one shown candidate as an item lists it (no geometry);
- :class:`GroundTruth` — an instruction with the shown candidate it describes (in plan records);
- :class:`PlanRecord` — ``records/plan/<key>.json``: a problem, its shown candidates with their
  joint paths, and the ground truths found for them.

Evaluation (written by ``vlmplan eval``, read by ``vlmplan report`` and ``vlmplan serve``):

- :class:`RunManifest` — the first line of a records file: the run's configuration (compared when
  the run is resumed) and what was observed when it started;
- :class:`EvalRecord` — one line of a records file: one item's answer, or the error that stopped it;
- :class:`Call` — one request an item's answer took (in :attr:`EvalRecord.calls`);
- :class:`ErrorInfo` — a failed request (:attr:`EvalRecord.error`, :attr:`Call.error`).

A records file is JSONL: a :class:`RunManifest` line, then one :class:`EvalRecord` line per item
(appended as items finish; each names its run by ``run_id``). Files written before run manifests
existed (or by hand) hold records only; readers accept both.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from .errors import DatasetError, RecordsError

T = TypeVar("T")


def _num(v: Any) -> float | None:
    """A number of a record as float; None (or anything else, in a hand-edited file) as None."""
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _need(d: Any, keys: Sequence[str], what: str, error: type[Exception]) -> Mapping[str, Any]:
    if not isinstance(d, Mapping):
        raise error(f"{what} must be a JSON object, got {type(d).__name__}")
    missing = [k for k in keys if k not in d]
    if missing:
        raise error(f"{what} is missing {', '.join(missing)}")
    return d


# ------------------------------------------------------------------------------------ dataset


@dataclass(frozen=True)
class ShownCandidate:
    """One shown candidate as an item lists it: the planner run it came from and its figures.
    ``seed`` is the run's u64 seed (written as a decimal string: too large for int64 readers)."""

    run: int
    planner: str
    cost: str
    seed: int
    length: float | None
    planner_cost: float | None
    cluster_size: int | None

    def to_record(self) -> dict[str, Any]:
        return {
            "run": int(self.run),
            "planner": self.planner,
            "cost": self.cost,
            "seed": str(int(self.seed)),
            "length": _num(self.length),
            "planner_cost": _num(self.planner_cost),
            "cluster_size": None if self.cluster_size is None else int(self.cluster_size),
        }

    @classmethod
    def from_record(cls, d: Any) -> ShownCandidate:
        d = _need(d, ("run", "planner", "cost", "seed"), "a shown candidate", DatasetError)
        size = _num(d.get("cluster_size"))
        return cls(
            int(d["run"]),
            str(d["planner"]),
            str(d["cost"]),
            int(d["seed"]),
            _num(d.get("length")),
            _num(d.get("planner_cost")),
            None if size is None else int(size),
        )


@dataclass(frozen=True)
class ImageSet:
    """The image files of one problem's shown candidates (paths relative to the dataset root;
    a layout the config did not ask for is ``None`` / empty)."""

    single: str | None = None
    single_top: str | None = None
    multi: tuple[str, ...] = ()
    gallery: str | None = None

    def to_record(self) -> dict[str, Any]:
        return {
            "single": self.single,
            "single_top": self.single_top,
            "multi": list(self.multi),
            "gallery": self.gallery,
        }

    @classmethod
    def from_record(cls, d: Any) -> ImageSet:
        d = _need(d, (), "an item's images", DatasetError)
        return cls(d.get("single"), d.get("single_top"), tuple(d.get("multi") or ()), d.get("gallery"))

    def get(self, layout: str) -> str | tuple[str, ...] | None:
        """The file (or, for ``multi``, the files) of a layout."""
        if layout not in ("single", "single_top", "multi", "gallery"):
            raise DatasetError(f"unknown image layout '{layout}'; use single, single_top, multi or gallery")
        return getattr(self, layout)

    def files(self) -> list[str]:
        """Every file of the set, in layout order."""
        return [f for f in (self.single, self.single_top, *self.multi, self.gallery) if f]


@dataclass(frozen=True)
class Item:
    """One dataset item (a line of ``manifest.jsonl``).

    =================  ======================================================================
    id                 ``"<key>_<n>"``, e.g. ``"nav_0007_2"``; a human item with a new
                       instruction: ``"<key>_h<8 hex digits of its instruction's hash>"``
    problem_id         ``"<base problem>@<variant>"``, e.g. ``"two_room_flat/sofa_to_bed@2"``
    problem_key        ``"nav_0007"`` / ``"arm_0012"`` (the image set's directory name)
    scene              scene name
    task               ``"navigation"`` or ``"manipulation"``
    start, goal        the problem's start and goal configuration
    preference_type    ``"proximity"``, ``"style"`` (or ``"human"`` for imported annotations)
    preference         e.g. ``"away_from(lamp)"``, ``"straight"`` (None for human items)
    instruction        the instruction
    truth_colour       colour name of the true path (e.g. ``"red"``)
    truth_position     its position in ``colours`` (= index of its ``multi`` image)
    colours            colour names of the shown candidates, in order
    images             :class:`ImageSet`
    candidates         :class:`ShownCandidate` per colour, in colour order
    scores             the preference's geometric score per shown candidate, colour order
                       (empty for human items)
    margin             best minus runner-up score (None for human items)
    source             ``"auto"`` or ``"human"``
    geometry           the image set's geometry file (``images/<key>/geometry.npz``: per
                       colour ``path_<i>`` the joint/base path and ``trail_<i>`` the drawn
                       workspace trail; see :meth:`vlmplan.Dataset.candidates`)
    visibility         {layout: share of each colour's trail dots on top in that image}
    tags               ids of the objects whose labels the images show
    =================  ======================================================================
    """

    id: str
    problem_id: str
    problem_key: str
    scene: str
    task: str
    start: tuple[float, ...]
    goal: tuple[float, ...]
    preference_type: str
    preference: str | None
    instruction: str
    truth_colour: str
    truth_position: int
    colours: tuple[str, ...]
    images: ImageSet
    candidates: tuple[ShownCandidate, ...]
    scores: tuple[float | None, ...] = ()
    margin: float | None = None
    source: str = "auto"
    geometry: str | None = None
    visibility: dict[str, tuple[float, ...]] = field(default_factory=dict)
    tags: tuple[str, ...] = ()

    def to_record(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "problem_id": self.problem_id,
            "problem_key": self.problem_key,
            "scene": self.scene,
            "task": self.task,
            "start": list(self.start),
            "goal": list(self.goal),
            "preference_type": self.preference_type,
            "preference": self.preference,
            "instruction": self.instruction,
            "truth_colour": self.truth_colour,
            "truth_position": int(self.truth_position),
            "colours": list(self.colours),
            "images": self.images.to_record(),
            "candidates": [c.to_record() for c in self.candidates],
            "scores": [_num(s) for s in self.scores],
            "margin": self.margin,
            "source": self.source,
            "geometry": self.geometry,
            "visibility": {k: [round(float(v), 4) for v in vs] for k, vs in self.visibility.items()},
            "tags": list(self.tags),
        }

    @classmethod
    def from_record(cls, d: Any) -> Item:
        d = _need(
            d,
            (
                "id",
                "problem_id",
                "problem_key",
                "scene",
                "task",
                "preference_type",
                "instruction",
                "truth_colour",
                "truth_position",
                "colours",
                "images",
                "candidates",
            ),
            "a manifest item",
            DatasetError,
        )
        return cls(
            str(d["id"]),
            str(d["problem_id"]),
            str(d["problem_key"]),
            str(d["scene"]),
            str(d["task"]),
            tuple(float(v) for v in d.get("start") or ()),
            tuple(float(v) for v in d.get("goal") or ()),
            str(d["preference_type"]),
            d.get("preference"),
            str(d["instruction"]),
            str(d["truth_colour"]),
            int(d["truth_position"]),
            tuple(str(c) for c in d["colours"]),
            ImageSet.from_record(d["images"]),
            tuple(ShownCandidate.from_record(c) for c in d["candidates"]),
            tuple(_num(s) for s in d.get("scores") or ()),
            _num(d.get("margin")),
            str(d.get("source") or "auto"),
            d.get("geometry"),
            {str(k): tuple(float(v) for v in vs) for k, vs in (d.get("visibility") or {}).items()},
            tuple(str(t) for t in d.get("tags") or ()),
        )

    def replace(self, **changes: Any) -> Item:
        return dataclasses.replace(self, **changes)

    @property
    def k(self) -> int:
        """How many candidates the item shows."""
        return len(self.colours)


@dataclass(frozen=True)
class GroundTruth:
    """An instruction and the shown candidate it describes (position among the shown candidates
    in plan order), with the preference's raw geometric score of every shown candidate."""

    type: str
    preference: str
    instruction: str
    truth: int
    scores: tuple[float | None, ...]  # None: a trail the rule cannot credit at all
    margin: float

    def to_record(self) -> dict[str, Any]:
        return {
            "type": self.type,
            "preference": self.preference,
            "instruction": self.instruction,
            "truth": int(self.truth),
            "scores": [_num(s) for s in self.scores],
            "margin": float(self.margin),
        }

    @classmethod
    def from_record(cls, d: Any) -> GroundTruth:
        d = _need(d, ("type", "preference", "instruction", "truth", "scores", "margin"), "a ground truth", DatasetError)
        return cls(
            str(d["type"]),
            str(d["preference"]),
            str(d["instruction"]),
            int(d["truth"]),
            tuple(_num(s) for s in d["scores"]),
            float(d["margin"]),
        )


@dataclass(frozen=True)
class PlanRecord:
    """``records/plan/<key>.json``: step 1 of a problem (plan, cluster, annotate).

    ``status`` is ``"ok"`` or why the problem gives no items (no collision-free jitter, too few
    candidates). ``problem`` is the problem itself (:func:`vlmplan.problems.problem_to_dict`), so
    the record can be re-opened without the scene it came from; ``shown`` and ``paths`` are the
    shown candidates in plan order with their joint paths; ``truths`` the ground truths in
    annotate's seeded order. How they are shown (:mod:`vlmplan.dataset.showing`): ``draw_order``
    (plan indices, bottom first), ``tags`` (object ids labelled), ``cameras`` (layout → camera
    fields), ``visibility`` (layout → each candidate's visible share, plan order) and
    ``objects_visible`` (layout → object id → share of the image it shows in).
    ``rejected``: every preference its rules did not accept, with the reason."""

    key: str
    task: str
    index: int
    problem_id: str
    base: str
    status: str
    scene: str | None = None
    start: tuple[float, ...] = ()
    goal: tuple[float, ...] = ()
    seed: int | None = None
    problem: dict[str, Any] | None = None
    shown: tuple[ShownCandidate, ...] = ()
    paths: tuple[np.ndarray, ...] = field(default=(), compare=False)
    truths: tuple[GroundTruth, ...] = ()
    draw_order: tuple[int, ...] = ()
    tags: tuple[str, ...] = ()
    cameras: dict[str, dict[str, Any]] = field(default_factory=dict)
    visibility: dict[str, tuple[float, ...]] = field(default_factory=dict)
    rejected: tuple[tuple[str, str], ...] = ()
    objects_visible: dict[str, dict[str, float]] = field(default_factory=dict)

    def to_record(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "key": self.key,
            "task": self.task,
            "index": int(self.index),
            "problem_id": self.problem_id,
            "base": self.base,
            "status": self.status,
        }
        if self.scene is not None:
            d.update(scene=self.scene, start=list(self.start), goal=list(self.goal), problem=self.problem)
        if self.seed is not None:
            d["seed"] = int(self.seed)
            d["shown"] = [
                dict(c.to_record(), path=np.asarray(p, dtype=float).tolist()) for c, p in zip(self.shown, self.paths)
            ]
            d["truths"] = [g.to_record() for g in self.truths]
            d["draw_order"] = [int(i) for i in self.draw_order]
            d["tags"] = list(self.tags)
            d["cameras"] = self.cameras
            d["visibility"] = {k: [round(float(v), 4) for v in vs] for k, vs in self.visibility.items()}
            d["rejected"] = [list(r) for r in self.rejected]
            d["objects_visible"] = {
                lay: {o: round(float(v), 6) for o, v in seen.items()} for lay, seen in self.objects_visible.items()
            }
        return d

    @classmethod
    def from_record(cls, d: Any) -> PlanRecord:
        d = _need(d, ("key", "task", "index", "problem_id", "base", "status"), "a plan record", DatasetError)
        shown = tuple(ShownCandidate.from_record(s) for s in d.get("shown") or ())
        paths = tuple(np.asarray(s["path"], dtype=float) for s in d.get("shown") or ())
        return cls(
            str(d["key"]),
            str(d["task"]),
            int(d["index"]),
            str(d["problem_id"]),
            str(d["base"]),
            str(d["status"]),
            d.get("scene"),
            tuple(d.get("start") or ()),
            tuple(d.get("goal") or ()),
            d.get("seed"),
            d.get("problem"),
            shown,
            paths,
            tuple(GroundTruth.from_record(g) for g in d.get("truths") or ()),
            tuple(int(i) for i in d.get("draw_order") or ()),
            tuple(str(t) for t in d.get("tags") or ()),
            dict(d.get("cameras") or {}),
            {str(k): tuple(float(v) for v in vs) for k, vs in (d.get("visibility") or {}).items()},
            tuple((str(a), str(b)) for a, b in d.get("rejected") or ()),
            {
                str(lay): {str(o): float(v) for o, v in seen.items()}
                for lay, seen in (d.get("objects_visible") or {}).items()
            },
        )

    @property
    def ok(self) -> bool:
        return self.status == "ok"


# ------------------------------------------------------------------------------- evaluation


def _int_or_none(v: Any) -> int | None:
    return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and v == v else None


def _time(v: Any) -> float | None:
    return round(float(v), 3) if isinstance(v, (int, float)) and not isinstance(v, bool) and v else None


@dataclass(frozen=True)
class ErrorInfo:
    """A request that failed: ``kind`` (``http``, ``timeout``, ``connection``, ``bad_response``,
    ``query``, ``error``; see :class:`vlmplan.errors.VLMError`), the HTTP ``status`` (None
    without one), the ``message`` and the HTTP ``attempts`` made."""

    kind: str
    message: str
    status: int | None = None
    attempts: int = 0

    @classmethod
    def of(cls, err: BaseException) -> ErrorInfo:
        """The record of an exception (a :class:`VLMError`'s kind and status; others: ``error``)."""
        return cls(
            kind=str(getattr(err, "kind", "error")),
            message=str(err) or type(err).__name__,
            status=_int_or_none(getattr(err, "status", None)),
            attempts=int(getattr(err, "attempts", 0) or 0),
        )

    def to_record(self) -> dict[str, Any]:
        return {"kind": self.kind, "status": self.status, "message": self.message, "attempts": int(self.attempts)}

    @classmethod
    def from_record(cls, d: Any) -> ErrorInfo:
        d = _need(d, ("kind", "message"), "an error", RecordsError)
        return cls(
            str(d["kind"]), str(d["message"]), _int_or_none(d.get("status")), _int_or_none(d.get("attempts")) or 0
        )

    def describe(self) -> str:
        """One line: ``http 401: <message>``."""
        head = f"{self.kind} {self.status}" if self.status is not None else self.kind
        return f"{head}: {self.message}"


@dataclass(frozen=True)
class Call:
    """One request an item's answer took.

    =================  ======================================================================
    role               ``"rate"`` or ``"describe"`` (``context``'s first step)
    colour             ``multi``: the one trail its image shows
    attempts           HTTP attempts made for it (retries = attempts - 1; 0: not sent)
    cached             answered from the response cache (sent and paid for by an earlier run)
    shared             answered by an identical request in flight at the same time (another
                       item's: ``context``'s description of an image set is sent once)
    prompt_tokens,     what the server reported for the answer (None: no ``usage`` in the
    completion_tokens  response, or no answer)
    finish_reason      the server's (``stop``, ``length``: cut off at ``max_tokens``)
    latency_s          wall time of the successful attempt
    started_at,        Unix times of its first attempt and of its answer (None from the cache)
    ended_at
    model              the model the server said answered
    error              :class:`ErrorInfo` when the request failed
    =================  ======================================================================
    """

    role: str = "rate"
    colour: str | None = None
    attempts: int = 0
    cached: bool = False
    shared: bool = False
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    finish_reason: str | None = None
    latency_s: float = 0.0
    started_at: float | None = None
    ended_at: float | None = None
    model: str | None = None
    error: ErrorInfo | None = None

    @property
    def billed(self) -> bool:
        """Answered by a request this run sent (so its tokens were paid for by this run)."""
        return self.error is None and not self.cached and not self.shared

    @property
    def usage_known(self) -> bool:
        return self.prompt_tokens is not None and self.completion_tokens is not None

    def to_record(self) -> dict[str, Any]:
        return {
            "role": self.role,
            "colour": self.colour,
            "attempts": int(self.attempts),
            "cached": bool(self.cached),
            "shared": bool(self.shared),
            "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens,
            "finish_reason": self.finish_reason,
            "latency_s": round(float(self.latency_s), 4),
            "started_at": _time(self.started_at),
            "ended_at": _time(self.ended_at),
            "model": self.model,
            "error": None if self.error is None else self.error.to_record(),
        }

    @classmethod
    def from_record(cls, d: Any) -> Call:
        d = _need(d, (), "a call", RecordsError)
        err = d.get("error")
        return cls(
            str(d.get("role") or "rate"),
            d.get("colour") if isinstance(d.get("colour"), str) else None,
            _int_or_none(d.get("attempts")) or 0,
            bool(d.get("cached", False)),
            bool(d.get("shared", False)),
            _int_or_none(d.get("prompt_tokens")),
            _int_or_none(d.get("completion_tokens")),
            d.get("finish_reason") if isinstance(d.get("finish_reason"), str) else None,
            float(d["latency_s"]) if isinstance(d.get("latency_s"), (int, float)) else 0.0,
            _time(d.get("started_at")),
            _time(d.get("ended_at")),
            d.get("model") if isinstance(d.get("model"), str) else None,
            ErrorInfo.from_record(err) if isinstance(err, Mapping) else None,
        )


@dataclass(frozen=True)
class EvalRecord:
    """One item's answer in an eval-records file.

    =================  ======================================================================
    id, problem_id     the item (:class:`Item`)
    problem_key        its image set (``nav_0007``): items of one set are not independent
                       (the report's bootstrap resamples sets); None in older records
    task               ``"navigation"`` / ``"manipulation"``
    preference_type    ``"proximity"`` / ``"style"`` / ``"human"``
    method             the query method (``single``, ``multi``, ``context``, ``gallery``,
                       ``geometry``)
    scorer             ``geometric``, ``random``, ``openai`` or a registered scorer's name
    model              the model (an offline scorer: its name)
    run_id             the :class:`RunManifest` of the run that wrote it (None in older files)
    error              :class:`ErrorInfo` when a request failed: the item has **no answer**
                       (not a parse failure, not graded: ``correct`` is False and no reader
                       counts it in accuracy; a resumed run asks again)
    answer             the model's (last) answer text
    scores             {colour: score out of 100} read from the answer
    best               the colour it chose (None: none could be read)
    truth_colour       the item's true colour the record was graded against
    correct            ``best == truth_colour`` (False for an error)
    hallucination      an answer named a colour that is not shown (``multi``: any trail's)
    parse_failure      no colour (``multi``: some trail's score) could be read from an answer
    understood         the scorer could rate the trails
    prompt_tokens,     tokens *attributed* to the item: every answer its method needed, as the
    completion_tokens  server reported them (cached and shared answers included: the cost of
                       the query); 0 for offline scorers
    usage_known        False when some answer came without ``usage`` (its tokens are missing
                       from the sums above)
    billed_prompt_tokens,      the part this run paid for: answers it sent itself (not from the
    billed_completion_tokens   cache, not shared with another item)
    requests           HTTP attempts this run sent for the item (retries included)
    retries            of which retries
    calls              :class:`Call` per request, in the order sent
    latency_s          wall time of the item
    started_at,        Unix times the item was started and recorded (None in older records)
    finished_at
    record_truth       (optional) the truth the record was first graded against, when
                       :meth:`regraded` changed it
    =================  ======================================================================
    """

    id: str
    problem_id: str
    task: str
    preference_type: str
    method: str
    model: str
    correct: bool
    hallucination: bool
    parse_failure: bool
    prompt_tokens: int
    completion_tokens: int
    scorer: str | None = None
    answer: str = ""
    scores: dict[str, float] = field(default_factory=dict)
    best: str | None = None
    truth_colour: str | None = None
    understood: bool = True
    requests: int = 0
    latency_s: float = 0.0
    record_truth: str | None = None
    problem_key: str | None = None
    run_id: str | None = None
    error: ErrorInfo | None = None
    usage_known: bool = True
    billed_prompt_tokens: int = 0
    billed_completion_tokens: int = 0
    retries: int = 0
    calls: tuple[Call, ...] = ()
    started_at: float | None = None
    finished_at: float | None = None

    #: Fields a line must have to count as an eval record.
    REQUIRED = (
        "id",
        "problem_id",
        "task",
        "preference_type",
        "method",
        "model",
        "correct",
        "hallucination",
        "parse_failure",
        "prompt_tokens",
        "completion_tokens",
    )

    def to_record(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "id": self.id,
            "problem_id": self.problem_id,
            "task": self.task,
            "preference_type": self.preference_type,
            "answer": self.answer,
            "scores": dict(self.scores),
            "best": self.best,
            "truth_colour": self.truth_colour,
            "correct": bool(self.correct),
            "hallucination": bool(self.hallucination),
            "parse_failure": bool(self.parse_failure),
            "understood": bool(self.understood),
            "latency_s": self.latency_s,
            "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens,
            "requests": self.requests,
            "method": self.method,
            "scorer": self.scorer,
            "model": self.model,
        }
        if self.record_truth is not None:
            d["record_truth"] = self.record_truth
        if self.run_id is not None:  # written by a run with a manifest: the run's fields too
            d.update(
                problem_key=self.problem_key,
                run_id=self.run_id,
                error=None if self.error is None else self.error.to_record(),
                usage_known=bool(self.usage_known),
                billed_prompt_tokens=int(self.billed_prompt_tokens),
                billed_completion_tokens=int(self.billed_completion_tokens),
                retries=int(self.retries),
                started_at=_time(self.started_at),
                finished_at=_time(self.finished_at),
                calls=[c.to_record() for c in self.calls],
            )
        return d

    @classmethod
    def is_record(cls, d: Any) -> bool:
        """Whether a parsed JSON line has the fields of an eval record."""
        return isinstance(d, Mapping) and all(k in d for k in cls.REQUIRED)

    @classmethod
    def from_record(cls, d: Any) -> EvalRecord:
        d = _need(d, cls.REQUIRED, "an eval record", RecordsError)

        def count(v: Any) -> int:  # a hand-made file may hold nulls or floats
            return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and v == v else 0

        scores = d.get("scores")
        err = d.get("error")
        calls = d.get("calls")
        return cls(
            str(d["id"]),
            str(d["problem_id"]),
            str(d["task"]),
            str(d["preference_type"]),
            str(d["method"]),
            str(d["model"]),
            bool(d["correct"]) and not isinstance(err, Mapping),
            bool(d["hallucination"]),
            bool(d["parse_failure"]),
            count(d["prompt_tokens"]),
            count(d["completion_tokens"]),
            d.get("scorer"),
            str(d.get("answer") or ""),
            dict(scores) if isinstance(scores, Mapping) else {},
            d.get("best") if isinstance(d.get("best"), str) else None,
            d.get("truth_colour"),
            bool(d.get("understood", True)),
            count(d.get("requests")),
            float(d["latency_s"]) if isinstance(d.get("latency_s"), (int, float)) else 0.0,
            d.get("record_truth"),
            d.get("problem_key") if isinstance(d.get("problem_key"), str) else None,
            d.get("run_id") if isinstance(d.get("run_id"), str) else None,
            ErrorInfo.from_record(err) if isinstance(err, Mapping) else None,
            bool(d.get("usage_known", True)),
            count(d.get("billed_prompt_tokens")),
            count(d.get("billed_completion_tokens")),
            count(d.get("retries")),
            tuple(Call.from_record(c) for c in calls if isinstance(c, Mapping)) if isinstance(calls, list) else (),
            _time(d.get("started_at")),
            _time(d.get("finished_at")),
        )

    @property
    def label(self) -> str:
        """The run label: ``model/method``."""
        return f"{self.model}/{self.method}"

    @property
    def answered(self) -> bool:
        """Whether the item got an answer (no request failed); only answered records are graded."""
        return self.error is None

    @property
    def set_key(self) -> str:
        """The item's image set: ``problem_key``, else (older records) ``problem_id``."""
        return self.problem_key or self.problem_id

    @property
    def tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens

    @property
    def billed_tokens(self) -> int:
        return self.billed_prompt_tokens + self.billed_completion_tokens

    def regraded(self, truth: str) -> EvalRecord:
        """This record graded against ``truth`` (the manifest's true colour now): itself when it
        was graded against it, else a copy with ``correct`` recomputed from ``best`` and the truth
        it was graded against kept as ``record_truth``."""
        if self.truth_colour == truth:
            return self
        return dataclasses.replace(
            self,
            record_truth=self.truth_colour,
            truth_colour=truth,
            correct=self.answered and self.best is not None and self.best == truth,
        )


@dataclass(frozen=True)
class RunManifest:
    """The first line of a records file: ``{"kind": "vlmplan.eval.run", "format": 1, "run_id",
    "config", "info"}``.

    ``config`` is everything that decides the answers — scorer, model, query method, template
    hashes, image budget and the server's ``max_pixels``/``min_pixels``, generation settings,
    dataset, vlmplan version — and is what a resumed run must match; ``run_id`` is a hash of it.
    ``info`` is what was observed and does not decide answers: the server's host (never the key),
    the models it lists, when the run started, how requests went (HTTP or batch files)."""

    run_id: str
    config: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict, compare=False)

    KIND = "vlmplan.eval.run"
    FORMAT = 1

    @classmethod
    def of(cls, config: Mapping[str, Any], info: Mapping[str, Any] | None = None) -> RunManifest:
        """The manifest of ``config`` (JSON-ready) with its ``run_id``."""
        import hashlib

        blob = json.dumps(config, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
        return cls(hashlib.sha256(blob.encode("ascii")).hexdigest()[:16], json.loads(blob), dict(info or {}))

    @classmethod
    def is_manifest(cls, d: Any) -> bool:
        return isinstance(d, Mapping) and d.get("kind") == cls.KIND

    def to_record(self) -> dict[str, Any]:
        return {
            "kind": self.KIND,
            "format": self.FORMAT,
            "run_id": self.run_id,
            "config": self.config,
            "info": self.info,
        }

    @classmethod
    def from_record(cls, d: Any) -> RunManifest:
        d = _need(d, ("kind", "run_id", "config"), "a run manifest", RecordsError)
        if d["kind"] != cls.KIND:
            raise RecordsError(f"not a run manifest (kind {d['kind']!r})")
        if not isinstance(d["config"], Mapping):
            raise RecordsError("a run manifest's config must be a JSON object")
        info = d.get("info")
        return cls(str(d["run_id"]), dict(d["config"]), dict(info) if isinstance(info, Mapping) else {})

    def differences(self, other: RunManifest) -> list[tuple[str, Any, Any]]:
        """``(dotted key, this value, other's value)`` for every config entry that differs."""
        return diff_configs(self.config, other.config)


def flatten_config(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config as ``{"images.max_image_tokens": 400, ...}``."""
    out: dict[str, Any] = {}
    for k, v in config.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.update(flatten_config(v, key + "."))
        else:
            out[key] = v
    return out


def diff_configs(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """The entries where two (nested) configs differ, as ``(dotted key, a's, b's)``, sorted."""
    fa, fb = flatten_config(a), flatten_config(b)
    return [(k, fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]


def _eval_lines(path: Any, tolerant: bool) -> tuple[dict[str, RunManifest], list[EvalRecord], int]:
    from pathlib import Path

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise RecordsError(f"records file {p} does not exist") from None
    except IsADirectoryError:
        raise RecordsError(f"records file {p} is a directory; give a records file (JSONL)") from None
    except OSError as e:
        raise RecordsError(f"cannot read records file {p}: {e.strerror}") from None
    runs: dict[str, RunManifest] = {}
    rows: list[EvalRecord] = []
    skipped = 0
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            try:
                raw = json.loads(line)
            except json.JSONDecodeError as e:
                raise RecordsError(f"{p} line {n}: not valid JSON ({e.msg})") from None
            if not isinstance(raw, dict):
                raise RecordsError(f"{p} line {n}: expected an eval record (a JSON object)")
            if RunManifest.is_manifest(raw):
                try:
                    m = RunManifest.from_record(raw)
                except RecordsError as e:
                    raise RecordsError(f"{p} line {n}: {e}") from None
                runs.setdefault(m.run_id, m)
                continue
            missing = [k for k in EvalRecord.REQUIRED if k not in raw]
            if missing:
                raise RecordsError(f"{p} line {n}: not an eval record, missing {', '.join(missing)}")
            rows.append(EvalRecord.from_record(raw))
        except RecordsError:
            if not tolerant:
                raise
            skipped += 1
    return runs, rows, skipped


def read_eval_run(path: Any) -> tuple[dict[str, RunManifest], list[EvalRecord]]:
    """The run manifests (by ``run_id``; none in files written before manifests existed) and
    the eval records of a records file; strict as :func:`read_eval_records`."""
    runs, rows, _ = _eval_lines(path, tolerant=False)
    if not rows:
        raise RecordsError(f"no records in {path}")
    return runs, rows


def selected(runs: dict[str, RunManifest], rows: list[EvalRecord]) -> list[EvalRecord]:
    """The records of the items each run's last ``vlmplan eval`` selected (its manifest's
    ``info.selection``, e.g. ``--limit 3`` after a run of 8: those 3), run by run in a file that
    holds several; every record of a run that recorded no selection (files written before
    selections were)."""
    chosen: dict[str, set[str]] = {}
    for rid, m in runs.items():
        sel = m.info.get("selection")
        if isinstance(sel, dict) and isinstance(sel.get("items"), list):
            chosen[rid] = {str(i) for i in sel["items"]}
    if not chosen:
        return rows
    return [r for r in rows if r.run_id not in chosen or r.id in chosen[r.run_id]]


def read_eval_records(path: Any) -> list[EvalRecord]:
    """The eval records of a records file (JSONL; run-manifest lines are not records); a line that
    is not an eval record, or a file without records, is a :class:`RecordsError` naming it."""
    return read_eval_run(path)[1]


def scan_eval_records(path: Any) -> tuple[list[EvalRecord], int]:
    """The eval records of a file another process may still be appending to: lines that are not
    records (a torn last line) are skipped and counted. Returns ``(records, skipped lines)``."""
    _, rows, skipped = _eval_lines(path, tolerant=True)
    return rows, skipped


def scan_eval_run(path: Any) -> tuple[dict[str, RunManifest], list[EvalRecord], int]:
    """As :func:`scan_eval_records`, with the file's run manifests."""
    return _eval_lines(path, tolerant=True)


def dumps(record: Any) -> str:
    """One record as a compact JSON line (no trailing newline)."""
    return json.dumps(record.to_record(), ensure_ascii=False, separators=(",", ":"))


__all__ = [
    "ShownCandidate",
    "ImageSet",
    "Item",
    "GroundTruth",
    "PlanRecord",
    "EvalRecord",
    "Call",
    "ErrorInfo",
    "RunManifest",
    "flatten_config",
    "diff_configs",
    "read_eval_run",
    "read_eval_records",
    "scan_eval_records",
    "scan_eval_run",
    "dumps",
]
