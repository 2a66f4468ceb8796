"""Test double of LIO-SAM (ros-zenoh-integration.md §2): a rospy node in its own process.

It speaks LIO-SAM's topics and is written independently of ``bridge.ros1``:
- checks every ``points_raw`` cloud as ``imageProjection.cpp`` would (fields, offsets,
  datatypes, point_step 22, is_dense) and counts layout errors;
- needs IMU orientation; a cloud is mapped once IMU covers its end (+0.3 s);
- "scan matching" against a known map: the cloud is the world landmark set seen from the
  robot, so position = landmark centroid - R * body centroid, R from the IMU;
- LIO-SAM's back end: keyframes every 1 m / 0.2 rad, prior + constant between noise
  (§2.4), ``addGPSFactor`` gating (§2.3), ISAM2 with QR;
- publishes ``lio_sam/mapping/odometry`` per scan, ``lio_sam/mapping/path`` per keyframe,
  and (test only) a JSON report on ``lio_sam_double/report``.

Usage: lio_sam_double_node.py NAMESPACE CENTROID_X CENTROID_Y CENTROID_Z
"""

import json
import math
import sys
import threading
import time

from debian_ros1 import use_debian_ros1

use_debian_ros1(("std_msgs", "geometry_msgs", "nav_msgs", "sensor_msgs", "rosgraph_msgs"))

import gtsam  # noqa: E402
import numpy as np  # noqa: E402
import rospy  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry, Path  # noqa: E402
from sensor_msgs.msg import Imu, PointCloud2  # noqa: E402
from std_msgs.msg import String  # noqa: E402

EXPECTED = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("ring", 16, 4),
            ("time", 18, 7)]  # fmt: skip
GPS_COV_THRESHOLD, POSE_COV_THRESHOLD = 2.0, 25.0

ns, centroid = sys.argv[1], np.array([float(v) for v in sys.argv[2:5]])
lock = threading.Lock()
clouds, imus, gps_queue = [], [], []
report = {"clouds": 0, "layout_errors": [], "imu": 0, "imu_no_orientation": 0, "gps": 0,
          "keyframes": 0, "gps_factors": [], "pose_cov_xy": [1e8, 1e8]}  # fmt: skip


def on_cloud(msg):
    fields = [(f.name, f.offset, f.datatype) for f in msg.fields]
    problems = []
    if fields != EXPECTED:
        problems.append(f"fields {fields}")
    if msg.point_step != 22 or msg.row_step != 22 * msg.width or len(msg.data) != msg.row_step:
        problems.append(f"point_step {msg.point_step} row_step {msg.row_step}")
    if not msg.is_dense:
        problems.append("is_dense false")  # LIO-SAM: ros::shutdown()
    with lock:
        report["clouds"] += 1
        if problems:
            report["layout_errors"].append(problems)
            return
        dtype = np.dtype(
            {
                "names": ["x", "y", "z", "ring", "time"],
                "formats": ["<f4"] * 3 + ["<u2", "<f4"],
                "offsets": [0, 4, 8, 16, 18],
                "itemsize": 22,
            }
        )
        pts = np.frombuffer(bytes(msg.data), dtype=dtype)
        body = np.array([pts["x"].mean(), pts["y"].mean(), pts["z"].mean()])
        clouds.append((msg.header.stamp.to_sec(), body))


def on_imu(msg):
    q = msg.orientation
    with lock:
        if q.x == q.y == q.z == q.w == 0.0:
            report["imu_no_orientation"] += 1
            return
        report["imu"] += 1
        imus.append((msg.header.stamp.to_sec(), gtsam.Rot3.Quaternion(q.w, q.x, q.y, q.z)))


def on_gps(msg):
    with lock:
        report["gps"] += 1
        gps_queue.append(msg)


def name(topic):
    return f"/{ns}/{topic}"


rospy.init_node("lio_sam_double", disable_signals=True)
rospy.Subscriber(name("points_raw"), PointCloud2, on_cloud, queue_size=100)
rospy.Subscriber(name("imu_correct"), Imu, on_imu, queue_size=1000)
rospy.Subscriber(name("odometry/gps"), Odometry, on_gps, queue_size=1000)
pub_odom = rospy.Publisher(name("lio_sam/mapping/odometry"), Odometry, queue_size=100)
pub_path = rospy.Publisher(name("lio_sam/mapping/path"), Path, queue_size=10)
pub_report = rospy.Publisher(name("lio_sam_double/report"), String, queue_size=10, latch=True)

params = gtsam.ISAM2Params()
params.setFactorization("QR")
isam = gtsam.ISAM2(params)
keys = []  # (stamp, optimized Pose3)
last_gps_point = np.zeros(3)
pose_cov = np.diag([1e-2, 1e-2, math.pi**2, 1e8, 1e8, 1e8])
X = lambda i: gtsam.symbol("x", i)  # noqa: E731


def gps_factor(t_scan, z_now):
    """addGPSFactor(): at most one factor; rules as in the reference §2.3."""
    global last_gps_point
    if not gps_queue or not keys:
        return None
    if np.linalg.norm(keys[0][1].translation() - keys[-1][1].translation()) < 5.0:
        return None
    if pose_cov[3, 3] < POSE_COV_THRESHOLD and pose_cov[4, 4] < POSE_COV_THRESHOLD:
        return None
    while gps_queue:
        t = gps_queue[0].header.stamp.to_sec()
        if t < t_scan - 0.2:
            gps_queue.pop(0)
        elif t > t_scan + 0.2:
            return None
        else:
            msg = gps_queue.pop(0)
            c = msg.pose.covariance
            if c[0] > GPS_COV_THRESHOLD or c[7] > GPS_COV_THRESHOLD:
                continue
            p = msg.pose.pose.position
            point = np.array([p.x, p.y, z_now])  # useGpsElevation false
            if abs(p.x) < 1e-6 and abs(p.y) < 1e-6:
                continue
            if np.linalg.norm(point - last_gps_point) < 5.0:
                continue
            last_gps_point = point
            var = np.maximum([c[0], c[7], 0.01], 1.0)
            return t, point, var
    return None


def map_scan(stamp, body, rot):
    global pose_cov
    current = gtsam.Pose3(rot, centroid - rot.matrix() @ body)
    if keys:
        delta = keys[-1][1].between(current)
        far = np.linalg.norm(delta.translation()) >= 1.0
        turned = max(abs(v) for v in delta.rotation().rpy()) >= 0.2
        if not (far or turned):
            return current
    graph, values, i = gtsam.NonlinearFactorGraph(), gtsam.Values(), len(keys)
    if i == 0:
        noise = gtsam.noiseModel.Diagonal.Variances(np.array([1e-2, 1e-2, math.pi**2] + [1e8] * 3))
        graph.add(gtsam.PriorFactorPose3(X(0), current, noise))
    else:
        noise = gtsam.noiseModel.Diagonal.Variances(np.array([1e-6] * 3 + [1e-4] * 3))
        graph.add(gtsam.BetweenFactorPose3(X(i - 1), X(i), keys[-1][1].between(current), noise))
    factor = gps_factor(stamp, current.translation()[2])
    if factor is not None:
        noise = gtsam.noiseModel.Diagonal.Variances(factor[2])
        graph.add(gtsam.GPSFactor(X(i), gtsam.Point3(*factor[1]), noise))
        report["gps_factors"].append([factor[0], float(factor[1][0]), float(factor[1][1])])
    values.insert(X(i), current)
    isam.update(graph, values)
    if factor is not None:
        for _ in range(5):
            isam.update()
    estimate = isam.calculateEstimate()
    keys.append((stamp, current))
    keys[:] = [(t, estimate.atPose3(X(k))) for k, (t, _) in enumerate(keys)]
    pose_cov = isam.marginalCovariance(X(i))
    report["keyframes"] = len(keys)
    report["pose_cov_xy"] = [float(pose_cov[3, 3]), float(pose_cov[4, 4])]
    path = Path()
    path.header.frame_id = "odom"
    for t, pose in keys:
        ps = PoseStamped()
        ps.header.stamp = rospy.Time.from_sec(t)
        fill_pose(ps.pose, pose)
        path.poses.append(ps)
    path.header.stamp = rospy.Time.from_sec(stamp)
    pub_path.publish(path)
    return keys[-1][1]


def fill_pose(target, pose):
    t, q = pose.translation(), pose.rotation().toQuaternion()
    target.position.x, target.position.y, target.position.z = (float(v) for v in t)
    target.orientation.x, target.orientation.y = q.x(), q.y()
    target.orientation.z, target.orientation.w = q.z(), q.w()


last_report = ""
while not rospy.is_shutdown():
    with lock:
        ready = [c for c in clouds if imus and imus[-1][0] >= c[0] + 0.3]
        for stamp, body in ready:
            clouds.remove((stamp, body))
            rot = min(imus, key=lambda s, t=stamp: abs(s[0] - t))[1]
            pose = map_scan(stamp, body, rot)
            odom = Odometry()
            odom.header.stamp, odom.header.frame_id = rospy.Time.from_sec(stamp), "odom"
            odom.child_frame_id = "odom_mapping"
            fill_pose(odom.pose.pose, pose)
            pub_odom.publish(odom)
        text = json.dumps(report)
        if text != last_report:
            pub_report.publish(String(text))
            last_report = text
    time.sleep(0.005)
