"""The camera mount of a flying camera (SPEC 2, revised): how the camera is held by the drone.

Pure numpy (no pybullet, no rclpy): both worlds (pybullet and kinematic) use it.

Frames (flycam geometry.py): optical frame x right, y down, z along the optical axis; ``R_body``
body to world; ``R_wc`` optical to world; ``R_bc`` optical to body (what a gimbal driver reports as
the transform base_link -> camera_optical).

At k = 0 the camera is aimed so that its optical axis passes through the target:
``R_wc(0) = R_body(0) R_c`` with ``R_c = R_body(0)^T look_at_optical(x_i(0), target(0))`` (defined by
its quaternion, as the world publishes it). Then, for k >= 0:

- ``locked`` (default; a 3-axis gimbal in lock mode, what filming drones carry, and the paper's
  Sec. VI "each camera is pointed towards the target with respect to its respective initial
  orientation R_i(0)"): ``R_wc(k) = R_wc(0)`` whatever the body does;
- ``follow`` (roll and pitch stabilised, yaw with the body; a gimbal in follow mode):
  ``R_wc(k) = Rz(psi(k) - psi(0)) R_wc(0)``, psi the body yaw (heading of the body x axis);
- ``rigid`` (body-fixed, the paper's Sec. III reading): ``R_wc(k) = R_body(k) R_c``.

The gimbal reports ``R_bc(k) = R_body(k)^T R_wc(k)`` (constant ``R_c`` for ``rigid``). It is
carried as a quaternion (x, y, z, w), w >= 0, and :meth:`CameraMount.mounting` gives the matrix
rebuilt from that quaternion, which is exactly what an agent rebuilds from the published message.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flycam_agent.geometry import FloatArray, look_at_optical, matrix_to_quat, quat_to_matrix, rot_z, yaw_of

__all__ = ["CAMERA_MOUNTS", "STABILISED_MOUNTS", "CameraMount", "MountReading"]

#: camera mount modes (scenario parameter ``camera_mount``); the first is the default
CAMERA_MOUNTS = ("locked", "follow", "rigid")
#: modes in which the gimbal moves the camera relative to the body, so the mount is reported every step
STABILISED_MOUNTS = ("locked", "follow")


@dataclass(frozen=True)
class MountReading:
    """The camera attitude of one drone at one step.

    Attributes:
        camera_rotation: R_wc, optical to world (3, 3): where the camera really looks.
        mounting_quaternion: R_bc as a quaternion (x, y, z, w), w >= 0, optical to body: what the
            gimbal reports (base_link -> camera_optical).
        mounting: R_bc (3, 3) rebuilt from ``mounting_quaternion`` (what an agent computes).
    """

    camera_rotation: FloatArray
    mounting_quaternion: FloatArray
    mounting: FloatArray


class CameraMount:
    """The mount of one drone's camera, aimed at the target at k = 0.

    Args:
        mode: one of :data:`CAMERA_MOUNTS`.
        body_rotation: R_body(0), body to world (3, 3).
        camera_position: camera centre at k = 0 [m, world].
        target_position: target centre at k = 0 [m, world].
    """

    def __init__(
        self, mode: str, body_rotation: FloatArray, camera_position: FloatArray, target_position: FloatArray
    ) -> None:
        if mode not in CAMERA_MOUNTS:
            raise ValueError(f"camera mount must be one of {CAMERA_MOUNTS}, got {mode!r}")
        self.mode = mode
        body0 = np.asarray(body_rotation, dtype=float)
        aim = look_at_optical(np.asarray(camera_position, dtype=float), np.asarray(target_position, dtype=float))
        # R_c is defined by its quaternion (what a drone publishes), so every mode starts from the
        # same numbers and `rigid` is bit-identical to the body-fixed camera of earlier versions.
        self.rigid_quaternion = matrix_to_quat(body0.T @ aim)
        self.rigid_mounting = quat_to_matrix(self.rigid_quaternion)
        self.initial_camera_rotation = body0 @ self.rigid_mounting
        self.initial_yaw = yaw_of(body0)

    @property
    def stabilised(self) -> bool:
        """True when the mount moves the camera relative to the body (reported every step)."""
        return self.mode in STABILISED_MOUNTS

    def camera_rotation(self, body_rotation: FloatArray) -> FloatArray:
        """R_wc(k), optical to world, for the body attitude R_body(k) (body to world)."""
        body = np.asarray(body_rotation, dtype=float)
        if self.mode == "rigid":
            return body @ self.rigid_mounting
        if self.mode == "locked":
            return self.initial_camera_rotation.copy()
        return rot_z(yaw_of(body) - self.initial_yaw) @ self.initial_camera_rotation

    def reading(self, body_rotation: FloatArray) -> MountReading:
        """Camera attitude and the gimbal's report for the body attitude R_body(k)."""
        r_wc = self.camera_rotation(body_rotation)
        if self.mode == "rigid":
            q = self.rigid_quaternion.copy()
            return MountReading(camera_rotation=r_wc, mounting_quaternion=q, mounting=self.rigid_mounting.copy())
        q = matrix_to_quat(np.asarray(body_rotation, dtype=float).T @ r_wc)
        return MountReading(camera_rotation=r_wc, mounting_quaternion=q, mounting=quat_to_matrix(q))
