"""The world contract in code: configuration, data types and the shared model of every simulated world.

A flycam world is "everything else" around the agents (docs/INTERFACES.md): it owns time, flies the
goals, and reports each drone's sensors and the ground truth. Two implementations share this
module: the pybullet world (:mod:`flycam_world.pybullet.world`, rigid bodies, SE(3) controller,
rendered cameras) and the kinematic world (:mod:`flycam_world.kinematic.world`, point masses,
OpenCV-drawn cameras). Both are :class:`WorldBase` subclasses: the start state (Eq. 11 placement,
take-off yaw, camera mounts, neighbour graph, first goals), the sensor readings, the ground truth
and the step bookkeeping are written once here; an implementation only creates its drones, reports
their rigid-body states, flies them for one control period and draws its images. The ROS world node
(:mod:`flycam_world.ros.node`) and the reference loop host any :class:`WorldModel`.

Time: the world is at step k (t = k dk). :meth:`WorldBase.sense` reports step k;
:meth:`WorldBase.apply` takes the goals, flies dk, moves the target to its position of step k + 1
and advances k. Goals (:class:`DroneGoal`) are in each drone's odometry frame (origin at take-off,
ENU axes); the world adds the take-off point. A drone without a goal in a call keeps its last goal
the way a flight controller keeps a trajectory setpoint (:func:`kept_goal`): a goal given for step j
and flown at step k > j is moved on along its feed-forward velocity, ``x_g + v (k - j) dk``, for at
most :data:`GOAL_EXTRAPOLATION_LIMIT_S`; after that the drone holds the point reached (velocity 0,
same heading). A goal may be given late (``apply(..., goal_steps=...)``, free-running mode): it is
moved on from its own step. Before the first goal, each drone's goal is "continue at the start
velocity": position ``v(0) dk``, velocity v(0), heading its take-off heading, given for step 0.

Pure numpy (+ OpenCV through the ideal detector): no pybullet, no rclpy, no message types.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.contract import TAKEOFF_YAWS, ring_neighbours
from flycam_agent.common.geometry import FloatArray, focal_length_px, matrix_to_quat
from flycam_agent.common.params import BOUNDS, altitude_problem, check, neighbours_problem
from flycam_world.core.mount import CameraMount, MountReading
from flycam_world.core.se3 import RigidBodyState
from flycam_world.core.sensors import Odometry, SensorNoise, odometry_from_state, proximity_readings
from flycam_world.core.silhouette import TargetSilhouette, ideal_detection
from flycam_world.core.trajectories import CONTROL_PERIOD_S, Trajectory, load_trajectory

__all__ = [
    "GOAL_EXTRAPOLATION_LIMIT_S",
    "AgentObservation",
    "DroneGoal",
    "GroundTruth",
    "WorldBase",
    "WorldConfig",
    "WorldModel",
    "WorldObservation",
    "formation_positions",
    "kept_goal",
    "takeoff_yaw",
]

#: [s] how long a drone without a new goal flies its last one on along the feed-forward velocity
#: before it holds position (a flight controller's setpoint timeout; PX4 and ArduPilot default to
#: 0.5-1 s before an offboard failsafe)
GOAL_EXTRAPOLATION_LIMIT_S = 0.5

#: tolerance [s] between config.control_period and the trajectory's sample spacing
_PERIOD_TOLERANCE_S = 1e-9
#: a start velocity shorter than this [m/s] (horizontal) has no heading: the take-off yaw is 0
_MIN_HEADING_SPEED = 1e-9


@dataclass(frozen=True)
class WorldConfig:
    """Scenario of the world (defaults: SPEC 2, paper Sec. VI).

    Attributes:
        n_cameras: N, number of flying cameras (>= 3).
        trajectory: "LT", "ST", "T1", "T2" or the path of a trajectory CSV.
        formation_radius: L [m] of Eq. 11.
        altitude: A [m] of Eq. 11 (above the target's height).
        start_speed: initial speed [m/s] of every drone along world +x.
        image_size: W = H [px].
        angle_of_view: phi [rad] (both axes).
        control_period: dk [s]; must match the trajectory's sample spacing (0.04 s).
        physics_substeps: controlled physics steps per control step (10 -> 250 Hz; the pybullet world).
        camera_mode: "rendered" (RGB images) or "projection" (the ideal detector, :mod:`.silhouette`).
        target_size: side [m] of the red target cube.
        proximity_noise: std [m] per axis of the proximity sensor noise.
        odometry_drift: odometry random-walk intensity [m/sqrt(s)] per axis.
        neighbours: k ring neighbours per drone (even, 2 <= k < N).
        seed: seed of the sensor noise (>= 0).
        wind: constant wind force [N] on every drone, world frame (the pybullet world).
        steps: control steps to run; 0 means the trajectory's full length.
        takeoff_yaw: body heading at k = 0: "velocity" (body x along the start velocity, +x when
            it is zero: what Eq. 10 commands at k = 0, so no yaw jump at the start) or "target"
            (body x towards the formation centre). The camera is aimed at the target either way.
        camera_mount: "locked" (stabilised, held at its k = 0 world attitude), "follow" (roll and
            pitch stabilised, yaw with the body) or "rigid" (body-fixed); SPEC 2, :mod:`.mount`.
    """

    n_cameras: int = 6
    trajectory: str = "LT"
    formation_radius: float = 15.0
    altitude: float = 10.0
    start_speed: float = 2.0
    image_size: int = 100
    angle_of_view: float = math.pi / 5.0
    control_period: float = CONTROL_PERIOD_S
    physics_substeps: int = 10
    camera_mode: str = "rendered"
    target_size: float = 1.0
    proximity_noise: float = 0.0
    odometry_drift: float = 0.0
    neighbours: int = 2
    seed: int = 0
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    steps: int = 0
    takeoff_yaw: str = "velocity"
    camera_mount: str = "locked"

    def __post_init__(self) -> None:
        if not isinstance(self.trajectory, str) or not self.trajectory:
            raise ValueError(f"WorldConfig.trajectory must be a trajectory name or a path, got {self.trajectory!r}")
        for field in dataclasses.fields(self):  # the shared table of allowed values (common/params.py)
            if field.name in BOUNDS:
                check("WorldConfig", field.name, getattr(self, field.name))
        wind = tuple(self.wind)
        if len(wind) != 3 or not all(isinstance(w, int | float) and math.isfinite(w) for w in wind):
            raise ValueError(f"WorldConfig.wind must be 3 finite numbers [N], got {self.wind!r}")
        object.__setattr__(self, "wind", tuple(float(w) for w in wind))
        for name, text in (("neighbours", neighbours_problem(self.neighbours, self.n_cameras)),
                           ("altitude", altitude_problem(self.altitude, self.target_size))):
            if text is not None:
                raise ValueError(f"WorldConfig.{name} {text}, got {getattr(self, name)!r}")


def _vector3(owner: str, name: str, value: FloatArray) -> FloatArray:
    vec = np.array(value, dtype=float)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise ValueError(f"{owner}.{name} must be a finite 3-vector, got {value!r}")
    return vec


@dataclass(frozen=True)
class DroneGoal:
    """Goal of one drone for one control step (what the agent publishes, SPEC 4).

    Attributes:
        position: x_g [m], the drone's odometry frame (origin at take-off, ENU axes).
        velocity: feed-forward velocity [m/s], ENU axes.
        heading: desired body x axis b1 (unit vector, ENU axes); a zero vector keeps the
            current heading.
    """

    position: FloatArray
    velocity: FloatArray
    heading: FloatArray

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "heading"):
            object.__setattr__(self, name, _vector3("DroneGoal", name, getattr(self, name)))


@dataclass(frozen=True)
class GroundTruth:
    """Ground truth of the world at one step (for the judge only; never for the agents).

    Arrays with a leading N axis follow ``agent_ids``.

    Attributes:
        step: k.
        time: t = k dk [s].
        target_position: target centre [m], world frame, (3,).
        target_velocity: [m/s], world frame, (3,).
        agent_ids: ids 1..N.
        drone_positions: centres of mass [m], world frame, (N, 3).
        drone_orientations: quaternions (x, y, z, w), body to world, w >= 0, (N, 4).
        drone_velocities: [m/s], world frame, (N, 3).
        camera_orientations: quaternions (x, y, z, w), optical to world, w >= 0, (N, 4).
        camera_rotations: optical-to-world rotation matrices, (N, 3, 3).
        odom_origins: odometry origins (take-off points) [m], world frame, (N, 3).
        focal_length_px: pinhole focal length [px].
        image_width: W [px].
        image_height: H [px].
    """

    step: int
    time: float
    target_position: FloatArray
    target_velocity: FloatArray
    agent_ids: tuple[int, ...]
    drone_positions: FloatArray
    drone_orientations: FloatArray
    drone_velocities: FloatArray
    camera_orientations: FloatArray
    camera_rotations: FloatArray
    odom_origins: FloatArray
    focal_length_px: float
    image_width: int
    image_height: int


@dataclass(frozen=True)
class AgentObservation:
    """What drone i's own sensors give at step k.

    Attributes:
        agent_id: i.
        step: k.
        time: t = k dk [s].
        image: RGB uint8 (H, W, 3), row 0 at the top ("rendered" mode), else None.
        projection: the ideal detector's view of the target ("projection" mode), else None.
        camera_mounting: R_bc(k), optical to body, (3, 3), rebuilt from ``mounting_quaternion``:
            the camera mount's report at step k (constant R_c for a rigid mount).
        mounting_quaternion: R_bc(k) as a quaternion (x, y, z, w), w >= 0 (what is published).
        odometry: position in the drone's odometry frame, attitude, velocities.
        neighbours: ``{j: r_ij}`` [m, ENU axes], vector from drone i to neighbour j.
    """

    agent_id: int
    step: int
    time: float
    image: NDArray[np.uint8] | None
    projection: TargetSilhouette | None
    camera_mounting: FloatArray
    mounting_quaternion: FloatArray
    odometry: Odometry
    neighbours: dict[int, FloatArray]


@dataclass(frozen=True)
class WorldObservation:
    """Everything the world reports at step k: per-agent observations and the ground truth."""

    step: int
    time: float
    agents: dict[int, AgentObservation]
    ground_truth: GroundTruth


def takeoff_yaw(mode: str, start: FloatArray, start_velocity: FloatArray) -> float:
    """Yaw [rad] of a drone at k = 0 placed at ``start`` [m, world] with ``start_velocity`` [m/s, ENU]."""
    if mode == "target":
        return math.atan2(-float(start[1]), -float(start[0]))
    if mode not in TAKEOFF_YAWS:
        raise ValueError(f"takeoff_yaw: mode must be one of {TAKEOFF_YAWS}, got {mode!r}")
    if float(np.hypot(start_velocity[0], start_velocity[1])) < _MIN_HEADING_SPEED:
        return 0.0
    return math.atan2(float(start_velocity[1]), float(start_velocity[0]))


def kept_goal(goal: DroneGoal, age_steps: int, control_period: float) -> DroneGoal:
    """The goal a drone flies ``age_steps`` steps after the step ``goal`` was given for.

    0 steps: ``goal`` itself. Later: the goal moved on along its feed-forward velocity v,
    ``x_g + v age dk`` with velocity v, as a flight controller keeps a trajectory setpoint; from
    :data:`GOAL_EXTRAPOLATION_LIMIT_S` on, the point reached then, held (velocity 0), same heading.
    (Holding the stale ``x_g`` while feeding v forward pulls the drone back by v dk more at every
    step: measured in a free-running T1 run, drones tipped over and fell after 14 steps with late
    goals at a turn; docs/DESIGN.md, "Goals".)
    """
    if age_steps <= 0:
        return goal
    limit = math.floor(GOAL_EXTRAPOLATION_LIMIT_S / control_period + 1e-9)
    moved = min(age_steps, limit)
    velocity = goal.velocity if age_steps < limit else np.zeros(3)
    return DroneGoal(position=goal.position + goal.velocity * (moved * control_period), velocity=velocity,
                     heading=goal.heading)


def formation_positions(n: int, radius: float, altitude: float) -> FloatArray:
    """Eq. 11: (N, 3) start positions [m], world frame; row i-1 is drone i."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"formation_positions: n must be a positive integer, got {n!r}")
    angles = 2.0 * math.pi * np.arange(n) / n
    return np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.full(n, float(altitude))])




class WorldModel(Protocol):
    """What a host (the ROS world node, the reference loop) needs of a world: sense, apply goals, step, truth."""

    config: WorldConfig
    agent_ids: tuple[int, ...]
    neighbour_map: dict[int, tuple[int, ...]]
    total_steps: int
    takeoff_points: dict[int, FloatArray]
    camera_mounting_quaternions: dict[int, FloatArray]

    @property
    def step(self) -> int: ...

    @property
    def done(self) -> bool: ...

    @property
    def focal_px(self) -> float: ...

    def sense(self, *, images: bool = True) -> WorldObservation: ...

    def images_as_ready(self) -> Iterator[tuple[int, NDArray[np.uint8]]]: ...

    def apply(self, goals: Mapping[int, DroneGoal], *, goal_steps: Mapping[int, int] | None = None) -> None: ...

    def ground_truth(self) -> GroundTruth: ...

    def render_ready(self) -> bool: ...

    def close(self) -> None: ...


class WorldBase(ABC):
    """The shared model of a simulated world (module docstring); subclasses supply the drones.

    Args:
        config: the scenario.
        neighbour_map: ``{agent_id: neighbour ids}`` overriding the ring neighbours.

    A subclass implements :meth:`_create_drone`, :meth:`_states`, :meth:`_fly` and (rendered
    mode) :meth:`_render`; it may hook into construction (:meth:`_prepare`, called before the
    drones are created) and into the end of a step (:meth:`_stepped`). Use as a context manager,
    or call :meth:`close`.
    """

    def __init__(self, config: WorldConfig, *, neighbour_map: Mapping[int, Sequence[int]] | None = None) -> None:
        name = type(self).__name__
        self.config = config
        self.trajectory: Trajectory = load_trajectory(config.trajectory, height=config.target_size / 2.0)
        if abs(config.control_period - CONTROL_PERIOD_S) > _PERIOD_TOLERANCE_S:
            raise ValueError(
                f"{name}: control_period {config.control_period} s differs from the trajectory's "
                f"{CONTROL_PERIOD_S} s sample spacing"
            )
        if config.steps > self.trajectory.steps:
            raise ValueError(
                f"{name}: steps {config.steps} exceeds the {self.trajectory.steps} steps of trajectory "
                f"{self.trajectory.name!r}"
            )
        self.total_steps = config.steps if config.steps > 0 else self.trajectory.steps
        self.agent_ids: tuple[int, ...] = tuple(range(1, config.n_cameras + 1))
        self.neighbour_map = self._neighbours(neighbour_map)
        self._focal_px = focal_length_px(config.image_size, config.angle_of_view)
        self._closed = False
        self._step = 0
        self._cache: dict[str, object] = {}  # per-step: states, mount readings, observation
        self._images: dict[int, NDArray[np.uint8]] = {}  # images of the current step rendered so far
        try:
            self._prepare()
            starts = formation_positions(config.n_cameras, config.formation_radius, config.altitude)
            start_velocity = np.array([config.start_speed, 0.0, 0.0])
            target0 = self.trajectory.position[0]
            self.takeoff_points: dict[int, FloatArray] = {}
            self.camera_mounts: dict[int, CameraMount] = {}
            self.camera_mountings: dict[int, FloatArray] = {}  # R_c(0), optical to body
            self.camera_mounting_quaternions: dict[int, FloatArray] = {}  # (x, y, z, w) of R_c(0)
            self._goals: dict[int, DroneGoal] = {}
            self._goal_steps: dict[int, int] = {}  # the step each goal was given for
            for i, start in zip(self.agent_ids, starts, strict=True):
                yaw = takeoff_yaw(config.takeoff_yaw, start, start_velocity)
                state = self._create_drone(i, start, yaw, start_velocity)
                self.takeoff_points[i] = start.copy()
                mount = CameraMount(config.camera_mount, state.rotation, state.position, target0)
                self.camera_mounts[i] = mount
                self.camera_mounting_quaternions[i] = mount.rigid_quaternion.copy()
                self.camera_mountings[i] = mount.rigid_mounting.copy()
                self._goals[i] = DroneGoal(
                    position=start_velocity * config.control_period, velocity=start_velocity,
                    heading=state.rotation[:, 0],
                )
                self._goal_steps[i] = 0
            self._noise = SensorNoise(
                config.seed, self.neighbour_map, proximity_std=config.proximity_noise,
                drift_std=config.odometry_drift, control_period=config.control_period,
            )
            self._created()
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ what an implementation supplies
    def _prepare(self) -> None:
        """Construction hook before the drones are created (e.g. a physics client and the scene)."""
        return None  # nothing to do by default

    @abstractmethod
    def _create_drone(self, agent_id: int, position: FloatArray, yaw: float, velocity: FloatArray) -> RigidBodyState:
        """Create drone ``agent_id`` at ``position`` [m, world], level, at ``yaw`` [rad], moving at ``velocity``
        [m/s, world]; return its state as the implementation holds it."""

    def _created(self) -> None:
        """Construction hook after the drones and the noise exist (e.g. start rendering step 0)."""
        return None  # nothing to do by default

    @abstractmethod
    def _read_states(self) -> dict[int, RigidBodyState]:
        """The rigid-body state of every drone at the current step, keyed by id (id order)."""

    @abstractmethod
    def _fly(self, goals: Mapping[int, DroneGoal]) -> None:
        """Fly every drone one control period towards its goal (``goals`` holds one per drone, odometry frame)."""

    def _render(self, agent_id: int, camera_position: FloatArray, camera_rotation: FloatArray) -> NDArray[np.uint8]:
        """The RGB uint8 (H, W, 3) image of drone ``agent_id``'s camera at the current step (rendered mode)."""
        raise NotImplementedError(f"{type(self).__name__} draws no images")

    def _stepped(self) -> None:
        """Hook at the end of :meth:`apply`, once the step has advanced (e.g. move the target)."""
        return None  # nothing to do by default

    # ------------------------------------------------------------------ state
    @property
    def step(self) -> int:
        """Current step k."""
        return self._step

    @property
    def time(self) -> float:
        """Current time t = k dk [s]."""
        return self._step * self.config.control_period

    @property
    def done(self) -> bool:
        """True once the last step of the run has been reached (no more :meth:`apply`)."""
        return self._step >= self.total_steps

    @property
    def focal_px(self) -> float:
        """Pinhole focal length [px] of every camera."""
        return self._focal_px

    def goal(self, agent_id: int) -> DroneGoal:
        """The goal drone ``agent_id`` currently flies to (odometry frame)."""
        return self._goals[agent_id]

    def render_ready(self) -> bool:
        """True when the world can draw images (always, unless an implementation renders elsewhere)."""
        self._require_open()
        return True

    def _require_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"{type(self).__name__} is closed")

    def _neighbours(self, explicit: Mapping[int, Sequence[int]] | None) -> dict[int, tuple[int, ...]]:
        if explicit is None:
            return {i: ring_neighbours(len(self.agent_ids), i, self.config.neighbours) for i in self.agent_ids}
        out: dict[int, tuple[int, ...]] = {}
        for i in self.agent_ids:
            if i not in explicit:
                raise ValueError(f"neighbour_map has no entry for agent {i}")
            ids = tuple(int(j) for j in explicit[i])
            bad = [j for j in ids if j == i or j not in self.agent_ids]
            if bad:
                raise ValueError(
                    f"neighbour_map[{i}] has invalid neighbour ids {bad} (ids are 1..{len(self.agent_ids)})"
                )
            out[i] = ids
        extra = sorted(set(explicit) - set(self.agent_ids))
        if extra:
            raise ValueError(f"neighbour_map has unknown agent ids {extra}")
        return out

    def _states(self) -> dict[int, RigidBodyState]:
        """:meth:`_read_states`, read once per step."""
        if "states" not in self._cache:
            self._cache["states"] = self._read_states()
        return self._cache["states"]  # type: ignore[return-value]

    def _mount_readings(self) -> dict[int, tuple[FloatArray, MountReading]]:
        """``{i: (camera centre [m, world], camera mount reading)}`` of the current step (cached).

        The camera centre is the drone's centre of mass.
        """
        if "mounts" not in self._cache:
            self._cache["mounts"] = {i: (state.position.copy(), self.camera_mounts[i].reading(state.rotation))
                                     for i, state in self._states().items()}
        return self._cache["mounts"]  # type: ignore[return-value]

    # ------------------------------------------------------------------ sensing
    def ground_truth(self) -> GroundTruth:
        """Ground truth of the current step (renders nothing)."""
        return self.sense(images=False).ground_truth

    def sense(self, *, images: bool = True) -> WorldObservation:
        """Sensor readings of every drone and the ground truth at the current step (cached per step).

        With ``images=False`` the observation holds no images (``image`` is None) and nothing
        waits for rendering; :meth:`images_as_ready` gives them. In "projection" mode both are
        the same.
        """
        self._require_open()
        base = self._observe()
        if not images or self.config.camera_mode != "rendered":
            return base
        if "full" not in self._cache:
            for _ in self.images_as_ready():
                pass
            agents = {i: replace(seen, image=self._images[i]) for i, seen in base.agents.items()}
            self._cache["full"] = replace(base, agents=agents)
        return self._cache["full"]  # type: ignore[return-value]

    def images_as_ready(self) -> Iterator[tuple[int, NDArray[np.uint8]]]:
        """The current step's camera images as ``(agent_id, RGB uint8 (H, W, 3))``, each as soon as it is ready.

        Images already drawn come first, then the others in id order as they are drawn. Every
        image of a step is drawn once (later calls and :meth:`sense` reuse them). Nothing in
        "projection" mode. Raises ``RuntimeError`` if the world steps while the iterator runs.
        """
        self._require_open()
        if self.config.camera_mode != "rendered":
            return
        k = self._step
        yield from list(self._images.items())
        if len(self._images) == len(self.agent_ids):
            return
        for agent_id, image in self._draw_missing():
            self._images[agent_id] = image
            yield agent_id, image
            self._check_same_step(k)

    def _draw_missing(self) -> Iterator[tuple[int, NDArray[np.uint8]]]:
        """The images of the current step not drawn yet, as they are drawn (here: in id order, one by one)."""
        readings = self._mount_readings()
        for i in self.agent_ids:
            if i not in self._images:
                eye, mount = readings[i]
                yield i, self._render(i, eye, mount.camera_rotation)

    def _check_same_step(self, step: int) -> None:
        if self._step != step:
            raise RuntimeError(f"{type(self).__name__}.images_as_ready: the world moved from step {step} to "
                               f"{self._step}")

    def _observe(self) -> WorldObservation:
        """The current step's observation without images (cached)."""
        cached = self._cache.get("observation")
        if isinstance(cached, WorldObservation):
            return cached
        k = self._step
        t = self.time
        cfg = self.config
        states = self._states()
        positions = {i: s.position for i, s in states.items()}
        target = self.trajectory.position[k].copy()
        readings = self._mount_readings()
        agents: dict[int, AgentObservation] = {}
        cam_rotations = []
        for i in self.agent_ids:
            eye, mount = readings[i]
            r_wc = mount.camera_rotation
            cam_rotations.append(r_wc)
            projection = None
            if cfg.camera_mode != "rendered":
                projection = ideal_detection(target, cfg.target_size, eye, r_wc, self._focal_px, cfg.image_size)
            agents[i] = AgentObservation(
                agent_id=i,
                step=k,
                time=t,
                image=None,
                projection=projection,
                camera_mounting=mount.mounting.copy(),
                mounting_quaternion=mount.mounting_quaternion.copy(),
                odometry=odometry_from_state(states[i], self.takeoff_points[i], self._noise.drift(i)),
                neighbours=proximity_readings(i, positions, self.neighbour_map[i], self._noise.proximity_noise(i)),
            )
        ids = self.agent_ids
        truth = GroundTruth(
            step=k,
            time=t,
            target_position=target,
            target_velocity=self.trajectory.velocity[k].copy(),
            agent_ids=ids,
            drone_positions=np.array([states[i].position for i in ids]),
            drone_orientations=np.array([matrix_to_quat(states[i].rotation) for i in ids]),
            drone_velocities=np.array([states[i].velocity for i in ids]),
            camera_orientations=np.array([matrix_to_quat(r) for r in cam_rotations]),
            camera_rotations=np.array(cam_rotations),
            odom_origins=np.array([self.takeoff_points[i] for i in ids]),
            focal_length_px=self._focal_px,
            image_width=cfg.image_size,
            image_height=cfg.image_size,
        )
        observation = WorldObservation(step=k, time=t, agents=agents, ground_truth=truth)
        self._cache["observation"] = observation
        return observation

    # ------------------------------------------------------------------ stepping
    def apply(self, goals: Mapping[int, DroneGoal], *, goal_steps: Mapping[int, int] | None = None) -> None:
        """Fly one control step towards ``goals`` (odometry frames), move the target, advance k.

        ``goal_steps``: the step each goal was given for, when that is not the current step (a late
        goal, free-running mode; at most the current step; one older than the goal the drone already
        has is ignored). Drones missing from ``goals`` keep their last goal (:func:`kept_goal`). Raises
        ``ValueError`` for unknown agent ids, goals that are not :class:`DroneGoal` or a goal step after
        the current one, and ``RuntimeError`` once :attr:`done`.
        """
        self._require_open()
        name = type(self).__name__
        if self.done:
            raise RuntimeError(f"{name}.apply: the run is over (step {self._step} of {self.total_steps})")
        unknown = sorted(set(goals) - set(self.agent_ids))
        if unknown:
            raise ValueError(f"{name}.apply: unknown agent ids {unknown} (ids are 1..{len(self.agent_ids)})")
        for i, goal in goals.items():
            if not isinstance(goal, DroneGoal):
                raise ValueError(f"{name}.apply: goal of agent {i} must be a DroneGoal, got {type(goal).__name__}")
        given = dict.fromkeys(goals, self._step)
        for i, step in (goal_steps or {}).items():
            if i not in goals or not 0 <= step <= self._step:
                raise ValueError(f"{name}.apply: goal step {step} of agent {i} is not that of a goal given "
                                 f"(at most the current step {self._step})")
            given[i] = step
        for i, step in given.items():
            if step >= self._goal_steps[i]:  # a late goal older than the one the drone flies is no news
                self._goals[i] = goals[i]
                self._goal_steps[i] = step
        self._fly({i: kept_goal(goal, self._step - self._goal_steps[i], self.config.control_period)
                   for i, goal in self._goals.items()})
        self._step += 1
        self._noise.advance()
        self._cache = {}
        self._images = {}
        self._stepped()

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Release what the world holds (idempotent)."""
        self._closed = True

    def __enter__(self) -> WorldBase:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
