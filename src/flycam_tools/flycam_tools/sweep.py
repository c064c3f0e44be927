"""``flycam-sweep``: run a grid of scenarios with the reference loop, on every core or on a Dask cluster.

A sweep file (YAML)::

    name: claim_lt_st              # names the table
    scenario: lt                   # optional: base scenario file or preset
    set:                           # optional: fixed values for every run
      camera_mode: rendered
    grid:                          # every combination is one run
      trajectory: [LT, ST]
      n_cameras: [6, 8, 10, 12]
      heading_mode: [goal, velocity, hold]

``grid`` may also be a list of such mappings: the runs of each, one after the other (an axis that a
block does not name takes the scenario's value in that block's runs).

Each run's result (its summary and per-step series) is stored in a cache directory under a key
that hashes the full resolved scenario and the flycam version, written atomically. So an
interrupted sweep resumes where it stopped and a finished one is not run again. The table
(CSV, one row per run: the grid values, then the measures, then ``error``) is written at the end.

Where the runs go: without a scheduler, on this machine (``--jobs`` processes, default every core,
of a process pool or, ``--local dask``, a local Dask cluster); with ``--scheduler tcp://HOST:PORT``
(or ``$FLYCAM_SCHEDULER``), on a running Dask cluster (docs/CLUSTER.md). Each run's scenario goes to
a worker as a plain dict, the worker sends the result back and this process alone writes the cache,
so workers need no shared disk. A run that raises is recorded in its row's ``error`` column and not
cached (the next sweep runs it again); the sweep goes on and exits 1. A scheduler that cannot be
reached is one line and exit 2; Ctrl-C keeps what is cached and exits 130.

    flycam-sweep SWEEP.yaml [--cache DIR] [--out TABLE.csv] [--scheduler tcp://HOST:PORT]
                 [--local pool|dask] [--jobs J] [--dry-run]
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import hashlib
import itertools
import json
import logging
import os
import pathlib
import re
import sys
import urllib.request
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from importlib import resources
from typing import Any

import yaml

import flycam_tools
from flycam_agent.common.scenario import Scenario, ScenarioError, from_mapping, load_scenario
from flycam_tools.cli import OneLineParser
from flycam_tools.errors import FlycamError, one_line
from flycam_tools.metrics import SUMMARY_KEYS, neighbour_pairs, summarise
from flycam_tools.reference import run_reference

__all__ = [
    "ALLOWED_FAILURES",
    "SCHEDULER_ENV",
    "Sweep",
    "SweepError",
    "add_cluster_arguments",
    "cache_key",
    "cluster_options",
    "load_sweep",
    "main",
    "run_result",
    "run_sweep",
    "scheduler_address",
    "sweep_file",
    "write_table",
]

PROG = "flycam-sweep"
DEFAULT_CACHE = pathlib.Path("runs") / "sweep-cache"
SCHEDULER_ENV = "FLYCAM_SCHEDULER"
LOCAL_BACKENDS = ("pool", "dask")
DEFAULT_LOCAL = "pool"
"""Without a scheduler: the process pool (the local Dask cluster took 15 % more CPU for the same sweep:
docs/PERFORMANCE.md, section 13)."""
CONNECT_TIMEOUT_S = 5.0
"""How long the client tries to reach a scheduler [s] before the sweep stops with one line, exit 2."""
WORKER_WAIT_S = 60.0
"""How long the client waits for a first worker on a scheduler that has none [s]."""
ALLOWED_FAILURES = 3
"""A run whose worker dies is re-run on another; after this many deaths it is recorded as failed
(Dask's ``distributed.scheduler.allowed-failures``, set for the local cluster; a scheduler started by
hand has its own, default 3). A run that raises is not re-run: it would raise again."""
ADDRESS_PATTERN = re.compile(r"(?:(?P<protocol>tcp|tls)://)?(?P<host>\[[0-9A-Fa-f:]+\]|[A-Za-z0-9._-]+):(?P<port>[0-9]{1,5})")
MAX_PORT = 65536
DASHBOARD_PROBE_S = 2.0
"""How long the client waits for the scheduler's dashboard page [s] before it prints no link."""
HTTP_OK = 200
ERROR_COLUMN = "error"


class SweepError(FlycamError):
    """A sweep file is invalid."""


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A parsed sweep: its name, the grid axes and the resolved scenario of every run."""

    name: str
    axes: tuple[str, ...]
    runs: tuple[tuple[dict[str, Any], Scenario], ...]  # (grid values, scenario)


def sweep_file(name: str) -> pathlib.Path:
    """A sweep shipped with flycam_tools (``fig5_alpha`` or ``fig5_alpha.yaml``)."""
    path = pathlib.Path(str(resources.files("flycam_tools") / "sweeps" / f"{name.removesuffix('.yaml')}.yaml"))
    if not path.is_file():
        raise SweepError(f"no shipped sweep {name!r}")
    return path


def load_sweep(path: str | os.PathLike[str]) -> Sweep:
    """Read and validate a sweep file; every run's scenario is resolved (errors name the run)."""
    file = pathlib.Path(path)
    if not file.is_file() and not str(path).endswith((".yaml", ".yml")):
        file = sweep_file(str(path))
    try:
        document = yaml.safe_load(file.read_text(encoding="utf-8"))
    except OSError as err:
        raise SweepError(f"cannot read sweep file {file}: {err.strerror}") from err
    except yaml.YAMLError as err:
        raise SweepError(f"{file}: not valid YAML") from err
    if not isinstance(document, dict):
        raise SweepError(f"{file}: a sweep file is a mapping with 'grid'")
    unknown = sorted(set(document) - {"name", "scenario", "set", "grid"})
    if unknown:
        raise SweepError(f"{file}: unknown sweep keys {unknown} (allowed: name, scenario, set, grid)")
    grid = document.get("grid") or {}
    blocks = grid if isinstance(grid, list) else [grid]
    if not blocks or not all(isinstance(b, dict) and b and all(isinstance(v, list) and v for v in b.values())
                             for b in blocks):
        raise SweepError(f"{file}: 'grid' must map scenario keys to non-empty lists (or be a list of such maps)")
    fixed = document.get("set") or {}
    if not isinstance(fixed, dict):
        raise SweepError(f"{file}: 'set' must be a mapping")
    try:
        base = load_scenario(document.get("scenario"), overrides=fixed).as_dict()
    except ScenarioError as err:
        raise SweepError(f"{file}: {err}") from err
    axes = tuple(dict.fromkeys(axis for block in blocks for axis in block))
    runs = []
    for block in blocks:
        for combination in itertools.product(*block.values()):
            values = dict(zip(block, combination, strict=True))
            try:
                scenario = from_mapping({**base, **values}, source=f"{file} run {values}")
            except ScenarioError as err:
                raise SweepError(str(err)) from err
            resolved = scenario.as_dict()  # an axis another block has: this run's value of it
            runs.append(({axis: values.get(axis, resolved[axis]) for axis in axes}, scenario))
    return Sweep(name=str(document.get("name", file.stem)), axes=axes, runs=tuple(runs))


def cache_key(scenario: Scenario) -> str:
    """Key of a run in the cache: the full resolved scenario and the software version."""
    payload = json.dumps({"scenario": scenario.as_dict(), "version": flycam_tools.__version__}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


def run_result(scenario_values: dict[str, Any]) -> dict[str, Any]:
    """Worker side: run one scenario (a plain dict, :meth:`Scenario.as_dict`) with the reference loop.

    Returns the run's result: the summary measures, the per-step series, the scenario and the flycam
    version of the worker. Writes nothing (the client alone writes the cache), so a worker needs no
    shared disk, only the installed flycam packages.
    """
    scenario = from_mapping(scenario_values, source="sweep")
    arrays = run_reference(scenario)
    summary = summarise(arrays.ground_truth_series(), arrays.detection_series(),
                        neighbour_pairs=neighbour_pairs(scenario.n_cameras, scenario.neighbours))
    summary["scenario"] = scenario.as_dict()
    summary["version"] = flycam_tools.__version__
    return summary


def scheduler_address(text: str) -> str:
    """``text`` as a Dask scheduler address ``tcp://HOST:PORT`` (``HOST:PORT`` gets ``tcp://``), else SweepError."""
    match = ADDRESS_PATTERN.fullmatch(text.strip())
    if match is None or not 0 < int(match["port"]) < MAX_PORT:
        raise SweepError(f"scheduler address {text!r} is not tcp://HOST:PORT")
    return f"{match['protocol'] or 'tcp'}://{match['host']}:{match['port']}"


def add_cluster_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of where the runs go (flycam-sweep and flycam-figures): ``--scheduler``, ``--local``, ``--jobs``."""
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help=f"a running Dask scheduler to send the runs to (default: ${SCHEDULER_ENV}; "
                             "unset: run on this machine); docs/CLUSTER.md")
    parser.add_argument("--local", choices=LOCAL_BACKENDS, default=DEFAULT_LOCAL,
                        help=f"without a scheduler: a process pool or a local Dask cluster (default: {DEFAULT_LOCAL})")
    parser.add_argument("--jobs", type=int, default=None,
                        help="processes on this machine (default: all CPU cores); not with a scheduler")


def cluster_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of :func:`run_sweep` from :func:`add_cluster_arguments`' options (and the environment)."""
    text = args.scheduler if args.scheduler is not None else os.environ.get(SCHEDULER_ENV) or None
    scheduler = scheduler_address(text) if text is not None else None
    if scheduler is not None and args.jobs is not None:
        raise SweepError(f"--jobs is for runs on this machine; the workers of {scheduler} decide how many run")
    if args.jobs is not None and args.jobs < 1:
        raise SweepError(f"--jobs {args.jobs}: must be >= 1")
    return {"scheduler": scheduler, "jobs": args.jobs, "local": args.local}


@dataclasses.dataclass(frozen=True)
class _Backend:
    """Where the runs go: ``submit(scenario dict, key)`` gives a future, ``as_completed`` yields them as they finish."""

    submit: Callable[[dict[str, Any], str], Any]
    as_completed: Callable[[list[Any]], Iterable[Any]]
    workers: Callable[[], int]
    where: str
    dashboard: str | None = None
    cancel: Callable[[list[Any]], None] = lambda futures: None


@contextlib.contextmanager
def _pool(workers: int) -> Iterator[_Backend]:
    with ProcessPoolExecutor(max_workers=workers) as pool:
        try:
            yield _Backend(submit=lambda values, _key: pool.submit(run_result, values), as_completed=as_completed,
                           workers=lambda: workers, where=f"{workers} processes")
        except BaseException:  # Ctrl-C: the runs under way stop now and no other starts (the pool is broken)
            # the pool's own processes, by PID (ProcessPoolExecutor.terminate_workers is Python 3.14+); cancelling
            # the futures as well races with the pool's thread marking them broken (InvalidStateError in 3.11)
            processes = list((getattr(pool, "_processes", None) or {}).values())
            for process in processes:
                process.terminate()
            raise


@contextlib.contextmanager
def _quiet_dask() -> Iterator[None]:
    """Dask's own log lines (connection retries, removed workers) off the client's stderr: the sweep reports."""
    loggers = [logging.getLogger(name) for name in ("distributed", "tornado")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)


@contextlib.contextmanager
def _dask(scheduler: str | None, workers: int) -> Iterator[_Backend]:
    import dask
    import distributed

    with _quiet_dask(), contextlib.ExitStack() as stack:
        cluster = None
        if scheduler is None:
            with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
                cluster = stack.enter_context(distributed.LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", scheduler_port=0,
                    dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL))
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{CONNECT_TIMEOUT_S}s"}):
                client = stack.enter_context(distributed.Client(
                    cluster if cluster is not None else scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False))
        except (OSError, TimeoutError) as err:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler} "
                             f"(within {CONNECT_TIMEOUT_S:g} s)") from err
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError as err:
            raise SweepError(f"no worker joined the Dask scheduler at {scheduler} within {WORKER_WAIT_S:g} s") from err

        def count() -> int:
            return sum(int(n) for n in client.nthreads().values())  # run slots: worker threads

        where = (f"a local Dask cluster of {count()} workers" if cluster is not None
                 else f"the Dask cluster at {scheduler} ({count()} workers)")
        link = client.dashboard_link if client.scheduler_info().get("services", {}).get("dashboard") else None
        yield _Backend(
            submit=lambda values, key: client.submit(run_result, values, key=key, pure=False, retries=0),
            as_completed=lambda futures: distributed.as_completed(futures, loop=client.loop),
            workers=count, where=where, dashboard=link if link is not None and _serves(link) else None,
            cancel=lambda futures: client.cancel(futures))


def _serves(link: str) -> bool:
    """Whether the scheduler's dashboard page answers: its HTTP server always runs, the pages need bokeh."""
    try:
        with urllib.request.urlopen(link, timeout=DASHBOARD_PROBE_S) as response:
            return int(response.status) == HTTP_OK
    except (OSError, ValueError):
        return False


def _backend(*, scheduler: str | None, jobs: int | None, local: str, runs: int) -> contextlib.AbstractContextManager[
        _Backend]:
    workers = min(max(1, jobs if jobs else (os.cpu_count() or 1)), max(runs, 1))
    if scheduler is None and local == "pool":
        return _pool(workers)
    return _dask(scheduler, workers)


def _progress(total: int, workers: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=f"{PROG} ({workers} workers)", unit="run", file=sys.stderr,
                disable=not sys.stderr.isatty())


def _store(result: dict[str, Any], target: pathlib.Path) -> None:
    """Write one result into the cache atomically (a partial file, then a rename)."""
    tmp = target.with_name(target.name + f".{os.getpid()}.partial")
    tmp.write_text(json.dumps(result) + "\n", encoding="utf-8")
    os.replace(tmp, target)


def _checked(result: Any) -> dict[str, Any]:
    """A worker's result, or ValueError if it is not one of this flycam version (a worker installed otherwise)."""
    if not isinstance(result, dict) or result.get("version") != flycam_tools.__version__:
        version = result.get("version") if isinstance(result, dict) else None
        raise ValueError(f"the worker runs flycam {version}, this client {flycam_tools.__version__}")
    return result


def run_sweep(sweep: Sweep, *, cache: pathlib.Path, jobs: int | None = None, scheduler: str | None = None,
              local: str = DEFAULT_LOCAL) -> list[dict[str, Any]]:
    """Run every run of ``sweep`` not yet in ``cache``; return the results in grid order.

    ``scheduler`` (``tcp://HOST:PORT``) sends the runs to a running Dask cluster; without it they run
    on this machine, ``jobs`` processes (default: every core) of a process pool or a local Dask
    cluster (``local``). Each result is written to the cache by this process as it comes back. A run
    that raised (or whose workers died :data:`ALLOWED_FAILURES` times) is returned as
    ``{"error": "<one line>"}`` and not cached. SweepError if the scheduler cannot be reached.
    """
    if local not in LOCAL_BACKENDS:
        raise SweepError(f"local backend {local!r}: expected one of {', '.join(LOCAL_BACKENDS)}")
    cache.mkdir(parents=True, exist_ok=True)
    targets = [cache / f"{cache_key(scenario)}.json" for _, scenario in sweep.runs]
    todo = {target: scenario for (_, scenario), target in zip(sweep.runs, targets, strict=True)
            if not target.is_file()}
    head = f"{PROG}: {sweep.name}: {len(sweep.runs)} runs, {len(sweep.runs) - len(todo)} cached, {len(todo)} to run"
    failed: dict[pathlib.Path, str] = {}
    if not todo:
        print(head, file=sys.stderr)
    else:
        with _backend(scheduler=scheduler, jobs=jobs, local=local, runs=len(todo)) as backend:
            print(f"{head} on {backend.where}", file=sys.stderr)
            if backend.dashboard:
                print(f"{PROG}: Dask dashboard: {backend.dashboard}", file=sys.stderr)
            futures = {backend.submit(scenario.as_dict(), f"flycam-run-{target.stem}"): target
                       for target, scenario in todo.items()}
            try:
                with _progress(len(todo), backend.workers()) as bar:
                    for future in backend.as_completed(list(futures)):
                        try:
                            _store(_checked(future.result()), futures[future])
                        except Exception as err:  # any error of a run is that run's: recorded
                            failed[futures[future]] = one_line(f"{type(err).__name__}: {err}")
                        bar.update(1)
            except BaseException:
                backend.cancel(list(futures))
                raise
    return [{"error": failed[target]} if target in failed else json.loads(target.read_text(encoding="utf-8"))
            for target in targets]


def write_table(sweep: Sweep, results: Iterable[dict[str, Any]], out: pathlib.Path) -> None:
    """One CSV row per run: the grid values, the summary measures, then ``error`` (empty, or why the run failed)."""
    measures = [key for key in SUMMARY_KEYS if key not in sweep.axes]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".partial")
    with tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow([*sweep.axes, *measures, ERROR_COLUMN])
        for (values, _), result in zip(sweep.runs, results, strict=True):
            writer.writerow([*(values[a] for a in sweep.axes), *(result.get(m) for m in measures),
                             result.get(ERROR_COLUMN, "")])
    os.replace(tmp, out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog=PROG, description="Run a grid of flycam scenarios (reference loop), on this "
                                                  "machine or on a Dask cluster.")
    parser.add_argument("sweep", help="sweep YAML file, or the name of a shipped sweep (flycam_tools/sweeps/)")
    parser.add_argument("--cache", type=pathlib.Path, default=DEFAULT_CACHE, help=f"result cache ({DEFAULT_CACHE})")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="table CSV (default: CACHE/../NAME.csv)")
    add_cluster_arguments(parser)
    parser.add_argument("--dry-run", action="store_true", help="only list the runs and what is cached")
    args = parser.parse_args(argv)
    try:
        sweep = load_sweep(args.sweep)
        options = cluster_options(args)
        if args.dry_run:
            for values, scenario in sweep.runs:
                cached = (args.cache / f"{cache_key(scenario)}.json").is_file()
                print(f"{'cached ' if cached else 'to run '} {values}")
            return 0
        results = run_sweep(sweep, cache=args.cache, **options)
        out = args.out if args.out is not None else args.cache.parent / f"{sweep.name}.csv"
        write_table(sweep, results, out)
    except FlycamError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; finished runs are cached", file=sys.stderr)
        return 130
    failed = [result[ERROR_COLUMN] for result in results if ERROR_COLUMN in result]
    print(f"{PROG}: {sweep.name}: table {out}")
    if failed:
        print(f"{PROG}: {sweep.name}: {len(failed)} of {len(results)} runs failed (not cached; their rows' "
              f"{ERROR_COLUMN} column), first: {failed[0]}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
