"""The candidate search of ``tracking: robust`` (docs/EXPERIMENTS.md, "Beyond the paper (d)").

Runs a few short cases with the reference loop (projection camera) for one setting of the robust
mode's gains (the keyword defaults of :class:`flycam_agent.core.robust.RobustTracking`, set in each
worker) and prints per case: mean and min view ratio, the longest run of steps with a view lost,
the median target offset [px] of the detecting cameras and the formation-speed swing.

    python benchmarks/robust_search.py --case T2:10:3000 --case turn_l12:6 --set centre_gain=0.004 --jobs 2
    python benchmarks/robust_search.py --paper --case T2:10:3000       # the paper's law on the same cases

Only training cases (LT, ST, T1, T2 and flycam_world.core.generated.TRAINING_PATHS) may be searched on.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np


def _init(gains: dict[str, float]) -> None:
    from flycam_agent.core import robust

    defaults = dict(robust.RobustTracking.__init__.__kwdefaults__ or {})
    unknown = set(gains) - set(defaults)
    if unknown:
        raise SystemExit(f"unknown gains {sorted(unknown)}; known: {sorted(defaults)}")
    defaults.update(gains)
    robust.RobustTracking.__init__.__kwdefaults__ = defaults


def run_case(case: str, tracking: str, extra: dict[str, Any], backend: str, lag: float) -> dict[str, Any]:
    from flycam_agent.common.scenario import load_scenario
    from flycam_tools.figures import longest_loss
    from flycam_tools.metrics import formation_speed, view_ratio
    from flycam_tools.reference import run_reference

    parts = case.split(":")
    trajectory, n = parts[0], int(parts[1])
    steps = int(parts[2]) if len(parts) > 2 else 0
    start = float(parts[3]) if len(parts) > 3 else 2.0
    scenario = load_scenario("t1", overrides={"trajectory": trajectory, "n_cameras": n, "steps": steps,
                                               "start_speed": start, "camera_mode": "projection",
                                               "tracking": tracking, **extra})
    began = time.perf_counter()
    arrays = run_reference(scenario, backend=backend, lag_time_constant=lag)
    ratio = view_ratio(arrays.ground_truth_series())
    uv = arrays.detection_uv
    offset = np.hypot(uv[..., 0], uv[..., 1])
    drones, target = formation_speed(arrays.ground_truth_series())
    return {"case": case, "mean": round(float(ratio.mean()), 3), "min": round(float(ratio.min()), 3),
            "longest_loss": longest_loss(ratio),
            "median_offset_px": round(float(np.nanmedian(offset)), 1) if np.any(np.isfinite(offset)) else None,
            "p95_offset_px": round(float(np.nanpercentile(offset, 95)), 1) if np.any(np.isfinite(offset)) else None,
            "speed_err_rms": round(float(np.sqrt(np.mean((drones - target) ** 2))), 2),
            "seconds": round(time.perf_counter() - began, 1)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", action="append", required=True, help="TRAJ:N[:STEPS[:START_SPEED]]")
    parser.add_argument("--set", action="append", default=[], help="gain=value (RobustTracking keyword)")
    parser.add_argument("--scenario", action="append", default=[], help="key=value scenario override")
    parser.add_argument("--paper", action="store_true", help="tracking: paper instead of robust")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--backend", default="pybullet", help="world: pybullet (the sweeps') or kinematic (screening)")
    parser.add_argument("--lag", type=float, default=0.0, help="kinematic world's lag time constant [s]")
    args = parser.parse_args()
    gains = {k: float(v) for k, v in (item.split("=", 1) for item in args.set)}
    extra: dict[str, Any] = {}
    for item in args.scenario:
        key, value = item.split("=", 1)
        extra[key] = json.loads(value) if value[:1].isdigit() or value[:1] in "-[" else value
    tracking = "paper" if args.paper else "robust"
    with ProcessPoolExecutor(max_workers=args.jobs, initializer=_init, initargs=(gains,)) as pool:
        futures = [pool.submit(run_case, case, tracking, extra, args.backend, args.lag) for case in args.case]
        for future in futures:
            print(json.dumps({"tracking": tracking, "backend": args.backend, **gains, **extra, **future.result()}),
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
