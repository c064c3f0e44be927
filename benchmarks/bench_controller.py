"""Benchmark: the SE(3) controller and quadrotor update, per drone against vectorised over all drones.

    python benchmarks/bench_controller.py [--n 6 12] [--steps 100] [--repeat 3]

For each N, a pybullet client with N drones in a ring at 10 m, flying goals that move at
3 m/s along x (what a formation on LT roughly does; the drones start at rest, so the first
steps saturate rotors), is stepped with ``run_control_step`` (10 physics sub-steps per 40 ms
control step). Printed, in ms per control step (best and median over the repeats):

- ``control step``: the whole ``run_control_step`` (state reads, controller, rotor limits,
  pybullet force/torque calls, ``stepSimulation``);
- ``controller``: the controller and rotor limits alone on the states of the last step
  (``se3_control`` + ``limit_wrench`` per drone, or the batch functions), times 10 sub-steps;
- ``pybullet I/O``: the state reads and force/torque applies of one control step alone (no
  controller, no ``stepSimulation``): per drone as ``Quadrotor.state`` and ``apply_control``
  do them, or as the vectorised step does (positional arguments, one array for all states).

Both paths give the same numbers bit for bit (test/unit/test_world_se3.py); the benchmark checks
that the final states agree, and says so. Not a test: it prints figures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

import numpy as np
import pybullet as p

from flycam_world.core import quadrotor as quad
from flycam_world.core.quadrotor import Quadrotor, TrackingSetpoint, configure_physics, physics_period, run_control_step
from flycam_world.core.se3 import QuadrotorParams, limit_wrench, se3_control

try:
    from flycam_world.core.quadrotor import rotations_of_quaternions
    from flycam_world.core.se3 import _matvec_rows, _transpose_rows
except ImportError:  # before the vectorised controller
    pass

CONTROL_PERIOD_S = 0.04
SUBSTEPS = 10
SPEED_M_S = 3.0
RADIUS_M = 4.0
ALTITUDE_M = 10.0
HAS_BATCH = hasattr(quad, "VECTORISED_CONTROL")


def _fly(n: int, steps: int, vectorised: bool) -> tuple[list[float], np.ndarray, Callable[[], float]]:
    """Fly ``steps`` control steps; return the ms of each step, the final states and a controller timer."""
    cid = p.connect(p.DIRECT)
    try:
        configure_physics(cid, physics_period(CONTROL_PERIOD_S, SUBSTEPS))
        params = QuadrotorParams()
        angles = [2.0 * math.pi * i / n for i in range(n)]
        starts = [np.array([RADIUS_M * math.cos(a), RADIUS_M * math.sin(a), ALTITUDE_M]) for a in angles]
        drones = [Quadrotor(cid, params, position=s, yaw=a + math.pi) for s, a in zip(starts, angles, strict=True)]
        velocity = np.array([SPEED_M_S, 0.0, 0.0])
        kwargs = {"vectorised": vectorised} if HAS_BATCH else {}
        times = []
        for k in range(steps):
            setpoints = [
                TrackingSetpoint(
                    position=s + velocity * CONTROL_PERIOD_S * (k + 1), velocity=velocity, heading=-s * [1, 1, 0]
                )
                for s in starts
            ]
            t0 = time.perf_counter()
            run_control_step(
                cid, drones, setpoints, control_period=CONTROL_PERIOD_S, physics_substeps=SUBSTEPS, **kwargs
            )
            times.append(1000.0 * (time.perf_counter() - t0))
        states = [d.state() for d in drones]
        final = np.array(
            [np.concatenate([s.position, s.velocity, s.rotation.ravel(), s.angular_velocity]) for s in states]
        )
        final = np.hstack([final, np.array([d.last_rotor_thrusts for d in drones])])
        timer = _controller_timer(states, setpoints, params, vectorised)
        return times, final, timer
    finally:
        p.disconnect(physicsClientId=cid)


def _controller_timer(states: list, setpoints: list[TrackingSetpoint], params: QuadrotorParams,
                      vectorised: bool) -> Callable[[], float]:
    """A function that times one control step's worth (10 sub-steps) of the controller alone [ms]."""
    if vectorised:
        from flycam_world.core.se3 import limit_wrench_batch, se3_control_batch

        pos = np.array([s.position for s in states])
        vel = np.array([s.velocity for s in states])
        rot = np.array([s.rotation for s in states])
        omega = np.array([s.angular_velocity for s in states])
        goal = np.array([sp.position for sp in setpoints])
        goal_v = np.array([sp.velocity for sp in setpoints])
        goal_a = np.array([sp.acceleration for sp in setpoints])
        heading = np.array([sp.heading for sp in setpoints])
        accel = np.zeros_like(pos)

        def run() -> float:
            t0 = time.perf_counter()
            for _ in range(SUBSTEPS):
                thrust, moment = se3_control_batch(pos, vel, rot, omega, goal, goal_v, goal_a, heading, params,
                                                   acceleration=accel)
                limit_wrench_batch(thrust, moment, params)
            return 1000.0 * (time.perf_counter() - t0)

        return run

    def run_scalar() -> float:
        t0 = time.perf_counter()
        for _ in range(SUBSTEPS):
            for state, sp in zip(states, setpoints, strict=True):
                thrust, moment = se3_control(state, sp.position, sp.velocity, sp.acceleration, sp.heading, params,
                                             acceleration=np.zeros(3))
                limit_wrench(thrust, moment, params)
        return 1000.0 * (time.perf_counter() - t0)

    return run_scalar


def _io_ms(n: int, vectorised: bool, repeat: int = 50) -> float:
    """Best ms of the pybullet reads and applies of one control step (N drones, 10 sub-steps)."""
    cid = p.connect(p.DIRECT)
    try:
        configure_physics(cid, physics_period(CONTROL_PERIOD_S, SUBSTEPS))
        drones = [Quadrotor(cid, QuadrotorParams(), position=np.array([3.0 * i, 0.0, 10.0])) for i in range(n)]
        force = np.array([0.0, 0.0, 40.0])
        torque = np.zeros(3)
        best = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            for _ in range(SUBSTEPS):
                if not vectorised:
                    for d in drones:
                        state = d.state()
                        p.applyExternalForce(d.body_id, -1, force.tolist(), state.position.tolist(), p.WORLD_FRAME,
                                             physicsClientId=cid)
                        p.applyExternalTorque(d.body_id, -1, torque.tolist(), p.WORLD_FRAME, physicsClientId=cid)
                    continue
                positions, rows = [], []
                for d in drones:
                    position, quaternion = p.getBasePositionAndOrientation(d.body_id, cid)
                    linear, angular = p.getBaseVelocity(d.body_id, cid)
                    positions.append(position)
                    rows.append(position + quaternion + linear + angular)
                states = np.array(rows, dtype=float)
                rotation = rotations_of_quaternions(states[:, 3:7])
                _matvec_rows(_transpose_rows(rotation), states[:, 10:13])
                forces = np.tile(force, (n, 1)).tolist()
                torques = np.tile(torque, (n, 1)).tolist()
                for d, f, at, m in zip(drones, forces, positions, torques, strict=True):
                    p.applyExternalForce(d.body_id, -1, f, at, p.WORLD_FRAME, cid)
                    p.applyExternalTorque(d.body_id, -1, m, p.WORLD_FRAME, cid)
            best = min(best, 1000.0 * (time.perf_counter() - t0))
        return best
    finally:
        p.disconnect(physicsClientId=cid)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=[6, 12])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    paths = [False, True] if HAS_BATCH else [False]
    print(f"SE(3) controller + quadrotor update, {args.steps} control steps of {SUBSTEPS} sub-steps, "
          f"{args.repeat} repeats, ms per control step (best / median)")
    for n in args.n:
        finals = []
        for vectorised in paths:
            step_ms, ctrl_ms = [], []
            final = np.empty(0)
            for _ in range(args.repeat):
                times, final, timer = _fly(n, args.steps, vectorised)
                step_ms.append(statistics.mean(times))
                ctrl_ms.append(min(timer() for _ in range(20)))
            finals.append(final)
            name = "vectorised" if vectorised else "per drone"
            print(f"  N={n:3d} {name:10s}: control step {min(step_ms):6.2f} / {statistics.median(step_ms):6.2f} ms,"
                  f"  controller {min(ctrl_ms):6.2f} / {statistics.median(ctrl_ms):6.2f} ms,"
                  f"  pybullet I/O {_io_ms(n, vectorised):5.2f} ms (best)")
        if len(finals) == 2:
            same = np.array_equal(finals[0], finals[1])
            print(f"  N={n:3d} final positions, velocities, attitudes, rates, rotor thrusts bit-identical: {same}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
