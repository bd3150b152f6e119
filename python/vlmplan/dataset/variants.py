"""The problems of a dataset: each task's stream of base problems and their seeded variants.

Stream position ``j`` of a task uses the base problem ``bases[j % n]`` (the task's base problems,
interleaved round-robin over scenes) as variant ``j // n``: variant 0 is the base problem itself,
later variants jitter its start and goal (navigation: up to ``jitter.position`` m in x and y; arm:
up to ``jitter.angle`` rad per joint) with an rng seeded from ``(seed, task, j)``, keeping only
collision-free ones. Every seed a build uses comes from :func:`stream_seed`.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from .. import scenes
from ..problems import TASKS, Problem
from .config import DatasetConfig

#: Attempts at a collision-free jitter before a variant is given up.
JITTER_ATTEMPTS = 100


def bases(cfg: DatasetConfig, task: str) -> list[str]:
    """The task's base problems, interleaved round-robin over scenes."""
    names = cfg.problems if cfg.problems is not None else scenes.problem_names()
    by_scene: dict[str, list[str]] = defaultdict(list)
    for n in sorted(names):
        if scenes.problem(n).task == task:
            by_scene[n.split("/")[0]].append(n)
    out: list[str] = []
    groups = [by_scene[s] for s in sorted(by_scene)]
    for i in range(max((len(g) for g in groups), default=0)):
        out += [g[i] for g in groups if i < len(g)]
    return out


def stream_seed(cfg: DatasetConfig, task: str, j: int, salt: int) -> int:
    """The seed of one use (``salt``: 0 planning, 1 jitter, 2 colour order) at stream position
    ``j`` of ``task``."""
    ss = np.random.SeedSequence([cfg.seed, TASKS.index(task), j, salt])
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


def make_problem(cfg: DatasetConfig, task: str, j: int) -> tuple[str, Problem | None]:
    """``(problem_id, problem)`` at stream position ``j`` of ``task`` (``problem`` None when no
    collision-free jitter was found)."""
    names = bases(cfg, task)
    base_name = names[j % len(names)]
    variant = j // len(names)
    base = scenes.problem(base_name)
    pid = f"{base_name}@{variant}"
    if variant == 0:
        return pid, base
    rng = np.random.default_rng(stream_seed(cfg, task, j, 1))
    scale = cfg.jitter[base.jitter_key]
    for _ in range(JITTER_ATTEMPTS):
        s = np.asarray(base.start) + rng.uniform(-scale, scale, len(base.start))
        g = np.asarray(base.goal) + rng.uniform(-scale, scale, len(base.goal))
        if base.is_free(s) and base.is_free(g):
            return pid, base.with_endpoints(s, g)
    return pid, None
