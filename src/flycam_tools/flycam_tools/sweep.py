"""``flycam-sweep``: run a grid of scenarios with the reference loop on every CPU core.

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
(CSV, one row per run: the grid values, then the measures) is written at the end.

    flycam-sweep SWEEP.yaml [--cache DIR] [--out TABLE.csv] [--jobs J] [--dry-run]
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import itertools
import json
import os
import pathlib
import sys
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from importlib import resources
from typing import Any

import yaml

import flycam_tools
from flycam_agent.common.scenario import Scenario, ScenarioError, from_mapping, load_scenario
from flycam_tools.cli import OneLineParser
from flycam_tools.errors import FlycamError
from flycam_tools.metrics import SUMMARY_KEYS, neighbour_pairs, summarise
from flycam_tools.reference import run_reference

__all__ = ["Sweep", "SweepError", "cache_key", "load_sweep", "main", "run_sweep", "sweep_file"]

PROG = "flycam-sweep"
DEFAULT_CACHE = pathlib.Path("runs") / "sweep-cache"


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


def _run_one(scenario_values: dict[str, Any], target: str) -> str:
    """Worker: run one scenario with the reference loop and store its result (atomically)."""
    scenario = from_mapping(scenario_values, source="sweep")
    arrays = run_reference(scenario)
    summary = summarise(arrays.ground_truth_series(), arrays.detection_series(),
                        neighbour_pairs=neighbour_pairs(scenario.n_cameras, scenario.neighbours))
    summary["scenario"] = scenario.as_dict()
    summary["version"] = flycam_tools.__version__
    path = pathlib.Path(target)
    tmp = path.with_name(path.name + f".{os.getpid()}.partial")
    tmp.write_text(json.dumps(summary) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return target


def _progress(total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=PROG, unit="run", file=sys.stderr, disable=not sys.stderr.isatty())


def run_sweep(sweep: Sweep, *, cache: pathlib.Path, jobs: int | None = None) -> list[dict[str, Any]]:
    """Run every run of ``sweep`` not yet in ``cache``; return the results in grid order."""
    cache.mkdir(parents=True, exist_ok=True)
    targets = [cache / f"{cache_key(scenario)}.json" for _, scenario in sweep.runs]
    todo = [(scenario, target) for (_, scenario), target in zip(sweep.runs, targets, strict=True)
            if not target.is_file()]
    workers = max(1, jobs if jobs else (os.cpu_count() or 1))
    print(f"{PROG}: {sweep.name}: {len(sweep.runs)} runs, {len(sweep.runs) - len(todo)} cached, "
          f"{len(todo)} to run on {min(workers, max(len(todo), 1))} processes", file=sys.stderr)
    if todo:
        with _progress(len(todo)) as bar, ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_run_one, scenario.as_dict(), str(target)) for scenario, target in todo]
            for future in as_completed(futures):
                future.result()
                bar.update(1)
    return [json.loads(target.read_text(encoding="utf-8")) for target in targets]


def write_table(sweep: Sweep, results: Iterable[dict[str, Any]], out: pathlib.Path) -> None:
    """One CSV row per run: the grid values, then the summary measures."""
    measures = [key for key in SUMMARY_KEYS if key not in sweep.axes]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".partial")
    with tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow([*sweep.axes, *measures])
        for (values, _), result in zip(sweep.runs, results, strict=True):
            writer.writerow([*(values[a] for a in sweep.axes), *(result.get(m) for m in measures)])
    os.replace(tmp, out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog=PROG, description="Run a grid of flycam scenarios (reference loop).")
    parser.add_argument("sweep", help="sweep YAML file, or the name of a shipped sweep (flycam_tools/sweeps/)")
    parser.add_argument("--cache", type=pathlib.Path, default=DEFAULT_CACHE, help=f"result cache ({DEFAULT_CACHE})")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="table CSV (default: CACHE/../NAME.csv)")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: all CPU cores)")
    parser.add_argument("--dry-run", action="store_true", help="only list the runs and what is cached")
    args = parser.parse_args(argv)
    try:
        sweep = load_sweep(args.sweep)
        if args.dry_run:
            for values, scenario in sweep.runs:
                cached = (args.cache / f"{cache_key(scenario)}.json").is_file()
                print(f"{'cached ' if cached else 'to run '} {values}")
            return 0
        results = run_sweep(sweep, cache=args.cache, jobs=args.jobs)
        out = args.out if args.out is not None else args.cache.parent / f"{sweep.name}.csv"
        write_table(sweep, results, out)
    except FlycamError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; finished runs are cached", file=sys.stderr)
        return 130
    print(f"{PROG}: {sweep.name}: table {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
