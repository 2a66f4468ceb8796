"""The run log: typed messages round trip through MCAP, readable without our code's help."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from field.recorder import RunRecorder, from_ros_time, read_log


def test_typed_messages_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    cov = np.arange(16.0).reshape(4, 4)
    with RunRecorder(path) as rec:
        rec.raw("husky1", "lidar", 1.5, b"\x01\x02\xff")
        rec.target("husky1", "t1", 2.0, [1, 2, 3, 4], cov, "conservative")
        rec.odometry("husky1", 2.25, [1.0, 2.0, 0.0], [0, 0, 0, 1])
        rec.link(
            "husky1",
            2.5,
            peer="husky2",
            direction="out",
            kind="hs_cf",
            seq=3,
            epoch=1,
            bytes=140,
            bytes_homogeneous=3000,
            status="sent",
            data=b"FD",
        )
        rec.health("husky1", 3.0, {"lidar": {"ok": False, "reason": "silent", "rate_hz": 0}})
    messages = list(read_log(path))
    assert [m.topic for m in messages] == [
        "/husky1/raw/lidar",
        "/husky1/targets",
        "/husky1/slam/odometry",
        "/husky1/links",
        "/husky1/diagnostics",
    ]
    raw, target, odom, link, health = (m.message for m in messages)
    assert bytes(raw.data) == b"\x01\x02\xff" and from_ros_time(raw.stamp) == pytest.approx(1.5)
    assert np.array_equal(target.covariance.reshape(4, 4), cov) and target.mode == "conservative"
    assert odom.pose.pose.position.y == 2.0 and odom.child_frame_id == "husky1/base_link"
    assert link.bytes == 140 and bytes(link.data) == b"FD"
    assert health.status[0].level == 1 and health.status[0].message == "silent"


def test_standard_types_decode_with_a_plain_ros2_typestore(tmp_path: Path) -> None:
    """ROS tools see standard schemas: a stock Jazzy typestore decodes the odometry."""
    path = tmp_path / "run.mcap"
    with RunRecorder(path) as rec:
        rec.odometry("r1", 1.0, [3.0, 4.0, 0.0], [0, 0, 0, 1])
    store = get_typestore(Stores.ROS2_JAZZY)
    with path.open("rb") as f:
        ((schema, channel, message),) = list(make_reader(f).iter_messages())
    assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
    odom = store.deserialize_cdr(message.data, schema.name)
    assert odom.pose.pose.position.x == 3.0


def test_truth_topics(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RunRecorder(path) as rec:
        rec.truth_pose("husky1", 1.0, [1.0, 2.0, 0.0], [0, 0, 0, 1])
        rec.truth_target("t1", 1.0, [5.0, 0.1, 6.0, 0.2])
    topics = {m.topic: m.message for m in read_log(path)}
    assert topics["/truth/husky1/odometry"].pose.pose.position.x == 1.0
    assert topics["/truth/targets"].state[2] == 6.0 and topics["/truth/targets"].mode == "truth"


def test_writing_after_close_is_an_error(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "run.mcap")
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        rec.raw("r1", "base", 0.0, b"")
