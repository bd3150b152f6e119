"""Where a build's files go: a local directory, or any fsspec URL (``s3://bucket/ds``,
``gs://...``, ``memory://...``, ``file:///mnt/shared/ds``, ...).

:class:`Storage` is the one way the builder reads and writes its output: records, images, the
manifest, ``config.json`` and ``build_stats.json``, all named by their path relative to the
dataset root (``images/nav_0003/single.png``). A local directory is written as before: each file
atomically (a temporary file, fsync, ``os.replace``). Elsewhere each file is one ``pipe_file``
call — one PUT on an object store, which makes the whole object appear at once — so a killed
build leaves every record either whole or absent, and a restarted build (resume) reads the same
records on every storage.

A :class:`Storage` is picklable as its URL (:meth:`spec`), so a worker can open the same storage
(:func:`open_storage`) and write there itself when it can reach it (a shared file system, an
object store); otherwise workers return their files to the driver, which writes them (see
:mod:`vlmplan.dataset.executors`).
"""

from __future__ import annotations

import json
import os
import posixpath
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import StorageError

#: Protocols whose files live in one process's memory: only the driver can write there.
PROCESS_LOCAL = ("memory",)


def is_url(target: str | Path) -> bool:
    """Whether ``target`` names an fsspec URL (``proto://...``) rather than a local path."""
    return isinstance(target, str) and "://" in target


class Storage:
    """A dataset root: ``read_bytes``/``read_json``/``exists`` and atomic ``write_bytes``/
    ``write_json`` of paths relative to it (see the module docs)."""

    def __init__(self, target: str | Path) -> None:
        self.target = str(target)
        self.protocol = "file"
        self._fs: Any = None
        self._root = ""
        self.local: Path | None = None
        if not is_url(target):
            self.local = Path(target)
            return
        try:
            import fsspec
        except ImportError:
            raise StorageError(f"{target}: writing to a URL needs fsspec: pip install 'vlmplan[dataset]'") from None
        proto = self.target.split("://", 1)[0]
        try:
            fs, root = fsspec.core.url_to_fs(self.target)
        except ImportError as e:  # a known protocol whose package is missing (s3fs, gcsfs, ...)
            raise StorageError(f"{target}: {e} (pip install it to write there)") from None
        except ValueError as e:
            known = ", ".join(sorted(p for p in fsspec.available_protocols() if p.isalpha())[:12])
            raise StorageError(
                f"{target}: unknown storage protocol '{proto}' ({e}); use a local path or one of {known}, ..."
            ) from None
        except Exception as e:  # a filesystem that cannot be set up (credentials, options)
            raise StorageError(f"{target}: cannot open this storage: {_first_line(e)}") from None
        protocols = fs.protocol if isinstance(fs.protocol, (tuple, list)) else (fs.protocol,)
        self.protocol = str(protocols[0])
        from fsspec.implementations.local import LocalFileSystem

        if isinstance(fs, LocalFileSystem):  # file:// is a local directory
            self.local = Path(root)
            return
        self._fs, self._root = fs, root.rstrip("/")

    # ------------------------------------------------------------------ naming
    def spec(self) -> str:
        """What opens this storage again (in a worker): the local path or the URL."""
        return str(self.local) if self.local is not None else self.target

    @property
    def process_local(self) -> bool:
        """Whether only this process can reach the files (``memory://``)."""
        return self.local is None and self.protocol in PROCESS_LOCAL

    def __str__(self) -> str:
        return self.spec()

    def _full(self, rel: str) -> str:
        return posixpath.join(self._root, rel) if self._root else rel

    def path(self, rel: str) -> Path:
        """The local path of ``rel`` (local storage only)."""
        assert self.local is not None
        return self.local / rel

    # ------------------------------------------------------------------ reading
    def read_bytes(self, rel: str) -> bytes | None:
        """The file's bytes, or None when it is absent."""
        try:
            if self.local is not None:
                return (self.local / rel).read_bytes()
            return bytes(self._fs.cat_file(self._full(rel)))
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
            return None
        except OSError as e:
            raise StorageError(f"cannot read {self.spec()}/{rel}: {e.strerror or e}") from None

    def read_json(self, rel: str) -> Any | None:
        """A JSON file's content, or None when it is absent or torn (the caller redoes it)."""
        data = self.read_bytes(rel)
        if data is None:
            return None
        try:
            return json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None

    def exists(self, rel: str) -> bool:
        if self.local is not None:
            return (self.local / rel).exists()
        try:
            return bool(self._fs.exists(self._full(rel)))
        except OSError as e:
            raise StorageError(f"cannot reach {self.spec()}: {e.strerror or e}") from None

    def files(self, under: str = "") -> list[str]:
        """Every file below ``under``, as sorted relative paths (for tests and exports)."""
        if self.local is not None:
            base = self.local / under if under else self.local
            if not base.is_dir():
                return []
            return sorted(p.relative_to(self.local).as_posix() for p in base.rglob("*") if p.is_file())
        start = self._full(under) if under else self._root
        try:
            found = self._fs.find(start)
        except FileNotFoundError:
            return []
        prefix = self._root.lstrip("/") + "/" if self._root else ""
        names = (str(p).lstrip("/") for p in found)
        return sorted(n[len(prefix) :] for n in names if n.startswith(prefix))

    # ------------------------------------------------------------------ writing
    def check_writable(self) -> None:
        """Creates the root if needed and writes (then removes) a probe file, or a
        :class:`StorageError` saying why it cannot."""
        probe = f".write-test.{os.getpid()}"
        try:
            if self.local is not None:
                if self.local.exists() and not self.local.is_dir():
                    raise StorageError(f"the output {self.local} exists and is not a directory")
                self.local.mkdir(parents=True, exist_ok=True)
                (self.local / probe).write_text("")
                (self.local / probe).unlink()
                return
            self._fs.makedirs(self._root, exist_ok=True)
            self._fs.pipe_file(self._full(probe), b"")
            self._fs.rm_file(self._full(probe))
        except StorageError:
            raise
        except OSError as e:
            raise StorageError(f"cannot write to the output directory {self.spec()}: {e.strerror or e}") from None
        except Exception as e:  # a remote store's own error (credentials, bucket)
            raise StorageError(f"cannot write to the output {self.spec()}: {_first_line(e)}") from None

    def write_bytes(self, rel: str, data: bytes) -> None:
        """``data`` at ``rel``, atomically (see the module docs)."""
        if self.local is not None:
            path = self.local / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
            return
        full = self._full(rel)
        try:
            parent = posixpath.dirname(full)
            if parent:
                self._fs.makedirs(parent, exist_ok=True)
            self._fs.pipe_file(full, bytes(data))
        except OSError as e:
            raise StorageError(f"cannot write {self.spec()}/{rel}: {e.strerror or e}") from None

    def write_json(self, rel: str, data: Any) -> None:
        """``data`` as compact JSON at ``rel`` (atomically)."""
        self.write_bytes(rel, json.dumps(data, separators=(",", ":")).encode())

    def write_all(self, files: Iterable[tuple[str, bytes]]) -> None:
        """Several files in the order given (a record last, after the images it names)."""
        for rel, data in files:
            self.write_bytes(rel, data)


def open_storage(target: str | Path | Storage) -> Storage:
    """A :class:`Storage` for a local path, a URL, or a storage itself."""
    return target if isinstance(target, Storage) else Storage(target)


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__
