"""``vlmplan dataset build``: build (or resume building) a dataset."""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

from ..dataset import EXECUTORS, as_config, build, stored_config
from ..dataset.build import BUILD_STATS, WRITE_FROM
from ..dataset.storage import Storage
from ._common import positive_int


def cmd_build(args: argparse.Namespace) -> int:
    storage = Storage(args.out)  # an unknown URL protocol is one error line before anything runs
    config = args.config
    if config is None:  # re-running a built directory (e.g. to import annotations): its own config
        config = stored_config(args.out)
    if args.max_problems is not None:  # only a cap: a built directory resumes with it
        config = dataclasses.replace(as_config(config), max_problems=args.max_problems)
    executor = args.executor or ("ray" if args.ray_address else "process")
    manifest = build(
        config,
        storage,
        executor=executor,
        workers=args.workers,
        progress=not args.no_progress,
        ray_address=args.ray_address,
        write_from=args.write_from,
    )
    stats = storage.read_json(BUILD_STATS) or {}
    where = ""
    if stats.get("ray_nodes"):
        where = f" on {len(stats['ray_nodes'])} Ray node(s)"
    print(f"wrote {manifest} ({stats.get('items', '?')} items) in {stats.get('wall_seconds', 0.0):.1f} s{where}")
    return 0


def cmd_export_hub(args: argparse.Namespace) -> int:
    from ..hub import export_hub

    summary = export_hub(args.dataset, args.out, shard_items=args.shard_items, task=args.task, seed=args.seed)
    splits = ", ".join(f"{name} {n}" for name, n in summary["splits"].items())
    print(f"wrote {summary['shards']} parquet shard(s) ({splits} items) and README.md to {args.out}")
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
    b.add_argument(
        "--out",
        required=True,
        help="output directory or fsspec URL (s3://bucket/ds, gs://..., file:///mnt/shared/ds); re-run to resume",
    )
    b.add_argument(
        "--executor", choices=EXECUTORS, default=None, help="where tasks run (default: process; ray with --ray-address)"
    )
    b.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="parallel workers (default: all cores; on a Ray cluster: its CPUs)",
    )
    b.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="an existing Ray cluster (host:port, auto, ray://host:port; default: $RAY_ADDRESS, else a local instance)",
    )
    b.add_argument(
        "--write-from",
        choices=WRITE_FROM,
        default=None,
        help="who writes images and records: the workers (to --out) or the driver (from what the workers return); "
        "default: the driver for Ray on a local --out, else the workers",
    )
    b.add_argument(
        "--max-problems",
        type=positive_int,
        default=None,
        metavar="N",
        help="problems per task to try before giving up on the quotas (default: the config's, 2000); "
        "raising it resumes a build that stopped short",
    )
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_build)
    h = dsub.add_parser(
        "export-hub", help="a built dataset as Hugging Face parquet shards (images embedded) with a dataset card"
    )
    h.add_argument("dataset", metavar="DIR", help="a directory written by `vlmplan dataset build`")
    h.add_argument("out", metavar="OUT", help="a new directory for the shards and README.md (must not exist)")
    h.add_argument("--shard-items", type=positive_int, default=200, help="items per parquet shard (default 200)")
    h.add_argument("--task", choices=("navigation", "manipulation"), default=None, help="one task only (default both)")
    h.add_argument("--seed", type=int, default=0, help="seed of the train/test split (as export-sft)")
    h.set_defaults(func=cmd_export_hub)
    a = dsub.add_parser("audit", help="re-check every item of a built dataset; write a contact sheet to review")
    a.add_argument("dataset", metavar="DIR", help="a directory written by `vlmplan dataset build`")
    a.add_argument("--out", default=None, help="where to write (default DIR/audit)")
    a.add_argument("--sample", type=positive_int, default=40, help="items on the contact sheet (default 40)")
    a.add_argument("--seed", type=int, default=0, help="seed of the contact sheet's sample")
    a.set_defaults(func=cmd_audit)
