"""Small helpers shared across modules."""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Iterator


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
