"""Command-line entry points of flycam_px4: the two nodes, and the SIH homes for run_px4.sh.

``flycam-px4-bridge`` and ``flycam-px4-scene`` start the ROS nodes of :mod:`flycam_px4.ros.bridge` and
:mod:`flycam_px4.ros.scene`; before that, ``--help`` prints the node's usage, and a machine without
``px4_msgs`` gets one line saying so (the nodes import it; docs/PX4.md, "Installing PX4")::

    flycam-px4-bridge --ros-args --params-file scenario.yaml -r __ns:=/fc3
    python -m flycam_px4.cli homes --scenario runs/x/scenario.yaml   # "<id> <lat deg> <lon deg>" per drone

The homes are float32 as PX4 stores them (:func:`flycam_px4.core.homes.sih_home`), printed so that
``param set`` reads them back exactly.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from flycam_agent.common.scenario import ScenarioError, load_scenario
from flycam_px4.core.plan import drone_plans

__all__ = ["bridge", "homes", "main", "scene"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


_BRIDGE_USAGE = """usage: flycam-px4-bridge --ros-args --params-file SCENARIO.yaml -r __ns:=/fc<i> [-p name:=value ...]

The drone side of the flycam contract on one PX4 vehicle (docs/PX4.md): fc<i>/odom and
fc<i>/camera/mounting from PX4's odometry, fc<i>/goal as PX4 trajectory setpoints, the mission
(arm, offboard, climb, ready, rolling start, hold, land) and its safety. Parameters besides the
scenario: px4_namespace (/px4_{i}), target_system (MAV_SYS_ID; SITL: i + 1), stream_rate (20 Hz),
geofence_radius (1000 m), acceleration_feedforward (true). SIGINT/SIGTERM land the vehicle first."""

_SCENE_USAGE = """usage: flycam-px4-scene --ros-args --params-file SCENARIO.yaml [-p name:=value ...]

The world around PX4 SITL vehicles (docs/PX4.md): the mission clock, every drone's camera (rendered
from its PX4 pose, or the ideal detector), the proximity readings, the ground truth; it starts once
every agent, the recorder and every bridge is ready. Parameters besides the scenario: px4_namespace
(/px4_{i}), start_timeout (120 s), render_workers (-1: the machine's default), wait_for_recorder."""


def _node(prog: str, module: str, usage: str, argv: Sequence[str] | None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in ("-h", "--help"):
        try:
            print(usage)
        except BrokenPipeError:  # a closed stdout (| head): quiet, as the other flycam commands
            return 141
        return 0
    if importlib.util.find_spec("px4_msgs") is None:
        print(f"{prog}: error: px4_msgs is not importable: install PX4 and source launch_scripts/px4_env.sh "
              f"(make px4 says what is missing)", file=sys.stderr)
        return 2
    entry = importlib.import_module(module).main
    return int(entry([prog, *args]))


def bridge(argv: Sequence[str] | None = None) -> int:
    """Entry point ``flycam-px4-bridge``."""
    return _node("flycam-px4-bridge", "flycam_px4.ros.bridge", _BRIDGE_USAGE, argv)


def scene(argv: Sequence[str] | None = None) -> int:
    """Entry point ``flycam-px4-scene``."""
    return _node("flycam-px4-scene", "flycam_px4.ros.scene", _SCENE_USAGE, argv)


def homes(argv: Sequence[str] | None = None) -> int:
    """Print each drone's SIH home, one line per drone: ``<id> <lat deg> <lon deg>``; a bad scenario is one line."""
    parser = _Parser(prog="flycam-px4-homes", description="SIH home coordinates of every drone of a scenario")
    parser.add_argument("--scenario", required=True, type=Path, help="resolved scenario params YAML")
    args = parser.parse_args(argv)
    try:
        plans = drone_plans(load_scenario(args.scenario))
    except (ScenarioError, ValueError, OSError) as err:
        print(f"flycam-px4-homes: error: {err}", file=sys.stderr)
        return 2
    for i, plan in plans.items():
        print(f"{i} {plan.home.lat_deg!r} {plan.home.lon_deg!r}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m flycam_px4.cli homes ...``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] != "homes":
        print("usage: python -m flycam_px4.cli homes --scenario FILE", file=sys.stderr)
        return 2
    return homes(args[1:])


if __name__ == "__main__":
    raise SystemExit(main())
