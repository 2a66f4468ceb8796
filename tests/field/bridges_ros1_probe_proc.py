"""An independent ROS 1 process for ``test_bridges.py``: plain rospy, no ``bridge`` import.

Waits for the robot's first ``<ns>/slam/odometry`` (the robot stands still) and ``t9``
estimate, then publishes on ``<ns>/detections`` (nav_msgs/Odometry, the mapping of
bridge/detections.py, written here from the documented rules) detections of target
``t9`` (not in the scenario) at world ``TARGET``, stamped on the robot's clock (its last
SLAM pose stamp + ``AHEAD_S``), plus three that must be refused: a wrong frame, a NaN
covariance and a wall-clock stamp. Prints a JSON summary of what it sent and received.
Usage: bridges_ros1_probe_proc.py NAMESPACE ROBOT (ROS_MASTER_URI set by the caller, and
tests/bridge on PYTHONPATH)
"""

import json
import sys
import time

from debian_ros1 import use_debian_ros1  # tests/bridge

use_debian_ros1(("std_msgs", "geometry_msgs", "nav_msgs", "rosgraph_msgs", "diagnostic_msgs"))

import rospy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402

DETECT_S, DETECT_HZ, AHEAD_S = 5.0, 4.0, 1.0
TARGET, R_VAR = (8.0, 3.0), 0.04

ns, robot = sys.argv[1].rstrip("/"), sys.argv[2]
got = {"poses": [], "t9_track": [], "diagnostics": {}, "sent_stamps": []}


def on_pose(m):
    got["poses"].append({"stamp": m.header.stamp.to_sec(), "frame": m.header.frame_id,
                         "xy": [m.pose.pose.position.x, m.pose.pose.position.y]})  # fmt: skip


def on_target(m):
    if m.child_frame_id == "t9":
        cov = m.pose.covariance
        got["t9_track"].append([m.pose.pose.position.x, m.pose.pose.position.y, cov[0] + cov[7]])


def on_diag(m):
    for s in m.status:
        got["diagnostics"][s.name] = {kv.key: kv.value for kv in s.values}


rospy.init_node("bridges_ros1_probe", disable_signals=True)
rospy.Subscriber(f"{ns}/slam/odometry", Odometry, on_pose)
rospy.Subscriber(f"{ns}/targets/estimates", Odometry, on_target)
rospy.Subscriber("/diagnostics", DiagnosticArray, on_diag)
det = rospy.Publisher(f"{ns}/detections", Odometry, queue_size=100)
deadline = time.monotonic() + 45
# rospy connects each topic on its own: wait for a pose, a prior t9 estimate and the robot
while time.monotonic() < deadline and not (
    got["poses"] and got["t9_track"] and det.get_num_connections()
):
    time.sleep(0.05)


def detection(frame, stamp=None, var=R_VAR):
    """t9 seen from the robot's last SLAM pose."""
    m = Odometry()
    stamp = got["poses"][-1]["stamp"] + AHEAD_S if stamp is None else stamp
    m.header.stamp = rospy.Time.from_sec(stamp)
    m.header.frame_id, m.child_frame_id = frame, "t9"
    x, y = got["poses"][-1]["xy"]
    m.pose.pose.position.x, m.pose.pose.position.y = TARGET[0] - x, TARGET[1] - y
    cov = [0.0] * 36
    cov[0] = cov[7] = var
    m.pose.covariance = cov
    return m


got["connected"] = bool(got["poses"] and got["t9_track"]) and det.get_num_connections() > 0
got["t9_before"] = len(got["t9_track"])
if got["connected"]:
    frame = f"{robot}/base_link_enu"
    det.publish(detection("map"))  # wrong frame: the bridge rejects it
    det.publish(detection(frame, var=float("nan")))  # not finite: rejected
    det.publish(detection(frame, stamp=time.time()))  # wall clock, not the sim clock
    end, next_det = time.monotonic() + DETECT_S, time.monotonic()
    while time.monotonic() < end:
        if time.monotonic() >= next_det:
            m = detection(frame)
            det.publish(m)
            got["sent_stamps"].append(m.header.stamp.to_sec())
            next_det += 1.0 / DETECT_HZ
        time.sleep(0.01)
    time.sleep(2.5)
got["target_world"] = TARGET
got["first_pose"] = got["poses"][0] if got["poses"] else None
got["pose_count"] = len(got.pop("poses"))
rospy.signal_shutdown("probe done")
print(json.dumps(got))
