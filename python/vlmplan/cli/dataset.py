"""``vlmplan dataset build``: build (or resume building) a dataset."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..dataset import EXECUTORS, build, read_manifest, stored_config
from ._common import positive_int


def cmd_build(args: argparse.Namespace) -> int:
    config = args.config
    if config is None:  # re-running a built directory (e.g. to import annotations): its own config
        config = stored_config(args.out)
    manifest = build(config, args.out, executor=args.executor, workers=args.workers, progress=not args.no_progress)
    stats = json.loads((manifest.parent / "build_stats.json").read_text())
    print(f"wrote {manifest} ({len(read_manifest(manifest))} items) in {stats['wall_seconds']:.1f} s")
    return 0


def cmd_audit(args: argparse.Namespace) -> int:
    from ..dataset.audit import audit

    dest = audit(args.dataset, args.out, sample=args.sample, seed=args.seed)
    summary = json.loads((dest / "audit.json").read_text())
    print(f"audited {summary['items']} items: {summary['flagged']} flagged {summary['flags'] or ''}")
    for task, b in summary["balance"].items():
        print(f"  {task}: true colour positions {b['counts']} ({'balanced' if b['ok'] else 'NOT balanced'})")
    for task, reasons in summary["rejections"].items():
        top = ", ".join(f"{k} {v}" for k, v in list(reasons.items())[:6])
        print(f"  {task}: preferences rejected by the build: {top}{', ...' if len(reasons) > 6 else ''}")
    print(f"wrote {dest / 'audit.jsonl'}, {dest / 'audit.json'} and {dest / 'contact_sheet.html'}")
    return 0 if summary["flagged"] == 0 and all(b["ok"] for b in summary["balance"].values()) else 1


def add_commands(sub: Any) -> None:
    p = sub.add_parser("dataset", help="build the evaluation dataset (problems, images, instructions)")
    dsub = p.add_subparsers(dest="dataset_command", required=True, parser_class=type(p))
    b = dsub.add_parser("build", help="build (or resume building) a dataset from a config")
    b.add_argument(
        "--config",
        default=None,
        help="dataset config JSON (default: the config --out was built from, else the built-in 558-item config)",
    )
    b.add_argument("--out", required=True, help="output directory (re-run to resume)")
    b.add_argument("--executor", choices=EXECUTORS, default="process")
    b.add_argument("--workers", type=positive_int, default=None, help="parallel workers (default: all cores)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_build)
    a = dsub.add_parser("audit", help="re-check every item of a built dataset; write a contact sheet to review")
    a.add_argument("dataset", metavar="DIR", help="a directory written by `vlmplan dataset build`")
    a.add_argument("--out", default=None, help="where to write (default DIR/audit)")
    a.add_argument("--sample", type=positive_int, default=40, help="items on the contact sheet (default 40)")
    a.add_argument("--seed", type=int, default=0, help="seed of the contact sheet's sample")
    a.set_defaults(func=cmd_audit)
