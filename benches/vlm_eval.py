"""``vlmplan eval`` end to end against a local OpenAI-compatible server with a fixed latency.

For every query method it runs the ``eval`` command (``vlmplan.cli.main``, in this process) over
a dataset (default: the default 558-item config, built into a temporary directory if ``--dataset``
is not given) against ``tests/vlm_server.py``'s server, started in a **subprocess** (its own
interpreter, so it shares no GIL with the client) that answers every chat request after exactly
``--latency`` seconds. Each run starts with an empty records file and an empty answer cache, so
every request goes to the server.

Printed per method (medians over ``--repeat`` runs):

* ``requests``: chat requests the server received; ``ideal s``: the least time ``--concurrency``
  slots need for them at that latency, ``max(ceil(requests / concurrency), steps) x latency``
  (``steps`` = 2 for ``context``, whose questions need their image set's description first);
* ``measured s``: wall time of the whole command (reading the dataset, the health check, preparing
  images, the requests, writing records, the summary); ``% of ideal`` = ideal / measured;
  ``requests only``: ideal / the server's span from the first request's arrival to the last answer;
* ``in flight``: the server's time-weighted mean and its maximum of requests in flight at once;
* ``client ms/query``: this process's CPU time over the command divided by the requests (the
  client's cost per query: images, JSON, HTTP, records; for ``geometry`` also building each image
  set's collision world for the trails' clearances);
* ``server ms/req``: the server process's CPU time per request (its capacity on one core is
  1000 / that: the server must not be the bottleneck).

A peer row (``client alone``) runs :meth:`AsyncVLMClient.complete_many` on the same server with
the same number of requests as ``single``, each carrying the same 640x480 image: what the HTTP
client reaches without the rest of ``eval``.

Targets (issue 12): >= 90 % of ideal at 64 in flight for every method, <= 2 ms client overhead
per query. The machine's other load is measured during each run (CPU used by other processes,
from psutil) and printed, since the figures mean little on a busy machine.

Usage::

    python benches/vlm_eval.py --dataset ds              # every method, 3 repeats
    python benches/vlm_eval.py --dataset ds --quick      # 1 repeat, 150 items
    python benches/vlm_eval.py --latency 0.5 --methods single,geometry --json out.json
    python benches/vlm_eval.py --dataset ds --tokens     # what one item sends per method (no server)
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))  # the test server

TARGET_FRACTION = 0.90
TARGET_OVERHEAD_MS = 2.0
ANSWER = "Red: 80/100\nBlue: 40/100\nScore: 80/100\nThe color with the highest score is red."
METHODS = ("single", "multi", "context", "gallery", "geometry")


# ------------------------------------------------------------------------------ the server process


def serve(latency: float) -> None:
    """The server subprocess: one line per command on stdin (``stats``, ``reset``), JSON out."""
    from vlm_server import Ok, VLMTestServer

    srv = VLMTestServer(latency=latency, record=False, default=Ok(ANSWER, prompt_tokens=700, completion_tokens=40))
    srv.start()
    print(json.dumps({"port": srv.port}), flush=True)
    for line in sys.stdin:
        cmd = line.strip()
        ru = resource.getrusage(resource.RUSAGE_SELF)
        if cmd == "stats":
            out = {
                "requests": srv.chat_count,
                "max_in_flight": srv.max_in_flight,
                "mean_in_flight": srv.mean_in_flight(),
                "span_s": srv.span(),
                "cpu_s": ru.ru_utime + ru.ru_stime,
            }
            print(json.dumps(out), flush=True)
        elif cmd == "reset":
            srv.reset_stats()
            print(json.dumps({"ok": True}), flush=True)
    srv.stop()


class Server:
    def __init__(self, latency: float) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--serve", str(latency)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self.port = self._read()["port"]
        self.base_url = f"http://127.0.0.1:{self.port}/v1"
        import psutil

        self.ps = psutil.Process(self.proc.pid)

    def _read(self) -> dict[str, Any]:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the benchmark server exited")
        return json.loads(line)

    def ask(self, cmd: str) -> dict[str, Any]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(10)


# ------------------------------------------------------------------------------ measuring


def machine_busy() -> float:
    import psutil

    t = psutil.cpu_times()
    return t.user + t.nice + t.system + getattr(t, "irq", 0.0) + getattr(t, "softirq", 0.0)


def run_method(server: Server, dataset: str, method: str, concurrency: int, limit: int | None) -> dict[str, Any]:
    from vlmplan.cli import main

    with tempfile.TemporaryDirectory(prefix="vlm_eval_") as tmp:
        out = Path(tmp) / f"{method}.jsonl"
        argv = [
            "eval",
            "--dataset",
            dataset,
            "--out",
            str(out),
            "--scorer",
            "openai",
            "--base-url",
            server.base_url,
            "--model",
            "test-vlm",
            "--method",
            method,
            "--concurrency",
            str(concurrency),
            "--api-key-env",
            "",
            "--no-progress",
        ]
        if limit is not None:
            argv += ["--limit", str(limit)]
        server.ask("reset")
        s0 = server.ask("stats")
        busy0, cpu0, wall0 = machine_busy(), time.process_time(), time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            status = main(argv)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        busy = machine_busy() - busy0
        s1 = server.ask("stats")
        if status != 0:
            raise RuntimeError(f"vlmplan eval --method {method} exited {status}")
        n_records = sum(1 for _ in out.open()) - 1
    server_cpu = s1["cpu_s"] - s0["cpu_s"]
    return {
        "wall_s": wall,
        "client_cpu_s": cpu,
        "server_cpu_s": server_cpu,
        "other_cpu_s": max(0.0, busy - cpu - server_cpu),
        "requests": s1["requests"],
        "records": n_records,
        "max_in_flight": s1["max_in_flight"],
        "mean_in_flight": s1["mean_in_flight"],
        "span_s": s1["span_s"],
    }


def client_alone(server: Server, n: int, concurrency: int, image: bytes) -> dict[str, Any]:
    from vlmplan.vlm.client import AsyncVLMClient, ClientConfig, Query

    async def go() -> float:
        cfg = ClientConfig(base_url=server.base_url, model="test-vlm", concurrency=concurrency, api_key_env="")
        async with AsyncVLMClient(cfg) as client:
            t0 = time.perf_counter()
            res = await client.complete_many([Query(f"q {i}", images=[image]) for i in range(n)])
            dt = time.perf_counter() - t0
        bad = [r for r in res if not hasattr(r, "text")]
        if bad:
            raise RuntimeError(f"client alone: {bad[0]}")
        return dt

    server.ask("reset")
    s0 = server.ask("stats")
    cpu0 = time.process_time()
    wall = asyncio.run(go())
    cpu = time.process_time() - cpu0
    s1 = server.ask("stats")
    return {
        "wall_s": wall,
        "client_cpu_s": cpu,
        "server_cpu_s": s1["cpu_s"] - s0["cpu_s"],
        "other_cpu_s": 0.0,
        "requests": s1["requests"],
        "records": 0,
        "max_in_flight": s1["max_in_flight"],
        "mean_in_flight": s1["mean_in_flight"],
        "span_s": s1["span_s"],
    }


def ideal_s(requests: int, concurrency: int, latency: float, steps: int) -> float:
    return max(math.ceil(requests / concurrency), steps) * latency


def summarise(name: str, runs: list[dict[str, Any]], concurrency: int, latency: float) -> dict[str, Any]:
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    steps = 2 if name == "context" else 1
    ideal = ideal_s(int(med["requests"]), concurrency, latency, steps)
    fractions = [ideal_s(r["requests"], concurrency, latency, steps) / r["wall_s"] for r in runs]
    return {
        "method": name,
        "runs": runs,
        "requests": int(med["requests"]),
        "ideal_s": ideal,
        "wall_s": med["wall_s"],
        "fraction": statistics.median(fractions),
        "fraction_range": (min(fractions), max(fractions)),
        "request_phase_fraction": statistics.median(
            ideal_s(r["requests"], concurrency, latency, steps) / r["span_s"] for r in runs
        ),
        "ideal_rps": med["requests"] / ideal,
        "measured_rps": med["requests"] / med["wall_s"],
        "client_ms_per_query": 1e3 * med["client_cpu_s"] / max(med["requests"], 1),
        "server_ms_per_request": 1e3 * med["server_cpu_s"] / max(med["requests"], 1),
        "mean_in_flight": med["mean_in_flight"],
        "max_in_flight": int(med["max_in_flight"]),
        "other_cpu_cores": med["other_cpu_s"] / med["wall_s"],
    }


def token_table(dataset: str) -> None:
    """Per method, what one item sends, computed from the dataset's own images and prompts: requests,
    images, image tokens (exact: Qwen2.5-VL at the server's default max_pixels, and GPT-4o high
    detail), prompt characters, and an estimate of the prompt tokens (image tokens + 2 per image for
    Qwen's vision start/end + characters / 4; the chat template adds a few tokens more)."""
    import io

    from PIL import Image

    from vlmplan.dataset import Dataset
    from vlmplan.evaluate.run import _Sets, _View
    from vlmplan.vlm.methods import method_steps
    from vlmplan.vlm.scorer import SERVER_MAX_PIXELS, VLMScorer
    from vlmplan.vlm.tokens import image_tokens

    ds = Dataset(dataset)
    sets = _Sets(ds)
    print(f"\n# what one item sends, per method ({len(ds)} items of {dataset}; no server)\n")
    print(
        "| method | requests / item | images / request | image tokens / request, Qwen2.5-VL | "
        "same, GPT-4o | prompt characters / request | ≈ prompt tokens / item (Qwen) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for method in METHODS:
        scorer = VLMScorer(None, method)
        n_req = n_img = chars = 0
        qwen = gpt = 0.0
        for item in ds.items:
            view = _View(sets, item)
            images, features = scorer.queries(view, item.instruction)
            steps = method_steps(scorer.method, item.instruction, item.colours, images, features)
            requests = next(steps)
            try:  # context's second step, with a stand-in for the description (not counted below)
                requests = requests + steps.send(["{}"] * len(requests))
            except StopIteration:
                pass
            for r in requests:
                n_req += 1
                chars += len(r.prompt)
                for png in r.images:
                    n_img += 1
                    with Image.open(io.BytesIO(png)) as im:
                        qwen += image_tokens("qwen2.5-vl", *im.size, max_pixels=SERVER_MAX_PIXELS)
                        gpt += image_tokens("gpt-4o", *im.size)
        items = len(ds.items)
        est = (qwen + 2 * n_img + chars / 4) / items
        print(
            f"| {method} | {n_req / items:.2f} | {n_img / n_req:.0f} | {qwen / n_req:.0f} | {gpt / n_req:.0f} | "
            f"{chars / n_req:.0f} | {est:.0f} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--serve", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--dataset", help="a built dataset (default: build the default config into a temporary dir)")
    ap.add_argument("--latency", type=float, default=1.0, help="server seconds per request (default 1.0)")
    ap.add_argument("--concurrency", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--limit", type=int, help="items per run (default: all)")
    ap.add_argument("--quick", action="store_true", help="1 repeat of 150 items")
    ap.add_argument("--json", help="write every figure to this file")
    ap.add_argument("--tokens", action="store_true", help="only print what one item sends per method (no server)")
    a = ap.parse_args()
    if a.serve is not None:
        serve(a.serve)
        return
    if a.tokens:
        if a.dataset is None:
            ap.error("--tokens needs --dataset")
        token_table(a.dataset)
        return
    if a.quick:
        a.repeat, a.limit = 1, a.limit or 150
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        ap.error(f"unknown methods {unknown}; use {', '.join(METHODS)}")

    import vlmplan
    from vlmplan.dataset import Dataset

    tmp_ds = None
    dataset = a.dataset
    if dataset is None:
        tmp_ds = tempfile.TemporaryDirectory(prefix="vlm_eval_ds_")
        dataset = tmp_ds.name
        print(f"building the default dataset into {dataset} (~2 minutes) ...", flush=True)
        from vlmplan.dataset import build

        build(None, dataset, progress=False)
    ds = Dataset(dataset)
    image = ds.images(ds.items[0]).png("single")[0]
    load0 = os.getloadavg()
    print(
        f"# vlmplan eval end to end: {len(ds) if a.limit is None else min(a.limit, len(ds))} items of {dataset}, "
        f"{a.concurrency} in flight, server latency {a.latency * 1e3:.0f} ms (a subprocess), "
        f"median of {a.repeat}"
    )
    print(
        f"vlmplan {vlmplan.__version__}, Python {platform.python_version()}, {os.cpu_count()} cores, "
        f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}",
        flush=True,
    )
    server = Server(a.latency)
    results = []
    try:
        run_method(server, dataset, "single", a.concurrency, 20)  # warm-up: imports, file cache, connections
        for m in methods:
            runs = [run_method(server, dataset, m, a.concurrency, a.limit) for _ in range(a.repeat)]
            results.append(summarise(m, runs, a.concurrency, a.latency))
            r = results[-1]
            print(
                f"  {m}: {r['requests']} requests, {r['wall_s']:.2f} s (ideal {r['ideal_s']:.2f} s), "
                f"{100 * r['fraction']:.0f}% of ideal",
                flush=True,
            )
        n_single = next((r["requests"] for r in results if r["method"] == "single"), len(ds))
        peer = [client_alone(server, n_single, a.concurrency, image) for _ in range(a.repeat)]
        results.append(summarise("client alone", peer, a.concurrency, a.latency))
    finally:
        server.close()
        if tmp_ds is not None:
            tmp_ds.cleanup()

    print()
    print(
        "| method | requests | ideal s | measured s | % of ideal (min-max) | requests only | ideal req/s "
        "| measured req/s | in flight mean / max | client ms/query | server ms/req | other load (cores) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in results:
        lo, hi = r["fraction_range"]
        print(
            f"| {r['method']} | {r['requests']} | {r['ideal_s']:.2f} | {r['wall_s']:.2f} | "
            f"{100 * r['fraction']:.1f}% ({100 * lo:.0f}-{100 * hi:.0f}) | {100 * r['request_phase_fraction']:.0f}% | "
            f"{r['ideal_rps']:.0f} | "
            f"{r['measured_rps']:.0f} | {r['mean_in_flight']:.1f} / {r['max_in_flight']} | "
            f"{r['client_ms_per_query']:.2f} | {r['server_ms_per_request']:.2f} | {r['other_cpu_cores']:.2f} |"
        )
    print()
    checks = []
    for r in results:
        if r["method"] == "client alone":
            continue
        checks.append((f"{r['method']}: >= {100 * TARGET_FRACTION:.0f}% of ideal", r["fraction"] >= TARGET_FRACTION))
        checks.append(
            (
                f"{r['method']}: <= {TARGET_OVERHEAD_MS:g} ms client/query",
                r["client_ms_per_query"] <= TARGET_OVERHEAD_MS,
            )
        )
    for what, ok in checks:
        print(f"{'PASS' if ok else 'FAIL'}  {what}")
    load1 = os.getloadavg()
    print(f"load average now {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if a.json:
        Path(a.json).write_text(
            json.dumps(
                {
                    "latency_s": a.latency,
                    "concurrency": a.concurrency,
                    "repeat": a.repeat,
                    "dataset": str(dataset),
                    "results": results,
                    "load_before": load0,
                    "load_after": load1,
                },
                indent=2,
            )
        )


if __name__ == "__main__":
    main()
