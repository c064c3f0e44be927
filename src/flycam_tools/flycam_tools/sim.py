"""``flycam-sim``: run one scenario in a single process (the reference loop) and measure it.

    flycam-sim [--scenario FILE|lt|st|t1|t2] [--trajectory LT|ST|T1|T2|FILE] [--n N] [--seed S]
               [--camera rendered|projection] [--heading goal|velocity|hold] [--set name=value ...]
               --out DIR [--overwrite]

Writes ``DIR/run.npz`` (per-step ground truth, detections and agent outputs, see
:class:`~flycam_tools.reference.RunArrays`), ``DIR/scenario.yaml`` (the resolved scenario) and
``DIR/summary.json`` (the judge's measures: ``view_ratio_mean``, ``view_ratio_min``, ``steps``,
``n_cameras``, ..., and ``scenario``, the full resolved parameters), then prints one line.
A DIR that is not empty is refused unless ``--overwrite`` is given. Files are written into a
staging folder and moved into DIR at the end, so an interrupted run leaves nothing behind.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from flycam_agent.common.scenario import Scenario, ScenarioError, scenario_to_yaml
from flycam_tools.cli import OneLineParser, add_scenario_arguments, scenario_from_args
from flycam_tools.errors import FlycamError
from flycam_tools.metrics import neighbour_pairs, summarise
from flycam_tools.outputs import OVERWRITE_OPTION, check_output_dir, staged_output
from flycam_tools.reference import RunArrays, run_reference

__all__ = ["main", "run", "summary_of"]

PROG = "flycam-sim"
OWNED_FILES = ("scenario.yaml", "run.npz", "summary.json")


def summary_of(arrays: RunArrays, scenario: Scenario) -> dict[str, Any]:
    """summary.json content: the judge's summary keys, plus the resolved scenario."""
    summary = summarise(arrays.ground_truth_series(), arrays.detection_series(),
                        neighbour_pairs=neighbour_pairs(scenario.n_cameras, scenario.neighbours))
    summary.pop("series")
    summary["scenario"] = scenario.as_dict()
    return summary


def run(scenario: Scenario, output_dir: str | os.PathLike[str], *, progress: bool = False) -> dict[str, Any]:
    """Run ``scenario``, write the outputs into ``output_dir``, return the summary."""
    out = pathlib.Path(output_dir)
    bar: Any = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc=f"{scenario.trajectory} N={scenario.n_cameras}", unit="step", file=sys.stderr)

    def on_step(k: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(1)

    try:
        arrays = run_reference(scenario, on_step=on_step)
    finally:
        if bar is not None:
            bar.close()
    summary = summary_of(arrays, scenario)
    with staged_output(out, owned=OWNED_FILES) as stage:
        try:
            (stage / "scenario.yaml").write_text(scenario_to_yaml(scenario), encoding="utf-8")
            with (stage / "run.npz").open("wb") as handle:
                np.savez_compressed(handle, **arrays.as_npz_dict())
            (stage / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        except OSError as err:
            raise FlycamError(f"{out}: cannot write the results: {err.strerror or err}") from err
    return summary


def one_line(summary: dict[str, Any]) -> str:
    scenario = summary["scenario"]
    return (f"{PROG}: {scenario['trajectory']} N={summary['n_cameras']} heading={scenario['heading_mode']} "
            f"camera={scenario['camera_mode']} seed={scenario['seed']}: {summary['steps']} steps, view ratio "
            f"mean {summary['view_ratio_mean']:.4f} min {summary['view_ratio_min']:.4f}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0].replace("``", ""))
    add_scenario_arguments(parser)
    parser.add_argument("--out", required=True, type=pathlib.Path, help="output directory (new or empty)")
    parser.add_argument(OVERWRITE_OPTION, action="store_true",
                        help="write into a DIR that is not empty, replacing the results of an earlier run in it")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar on stderr (default: when stderr is a terminal)")
    args = parser.parse_args(argv)
    try:
        check_output_dir(args.out, overwrite=args.overwrite)
        scenario = scenario_from_args(args)
        progress = sys.stderr.isatty() if args.progress is None else args.progress
        summary = run(scenario, args.out, progress=progress)
    except (ScenarioError, FlycamError, ValueError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing written for this run", file=sys.stderr)
        return 130
    print(one_line(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
