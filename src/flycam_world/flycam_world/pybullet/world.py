"""The pybullet world: ground, moving target, N quadrotors flown by their SE(3) controllers, cameras.

One implementation of :class:`flycam_world.core.world.WorldBase` (the start state, the sensors,
the ground truth and the step bookkeeping are there): pybullet in ``p.DIRECT`` with
``physicsClientId`` on every call, numpy, and the flycam geometry helpers. No rclpy.

Scene (SPEC 2, 6):

- A textured ground plane at z = 0: a grey/green checker with luminance blotches (no red),
  generated procedurally (:func:`ground_texture`, fixed seed), written as a PNG into a
  temporary directory owned by the world, mapped onto a large quad with tiled texture
  coordinates (one texture tile per :data:`GROUND_TILE_M` metres).
- The target: a red box (rgba (1, 0, 0, 1)) of side ``target_size`` resting on the ground
  (centre at z = target_size / 2), moved kinematically along the trajectory at every step
  (``resetBasePositionAndOrientation``; it keeps the world axes). Its velocity is the
  trajectory velocity.
- The drones: :class:`~flycam_world.pybullet.quadrotor.Quadrotor` rigid bodies. :meth:`World.apply`
  flies dk with ``physics_substeps`` controlled physics steps; the controller's position reference
  moves along the feed-forward velocity and reaches the goal at t_{k+1}
  (:class:`~flycam_world.pybullet.quadrotor.TrackingSetpoint`).

Determinism: the same config gives bit-identical states and images (pybullet DIRECT, the
TinyRenderer, seeded noise drawn in a fixed order; see :mod:`flycam_world.core.sensors`).

Rendering: an image depends on the camera pose, the ground, the target pose and the drone poses.
The drones have no visual shape, but pybullet's TinyRenderer draws a body without one from its
collision shape, so every drone appears as a white box (0.7 x 0.7 x 0.12 m) in the cameras
that look at it (measured). :class:`VisualScene` describes what is drawn and
:func:`build_render_replica` rebuilds it in another pybullet client (ground and target with
:func:`build_visual_scene`, drones with :class:`~flycam_world.pybullet.quadrotor.Quadrotor`: the
world's own functions, in the world's creation order), so render worker processes
(:mod:`flycam_world.pybullet.render_pool`, ``World(..., render_workers=W)``) give the same images
bit for bit once they hold the same :class:`ScenePose`. With workers, :meth:`World.apply` hands
the poses of the new step to the pool at once, and :meth:`World.images_as_ready` yields each image
as soon as it is rendered.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.geometry import FloatArray
from flycam_world.core.se3 import QuadrotorParams, RigidBodyState
from flycam_world.core.world import DroneGoal, WorldBase, WorldConfig
from flycam_world.pybullet._pybullet import p
from flycam_world.pybullet.cameras import CameraModel, render_rgb
from flycam_world.pybullet.quadrotor import (
    Quadrotor,
    TrackingSetpoint,
    configure_physics,
    physics_period,
    run_control_step,
)
from flycam_world.pybullet.render_pool import RenderPool
from flycam_world.pybullet.scene import ScenePose, VisualScene, build_visual_scene, move_target

__all__ = ["World"]

class World(WorldBase):
    """The pybullet world of one flycam run (a :class:`~flycam_world.core.world.WorldBase`).

    Args:
        config: the scenario.
        quadrotor: physical parameters and gains of every drone (default: SPEC 5).
        neighbour_map: ``{agent_id: neighbour ids}`` overriding the ring neighbours.
        render_workers: "rendered" mode: number of render worker processes
            (:class:`~flycam_world.pybullet.render_pool.RenderPool`); 0 renders in this process. The
            images are the same bit for bit either way.

    Use as a context manager, or call :meth:`close` (which also stops the render workers).
    """

    def __init__(
        self,
        config: WorldConfig,
        *,
        quadrotor: QuadrotorParams | None = None,
        neighbour_map: Mapping[int, Sequence[int]] | None = None,
        render_workers: int = 0,
    ) -> None:
        if isinstance(render_workers, bool) or not isinstance(render_workers, int) or render_workers < 0:
            raise ValueError(f"World: render_workers must be an integer >= 0, got {render_workers!r}")
        self._pool: RenderPool | None = None
        self._requested_workers = render_workers
        self.params = quadrotor if quadrotor is not None else QuadrotorParams()
        self.camera = CameraModel(image_size=config.image_size, angle_of_view=config.angle_of_view)
        self._sub_dt = physics_period(config.control_period, config.physics_substeps)
        self._wind = np.asarray(config.wind, dtype=float)
        self._drones: dict[int, Quadrotor] = {}
        self._submitted = False  # the pool renders the current step
        super().__init__(config, neighbour_map=neighbour_map)

    # ----------------------------------------------------------------- WorldBase hooks
    def _prepare(self) -> None:
        self.visual_scene = VisualScene.of_trajectory(self.trajectory, self.config.target_size, self.config.n_cameras)
        self._tmp = tempfile.TemporaryDirectory(prefix="flycam_world_")
        self._client = p.connect(p.DIRECT)
        configure_physics(self._client, self._sub_dt, self.params.gravity)
        self._target_id = build_visual_scene(self._client, self.visual_scene, Path(self._tmp.name))

    def _create_drone(self, agent_id: int, position: FloatArray, yaw: float, velocity: FloatArray) -> RigidBodyState:
        drone = Quadrotor(self._client, self.params, position=position, yaw=yaw, velocity=velocity)
        self._drones[agent_id] = drone
        return drone.state()

    def _created(self) -> None:
        if self._requested_workers > 0 and self.config.camera_mode == "rendered":
            self._pool = RenderPool(self.visual_scene, self.camera, self._requested_workers)
        self._submit_render(eager=True)

    def _read_states(self) -> dict[int, RigidBodyState]:
        return {i: self._drones[i].state() for i in self.agent_ids}

    def _fly(self, goals: Mapping[int, DroneGoal]) -> None:
        setpoints = [
            TrackingSetpoint(
                position=self.takeoff_points[i] + goals[i].position, velocity=goals[i].velocity,
                heading=goals[i].heading,
            )
            for i in self.agent_ids
        ]
        run_control_step(
            self._client,
            [self._drones[i] for i in self.agent_ids],
            setpoints,
            control_period=self.config.control_period,
            physics_substeps=self.config.physics_substeps,
            wind_force=self._wind,
        )

    def _render(self, agent_id: int, camera_position: FloatArray, camera_rotation: FloatArray) -> NDArray[np.uint8]:
        return render_rgb(self._client, camera_position, camera_rotation, self.camera)

    def _stepped(self) -> None:
        move_target(self._client, self._target_id, self.trajectory.position[self._step])
        self._submitted = False
        self._submit_render(eager=True)

    # ----------------------------------------------------------------------------- state
    @property
    def client_id(self) -> int:
        """The pybullet client of this world."""
        return self._client

    @property
    def render_workers(self) -> int:
        """Number of render worker processes (0: images are rendered in this process)."""
        return 0 if self._pool is None else self._pool.workers

    @property
    def render_worker_pids(self) -> tuple[int, ...]:
        """Process ids of the render workers (empty without a pool)."""
        return () if self._pool is None else self._pool.pids

    def render_ready(self) -> bool:
        """True when every render worker has built its scene (always true without a pool)."""
        self._require_open()
        return self._pool is None or self._pool.ready()

    def scene_pose(self) -> ScenePose:
        """Target and drone poses of the current step as pybullet holds them (what a renderer needs)."""
        self._require_open()
        bodies = [self._drones[i].body_id for i in self.agent_ids]
        poses = [p.getBasePositionAndOrientation(body, physicsClientId=self._client) for body in bodies]
        target, _ = p.getBasePositionAndOrientation(self._target_id, physicsClientId=self._client)
        return ScenePose(
            target_position=np.array(target, dtype=float),
            drone_positions=np.array([position for position, _ in poses], dtype=float).reshape(-1, 3),
            drone_orientations=np.array([orientation for _, orientation in poses], dtype=float).reshape(-1, 4),
        )

    def _submit_render(self, *, eager: bool = False) -> None:
        """With a pool: hand the current step's scene pose and camera poses to the workers.

        ``eager`` (at construction and after :meth:`apply`): not once the run is over, since
        nobody senses the last step of a finished run.
        """
        if self._pool is None or self._submitted or (eager and self.done):
            return
        readings = self._mount_readings()
        self._pool.submit(self.scene_pose(), [(readings[i][0], readings[i][1].camera_rotation)
                                              for i in self.agent_ids])
        self._submitted = True

    def _draw_missing(self) -> Iterator[tuple[int, NDArray[np.uint8]]]:
        """Without a pool: rendered here, in id order. With one: in the order the workers finish them."""
        if self._pool is None:
            yield from super()._draw_missing()
            return
        self._submit_render()
        for index, image in self._pool.results():
            yield self.agent_ids[index], image

    # ---------------------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Disconnect the pybullet client and delete the temporary files (idempotent)."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        try:
            if self._pool is not None:
                self._pool.close()
        finally:
            try:
                if hasattr(self, "_client"):
                    p.disconnect(physicsClientId=self._client)
            finally:
                if hasattr(self, "_tmp"):
                    self._tmp.cleanup()

    def __enter__(self) -> World:
        return self

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            with contextlib.suppress(Exception):  # never raise from a finaliser
                self.close()
