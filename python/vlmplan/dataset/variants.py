"""The problems of a dataset: each task's stream of base problems and their seeded variants.

Stream position ``j`` of a task uses the base problem ``bases[j % n]`` (the task's base problems,
interleaved round-robin over scenes) as variant ``j // n``: variant 0 is the base problem itself,
later variants jitter its start and goal (navigation: up to ``jitter.position`` m in x and y; arm:
up to ``jitter.angle`` rad per joint) with an rng seeded from ``(seed, task, j)``, keeping only
collision-free ones. Every seed a build uses comes from :func:`stream_seed`.
"""

from __future__ import annotations

import json
from collections import defaultdict

import numpy as np

from .. import scenes
from ..problems import TASKS, Problem, problem_from_dict
from .config import DatasetConfig, problem_spec_name

#: Attempts at a collision-free jitter before a variant is given up.
JITTER_ATTEMPTS = 100


_BASES: dict[str, dict[str, Problem]] = {}


def base_problems(cfg: DatasetConfig) -> dict[str, Problem]:
    """Every base problem of the config by name: the built-in ones it names (all when it names
    none) and its user problems (``problems`` objects with their scenes). Kept per process, so a
    base problem's collision world is built once however many variants it has."""
    key = json.dumps(cfg.problems, sort_keys=True)
    if key not in _BASES:
        _BASES[key] = _base_problems(cfg)
    return _BASES[key]


def _base_problems(cfg: DatasetConfig) -> dict[str, Problem]:
    if cfg.problems is None:
        return {n: scenes.problem(n) for n in scenes.problem_names()}
    out: dict[str, Problem] = {}
    for i, spec in enumerate(cfg.problems):
        name = problem_spec_name(spec, i)
        if isinstance(spec, str):
            out[name] = scenes.problem(spec)
        else:
            out[name] = problem_from_dict({k: v for k, v in spec.items() if k != "name"}, name)
    return out


def bases(cfg: DatasetConfig, task: str) -> list[str]:
    """The task's base problems, interleaved round-robin over scenes."""
    problems = base_problems(cfg)
    by_scene: dict[str, list[str]] = defaultdict(list)
    for n in sorted(problems):
        if problems[n].task == task:
            by_scene[problems[n].scene.name].append(n)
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
    base = base_problems(cfg)[base_name]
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
