"""The viewer's HTML pages: the item list, an item, the runs; all built from :mod:`.data`."""

from __future__ import annotations

import html
import json
import math
from collections.abc import Sequence
from typing import Any
from urllib.parse import quote, urlencode

from ..records import EvalRecord
from .data import FILTER_KEYS, MAX_ANNOTATOR, OUTCOMES, PAGE_SIZE, ViewerData, field_of, run_summary


def _fmt(v: Any, spec: str) -> str:
    """A number formatted with ``spec``; anything else (a null from a hand-made file) as text."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return format(v, spec)
    return "" if v is None else _e(v)


CSS = """
body{font-family:system-ui,sans-serif;margin:0;color:#222;background:#fafafa}
header{background:#263238;color:#fff;padding:8px 16px;display:flex;gap:20px;align-items:baseline}
header a{color:#fff;text-decoration:none}header h1{font-size:18px;margin:0}
main{padding:12px 16px}table{border-collapse:collapse;background:#fff}
td,th{border:1px solid #ddd;padding:4px 6px;vertical-align:top;font-size:14px}th{background:#eceff1;text-align:left}
.sw{display:inline-block;width:12px;height:12px;border:1px solid #555;border-radius:2px;vertical-align:middle;
margin-right:3px}
.ok{color:#1b7f2a;font-weight:bold}.bad{color:#b71c1c;font-weight:bold}.muted{color:#888}
form.filters{display:flex;flex-wrap:wrap;gap:8px;align-items:end;margin-bottom:10px}
form.filters label{display:flex;flex-direction:column;font-size:12px}
.banner{padding:8px 12px;margin:8px 0;border-radius:4px}.saved{background:#e8f5e9;border:1px solid #81c784}
.error{background:#ffebee;border:1px solid #e57373}.imgs img{max-width:100%;border:1px solid #ccc;margin:2px}
.multi{display:flex;flex-wrap:wrap;gap:6px}.multi figure{margin:0}.multi figcaption{font-size:12px}
pre{white-space:pre-wrap;background:#f5f5f5;padding:6px;margin:4px 0;font-size:12px}
.pager a,.pager span{margin-right:8px}
.row{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}.row>div{flex:1 1 480px}
.row figure{margin:0;flex:1 1 420px;max-width:660px}.row figcaption{font-size:12px;color:#555}
"""


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _swatch(colour: Any) -> str:
    if not colour:
        return '<span class="muted">none</span>'
    from ..render.palette import PALETTE

    colour = colour if isinstance(colour, str) else json.dumps(colour)
    rgb = dict(PALETTE).get(colour)
    fill = f"rgb{tuple(rgb)}" if rgb else "transparent"
    return f'<span class="sw" style="background:{fill}"></span>{_e(colour)}'


def _pct(a: dict) -> str:
    if not a["n"]:
        return '<span class="muted">–</span>'
    return (
        f'{a["accuracy"]:.1%} <span class="muted">[{a["ci_low"]:.0%}, {a["ci_high"]:.0%}]</span> '
        f'<span class="muted">({a["correct"]}/{a["n"]})</span>'
    )


def _page(title: str, body: str) -> bytes:
    return (
        f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>{_e(title)} · vlmplan</title>'
        f'<style>{CSS}</style></head><body><header><h1><a href="/">vlmplan viewer</a></h1>'
        f'<a href="/">items</a><a href="/runs">runs</a></header><main>{body}</main></body></html>'
    ).encode()


def _file_url(rel: str | None) -> str:
    return "/files/" + quote(rel) if rel else ""


def _select(name: str, label: str, options: Sequence[str], current: str, all_label: str = "all") -> str:
    opts = [f'<option value=""{" selected" if not current else ""}>{_e(all_label)}</option>']
    opts += [f'<option value="{_e(o)}"{" selected" if o == current else ""}>{_e(o)}</option>' for o in options]
    return (
        f'<label>{_e(label)}<select name="{name}" id="f-{name}" onchange="this.form.submit()">'
        f"{''.join(opts)}</select></label>"
    )


def _filters_form(data: ViewerData, f: dict[str, str]) -> str:
    parts = [
        _select("task", "task", sorted({field_of(i, "task") for i in data.items}), f.get("task", "")),
        _select(
            "type", "preference type", sorted({field_of(i, "preference_type") for i in data.items}), f.get("type", "")
        ),
        _select("scene", "scene", data.scenes(), f.get("scene", "")),
        _select("source", "source", sorted({field_of(i, "source") for i in data.items}), f.get("source", "")),
        _select("run", "run", list(data.runs), f.get("run", ""), "all runs"),
        _select("method", "method", data.methods(), f.get("method", ""), "all methods"),
        _select("outcome", "outcome (any selected run)", list(OUTCOMES), f.get("outcome", ""), "any"),
        f'<label>instruction contains<input name="q" id="f-q" value="{_e(f.get("q", ""))}"></label>',
        '<button type="submit" id="apply">filter</button> <a href="/">clear</a>',
    ]
    return f'<form class="filters" method="get" action="/">{"".join(parts)}</form>'


def query_string(f: dict[str, str], **extra: Any) -> str:
    d = {k: v for k, v in f.items() if v and k in FILTER_KEYS}
    d.update({k: v for k, v in extra.items() if v not in (None, "")})
    return urlencode(d)


def _flags(data: ViewerData, item_id: str) -> str:
    """The item's audit flags (``vlmplan dataset audit``) as a marker after its instruction."""
    flags = data.flags.get(item_id)
    return f' <span class="bad audit-flag" title="audit: {_e(", ".join(flags))}">⚑</span>' if flags else ""


def _answer_cell(rec: EvalRecord | None) -> str:
    if rec is None:
        return '<td class="muted">–</td>'
    if rec.error is not None:
        return f'<td class="answer" data-correct="0"><span class="bad" title="{_e(rec.error.describe())}">E</span></td>'
    mark = '<span class="ok">✓</span>' if rec.correct else '<span class="bad">✗</span>'
    if rec.record_truth not in (None, rec.truth_colour):
        mark += '<span class="muted" title="re-graded against the corrected truth">*</span>'
    flags = (" <span class='bad' title='hallucinated colour'>H</span>" if rec.hallucination else "") + (
        " <span class='bad' title='parse failure'>?</span>" if rec.parse_failure else ""
    )
    return f'<td class="answer" data-correct="{int(rec.correct)}">{mark} {_swatch(rec.best)}{flags}</td>'


def page_index(data: ViewerData, f: dict[str, str], page_size: int = PAGE_SIZE) -> bytes:
    items = data.filter(f)
    runs = data.selected_runs(f)
    try:
        page = max(1, int(f.get("page") or 1))
    except ValueError:
        page = 1
    pages = max(1, math.ceil(len(items) / page_size))
    page = min(page, pages)
    shown = items[(page - 1) * page_size : page * page_size]
    body = [_filters_form(data, f)]
    if data.annotation_error:
        body.append(f'<div class="banner error">annotations file: {_e(data.annotation_error)}</div>')
    body.append(f'<p id="count"><b>{len(items)}</b> of {len(data.items)} items match.</p>')
    if runs:
        acc_rows = "".join(
            f'<tr><td>{_e(r.label)}</td><td class="acc">{_pct(run_summary(data, r, items)["overall"])}</td></tr>'
            for r in runs
        )
        body.append(
            f'<table id="run-accuracy"><tr><th>run</th><th>accuracy on these items</th></tr>{acc_rows}</table><br>'
        )
    head = "".join(f"<th>{_e(r.label)}</th>" for r in runs)
    rows = []
    for it in shown:
        thumb = it.images.single or it.images.single_top or ""
        img = f'<img src="{_file_url(thumb)}" width="160" loading="lazy" alt="">' if thumb else ""
        link = f"/item/{quote(it.id)}?{query_string(f)}"
        rows.append(
            f'<tr class="item" data-id="{_e(it.id)}"><td><a href="{link}">{img}</a></td>'
            f'<td><a href="{link}">{_e(it.id)}</a><br><span class="muted">{_e(it.scene)}</span></td>'
            f"<td>{_e(it.task)}<br>{_e(it.preference_type)}"
            f"{'<br><b>human</b>' if it.source == 'human' else ''}</td>"
            f"<td>{_e(it.instruction)}{_flags(data, it.id)}</td><td>{_swatch(it.truth_colour)}</td>"
            + "".join(_answer_cell(r.records.get(it.id)) for r in runs)
            + "</tr>"
        )
    body.append(
        f'<table id="items"><tr><th></th><th>item</th><th>type</th><th>instruction</th><th>truth</th>{head}</tr>'
        f"{''.join(rows)}</table>"
    )
    if pages > 1:
        links = [
            f'<a href="/?{query_string(f, page=p)}">{p}</a>' if p != page else f"<span>[{p}]</span>"
            for p in range(1, pages + 1)
        ]
        body.append(f'<p class="pager">page {"".join(links)}</p>')
    return _page("items", "".join(body))


def page_item(
    data: ViewerData, item_id: str, f: dict[str, str], saved: bool = False, error: str | None = None
) -> bytes:
    it = data.by_id[item_id]
    items = data.filter(f)
    ids = [i.id for i in items]
    nav = [f'<a href="/?{query_string(f)}">← list</a>']
    if item_id in ids:
        k = ids.index(item_id)
        if k > 0:
            nav.append(f'<a id="prev" href="/item/{quote(ids[k - 1])}?{query_string(f)}">previous</a>')
        if k + 1 < len(ids):
            nav.append(f'<a id="next" href="/item/{quote(ids[k + 1])}?{query_string(f)}">next</a>')
    body = [f'<p>{" · ".join(nav)}</p><h2 id="title">{_e(it.id)}</h2>']
    if saved:
        if data.annotations_path.resolve() == data.builder_annotations:
            how = f"Run <code>vlmplan dataset build --out {_e(data.root)}</code> to merge it into the manifest."
        else:
            how = (
                f"The builder imports {_e(data.builder_annotations)} for this dataset, not this file: set the "
                f'config\'s <code>"annotations"</code> to it and run <code>vlmplan dataset build --config '
                f"CONFIG --out {_e(data.root)}</code>."
            )
        body.append(
            f'<div class="banner saved" id="saved">Annotation saved to {_e(data.annotations_path)}. {how}</div>'
        )
    if error:
        body.append(f'<div class="banner error" id="error">{_e(error)}</div>')
    if data.annotation_error:
        body.append(f'<div class="banner error">annotations file: {_e(data.annotation_error)}</div>')
    if data.flags.get(item_id):
        body.append(
            f'<div class="banner error" id="audit-flags">the audit flags this item: '
            f"{_e(', '.join(data.flags[item_id]))} (see {_e(data.root / 'audit' / 'audit.jsonl')})</div>"
        )
    margin = it.margin
    info = (
        f'<table><tr><th>instruction</th><td id="instruction">{_e(it.instruction)}</td></tr>'
        f'<tr><th>truth</th><td id="truth">{_swatch(it.truth_colour)} (position {it.truth_position}, '
        f"source {_e(it.source)})</td></tr>"
        f"<tr><th>preference</th><td>{_e(it.preference)} ({_e(it.preference_type)})"
        f"{'' if margin is None else ', margin ' + _fmt(margin, '.3g')}</td></tr>"
        f"<tr><th>problem</th><td>{_e(it.problem_id)} · {_e(it.task)} · scene {_e(it.scene)}</td></tr></table>"
    )
    cand_rows = []
    scores = it.scores
    for pos, (c, cand) in enumerate(zip(it.colours, it.candidates)):
        sc = _fmt(scores[pos], ".3g") if pos < len(scores) else ""
        cand_rows.append(
            f"<tr><td>{pos}</td><td>{_swatch(c)}</td><td>{sc}</td><td>{_e(cand.planner)} / "
            f"{_e(cand.cost)}</td><td>{_fmt(cand.length, '.2f')}</td>"
            f"<td>{_fmt(cand.cluster_size, 'd')}</td></tr>"
        )
    cands = (
        '<h3>Shown candidates</h3><table id="candidates"><tr><th>#</th><th>colour</th><th>geometric score</th>'
        f"<th>planner / cost</th><th>length</th><th>cluster size</th></tr>{''.join(cand_rows)}</table>"
    )
    imgs = it.images
    top = "".join(
        f'<figure><figcaption>{lay}</figcaption><img id="img-{lay}" src="{_file_url(file)}" alt="{lay}"></figure>'
        for lay, file in (("single", imgs.single), ("single_top", imgs.single_top))
        if file
    )
    body.append(f'<div class="row imgs">{top}</div>')
    gallery = []
    if imgs.multi:
        figs = "".join(
            f'<figure><img src="{_file_url(p)}" class="multi-img" alt="multi {j}">'
            f"<figcaption>{_swatch(it.colours[j] if j < len(it.colours) else '')}</figcaption></figure>"
            for j, p in enumerate(imgs.multi)
        )
        gallery.append(f'<h3>multi</h3><div class="multi">{figs}</div>')
    if imgs.gallery:
        gallery.append(f'<h3>gallery</h3><img id="img-gallery" src="{_file_url(imgs.gallery)}" alt="gallery">')
    answers = []
    for r in data.runs.values():
        rec = r.records.get(item_id)
        if rec is None:
            answers.append(f'<tr><td>{_e(r.label)}</td><td colspan="4" class="muted">not answered</td></tr>')
            continue
        sc_txt = ", ".join(f"{_e(c)} {_fmt(v, 'g')}" for c, v in rec.scores.items())
        flags = []
        if rec.hallucination:
            flags.append("hallucinated colour")
        if rec.parse_failure:
            flags.append("parse failure")
        if rec.record_truth not in (None, rec.truth_colour):
            flags.append(f"re-graded: the run was graded against {_e(rec.record_truth)}")
        if rec.error is not None:
            flags.append(f"no answer, the request failed: {_e(rec.error.describe())}")
        answers.append(
            f'<tr class="run-answer" data-run="{_e(r.label)}"><td>{_e(r.label)}</td>{_answer_cell(rec)}'
            f"<td>{sc_txt}</td><td>{_fmt(rec.prompt_tokens, 'g')} + {_fmt(rec.completion_tokens, 'g')}"
            f"{'<br>' + ', '.join(flags) if flags else ''}</td>"
            f"<td><details><summary>answer text</summary><pre>{_e(rec.answer)}</pre></details></td></tr>"
        )
    answers_html = ""
    if answers:
        answers_html = (
            '<h3>Answers</h3><table id="answers"><tr><th>run</th><th>choice</th><th>scores</th>'
            f"<th>tokens (prompt + completion)</th><th>raw</th></tr>{''.join(answers)}</table>"
        )
    existing = data.annotations_of(it.problem_id)
    existing_html = ""
    if existing:
        rows = "".join(
            f"<tr><td>{_e(a.get('instruction'))}</td><td>{_swatch(str(a.get('colour')))}</td>"
            f"<td>{_e(a.get('annotator', ''))}</td><td>{_e(a.get('saved_at', ''))}</td></tr>"
            for a in existing
        )
        existing_html = (
            f'<h3>Human annotations of this problem</h3><table id="annotations"><tr><th>instruction</th>'
            f"<th>colour</th><th>annotator</th><th>saved</th></tr>{rows}</table>"
        )
    radios = "".join(
        f'<label style="margin-right:10px;white-space:nowrap"><input type="radio" name="colour" value="{_e(c)}" '
        f'id="colour-{_e(c)}" required>{_swatch(c)}</label>'
        for c in it.colours
    )
    form = (
        f'<h3>Record a human annotation</h3><form method="post" action="/annotate" id="annotate">'
        f'<input type="hidden" name="item_id" value="{_e(item_id)}">'
        f'<input type="hidden" name="back" value="{_e(query_string(f))}">'
        f"<p>Which path follows the instruction? {radios}</p>"
        f'<p><label>instruction<br><textarea name="instruction" id="ann-instruction" rows="2" cols="80" required>'
        f'{_e(it.instruction)}</textarea></label><br><span class="muted">keep it to correct this item\'s truth; '
        f"write another to add a new item for this problem</span></p>"
        f'<p><label>annotator <input name="annotator" id="ann-annotator" maxlength="{MAX_ANNOTATOR}"></label></p>'
        f'<button type="submit" id="save">save annotation</button> '
        f'<span class="muted">to {_e(data.annotations_path)}</span></form>'
    )
    body.append(f'<div class="row"><div>{info}{form}{existing_html}</div><div>{cands}{answers_html}</div></div>')
    body.append(f'<div class="imgs">{"".join(gallery)}</div>')
    return _page(it.id, "".join(body))


def page_runs(data: ViewerData) -> bytes:
    if not data.runs:
        return _page(
            "runs",
            f"<p>No eval runs found in {_e(data.root)} or {_e(data.root / 'runs')}. "
            "Write one with <code>vlmplan eval --dataset DIR --out DIR/runs/NAME.jsonl</code> "
            "or pass <code>--runs FILE</code>.</p>",
        )
    rows = []
    for r in data.runs.values():
        s = run_summary(data, r)
        by = lambda key: "<br>".join(f"{_e(g)}: {_pct(a)}" for g, a in s["by"][key].items())  # noqa: E731
        warn = []
        if s["unmatched"]:
            warn.append(f"{s['unmatched']} records name items not in this dataset")
        if s["skipped_lines"]:
            warn.append(f"{s['skipped_lines']} unreadable lines skipped")
        if s["errors"]:
            warn.append(
                f"{s['errors']} items ended in error (not graded; re-run `vlmplan eval` on the same --out "
                "to retry them)"
            )
        if s["regraded"]:
            warn.append(
                f"{s['regraded']} records re-graded against corrected truths (re-run `vlmplan eval` "
                "on the same --out to update the file)"
            )
        rows.append(
            f'<tr><td><a href="/?{urlencode({"run": r.label})}">{_e(r.label)}</a><br>'
            f'<span class="muted">{"<br>".join(_e(p) for p in r.files)}</span></td>'
            f"<td>{s['answered']} / {len(data.items)}</td><td>{_pct(s['overall'])}</td>"
            f"<td>{by('task')}</td><td>{by('preference_type')}</td>"
            f"<td>{s.get('tokens_per_query', 0):.0f}</td><td>{s.get('hallucination_rate', 0):.1%}</td>"
            f'<td>{s.get("parse_failure_rate", 0):.1%}</td><td class="bad">{"<br>".join(_e(w) for w in warn)}</td></tr>'
        )
    return _page(
        "runs",
        '<table id="runs"><tr><th>run</th><th>answered</th><th>accuracy</th><th>by task</th>'
        "<th>by preference type</th><th>tokens / query</th><th>hallucination</th><th>parse failure</th>"
        f"<th>warnings</th></tr>{''.join(rows)}</table>"
        '<p class="muted">For plots and the full breakdown run <code>vlmplan report RUN... --out DIR '
        "--dataset DATASET</code>.</p>",
    )


def error_page(status: int, message: str) -> bytes:
    return _page(
        str(status), f'<div class="banner error" id="error">{_e(message)}</div><p><a href="/">back to the list</a></p>'
    )
