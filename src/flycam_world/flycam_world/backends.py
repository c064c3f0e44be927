"""The world implementations by name: what the world node and the reference loop host.

``pybullet`` (:class:`flycam_world.pybullet.world.World`) and ``kinematic``
(:class:`flycam_world.kinematic.world.KinematicWorld`), both :class:`~flycam_world.core.world.WorldModel`.
Each is imported only when it is asked for, so a kinematic run never loads pybullet. A new world is
one more branch here and a module of its own. :func:`make_external_world` gives the third kind, a
world whose drones are flown elsewhere (:class:`flycam_world.pybullet.external.ExternalWorld`, for PX4
SITL): it needs a pose source, so it is not picked by name from a scenario.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from flycam_agent.common.contract import WORLD_BACKENDS
from flycam_world.core.se3 import RigidBodyState
from flycam_world.core.world import WorldConfig, WorldModel

__all__ = ["WORLD_BACKENDS", "make_external_world", "make_world"]


def make_world(
    backend: str, config: WorldConfig, *, render_workers: int = 0, lag_time_constant: float = 0.0
) -> WorldModel:
    """A world of implementation ``backend`` for ``config``.

    Args:
        backend: one of :data:`WORLD_BACKENDS`.
        config: the scenario's world share.
        render_workers: pybullet, rendered mode: render worker processes; -1 picks the default for
            this machine (or ``$FLYCAM_RENDER_WORKERS``), 0 renders in this process.
        lag_time_constant: kinematic: first-order lag [s] of the drones towards their goals.

    Raises ``ValueError`` (one line) for an unknown backend or a bad setting.
    """
    if backend == "pybullet":
        from flycam_world.pybullet.render_pool import render_workers_setting
        from flycam_world.pybullet.world import World

        workers = render_workers_setting(render_workers, config.n_cameras) if config.camera_mode == "rendered" else 0
        return World(config, render_workers=workers)
    if backend == "kinematic":
        from flycam_world.kinematic.world import KinematicWorld

        return KinematicWorld(config, lag_time_constant=lag_time_constant)
    raise ValueError(f"world backend must be one of {WORLD_BACKENDS}, got {backend!r}")


def make_external_world(
    config: WorldConfig, pose_source: Callable[[], Mapping[int, RigidBodyState]], *, render_workers: int = 0
) -> WorldModel:
    """A world of drones flown elsewhere (:class:`~flycam_world.pybullet.external.ExternalWorld`): the
    pybullet scene, cameras and sensors around the poses ``pose_source`` reports (world frame, ENU).

    ``render_workers`` as in :func:`make_world`. Raises ``ValueError`` (one line) for a bad setting.
    """
    from flycam_world.pybullet.external import ExternalWorld
    from flycam_world.pybullet.render_pool import render_workers_setting

    workers = render_workers_setting(render_workers, config.n_cameras) if config.camera_mode == "rendered" else 0
    return ExternalWorld(config, pose_source=pose_source, render_workers=workers)
