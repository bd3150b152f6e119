"""``--limit N``: a seeded subset of a dataset's items, stratified by task × preference type."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..records import Item


def stratum(item: Item) -> tuple[str, str]:
    return (item.task, item.preference_type)


def stratified_subset(items: Sequence[Item], limit: int | None, seed: int = 0) -> list[Item]:
    """``limit`` items of ``items`` (all when None or at least as many), in dataset order.

    Each stratum (task × preference type) gets its share of the ``limit`` to within one item:
    its items are put in a seeded random order, the ``r``-th of a stratum of ``n`` gets the key
    ``(r + 0.5) / n``, and the ``limit`` items with the smallest keys are taken (ties broken by a
    seeded order of the strata). The subsets of one seed are nested: ``--limit 50`` is part of
    ``--limit 100``, so raising the limit of a resumed run only adds items."""
    if limit is None or limit >= len(items):
        return list(items)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5EED])
    strata: dict[tuple[str, str], list[int]] = {}
    for i, item in enumerate(items):
        strata.setdefault(stratum(item), []).append(i)
    names = sorted(strata)
    tie = {name: float(t) for name, t in zip(names, rng.permutation(len(names)))}
    keyed = []
    for name in names:
        idx = strata[name]
        order = rng.permutation(len(idx))
        for r, j in enumerate(order):
            keyed.append(((r + 0.5) / len(idx), tie[name], idx[j]))
    keyed.sort()
    chosen = sorted(i for _, _, i in keyed[: max(0, int(limit))])
    return [items[i] for i in chosen]
