"""Pure ROS 2 conversions, REP-105 geometry and pose covariances (bridge.ros2.messages /
geometry); TFMessage through real CDR (rclpy serialization of the generated tf2_msgs)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from tf2_msgs.msg import TFMessage

from bridge.ros2 import messages
from bridge.ros2.geometry import _quaternion, _rotation, pose_covariance, rep105_transforms
from estimation.types import PoseEstimate


def quat(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    return np.array([*(axis * math.sin(angle / 2)), math.cos(angle / 2)])


def test_time_round_trip_carries_nanoseconds() -> None:
    t = messages.to_time(12.9999999999)
    assert (t.sec, t.nanosec) == (13, 0)
    assert messages.from_time(messages.to_time(1234.5678)) == pytest.approx(1234.5678, abs=1e-9)


def test_target_round_trip_keeps_blocks_drops_cross_terms() -> None:
    P = np.array([[1.0, 0.1, 0.3, 0.02], [0.1, 0.2, 0.01, 0.03],
                  [0.3, 0.01, 2.0, 0.1], [0.02, 0.03, 0.1, 0.4]])  # fmt: skip
    msg = messages.target_odometry(5.0, "t7", np.array([1.0, 2.0, 3.0, 4.0]), P, "map")
    target_id, state, cov = messages.target_from_odometry(msg)
    assert target_id == "t7"
    np.testing.assert_array_equal(state, [1, 2, 3, 4])
    block = np.ix_([0, 2], [0, 2]), np.ix_([1, 3], [1, 3])
    for b in block:
        np.testing.assert_array_equal(cov[b], P[b])
    assert cov[0, 1] == 0.0  # position-velocity cross term is not carried by Odometry
    with pytest.raises(ValueError, match="must be"):
        messages.target_odometry(5.0, "t7", np.zeros(3), P, "map")


def test_detection_sign_and_validation() -> None:
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "base_link_enu", "t1"
    msg.pose.pose.position.x, msg.pose.pose.position.y = 2.0, -1.0
    cov = np.zeros(36)
    cov[0], cov[7] = 0.5, 0.25
    msg.pose.covariance = cov
    det = messages.detection_from_odometry(msg, "base_link_enu")
    np.testing.assert_array_equal(det.relative_position, [-2.0, 1.0])  # robot minus target
    msg.pose.pose.position.x = float("inf")
    with pytest.raises(messages.MessageError, match="finite"):
        messages.detection_from_odometry(msg, "base_link_enu")


@pytest.mark.parametrize("angle", [0.3, math.pi - 1e-3, math.pi])
def test_quaternion_of_rotation_matrix(angle: float) -> None:
    for axis in (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0.3, -0.4, 0.8])):
        q = quat(axis, angle)
        back = _quaternion(_rotation(q))
        assert min(np.linalg.norm(back - q), np.linalg.norm(back + q)) < 1e-9


def test_rep105_chain_composes_to_the_slam_pose() -> None:
    rng = np.random.default_rng(3)
    slam = PoseEstimate(1.0, rng.normal(size=3), quat(rng.normal(size=3), 1.1))
    odom = PoseEstimate(1.0, rng.normal(size=3), quat(rng.normal(size=3), -0.4))
    (t_mo, q_mo), (t_ob, q_ob) = rep105_transforms(slam, odom)
    r_mo = _rotation(q_mo)
    np.testing.assert_allclose(t_mo + r_mo @ t_ob, slam.position, atol=1e-12)
    np.testing.assert_allclose(r_mo @ _rotation(q_ob), _rotation(slam.orientation_xyzw), atol=1e-12)
    identity, body = rep105_transforms(slam, None)
    np.testing.assert_array_equal(identity[0], np.zeros(3))
    np.testing.assert_array_equal(body[0], slam.position)


def test_slam_odometry_covariance_full_or_planar() -> None:
    q = quat(np.array([0.0, 0.0, 1.0]), 0.7)
    planar = np.array([[0.5, 0.1], [0.1, 0.8]])
    msg = messages.slam_odometry(PoseEstimate(3.0, np.ones(3), q), planar, "map", "base_link")
    cov = np.asarray(msg.pose.covariance).reshape(6, 6)
    np.testing.assert_array_equal(cov[:2, :2], planar)
    np.testing.assert_array_equal(np.diag(cov)[2:], [messages.UNKNOWN_VARIANCE] * 4)
    full = np.diag(np.arange(1.0, 7.0))
    full[0, 5] = full[5, 0] = 0.25  # x / rotation about z: the ROS order is kept
    msg = messages.slam_odometry(PoseEstimate(3.0, np.ones(3), q, full), planar, "map", "b")
    np.testing.assert_array_equal(np.asarray(msg.pose.covariance), full.reshape(36))


@pytest.mark.parametrize(
    ("cov", "planar", "match"),
    [
        (np.eye(6) + np.triu(np.ones((6, 6)), 1), None, "not symmetric"),
        (np.diag([1.0, 1, 1, 1, 1, np.nan]), None, "non-finite"),
        (None, np.eye(3), "planar covariance must be 2x2"),
    ],
)
def test_pose_covariance_refuses_malformed(
    cov: np.ndarray | None, planar: np.ndarray | None, match: str
) -> None:
    pose = PoseEstimate(1.0, np.zeros(3), np.array([0.0, 0, 0, 1]), cov)
    with pytest.raises(ValueError, match=match):
        pose_covariance(pose, planar, messages.UNKNOWN_VARIANCE)


def test_tf_message_survives_cdr() -> None:
    q = quat(np.array([0.2, -0.1, 1.0]), 0.9)
    edges = [
        messages.transform(7.25, "map", "r1/odom", np.zeros(3), np.array([0.0, 0, 0, 1])),
        messages.transform(7.25, "r1/odom", "r1/base_link", np.array([1.0, -2.0, 0.5]), q),
    ]
    back = deserialize_message(serialize_message(messages.tf_message(edges)), TFMessage)
    assert [(t.header.frame_id, t.child_frame_id) for t in back.transforms] == [
        ("map", "r1/odom"), ("r1/odom", "r1/base_link")
    ]  # fmt: skip
    t = back.transforms[1]
    assert messages.from_time(t.header.stamp) == 7.25
    r = t.transform.rotation
    np.testing.assert_array_equal([r.x, r.y, r.z, r.w], q)
