"""Where a build's tasks run: a process pool (the default), in this process (``serial``), or Ray
(``ray``); and the build's progress bar.

Every executor gives the same results: tasks are pure functions of their arguments, and the build
selects items in stream order whatever the completion order.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

from ..errors import SettingsError
from .tasks import init_worker, plan_task, render_task

#: The executors :func:`vlmplan.dataset.build` knows.
EXECUTORS = ("process", "serial", "ray")


class _Done:
    def __init__(self, fn: Callable, args: tuple) -> None:
        self._value = fn(*args)

    def result(self) -> Any:
        return self._value


class Executor:
    """submit(fn, *args) → handle; wait(handles) → (done handles, pending); result(handle)."""

    def __init__(self, kind: str, workers: int) -> None:
        self.kind, self.workers = kind, workers
        self._ray_started = False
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
            if not ray.is_initialized():
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
                self._ray_started = True
            self._remote = {fn: ray.remote(num_cpus=1)(fn) for fn in (plan_task, render_task)}
        elif kind == "serial":
            init_worker()
        else:
            raise SettingsError(f"unknown executor '{kind}'; use one of {', '.join(EXECUTORS)}")

    def submit(self, fn: Callable, *args: Any) -> Any:
        if self.kind == "process":
            return self._pool.submit(fn, *args)
        if self.kind == "ray":
            return self._remote[fn].remote(*args)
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

    def close(self, cancel: bool = False) -> None:
        if self.kind == "process":
            self._pool.shutdown(wait=True, cancel_futures=cancel)
        elif self.kind == "ray" and self._ray_started:
            self._ray.shutdown()


class Progress:
    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.n, self.enabled, self._bar = total, 0, enabled, None
        if enabled:
            try:
                from tqdm import tqdm

                self._bar = tqdm(total=total, unit="item", desc="dataset", file=sys.stderr)
            except ImportError:
                pass

    def update(self, n: int) -> None:
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
        elif self.enabled:
            print(f"\rdataset: {self.n}/{self.total} items", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        elif self.enabled:
            print(file=sys.stderr)
