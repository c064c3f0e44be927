"""The bridge's mission state machine against a fake PX4 vehicle (status sequence, commands, motion).

The fake vehicle answers like PX4 SITL did in the runs of docs/PX4.md: it reports pre-flight checks
passed, switches to offboard (nav_state 14) when asked while setpoints stream, arms, flies towards the
streamed position setpoint at a limited speed, switches to land (nav_state 18) when asked, descends and
disarms on the ground. Faults are injected by the tests.
"""

from __future__ import annotations

import numpy as np
import pytest

from flycam_px4.core.mission import (
    ARMING_STATE_ARMED,
    ARMING_STATE_DISARMED,
    NAV_STATE_AUTO_LAND,
    NAV_STATE_OFFBOARD,
    VEHICLE_CMD_COMPONENT_ARM_DISARM,
    VEHICLE_CMD_DO_SET_MODE,
    VEHICLE_CMD_NAV_LAND,
    Mission,
    MissionConfig,
    MissionOutput,
    Phase,
    VehicleReport,
)
from flycam_world.core.world import DroneGoal

DK = 0.04
TICK = 0.05  # the bridge's 20 Hz stream
NAV_LOITER = 4


class FakeVehicle:
    """A point-mass PX4 vehicle that obeys commands and setpoints (NED, z down, ground at z = 0)."""

    def __init__(self) -> None:
        self.position = np.array([0.2, -0.1, 0.0])
        self.velocity = np.zeros(3)
        self.nav_state = NAV_LOITER
        self.arming_state = ARMING_STATE_DISARMED
        self.failsafe = False
        self.setpoints = 0
        self.commands: list[int] = []
        self.target: np.ndarray | None = None

    def report(self) -> VehicleReport:
        return VehicleReport(self.nav_state, self.arming_state, self.failsafe, preflight_checks_pass=True)

    def take(self, out: MissionOutput) -> None:
        for command in out.commands:
            self.commands.append(command.command)
            if command.command == VEHICLE_CMD_DO_SET_MODE and self.setpoints >= 10:
                self.nav_state = NAV_STATE_OFFBOARD
            elif command.command == VEHICLE_CMD_COMPONENT_ARM_DISARM and command.param1 == 1.0:
                self.arming_state = ARMING_STATE_ARMED
            elif command.command == VEHICLE_CMD_NAV_LAND:
                self.nav_state = NAV_STATE_AUTO_LAND
        if out.setpoint is not None:
            self.setpoints += 1
            self.target = out.setpoint.position_ned

    def fly(self, dt: float, speed: float = 2.0) -> None:
        if self.arming_state != ARMING_STATE_ARMED:
            self.velocity = np.zeros(3)
            return
        if self.nav_state == NAV_STATE_AUTO_LAND:
            goal = np.array([self.position[0], self.position[1], 0.0])
        elif self.nav_state == NAV_STATE_OFFBOARD and self.target is not None:
            goal = self.target
        else:
            goal = self.position
        step = goal - self.position
        distance = float(np.linalg.norm(step))
        move = step if distance <= speed * dt else step / distance * speed * dt
        self.position = self.position + move
        self.velocity = move / dt
        if self.nav_state == NAV_STATE_AUTO_LAND and self.position[2] >= -1e-9:
            self.arming_state = ARMING_STATE_DISARMED  # PX4 disarms after landing


class Run:
    """Mission + vehicle on one simulated wall clock."""

    def __init__(self, **config: float) -> None:
        self.mission = Mission(MissionConfig(altitude=10.0, takeoff_yaw=1.5, **config), control_period=DK)
        self.vehicle = FakeVehicle()
        self.now = 0.0
        self.logs: list[tuple[str, str]] = []
        self.ready_at: float | None = None
        self.reporting = True

    def tick(self, seconds: float = TICK) -> MissionOutput:
        out = MissionOutput()
        end = self.now + seconds
        while self.now < end - 1e-9:
            self.now += TICK
            self.vehicle.fly(TICK)
            if self.reporting:
                self.mission.on_status(self.vehicle.report(), self.now)
                self.mission.on_odometry(self.vehicle.position, self.vehicle.velocity, 1.5, self.now)
            out = self.mission.tick(self.now)
            self.logs += out.logs
            if out.became_ready:
                self.ready_at = self.now
            self.vehicle.take(out)
        return out

    def until(self, phase: Phase, limit: float = 60.0) -> None:
        start = self.now
        while self.mission.phase is not phase:
            assert self.now - start < limit, f"still {self.mission.phase} after {limit} s; logs: {self.logs}"
            self.tick()


def _goal(x: float) -> DroneGoal:
    return DroneGoal(position=np.array([x, 0.0, 0.0]), velocity=np.array([2.0, 0.0, 0.0]),
                     heading=np.array([1.0, 0.0, 0.0]))


def test_take_off_to_the_takeoff_point_then_ready_once() -> None:
    run = Run()
    run.until(Phase.PREFLIGHT)
    assert run.mission.ground_ned is not None and np.allclose(run.mission.ground_ned, [0.2, -0.1, 0.0])
    run.until(Phase.ARMING)
    assert run.mission.origin_ned is not None and np.allclose(run.mission.origin_ned, [0.2, -0.1, -10.0])
    run.until(Phase.READY)
    assert VEHICLE_CMD_DO_SET_MODE in run.vehicle.commands and VEHICLE_CMD_COMPONENT_ARM_DISARM in run.vehicle.commands
    assert np.linalg.norm(run.vehicle.position - run.mission.origin_ned) <= 0.3
    assert run.ready_at is not None
    out = run.tick(1.0)
    assert not out.became_ready and out.setpoint is not None  # announced once, holding the point
    assert np.allclose(out.setpoint.position_ned, run.mission.origin_ned) and out.setpoint.yaw == 1.5
    assert not run.mission.publishing or run.mission.phase is Phase.READY


def test_goals_are_flown_from_the_takeoff_point_and_a_silent_agent_gets_a_position_hold() -> None:
    run = Run(silence_timeout=1.0)
    run.until(Phase.READY)
    origin = run.mission.origin_ned
    assert origin is not None
    run.mission.on_clock(0, run.now)
    assert run.mission.on_goal(_goal(0.08), 0, run.now, due=run.now + TICK)
    out = run.tick()
    assert run.mission.phase is Phase.RUNNING and out.setpoint is not None
    assert np.allclose(out.setpoint.velocity_ned, [0.0, 2.0, 0.0])  # east feed-forward
    assert out.setpoint.position_ned[1] == pytest.approx(origin[1] + 0.08, abs=1e-9)  # the goal, when it is due
    run.tick(0.9)
    assert run.mission.phase is Phase.RUNNING  # 0.95 s of silence: still its last goal (held after 0.5 s)
    run.tick(0.2)
    assert run.mission.phase is Phase.HOLDING
    assert any("no goal from the agent" in line and "position hold" in line for _, line in run.logs)
    hold = run.tick()
    assert hold.setpoint is not None and np.allclose(hold.setpoint.velocity_ned, 0.0)
    assert run.mission.on_goal(_goal(0.5), 30, run.now)
    assert run.mission.phase is Phase.RUNNING
    run.tick()
    assert any("agent heard again" in line for _, line in run.logs)


def test_land_on_request_then_landed() -> None:
    run = Run()
    run.until(Phase.READY)
    run.mission.request_land("SIGINT", run.now)
    run.until(Phase.LANDED)
    assert VEHICLE_CMD_NAV_LAND in run.vehicle.commands
    assert run.vehicle.arming_state == ARMING_STATE_DISARMED and run.mission.done
    assert ("info", "landed (SIGINT)") in run.logs


def test_land_at_the_end_of_the_run() -> None:
    run = Run()
    run.mission.last_step = 5
    run.until(Phase.READY)
    for step in range(6):
        run.mission.on_clock(step, run.now)
        run.mission.on_goal(_goal(0.08 * step), step, run.now)
        run.tick(DK)
    assert run.mission.phase is Phase.RUNNING
    run.tick(0.6)
    assert run.mission.phase in (Phase.LANDING, Phase.LANDED)
    assert any("end of the run (step 5): landing" in line for _, line in run.logs)


def test_landing_before_take_off_does_nothing() -> None:
    run = Run()
    run.tick()
    run.mission.request_land("SIGTERM", run.now)
    assert run.mission.phase is Phase.LANDED and VEHICLE_CMD_NAV_LAND not in run.vehicle.commands


@pytest.mark.parametrize(("fault", "match"), [
    ("pilot", "the vehicle left offboard mode (nav_state 4, armed)"),
    ("failsafe", "PX4 reports a failsafe"),
    ("silent", "PX4 stopped reporting"),
])
def test_faults_end_the_drones_part_with_one_line(fault: str, match: str) -> None:
    run = Run()
    run.until(Phase.READY)
    run.mission.on_goal(_goal(0.0), 0, run.now)
    run.tick()
    if fault == "pilot":
        run.vehicle.nav_state = NAV_LOITER
    elif fault == "failsafe":
        run.vehicle.failsafe = True
    else:
        run.reporting = False
    run.tick(2.5)
    assert run.mission.phase is Phase.ENDED and run.mission.done and not run.mission.publishing
    errors = [line for level, line in run.logs if level == "error"]
    assert len(errors) == 1 and match in errors[0] and errors[0].endswith("this drone's part of the run ends")
    assert run.tick().setpoint is None  # nothing streamed any more
    assert not run.mission.on_goal(_goal(1.0), 40, run.now)


def test_arming_refused_ends_after_the_timeout() -> None:
    run = Run(arm_timeout=3.0)
    run.vehicle.setpoints = -10_000  # PX4 never takes offboard mode
    run.until(Phase.ENDED, limit=10.0)
    assert any("not in offboard mode and armed after 3 s" in line for _, line in run.logs)
    assert run.vehicle.commands.count(VEHICLE_CMD_DO_SET_MODE) >= 2  # asked again every command_retry


def test_geofence_clamps_goals_and_lands_a_vehicle_outside() -> None:
    run = Run(geofence_radius=5.0, geofence_margin=1.0)
    run.until(Phase.READY)
    run.mission.on_goal(_goal(20.0), 0, run.now)
    out = run.tick()
    assert out.setpoint is not None
    offset = out.setpoint.position_ned[:2] - run.mission.origin_ned[:2]  # type: ignore[index]
    assert float(np.hypot(*offset)) == pytest.approx(5.0)
    assert any("outside the geofence" in line and "clamped" in line for _, line in run.logs)
    run.vehicle.position = run.mission.origin_ned + np.array([0.0, 7.0, 0.0])  # type: ignore[operator]
    run.tick()
    assert run.mission.phase is Phase.LANDING


def test_late_steps_are_counted_on_the_mission_clock() -> None:
    run = Run()
    run.until(Phase.READY)
    run.mission.on_clock(0, run.now)
    run.mission.on_goal(_goal(0.0), 0, run.now)
    run.mission.on_clock(1, run.now)  # goal 0 in time
    run.mission.on_clock(2, run.now)  # no goal of step 1: late
    run.mission.on_goal(_goal(0.1), 2, run.now)
    run.mission.on_clock(3, run.now)
    assert run.mission.late_steps == 1 and run.mission.steps_flown == 3
    assert run.mission.late_summary().startswith("late goals at 1 of 3 steps")


@pytest.mark.parametrize("bad", [{"altitude": 0.0}, {"silence_timeout": float("nan")}, {"settle_time": -1.0}])
def test_bad_config_is_one_line(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="MissionConfig") as info:
        MissionConfig(**{"altitude": 10.0, "takeoff_yaw": 0.0, **bad})
    assert "\n" not in str(info.value)


def test_the_rolling_start_passes_the_takeoff_point_at_step_0_at_the_start_velocity() -> None:
    run = Run(run_in_velocity=(0.0, 2.0, 0.0), run_in_acceleration=1.0)  # 2 m/s east, reached in 2 s over 2 m
    run.until(Phase.READY)
    origin = run.mission.origin_ned
    assert origin is not None
    hover = run.mission.hover_ned()
    assert np.allclose(hover, origin - np.array([0.0, 2.0, 0.0]))  # waits 2 m behind its take-off point
    assert np.linalg.norm(run.vehicle.position - hover) <= 0.3  # and was ready there
    start = run.now + 3.5
    run.mission.on_start(start, run.now)
    assert np.allclose(run.mission.run_in_setpoint(start - 2.5).position_ned, hover)  # before the run-in
    half = run.mission.run_in_setpoint(start - 1.0)
    assert np.allclose(half.position_ned, hover + np.array([0.0, 0.5, 0.0]))
    assert np.allclose(half.velocity_ned, [0.0, 1.0, 0.0])
    assert half.acceleration_ned is not None and np.allclose(half.acceleration_ned, [0.0, 1.0, 0.0])
    at = run.mission.run_in_setpoint(start)
    assert np.allclose(at.position_ned, origin) and np.allclose(at.velocity_ned, [0.0, 2.0, 0.0])
    after = run.mission.run_in_setpoint(start + 0.5)  # no goal yet: on at the start velocity
    assert np.allclose(after.position_ned, origin + np.array([0.0, 1.0, 0.0]))
    run.tick(0.1)
    assert any("start announced: step 0 in 3.50 s; run-in of 2.00 s to 2 m/s" in line for _, line in run.logs)


def test_a_standing_start_waits_at_the_takeoff_point() -> None:
    run = Run()
    run.until(Phase.READY)
    run.mission.on_start(run.now + 1.5, run.now)
    assert run.mission.origin_ned is not None
    assert np.allclose(run.mission.run_in_setpoint(run.now + 2.0).position_ned, run.mission.origin_ned)
    with pytest.raises(ValueError, match="run_in_acceleration"):
        MissionConfig(altitude=10.0, takeoff_yaw=0.0, run_in_velocity=(1.0, 0.0, 0.0))
