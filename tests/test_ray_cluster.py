"""A dataset built on a real two-node Ray cluster on this machine equals the process pool's, byte
for byte, whether the workers return their files to the driver or write them to shared storage.

The cluster: two `ray start --block` nodes (head + one worker node, 1 CPU each, 127.0.0.1 only,
each with its own temp dir). Where the machine allows it (Linux, root, `unshare`), each node runs
in its own mount namespace with an empty tmpfs over the driver's output directory, so no Ray
worker can see, let alone write, the driver's files: what reaches them came back through Ray's
object store. Skipped only when Ray is not installed, and never when VLMPLAN_REQUIRE_RAY=1
(.ci/run sets it).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

if os.environ.get("VLMPLAN_REQUIRE_RAY") == "1":
    import ray  # noqa: F401  (must be installed here: a failure, not a skip)
else:
    pytest.importorskip("ray")

sys.path.insert(0, str(Path(__file__).parent))
from test_dataset import TINY  # noqa: E402
from vlmplan.dataset import build  # noqa: E402

RAY = Path(sys.executable).with_name("ray")
START_TIMEOUT_S = 90


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _isolation_works() -> bool:
    if not sys.platform.startswith("linux") or os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "--mount", "--propagation", "private", "true"], capture_output=True)
    return probe.returncode == 0


def _files(root: Path) -> dict[str, bytes]:
    """Every file a build wrote but its timings and its plan records (a build plans ahead of
    what it selects, so how many extra problems it planned depends on timing)."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "build_stats.json" and "records/plan" not in p.relative_to(root).as_posix()
    }


def _same(a: Path, b: Path) -> bool:
    """Equal files, and equal plan records wherever both builds planned a problem."""
    plans = [(a / "records" / "plan" / p.name, p) for p in (b / "records" / "plan").glob("*.json")]
    return _files(a) == _files(b) and all(x.read_bytes() == y.read_bytes() for x, y in plans if x.exists())


class TwoNodeCluster:
    """Head and worker node as `ray start --block` processes this test starts and stops by pid."""

    def __init__(self, hidden: Path, base: Path) -> None:
        self.hidden, self.base = hidden, base
        self.port = _free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.isolated = _isolation_works()
        self.procs: list[subprocess.Popen] = []
        self.logs: list[Path] = []

    def _start(self, name: str, args: list[str]) -> None:
        temp = self.base / name
        temp.mkdir()
        cmd = [str(RAY), "start", "--block", "--node-ip-address", "127.0.0.1", "--num-cpus", "1"]
        cmd += ["--temp-dir", str(temp), "--disable-usage-stats", "--dashboard-agent-listen-port", str(_free_port())]
        cmd += args
        if self.isolated:  # an empty tmpfs over the driver's output directory, in this node only
            script = 'mount -t tmpfs vlmplan-hidden "$0" && exec "$@"'
            cmd = ["unshare", "--mount", "--propagation", "private", "sh", "-c", script, str(self.hidden), *cmd]
        env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
        env["RAY_USAGE_STATS_ENABLED"] = "0"
        log = self.base / f"{name}.log"
        self.logs.append(log)
        with open(log, "w") as fh:
            self.procs.append(
                subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True)
            )

    def start(self) -> None:
        import ray

        self._start("head", ["--head", "--port", str(self.port), "--include-dashboard", "false"])
        self._wait_nodes(ray, 1)
        self._start("node2", ["--address", self.address])
        self._wait_nodes(ray, 2)

    def _wait_nodes(self, ray, n: int) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            for p, log in zip(self.procs, self.logs):
                if p.poll() is not None:
                    raise RuntimeError(f"ray start exited ({p.returncode}):\n{log.read_text()[-2000:]}")
            try:
                ray.init(address=self.address, log_to_driver=False, configure_logging=False)
                alive = sum(1 for node in ray.nodes() if node["Alive"])
                ray.shutdown()
                if alive >= n:
                    return
            except Exception:
                if ray.is_initialized():
                    ray.shutdown()
            time.sleep(1.0)
        raise RuntimeError(f"the Ray cluster did not reach {n} node(s) in {START_TIMEOUT_S} s")

    def stop(self) -> None:
        import psutil

        for p in self.procs:  # our `ray start` processes, by pid: they stop their node's processes
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 15
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        # what a node started in a session of its own (the GCS server): only processes of our
        # nodes, found by their temp dirs, each by its pid
        for proc in psutil.process_iter(["pid", "cmdline"]):
            cmdline = " ".join(proc.info.get("cmdline") or [])
            if str(self.base) in cmdline:
                try:
                    proc.kill()
                except psutil.Error:
                    pass


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("pool")
    build(TINY, out, executor="process", workers=2, progress=False)
    return out


@pytest.fixture(scope="module")
def cluster():
    base = Path(tempfile.mkdtemp(prefix="vr-"))  # short: Ray's socket paths must stay short
    hidden = base / "driver"
    hidden.mkdir()
    c = TwoNodeCluster(hidden, base)
    try:
        c.start()
        yield c
    finally:
        c.stop()
        shutil.rmtree(base, ignore_errors=True)


@pytest.mark.filterwarnings("ignore")
def test_two_node_cluster_returns_output_to_the_driver(reference, cluster, capsys):
    """Workers that cannot see the driver's directory return their files; the driver writes
    them, and the dataset equals the process pool's byte for byte."""
    out = cluster.hidden / "ds"
    build(TINY, out, executor="ray", ray_address=cluster.address, progress=False)
    stats = json.loads((out / "build_stats.json").read_text())
    with capsys.disabled():
        print(
            f"\n[two-node Ray] {cluster.address}, workers isolated from the driver's disk: {cluster.isolated}; "
            f"write_from={stats['write_from']}, tasks per node {sorted(stats['ray_nodes'].values())}, "
            f"{stats['items']} items, {len(_files(out))} files equal to the process pool's: "
            f"{_same(out, reference)}"
        )
    assert stats["write_from"] == "driver"
    assert len(stats["ray_nodes"]) == 2  # both nodes ran tasks
    assert _same(out, reference)


@pytest.mark.filterwarnings("ignore")
def test_two_node_cluster_writes_to_shared_storage_from_the_cli(reference, cluster, tmp_path, capsys):
    """`vlmplan dataset build --ray-address ... --out file://SHARED --write-from workers`: every
    node writes to the shared location itself; the driver only assembles the manifest."""
    shared = cluster.base / "shared"
    shared.mkdir(exist_ok=True)
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY))
    url = f"file://{shared / 'ds'}"
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    run = subprocess.run(
        [sys.executable, "-m", "vlmplan", "dataset", "build", "--config", str(cfg), "--out", url]
        + ["--ray-address", cluster.address, "--write-from", "workers", "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "on 2 Ray node(s)" in run.stdout
    stats = json.loads((shared / "ds" / "build_stats.json").read_text())
    with capsys.disabled():
        print(f"\n[two-node Ray, shared storage] {run.stdout.strip()}; write_from={stats['write_from']}")
    assert stats["write_from"] == "workers"
    assert _same(shared / "ds", reference)


def test_unreachable_cluster_is_one_line(tmp_path):
    port = _free_port()  # nothing listens there
    run = subprocess.run(
        [sys.executable, "-m", "vlmplan", "dataset", "build", "--out", str(tmp_path / "ds")]
        + ["--ray-address", f"127.0.0.1:{port}", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach the Ray cluster at 127.0.0.1" in lines[0], run.stderr
    assert "Traceback" not in run.stderr


@pytest.mark.filterwarnings("ignore")
def test_a_local_ray_instance_on_loopback_builds_the_same_dataset(reference, tmp_path, monkeypatch):
    """No address: the build starts its own Ray instance (2 CPUs, 127.0.0.1) and stops it."""
    import ray

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    out = tmp_path / "ds"
    build(TINY, out, executor="ray", workers=2, progress=False)
    assert not ray.is_initialized()  # stopped at the end
    stats = json.loads((out / "build_stats.json").read_text())
    assert stats["write_from"] == "driver" and len(stats["ray_nodes"]) == 1
    assert _same(out, reference)
