"""Argument checks shared by the commands."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ..errors import SettingsError


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def non_negative_int(text: str) -> int:
    """An argparse type: an integer >= 0."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {v}")
    return v


def non_negative_float(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not (0 <= v < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return v


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return v


def int_list(text: str) -> list[int]:
    """An argparse type: ``200,400,800`` → [200, 400, 800] (positive integers)."""
    try:
        out = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected positive integers separated by commas, got {text!r}") from None
    if not out or any(v < 1 for v in out):
        raise argparse.ArgumentTypeError(f"expected positive integers separated by commas, got {text!r}")
    return out


def writable_dir(path: str | Path, what: str = "--out") -> Path:
    """``path`` as a directory this process can write into (created if missing), else a
    :class:`SettingsError` saying why."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SettingsError(f"{what} {p} exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SettingsError(f"cannot create {what} directory {p}: {e.strerror}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise SettingsError(f"cannot write into {what} directory {p}: permission denied")
    return p


def writable_file(path: str | Path, what: str = "--out") -> Path:
    """``path`` as a file this process can create or append to (its directory created)."""
    p = Path(path)
    if p.is_dir():
        raise SettingsError(f"{what} {p} is a directory; give a file name")
    writable_dir(p.parent if str(p.parent) else ".", f"the directory of {what}")
    if p.exists() and not os.access(p, os.W_OK):
        raise SettingsError(f"cannot write {what} file {p}: permission denied")
    return p
