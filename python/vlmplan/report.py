"""Reports over evaluation runs: tables and plots comparing several runs side by side.

``vlmplan report RUN [RUN ...] --out DIR [--dataset DIR]``

Each RUN is a records file written by ``vlmplan eval`` (JSONL). Records are grouped by run: the
run manifest's full configuration (``run_id``) together with ``model/method`` (in the order first
seen), so one file may hold several runs and several files may add to one run (an item id
repeated within a run is counted once, the first time). Runs are labelled ``model/method``; runs
that share it are told apart by what differs in their configurations
(``qwen/single (max_image_tokens=200)``), and ``report.md`` lists each run's differences. Files
written before run manifests existed group by ``model/method`` alone.

Items that ended in error (a failed request: no answer) are counted per run (``errors``) and
graded nowhere: accuracy, rates and tokens are over the answered items. Of each run only the items
its last ``vlmplan eval`` selected count (its manifest's ``info.selection``: a rerun with ``--limit
3`` after a run of 8 reports those 3, as that eval's summary did); ``unselected`` in report.json
counts the records left out.

Written to ``DIR``:

- ``report.json``: every figure below, per run (``results[label]``; breakdowns under ``by``):
  accuracy overall and per method, preference type,
  task and scene, each with its Wilson 95 % interval, a bootstrap 95 % interval over image sets
  (``bootstrap_low``/``bootstrap_high``: items of one set are not independent) and the chance
  level; tokens per query (attributed) and tokens billed; hallucination and parse-failure rates;
  errors; the run's configuration and what differs from the other runs; confusion matrices
  (with ``--dataset``);
- ``report.csv``: one row per (run, breakdown, group) with n, correct, accuracy, interval, chance;
- ``report.md``: the same as tables, with the plots linked;
- PNG plots (matplotlib, Agg, fixed dpi, no timestamps or software tag, so reruns are byte-equal):
  ``accuracy_method.png``, ``accuracy_preference_type.png``, ``accuracy_task.png``,
  ``accuracy_scene.png``, ``tokens.png``, ``failures.png`` and, with ``--dataset``,
  ``confusion.png`` (chosen vs true colour position, a k x k heatmap per run).

With ``--dataset``, a record whose true colour differs from the manifest's (a human annotation
corrected it after the run) is graded against the manifest's (``regraded`` in report.json counts them).

The chance level of a group is the mean of ``1/k`` over its items, ``k`` the number of colours
shown: from the dataset manifest when given, else the number of keys of the record's ``scores``,
else 6. The scene of an item is the manifest's ``scene`` when a dataset is given, else the part
of ``problem_id`` before the first ``/``.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from .errors import DatasetError, SettingsError
from .records import EvalRecord, Item, read_eval_run, selected

#: Default number of colours when neither the dataset nor the record's scores say.
DEFAULT_K = 6
#: Breakdowns of accuracy, in report order: (key in report.json, title).
BREAKDOWNS = (("method", "method"), ("preference_type", "preference type"), ("task", "task"), ("scene", "scene"))
DPI = 100
_PNG_META = {"Software": None}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    r"""The Wilson score interval of a binomial proportion: ``k`` successes out of ``n`` trials.

    With :math:`\hat p = k/n`,

    .. math::

        \text{centre} = \frac{\hat p + \frac{z^2}{2n}}{1 + \frac{z^2}{n}}, \qquad
        \text{half-width} = \frac{z}{1 + \frac{z^2}{n}} \sqrt{\frac{\hat p (1 - \hat p)}{n} + \frac{z^2}{4n^2}},

    and the interval is ``(centre - half-width, centre + half-width)``, clipped to [0, 1]
    (``z = 1.96`` gives 95 %). Unlike the normal approximation it stays inside [0, 1] and is not
    empty at ``k = 0`` or ``k = n``: ``wilson(0, 10) = (0, 0.278)``, ``wilson(8, 10) = (0.490, 0.943)``.
    ``n = 0`` gives ``(0, 1)`` (nothing is known).
    """
    if n < 0 or k < 0 or k > n:
        raise SettingsError(f"wilson needs 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    z2 = z * z
    denom = 1 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # exact ends at 0 and n (the formula leaves a rounding error there: 2.8e-17 for k = 0)
    lo = 0.0 if k == 0 else max(0.0, min(p, centre - half))
    hi = 1.0 if k == n else min(1.0, max(p, centre + half))
    return (lo, hi)


#: Resamples of :func:`bootstrap_interval` (fixed, with a fixed seed, so reports are reproducible).
BOOTSTRAP_RESAMPLES = 2000


def bootstrap_interval(
    correct: Sequence[bool],
    groups: Sequence[str],
    level: float = 0.95,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
) -> tuple[float, float]:
    """A cluster bootstrap interval of an accuracy: the image sets (``groups``, one per answer:
    items of one set share their images and candidates, so they are not independent) are drawn
    with replacement ``resamples`` times, each draw's accuracy is the pooled correct over pooled
    items of the sets drawn, and the interval is the draws' central ``level`` percentiles.
    Seeded: the same answers give the same interval. No answers give ``(0, 1)``; one set gives
    its accuracy twice (one set says nothing about others)."""
    import numpy as np

    if len(correct) != len(groups):
        raise SettingsError(f"bootstrap_interval needs one group per answer: {len(correct)} vs {len(groups)}")
    if not correct:
        return (0.0, 1.0)
    index: dict[str, int] = {}
    for g in groups:
        index.setdefault(g, len(index))
    k = np.zeros(len(index))
    n = np.zeros(len(index))
    for c, g in zip(correct, groups):
        n[index[g]] += 1
        k[index[g]] += bool(c)
    rng = np.random.default_rng(seed)
    draws = rng.multinomial(len(index), np.full(len(index), 1.0 / len(index)), size=resamples)
    acc = (draws @ k) / (draws @ n)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(acc, [alpha, 1.0 - alpha])
    return (float(max(0.0, lo)), float(min(1.0, hi)))


# ------------------------------------------------------------------ reading


def _scene_of(rec: EvalRecord, manifest: dict[str, Item] | None) -> str:
    if manifest is not None and rec.id in manifest and manifest[rec.id].scene:
        return manifest[rec.id].scene
    return rec.problem_id.split("/", 1)[0].split("@", 1)[0]


def _k_of(rec: EvalRecord, manifest: dict[str, Item] | None) -> int:
    if manifest is not None and rec.id in manifest and manifest[rec.id].colours:
        return manifest[rec.id].k
    return len(rec.scores) if rec.scores else DEFAULT_K


# ------------------------------------------------------------------ figures


def accuracy(correct: Sequence[bool]) -> dict[str, Any]:
    """n, correct, accuracy (None for none) and its Wilson 95 % interval, of graded answers."""
    n = len(correct)
    k = sum(bool(c) for c in correct)
    lo, hi = wilson(k, n)
    return {"n": n, "correct": k, "accuracy": k / n if n else None, "ci_low": lo, "ci_high": hi}


def _acc(rows: Sequence[dict]) -> dict[str, Any]:
    """:func:`accuracy` of a report group with its image-set bootstrap interval and its chance
    level (mean 1/k; None for no rows)."""
    out = accuracy([r["correct"] for r in rows])
    out["bootstrap_low"], out["bootstrap_high"] = bootstrap_interval(
        [r["correct"] for r in rows], [r["_set"] for r in rows]
    )
    out["chance"] = sum(1 / r["_k"] for r in rows) / len(rows) if rows else None
    return out


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def _run_figures(
    rows: list[dict], manifest: dict[str, Item] | None, model: str, method: str, scorer: str | None, errors: int
) -> dict[str, Any]:
    n = len(rows)
    known = [r for r in rows if r.get("usage_known", True)]
    nk = len(known)
    hall = sum(bool(r["hallucination"]) for r in rows)
    fail = sum(bool(r["parse_failure"]) for r in rows)
    out: dict[str, Any] = {
        "model": model,
        "method": method,
        "scorer": scorer,
        "overall": _acc(rows),
        "errors": errors,
        "image_sets": len({r["_set"] for r in rows}),
        "tokens_per_query": _rate(sum(r["prompt_tokens"] + r["completion_tokens"] for r in known), nk),
        "prompt_tokens_per_query": _rate(sum(r["prompt_tokens"] for r in known), nk),
        "completion_tokens_per_query": _rate(sum(r["completion_tokens"] for r in known), nk),
        "usage_unknown": n - nk,
        "billed_tokens": sum(r["_billed"] for r in rows),
        "hallucination_rate": _rate(hall, n),
        "parse_failure_rate": _rate(fail, n),
        "hallucination": dict(zip(("ci_low", "ci_high"), wilson(hall, n))),
        "parse_failure": dict(zip(("ci_low", "ci_high"), wilson(fail, n))),
        "by": {},
    }
    for key, _ in BREAKDOWNS:
        groups: dict[str, list[dict]] = {}
        for r in rows:
            groups.setdefault(str(r[key]), []).append(r)
        out["by"][key] = {g: _acc(groups[g]) for g in sorted(groups)}
    if manifest is not None:
        out["confusion"] = _confusion(rows, manifest)
    return out


RunKey = tuple  # (model/method label, run_id or None)


def _value(v: Any) -> str:
    return json.dumps(v) if not isinstance(v, str) else v


def label_runs(keys: Sequence[RunKey], configs: dict[str, dict[str, Any]]) -> dict[RunKey, str]:
    """A label per run: ``model/method``, and for runs that share it, the configuration entries
    that tell them apart (``qwen/single (max_image_tokens=200)``; ``run <id>`` when their
    configurations are not known). ``configs``: configuration by ``run_id``."""
    from .records import flatten_config

    by_label: dict[str, list[RunKey]] = {}
    for key in keys:
        by_label.setdefault(key[0], []).append(key)
    out: dict[RunKey, str] = {}
    for label, group in by_label.items():
        if len(group) == 1:
            out[group[0]] = label
            continue
        flat = {k: flatten_config(configs.get(k[1] or "", {})) for k in group}
        entries = sorted({e for f in flat.values() for e in f})
        differ = [e for e in entries if len({json.dumps(f.get(e), sort_keys=True) for f in flat.values()}) > 1]
        for k in group:
            shown = [f"{e.rsplit('.', 1)[-1]}={_value(flat[k].get(e))}" for e in differ if e in flat[k]]
            suffix = ", ".join(shown) if shown and (k[1] in configs) else f"run {k[1] or 'without manifest'}"
            out[k] = f"{label} ({suffix})"
        if len(set(out[k] for k in group)) < len(group):  # still ambiguous: name the runs
            for k in group:
                out[k] = f"{out[k]} [{k[1] or 'no manifest'}]"
    return out


def differences(configs: dict[str, dict[str, Any]], run_ids: Sequence[str | None]) -> dict[str | None, dict[str, Any]]:
    """Per run, the configuration entries whose values are not the same in every run."""
    from .records import flatten_config

    flat = {rid: flatten_config(configs.get(rid or "", {})) for rid in run_ids}
    entries = sorted({e for f in flat.values() for e in f})
    differ = [e for e in entries if len({json.dumps(f.get(e), sort_keys=True) for f in flat.values()}) > 1]
    return {rid: {e: flat[rid].get(e) for e in differ} for rid in run_ids}


def _confusion(rows: list[dict], manifest: dict[str, Item]) -> dict[str, Any]:
    """Counts of (true position, chosen position); a row per true position, a column per chosen."""
    known = [r for r in rows if r["id"] in manifest and manifest[r["id"]].colours]
    k = max((manifest[r["id"]].k for r in known), default=0)
    matrix = [[0] * k for _ in range(k)]
    unanswered = [0] * k
    missing = len(rows) - len(known)
    for r in known:
        item = manifest[r["id"]]
        colours = list(item.colours)
        truth = item.truth_position
        best = r.get("best")
        if best in colours:
            matrix[truth][colours.index(best)] += 1
        else:
            unanswered[truth] += 1
    return {"k": k, "matrix": matrix, "unanswered": unanswered, "not_in_dataset": missing}


# ------------------------------------------------------------------ plots


def new_figure(width: float, height: float) -> Any:
    """A matplotlib Figure on an Agg canvas (no display), at the report's dpi."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Any, path: Path) -> None:
    """Writes a figure as PNG without a timestamp or software tag, so reruns are byte-equal."""
    fig.savefig(path, format="png", dpi=DPI, metadata=_PNG_META)


def _grouped_bars(ax: Any, groups: list[str], labels: list[str], value: Any, err: Any | None = None) -> None:
    """Bars per group (x) and label (side by side); value(label, group) -> float or None."""
    nl = max(len(labels), 1)
    width = 0.8 / nl
    for j, lab in enumerate(labels):
        xs, ys, lo, hi = [], [], [], []
        for i, g in enumerate(groups):
            v = value(lab, g)
            if v is None:
                continue
            xs.append(i - 0.4 + width * (j + 0.5))
            ys.append(v)
            if err is not None:
                a, b = err(lab, g)
                lo.append(max(0.0, v - a))  # an end a rounding error beyond its point: no bar
                hi.append(max(0.0, b - v))
        kw = {"yerr": [lo, hi], "capsize": 3} if err is not None and xs else {}
        ax.bar(xs, ys, width=width, label=lab, color=f"C{j % 10}", **kw)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels(
        groups,
        rotation=30 if max((len(g) for g in groups), default=0) > 12 else 0,
        ha="right" if max((len(g) for g in groups), default=0) > 12 else "center",
    )


def _plot_accuracy(figs: dict[str, Any], key: str, title: str, path: Path) -> None:
    labels = list(figs)
    groups = sorted({g for f in figs.values() for g in f["by"][key]})
    fig = new_figure(max(5.0, 1.2 + 0.9 * len(groups) * max(1, len(labels)) * 0.6), 4.0)
    ax = fig.add_subplot()
    _grouped_bars(
        ax,
        groups,
        labels,
        lambda lab, g: figs[lab]["by"][key][g]["accuracy"] if g in figs[lab]["by"][key] else None,
        lambda lab, g: (figs[lab]["by"][key][g]["ci_low"], figs[lab]["by"][key][g]["ci_high"]),
    )
    chance = _pooled_chance(figs)
    if chance is not None:
        ax.axhline(chance, color="0.3", linestyle="--", linewidth=1, label=f"chance {chance:.2f}")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("accuracy (Wilson 95 %)")
    ax.set_title(f"accuracy by {title}")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    save_figure(fig, path)


def _pooled_chance(figs: dict[str, Any]) -> float | None:
    n = sum(f["overall"]["n"] for f in figs.values())
    if not n:
        return None
    return sum(f["overall"]["chance"] * f["overall"]["n"] for f in figs.values() if f["overall"]["n"]) / n


def _plot_tokens(figs: dict[str, Any], path: Path) -> None:
    labels = list(figs)
    fig = new_figure(max(4.0, 1.5 + 0.8 * len(labels)), 4.0)
    ax = fig.add_subplot()
    xs = list(range(len(labels)))
    prompt = [figs[lab]["prompt_tokens_per_query"] or 0.0 for lab in labels]
    comp = [figs[lab]["completion_tokens_per_query"] or 0.0 for lab in labels]
    ax.bar(xs, prompt, color="C0", label="prompt")
    ax.bar(xs, comp, bottom=prompt, color="C1", label="completion")
    ax.set_xticks(xs)
    ax.set_xticklabels(labels, rotation=30, ha="right")
    ax.set_ylabel("tokens per query (mean)")
    ax.set_title("tokens per query")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_failures(figs: dict[str, Any], path: Path) -> None:
    labels = list(figs)
    groups = ["hallucination", "parse_failure"]
    fig = new_figure(max(4.5, 2.0 + 0.6 * len(labels)), 4.0)
    ax = fig.add_subplot()
    _grouped_bars(
        ax,
        groups,
        labels,
        lambda lab, g: figs[lab][f"{g}_rate"],
        lambda lab, g: (figs[lab][g]["ci_low"], figs[lab][g]["ci_high"]),
    )
    ax.set_xticklabels(["hallucination", "parse failure"])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate (Wilson 95 %)")
    ax.set_title("hallucination and parse-failure rates")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_confusion(figs: dict[str, Any], path: Path) -> None:
    labels = [lab for lab in figs if figs[lab].get("confusion", {}).get("k")]
    fig = new_figure(3.2 * len(labels) + 0.5, 3.6)
    for j, lab in enumerate(labels):
        c = figs[lab]["confusion"]
        ax = fig.add_subplot(1, len(labels), j + 1)
        ax.imshow(c["matrix"], cmap="Blues", vmin=0, interpolation="nearest")
        k = c["k"]
        peak = max((v for row in c["matrix"] for v in row), default=0)
        for t in range(k):
            for s in range(k):
                v = c["matrix"][t][s]
                if v:
                    ax.text(
                        s, t, str(v), ha="center", va="center", fontsize=7, color="white" if v > peak / 2 else "black"
                    )
        ax.set_xticks(range(k))
        ax.set_yticks(range(k))
        ax.set_xlabel("chosen position")
        ax.set_ylabel("true position")
        ax.set_title(lab, fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


# ------------------------------------------------------------------ writing


def _fmt(a: dict) -> str:
    if a["accuracy"] is None:
        return f"– (n={a['n']})"
    return f"{a['accuracy']:.3f} [{a['ci_low']:.3f}, {a['ci_high']:.3f}] (n={a['n']})"


def _num(v: float | None, spec: str) -> str:
    return "–" if v is None else format(v, spec)


def _markdown(
    figs: dict[str, Any], runs: Sequence[Path], dataset: Path | None, plots: dict[str, str], unselected: int = 0
) -> str:
    labels = list(figs)
    left_out = (
        f" {unselected} records of items outside their run's last `vlmplan eval` selection are left out, "
        "as that run's summary leaves them."
        if unselected
        else ""
    )
    lines = [
        "# vlmplan evaluation report",
        "",
        "Runs: " + ", ".join(f"`{p}`" for p in runs) + "." + left_out,
        f"Dataset: `{dataset}`." if dataset else "Dataset: not given (scene from problem_id; no confusion view).",
        "Accuracy with Wilson 95 % intervals (items independent) and a bootstrap 95 % interval over image "
        "sets (items of one set are not); chance = mean 1/k over the items. Items that ended in error "
        "(a failed request) are not graded.",
        "",
        "## Overview",
        "",
        "| run | items | accuracy [Wilson 95 %] | bootstrap 95 % (sets) | chance | errors | tokens/query "
        "| billed tokens | hallucination | parse failure |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for lab in labels:
        f = figs[lab]
        o = f["overall"]
        boot = f"[{o['bootstrap_low']:.3f}, {o['bootstrap_high']:.3f}] ({f['image_sets']} sets)" if o["n"] else "–"
        lines.append(
            f"| {lab} | {o['n']} | {_fmt(o)} | {boot} | {_num(o['chance'], '.3f')} | {f['errors']} | "
            f"{_num(f['tokens_per_query'], '.1f')} | {f['billed_tokens']} | {_num(f['hallucination_rate'], '.3f')} | "
            f"{_num(f['parse_failure_rate'], '.3f')} |"
        )
    differing = [lab for lab in labels if figs[lab].get("differs")]
    if differing:
        lines += ["", "## What differs between the runs", ""]
        for lab in differing:
            d = figs[lab]["differs"]
            lines.append(f"- {lab}: " + ", ".join(f"`{k}` = {_value(v)}" for k, v in d.items()))
    for key, title in BREAKDOWNS:
        groups = sorted({g for f in figs.values() for g in f["by"][key]})
        lines += [
            "",
            f"## Accuracy by {title}",
            "",
            "| run | " + " | ".join(groups) + " |",
            "|---|" + "---|" * len(groups),
        ]
        for lab in labels:
            cells = [_fmt(figs[lab]["by"][key][g]) if g in figs[lab]["by"][key] else "–" for g in groups]
            lines.append(f"| {lab} | " + " | ".join(cells) + " |")
        if key in plots:
            lines += ["", f"![accuracy by {title}]({plots[key]})"]
    lines += [
        "",
        "## Tokens and failures",
        "",
        f"![tokens per query]({plots['tokens']})",
        "",
        f"![failure rates]({plots['failures']})",
    ]
    if "confusion" in plots:
        lines += ["", "## Chosen vs true colour position", ""]
        for lab in labels:
            c = figs[lab].get("confusion")
            if c and c["k"]:
                lines.append(
                    f"- {lab}: unanswered per true position {c['unanswered']}"
                    + (f", {c['not_in_dataset']} records not matched to the dataset" if c["not_in_dataset"] else "")
                )
        lines += ["", f"![confusion]({plots['confusion']})"]
    return "\n".join(lines) + "\n"


def _csv_rows(figs: dict[str, Any]) -> Iterable[list]:
    yield [
        "run",
        "model",
        "method",
        "breakdown",
        "group",
        "n",
        "correct",
        "accuracy",
        "ci_low",
        "ci_high",
        "chance",
        "bootstrap_low",
        "bootstrap_high",
    ]

    def num(v: float | None) -> str:
        return "" if v is None else f"{v:.6f}"

    for lab, f in figs.items():
        entries = [("overall", "all", f["overall"])] + [
            (key, g, a) for key, _ in BREAKDOWNS for g, a in f["by"][key].items()
        ]
        for key, g, a in entries:
            yield [
                lab,
                f["model"],
                f["method"],
                key,
                g,
                a["n"],
                a["correct"],
                num(a["accuracy"]),
                num(a["ci_low"]),
                num(a["ci_high"]),
                num(a["chance"]),
                num(a["bootstrap_low"]),
                num(a["bootstrap_high"]),
            ]


def report(runs: Sequence[str | Path], out_dir: str | Path, dataset: str | Path | None = None) -> Path:
    """Writes report.md, report.json, report.csv and PNG plots for the runs into ``out_dir``;
    returns the path of report.md."""
    if not runs:
        raise SettingsError("report needs at least one records file")
    paths = [Path(p) for p in runs]
    manifest: dict[str, Item] | None = None
    if dataset is not None:
        from .dataset import Dataset

        manifest = {item.id: item for item in Dataset(dataset)}
        if not manifest:
            raise DatasetError(f"dataset {dataset} has no items")
    configs: dict[str, dict[str, Any]] = {}
    by_run: dict[RunKey, list[dict]] = {}
    errors: dict[RunKey, int] = {}
    first: dict[RunKey, EvalRecord] = {}
    seen: set[tuple[RunKey, str]] = set()
    duplicates = regraded = unselected = 0
    for p in paths:
        found, records = read_eval_run(p)
        for rid, m in found.items():
            configs.setdefault(rid, m.config)
        # the items each run's last eval selected, as its summary counts them
        chosen = selected(found, records)
        unselected += len(records) - len(chosen)
        for rec in chosen:
            key: RunKey = (rec.label, rec.run_id)
            if (key, rec.id) in seen:
                duplicates += 1
                continue
            seen.add((key, rec.id))
            first.setdefault(key, rec)
            by_run.setdefault(key, [])
            if not rec.answered:
                errors[key] = errors.get(key, 0) + 1
                continue
            item = manifest.get(rec.id) if manifest is not None else None
            if item is not None:
                # a human annotation may have corrected the truth after the run: grade against it
                graded = rec.regraded(item.truth_colour)
                regraded += graded is not rec
                rec = graded
            by_run[key].append(
                dict(
                    rec.to_record(),
                    scene=_scene_of(rec, manifest),
                    _k=_k_of(rec, manifest),
                    _set=rec.set_key,
                    _billed=rec.billed_tokens,
                    usage_known=rec.usage_known,
                )
            )
    labels = label_runs(list(by_run), configs)
    diffs = differences(configs, [k[1] for k in by_run]) if len(by_run) > 1 else {}
    figs: dict[str, Any] = {}
    for key, rows in by_run.items():
        rec = first[key]
        f = _run_figures(rows, manifest, rec.model, rec.method, rec.scorer, errors.get(key, 0))
        f["run_id"] = key[1]
        f["config"] = configs.get(key[1] or "")
        f["differs"] = diffs.get(key[1], {}) if key[1] in configs else {}
        figs[labels[key]] = f

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plots: dict[str, str] = {}
    for key_, title in BREAKDOWNS:
        plots[key_] = f"accuracy_{key_}.png"
        _plot_accuracy(figs, key_, title, out / plots[key_])
    plots["tokens"] = "tokens.png"
    _plot_tokens(figs, out / plots["tokens"])
    plots["failures"] = "failures.png"
    _plot_failures(figs, out / plots["failures"])
    if manifest is not None and any(f.get("confusion", {}).get("k") for f in figs.values()):
        plots["confusion"] = "confusion.png"
        _plot_confusion(figs, out / plots["confusion"])

    summary = {
        "runs": [str(p) for p in paths],
        "dataset": str(dataset) if dataset is not None else None,
        "labels": list(figs),
        "duplicates_skipped": duplicates,
        "unselected": unselected,
        "regraded": regraded,
        "errors": sum(errors.values()),
        "plots": plots,
        "results": figs,
    }
    (out / "report.json").write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n")
    with open(out / "report.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(_csv_rows(figs))
    md = out / "report.md"
    md.write_text(_markdown(figs, paths, Path(dataset) if dataset is not None else None, plots, unselected))
    return md


def plot_sweep(points: Sequence[dict], path: Path) -> None:
    """Accuracy (Wilson 95 %) against the prompt tokens used per query, one point per image-token
    budget of a sweep (``points``: budget, accuracy, ci_low, ci_high, prompt_tokens). A point
    without accuracy (every item ended in error) is left out; intervals at 0 or 1 are fine."""
    fig = new_figure(6.0, 4.0)
    ax = fig.add_subplot(111)
    pts = [p for p in points if p.get("accuracy") is not None]
    xs = [p["prompt_tokens"] if p["prompt_tokens"] > 0 else p["budget"] for p in pts]
    ys = [p["accuracy"] for p in pts]
    # an interval end may sit a rounding error beyond its point: no negative error bars
    err = [
        [max(0.0, y - p["ci_low"]) for y, p in zip(ys, pts)],
        [max(0.0, p["ci_high"] - y) for y, p in zip(ys, pts)],
    ]
    if pts:
        ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3)
    for x, y, p in zip(xs, ys, pts):
        ax.annotate(f"{p['budget']}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel("prompt tokens per query (image budget labelled)")
    ax.set_ylabel("accuracy")
    ax.set_ylim(0, 1)
    ax.set_title("accuracy vs image-token budget")
    save_figure(fig, path)
