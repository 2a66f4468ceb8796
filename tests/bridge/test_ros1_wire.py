"""``ros1_wire`` and ``lio_sam_outputs`` decode the ROS 1 bytes that genpy (Debian's ROS 1
message code, in a separate interpreter) serializes; malformed bytes are typed errors."""

from __future__ import annotations

import base64
import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bridge.ros1.lio_sam_outputs import (
    LioSamOdometry,
    LioSamOutputError,
    LioSamPath,
    LioSamRecording,
    decode_output,
)
from bridge.ros1.ros1_wire import Ros1WireError, decode_odometry, decode_path, ros1_time

ROOT = Path(__file__).resolve().parents[2]
STAMPS = [0.0, 1.5, 100.123456789, 1734185293.987654321, 12.000000001, 7.999999999]

GENPY = r"""
import base64, io, json, math, sys
from bridge.ros1.ros1_path import enable_ros1
enable_ros1()
import rospy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path

def raw(msg):
    buf = io.BytesIO(); msg.serialize(buf); return base64.b64encode(buf.getvalue()).decode()

odom = Odometry()
odom.header.seq, odom.header.stamp, odom.header.frame_id = 7, rospy.Time(105, 250000000), "odom"
odom.child_frame_id = "odom_mapping"
p, q = odom.pose.pose.position, odom.pose.pose.orientation
p.x, p.y, p.z = 1.25, -2.5, 0.125
q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(0.15), math.cos(0.15)
odom.pose.covariance = [float(i) for i in range(36)]
odom.twist.twist.linear.x = 3.0
path = Path()
path.header.stamp, path.header.frame_id = rospy.Time(106, 5), "odom"
for k in range(3):
    ps = PoseStamped()
    ps.header.stamp, ps.header.frame_id = rospy.Time(100 + k, 1000 * k), "odom"
    ps.pose.position.x, ps.pose.position.y = float(k), 2.0 * k
    ps.pose.orientation.w = 1.0
    path.poses.append(ps)
stamps = json.loads(sys.argv[1])
times = [[rospy.Time.from_sec(s).secs, rospy.Time.from_sec(s).nsecs] for s in stamps]
print(json.dumps({"odometry": raw(odom), "path": raw(path), "empty": raw(Path()), "times": times}))
"""


@pytest.fixture(scope="module")
def genpy() -> dict:
    done = subprocess.run(
        [sys.executable, "-c", GENPY, json.dumps(STAMPS)], cwd=ROOT, capture_output=True,
        text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    for key in ("odometry", "path", "empty"):
        out[key] = base64.b64decode(out[key])
    return out


def test_odometry_from_genpy_bytes(genpy: dict) -> None:
    odom = decode_odometry(genpy["odometry"])
    header = odom.header
    assert (header.seq, header.frame_id, odom.child_frame_id) == (7, "odom", "odom_mapping")
    assert odom.header.stamp == 105.25
    np.testing.assert_array_equal(odom.position, [1.25, -2.5, 0.125])
    np.testing.assert_array_equal(odom.orientation_xyzw, [0, 0, math.sin(0.15), math.cos(0.15)])
    np.testing.assert_array_equal(odom.pose_covariance.reshape(36), np.arange(36.0))


def test_path_from_genpy_bytes(genpy: dict) -> None:
    path = decode_path(genpy["path"])
    assert path.header.stamp == 106 + 5e-9 and len(path.poses) == 3
    assert [p.header.stamp for p in path.poses] == [100.0, 101 + 1e-6, 102 + 2e-6]
    np.testing.assert_array_equal(path.poses[2].position, [2.0, 4.0, 0.0])
    assert decode_path(genpy["empty"]).poses == ()
    value = decode_output("path", genpy["path"])
    assert isinstance(value, LioSamPath) and value.positions.shape == (3, 3)
    empty = decode_output("path", genpy["empty"])
    assert isinstance(empty, LioSamPath) and empty.positions.shape == (0, 3)


def test_stamps_convert_like_rospy(genpy: dict) -> None:
    assert [list(ros1_time(s)) for s in STAMPS] == genpy["times"]


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda b: b[:-1], "truncated"),
        (lambda b: b + b"\x00", "trailing_bytes"),
        (lambda b: b[:12] + struct.pack("<I", 10**6) + b[16:], "bad_length"),
        (lambda b: b[:16] + b"\xff" + b[17:], "bad_string"),
    ],
)  # fmt: skip
def test_malformed_odometry_is_a_typed_error(genpy: dict, mutate: object, reason: str) -> None:
    data = mutate(genpy["odometry"])  # type: ignore[operator]
    with pytest.raises(Ros1WireError) as err:
        decode_odometry(data)
    assert err.value.reason == reason
    with pytest.raises(LioSamOutputError) as out:
        decode_output("odometry", data)
    assert out.value.reason == reason


def _odometry_with(genpy: dict, position: tuple[float, float, float], q: tuple) -> bytes:
    data = bytearray(genpy["odometry"])
    at = len(data) - (7 + 36 + 6 + 36) * 8  # the Pose starts after header and child frame
    data[at : at + 56] = struct.pack("<7d", *position, *q)
    return bytes(data)


def test_unusable_values_are_counted_and_skipped_in_replay(genpy: dict) -> None:
    nan = _odometry_with(genpy, (math.nan, 0.0, 0.0), (0, 0, 0, 1))
    zero_q = _odometry_with(genpy, (1.0, 2.0, 0.0), (0, 0, 0, 0))
    unnormalised = _odometry_with(genpy, (1.0, 2.0, 0.0), (0, 0, 0, 2.0))
    good = decode_output("odometry", unnormalised)
    assert isinstance(good, LioSamOdometry)
    np.testing.assert_array_equal(good.orientation_xyzw, [0, 0, 0, 1])
    frames = [("odometry", 1.0, nan), ("odometry", 1.1, zero_q), ("path", 1.2, b"\x01"),
              ("odometry", 1.3, unnormalised), ("path", 1.4, genpy["path"])]  # fmt: skip
    replay = LioSamRecording(frames)
    values = [replay.recv(0.0) for _ in range(3)]
    assert [type(v).__name__ for v in values] == ["LioSamOdometry", "LioSamPath", "NoneType"]
    assert dict(replay.rejected) == {"not_finite": 1, "bad_orientation": 1, "truncated": 1}
    with pytest.raises(LioSamOutputError, match="unknown_channel"):
        decode_output("cloud", genpy["odometry"])
