"""Stage 2 of the pipeline: cluster the candidates and keep one real path per cluster.

Each candidate's workspace trail (the base path (x, y) for navigation, the end-effector path
(x, y, z) for the arm) is resampled by arc length to ``waypoints`` points; K-means
(scikit-learn) groups the flattened trails, and the candidate nearest each centroid is kept, so
k < n distinct candidates remain (the reference study's procedure). Deterministic by ``seed``;
k is capped by the number of distinct trails.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import InvalidProblemError, SettingsError
from .planning import Candidate, Candidates

#: Default number of clusters (candidate paths shown to the VLM).
DEFAULT_K = 6
#: Default number of waypoints each trail is resampled to.
DEFAULT_WAYPOINTS = 50


def resample(points: np.ndarray, count: int) -> np.ndarray:
    """``count`` points evenly spaced by arc length along a polyline (its ends kept)."""
    pts = np.asarray(points, dtype=float)
    if count < 2:
        raise SettingsError(f"waypoints must be at least 2, got {count}")
    if len(pts) == 1:
        return np.repeat(pts, count, axis=0)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0.0:
        return np.repeat(pts[:1], count, axis=0)
    targets = np.linspace(0.0, s[-1], count)
    return np.column_stack([np.interp(targets, s, pts[:, d]) for d in range(pts.shape[1])])


@dataclass
class Clusters:
    """The representatives (one real candidate per cluster, in run order), the cluster sizes
    (how many candidates each stands for), and the cluster label of every input candidate."""

    candidates: list[Candidate]
    sizes: list[int]
    labels: list[int]
    source: Candidates | None = None

    @property
    def k(self) -> int:
        return len(self.candidates)

    def __len__(self) -> int:
        return len(self.candidates)

    def __iter__(self) -> Iterator[Candidate]:
        return iter(self.candidates)

    def __getitem__(self, i: int) -> Candidate:
        return self.candidates[i]

    def summary(self) -> str:
        parts = [f"{c.planner}:{c.cost_name}#{c.index} ×{n}" for c, n in zip(self.candidates, self.sizes)]
        return f"{self.k} clusters: " + ", ".join(parts)


def cluster(
    candidates: Candidates | Sequence[Candidate],
    k: int = DEFAULT_K,
    *,
    seed: int = 0,
    waypoints: int = DEFAULT_WAYPOINTS,
    n_init: int = 10,
) -> Clusters:
    """K-means over the candidates' resampled trails; returns the candidate nearest each centroid."""
    from sklearn.cluster import KMeans

    items = list(candidates)
    source = candidates if isinstance(candidates, Candidates) else None
    if not items:
        failed = list(source.failed) if source is not None else []
        if failed:
            how = ", ".join(f"{n} {status}" for status, n in Counter(f.status for f in failed).most_common())
            raise InvalidProblemError(
                f"no planner run reached the goal ({len(failed)} of {len(failed)}: {how}): the goal may be "
                "unreachable from the start (a closed room, a doorway narrower than the robot), or give "
                "the runs more time (--time-limit)"
            )
        raise SettingsError("there are no candidates to cluster")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise SettingsError(f"k must be a positive integer, got {k!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
        raise SettingsError(f"seed must be an integer in [0, 2**32), got {seed!r}")
    features = np.stack([resample(np.asarray(c.trail), waypoints).ravel() for c in items])
    distinct = np.unique(np.round(features, 9), axis=0)
    k_eff = int(min(k, len(distinct)))
    if k_eff == 1:
        labels = np.zeros(len(items), dtype=int)
        centers = features.mean(axis=0, keepdims=True)
    else:
        km = KMeans(n_clusters=k_eff, n_init=n_init, random_state=int(seed)).fit(features)
        labels, centers = km.labels_, km.cluster_centers_
    reps: list[tuple[int, int, int]] = []  # (candidate position, cluster, size)
    for c in range(k_eff):
        members = np.flatnonzero(labels == c)
        if len(members) == 0:
            continue
        d = np.linalg.norm(features[members] - centers[c], axis=1)
        reps.append((int(members[np.argmin(d)]), c, len(members)))
    reps.sort()
    # Relabel clusters in the order of their representatives.
    relabel = {c: i for i, (_, c, _) in enumerate(reps)}
    return Clusters(
        candidates=[items[pos] for pos, _, _ in reps],
        sizes=[size for _, _, size in reps],
        labels=[relabel[int(lab)] for lab in labels],
        source=source,
    )
