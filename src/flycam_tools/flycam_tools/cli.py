"""Command-line pieces shared by flycam-sim, flycam-scenario and the launch scripts.

The scenario options are the same everywhere::

    [--scenario FILE|lt|st|t1|t2] [--trajectory LT|ST|T1|T2|FILE] [--n N] [--seed S]
    [--camera rendered|projection] [--heading goal|velocity|hold] [--mount locked|follow|rigid]
    [--set name=value ...]

Flags override the file; ``--set`` overrides everything. ``flycam-scenario`` resolves them
into one validated params file that every process of a distributed run then reads. An error
about a value typed on the command line names that option (``--n 2: scenario value
n_cameras=2 must be >= 3 ...``), one about a value of the file names the file.

:class:`OneLineParser` is the argument parser of every flycam tool: a bad option is one line
``<prog>: error: <what> (see --help)``, not argparse's usage block.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from flycam_agent.common.contract import CAMERA_MODES, CAMERA_MOUNTS, HEADING_MODES
from flycam_agent.common.scenario import Scenario, ScenarioError, load_scenario, scenario_to_yaml
from flycam_world.core.trajectories import load_trajectory

__all__ = ["OPTION_OF_FIELD", "OneLineParser", "add_scenario_arguments", "check_world", "main", "scenario_from_args"]

OPTION_OF_FIELD: dict[str, str] = {
    "trajectory": "--trajectory",
    "n_cameras": "--n",
    "seed": "--seed",
    "camera_mode": "--camera",
    "heading_mode": "--heading",
    "camera_mount": "--mount",
}
"""The scenario option of each scenario key that has one (the others are set with ``--set``)."""


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr, ``<prog>: error: <message> (see --help)``, exit 2."""

    def error(self, message: str) -> NoReturn:
        """Print the one line and exit with status 2 (argparse's convention for usage errors)."""
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see --help)\n")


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
    typed: dict[str, str] = {}
    for name, option in OPTION_OF_FIELD.items():
        value = getattr(args, name)
        if value is not None:
            overrides[name] = value
            typed[name] = f"{option} {value}"
    scenario = load_scenario(args.scenario, overrides=overrides, assignments=args.assignments, override_options=typed)
    origins = dict(typed)
    for text in args.assignments:  # the last --set of a key is the one that counts
        origins[text.partition("=")[0].strip()] = f"--set {text}"
    check_world(scenario, origins=origins)
    return scenario


def check_world(scenario: Scenario, *, origins: dict[str, str] | None = None) -> None:
    """Raise ScenarioError for an unknown or bad trajectory, or more steps than it has.

    ``origins`` maps a scenario key to the option that set it (``{"trajectory": "--trajectory X"}``);
    the error then starts with that option. Imports no pybullet (whose import prints a banner on
    stdout): the launch script reads values from this command's stdout.
    """
    where = origins or {}
    try:
        trajectory = load_trajectory(scenario.trajectory)
    except ValueError as err:
        raise ScenarioError(f"{where.get('trajectory', 'scenario')}: {err}", key="trajectory") from err
    if scenario.steps > trajectory.steps:
        origin = where.get("steps", where.get("trajectory", "scenario"))
        raise ScenarioError(
            f"{origin}: scenario value steps={scenario.steps} exceeds the {trajectory.steps} steps of trajectory "
            f"{scenario.trajectory!r}", key="steps"
        )


def main(argv: Sequence[str] | None = None) -> int:
    """``flycam-scenario``: validate and resolve scenario options into one params file.

    A leading ``--prog NAME`` (used by the launch scripts) makes the error lines start with NAME.
    """
    args_list = list(sys.argv[1:] if argv is None else argv)
    prog = "flycam-scenario"
    if args_list[:1] == ["--prog"] and len(args_list) >= 2:
        prog, args_list = args_list[1], args_list[2:]
    parser = OneLineParser(
        prog=prog,
        description="Validate a flycam scenario and write the resolved params file (or print it).",
    )
    add_scenario_arguments(parser)
    parser.add_argument("--out", type=pathlib.Path, default=None, help="file to write (default: stdout)")
    parser.add_argument("--get", default=None, metavar="NAME", help="print one resolved value instead")
    args = parser.parse_args(args_list)
    try:
        scenario = scenario_from_args(args)
        if args.get is not None:
            if args.get not in scenario.as_dict():
                raise ScenarioError(f"unknown scenario key {args.get!r}")
            value = scenario.as_dict()[args.get]
            print(str(value).lower() if isinstance(value, bool) else value)
            return 0
    except ScenarioError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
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
