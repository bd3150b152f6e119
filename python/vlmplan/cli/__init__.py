"""The ``vlmplan`` command: one subcommand per pipeline stage, each in its own module.

=================  ==================================================  ====================
command            what it does                                        module
=================  ==================================================  ====================
plan               plan n candidates, cluster, render every layout     :mod:`.plan`
select             ``plan`` and choose the path an instruction wants   :mod:`.plan`
problems           list the built-in problems                          :mod:`.plan`
dataset build      build (or resume) a dataset                         :mod:`.dataset`
eval               run a scorer or VLM over a dataset                  :mod:`.evaluate`
report             tables and plots comparing eval runs                :mod:`.report`
export-sft         a dataset as fine-tuning samples                    :mod:`.report`
serve              browse and annotate a dataset in a web viewer       :mod:`.serve`
=================  ==================================================  ====================

Every command turns bad input into one line on stderr (``vlmplan: error: ...``) and exit status 2
— a :class:`~vlmplan.errors.VlmplanError`, an argument argparse rejects, an output that cannot be
written; Ctrl-C exits with 130. Nothing a user types ends in a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from ..errors import VlmplanError


class ArgumentParser(argparse.ArgumentParser):
    """argparse, with its errors as one line naming the command's ``--help``."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"vlmplan: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    from . import dataset, evaluate, plan, report, serve

    parser = ArgumentParser(prog="vlmplan", description="Robot motion planning with language preferences.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    for module in (plan, dataset, evaluate, report, serve):
        module.add_commands(sub)
    return parser


class _ReaderGone:
    """Standard output that stops writing once its reader has gone (``vlmplan plan | head -3``):
    the command goes on and writes every output file, as it would with the output read."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self.gone = False

    def write(self, text: str) -> int:
        if not self.gone:
            try:
                return int(self._stream.write(text))
            except BrokenPipeError:
                self._drop()
        return len(text)

    def flush(self) -> None:
        if not self.gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._drop()

    def _drop(self) -> None:
        self.gone = True
        try:  # nothing more reaches the closed pipe, not even the interpreter's flush at exit
            devnull = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(devnull, self._stream.fileno())
            finally:
                os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def main(argv: Sequence[str] | None = None) -> int:
    """Runs one command; returns its exit status (0 success, 2 bad input, 130 interrupted)."""
    stdout = sys.stdout
    if not isinstance(stdout, _ReaderGone):
        sys.stdout = _ReaderGone(stdout)
    try:
        return _main(argv)
    finally:
        sys.stdout = stdout


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # argparse: --help (0) or a rejected argument (2), already printed
        return e.code if isinstance(e.code, int) else 2
    try:
        return int(args.func(args))
    except VlmplanError as e:
        print(f"vlmplan: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # an output that cannot be written, a disk that is full
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        print(f"vlmplan: error: cannot write or read{where}: {e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vlmplan: interrupted", file=sys.stderr)
        return 130


__all__ = ["main", "build_parser", "ArgumentParser"]
