"""``vlmplan serve DIR``: browse a dataset and its eval runs in a local web viewer."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..viewer import make_server


def port_number(text: str) -> int:
    """An argparse type: a TCP port, 0..65535 (0 picks a free one)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0..65535, got {v}")
    return v


def cmd_serve(args: argparse.Namespace) -> int:
    server = make_server(args.dataset, args.runs or (), args.annotations, args.host, args.port, args.verbose)
    d = server.data
    if not server.loopback:
        print(
            f"vlmplan serve: warning: serving on {args.host}; anyone who can reach it can read the dataset "
            "and write annotations (there is no login)",
            file=sys.stderr,
        )
    print(
        f"vlmplan serve: {server.url}  ({len(d.items)} items, {len(d.runs)} run{'s' * (len(d.runs) != 1)}; "
        "annotations -> "
        f"{d.annotations_path}; Ctrl-C to stop)",
        flush=True,
    )
    if args.open:
        import webbrowser

        webbrowser.open(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("vlmplan serve: stopped", file=sys.stderr)
    finally:
        server.server_close()
    return 0


def add_commands(sub: Any) -> None:
    p = sub.add_parser("serve", help="browse a dataset and its eval runs in a local web viewer; record annotations")
    p.add_argument("dataset", metavar="DIR", help="a directory written by `vlmplan dataset build`")
    p.add_argument(
        "--runs", nargs="+", metavar="RUN", help="eval records files (also found by themselves in DIR and DIR/runs)"
    )
    p.add_argument(
        "--annotations",
        help="annotations file to write (.jsonl or .csv; default: the one the dataset builder imports for DIR)",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, this machine only)")
    p.add_argument("--port", type=port_number, default=8000, help="port (default 8000; 0 picks a free one)")
    p.add_argument("--open", action="store_true", help="open the viewer in the default web browser")
    p.add_argument("--verbose", action="store_true", help="log every request")
    p.set_defaults(func=cmd_serve)
