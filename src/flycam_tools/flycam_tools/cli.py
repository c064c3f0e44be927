"""Command-line pieces shared by flycam-sim, flycam-scenario and the launch scripts.

The scenario options are the same everywhere::

    [--scenario FILE|lt|st|t1|t2] [--trajectory LT|ST|T1|T2|FILE] [--n N] [--seed S]
    [--camera rendered|projection] [--heading goal|velocity|hold] [--mount locked|follow|rigid]
    [--set name=value ...]

Flags override the file; ``--set`` overrides everything. ``flycam-scenario`` resolves them
into one validated params file that every process of a distributed run then reads.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

from flycam_agent.common.scenario import (
    CAMERA_MODES,
    CAMERA_MOUNTS,
    HEADING_MODES,
    Scenario,
    ScenarioError,
    load_scenario,
    scenario_to_yaml,
)
from flycam_world.core.trajectories import load_trajectory

__all__ = ["add_scenario_arguments", "check_world", "main", "scenario_from_args"]


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the scenario options to ``parser``."""
    group = parser.add_argument_group("scenario")
    group.add_argument("--scenario", default=None,
                       help="scenario params YAML, or a preset: lt, st, t1, t2 (default: lt)")
    group.add_argument("--trajectory", default=None, help="LT, ST, T1, T2 or a trajectory CSV file")
    group.add_argument("--n", type=int, default=None, dest="n_cameras", help="number of flying cameras N")
    group.add_argument("--seed", type=int, default=None, help="seed of every random draw")
    group.add_argument("--camera", choices=CAMERA_MODES, default=None, dest="camera_mode", help="camera mode")
    group.add_argument("--heading", choices=HEADING_MODES, default=None, dest="heading_mode", help="heading mode")
    group.add_argument("--mount", choices=CAMERA_MOUNTS, default=None, dest="camera_mount",
                       help="camera mount: locked (stabilised gimbal, the paper), follow (yaw with the body), rigid")
    group.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="assignments",
                       help="override any scenario value (repeatable), e.g. --set alpha=0.1")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The validated scenario of parsed options (raises ScenarioError)."""
    overrides: dict[str, Any] = {}
    for name in ("trajectory", "n_cameras", "seed", "camera_mode", "heading_mode", "camera_mount"):
        value = getattr(args, name)
        if value is not None:
            overrides[name] = value
    scenario = load_scenario(args.scenario, overrides=overrides, assignments=args.assignments)
    check_world(scenario)
    return scenario


def check_world(scenario: Scenario) -> None:
    """Raise ScenarioError for an unknown or bad trajectory, or more steps than it has.

    Imports no pybullet (whose import prints a banner on stdout): the launch script reads values
    from this command's stdout.
    """
    try:
        trajectory = load_trajectory(scenario.trajectory)
    except ValueError as err:
        raise ScenarioError(f"scenario: {err}") from err
    if scenario.steps > trajectory.steps:
        raise ScenarioError(
            f"scenario value steps={scenario.steps} exceeds the {trajectory.steps} steps of trajectory "
            f"{scenario.trajectory!r}"
        )


def main(argv: Sequence[str] | None = None) -> int:
    """``flycam-scenario``: validate and resolve scenario options into one params file."""
    parser = argparse.ArgumentParser(
        prog="flycam-scenario",
        description="Validate a flycam scenario and write the resolved params file (or print it).",
    )
    add_scenario_arguments(parser)
    parser.add_argument("--out", type=pathlib.Path, default=None, help="file to write (default: stdout)")
    parser.add_argument("--get", default=None, metavar="NAME", help="print one resolved value instead")
    args = parser.parse_args(argv)
    try:
        scenario = scenario_from_args(args)
        if args.get is not None:
            if args.get not in scenario.as_dict():
                raise ScenarioError(f"unknown scenario key {args.get!r}")
            value = scenario.as_dict()[args.get]
            print(str(value).lower() if isinstance(value, bool) else value)
            return 0
    except ScenarioError as err:
        print(f"flycam-scenario: error: {err}", file=sys.stderr)
        return 2
    text = scenario_to_yaml(scenario)
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
