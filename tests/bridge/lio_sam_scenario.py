"""Adapter side of the LIO-SAM end-to-end test: runs ``LioSamEngine`` against the double.

No robot node here: LIO-SAM's outputs queue in ``PendingOutputs`` and are fed to the
engine on this thread (``feed``) before each step, as a node's queue would.
Prints one JSON object with what it observed; ``test_lio_sam_bridge.py`` asserts on it.
Usage: lio_sam_scenario.py NAMESPACE (ROS_MASTER_URI/ROS_IP set by the caller).
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
from lio_sam_world import LANDMARKS

from bridge.ros1.ros1_path import enable_ros1

enable_ros1()

import rospy  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from bridge.ros1.lio_sam import LioSamEngine, PoseFactorRejectedError  # noqa: E402
from bridge.ros1.lio_sam_link import Ros1LioSamLink  # noqa: E402
from bridge.ros1.lio_sam_outputs import PendingOutputs  # noqa: E402
from estimation.geodesy import LocalTangentPlane  # noqa: E402
from estimation.slam.base import SlamError  # noqa: E402
from estimation.types import (  # noqa: E402
    LIDAR_POINT_DTYPE,
    GpsFix,
    ImuSample,
    LidarScan,
    PoseFactor,
)

T0, SPEED, YAW = 100.0, 2.0, 0.3
START = np.array([1.0, 0.5, 0.0])
RNG = np.random.default_rng(11)
DATUM = LocalTangentPlane(45.0, 7.0, 200.0)
HEADING = np.array([math.cos(YAW), math.sin(YAW), 0.0])
QUAT = np.array([0.0, 0.0, math.sin(YAW / 2), math.cos(YAW / 2)])
ROT = np.array([[math.cos(YAW), -math.sin(YAW), 0], [math.sin(YAW), math.cos(YAW), 0], [0, 0, 1]])


def truth(t: float) -> np.ndarray:
    return START + SPEED * (t - T0) * HEADING


def scan(t: float) -> LidarScan:
    body = (LANDMARKS - truth(t)) @ ROT  # R^T (p - t) row-wise
    pts = np.zeros(len(body) + 2, dtype=LIDAR_POINT_DTYPE)
    pts["x"][:-2], pts["y"][:-2], pts["z"][:-2] = body.T
    pts["x"][-2:] = np.nan  # two NaN returns: the adapter must drop them (is_dense)
    pts["ring"] = RNG.integers(0, 16, len(pts))
    pts["time"] = np.linspace(0.0, 0.099, len(pts))
    return LidarScan(t, pts)


def imu(t: float) -> ImuSample:
    return ImuSample(t, np.zeros(3), np.array([0.0, 0.0, 9.81]), QUAT)


def fix(t: float) -> GpsFix:
    lat, lon, alt = DATUM.to_geodetic(truth(t))
    return GpsFix(t, float(lat), float(lon), float(alt), np.diag([0.5, 0.5, 1.0]))


def connect(namespace: str) -> tuple[LioSamEngine, PendingOutputs]:
    """An engine with a ROS 1 link whose outputs queue until ``PendingOutputs.feed``."""
    link = Ros1LioSamLink(namespace)
    pending = PendingOutputs()
    link.attach(pending)
    return LioSamEngine(DATUM, link), pending


def drive(
    engine: LioSamEngine, pending: PendingOutputs, t_start: float, t_end: float, with_gps: bool
) -> None:
    """Feed scans at 10 Hz, IMU at 50 Hz, GPS at 10 Hz in stamp order, ~5x real time;
    LIO-SAM's outputs are applied as they arrive."""
    for k in range(round((t_end - t_start) / 0.02)):
        t = round(t_start + 0.02 * k, 6)
        pending.feed(engine)
        engine.ingest(imu(t))
        if k % 5 == 0:
            if with_gps:
                engine.ingest(fix(t))
            engine.ingest(scan(t))
        time.sleep(0.004)


def wait_for(
    engine: LioSamEngine, pending: PendingOutputs, stamp: float, timeout: float = 15.0
) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pending.feed(engine)
        try:
            engine.pose(stamp)
            return
        except SlamError:
            time.sleep(0.02)
    raise SystemExit(f"LIO-SAM double never mapped t={stamp}: {engine.health()}")


def factor(stamps: list[float], variance: float) -> PoseFactor:
    info = np.eye(2 * len(stamps)) / variance
    mean = np.concatenate([truth(s)[:2] for s in stamps])
    return PoseFactor(tuple(stamps), info, info @ mean)


def marginal_var(engine: LioSamEngine, stamps: list[float]) -> list[float]:
    f = engine.pose_marginal(stamps)
    return [float(v) for v in np.diag(np.linalg.inv(f.information))]


def main() -> None:
    ns = sys.argv[1]
    reports: list[dict] = []
    rospy.init_node("fieldstack_lio_sam", disable_signals=True)
    rospy.Subscriber(f"/{ns}/lio_sam_double/report", String, lambda m: reports.append(m.data))
    engine, pending = connect(ns)
    deadline = time.monotonic() + 15
    while not engine.connected() and time.monotonic() < deadline:
        time.sleep(0.05)
    out: dict = {"connected": engine.connected()}
    out["imu_no_orientation_used"] = engine.ingest(ImuSample(T0 - 1, np.zeros(3), np.zeros(3)))
    drive(engine, pending, T0, 103.5, with_gps=False)
    wait_for(engine, pending, 103.1)
    pose = engine.pose(102.55)
    out["pose_error_m"] = float(np.linalg.norm(pose.position - truth(102.55)))
    before = engine.pose_marginal([101.0, 102.05])
    out["marginal_before"] = marginal_var(engine, [101.0, 102.05])
    out["metadata"] = before.metadata
    out["rejections"] = {}
    for label, f in (("noisy", factor([103.6], 10.0)), ("stale", factor([101.0], 0.1))):
        try:
            engine.add_pose_factor(f)
        except PoseFactorRejectedError as err:
            out["rejections"][label] = list(err.reasons.values())
    try:
        engine.add_pose_factor(PoseFactor((103.6,), np.eye(2) * -1.0, np.zeros(2)))
    except ValueError as err:
        out["malformed"] = str(err)
    engine.add_pose_factor(factor([round(103.6 + 0.1 * k, 6) for k in range(6)], 0.04))
    drive(engine, pending, 103.5, 108.0, with_gps=True)
    wait_for(engine, pending, 107.6)
    time.sleep(0.3)
    pending.feed(engine)
    out["marginal_after"] = marginal_var(engine, [101.0, 107.0])
    out["health"] = engine.health()
    out["horizon"] = engine.horizon()
    out["last_keyframe"] = engine.trajectory()[-1].stamp
    out["undecodable"] = dict(pending.rejected)
    out["shadow_gps_factors"] = [[f.stamp, f.source] for f in engine.shadow.gps_factors]
    out["double"] = json.loads(reports[-1]) if reports else None
    engine.close()
    rospy.signal_shutdown("scenario done")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
