"""Choosing the items of a build, in stream order.

The main process walks each task's stream *in order* and (a) takes the problem's ground truths, in
annotate's seeded order, up to ``max_items_per_problem`` and only of the types whose quota is still
open and at most one per true candidate, until the task's quotas are filled; (b) picks the
problem's one colour order (all its items share its images): the problem's true candidates go to
the palette positions least used so far by the task's items, the other candidates fill the other
positions in a seeded order — so true colour positions stay balanced over the dataset
(max − min count ≤ 1 per task). Both depend only on earlier problems of the stream, so
the build is deterministic whatever the executor, number of workers or completion order.

A quota, once filled, stays filled: the driver tells each plan task which preference types were
closed :data:`CLOSED_LAG` positions before it (:meth:`Stream.closed_before`, known once the stream
has selected that far), and a problem whose accepted preferences are all of those types is not shown
(no render, no visibility: it could give no item). Fixed lag, so what a plan record holds does not
depend on the executor or the timing either.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..errors import DatasetConfigError
from ..problems import PROBLEM_CLASSES
from ..records import PlanRecord
from .config import DatasetConfig
from .variants import bases, stream_seed

#: A plan task at stream position ``j`` is told the types whose quota was filled by positions
#: ``< j - CLOSED_LAG``; the driver submits it once the stream has selected that far (so at most
#: ``CLOSED_LAG`` plan tasks of a stream are ahead of its selection).
CLOSED_LAG = 64
#: A stream whose first this many problems all failed to plan (fewer candidates than shown, or no
#: collision-free jitter) stops the build: its problems are unsolvable as given.
UNSOLVED_STOP = 20


class Stream:
    """One task's problem stream: selection state in stream order."""

    def __init__(self, cfg: DatasetConfig, task: str) -> None:
        self.task = task
        self.key_prefix = PROBLEM_CLASSES[task].key_prefix
        self.remaining = cfg.quota(task)
        self.positions = [0] * cfg.k
        self.next_submit = 0
        self.next_select = 0
        self.plans: dict[int, PlanRecord] = {}
        #: the background renders a plan step measured on, by stream position, until selected
        self.backgrounds: dict[int, dict] = {}
        self.selected: list[str] = []  # keys with items, in order
        #: of the problems selected so far, those that failed to plan, by status
        self.unsolved: dict[str, int] = {}
        #: type -> the stream position whose selection filled its quota (-1: asked for none)
        self.closed_at: dict[str, int] = {t: -1 for t, v in self.remaining.items() if v == 0}
        self.active = sum(self.remaining.values()) > 0 and bool(bases(cfg, task))
        if sum(self.remaining.values()) > 0 and not bases(cfg, task):
            raise DatasetConfigError(f"config asks for {task} items but field 'problems' has no {task} problem")

    @property
    def filled(self) -> bool:
        return all(v == 0 for v in self.remaining.values())

    def can_submit(self, j: int) -> bool:
        """Whether position ``j``'s closed types (:meth:`closed_before`) are known yet."""
        return self.next_select >= j - CLOSED_LAG

    def closed_before(self, j: int) -> tuple[str, ...]:
        """The preference types whose quota positions ``< j - CLOSED_LAG`` filled (sorted)."""
        if not self.can_submit(j):
            raise RuntimeError(f"position {j}: stream selected only {self.next_select} problems")
        return tuple(sorted(t for t, m in self.closed_at.items() if m < j - CLOSED_LAG))

    def key(self, j: int) -> str:
        """The problem key of stream position ``j`` (``nav_0007``)."""
        return f"{self.key_prefix}_{j:04d}"

    def unsolvable(self) -> str | None:
        """Why the stream's problems look unsolvable (its first :data:`UNSOLVED_STOP` all failed
        to plan), or None."""
        failed = sum(self.unsolved.values())
        if self.next_select < UNSOLVED_STOP or failed < self.next_select:
            return None
        why = ", ".join(f"{n} {status}" for status, n in sorted(self.unsolved.items(), key=lambda kv: -kv[1]))
        return (
            f"{self.task}: none of the first {self.next_select} problems could be planned ({why}); "
            "check that their goals are reachable (`vlmplan plan` on one of them says why)"
        )

    def select(self, cfg: DatasetConfig, rec: PlanRecord) -> tuple[list[int], list[int]] | None:
        """(colour order, chosen truth indices) of the next problem, or None if it gives no items."""
        if not rec.ok:
            status = "with too few candidates" if rec.status.startswith("only ") else rec.status
            self.unsolved[status] = self.unsolved.get(status, 0) + 1
            return None
        chosen: list[int] = []
        truths: set[int] = set()
        for i, g in enumerate(rec.truths):
            if len(chosen) >= cfg.max_items_per_problem:
                break
            # one item per true candidate: a problem's items then occupy distinct colour
            # positions, which keeps the positions balanced to max - min <= 1 over the dataset
            if self.remaining.get(g.type, 0) > 0 and g.truth not in truths:
                self.remaining[g.type] -= 1
                if self.remaining[g.type] == 0:
                    self.closed_at[g.type] = rec.index
                chosen.append(i)
                truths.add(g.truth)
        if not chosen:
            return None
        k = len(rec.shown)
        mult: dict[int, int] = defaultdict(int)
        for i in chosen:
            mult[rec.truths[i].truth] += 1
        rng = np.random.default_rng(stream_seed(cfg, self.task, rec.index, 2))
        order: list[int | None] = [None] * k
        for cand in sorted(mult, key=lambda c: (-mult[c], c)):
            free = [p for p in range(k) if order[p] is None]
            low = min(self.positions[p] for p in free)
            best = [p for p in free if self.positions[p] == low]
            pos = best[int(rng.integers(len(best)))]
            order[pos] = cand
            self.positions[pos] += mult[cand]
        others = [c for c in range(k) if c not in mult]
        rng.shuffle(others)
        it = iter(others)
        return [c if c is not None else next(it) for c in order], chosen
