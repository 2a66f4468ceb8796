"""A GPS-aided fixed-lag filter over planar positions (linear testbed).

The second linear reference engine, deliberately a different algorithm from the
landmark smoother: it keeps one running information-form joint over the positions
of the last ``lag`` seconds only, fuses odometry and GPS-like ``PositionFix``
measurements (landmark observations are not used, ``ingest`` returns ``False``),
and marginalizes every position older than ``lag`` behind the newest one by the
Schur complement (ddf-math §2). Marginalization is exact in the linear model, so
within the lag every answer equals the full smoothing posterior of the same data;
older positions can no longer be queried or receive pose factors (``SlamError``),
and ``pose`` returns the estimate they had when they left the window.

Node insertion between two positions of the window subtracts the odometry edge
from the joint and adds its two halves (odometry.py): exact because the edge never
took part in an elimination while both of its ends are still in the window.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from estimation.gaussian import FloatArray, InfoGaussian
from estimation.models import position_fix_factor
from estimation.slam.base import SlamEngine, SlamError
from estimation.slam.pose_factors import (
    PoseFactorLedger,
    check_pose_factor,
    from_gaussian,
    pose_name,
    stamp_ns,
    to_gaussian,
    unique_stamps,
)
from estimation.testbed.landmark_smoother import make_estimate
from estimation.testbed.measurements import OdometryStep, PositionFix
from estimation.testbed.odometry import (
    OdometryChain,
    OdometryEdge,
    position_covariance_at,
    seconds,
)
from estimation.types import PoseEstimate, PoseFactor


class GpsLagFilter(SlamEngine):
    """Fixed-lag linear filter: odometry + GPS fixes + tracking pose factors."""

    name = "gps_lag_filter"

    def __init__(self, prior: PositionFix, lag: float) -> None:
        if not lag > 0:
            raise ValueError(f"lag must be positive, got {lag}")
        first = stamp_ns(prior.stamp)
        self._lag_ns = stamp_ns(lag)
        self._origin_ns = first
        self._chain = OdometryChain(first)
        self._joint = position_fix_factor(pose_name("", first), prior.position, prior.covariance)
        self._history: dict[int, FloatArray] = {}
        self._ledger = PoseFactorLedger()
        self._fixes = 0

    @property
    def lag(self) -> float:
        return seconds(self._lag_ns)

    # ------------------------------------------------------------------ window
    def _check_servable(self, keys: Sequence[int]) -> None:
        for ns in keys:
            if self._origin_ns <= ns < self._chain.first:
                raise SlamError(
                    f"{self.name}: stamp {seconds(ns)} s is older than the lag of {self.lag} s "
                    f"(oldest position held: {seconds(self._chain.first)} s)"
                )
            self._chain.edge_around(ns)  # raises for stamps outside the chain

    def _ensure_node(self, ns: int) -> str:
        inserted = self._chain.insert(ns)
        if inserted is not None:
            old, first, second = inserted
            self._joint = (
                self._joint.subtract(old.factor()).add(first.factor()).add(second.factor())
            )
        return pose_name("", ns)

    def _slide(self) -> None:
        """Marginalize positions older than ``lag`` behind the newest one."""
        horizon = self._chain.last - self._lag_ns
        while self._chain.first < horizon:
            oldest = self._chain.first
            name = pose_name("", oldest)
            self._history[oldest] = self._joint.mean_of(name).copy()
            self._joint = self._joint.marginalize([name])
            self._chain.drop_oldest()

    # ------------------------------------------------------------------ SlamEngine
    def ingest(self, measurement: Any) -> bool:
        if isinstance(measurement, OdometryStep):
            edge = OdometryEdge.from_step(measurement)
            self._chain.append(edge)
            self._joint = self._joint.add(edge.factor())
            self._slide()
            return True
        if isinstance(measurement, PositionFix):
            ns = stamp_ns(measurement.stamp)
            self._check_servable([ns])
            x = self._ensure_node(ns)
            self._joint = self._joint.add(
                position_fix_factor(x, measurement.position, measurement.covariance)
            )
            self._fixes += 1
            return True
        return False

    def pose_marginal(self, stamps: Sequence[float]) -> PoseFactor:
        keys = unique_stamps(stamps)
        self._check_servable(keys)
        names = [self._ensure_node(ns) for ns in keys]
        marginal = self._joint.marginal(names)
        return from_gaussian(marginal, names, stamps, {"engine": self.name})

    def add_pose_factor(self, factor: PoseFactor) -> None:
        self._ledger.check_new(factor)
        keys = check_pose_factor(factor)
        self._check_servable(keys)
        names = [self._ensure_node(ns) for ns in keys]
        self._joint = self._joint.add(to_gaussian(factor, names))
        self._ledger.record(factor)

    def horizon(self) -> float:
        """The newest odometry node (stamps past it are refused; it starts at the prior)."""
        return seconds(self._chain.last)

    def pose(self, stamp: float) -> PoseEstimate:
        """Estimate at ``stamp`` (read-only). Inside the lag the covariance is what
        ``pose_marginal`` would report (odometry.position_covariance_at); positions that
        left the window keep only their mean (covariance ``None``)."""
        ns = stamp_ns(stamp)
        if ns < self._chain.first:
            return make_estimate(stamp, self._past_position(ns))
        bracket = self._chain.neighbours(ns)
        cov = position_covariance_at(self._joint, self._chain, ns)
        if bracket is None:
            return make_estimate(stamp, self._joint.mean_of(pose_name("", ns)), cov)
        a, b = bracket
        mean = self._joint.mean()
        ia, ib = self._joint.indices([pose_name("", a)]), self._joint.indices([pose_name("", b)])
        alpha = (ns - a) / (b - a)
        return make_estimate(stamp, (1.0 - alpha) * mean[ia] + alpha * mean[ib], cov)

    def _past_position(self, ns: int) -> FloatArray:
        """Frozen estimate of a marginalized position (interpolated between old nodes)."""
        if ns in self._history:
            return self._history[ns]
        older = [k for k in self._history if k < ns]
        if ns < self._origin_ns or not older:
            raise SlamError(f"{self.name}: no pose at {seconds(ns)} s")
        a = max(older)
        later = [k for k in self._history if k > ns]
        b = min(later) if later else self._chain.first
        xb = self._history[b] if later else self._joint.mean_of(pose_name("", b))
        alpha = (ns - a) / (b - a)
        return (1.0 - alpha) * self._history[a] + alpha * xb

    def trajectory(self) -> list[PoseEstimate]:
        past = [make_estimate(seconds(ns), xy) for ns, xy in sorted(self._history.items())]
        mean = self._joint.mean()
        window = [
            make_estimate(seconds(ns), mean[self._joint.indices([pose_name("", ns)])])
            for ns in self._chain.nodes
        ]
        return past + window

    def health(self) -> dict[str, float | int | str]:
        return {
            "engine": self.name,
            "pose_nodes": len(self._chain.nodes),
            "marginalized": len(self._history),
            "position_fixes": self._fixes,
            "pose_factors": len(self._ledger),
            "lag_s": self.lag,
        }

    def window_joint(self) -> InfoGaussian:
        """The running joint over the positions inside the lag."""
        return self._joint
