"""The single-graph reference of one robot: SLAM and tracking factors in one joint.

Paper eq. 5 splits the robot's posterior p(χ | Z^s ∪ Z^t) into a SLAM module, a
tracking module and the SLAM-tracking CF. This module builds the unsplit posterior
directly in a :class:`~estimation.centralized.CentralizedEstimator` (its own dense
algebra): start prior, odometry (split by hand at every stamp that needs a node),
landmark observations and/or GPS fixes, target priors, CV predictions with u = 0
(eq. 8) and every detection (eq. 9), plus optional extra target factors (e.g. what
fusion with a neighbour contributed). It shares no code with the engines, the
odometry chain or the tracking module, so equality with it is a real check.

Pose variables are ``"<robot>/x@<ns>"``, as in the tracking module; landmarks
``"<robot>/m/<id>"``; targets by their id.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from estimation.centralized import CentralizedEstimator
from estimation.gaussian import InfoGaussian
from estimation.models import ConstantVelocityModel, linear_measurement_factor
from estimation.testbed.measurements import LandmarkObservation, OdometryStep, PositionFix
from estimation.types import TargetDetection

NS = 1_000_000_000


def _ns(stamp: float) -> int:
    return round(stamp * NS)


def reference_pose_name(robot: str, stamp: float) -> str:
    return f"{robot}/x@{_ns(stamp)}"


def _position_factor(name: str, z: npt.ArrayLike, R: npt.ArrayLike) -> InfoGaussian:
    return linear_measurement_factor([(name, np.eye(2))], z, R)


def single_graph(
    robot: str,
    prior: PositionFix,
    measurements: Iterable[Any],
    target_priors: Mapping[str, tuple[npt.ArrayLike, npt.ArrayLike]],
    *,
    end_stamp: float,
    model: ConstantVelocityModel,
    use_landmarks: bool = True,
    use_gps: bool = False,
    extra_pose_stamps: Sequence[float] = (),
    target_factors: Sequence[tuple[float, InfoGaussian]] = (),
) -> CentralizedEstimator:
    """The joint posterior of one robot's SLAM and tracking data (module doc).

    ``target_priors`` are placed at stamp 0 and predicted on the ``model.dt`` grid up
    to ``end_stamp``; detections and ``target_factors`` enter at their stamps.
    """
    data = list(measurements)
    dets = [m for m in data if isinstance(m, TargetDetection)]
    fixes = [m for m in data if isinstance(m, PositionFix) and use_gps]
    marks = [m for m in data if isinstance(m, LandmarkObservation) and use_landmarks]
    steps = [m for m in data if isinstance(m, OdometryStep)]
    node_stamps = {_ns(m.stamp) for m in dets}
    node_stamps |= {_ns(m.stamp) for m in fixes} | {_ns(m.stamp) for m in marks}
    node_stamps |= {_ns(s) for s in extra_pose_stamps}

    est = CentralizedEstimator()

    def name(ns: int) -> str:
        return f"{robot}/x@{ns}"

    est.add_factor(_position_factor(name(_ns(prior.stamp)), prior.position, prior.covariance))
    eye = np.eye(2)
    for step in steps:
        a, b = _ns(step.start_stamp), _ns(step.stamp)
        cuts = [a, *sorted(s for s in node_stamps if a < s < b), b]
        for lo, hi in itertools.pairwise(cuts):
            f = (hi - lo) / (b - a)
            est.add_factor(
                linear_measurement_factor(
                    [(name(hi), eye), (name(lo), -eye)], f * step.displacement, f * step.covariance
                )
            )
    for mark in marks:
        est.add_factor(
            linear_measurement_factor(
                [(f"{robot}/m/{mark.landmark_id}", eye), (name(_ns(mark.stamp)), -eye)],
                mark.relative_position,
                mark.covariance,
            )
        )
    for fix in fixes:
        est.add_factor(_position_factor(name(_ns(fix.stamp)), fix.position, fix.covariance))

    targets = list(target_priors)
    for tid, (mean, cov) in target_priors.items():
        est.add_factor(InfoGaussian.from_moments([(tid, 4)], mean, cov))
    n_end = round(end_stamp / model.dt)
    by_tick: dict[int, list[InfoGaussian]] = {}
    select_xy = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    for det in dets:  # eq. 9: z = x_robot − (X, Y)_target + v
        factor = linear_measurement_factor(
            [(name(_ns(det.stamp)), eye), (det.target_id, -select_xy)],
            det.relative_position,
            det.covariance,
        )
        by_tick.setdefault(round(det.stamp / model.dt), []).append(factor)
    for stamp, factor in target_factors:
        by_tick.setdefault(round(stamp / model.dt), []).append(factor)
    if by_tick and max(by_tick) > n_end:
        raise ValueError(f"data after end_stamp {end_stamp}")
    for k in range(n_end + 1):
        if k > 0:
            est.predict(targets, model)
        for factor in by_tick.get(k, []):
            est.add_factor(factor)
    return est
