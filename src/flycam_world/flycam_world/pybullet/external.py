"""A world whose drones are flown elsewhere: the world node's sensing without its dynamics.

:class:`ExternalWorld` is the pybullet world (:class:`~flycam_world.pybullet.world.World`: the same
ground, target, cameras, TinyRenderer, ideal detector, proximity sensor, ground truth and step
bookkeeping) with the quadrotor dynamics taken out. The drones are flown by something outside the
process (PX4 SITL through ``flycam_px4``, or real vehicles), and a *pose source* says where they are:
a callable that returns the latest known :class:`~flycam_world.core.se3.RigidBodyState` of each
drone (world frame, ENU), polled once per step when the world senses. The world

- moves each drone's pybullet body to its reported pose (so the drones appear in each other's
  images, as in the simulated world) and renders every camera from it;
- never integrates physics: :meth:`apply` only advances the step and moves the target (the goals
  are counted by the host, flown by the external flight controllers);
- keeps a drone's last reported pose when the source has nothing new for it (a vehicle that stopped
  reporting stays where it was last seen; its start state, Eq. 11, until its first report).

The camera mount (:class:`~flycam_world.core.mount.CameraMount`) is built as in every world, from
the planned take-off attitude (level, ``takeoff_yaw``) and the target's start, so a gimbal driver
beside the flight controller that builds the same mount reports the same ``R_bc`` (``flycam_px4``
does). Odometry and the camera mount report are the vehicles' own in that setting: a host that runs
this world publishes neither (:class:`flycam_world.ros.node.WorldNode`, ``flies_drones=False``).

No rclpy, no message types: the pose source converts whatever the vehicles report.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from flycam_agent.common.geometry import FloatArray, matrix_to_quat
from flycam_world.core.se3 import RigidBodyState
from flycam_world.core.world import DroneGoal, WorldConfig
from flycam_world.pybullet._pybullet import p
from flycam_world.pybullet.world import World

__all__ = ["ExternalWorld", "PoseSource"]

PoseSource = Callable[[], Mapping[int, RigidBodyState]]
"""The latest known state of each drone that has reported one (world frame, ENU; a subset of the ids)."""


class ExternalWorld(World):
    """The pybullet world's scene and sensors around drones flown elsewhere (module docstring).

    Args:
        config: the scenario (``physics_substeps`` and ``wind`` are not used: nothing is simulated).
        pose_source: the latest state of each drone (:data:`PoseSource`); polled once per step.
        neighbour_map: ``{agent_id: neighbour ids}`` overriding the ring neighbours.
        render_workers: "rendered" mode: render worker processes (0 renders in this process).
    """

    def __init__(
        self,
        config: WorldConfig,
        *,
        pose_source: PoseSource,
        neighbour_map: Mapping[int, Sequence[int]] | None = None,
        render_workers: int = 0,
    ) -> None:
        if not callable(pose_source):
            raise ValueError(f"ExternalWorld: pose_source must be callable, got {type(pose_source).__name__}")
        self._pose_source = pose_source
        self._latest: dict[int, RigidBodyState] = {}
        super().__init__(config, neighbour_map=neighbour_map, render_workers=render_workers)

    def _create_drone(self, agent_id: int, position: FloatArray, yaw: float, velocity: FloatArray) -> RigidBodyState:
        state = super()._create_drone(agent_id, position, yaw, velocity)
        self._latest[agent_id] = state
        return state

    def _read_states(self) -> dict[int, RigidBodyState]:
        reported = self._pose_source()
        unknown = sorted(set(reported) - set(self.agent_ids))
        if unknown:
            raise ValueError(f"ExternalWorld: the pose source reports unknown drones {unknown} "
                             f"(ids are 1..{len(self.agent_ids)})")
        for i, state in reported.items():
            if not isinstance(state, RigidBodyState):
                raise ValueError(f"ExternalWorld: the pose of drone {i} must be a RigidBodyState, "
                                 f"got {type(state).__name__}")
            self._latest[i] = state
            p.resetBasePositionAndOrientation(self._drones[i].body_id, state.position.tolist(),
                                              matrix_to_quat(state.rotation).tolist(),
                                              physicsClientId=self._client)
        return dict(sorted(self._latest.items()))

    def _fly(self, goals: Mapping[int, DroneGoal]) -> None:
        """Nothing: the drones are flown by their own flight controllers."""
        return None
