"""Which scans the lidar-inertial engine registers, and their usable points.

Keyframe decision (issue 5). A scan becomes a keyframe when the robot moved at least
``keyframe_distance`` or turned at least ``keyframe_angle`` since the last keyframe,
or ``keyframe_interval`` passed (LIO-SAM's 1 m / 0.2 rad,
ros-zenoh-integration.md section 2). Only keyframes enter the graph: a registration
``BetweenFactorPose3`` from the previous keyframe. The engine used to deskew and
register *every* scan (~20-30 ms each at 10 Hz) and then drop the ~90 % that did not
cross a threshold, holding the GIL against the robot node's device readers. It now
decides from the IMU prediction of the pose at the scan stamp (``InertialGraph.
predict``: from the newest node at or before it, with IMU and wheel factors in the
graph) relative to the last keyframe's current estimate, and deskews and registers
only the scans that pass.

What reaches the graph is what it was: keyframes at scan stamps, each with its
registration against the local map started from the prediction, and nothing from
other scans. Only the choice of scan may differ, near a threshold, by the
prediction's error since the last node: within ~2 cm / 6 mrad over a keyframe
spacing once velocity and biases have converged (8-11 cm in the first 2 s), against
1 m / 0.2 rad; such a keyframe comes one scan (0.1 s) earlier or later. Measured by
tests/slam/test_lidar_keyframes.py, which also registers every scan, on the emulated
runs (seeds 1-6, 8 s, 468 scans): 0 decisions differ with the default thresholds
(mostly the 1 s interval decides), 1 with a 5 s interval (distance and angle decide).
The time-based criterion is unaffected. A keyframe's node is added when it is
decided; its registration is a job (lidar_keyframes.py). A failed registration
leaves that keyframe on its IMU (and wheel) edges and out of the map (counted in
``registration_failures``).
"""

from __future__ import annotations

import gtsam
import numpy as np

from estimation.slam.lidar_inertial_config import LioConfig
from estimation.types import LidarScan


def keyframe_due(
    last_keyframe: gtsam.Pose3, pose: gtsam.Pose3, elapsed: float, config: LioConfig
) -> bool:
    """Whether a scan at ``pose``, ``elapsed`` s after the last keyframe, is a keyframe."""
    rel = last_keyframe.between(pose)
    return bool(
        np.linalg.norm(rel.translation()) >= config.keyframe_distance
        or np.linalg.norm(gtsam.Rot3.Logmap(rel.rotation())) >= config.keyframe_angle
        or elapsed >= config.keyframe_interval
    )


def scan_points(scan: LidarScan, T_body_lidar: np.ndarray, config: LioConfig) -> np.ndarray:
    """Finite, in-range points in the body frame with their times, (N, 4)."""
    p = scan.points
    xyz = np.stack([p["x"], p["y"], p["z"]], axis=1).astype(float)
    t = p["time"].astype(float)
    with np.errstate(invalid="ignore"):
        r = np.linalg.norm(xyz, axis=1)
        ok = np.isfinite(r) & np.isfinite(t) & (r >= config.min_range)
        ok &= (r <= config.max_range) & (t >= 0.0) & (t < 0.5)
    xyz = xyz[ok] @ T_body_lidar[:3, :3].T + T_body_lidar[:3, 3]
    return np.column_stack([xyz, t[ok]])
