"""``vlmplan dataset audit DIR``: every item of a built dataset re-checked from what it stores, and
a contact sheet for a person to look at.

Per item (from the manifest, the image set's ``geometry.npz`` and the plan record), the checks:

- ``rule``: the preference's rule, re-run on the stored drawn trails, applies (is not moot) and
  picks the item's true colour by its margins (figures: margin, runner-up, reason);
- ``visible``: the true trail keeps the dataset's ``min_visible`` share of its dots on top in every
  single image, and its runner-up the rival share (figures: the shares);
- ``named``: every object the instruction names has its label drawn (its tag) and shows in every
  measured image (:data:`~vlmplan.dataset.showing.MIN_OBJECT_VISIBLE` of it, as the plan step
  measured on the render), and the goal is called by an object only when it is near it;
- ``text``: the instruction has no doubled punctuation or spaces and ends with one full stop;
- ``balance`` (dataset level): the true colour positions per task, max − min ≤ 1.

Written to ``DIR/audit/``: ``audit.jsonl`` (one line per item: id, checks with figures, flags),
``audit.json`` (counts of each flag, the positions, the build's rejection counts by reason from
``build_stats.json``) and ``contact_sheet.html`` (a seeded sample of items: image, instruction,
truth, figures and flags, for a human review). ``vlmplan serve`` shows an item's flags.
"""

from __future__ import annotations

import html
import json
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DatasetError
from ..preferences import GOAL_MARKER, GOAL_NEAR, Preference, context, goal_landmark, judge, parse
from ..records import Item
from .reader import Dataset
from .showing import MIN_OBJECT_VISIBLE, runners_up

AUDIT_DIR = "audit"
#: Items on the contact sheet.
SAMPLE = 40


@dataclass
class ItemAudit:
    """The checks of one item: ``checks[name] = {"ok": bool, ...figures}``; ``flags`` the names
    of the failed ones."""

    id: str
    checks: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def flags(self) -> list[str]:
        return [name for name, c in self.checks.items() if not c["ok"]]

    def to_record(self) -> dict[str, Any]:
        return {"id": self.id, "flags": self.flags, "checks": self.checks}


_DOUBLED = re.compile(r"\.\.|,,|\s\s|\s[.,]|,\.")


def _preference(item: Item) -> Preference | None:
    if not item.preference:
        return None
    m = re.fullmatch(r"(\w+)(?:\((.*)\))?", item.preference)
    if m is None:
        return None
    objs = tuple(o.strip() for o in m.group(2).split(",")) if m.group(2) else ()
    return Preference(m.group(1), objs)


def audit_item(ds: Dataset, item: Item, min_visible: dict[str, float]) -> ItemAudit:
    out = ItemAudit(item.id)
    problem = ds.problem(item)
    text = item.instruction
    out.checks["text"] = {
        "ok": not _DOUBLED.search(text) and text.endswith(".") and not text.endswith(".."),
        "instruction": text,
    }
    pref = _preference(item)
    if pref is not None:
        ctxs = [context(problem, c) for c in ds.candidates(item)]
        j = judge(pref, ctxs)
        out.checks["rule"] = {
            "ok": j.truth == item.truth_position and j.reason == "",
            "truth": item.truth_position,
            "rule_truth": j.truth,
            "margin": j.margin,
            "reason": j.reason,
            "values": [None if v is None else round(v, 4) for v in j.values],
        }
        # the visible shares of the truth and of its runner-up
        rivals = runners_up(j.values, item.truth_position)
        vis_ok, shares = True, {}
        for lay, vis in item.visibility.items():
            if len(vis) != item.k:
                continue
            shares[lay] = {
                "truth": round(vis[item.truth_position], 3),
                "runner_up": round(min(vis[i] for i in rivals), 3) if rivals else None,
            }
            vis_ok &= vis[item.truth_position] >= min_visible["truth"]
            vis_ok &= all(vis[i] >= min_visible["rival"] for i in rivals)
        out.checks["visible"] = {"ok": bool(vis_ok) and bool(shares), **shares}
        try:
            named = {o for p in parse(text, problem.scene) for o in p.objects}
        except Exception:  # noqa: BLE001 - an unreadable instruction fails the rule check already
            named = set()
        tagged = {problem.scene.object(t).label for t in item.tags} | set(item.tags)
        goal = goal_landmark(problem)
        near = dict(problem.goal_distances())
        goal_d = min((d for i, d in near.items() if problem.scene.object(i).label == goal), default=None)
        goal_ok = goal == GOAL_MARKER or (goal_d is not None and goal_d <= GOAL_NEAR[problem.task])
        seen_by = ds.plan(item.problem_key).objects_visible
        ids = {str(problem.scene.object(o).id) for o in named}
        unseen = sorted(
            f"{o} in {lay}" for lay, seen in seen_by.items() for o in ids if seen.get(o, 0.0) < MIN_OBJECT_VISIBLE
        )
        out.checks["named"] = {
            "ok": named <= tagged and goal_ok and (bool(seen_by) or not ids) and not unseen,
            "named": sorted(named),
            "untagged": sorted(named - tagged),
            "unseen": unseen if seen_by or not ids else ["not measured"],
            "goal": goal,
            "goal_distance": None if goal_d is None else round(goal_d, 3),
        }
    return out


def audit(dataset: str | Path, out: str | Path | None = None, *, sample: int = SAMPLE, seed: int = 0) -> Path:
    """Audits every item of a built dataset; returns the audit directory."""
    ds = Dataset(dataset)
    cfg = ds.config
    min_visible = dict(cfg.min_visible) if cfg is not None else {"truth": 0.7, "rival": 0.5}
    dest = Path(out) if out is not None else ds.root / AUDIT_DIR
    dest.mkdir(parents=True, exist_ok=True)
    audits = [audit_item(ds, it, min_visible) for it in ds]
    with open(dest / "audit.jsonl", "w") as fh:
        for a in audits:
            fh.write(json.dumps(a.to_record()) + "\n")
    positions: dict[str, list[int]] = {}
    for it in ds:
        counts = positions.setdefault(it.task, [0] * it.k)
        if it.truth_position < len(counts):
            counts[it.truth_position] += 1
    balance = {t: {"counts": c, "ok": max(c) - min(c) <= 1} for t, c in positions.items()}
    stats_path = ds.root / "build_stats.json"
    stats = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
    flagged = [a for a in audits if a.flags]
    summary = {
        "items": len(audits),
        "flagged": len(flagged),
        "flags": dict(Counter(f for a in audits for f in a.flags)),
        "balance": balance,
        "rejections": stats.get("rejections", {}),
        "min_visible": min_visible,
    }
    (dest / "audit.json").write_text(json.dumps(summary, indent=2) + "\n")
    rng = np.random.default_rng(seed)
    pick = sorted(rng.permutation(len(ds))[: min(sample, len(ds))].tolist())
    by_id = {a.id: a for a in audits}
    _contact_sheet(dest / "contact_sheet.html", ds, [ds.items[i] for i in pick], by_id, summary)
    return dest


def read_flags(dataset_dir: str | Path) -> dict[str, list[str]]:
    """The flags of each audited item of a dataset (empty when it has not been audited)."""
    p = Path(dataset_dir) / AUDIT_DIR / "audit.jsonl"
    if not p.is_file():
        return {}
    out = {}
    for line in p.read_text().splitlines():
        if line.strip():
            try:
                rec = json.loads(line)
                out[str(rec["id"])] = [str(f) for f in rec.get("flags", [])]
            except (json.JSONDecodeError, KeyError, TypeError):
                continue
    return out


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _contact_sheet(
    path: Path, ds: Dataset, items: Sequence[Item], audits: dict[str, ItemAudit], summary: dict[str, Any]
) -> None:
    rows = []
    for it in items:
        a = audits[it.id]
        img = it.images.single or it.images.single_top or ""
        rel = Path("..") / img if img else None
        figures = "<br>".join(
            f"<b>{_e(name)}</b>: " + _e(", ".join(f"{k} {v}" for k, v in c.items() if k not in ("ok", "values")))
            for name, c in a.checks.items()
        )
        flags = " ".join(f'<span class="flag">{_e(f)}</span>' for f in a.flags) or '<span class="ok">ok</span>'
        rows.append(
            f'<div class="item"><img src="{_e(rel.as_posix()) if rel else ""}" alt="{_e(it.id)}">'
            f'<div class="text"><h3>{_e(it.id)} · {_e(it.task)} · {_e(it.preference_type)}</h3>'
            f'<p class="instr">{_e(it.instruction)}</p><p>truth: <b>{_e(it.truth_colour)}</b> '
            f"(position {it.truth_position} of {', '.join(map(_e, it.colours))})</p><p>{flags}</p>"
            f'<p class="fig">{figures}</p></div></div>'
        )
    head = (
        f"<p>{summary['items']} items, {summary['flagged']} flagged ({_e(summary['flags'])}); "
        f"true positions {_e({t: b['counts'] for t, b in summary['balance'].items()})}. "
        f"This sheet: a seeded sample of {len(items)} items for a human review — does the true colour "
        "match the instruction, and can it be seen?</p>"
    )
    css = (
        "body{font-family:system-ui,sans-serif;margin:16px;background:#fafafa}.item{display:flex;gap:12px;"
        "background:#fff;border:1px solid #ddd;margin:8px 0;padding:8px}.item img{width:420px}"
        ".instr{font-size:18px}.flag{background:#ffcdd2;padding:1px 6px;border-radius:3px;margin-right:4px}"
        ".ok{color:#1b7f2a;font-weight:bold}.fig{font-size:12px;color:#444}"
    )
    path.write_text(
        f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>audit · {_e(ds.root.name)}'
        f"</title><style>{css}</style></head><body><h1>Audit of {_e(ds.root)}</h1>{head}"
        + "".join(rows)
        + "</body></html>"
    )


def check_audit(dataset: str | Path) -> dict[str, Any]:
    """The summary of a dataset's last audit (``DatasetError`` when there is none)."""
    p = Path(dataset) / AUDIT_DIR / "audit.json"
    if not p.is_file():
        raise DatasetError(f"{dataset} has not been audited; run `vlmplan dataset audit {dataset}`")
    return json.loads(p.read_text())
