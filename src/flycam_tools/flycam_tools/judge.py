"""flycam-judge: measure a recorded run (SPEC 7) from its bag.

``flycam-judge BAG [--out DIR] [--overwrite] [--no-figures]`` reads the bag with
:func:`flycam_tools.bag.read_run`, computes the measures of :mod:`flycam_tools.metrics`
and writes into DIR:

- ``report.json``: the :data:`~flycam_tools.metrics.SUMMARY_KEYS` scalars, ``run_status``
  (``"complete"``, ``"stopped at step k of K"``, or null for a bag that does not say),
  ``missing_topics``, ``message_counts``, ``bag``, ``run`` (the run's name in the figure titles),
  ``version`` and ``scenario`` (parsed YAML) when the bag has them, and ``figures``; the
  per-step series are in steps.csv (``series_file``);
- ``steps.csv``: one row per step, columns :data:`~flycam_tools.metrics.SERIES_COLUMNS`, then per
  camera ``visible_fc<i>`` (1 when the target centre is in camera i's image, from the ground
  truth) and ``detected_fc<i>`` (1 when camera i's detector reported the target); an empty cell
  means "not measured" (no ground truth, no detection message);
- ``ratio.png``, ``cameras.png`` (which camera had the target, step by step), and with ground
  truth ``speeds.png``, ``formation.png``, ``top_view.png``. Titles name the run: its folder,
  trajectory, N, heading and camera mode.

The default DIR is ``<BAG>_judge`` beside the bag (``runs/lt6`` -> ``runs/lt6_judge``), so
several bags in one folder do not overwrite each other's results. A DIR that is not empty is
refused unless ``--overwrite`` is given (which replaces the judge's own files in it). Results
are written into a staging folder and moved into DIR at the end: an error or Ctrl-C leaves
nothing half-written. A bag without /flycam/ground_truth still gives the detection-based
measures (the view-ratio keys are null) and lists the topic as missing. Errors print one line
``flycam-judge: error: <message>`` on stderr and exit with code 2; Ctrl-C prints one line and
exits 130.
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

from flycam_tools.bag import GROUND_TRUTH_TOPIC, RUN_COMPLETE, RunRecord, read_run
from flycam_tools.cli import OneLineParser
from flycam_tools.errors import BagError, FlycamError
from flycam_tools.metrics import (
    DETECTED,
    MISSING,
    SERIES_COLUMNS,
    SUMMARY_KEYS,
    formation_speed,
    neighbour_pairs,
    summarise,
    target_visible,
)
from flycam_tools.outputs import OVERWRITE_OPTION, beside_bag, check_output_dir, staged_output
from flycam_tools.plots import plot_camera_timeline, plot_formation, plot_ratios, plot_speeds, plot_top_view

__all__ = ["EXIT_ERROR", "EXIT_INTERRUPTED", "MEASURE_EXPLANATIONS", "camera_columns", "default_output_dir", "main",
           "run", "run_label", "text_summary"]

PROG = "flycam-judge"
EXIT_OK = 0
EXIT_ERROR = 2
EXIT_INTERRUPTED = 130
OUTPUT_SUFFIX = "_judge"
REPORT_FILE = "report.json"
STEPS_FILE = "steps.csv"
MISSING_TOPICS_SHOWN = 4
OWNED_FILES = (REPORT_FILE, STEPS_FILE, "*.png")
"""What the judge writes into DIR (replaced as a whole by ``--overwrite``)."""
BAG_FOLDER = "bag"  # run_formation.sh puts the bag in <run>/bag: the run is named after <run>

MEASURE_EXPLANATIONS: tuple[tuple[str, str], ...] = (
    ("view ratio", "share of the N cameras whose image contains the target centre (ground truth projection)"),
    ("detection ratio", "share of the N cameras whose own detector reported the target (their detection messages)"),
    ("formation error", "mean over ring neighbours i, j of | |x_i - x_j| - the same distance at step 0 | [m]: "
                        "how much the ring deformed"),
    ("centre to target", "horizontal distance from the formation's centroid (mean drone position) to the target [m]"),
    ("speed", "mean horizontal speed of the drones, and of the target [m/s]"),
)
"""One line per printed measure: what it is (each is computed per step k, then mean/min/max over the steps)."""


def default_output_dir(bag: str | os.PathLike[str]) -> Path:
    """``<BAG>_judge`` beside the bag (:func:`flycam_tools.outputs.beside_bag`)."""
    return beside_bag(bag, OUTPUT_SUFFIX)


def _scenario(record: RunRecord) -> object | None:
    text = record.scenario_yaml
    if text is None:
        return None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text  # keep what the recorder stored, even if it is not valid YAML


def _scenario_neighbours(record: RunRecord) -> int:
    """The run's ``neighbours`` (SPEC 4 graph) from the bag's scenario; 2 (the paper's ring) when unknown."""
    document = _scenario(record)
    try:
        value = document["/**"]["ros__parameters"]["neighbours"]  # type: ignore[index]
    except (KeyError, TypeError):
        return 2
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 2 and value % 2 == 0 else 2


def _cell(value: float | int | None) -> str:
    return "" if value is None else repr(value)


def camera_columns(record: RunRecord) -> dict[str, list[int | None]]:
    """Per-camera columns of steps.csv: ``visible_fc<i>`` then ``detected_fc<i>``, 1/0 per step, None if unknown.

    ``visible``: the target centre is in the camera's image (ground truth, as the view ratio counts
    it); ``detected``: the camera's detection message says DETECTED (None when it sent none).
    """
    gt, det = record.ground_truth, record.detections
    ref = gt if gt is not None else det
    if ref is None:
        return {}
    ids = [int(i) for i in ref.agent_ids]
    k = int(ref.steps.size)
    columns: dict[str, list[int | None]] = {}
    visible = target_visible(gt) if gt is not None else None
    for col, agent in enumerate(ids):
        columns[f"visible_fc{agent}"] = [None] * k if visible is None else [int(v) for v in visible[:, col]]
    for col, agent in enumerate(ids):
        if det is None:
            columns[f"detected_fc{agent}"] = [None] * k
        else:
            status = det.status[:, col]
            columns[f"detected_fc{agent}"] = [None if s == MISSING else int(s == DETECTED) for s in status]
    return columns


def _write_steps_csv(path: Path, series: dict[str, list[Any]], cameras: dict[str, list[int | None]]) -> None:
    columns = {**{c: series[c] for c in SERIES_COLUMNS}, **cameras}
    with path.open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(list(columns))
        for row in zip(*columns.values(), strict=True):
            writer.writerow([_cell(v) for v in row])


def _matrix(
    cameras: dict[str, list[int | None]], prefix: str, ids: Sequence[int]
) -> np.ndarray[Any, np.dtype[np.float64]]:
    """(K, N) float array of the per-camera columns ``<prefix><id>``; None -> NaN."""
    return np.array([[np.nan if v is None else float(v) for v in cameras[f"{prefix}{i}"]] for i in ids]).T


def run_label(record: RunRecord) -> str:
    """The run's name for titles: its folder, then trajectory, N, heading and camera mode from the scenario.

    E.g. ``"st8: ST, N = 8, heading hold, rendered"``; a run stopped early says so at the end.
    """
    path = record.path
    name = path.parent.name if path.name == BAG_FOLDER and path.parent.name else path.stem
    scenario = _scenario(record)
    values = scenario.get("/**", {}).get("ros__parameters", {}) if isinstance(scenario, dict) else {}
    values = values if isinstance(values, dict) else {}
    parts = []
    if "trajectory" in values:
        parts.append(str(values["trajectory"]))
    if "n_cameras" in values:
        parts.append(f"N = {values['n_cameras']}")
    if "heading_mode" in values:
        parts.append(f"heading {values['heading_mode']}")
    if "camera_mode" in values:
        parts.append(str(values["camera_mode"]))
    label = f"{name}: {', '.join(parts)}" if parts else name
    status = record.run_status
    return label if status in (None, RUN_COMPLETE) else f"{label} (run {status})"


def _figures(record: RunRecord, out: Path, series: dict[str, list[Any]], cameras: dict[str, list[int | None]],
             name: str) -> list[str]:
    gt, det = record.ground_truth, record.detections
    steps = np.asarray(series["step"], dtype=np.int64)
    ids = [int(i) for i in record.agent_ids]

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
        ),
        plot_camera_timeline(steps, ids, _matrix(cameras, "visible_fc", ids) if gt is not None else None,
                             _matrix(cameras, "detected_fc", ids) if det is not None else None,
                             out / "cameras.png", title=f"Which camera had the target: {name}"),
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
        pairs = neighbour_pairs(len(record.agent_ids), _scenario_neighbours(record))
        summary = summarise(record.ground_truth, record.detections, neighbour_pairs=pairs)
    except ValueError as err:
        raise BagError(f"{record.path}: cannot measure the run: {err}") from err
    series = summary.pop("series")
    cameras = camera_columns(record)
    out = Path(output_dir)
    report: dict[str, Any] = {key: summary[key] for key in SUMMARY_KEYS}
    report["run_status"] = record.run_status
    report["run"] = run_label(record)
    report["missing_topics"] = list(record.missing_topics)
    report["message_counts"] = dict(sorted(record.message_counts.items()))
    report["bag"] = str(record.path)
    if record.version is not None:
        report["version"] = record.version
    scenario = _scenario(record)
    if scenario is not None:
        report["scenario"] = scenario
    report["series_file"] = STEPS_FILE
    with staged_output(out, owned=OWNED_FILES) as stage:
        try:
            _write_steps_csv(stage / STEPS_FILE, series, cameras)
            report["figures"] = _figures(record, stage, series, cameras, report["run"]) if figures else []
            (stage / REPORT_FILE).write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")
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
    status = report.get("run_status")
    lines = [] if status in (None, RUN_COMPLETE) else [f"run {status}: the measures cover the recorded steps only"]
    lines += [
        f"view ratio        mean {_fmt(report['view_ratio_mean'])}  min {_fmt(report['view_ratio_min'])}"
        + (f"  ({below})" if below else ""),
        f"detection ratio   mean {_fmt(report['detection_ratio_mean'])}  min {_fmt(report['detection_ratio_min'])}",
        f"formation error   mean {_fmt(report['formation_error_mean'], ' m')}  "
        f"max {_fmt(report['formation_error_max'], ' m')}",
        f"centre to target  mean {_fmt(report['centre_distance_mean'], ' m', 2)}  "
        f"max {_fmt(report['centre_distance_max'], ' m', 2)}",
        f"speed             formation {_fmt(report['formation_speed_mean'], ' m/s', 2)}  "
        f"target {_fmt(report['target_speed_mean'], ' m/s', 2)}",
        f"{report['steps']} steps, {report['n_cameras']} cameras; missing topics: {missing_text}",
        "what these are (each per step k, then mean/min/max over the steps):",
        *(f"  {name}: {text}" for name, text in MEASURE_EXPLANATIONS),
        f"results in {output_dir}",
    ]
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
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
    parser.add_argument(OVERWRITE_OPTION, action="store_true",
                        help="write into a DIR that is not empty, replacing the judge's earlier results in it")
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
    summary_path = Path(args.summary) if args.summary is not None else None
    report: dict[str, Any] | None = None
    try:
        check_output_dir(out, overwrite=args.overwrite, typed=args.out is not None)
        if summary_path is not None and summary_path.exists() and not args.overwrite:
            raise FlycamError(f"--summary {summary_path}: exists already; pass {OVERWRITE_OPTION} to replace it")
        report = run(args.bag, out, figures=not args.no_figures)
        if summary_path is not None:
            _write_summary(summary_path, report)
    except FlycamError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        done = "" if report is None else f"; {out} is complete but {summary_path} was not written"
        print(f"{PROG}: interrupted{done or f'; nothing written to {out}'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(text_summary(report, out))
    return EXIT_OK


def _write_summary(path: Path, report: dict[str, Any]) -> None:
    """summary.json (the summary keys, run_status and scenario, as flycam-sim writes them), atomically."""
    summary = {key: report[key] for key in SUMMARY_KEYS}
    summary["run_status"] = report.get("run_status")
    summary["scenario"] = report.get("scenario")
    tmp = path.with_name(f".{path.name}.partial")
    try:
        tmp.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise FlycamError(f"cannot write {path}: {err.strerror or err}") from err


if __name__ == "__main__":
    sys.exit(main())
