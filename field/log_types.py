"""Message types of the run log: ROS 2 types where one exists, ours where none does.

Logs are MCAP files with ``ros2msg`` schemas and CDR payloads (serialized by
rosbags, no ROS installation needed), so ``ros2 bag``, Foxglove and rosbags open
them. Standard types carry what they can (``nav_msgs/msg/Odometry`` for SLAM poses,
``diagnostic_msgs/msg/DiagnosticArray`` for health); the types below exist because
no ROS type carries raw device bytes, the estimator's input journal, a 2-D target
estimate with its 4x4 covariance, or a fusion frame with its accounting.
"""

from __future__ import annotations

from functools import cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

CUSTOM_TYPES = {
    "fieldstack_msgs/msg/RawFrame": """
# One frame/packet/datagram exactly as a device delivered it, with its receive stamp
# (``stamp``, and ``stamp_s``: the same stamp as the exact float the driver used, so
# that a replay re-creates identical measurement stamps).
builtin_interfaces/Time stamp
float64 stamp_s
string device
uint8[] data
""",
    "fieldstack_msgs/msg/TargetEstimate": """
# A robot's estimate of a target: state [X, Xdot, Y, Ydot] (paper eq. 8), 4x4 covariance
# row-major, and the fusion mode that produced it.
builtin_interfaces/Time stamp
string robot
string target_id
float64[4] state
float64[16] covariance
string mode
""",
    "fieldstack_msgs/msg/LinkFrame": """
# A fusion frame sent or received on a link (the encoded wire bytes), with accounting.
builtin_interfaces/Time stamp
string robot
string peer
string direction
string kind
uint32 seq
uint32 epoch
uint32 bytes
uint32 bytes_homogeneous
string status
uint8[] data
""",
    "fieldstack_msgs/msg/JournalEntry": """
# One event the estimator consumed, in consumption order (field replay feeds the same):
# kind "m" measurement (source = device, index = its n-th measurement), "f" link frame
# (source = peer, data = wire bytes), "c" fusion round closed, "r" peer restart
# (source = peer, index = its new epoch).
builtin_interfaces/Time stamp
string kind
string source
uint64 index
uint8[] data
""",
}


@cache
def typestore() -> Typestore:
    """ROS 2 Jazzy types plus the fieldstack types above."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in CUSTOM_TYPES.items():
        store.register(get_types_from_msg(text, name))
    return store
