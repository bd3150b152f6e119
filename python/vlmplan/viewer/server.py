"""The viewer's HTTP server: routes, the Host/Origin rules, static files of the dataset."""

from __future__ import annotations

import errno
import json
import mimetypes
import sys
import traceback
from collections.abc import Sequence
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, quote, unquote, urlsplit

from ..errors import ViewerError
from .data import FILTER_KEYS, PAGE_SIZE, ViewerData, run_summary
from .pages import error_page, page_index, page_item, page_runs, query_string

#: Largest accepted form body (bytes).
MAX_BODY = 64 * 1024
#: Names of this machine on the loopback interface.
LOOPBACK_NAMES = {"127.0.0.1", "localhost", "::1"}


def _split_host(netloc: str, default_port: int) -> tuple[str, int] | None:
    """``("host", port)`` of a Host header or URL netloc, lower-cased, brackets of IPv6 removed."""
    try:
        parts = urlsplit("//" + netloc.strip())
        return (parts.hostname or "").lower(), parts.port or default_port
    except ValueError:
        return None


# ------------------------------------------------------------------ HTTP


class _Handler(BaseHTTPRequestHandler):
    server: ViewerServer
    timeout = 30  # a stalled client frees its thread
    server_version = "vlmplan-viewer"

    def log_message(self, fmt: str, *args: Any) -> None:  # quiet unless asked
        if self.server.verbose:
            super().log_message(fmt, *args)

    # -- helpers
    def _send(
        self, status: int, body: bytes, ctype: str = "text/html; charset=utf-8", headers: dict[str, str] | None = None
    ) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("X-Frame-Options", "DENY")  # no framing: a framed form would carry our Origin
        self.send_header("Content-Security-Policy", "frame-ancestors 'none'")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, obj: Any, status: int = 200) -> None:
        self._send(status, json.dumps(obj, ensure_ascii=False).encode(), "application/json")

    def _host_ok(self) -> bool:
        """Bound to loopback, the Host must name loopback and our port (no DNS rebinding); bound
        to another address, the user chose to be reachable by any name."""
        if not self.server.loopback:
            return True
        host = _split_host(self.headers.get("Host") or "", 80)
        return host is not None and host[0] in LOOPBACK_NAMES and host[1] == self.server.server_address[1]

    def _origin_ok(self) -> bool:
        """A form post must come from a page of this server: Origin (sent by browsers on POST)
        equal to the Host the request was sent to."""
        origin = self.headers.get("Origin")
        if origin is None:
            return True  # not a browser (curl, scripts)
        parts = urlsplit(origin)
        if parts.scheme not in ("http", "https"):
            return False  # "null" (sandboxed frames, file://) and other schemes
        default = 443 if parts.scheme == "https" else 80
        return _split_host(parts.netloc, default) == _split_host(self.headers.get("Host") or "", 80)

    def _filters(self, query: str) -> dict[str, str]:
        q = parse_qs(query, keep_blank_values=False)
        return {k: v[-1] for k, v in q.items() if k in FILTER_KEYS or k in ("page", "saved")}

    def _guard(self, fn: Any) -> None:
        try:
            if not self._host_ok():
                self._send(
                    HTTPStatus.FORBIDDEN,
                    error_page(403, f"unexpected Host header; open the viewer at {self.server.url}"),
                )
                return
            self.server.data.refresh()
            fn()
        except ViewerError as e:
            self._send(HTTPStatus.BAD_REQUEST, error_page(400, str(e)))
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as e:  # noqa: BLE001 - a page must not kill the server; say what broke
            traceback.print_exc(file=sys.stderr)
            self._send(HTTPStatus.INTERNAL_SERVER_ERROR, error_page(500, f"internal error: {type(e).__name__}: {e}"))

    # -- routes
    def do_HEAD(self) -> None:
        self.do_GET()

    def do_GET(self) -> None:
        self._guard(self._get)

    def do_POST(self) -> None:
        self._guard(self._post)

    def _get(self) -> None:
        url = urlsplit(self.path)
        path, f = unquote(url.path), self._filters(url.query)
        data = self.server.data
        if path == "/":
            self._send(200, page_index(data, f, self.server.page_size))
        elif path.startswith("/item/"):
            item_id = path[len("/item/") :]
            if item_id not in data.by_id:
                self._send(HTTPStatus.NOT_FOUND, error_page(404, f"no item '{item_id}' in this dataset"))
                return
            self._send(200, page_item(data, item_id, f, saved=f.get("saved") == "1"))
        elif path == "/runs":
            self._send(200, page_runs(data))
        elif path.startswith("/files/"):
            self._file(path[len("/files/") :])
        elif path == "/api/items":
            items = data.filter(f)
            runs = data.selected_runs(f)
            self._json(
                {
                    "total": len(items),
                    "items": [
                        {
                            **{
                                k: getattr(it, k)
                                for k in (
                                    "id",
                                    "problem_id",
                                    "scene",
                                    "task",
                                    "preference_type",
                                    "instruction",
                                    "truth_colour",
                                    "colours",
                                )
                            },
                            "answers": {
                                r.label: {"best": r.records[it.id].best, "correct": r.records[it.id].correct}
                                for r in runs
                                if it.id in r.records
                            },
                        }
                        for it in items
                    ],
                }
            )
        elif path == "/api/runs":
            self._json([run_summary(data, r) for r in data.runs.values()])
        elif path == "/api/annotations":
            self._json(
                {"path": str(data.annotations_path), "error": data.annotation_error, "annotations": data.annotations}
            )
        elif path == "/favicon.ico":
            self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
        else:
            self._send(HTTPStatus.NOT_FOUND, error_page(404, f"no page {path}"))

    def _file(self, rel: str) -> None:
        root = self.server.data.root
        try:
            target = (root / rel).resolve()
            found = target.is_relative_to(root) and target.is_file()
        except (ValueError, OSError):  # a NUL byte, a name too long
            found = False
        if not found:
            self._send(HTTPStatus.NOT_FOUND, error_page(404, f"no file {rel} in the dataset"))
            return
        body = target.read_bytes()
        ctype = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        self._send(200, body, ctype, {"Cache-Control": "max-age=60"})

    def _post(self) -> None:
        if urlsplit(self.path).path != "/annotate":
            self._send(HTTPStatus.NOT_FOUND, error_page(404, f"no form at {self.path}"))
            return
        if not self._origin_ok():
            self._send(
                HTTPStatus.FORBIDDEN, error_page(403, "annotations are only accepted from the viewer's own pages")
            )
            return
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            length = -1
        if length < 0 or length > MAX_BODY:
            self._send(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, error_page(413, f"form body must be 0..{MAX_BODY} bytes"))
            return
        form = {k: v[-1] for k, v in parse_qs(self.rfile.read(length).decode("utf-8", "replace")).items()}
        data = self.server.data
        item_id = form.get("item_id", "")
        back = query_string(self._filters(form.get("back", "")))  # only our filters, re-encoded: no header injection
        if item_id not in data.by_id:
            raise ViewerError(f"no item '{item_id}' in this dataset")
        try:
            data.save_annotation(
                item_id, form.get("colour", ""), form.get("instruction", ""), form.get("annotator", "")
            )
        except ViewerError as e:
            f = self._filters(back)
            self._send(HTTPStatus.BAD_REQUEST, page_item(data, item_id, f, error=str(e)))
            return
        location = f"/item/{quote(item_id)}?{back + '&' if back else ''}saved=1"
        self._send(HTTPStatus.SEE_OTHER, b"", headers={"Location": location})


class ViewerServer(ThreadingHTTPServer):
    """The viewer's HTTP server (threads per request; ``serve_forever`` / ``shutdown``)."""

    daemon_threads = True

    def __init__(
        self,
        data: ViewerData,
        host: str = "127.0.0.1",
        port: int = 8000,
        verbose: bool = False,
        page_size: int = PAGE_SIZE,
    ) -> None:
        import ipaddress
        import socket

        self.data = data
        self.verbose = verbose
        self.page_size = max(1, int(page_size))
        if ":" in host:
            self.address_family = socket.AF_INET6
        try:
            self.loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
        except ValueError:
            self.loopback = False
        try:
            super().__init__((host, port), _Handler)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                raise ViewerError(
                    f"port {port} on {host} is in use; pass another --port (0 picks a free one)"
                ) from None
            raise ViewerError(f"cannot serve on {host}:{port}: {e.strerror or e}") from None
        p = self.server_address[1]
        self.url = f"http://{host if ':' not in host else f'[{host}]'}:{p}/"


def make_server(
    dataset_dir: str | Path,
    runs: Sequence[str | Path] = (),
    annotations: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8000,
    verbose: bool = False,
    page_size: int = PAGE_SIZE,
) -> ViewerServer:
    """A viewer server for ``dataset_dir`` (not yet serving: call ``serve_forever()``, e.g. in a thread)."""
    return ViewerServer(ViewerData(dataset_dir, runs, annotations), host, port, verbose, page_size)
