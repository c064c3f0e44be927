"""Body-fixed pinhole cameras of the flying cameras: pybullet rendering and exact projection.

Frames (flycam geometry.py): the optical frame has x to the image right, y to the image
bottom, z along the optical axis. ``R_c`` (the mounting) maps optical to body coordinates,
``R_wc = R_body @ R_c`` optical to world. Image coordinates are centred, u right, v down, and
pixel (col, row) has its centre at ``u = col + 0.5 - W/2``, ``v = row + 0.5 - H/2``; image
row 0 is the top row, column 0 the left column.

The camera centre is the drone's centre of mass (the drone has no visual shape, so it does not
hide its own view).

Two modes (SPEC 2):

- ``"rendered"``: :func:`render_rgb` draws the scene with pybullet's ER_TINY_RENDERER (CPU,
  deterministic), shadows off, fixed light. The projection matrix is pybullet's
  ``computeProjectionMatrixFOV`` (vertical field of view = phi in degrees, aspect 1) with the
  principal point moved by half a pixel: TinyRenderer samples pixel (col, row) at the pixel's
  corner (u = col - W/2, v = row + 1 - H/2) instead of its centre, which would bias the red
  blob centroid by (+0.5, -0.5) px against :func:`geometry.project_points`.
- ``"projection"``: :func:`project_target` gives the exact pinhole projection of the target
  centre, what an ideal detector would report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.contract import CAMERA_MODES
from flycam_agent.common.geometry import FloatArray, focal_length_px, in_image, look_at_optical, project_points
from flycam_world.pybullet._pybullet import p

__all__ = [
    "CAMERA_MODES",
    "CameraModel",
    "TargetProjection",
    "camera_pose",
    "mounting_rotation",
    "project_target",
    "projection_matrix",
    "render_rgb",
    "view_matrix",
]


DEFAULT_IMAGE_SIZE_PX = 100
DEFAULT_ANGLE_OF_VIEW_RAD = math.pi / 5.0
#: near / far clipping planes of the renderer [m]
DEFAULT_NEAR_CLIP_M = 0.05
DEFAULT_FAR_CLIP_M = 200.0
#: light of the renderer: direction (world, from the scene towards the light) and coefficients
LIGHT_DIRECTION = (0.3, 0.2, 1.0)
LIGHT_COLOR = (1.0, 1.0, 1.0)
LIGHT_DISTANCE_M = 100.0
LIGHT_AMBIENT_COEFF = 0.65
LIGHT_DIFFUSE_COEFF = 0.35
LIGHT_SPECULAR_COEFF = 0.0


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of the square pinhole cameras.

    Attributes:
        image_size: W = H [px].
        angle_of_view: phi [rad], full angle on both axes (0 < phi < pi).
        near: near clipping distance [m] of the renderer.
        far: far clipping distance [m] of the renderer.
    """

    image_size: int = DEFAULT_IMAGE_SIZE_PX
    angle_of_view: float = DEFAULT_ANGLE_OF_VIEW_RAD
    near: float = DEFAULT_NEAR_CLIP_M
    far: float = DEFAULT_FAR_CLIP_M

    def __post_init__(self) -> None:
        if isinstance(self.image_size, bool) or not isinstance(self.image_size, int) or self.image_size <= 0:
            raise ValueError(f"CameraModel.image_size must be a positive integer [px], got {self.image_size!r}")
        focal_length_px(self.image_size, self.angle_of_view)
        if not (math.isfinite(self.near) and math.isfinite(self.far) and 0.0 < self.near < self.far):
            raise ValueError(
                f"CameraModel clipping planes need 0 < near < far, got near={self.near!r} far={self.far!r}"
            )

    @property
    def focal_px(self) -> float:
        """Focal length [px] ((W/2) / tan(phi/2), ~153.9 px for the defaults)."""
        return focal_length_px(self.image_size, self.angle_of_view)


@dataclass(frozen=True)
class TargetProjection:
    """Exact projection of the target centre into one camera.

    Attributes:
        u: centred image coordinate [px], to the right; NaN when behind the camera.
        v: centred image coordinate [px], downwards; NaN when behind the camera.
        in_front: the target centre is in front of the camera (positive depth).
        in_image: in front and inside the image, borders included (|u| <= W/2, |v| <= H/2).
    """

    u: float
    v: float
    in_front: bool
    in_image: bool


def mounting_rotation(
    body_rotation: FloatArray, camera_position: FloatArray, target_position: FloatArray
) -> FloatArray:
    """R_c (optical -> body) making the optical axis pass through the target.

    ``R_c = R_body^T R_wc`` with ``R_wc = look_at_optical(camera_position, target_position)``
    (image x horizontal, image y down). ``body_rotation`` is body to world; positions are
    world [m]. Used once, at k = 0 (SPEC 2).
    """
    r_wc = look_at_optical(np.asarray(camera_position, dtype=float), np.asarray(target_position, dtype=float))
    return np.asarray(body_rotation, dtype=float).T @ r_wc


def camera_pose(
    body_position: FloatArray, body_rotation: FloatArray, mounting: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Camera centre [m, world] and optical-to-world rotation ``R_body @ R_c`` of a body-fixed camera."""
    return np.asarray(body_position, dtype=float).copy(), np.asarray(body_rotation, dtype=float) @ mounting


def project_target(
    target_position: FloatArray, camera_position: FloatArray, camera_rotation: FloatArray, model: CameraModel
) -> TargetProjection:
    """Exact projection of ``target_position`` [m, world] into a camera (``camera_rotation`` optical -> world)."""
    uv, front = project_points(
        np.asarray(target_position, dtype=float), camera_position, camera_rotation, model.focal_px
    )
    inside = bool(front[0]) and bool(in_image(uv, model.image_size, model.image_size)[0])
    return TargetProjection(u=float(uv[0, 0]), v=float(uv[0, 1]), in_front=bool(front[0]), in_image=inside)


def view_matrix(camera_position: FloatArray, camera_rotation: FloatArray, client_id: int) -> tuple[float, ...]:
    """pybullet view matrix of a camera at ``camera_position`` [m] with optical-to-world ``camera_rotation``.

    ``computeViewMatrix(eye, eye + optical z, up = -optical y)``.
    """
    eye = np.asarray(camera_position, dtype=float)
    rot = np.asarray(camera_rotation, dtype=float)
    return tuple(
        p.computeViewMatrix(eye.tolist(), (eye + rot[:, 2]).tolist(), (-rot[:, 1]).tolist(), physicsClientId=client_id)
    )


def projection_matrix(model: CameraModel, client_id: int) -> tuple[float, ...]:
    """pybullet (OpenGL, column-major) projection matrix of the camera, half-pixel corrected.

    Vertical field of view phi [deg], aspect 1, the model's clipping planes; then the
    principal point is moved by half a pixel in x and y (entries [8] and [9], i.e. P[0][2]
    and P[1][2], += 1/W) so that pixel centres follow the geometry.py convention.
    """
    matrix = list(
        p.computeProjectionMatrixFOV(
            math.degrees(model.angle_of_view), 1.0, model.near, model.far, physicsClientId=client_id
        )
    )
    matrix[8] += 1.0 / model.image_size
    matrix[9] += 1.0 / model.image_size
    return tuple(matrix)


def render_rgb(
    client_id: int, camera_position: FloatArray, camera_rotation: FloatArray, model: CameraModel
) -> NDArray[np.uint8]:
    """Render the camera image: RGB uint8, shape (H, W, 3), row 0 at the top, column 0 at the left."""
    size = model.image_size
    _, _, rgba, _, _ = p.getCameraImage(
        size,
        size,
        viewMatrix=list(view_matrix(camera_position, camera_rotation, client_id)),
        projectionMatrix=list(projection_matrix(model, client_id)),
        shadow=0,
        lightDirection=list(LIGHT_DIRECTION),
        lightColor=list(LIGHT_COLOR),
        lightDistance=LIGHT_DISTANCE_M,
        lightAmbientCoeff=LIGHT_AMBIENT_COEFF,
        lightDiffuseCoeff=LIGHT_DIFFUSE_COEFF,
        lightSpecularCoeff=LIGHT_SPECULAR_COEFF,
        renderer=p.ER_TINY_RENDERER,
        flags=p.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client_id,
    )
    image = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)
    return np.ascontiguousarray(image[:, :, :3])
