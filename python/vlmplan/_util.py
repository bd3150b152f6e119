"""Small helpers shared across modules."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - no C library to flush
        pass


@contextlib.contextmanager
def quiet_output(*fds: int) -> Iterator[None]:
    """Silence C-level writes to the given file descriptors (default: stdout) for the block —
    PyBullet's build banner on import (stderr), Bullet's URDF importer warnings (stdout). Python
    exceptions still propagate. A no-op where the descriptors cannot be redirected."""
    fds = fds or (1,)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(fd) for fd in fds]
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            for fd in fds:
                os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                _flush_c_stdio()  # C stdio buffers (a pipe is fully buffered): drop them here
                for fd, copy in zip(fds, saved):
                    os.dup2(copy, fd)
    finally:
        for copy in saved:
            os.close(copy)


def read_json_file(path, what: str, error: type[Exception]):
    """Parses a JSON file; a missing/unreadable file or bad JSON raises ``error`` with a message
    naming ``what`` ("scene file"), the path and, for bad JSON, the line."""
    import json
    from pathlib import Path

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise error(f"cannot read {what} {p}: {e.strerror}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise error(f"{what} {p} is not valid JSON (line {e.lineno}: {e.msg})") from None
