"""Benchmark: does the live view slow the run? steps/s with and without ``--live`` (a client subscribed to all).

Runs :func:`bench_distributed.run_once` (LT, rendered, lockstep, recording on) alternately without and
with ``--live``; in the ``--live`` runs a :class:`flycam_tools.live_client.LiveClient` in a thread
subscribes to every channel and decodes nothing (it only counts), as Foxglove would take the frames.
Reports per N the median steps/s of each, their ratio, the CPU per step of the processes outside the
world/agents/recorder/render roles ("other": the live view, the launch script, the progress line)
and how many steps and messages the client received.

    source launch_scripts/env.sh
    python benchmarks/bench_live_view.py                  # N = 6 and 12, 200 steps, 3 pairs each
    python benchmarks/bench_live_view.py --n 6 --repeats 5
"""

from __future__ import annotations

import argparse
import pathlib
import socket
import statistics
import sys
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from bench_distributed import RunResult, run_once

from flycam_tools.live_client import LiveClient

PERIOD_NS = 40_000_000


@dataclass
class ClientCount:
    """What the benchmark's client received."""

    messages: int = 0
    steps: int = 0
    connected: bool = False


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _client(port: int, count: ClientCount) -> None:
    try:
        client = LiveClient.open(f"ws://127.0.0.1:{port}", timeout_s=180)
        client.wait_for_channels(["/tf", "/flycam/markers"], timeout_s=60)
        client.subscribe()
        count.connected = True
        steps: set[int] = set()

        def seen(message: object) -> bool:
            count.messages += 1
            steps.add(message.log_time_ns // PERIOD_NS)  # type: ignore[attr-defined]
            return False
        client.read(seen, timeout_s=1800)
        count.steps = len(steps)
    except (OSError, TimeoutError) as err:
        print(f"bench_live_view: client: {err}", file=sys.stderr)


def pair(n: int, steps: int, root: pathlib.Path, index: int) -> tuple[RunResult, RunResult, ClientCount]:
    """One run without and one with the live view (and a client)."""
    plain = run_once(n, steps, "default", root / f"n{n}-{index}-plain")
    port = _free_port()
    count = ClientCount()
    thread = threading.Thread(target=_client, args=(port, count), daemon=True)
    thread.start()
    live = run_once(n, steps, "default", root / f"n{n}-{index}-live", extra=["--live-port", str(port)])
    thread.join(timeout=60)
    return plain, live, count


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=[6, 12], help="formation sizes (default 6 12)")
    parser.add_argument("--steps", type=int, default=200, help="steps per run (default 200)")
    parser.add_argument("--repeats", type=int, default=3, help="pairs of runs per N (default 3)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="flycam-bench-live-") as tmp:
        root = pathlib.Path(tmp)
        for n in args.n:
            plain_rates, live_rates, other_plain, other_live = [], [], [], []
            for index in range(args.repeats):
                plain, live, count = pair(n, args.steps, root, index)
                print(f"N={n} pair {index + 1}: without {plain.steps_per_s:.2f} steps/s, with {live.steps_per_s:.2f}"
                      f" steps/s; client {'connected' if count.connected else 'NOT connected'}, {count.steps} steps, "
                      f"{count.messages} messages; load {plain.load_average:.2f}/{live.load_average:.2f}"
                      f"{'; ' + plain.error + live.error if plain.error or live.error else ''}", flush=True)
                plain_rates.append(plain.steps_per_s)
                live_rates.append(live.steps_per_s)
                other_plain.append(plain.cpu_ms_per_step.get("other", float("nan")))
                other_live.append(live.cpu_ms_per_step.get("other", float("nan")))
            without, with_live = statistics.median(plain_rates), statistics.median(live_rates)
            print(f"N={n}: median steps/s without {without:.2f}, with the live view {with_live:.2f} "
                  f"({100 * (with_live / without - 1):+.1f} %); CPU of 'other' per step "
                  f"{statistics.median(other_plain):.2f} -> {statistics.median(other_live):.2f} ms", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
