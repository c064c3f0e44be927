"""flycam-judge: measure a recorded run (SPEC 7) from its bag.

``flycam-judge BAG [--out DIR] [--no-figures]`` reads the bag with
:func:`flycam_tools.bag.read_run`, computes the measures of :mod:`flycam_tools.metrics`
and writes into DIR:

- ``report.json``: the :data:`~flycam_tools.metrics.SUMMARY_KEYS` scalars, ``missing_topics``,
  ``message_counts``, ``bag``, ``version`` and ``scenario`` (parsed YAML) when the bag has them,
  and ``figures``; the per-step series are in steps.csv (``series_file``);
- ``steps.csv``: one row per step, columns :data:`~flycam_tools.metrics.SERIES_COLUMNS`;
  an empty cell means "not measured" (e.g. no ground truth);
- ``ratio.png``, and with ground truth ``speeds.png``, ``formation.png``, ``top_view.png``.

The default DIR is ``<BAG>_judge`` beside the bag (``runs/lt6`` -> ``runs/lt6_judge``), so
several bags in one folder do not overwrite each other's results. A bag without
/flycam/ground_truth still gives the detection-based measures (the view-ratio keys are
null) and lists the topic as missing. Errors print one line
``flycam-judge: error: <message>`` on stderr and exit with code 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from flycam_tools.bag import GROUND_TRUTH_TOPIC, RunRecord, read_run
from flycam_tools.errors import BagError, FlycamError
from flycam_tools.metrics import SERIES_COLUMNS, SUMMARY_KEYS, formation_speed, summarise
from flycam_tools.plots import plot_formation, plot_ratios, plot_speeds, plot_top_view

__all__ = ["EXIT_ERROR", "default_output_dir", "main", "run", "text_summary"]

PROG = "flycam-judge"
EXIT_OK = 0
EXIT_ERROR = 2
OUTPUT_SUFFIX = "_judge"
REPORT_FILE = "report.json"
STEPS_FILE = "steps.csv"
MISSING_TOPICS_SHOWN = 4


def default_output_dir(bag: str | os.PathLike[str]) -> Path:
    """``<BAG>_judge`` beside the bag (for a bare ``run.mcap`` file: ``run_judge``)."""
    path = Path(bag)
    if not path.name:  # "." or "/": name the results after the real directory
        path = path.resolve()
    name = path.stem if path.is_file() else path.name
    return path.parent / f"{name}{OUTPUT_SUFFIX}"


def _scenario(record: RunRecord) -> object | None:
    text = record.scenario_yaml
    if text is None:
        return None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text  # keep what the recorder stored, even if it is not valid YAML


def _cell(value: float | int | None) -> str:
    return "" if value is None else repr(value)


def _write_steps_csv(path: Path, series: dict[str, list[Any]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(SERIES_COLUMNS)
        for row in zip(*(series[c] for c in SERIES_COLUMNS), strict=True):
            writer.writerow([_cell(v) for v in row])


def _figures(record: RunRecord, out: Path, series: dict[str, list[Any]]) -> list[str]:
    gt, det = record.ground_truth, record.detections
    name = record.path.name
    steps = np.asarray(series["step"], dtype=np.int64)

    def as_array(key: str) -> np.ndarray[Any, np.dtype[np.float64]] | None:
        values = series[key]
        return None if all(v is None for v in values) else np.array([np.nan if v is None else v for v in values])

    written = [
        plot_ratios(
            steps,
            {
                "view ratio (ground truth)": as_array("view_ratio"),
                "detection ratio": as_array("detection_ratio") if det is not None else None,
            },
            out / "ratio.png",
            title=f"Target view ratio: {name}",
        )
    ]
    if gt is not None:
        drones, target = formation_speed(gt)
        fe, cd = as_array("formation_error"), as_array("centre_distance")
        written.append(plot_speeds(gt.steps, drones, target, out / "speeds.png", title=f"Speeds: {name}"))
        if fe is not None and cd is not None:
            written.append(plot_formation(gt.steps, fe, cd, out / "formation.png", title=f"Formation: {name}"))
        written.append(
            plot_top_view(gt, out / "top_view.png", view_ratio=as_array("view_ratio"), title=f"Top view: {name}")
        )
    return [p.name for p in written]


def run(bag_dir: str | os.PathLike[str], output_dir: str | os.PathLike[str], *, figures: bool = True) -> dict[str, Any]:
    """Judge one bag: write report.json, steps.csv and the figures into ``output_dir``; return the report.

    Raises :class:`~flycam_tools.errors.FlycamError` (BagError for bag problems).
    """
    record = read_run(bag_dir)
    if record.ground_truth is None and record.detections is None:
        raise BagError(f"{record.path}: no {GROUND_TRUTH_TOPIC} and no detection messages: nothing to judge")
    try:
        summary = summarise(record.ground_truth, record.detections)
    except ValueError as err:
        raise BagError(f"{record.path}: cannot measure the run: {err}") from err
    series = summary.pop("series")
    out = Path(output_dir)
    report: dict[str, Any] = {key: summary[key] for key in SUMMARY_KEYS}
    report["missing_topics"] = list(record.missing_topics)
    report["message_counts"] = dict(sorted(record.message_counts.items()))
    report["bag"] = str(record.path)
    if record.version is not None:
        report["version"] = record.version
    scenario = _scenario(record)
    if scenario is not None:
        report["scenario"] = scenario
    report["series_file"] = STEPS_FILE
    try:
        out.mkdir(parents=True, exist_ok=True)
        _write_steps_csv(out / STEPS_FILE, series)
        report["figures"] = _figures(record, out, series) if figures else []
        (out / REPORT_FILE).write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    except OSError as err:
        raise FlycamError(f"{out}: cannot write the results: {err.strerror or err}") from err
    return report


def _fmt(value: float | None, unit: str = "", digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}{unit}"


def text_summary(report: dict[str, Any], output_dir: str | os.PathLike[str]) -> str:
    """A few lines for the terminal: the view ratio (mean, min) first."""
    first = report["first_step_below_one"]
    below = (
        ""
        if report["view_ratio_mean"] is None
        else ("never below 1" if first is None else f"first below 1 at step {first}")
    )
    missing = report["missing_topics"]
    missing_text = (
        "none"
        if not missing
        else (
            ", ".join(missing[:MISSING_TOPICS_SHOWN])
            + (f" (+{len(missing) - MISSING_TOPICS_SHOWN} more)" if len(missing) > MISSING_TOPICS_SHOWN else "")
        )
    )
    lines = [
        f"view ratio       mean {_fmt(report['view_ratio_mean'])}  min {_fmt(report['view_ratio_min'])}"
        + (f"  ({below})" if below else ""),
        f"detection ratio  mean {_fmt(report['detection_ratio_mean'])}  min {_fmt(report['detection_ratio_min'])}",
        f"formation error  mean {_fmt(report['formation_error_mean'], ' m')}  "
        f"max {_fmt(report['formation_error_max'], ' m')};  centre to target mean "
        f"{_fmt(report['centre_distance_mean'], ' m', 2)}  max {_fmt(report['centre_distance_max'], ' m', 2)}",
        f"speed            formation {_fmt(report['formation_speed_mean'], ' m/s', 2)}  "
        f"target {_fmt(report['target_speed_mean'], ' m/s', 2)}",
        f"{report['steps']} steps, {report['n_cameras']} cameras; missing topics: {missing_text}",
        f"results in {output_dir}",
    ]
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Measure a recorded flycam run (view ratio, detection ratio, formation error, "
        "centre distance, speeds) and write report.json, steps.csv and figures.",
    )
    parser.add_argument("bag", metavar="BAG", help="run bag: a rosbag2 directory (or a bare .mcap file)")
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help=f"output directory (default: <BAG>{OUTPUT_SUFFIX} beside the bag, "
        f"e.g. runs/lt6 -> runs/lt6{OUTPUT_SUFFIX})",
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument(
        "--summary", default=None, metavar="FILE",
        help="also write FILE (summary.json): the summary keys and the scenario, as flycam-sim writes them",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit code (0, or 2 on any error)."""
    args = _parser().parse_args(argv)
    out = Path(args.out) if args.out is not None else default_output_dir(args.bag)
    try:
        report = run(args.bag, out, figures=not args.no_figures)
    except FlycamError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return EXIT_ERROR
    if args.summary is not None:
        summary = {key: report[key] for key in SUMMARY_KEYS}
        summary["scenario"] = report.get("scenario")
        try:
            Path(args.summary).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        except OSError as err:
            print(f"{PROG}: error: cannot write {args.summary}: {err.strerror}", file=sys.stderr)
            return EXIT_ERROR
    print(text_summary(report, out))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
