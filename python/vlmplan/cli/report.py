"""``vlmplan report`` (tables and plots comparing eval runs) and ``vlmplan export-sft``."""

from __future__ import annotations

import argparse
from typing import Any

from ..export import export_sft
from ..report import report
from ._common import positive_int, writable_dir


def cmd_report(args: argparse.Namespace) -> int:
    writable_dir(args.out)
    print(f"wrote {report(args.runs, args.out, dataset=args.dataset)}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    writable_dir(args.out)
    sizes = export_sft(
        args.dataset,
        args.out,
        task=None if args.task == "all" else args.task,
        train=args.train,
        test=args.test,
        seed=args.seed,
        layout=args.layout,
    )
    print(f"exported {sizes['train']} train and {sizes['test']} test samples to {args.out} (llamafactory/ and trl/)")
    return 0


def add_commands(sub: Any) -> None:
    p = sub.add_parser("report", help="tables and plots comparing evaluation runs")
    p.add_argument("runs", nargs="+", metavar="RUN", help="records files written by `vlmplan eval` (JSONL)")
    p.add_argument("--out", required=True, help="directory for report.md, report.json, report.csv and plots")
    p.add_argument("--dataset", help="the dataset directory (scenes, colour counts, confusion view)")
    p.set_defaults(func=cmd_report)
    e = sub.add_parser("export-sft", help="export a built dataset for fine-tuning (LLaMA-Factory, TRL)")
    e.add_argument("--dataset", required=True)
    e.add_argument("--out", required=True)
    e.add_argument("--task", default="navigation", choices=["navigation", "manipulation", "all"])
    e.add_argument("--train", type=positive_int, default=98)
    e.add_argument("--test", type=positive_int, default=28)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--layout", default="single", choices=["single", "single_top", "gallery"])
    e.set_defaults(func=cmd_export)
