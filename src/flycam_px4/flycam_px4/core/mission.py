"""The mission of one PX4 vehicle in a flycam run, as a pure state machine (no rclpy, no px4_msgs).

The bridge (:mod:`flycam_px4.ros.bridge`) feeds it what PX4 reports (vehicle status, odometry, land
detector), what the agent sends (goals) and the mission clock, calls :meth:`Mission.tick` at a fixed
wall-clock rate and sends what it returns: vehicle commands and the setpoint to stream. Phases:

``connecting``
    waiting for PX4: odometry and a vehicle status with the pre-flight checks passed.
``preflight``
    streaming a setpoint at the vehicle's ground position for ``offboard_warmup`` seconds (PX4
    accepts offboard mode only once setpoints are coming).
``arming``
    the take-off point is fixed: ``altitude`` metres above the ground position, yaw the scenario's
    take-off yaw. The setpoint is that point; the bridge asks for offboard mode and arming (again every
    ``command_retry`` seconds) until PX4 reports both.
``climbing``
    flying to the hover point (the take-off point, or with a rolling start the point ``run_in_distance``
    behind it, :class:`~flycam_px4.core.plan.RunIn`); once within ``position_tolerance`` and slower than
    ``speed_tolerance`` for ``settle_time`` seconds: ``ready`` (the bridge announces it once).
``ready``
    holding the hover point; once the start of the run is announced (:meth:`Mission.on_start`, the wall
    time of step 0), the run-in: accelerating along the start velocity so as to pass the take-off point
    at step 0 at the start velocity, then on at that velocity until the agent's first goal.
``running``
    streaming the agent's goals (:class:`~flycam_px4.core.setpoints.GoalStream`, within the geofence).
``holding``
    the agent has been silent for ``silence_timeout`` seconds: position hold where the vehicle was
    then (logged); back to ``running`` on its next goal.
``landing``
    land requested (end of the run, Ctrl-C, the land topic, a geofence breach): PX4's land mode,
    asked for every ``command_retry`` seconds until PX4 reports it.
``landed``
    on the ground and disarmed (or never airborne): the drone's part is over.
``ended``
    the vehicle left offboard mode without being asked, reported a failsafe, or stopped reporting:
    the drone's part of the run ends here (one log line); the bridge streams nothing more and PX4's
    own failsafe flies the vehicle.

Times are the caller's monotonic wall clock [s]. Positions in PX4's local NED frame [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

from flycam_agent.common.geometry import FloatArray
from flycam_px4.core.frames import enu_to_ned, ned_to_enu
from flycam_px4.core.setpoints import GoalStream, Setpoint, fenced, hold_setpoint, setpoint_of_goal
from flycam_world.core.world import DroneGoal

__all__ = [
    "AIRBORNE_PHASES",
    "ARMING_STATE_ARMED",
    "ARMING_STATE_DISARMED",
    "NAV_STATE_AUTO_LAND",
    "NAV_STATE_OFFBOARD",
    "Command",
    "Mission",
    "MissionConfig",
    "MissionOutput",
    "Phase",
    "VehicleReport",
]

# px4_msgs/VehicleStatus and VehicleCommand values (mirrored here so the core needs no px4_msgs;
# test_px4_msgs_constants checks them against the built messages where px4_msgs is installed)
NAV_STATE_OFFBOARD = 14
NAV_STATE_AUTO_LAND = 18
ARMING_STATE_DISARMED = 1
ARMING_STATE_ARMED = 2
VEHICLE_CMD_DO_SET_MODE = 176
VEHICLE_CMD_COMPONENT_ARM_DISARM = 400
VEHICLE_CMD_NAV_LAND = 21
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1.0
PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6.0


class Phase(Enum):
    """Where the mission is (module docstring)."""

    CONNECTING = "connecting"
    PREFLIGHT = "preflight"
    ARMING = "arming"
    CLIMBING = "climbing"
    READY = "ready"
    RUNNING = "running"
    HOLDING = "holding"
    LANDING = "landing"
    LANDED = "landed"
    ENDED = "ended"


AIRBORNE_PHASES = (Phase.CLIMBING, Phase.READY, Phase.RUNNING, Phase.HOLDING)
"""Phases in which the vehicle flies in offboard mode under the bridge."""


@dataclass(frozen=True)
class Command:
    """A ``px4_msgs/VehicleCommand`` to send: ``command`` id and its first two parameters."""

    command: int
    param1: float = 0.0
    param2: float = 0.0

    @staticmethod
    def offboard() -> Command:
        """DO_SET_MODE to PX4's offboard mode."""
        return Command(VEHICLE_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_CUSTOM_MAIN_MODE_OFFBOARD)

    @staticmethod
    def arm() -> Command:
        return Command(VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0)

    @staticmethod
    def land() -> Command:
        return Command(VEHICLE_CMD_NAV_LAND)


@dataclass(frozen=True)
class VehicleReport:
    """What the mission reads of ``px4_msgs/VehicleStatus``.

    Attributes:
        nav_state: the active mode (``NAVIGATION_STATE_*``).
        arming_state: ``ARMING_STATE_*``.
        failsafe: PX4 is in a failsafe.
        preflight_checks_pass: every check needed to arm passes.
    """

    nav_state: int
    arming_state: int
    failsafe: bool
    preflight_checks_pass: bool

    @property
    def armed(self) -> bool:
        return self.arming_state == ARMING_STATE_ARMED


@dataclass(frozen=True)
class MissionConfig:
    """Parameters of one vehicle's mission (defaults are engineering choices, docs/PX4.md).

    Attributes:
        altitude: A [m]: the take-off point is this far above the ground position at arming.
        takeoff_yaw: [rad, NED] yaw while climbing and holding (the scenario's take-off heading).
        position_tolerance: [m] "at the take-off point".
        speed_tolerance: [m/s] "hovering".
        settle_time: [s] both held this long before the vehicle is ready.
        offboard_warmup: [s] setpoints streamed before offboard mode is asked for.
        command_retry: [s] a command PX4 has not acted on is sent again after this.
        arm_timeout: [s] from the first arming request to offboard and armed; then the mission ends.
        climb_timeout: [s] from armed to ready; then the vehicle lands.
        silence_timeout: [s] no goal for this long: position hold (the scenario's ``step_timeout``).
        contact_timeout: [s] no status or odometry from PX4 for this long: contact lost (the mission ends).
        geofence_radius: [m] horizontal distance from the take-off point that no setpoint exceeds;
            a vehicle more than ``geofence_margin`` beyond it lands. <= 0: no fence.
        geofence_margin: [m].
        land_timeout: [s] from the land request to landed; then the mission reports it and stops.
        end_grace: [s] after the mission clock reaches the run's last step, the vehicle lands.
        run_in_velocity: the start velocity v(0) [m/s, NED] the vehicle has at step 0 (rolling start).
        run_in_acceleration: [m/s^2] of the run-in (> 0 when ``run_in_velocity`` is not zero).
        acceleration_feedforward: send the goals' feed-forward velocity's rate of change as the setpoint's
            acceleration (:meth:`GoalStream.acceleration_at`); False: none.
    """

    altitude: float
    takeoff_yaw: float
    position_tolerance: float = 0.3
    speed_tolerance: float = 0.3
    settle_time: float = 1.0
    offboard_warmup: float = 1.0
    command_retry: float = 1.0
    arm_timeout: float = 30.0
    climb_timeout: float = 60.0
    silence_timeout: float = 5.0
    contact_timeout: float = 2.0
    geofence_radius: float = 1000.0
    geofence_margin: float = 5.0
    land_timeout: float = 60.0
    end_grace: float = 0.5
    run_in_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    run_in_acceleration: float = 0.0
    acceleration_feedforward: bool = True

    def __post_init__(self) -> None:
        positive = ("altitude", "position_tolerance", "speed_tolerance", "command_retry", "arm_timeout",
                    "climb_timeout", "silence_timeout", "contact_timeout", "land_timeout")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"MissionConfig.{name} must be a finite number > 0, got {value!r}")
        for name in ("takeoff_yaw", "settle_time", "offboard_warmup", "geofence_radius", "geofence_margin",
                     "end_grace"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"MissionConfig.{name} must be a finite number, got {value!r}")
        if min(self.settle_time, self.offboard_warmup, self.geofence_margin, self.end_grace) < 0:
            raise ValueError("MissionConfig.settle_time, offboard_warmup, geofence_margin and end_grace must be >= 0")
        velocity = tuple(float(v) for v in self.run_in_velocity)
        if len(velocity) != 3 or not all(math.isfinite(v) for v in velocity):
            raise ValueError(f"MissionConfig.run_in_velocity must be 3 finite numbers [m/s], got "
                             f"{self.run_in_velocity!r}")
        object.__setattr__(self, "run_in_velocity", velocity)
        speed = math.hypot(*velocity)
        if speed > 0 and not (math.isfinite(self.run_in_acceleration) and self.run_in_acceleration > 0):
            raise ValueError(f"MissionConfig.run_in_acceleration must be > 0 with a run-in velocity, got "
                             f"{self.run_in_acceleration!r}")

    @property
    def run_in_duration(self) -> float:
        """[s] of the run-in's acceleration (0: a standing start)."""
        speed = math.hypot(*self.run_in_velocity)
        return speed / self.run_in_acceleration if speed > 0 else 0.0


@dataclass
class MissionOutput:
    """What one :meth:`Mission.tick` asks of the bridge.

    Attributes:
        commands: vehicle commands to send now.
        setpoint: the setpoint to stream with ``OffboardControlMode`` (None: stream nothing).
        logs: ``(level, line)`` pairs to log ("info", "warning", "error").
        became_ready: the vehicle reached its take-off point now (announce it once).
    """

    commands: list[Command] = field(default_factory=list)
    setpoint: Setpoint | None = None
    logs: list[tuple[str, str]] = field(default_factory=list)
    became_ready: bool = False


class Mission:
    """One vehicle's mission (module docstring).

    Args:
        config: the parameters.
        control_period: dk [s] of the mission clock.
        last_step: the run's last step: ``end_grace`` seconds after the mission clock reaches it, the
            vehicle lands ("end of the run"); None: only on request.
    """

    def __init__(self, config: MissionConfig, *, control_period: float, last_step: int | None = None) -> None:
        self.config = config
        self.phase = Phase.CONNECTING
        self.stream = GoalStream(control_period)
        self.status: VehicleReport | None = None
        self.status_time = -math.inf
        self.position: FloatArray | None = None  # latest odometry [m, NED]
        self.velocity = np.zeros(3)  # [m/s, NED]
        self.yaw = config.takeoff_yaw  # latest vehicle yaw [rad, NED]
        self.odometry_time = -math.inf
        self.landed = False
        self.origin_ned: FloatArray | None = None  # take-off point [m, NED]
        self.ground_ned: FloatArray | None = None
        self.hold_ned: FloatArray | None = None
        self.clock_step = -1
        self.start_time: float | None = None  # wall time of step 0 once announced
        self.last_step = last_step
        self._last_step_time: float | None = None
        self.end_reason = ""
        self._phase_since = 0.0
        self._last_command = -math.inf
        self._settled_since: float | None = None
        self._land_reason = ""
        self._land_requested: float | None = None
        self._fence_clamped = False
        self._pending: MissionOutput = MissionOutput()
        self.late_steps = 0  # mission-clock steps whose goal had not come when the next step began
        self.steps_flown = 0

    # ------------------------------------------------------------------ inputs
    def on_status(self, report: VehicleReport, now: float) -> None:
        self.status = report
        self.status_time = now

    def on_odometry(self, position_ned: FloatArray, velocity_ned: FloatArray, yaw: float, now: float) -> None:
        """A usable odometry sample: position [m, NED], velocity [m/s, NED], yaw [rad, NED]."""
        self.position = np.asarray(position_ned, dtype=float).copy()
        self.velocity = np.asarray(velocity_ned, dtype=float).copy()
        self.yaw = float(yaw)
        self.odometry_time = now

    def on_start(self, start_time: float, now: float) -> None:
        """At wall time ``now`` [s]: the run's step 0 will be at ``start_time`` [s] (the world's announcement)."""
        if self.start_time is None:
            self.start_time = float(start_time)
            lead = self.start_time - now
            duration = self.config.run_in_duration
            speed = math.hypot(*self.config.run_in_velocity)
            self._log("info", f"start announced: step 0 in {lead:.2f} s"
                              + (f"; run-in of {duration:.2f} s to {speed:g} m/s" if duration else ""))

    def on_land_detected(self, landed: bool) -> None:
        self.landed = bool(landed)

    def on_goal(self, goal: DroneGoal, step: int, now: float, *, due: float | None = None) -> bool:
        """The agent's goal of ``step`` arriving at ``now`` [s], its position due at ``due`` [s] (one control period
        after the sample time of the odometry of ``step``; None: on arrival, moved on by the steps the mission
        clock is past ``step``). False when it is not flown (stale, or not airborne under the bridge)."""
        if self.phase not in (Phase.READY, Phase.RUNNING, Phase.HOLDING):
            return False
        if due is None:
            due = now - max(0, self.clock_step - step) * self.stream.control_period
        taken = self.stream.on_goal(goal, step, due, now)
        if self.phase is not Phase.RUNNING:
            if self.phase is Phase.HOLDING:
                self._log("info", f"agent heard again (goal of step {step}): following its goals")
            self._enter(Phase.RUNNING, now)
        return taken

    def on_clock(self, step: int, now: float) -> None:
        """The mission clock reached ``step`` at wall time ``now`` [s] (the scene's /clock, or the deployment's
        mission clock)."""
        if step <= self.clock_step:
            return
        if self.last_step is not None and step >= self.last_step and self._last_step_time is None:
            self._last_step_time = now
        if self.phase in (Phase.RUNNING, Phase.HOLDING, Phase.READY) and self.clock_step >= 0:
            self.steps_flown += 1
            if self.stream.step < self.clock_step:  # the goal of the step just over had not come
                self.late_steps += 1
        self.clock_step = step

    def request_land(self, reason: str, now: float) -> None:
        """Land (end of the run, a signal, the land topic); idempotent."""
        if self.phase in (Phase.LANDING, Phase.LANDED, Phase.ENDED):
            return
        if self.phase in (Phase.CONNECTING, Phase.PREFLIGHT) or (self.status is not None and not self.status.armed
                                                                and self.phase is not Phase.ARMING):
            self._log("info", f"{reason}: on the ground, nothing to land")
            self._enter(Phase.LANDED, now)
            return
        self._land_reason = reason
        self._land_requested = now
        self._log("info", f"{reason}: landing")
        self._enter(Phase.LANDING, now)
        self._last_command = -math.inf

    # ------------------------------------------------------------------ state
    @property
    def done(self) -> bool:
        """The vehicle's part is over (landed or ended)."""
        return self.phase in (Phase.LANDED, Phase.ENDED)

    @property
    def publishing(self) -> bool:
        """The bridge publishes the drone's odometry and camera mounting for the run (ready and after, until it
        lands or ends)."""
        return self.phase in (Phase.READY, Phase.RUNNING, Phase.HOLDING)

    def _log(self, level: str, line: str) -> None:
        self._pending.logs.append((level, line))

    def _enter(self, phase: Phase, now: float) -> None:
        self.phase = phase
        self._phase_since = now
        self._settled_since = None

    def _retry_due(self, now: float) -> bool:
        if now - self._last_command >= self.config.command_retry:
            self._last_command = now
            return True
        return False

    def _end(self, reason: str, now: float) -> None:
        self.end_reason = reason
        self._log("error", f"{reason}: this drone's part of the run ends")
        self._enter(Phase.ENDED, now)

    # ------------------------------------------------------------------ the tick
    def tick(self, now: float) -> MissionOutput:
        """Advance the mission to wall time ``now`` [s]; what to send (module docstring)."""
        out, self._pending = self._pending, MissionOutput()
        cfg = self.config
        status = self.status
        contact = (status is not None and self.position is not None and now - self.status_time <= cfg.contact_timeout
                   and now - self.odometry_time <= cfg.contact_timeout)
        phase = self.phase
        if phase in AIRBORNE_PHASES or phase is Phase.ARMING:
            if not contact:
                self._end("PX4 stopped reporting (no status or odometry for "
                          f"{cfg.contact_timeout:g} s)", now)
            elif status is not None and status.failsafe:
                self._end(f"PX4 reports a failsafe (nav_state {status.nav_state})", now)
            elif (phase in AIRBORNE_PHASES and status is not None
                  and (status.nav_state != NAV_STATE_OFFBOARD or not status.armed)):
                self._end(f"the vehicle left offboard mode (nav_state {status.nav_state}, "
                          f"{'armed' if status.armed else 'disarmed'})", now)
        if self.phase is Phase.ENDED or self.phase is Phase.LANDED:
            out.logs.extend(self._pending.logs)
            self._pending = MissionOutput()
            return out

        if (self.phase is Phase.CONNECTING and contact and status is not None and status.preflight_checks_pass
                and not status.armed):
            assert self.position is not None
            self.ground_ned = self.position.copy()
            self._log("info", f"PX4 connected (nav_state {status.nav_state}), pre-flight checks pass: streaming "
                              f"setpoints")
            self._enter(Phase.PREFLIGHT, now)
        if self.phase is Phase.PREFLIGHT:
            assert self.ground_ned is not None
            out.setpoint = hold_setpoint(self.ground_ned, self.yaw)
            if now - self._phase_since >= cfg.offboard_warmup:
                self.origin_ned = self.ground_ned + np.array([0.0, 0.0, -cfg.altitude])
                self._log("info", f"take-off point {np.round(self.origin_ned, 3).tolist()} m (NED, {cfg.altitude:g} m "
                                  f"above the ground position): offboard and arm")
                self._enter(Phase.ARMING, now)
                self._last_command = -math.inf
        if self.phase is Phase.ARMING:
            assert self.origin_ned is not None and status is not None
            out.setpoint = hold_setpoint(self.hover_ned(), cfg.takeoff_yaw)
            if status.nav_state == NAV_STATE_OFFBOARD and status.armed:
                self._log("info", "offboard and armed: climbing")
                self._enter(Phase.CLIMBING, now)
            elif now - self._phase_since > cfg.arm_timeout:
                self._end(f"not in offboard mode and armed after {cfg.arm_timeout:g} s (nav_state "
                          f"{status.nav_state}, arming_state {status.arming_state})", now)
            elif self._retry_due(now):
                if status.nav_state != NAV_STATE_OFFBOARD:
                    out.commands.append(Command.offboard())
                if not status.armed:
                    out.commands.append(Command.arm())
        if self.phase is Phase.CLIMBING:
            assert self.position is not None
            out.setpoint = hold_setpoint(self.hover_ned(), cfg.takeoff_yaw)
            near = (float(np.linalg.norm(self.position - self.hover_ned())) <= cfg.position_tolerance
                    and float(np.linalg.norm(self.velocity)) <= cfg.speed_tolerance)
            if not near:
                self._settled_since = None
            elif self._settled_since is None:
                self._settled_since = now
            if self._settled_since is not None and now - self._settled_since >= cfg.settle_time:
                self._log("info", f"at the take-off point after {now - self._phase_since:.1f} s of climb: ready")
                self._enter(Phase.READY, now)
                out.became_ready = True
            elif now - self._phase_since > cfg.climb_timeout:
                self.request_land(f"not at the take-off point after {cfg.climb_timeout:g} s", now)
        if self.phase is Phase.READY:
            out.setpoint = self.run_in_setpoint(now)
        if self.phase is Phase.RUNNING and self.stream.silence(now) > cfg.silence_timeout:
            assert self.position is not None
            self.hold_ned = self.position.copy()
            where = np.round(ned_to_enu(self.hold_ned - self._origin()), 2).tolist()
            self._log("warning", f"no goal from the agent for {self.stream.silence(now):.2f} s: position hold at "
                                 f"{where} m (odometry frame)")
            self._enter(Phase.HOLDING, now)
        if self.phase is Phase.RUNNING:
            out.setpoint = self.goal_setpoint(now)
        if self.phase is Phase.HOLDING:
            assert self.hold_ned is not None
            out.setpoint = hold_setpoint(self.hold_ned, self.yaw)
        if self.phase in (Phase.RUNNING, Phase.HOLDING) and cfg.geofence_radius > 0 and self.position is not None:
            origin = self._origin()
            if math.hypot(*(self.position[:2] - origin[:2])) > cfg.geofence_radius + cfg.geofence_margin:
                self.request_land(f"the vehicle is outside the geofence ({cfg.geofence_radius:g} m around the "
                                  f"take-off point)", now)
                out.setpoint = None
        if (self._last_step_time is not None and self.phase in (Phase.READY, Phase.RUNNING, Phase.HOLDING)
                and now - self._last_step_time >= cfg.end_grace):
            self.request_land(f"end of the run (step {self.last_step})", now)
            out.setpoint = None
        if self.phase is Phase.LANDING:
            landed = self.landed or (status is not None and not status.armed)
            if landed:
                self._log("info", f"landed ({self._land_reason})")
                self._enter(Phase.LANDED, now)
            elif self._land_requested is not None and now - self._land_requested > cfg.land_timeout:
                self._log("error", f"not landed {cfg.land_timeout:g} s after the land request")
                self._enter(Phase.LANDED, now)
            elif status is not None and status.nav_state != NAV_STATE_AUTO_LAND and self._retry_due(now):
                out.commands.append(Command.land())
        out.logs.extend(self._pending.logs)
        self._pending = MissionOutput()
        return out

    def _origin(self) -> FloatArray:
        assert self.origin_ned is not None
        return self.origin_ned

    def hover_ned(self) -> FloatArray:
        """Where the vehicle waits for the run [m, NED]: the take-off point, less the run-in distance."""
        cfg = self.config
        velocity = np.array(cfg.run_in_velocity)
        return self._origin() - velocity * (0.5 * cfg.run_in_duration)

    def run_in_setpoint(self, now: float) -> Setpoint:
        """Before the first goal: hold the hover point; once the start is announced, the run-in (accelerate at
        ``run_in_acceleration`` so as to pass the take-off point at step 0 at ``run_in_velocity``, then on at
        that velocity)."""
        cfg = self.config
        hover = self.hover_ned()
        duration = cfg.run_in_duration
        if self.start_time is None or duration == 0.0:
            return hold_setpoint(hover, cfg.takeoff_yaw)
        velocity = np.array(cfg.run_in_velocity)
        since = now - (self.start_time - duration)  # [s] into the run-in
        if since <= 0.0:
            return hold_setpoint(hover, cfg.takeoff_yaw)
        if since <= duration:
            direction = velocity / math.hypot(*velocity)
            a = cfg.run_in_acceleration
            return Setpoint(position_ned=hover + direction * (0.5 * a * since * since),
                            velocity_ned=direction * a * since, yaw=cfg.takeoff_yaw, acceleration_ned=direction * a)
        return Setpoint(position_ned=self._origin() + velocity * (since - duration), velocity_ned=velocity,
                        yaw=cfg.takeoff_yaw, acceleration_ned=np.zeros(3))

    def goal_setpoint(self, now: float) -> Setpoint:
        goal = self.stream.current(now)
        origin = self._origin()
        if goal is None:
            return hold_setpoint(origin, self.config.takeoff_yaw)
        setpoint = setpoint_of_goal(goal, origin, self.yaw)
        if self.config.acceleration_feedforward:
            setpoint = replace(setpoint, acceleration_ned=enu_to_ned(self.stream.acceleration_at(now)))
        setpoint, clamped = fenced(setpoint, origin, self.config.geofence_radius)
        if clamped and not self._fence_clamped:
            self._log("warning", f"goal outside the geofence ({self.config.geofence_radius:g} m around the take-off "
                                 f"point): clamped onto it")
        self._fence_clamped = clamped
        return setpoint

    def late_summary(self) -> str:
        """One line: how many mission-clock steps came without the agent's goal."""
        return (f"late goals at {self.late_steps} of {self.steps_flown} steps; {self.stream.goals} goals taken, "
                f"{self.stream.stale} stale")
