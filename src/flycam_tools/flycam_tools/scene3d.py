"""The 3D scene of a run for Foxglove and RViz: a TF tree and markers, built from what the recorder receives.

The recorder (:mod:`flycam_tools.recorder`) writes into every bag, from messages it already
records (the agents' inputs are unchanged):

- ``/tf_static`` (tf2_msgs/TFMessage): ``world -> fc<i>/odom`` for every drone, a pure
  translation to its take-off point (``odom_origins`` of the first /flycam/ground_truth; odometry
  axes are parallel to ENU, docs/INTERFACES.md); with a rigid camera mount also
  ``fc<i>/base_link -> fc<i>/camera_optical`` (the latched ``camera/mounting``).
- ``/tf`` (tf2_msgs/TFMessage), one per step k, stamped t_k: ``fc<i>/odom -> fc<i>/base_link``
  from the drone's odometry (what its flight controller measures: drift included when the
  scenario has ``odometry_drift``), and with a stabilised mount (``locked``, ``follow``)
  ``fc<i>/base_link -> fc<i>/camera_optical`` from that step's ``camera/mounting``; and
  ``world -> target`` (the ground-truth target centre, axes of the world), for a view that follows it.
- ``/flycam/markers`` (visualization_msgs/MarkerArray), one per step, frame ``world``, from the
  ground truth: the target (a cube of ``target_size``), the drone bodies, a label per drone,
  the optical axis of every camera down to the ground, the cameras' footprints on the ground
  (:func:`flycam_tools.footprints.footprint`) and the formation ring (drones in id order).

One builder, two sinks: :class:`SceneBuilder` turns a step's recorded messages (CDR bytes, as
they arrive) into these scene messages; the recorder writes them into the bag and the live view
(:mod:`flycam_tools.live_view`) serialises the same objects for Foxglove, so the two cannot differ.

tf2_msgs is not a PyPI wheel, so every message here is built and serialized with rosbags' ROS 2
Jazzy typestore (standard definitions, as a stock Jazzy install has them). Pure Python + numpy:
no rclpy.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore

from flycam_agent.common.contract import (
    GLOBAL_TOPIC_TYPES,
    GROUND_TRUTH_TOPIC,
    MARKERS_TOPIC,
    MOUNTING,
    NS_PER_S,
    ODOM,
    TARGET_FRAME,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    WORLD_FRAME,
    drone_topic,
)
from flycam_agent.common.geometry import FloatArray
from flycam_agent.ros import cdr
from flycam_tools.footprints import GROUND_Z_M, footprint, ground_hit
from flycam_tools.live_metrics import ground_truth_row
from flycam_tools.metrics import GroundTruthSeries

__all__ = [
    "MARKERS_TOPIC",
    "MARKER_TYPE",
    "SCENE_TOPICS",
    "TARGET_FRAME",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
    "TF_TYPE",
    "WORLD_FRAME",
    "WORLD_STATE_TYPE",
    "SceneBuilder",
    "SceneMessage",
    "base_frame",
    "camera_frame",
    "drone_colour",
    "ground_truth_of_cdr",
    "odom_frame",
    "scene_marker_fields",
    "scene_markers",
    "tf_message",
    "transform",
]

IDENTITY: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
TF_TYPE = GLOBAL_TOPIC_TYPES[TF_TOPIC]
MARKER_TYPE = GLOBAL_TOPIC_TYPES[MARKERS_TOPIC]
WORLD_STATE_TYPE = GLOBAL_TOPIC_TYPES[GROUND_TRUTH_TOPIC]
SCENE_TOPICS: tuple[tuple[str, str], ...] = (
    (TF_STATIC_TOPIC, TF_TYPE), (TF_TOPIC, TF_TYPE), (MARKERS_TOPIC, MARKER_TYPE))
"""The topics of the 3D scene (name, rosbags type name), in the order a bag adds them."""

# visualization_msgs/Marker constants
CUBE, LINE_STRIP, LINE_LIST, TEXT_VIEW_FACING = 1, 4, 5, 9
ADD, DELETE = 0, 2

BODY_SIZE_M = (0.6, 0.6, 0.15)
"""Drawn drone body: a flat box [m], x forward (body axes)."""
LINE_WIDTH_M = 0.06
RING_WIDTH_M = 0.08
LABEL_HEIGHT_M = 0.7
LABEL_ABOVE_M = 0.8
FOOTPRINT_LIFT_M = 0.02  # footprints drawn just above the ground so the grid does not hide them
TARGET_RGBA = (0.9, 0.1, 0.1, 1.0)
RING_RGBA = (1.0, 1.0, 1.0, 0.8)
DRONE_RGB: tuple[tuple[float, float, float], ...] = (
    (0.122, 0.467, 0.706), (1.0, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133), (0.090, 0.745, 0.812),
)
"""matplotlib's tab10, the colours of the drones in the judge's figures too."""


def odom_frame(agent_id: int) -> str:
    """``fc<i>/odom``."""
    return f"fc{agent_id}/odom"


def base_frame(agent_id: int) -> str:
    """``fc<i>/base_link``."""
    return f"fc{agent_id}/base_link"


def camera_frame(agent_id: int) -> str:
    """``fc<i>/camera_optical``."""
    return f"fc{agent_id}/camera_optical"


def drone_colour(index: int, alpha: float = 1.0) -> tuple[float, float, float, float]:
    """RGBA of the drone at position ``index`` of the agent ids."""
    r, g, b = DRONE_RGB[index % len(DRONE_RGB)]
    return (r, g, b, alpha)


def _stamp(ts: Typestore, stamp_ns: int) -> Any:
    return ts.types["builtin_interfaces/msg/Time"](sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S)


def _header(ts: Typestore, frame: str, stamp_ns: int) -> Any:
    return ts.types["std_msgs/msg/Header"](stamp=_stamp(ts, stamp_ns), frame_id=frame)


def _vector3(ts: Typestore, v: Sequence[float] | FloatArray) -> Any:
    return ts.types["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _point(ts: Typestore, v: Sequence[float] | FloatArray) -> Any:
    return ts.types["geometry_msgs/msg/Point"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quaternion(ts: Typestore, q: Sequence[float] | FloatArray) -> Any:
    return ts.types["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def transform(
    ts: Typestore,
    parent: str,
    child: str,
    stamp_ns: int,
    translation: Sequence[float] | FloatArray,
    rotation_xyzw: Sequence[float] | FloatArray = (0.0, 0.0, 0.0, 1.0),
) -> Any:
    """geometry_msgs/TransformStamped ``parent -> child`` (child's pose in the parent frame) at ``stamp_ns``."""
    return ts.types["geometry_msgs/msg/TransformStamped"](
        header=_header(ts, parent, stamp_ns),
        child_frame_id=child,
        transform=ts.types["geometry_msgs/msg/Transform"](translation=_vector3(ts, translation),
                                                          rotation=_quaternion(ts, rotation_xyzw)),
    )


def tf_message(ts: Typestore, transforms: Sequence[Any]) -> Any:
    """tf2_msgs/TFMessage holding ``transforms``."""
    return ts.types[TF_TYPE](transforms=list(transforms))


def _xyz(v: Sequence[float] | FloatArray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _xyzw(q: Sequence[float] | FloatArray) -> tuple[float, float, float, float]:
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _fields(ns: str, marker_id: int, marker_type: int, *, rgba: tuple[float, float, float, float],
            scale: Sequence[float] = (1.0, 1.0, 1.0), position: Sequence[float] | FloatArray = (0.0, 0.0, 0.0),
            orientation: Sequence[float] | FloatArray = (0.0, 0.0, 0.0, 1.0),
            points: Sequence[Sequence[float]] = (), text: str = "", action: int = ADD) -> cdr.MarkerFields:
    return cdr.MarkerFields(ns, marker_id, marker_type, action, _xyz(position), _xyzw(orientation), _xyz(scale),
                            rgba, points, text)


def _rows(points: Sequence[Sequence[float] | FloatArray] | FloatArray) -> list[list[float]]:
    """(x, y, z) rows as Python floats, converted once (the scene's hot path)."""
    return np.asarray(points, dtype=np.float64).reshape(-1, 3).tolist() if len(points) else []


def scene_marker_fields(gt: GroundTruthSeries, row: int, *, target_size: float) -> list[cdr.MarkerFields]:
    """The markers of row ``row`` of ``gt`` (world frame): what the scene shows, once, for both serialisations
    (:func:`scene_markers` as rosbags objects, :func:`flycam_agent.ros.cdr.encode_marker_array` as CDR).

    Namespaces (ids = index of the drone in ``agent_ids``): ``target``, ``drones`` (bodies at the
    true poses), ``labels`` (``fc<i>``), ``view_rays`` (optical axis to the ground, one LINE_LIST),
    ``footprints`` (image border on the ground, one LINE_STRIP per camera), ``formation`` (the ring).
    """
    markers = [_fields("target", 0, CUBE, rgba=TARGET_RGBA, scale=(target_size,) * 3,
                       position=gt.target_position[row])]
    positions = gt.drone_position[row]
    orientations = gt.drone_orientation[row] if gt.drone_orientation is not None else None
    rays: list[FloatArray] = []
    for col, agent in enumerate(gt.agent_ids):
        pos = positions[col]
        colour = drone_colour(col)
        body_q = orientations[col] if orientations is not None else (0.0, 0.0, 0.0, 1.0)
        markers.append(_fields("drones", col, CUBE, rgba=colour, scale=BODY_SIZE_M, position=pos, orientation=body_q))
        markers.append(_fields("labels", col, TEXT_VIEW_FACING, rgba=(1.0, 1.0, 1.0, 1.0),
                               scale=(0.0, 0.0, LABEL_HEIGHT_M), position=pos + np.array([0.0, 0.0, LABEL_ABOVE_M]),
                               text=f"fc{int(agent)}"))
        rotation = gt.camera_rotation[row, col]
        hit = ground_hit(pos, rotation[:, 2])
        rays += [pos, np.array([hit[0], hit[1], GROUND_Z_M])]
        polygon = footprint(pos, rotation, gt.focal_px, gt.width, gt.height)
        if polygon.size:
            ground = np.column_stack([polygon, np.full(len(polygon), GROUND_Z_M + FOOTPRINT_LIFT_M)])
            markers.append(_fields("footprints", col, LINE_STRIP, rgba=colour, scale=(LINE_WIDTH_M, 0.0, 0.0),
                                   points=_rows(ground)))
        else:  # this camera sees no ground now: remove its footprint of an earlier step
            markers.append(_fields("footprints", col, LINE_STRIP, rgba=colour, action=DELETE))
    markers.append(_fields("view_rays", 0, LINE_LIST, rgba=(1.0, 1.0, 0.4, 0.9), scale=(LINE_WIDTH_M / 2, 0.0, 0.0),
                           points=_rows(rays)))
    if gt.n_agents >= 2:
        markers.append(_fields("formation", 0, LINE_STRIP, rgba=RING_RGBA, scale=(RING_WIDTH_M, 0.0, 0.0),
                               points=_rows([*positions, positions[0]])))
    return markers


def _marker(ts: Typestore, stamp_ns: int, m: cdr.MarkerFields) -> Any:
    types = ts.types
    point = types["geometry_msgs/msg/Point"]
    return types["visualization_msgs/msg/Marker"](
        header=_header(ts, WORLD_FRAME, stamp_ns),
        ns=m.ns,
        id=m.id,
        type=m.type,
        action=m.action,
        pose=types["geometry_msgs/msg/Pose"](position=_point(ts, m.position),
                                             orientation=_quaternion(ts, m.orientation)),
        scale=_vector3(ts, m.scale),
        color=types["std_msgs/msg/ColorRGBA"](r=m.rgba[0], g=m.rgba[1], b=m.rgba[2], a=m.rgba[3]),
        lifetime=types["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),  # until replaced at the next step
        frame_locked=False,
        points=[point(x=x, y=y, z=z) for x, y, z in m.points],
        colors=[],
        texture_resource="",
        texture=types["sensor_msgs/msg/CompressedImage"](header=_header(ts, "", 0), format="",
                                                          data=np.zeros(0, dtype=np.uint8)),
        uv_coordinates=[],
        text=m.text,
        mesh_resource="",
        mesh_file=types["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)),
        mesh_use_embedded_materials=False,
    )


def scene_markers(ts: Typestore, gt: GroundTruthSeries, row: int, *, target_size: float) -> Any:
    """visualization_msgs/MarkerArray (rosbags object) of row ``row`` of ``gt``, stamped with its time: the
    reference serialisation of :func:`scene_marker_fields` (the bag and the live view use the CDR encoder,
    which a test holds to the same bytes)."""
    stamp_ns = round(float(gt.time[row]) * NS_PER_S)
    return ts.types[MARKER_TYPE](markers=[_marker(ts, stamp_ns, m)
                                          for m in scene_marker_fields(gt, row, target_size=target_size)])


def ground_truth_of_cdr(typestore: Typestore, data: bytes | memoryview) -> GroundTruthSeries:
    """The one-step ground truth of a /flycam/ground_truth message's CDR. Raises ValueError when unusable."""
    try:
        msg = typestore.deserialize_cdr(bytes(data), WORLD_STATE_TYPE)
    except (ValueError, IndexError, struct.error) as err:  # rosbags' errors of a short or garbled payload
        raise ValueError(f"undecodable {WORLD_STATE_TYPE}: {err}") from err
    return ground_truth_row(msg)


@dataclass(frozen=True)
class SceneMessage:
    """One message of the 3D scene: its topic, type name (``pkg/msg/Name``) and CDR bytes."""

    topic: str
    msgtype: str
    data: bytes


class SceneBuilder:
    """The 3D scene of a run from the messages of each step, as CDR bytes keyed by topic.

    Args:
        typestore: a rosbags typestore with the flycam messages (:func:`flycam_tools.bag.flycam_typestore`).
        agent_ids: the drones' ids, in order.
        stabilised: the camera mount is stabilised (``camera/mounting`` per step) rather than rigid (latched).
        target_size: edge of the target cube [m].

    ``static`` holds every ``/tf_static`` message built so far, for a sink that re-sends them to late joiners.
    """

    def __init__(self, typestore: Typestore, agent_ids: Sequence[int], *, stabilised: bool,
                 target_size: float) -> None:
        self.typestore = typestore
        self.agent_ids = [int(i) for i in agent_ids]
        self.stabilised = stabilised
        self.target_size = float(target_size)
        self.origins_built = False
        self.static: list[SceneMessage] = []

    def truth(self, data: bytes | memoryview) -> GroundTruthSeries:
        """The one-step ground truth of a /flycam/ground_truth message's CDR. Raises ValueError when unusable."""
        return ground_truth_of_cdr(self.typestore, data)

    @staticmethod
    def mounting_transform(data: bytes | memoryview, stamp_ns: int) -> cdr.TransformFields:
        """base_link -> camera_optical of a camera/mounting message's CDR, restamped (its frames are the contract's)."""
        return cdr.decode_transform(data)._replace(stamp_ns=stamp_ns)

    def latched_mounting(self, data: bytes | memoryview, stamp_ns: int) -> SceneMessage:
        """A rigid camera's latched mounting as a /tf_static message."""
        return self._static(cdr.encode_tf_message([self.mounting_transform(data, stamp_ns)]))

    def step(self, bucket: Mapping[str, bytes], stamp_ns: int, truth: GroundTruthSeries | None, *,
             tf: bool = True, markers: bool = True) -> list[SceneMessage]:
        """The scene of one step: /tf_static (once, from the first ground truth with odometry origins), /tf
        (odom -> base_link per drone from its odometry, base_link -> camera_optical of a stabilised mount,
        world -> target) and /flycam/markers, from the step's messages that are in ``bucket``.
        ``tf=False`` / ``markers=False`` leave that part out (a live view nobody watches it in)."""
        out: list[SceneMessage] = []
        if not self.origins_built and truth is not None and truth.odom_origin is not None:
            static = [cdr.TransformFields(stamp_ns, WORLD_FRAME, odom_frame(int(i)), _xyz(origin), IDENTITY)
                      for i, origin in zip(truth.agent_ids, truth.odom_origin, strict=True)]
            out.append(self._static(cdr.encode_tf_message(static)))
            self.origins_built = True
        transforms: list[cdr.TransformFields] = []
        for i in self.agent_ids if tf else ():
            odom_data = bucket.get(drone_topic(i, ODOM))
            if odom_data is not None:
                odom = cdr.decode_odometry(odom_data)
                transforms.append(cdr.TransformFields(stamp_ns, odom_frame(i), base_frame(i), odom.position,
                                                      odom.orientation))
            mounting = bucket.get(drone_topic(i, MOUNTING)) if self.stabilised else None
            if mounting is not None:
                transforms.append(self.mounting_transform(mounting, stamp_ns))
        if tf and truth is not None:
            transforms.append(cdr.TransformFields(stamp_ns, WORLD_FRAME, TARGET_FRAME, _xyz(truth.target_position[0]),
                                                  IDENTITY))
        if transforms:
            out.append(SceneMessage(TF_TOPIC, TF_TYPE, cdr.encode_tf_message(transforms)))
        if markers and truth is not None:
            out.append(SceneMessage(MARKERS_TOPIC, MARKER_TYPE, cdr.encode_marker_array(
                stamp_ns, WORLD_FRAME, scene_marker_fields(truth, 0, target_size=self.target_size))))
        return out

    def _static(self, data: bytes) -> SceneMessage:
        message = SceneMessage(TF_STATIC_TOPIC, TF_TYPE, data)
        self.static.append(message)
        return message
