"""Detections from ROS, one mapping for ROS 1 and ROS 2: nav_msgs/Odometry -> TargetDetection.

A perception node publishes each detection on ``<robot namespace>/detections`` as a
``nav_msgs/Odometry`` (the same message definition in ROS 1 and ROS 2; only the stamp's
type differs, so the caller converts it to seconds):

- ``header.frame_id`` must be the robot-centred frame with world-aligned axes
  (``<robot>/base_link_enu`` in a ``field run``); any other frame is refused;
- ``child_frame_id`` is the target id (non-empty);
- ``pose.pose.position`` (x, y) is the target minus the robot, in that frame; so
  ``TargetDetection.relative_position`` (robot minus target, paper eq. 9) is its negation;
- ``pose.covariance[0:2, 0:2]`` (row-major 6x6) is R in m², symmetric positive definite;
- ``header.stamp`` is the detection time on the *robot's* clock (the sim clock under
  ``clock: sim``, as ROS ``use_sim_time``). It is the detection's stamp as is: the
  estimator snaps it to the tracking grid and drops it as late when tracking has moved
  past it. ``field.bridge_inputs.DetectionForwarder`` also refuses a stamp that is not
  on the robot's clock at all (too far from it at receipt).

Unused: ``pose.position.z``, the orientation, the rest of the covariance and the twist.
A message that breaks a rule raises ``MessageError`` (its text is the counter name the
bridges use); nothing is delivered from it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from estimation.types import TargetDetection


class MessageError(ValueError):
    """An incoming message cannot become a stack value (the reason is the message)."""


def detection_from_odometry(msg: Any, stamp: float, expected_frame: str) -> TargetDetection:
    """A ``TargetDetection`` from a ROS 1 or ROS 2 ``nav_msgs/Odometry`` whose header stamp
    is ``stamp`` (seconds); ``MessageError`` says why not (module docstring)."""
    if msg.header.frame_id != expected_frame:
        raise MessageError(f"frame '{msg.header.frame_id}' is not '{expected_frame}'")
    if not msg.child_frame_id:
        raise MessageError("child_frame_id (the target id) is empty")
    if not math.isfinite(stamp):
        raise MessageError(f"header.stamp {stamp} is not finite")
    p = msg.pose.pose.position
    cov = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)[:2, :2]
    try:
        return TargetDetection.create(stamp, msg.child_frame_id, [-p.x, -p.y], cov)
    except ValueError as err:
        raise MessageError(str(err)) from err
