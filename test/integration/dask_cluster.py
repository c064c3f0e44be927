"""A real Dask cluster for the sweep tests: one scheduler and worker processes, started and stopped by PID.

Every process is started by :class:`~test.integration.netns.NetnsProcesses` (its own session and log
file; in a network namespace when one is given, else in this one) as::

    python -m distributed.cli.dask_scheduler --host HOST --port PORT --no-dashboard --dashboard-address HOST:0
    python -m distributed.cli.dask_worker tcp://HOST:PORT --nworkers 1 --nthreads 1 --host WORKER_HOST \
        --no-dashboard --dashboard-address WORKER_HOST:0 --no-nanny

``--dashboard-address``: with ``--no-dashboard`` alone the scheduler and the workers still serve HTTP
(health, metrics) on 0.0.0.0; with it every socket they listen on is on their host address.

``--no-nanny``: the worker is the process itself, so killing its PID kills the worker (a nanny would
start a new one). Readiness is waited for on facts: the scheduler's log line ``Scheduler at:`` and
one ``Register worker`` line per worker in the scheduler's log.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pathlib
import socket
import sys
import time
from collections.abc import Iterator, Mapping, Sequence

from .netns import NetnsProcesses

__all__ = ["LOOPBACK", "Cluster", "dask_cluster", "free_port"]

LOOPBACK = "127.0.0.1"
START_TIMEOUT_S = 60.0
POLL_S = 0.05
REGISTERED = "Register worker"


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port nothing listens on at ``host`` now (bound once by the OS, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


@dataclasses.dataclass
class Cluster:
    """A running cluster: its scheduler address, the processes, and the worker PIDs (worker name -> PID)."""

    address: str
    procs: NetnsProcesses
    worker_pids: dict[str, int]
    scheduler_log: pathlib.Path

    def pids(self) -> list[int]:
        """PIDs of the scheduler and the workers."""
        return [proc.pid for proc in self.procs.procs.values()]

    def registered(self) -> int:
        """How many ``Register worker`` lines the scheduler has logged."""
        return self.scheduler_log.read_text(errors="replace").count(REGISTERED)


def _wait_registered(cluster: Cluster, count: int) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while cluster.registered() < count:
        if time.monotonic() > deadline:
            raise RuntimeError(f"{cluster.registered()} of {count} workers registered within {START_TIMEOUT_S} s: "
                               f"{cluster.scheduler_log.read_text(errors='replace')[-800:]}")
        time.sleep(POLL_S)


@contextlib.contextmanager
def dask_cluster(logs: pathlib.Path, *, n_workers: int = 2, host: str = LOOPBACK, port: int | None = None,
                 scheduler_ns: str | None = None, worker_hosts: Sequence[tuple[str | None, str]] | None = None,
                 env: Mapping[str, str] | None = None) -> Iterator[Cluster]:
    """Start a scheduler on ``host:port`` (a free loopback port by default) and ``n_workers`` workers.

    ``worker_hosts``: (namespace or None, address to bind) of each worker (default: ``n_workers`` times
    (None, ``host``)). Every process is stopped by PID when the block ends, also on failure.
    """
    logs.mkdir(parents=True, exist_ok=True)
    environment = dict(os.environ if env is None else env)
    hosts = list(worker_hosts) if worker_hosts is not None else [(None, host)] * n_workers
    address = f"tcp://{host}:{port if port is not None else free_port(host)}"
    procs = NetnsProcesses()
    try:
        procs.start("scheduler", scheduler_ns,
                    [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", host,
                     "--port", address.rsplit(":", 1)[1], "--no-dashboard", "--dashboard-address", f"{host}:0"],
                    environment, logs / "scheduler.log")
        procs.wait_for_line("scheduler", "Scheduler at:", START_TIMEOUT_S)
        cluster = Cluster(address=address, procs=procs, worker_pids={}, scheduler_log=logs / "scheduler.log")
        for i, (ns, worker_host) in enumerate(hosts):
            name = f"worker-{i}"
            cluster.worker_pids[name] = procs.start(
                name, ns, [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1",
                           "--nthreads", "1", "--host", worker_host, "--no-dashboard", "--dashboard-address",
                           f"{worker_host}:0", "--no-nanny", "--name", name],
                environment, logs / f"{name}.log")
        _wait_registered(cluster, len(hosts))
        yield cluster
    finally:
        procs.stop()
