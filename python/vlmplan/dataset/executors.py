"""Where a build's tasks run: a process pool (the default), in this process (``serial``), or Ray
(``ray``); and the build's progress bar.

Every executor gives the same results: tasks are pure functions of their arguments, and the build
selects items in stream order whatever the completion order.

Ray: with an address (``ray_address``, else the ``RAY_ADDRESS`` environment variable: ``host:port``
of a cluster's head, ``auto``, or a ``ray://`` client address) the build connects to that cluster
as it is — no resource arguments, which Ray refuses when joining a cluster — and uses all its CPUs
(``workers`` then only caps the tasks in flight when given); without one it starts a local Ray
instance of ``workers`` CPUs bound to 127.0.0.1, without the dashboard, and stops it at the end.
Each Ray task asks for one CPU and reports the node it ran on (``build_stats.json``'s
``ray_nodes``). An address that cannot be reached is one :class:`~vlmplan.errors.ClusterError`.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from collections.abc import Callable
from typing import Any

from ..errors import ClusterError, SettingsError
from .tasks import init_worker

#: Seconds to wait for a Ray head's port before giving up on an address.
RAY_CONNECT_TIMEOUT_S = 5.0


def _on_ray(fn: Callable, *args: Any) -> Any:
    """A task as a Ray worker runs it: its result, and the id of the node that ran it."""
    import ray

    res = fn(*args)
    res["node"] = ray.get_runtime_context().get_node_id()
    return res


def _check_reachable(address: str) -> None:
    """A :class:`ClusterError` unless ``host:port`` accepts a TCP connection (``auto`` and
    ``ray://`` addresses are left to Ray)."""
    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise ClusterError(f"Ray address {address!r} is not host:port (e.g. 127.0.0.1:6379), 'auto' or ray://host:port")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=RAY_CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        raise ClusterError(
            f"cannot reach the Ray cluster at {address}: {e.strerror or e}; start one with `ray start --head` "
            "or check --ray-address / RAY_ADDRESS"
        ) from None


#: The executors :func:`vlmplan.dataset.build` knows.
EXECUTORS = ("process", "serial", "ray")


class _Done:
    def __init__(self, fn: Callable, args: tuple) -> None:
        self._value = fn(*args)

    def result(self) -> Any:
        return self._value


class Executor:
    """submit(fn, *args) → handle; wait(handles) → (done handles, pending); result(handle)."""

    def __init__(
        self, kind: str, workers: int, *, ray_address: str | None = None, explicit_workers: int | None = None
    ) -> None:
        self.kind, self.workers = kind, workers
        self._ray_started = False
        self._ray_connected = False
        if kind == "process":
            import concurrent.futures as cf
            import multiprocessing as mp

            self._cf = cf
            self._pool = cf.ProcessPoolExecutor(
                max_workers=workers,
                mp_context=mp.get_context("spawn"),
                initializer=init_worker,
                initargs=(os.getpid(),),
            )
        elif kind == "ray":
            try:
                import ray
            except ImportError:
                raise SettingsError("executor 'ray' needs Ray: pip install 'vlmplan[ray]'") from None
            self._ray = ray
            address = ray_address or os.environ.get("RAY_ADDRESS") or None
            if not ray.is_initialized():
                if address:
                    _check_reachable(address)
                    try:
                        ray.init(address=address, log_to_driver=False, configure_logging=False)
                    except Exception as e:  # Ray's own errors: ConnectionError, RuntimeError, ValueError
                        raise ClusterError(
                            f"cannot connect to the Ray cluster at {address}: {_first_line(e)}"
                        ) from None
                    self._ray_connected = True
                else:
                    try:
                        ray.init(
                            num_cpus=workers,
                            include_dashboard=False,
                            log_to_driver=False,
                            configure_logging=False,
                            _node_ip_address="127.0.0.1",
                        )
                    except Exception as e:
                        raise ClusterError(f"cannot start a local Ray instance: {_first_line(e)}") from None
                    self._ray_started = True
            if address or not self._ray_started:  # a cluster: as many tasks in flight as its CPUs
                cpus = int(ray.cluster_resources().get("CPU", 0)) or workers
                self.workers = explicit_workers or cpus
            self._remote = ray.remote(num_cpus=1)(_on_ray)
        elif kind == "serial":
            init_worker()
        else:
            raise SettingsError(f"unknown executor '{kind}'; use one of {', '.join(EXECUTORS)}")

    def submit(self, fn: Callable, *args: Any) -> Any:
        if self.kind == "process":
            return self._pool.submit(fn, *args)
        if self.kind == "ray":
            return self._remote.remote(fn, *args)
        return _Done(fn, args)

    def wait(self, handles: list) -> tuple[list, list]:
        if self.kind == "process":
            finished, waiting = self._cf.wait(handles, return_when=self._cf.FIRST_COMPLETED)
            return [h for h in handles if h in finished], [h for h in handles if h in waiting]
        if self.kind == "ray":
            done, pending = self._ray.wait(handles, num_returns=1)
            return list(done), list(pending)
        return list(handles), []

    def result(self, h: Any) -> Any:
        if self.kind == "ray":
            return self._ray.get(h)
        return h.result()

    def close(self, cancel: bool = False, pending: list | None = None) -> None:
        if self.kind == "process":
            self._pool.shutdown(wait=True, cancel_futures=cancel)
        elif self.kind == "ray":
            for h in pending or ():  # a failed build stops its tasks on the cluster
                try:
                    self._ray.cancel(h, force=True)
                except Exception:
                    pass
            if self._ray_started or self._ray_connected:  # disconnect (a cluster keeps running)
                self._ray.shutdown()


def _first_line(e: BaseException) -> str:
    lines = [line for line in str(e).strip().splitlines() if line.strip()]
    return lines[0] if lines else type(e).__name__


class Progress:
    """Items written out of the quotas' total, with the rate and the time left (tqdm's bar when
    tqdm is installed, else one line rewritten in place), and the problems planned so far."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.n, self.enabled, self._bar = total, 0, enabled, None
        self._planned = 0
        self._t0 = time.perf_counter()
        if enabled:
            try:
                from tqdm import tqdm

                self._bar = tqdm(total=total, unit="item", desc="dataset", file=sys.stderr, smoothing=0.1)
            except ImportError:
                pass

    def planned(self, n: int) -> None:
        self._planned = n
        if self._bar is not None:
            self._bar.set_postfix_str(f"{n} problems planned", refresh=False)
        self._line()

    def update(self, n: int) -> None:
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
        self._line()

    def _line(self) -> None:
        if self._bar is not None or not self.enabled:
            return
        spent = time.perf_counter() - self._t0
        eta = f"{spent * (self.total - self.n) / self.n:.0f} s left" if self.n else "time left unknown"
        print(
            f"\rdataset: {self.n}/{self.total} items, {self._planned} problems planned, {spent:.0f} s, {eta}  ",
            end="",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        elif self.enabled:
            print(file=sys.stderr)
