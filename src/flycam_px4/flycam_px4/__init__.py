"""flycam_px4: the unchanged flycam agents on PX4's flight stack, one bridge per vehicle (docs/PX4.md).

``core/`` is pure (frames, setpoints, the mission state machine, SIH homes, the per-drone plan); ``ros/``
holds the bridge node (``flycam-px4-bridge``), the SITL scene node (``flycam-px4-scene``) and the
px4_msgs edge. Only ``ros/`` needs px4_msgs.
"""

__version__ = "0.1.0"
