"""Benchmark: a whole shipped sweep from an empty cache, on the process pool and on a local Dask cluster.

    python benchmarks/bench_sweep.py [--sweeps claim_lt_st fig5_alpha] [--jobs 2] [--repeats 1]

For each sweep and repeat, runs it with ``--local pool`` then ``--local dask`` (same cores, a fresh
cache each time, each in its own process: ``python -m flycam_tools.sweep``) and prints the wall time
and the CPU time of the sweep process and everything it started (``os.wait4``'s rusage: the pool's
or the Dask workers' processes included), and the ratio dask / pool. Checks the two tables are the
same text. Not a test: it prints figures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import time

BACKENDS = ("pool", "dask")


def timed_sweep(name: str, backend: str, jobs: int, folder: pathlib.Path) -> tuple[float, float, str]:
    """(wall [s], CPU user + system of the sweep and its children [s], table text) of one sweep from empty."""
    folder.mkdir(parents=True)
    env = {k: v for k, v in os.environ.items() if k != "FLYCAM_SCHEDULER"}
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "flycam_tools.sweep", name, "--cache", str(folder / "cache"),
                             "--out", str(folder / "table.csv"), "--local", backend, "--jobs", str(jobs)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{name} on {backend}: exit {proc.returncode}")
    return wall, usage.ru_utime + usage.ru_stime, (folder / "table.csv").read_text()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sweeps", nargs="+", default=["claim_lt_st"])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    print(f"sweeps from an empty cache, {args.jobs} processes/workers, 1-min load {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory(prefix="flycam-bench-sweep-") as tmp:
        for name in args.sweeps:
            for repeat in range(args.repeats):
                got = {}
                for backend in BACKENDS:
                    folder = pathlib.Path(tmp) / f"{name}-{repeat}-{backend}"
                    got[backend] = timed_sweep(name, backend, args.jobs, folder)
                    wall, cpu, _ = got[backend]
                    print(f"  {name} #{repeat + 1} {backend:4s}: wall {wall:7.1f} s, CPU {cpu:7.1f} s, "
                          f"load {os.getloadavg()[0]:.1f}", flush=True)
                same = got["pool"][2] == got["dask"][2]
                print(f"  {name} #{repeat + 1} dask / pool: wall {got['dask'][0] / got['pool'][0]:.3f}, "
                      f"CPU {got['dask'][1] / got['pool'][1]:.3f}; tables equal: {same}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
