"""Print each drone's SIH home for a scenario, one line per drone: ``<id> <lat deg> <lon deg>`` (run_px4.sh).

    python -m flycam_px4.homes_cli --scenario runs/x/scenario.yaml

The values are float32 as PX4 stores them (:func:`flycam_px4.core.homes.sih_home`), printed so that
``param set`` reads them back exactly. A bad scenario is one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from flycam_agent.common.scenario import ScenarioError, load_scenario
from flycam_px4.core.plan import drone_plans

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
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


if __name__ == "__main__":
    raise SystemExit(main())
