"""flycam-sweep on a real Dask cluster: a scheduler and two worker processes started here, on loopback.

The same 8 runs (LT and ST, N = 3 and 4, alpha 0.05 and 0.1, projection camera, 60 steps) are run by the
process pool (the embedded default), by a local Dask cluster (``--local dask``) and by the cluster
(``--scheduler``); the tables must be equal as text and the cached results byte for byte. A worker
killed (SIGKILL by PID) while it holds a run: the sweep completes with the same table. A scheduler
nobody listens on: one line naming the address, exit 2. A run that raises (a trajectory file the
worker does not have): its row's error column, not cached, the other runs are.

Once more across network namespaces (test_sweep_across_namespaces; opt-in like test_netns.py: root
and FLYCAM_NETNS=1): the scheduler and the client on one host, each worker on a host of its own.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping

import psutil
import pytest

from .dask_cluster import LOOPBACK, Cluster, dask_cluster, free_port
from .netns import Layout, create_network, delete_namespaces, make_bridge

SWEEP = """
name: small
scenario: lt
set: {camera_mode: projection, steps: 60}
grid:
  trajectory: [LT, ST]
  n_cameras: [3, 4]
  alpha: [0.05, 0.1]
"""
FAILING = """
name: failing
scenario: lt
set: {camera_mode: projection, steps: 20, n_cameras: 3}
grid:
  trajectory: [LT, no_such_trajectory.csv]
"""
RUNS = 8
SWEEP_TIMEOUT_S = 240.0
KILL_TIMEOUT_S = 120.0
POLL_S = 0.02
SUBNET_OCTETS = 250


def _sweep(folder: pathlib.Path, *extra: str, env: Mapping[str, str] | None = None, name: str = "small",
           prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*prefix, sys.executable, "-m", "flycam_tools.sweep", str(folder / f"{name}.yaml"), "--cache",
         str(folder / "cache"), "--out", str(folder / f"{name}.csv"), *extra],
        capture_output=True, text=True, timeout=SWEEP_TIMEOUT_S, check=False, env=dict(env or os.environ))


def _folder(tmp_path: pathlib.Path, name: str) -> pathlib.Path:
    folder = tmp_path / name
    folder.mkdir()
    (folder / "small.yaml").write_text(SWEEP)
    (folder / "failing.yaml").write_text(FAILING)
    return folder


def _cached(folder: pathlib.Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in sorted((folder / "cache").glob("*.json"))}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, bytes]]:
    """The table text and the cache files of the 8 runs on the process pool (no scheduler)."""
    folder = _folder(tmp_path_factory.mktemp("local"), "pool")
    env = {k: v for k, v in os.environ.items() if k != "FLYCAM_SCHEDULER"}
    result = _sweep(folder, env=env)
    assert result.returncode == 0, result.stderr
    assert "on 2 processes" in result.stderr or "on 1 processes" in result.stderr, result.stderr
    table = (folder / "small.csv").read_text()
    rows = table.splitlines()
    assert len(rows) == RUNS + 1 and len(set(rows)) == RUNS + 1  # 8 runs, each its own numbers
    assert all(row.split(",")[3] for row in rows[1:])  # every run has its view ratio
    return table, _cached(folder)


@pytest.fixture
def cluster(tmp_path: pathlib.Path) -> Iterator[Cluster]:
    with dask_cluster(tmp_path / "cluster-logs") as running:
        yield running


def test_cluster_gives_the_local_table(tmp_path: pathlib.Path, cluster: Cluster,
                                       local_run: tuple[str, dict[str, bytes]]) -> None:
    listening = [(pid, c.laddr.ip) for pid in cluster.pids()
                 for c in psutil.Process(pid).net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
    assert len(listening) >= 3 and all(ip == LOOPBACK for _, ip in listening), listening  # nothing but loopback
    folder = _folder(tmp_path, "cluster")
    result = _sweep(folder, "--scheduler", cluster.address)
    assert result.returncode == 0, result.stderr
    assert f"on the Dask cluster at {cluster.address} (2 workers)" in result.stderr
    table, cached = local_run
    assert (folder / "small.csv").read_text() == table
    assert _cached(folder) == cached  # the results themselves (series included), byte for byte
    # a run that raises on its worker: recorded in its row, not cached; the other run is cached
    failing = _sweep(folder, "--scheduler", cluster.address, name="failing")
    assert failing.returncode == 1, failing.stderr
    rows = (folder / "failing.csv").read_text().splitlines()
    assert rows[0].endswith(",error") and rows[1].endswith(",")
    assert rows[2].startswith("no_such_trajectory.csv,") and "no_such_trajectory.csv: does not exist" in rows[2]
    assert len(_cached(folder)) == RUNS + 1
    assert "1 of 2 runs failed" in failing.stderr


def test_local_dask_cluster_gives_the_pool_table(tmp_path: pathlib.Path,
                                                 local_run: tuple[str, dict[str, bytes]]) -> None:
    folder = _folder(tmp_path, "local-dask")
    result = _sweep(folder, "--local", "dask", "--jobs", "2")
    assert result.returncode == 0, result.stderr
    assert "on a local Dask cluster of 2 workers" in result.stderr
    assert (folder / "small.csv").read_text() == local_run[0]
    assert _cached(folder) == local_run[1]


def _kill_a_busy_worker(cluster: Cluster, done: threading.Event, killed: list[tuple[str, int]]) -> None:
    """Wait until a worker holds a run (the scheduler says so), then SIGKILL that worker's PID."""
    import distributed

    with distributed.Client(cluster.address, timeout=10, set_as_default=False) as client:
        deadline = time.monotonic() + KILL_TIMEOUT_S
        while not done.is_set() and time.monotonic() < deadline:
            busy = [address for address, keys in client.processing().items() if keys]
            if busy:
                name = client.scheduler_info()["workers"][busy[0]]["name"]
                pid = cluster.worker_pids[name]
                if client.run(os.getpid, workers=[busy[0]])[busy[0]] != pid:  # no nanny: the worker is that PID
                    return
                os.kill(pid, signal.SIGKILL)
                killed.append((name, pid))
                return
            time.sleep(POLL_S)


def test_killed_worker_the_sweep_completes_with_the_same_table(
        tmp_path: pathlib.Path, cluster: Cluster, local_run: tuple[str, dict[str, bytes]]) -> None:
    folder = _folder(tmp_path, "killed")
    done = threading.Event()
    killed: list[tuple[str, int]] = []
    killer = threading.Thread(target=_kill_a_busy_worker, args=(cluster, done, killed))
    killer.start()
    try:
        result = _sweep(folder, "--scheduler", cluster.address)
    finally:
        done.set()
        killer.join()
    assert killed, "no worker was seen holding a run"
    name, _ = killed[0]
    assert cluster.procs.procs[name].wait(timeout=10) == -signal.SIGKILL
    assert result.returncode == 0, result.stderr
    assert (folder / "small.csv").read_text() == local_run[0]
    assert _cached(folder) == local_run[1]


def test_unreachable_scheduler_is_one_line_and_exit_2(tmp_path: pathlib.Path) -> None:
    folder = _folder(tmp_path, "unreachable")
    address = f"tcp://{LOOPBACK}:{free_port()}"
    result = _sweep(folder, env={**os.environ, "FLYCAM_SCHEDULER": address})
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        f"flycam-sweep: error: cannot reach the Dask scheduler at {address} (within 5 s)"]
    assert not _cached(folder)


def _netns_skip_reason() -> str | None:
    if os.environ.get("FLYCAM_NETNS") != "1":
        return "opt-in: set FLYCAM_NETNS=1 (and run as root) to run the sweep across network namespaces"
    if os.geteuid() != 0:
        return "needs root (network namespaces) and FLYCAM_NETNS=1"
    return None if shutil.which("ip") else "missing tool: ip"


NETNS_SKIP = _netns_skip_reason()


@pytest.mark.skipif(NETNS_SKIP is not None, reason=NETNS_SKIP or "")
def test_sweep_across_namespaces(tmp_path: pathlib.Path, local_run: tuple[str, dict[str, bytes]]) -> None:
    """Scheduler + client on host 1, one worker on each of hosts 2 and 3 (private /24, no route out)."""
    pid = os.getpid()
    layout = Layout(tag=f"{pid}d", n_agents=2, subnet=(pid + 7) % SUBNET_OCTETS + 1)
    folder = _folder(tmp_path, "netns")
    try:
        create_network(layout)
        make_bridge(layout)
        workers = [(layout.agent_ns(i), layout.agent_address(i)) for i in (1, 2)]
        with dask_cluster(tmp_path / "netns-logs", host=layout.world_address, port=free_port(LOOPBACK),
                          scheduler_ns=layout.world_ns, worker_hosts=workers) as running:
            result = _sweep(folder, "--scheduler", running.address,
                            prefix=("ip", "netns", "exec", layout.world_ns))
            log = running.scheduler_log.read_text(errors="replace")
        assert result.returncode == 0, result.stderr
        assert all(f"tcp://{address}:" in log for _, address in workers), log[-800:]
        assert (folder / "small.csv").read_text() == local_run[0]
        assert _cached(folder) == local_run[1]
    finally:
        left = delete_namespaces(layout.namespaces())
        assert not left, f"namespaces not removed: {left}"
