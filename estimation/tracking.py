"""The tracking module of one robot and its channel filter with SLAM (paper §III, Fig. 2).

The module holds one information-form joint (``belief``) over

- target states, named by target id (``"T1"``; the same name on every robot, so
  fusion rules can match common targets), state [X, Ẋ, Y, Ẏ] (paper eq. 8), and
- the robot's planar positions at the stamps where it observed targets, named
  ``"<robot>/x@<ns>"`` with ``ns`` the stamp in integer nanoseconds (never shared
  with another robot).

It implements steps 3-7 of the pipeline, i.e. eq. 5's split of the robot's
posterior into SLAM module × tracking module / CF:

3-5. ``on_detection``: predict targets to the detection stamp (CV model, u = 0),
     ask SLAM for the *joint* marginal over all held pose stamps plus the new one,
     remove what the SLAM-tracking channel filter says tracking already has
     (marginal − CF), add the remainder, set the CF to the marginal, then add the
     eq. 9 detection factor. ``refresh_poses`` does the same without a detection.
6.   ``add_target_information`` / ``apply_fused_belief``: the result of peer-to-peer
     fusion over common targets (estimation/fusion.py works on ``InfoGaussian``).
7.   ``send_pose_information``: tracking's marginal over its poses minus the CF goes
     to SLAM as one ``PoseFactor`` (``add_pose_factor``, step 8); the CF absorbs it
     only once SLAM has accepted it.

Invariant: belief − CF = (tracking's own factors) − (what was sent to SLAM). After
``refresh_poses`` the target marginal equals the single-graph posterior, and after a
following ``send_pose_information`` so do SLAM's poses (exact mode; see
tests/estimation/test_tracking_exactness.py).

Exact mode (``max_poses=None``, the default) keeps every observation pose, so the
state grows with the number of observation stamps. With ``max_poses=n`` the oldest
poses beyond n are marginalized out of the belief and the CF after each send; that
bounds the state but is an approximation, neither exact nor guaranteed conservative
(on the 12 s run of test_tracking_exactness.py, n = 3 moves target means by ~1e-3 m
and makes some covariance directions ~5e-5 m² too small). A fixed-lag SLAM engine
refuses stamps older than its lag, so exact mode with such an engine works only while
every held pose stays inside the lag.
``use_channel_filter=False`` sends full marginals both ways: it double counts and
exists only to show the hazard the CF prevents.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from estimation.channel import ChannelFilter
from estimation.fusion.prediction import predict_targets
from estimation.gaussian import FloatArray, GaussianError, InfoGaussian
from estimation.models import (
    POSITION_DIM,
    TARGET_DIM,
    ConstantVelocityModel,
    relative_position_factor,
)
from estimation.slam.base import SlamEngine
from estimation.slam.pose_factors import (
    PoseFactorError,
    check_pose_factor,
    from_gaussian,
    pose_name,
    stamp_ns,
    to_gaussian,
)
from estimation.types import PoseFactor, TargetDetection

#: Stamps closer than this to the k·dt grid count as on it (seconds).
GRID_TOLERANCE = 1e-6

#: One prediction step of the named targets in a belief: the predicted belief and the
#: factor its non-target (pose) information was deflated by (1: none; see ``TrackingModule``).
Predictor = Callable[[InfoGaussian, Sequence[str]], tuple[InfoGaussian, float]]


class TrackingError(ValueError):
    """Base class of the tracking module's errors; the module state is then unchanged."""


class InvalidDetectionError(TrackingError):
    """A detection with wrong shapes, non-finite values or a non-PD covariance."""


class UnknownTargetError(TrackingError):
    """A detection of a target the module does not track (and no default prior)."""


class OutOfOrderError(TrackingError):
    """A stamp before the module's current time or off its dt grid."""


def _check_detection(det: object) -> TargetDetection:
    if not isinstance(det, TargetDetection):
        raise InvalidDetectionError(f"expected a TargetDetection, got {type(det).__name__}")
    z = np.asarray(det.relative_position, dtype=float)
    R = np.asarray(det.covariance, dtype=float)
    if z.shape != (POSITION_DIM,) or R.shape != (POSITION_DIM, POSITION_DIM):
        raise InvalidDetectionError(f"detection shapes {z.shape}/{R.shape}, need (2,)/(2, 2)")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(R)) and np.isfinite(det.stamp)):
        raise InvalidDetectionError("detection has non-finite values")
    if not np.allclose(R, R.T, atol=1e-12) or np.linalg.eigvalsh(R).min() <= 0.0:
        raise InvalidDetectionError("detection covariance is not symmetric positive definite")
    if not isinstance(det.target_id, str) or not det.target_id:
        raise InvalidDetectionError("detection target_id must be a non-empty string")
    return det


class TrackingModule:
    """Targets + observation poses of one robot, exchanging with SLAM through a CF."""

    def __init__(
        self,
        robot: str,
        slam: SlamEngine,
        *,
        model: ConstantVelocityModel | None = None,
        start_stamp: float = 0.0,
        default_prior: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
        max_poses: int | None = None,
        use_channel_filter: bool = True,
        predictor: Predictor | None = None,
    ) -> None:
        if max_poses is not None and max_poses < 1:
            raise ValueError(f"max_poses must be at least 1, got {max_poses}")
        self.robot = robot
        self.slam = slam
        self.model = model or ConstantVelocityModel()
        self.max_poses = max_poses
        self.use_channel_filter = use_channel_filter
        self._predictor: Predictor = predictor or (
            lambda belief, targets: (predict_targets(belief, targets, self.model), 1.0)
        )
        self._default_prior = default_prior
        self._start = float(start_stamp)
        self._step = 0  # time = start + step · dt, kept exact (no accumulated rounding)
        self._belief = InfoGaussian.zeros([])
        self._cf = ChannelFilter.uninformed([])
        self._poses: list[tuple[float, str]] = []  # (stamp, variable name), oldest first
        self._targets: list[str] = []
        self._sent = 0

    # ------------------------------------------------------------------ accessors
    @property
    def belief(self) -> InfoGaussian:
        """The joint over held poses and targets (information form)."""
        return self._belief

    @property
    def channel_filter(self) -> InfoGaussian:
        """The SLAM-tracking CF: the pose information both modules hold."""
        return self._cf.state

    @property
    def time(self) -> float:
        return self._start + self._step * self.model.dt

    @property
    def targets(self) -> tuple[str, ...]:
        return tuple(self._targets)

    @property
    def pose_stamps(self) -> tuple[float, ...]:
        return tuple(s for s, _ in self._poses)

    def pose_variable(self, stamp: float) -> str:
        """Name of the robot position at ``stamp``: ``"<robot>/x@<ns>"``."""
        return pose_name(f"{self.robot}/", stamp_ns(stamp))

    def target_marginal(self, targets: Sequence[str] | None = None) -> InfoGaussian:
        """Marginal over ``targets`` (default: all), e.g. for a fusion message."""
        return self._belief.marginal(list(self._targets if targets is None else targets))

    def target_estimate(self, target_id: str) -> tuple[FloatArray, FloatArray]:
        """Mean and covariance of one target's state [X, Ẋ, Y, Ẏ]."""
        return self._belief.marginal([target_id]).to_moments()

    # ------------------------------------------------------------------ targets and time
    def add_target(self, target_id: str, mean: npt.ArrayLike, covariance: npt.ArrayLike) -> None:
        """Start tracking ``target_id`` at the current time with prior N(mean, covariance)."""
        if target_id in self._targets:
            raise TrackingError(f"target {target_id!r} is already tracked")
        try:
            prior = InfoGaussian.from_moments([(target_id, TARGET_DIM)], mean, covariance)
        except GaussianError as exc:
            raise TrackingError(f"bad prior for {target_id!r}: {exc}") from None
        self._belief = self._belief.add(prior)
        self._targets.append(target_id)

    def _steps_to(self, stamp: float) -> int:
        n = round((stamp - self.time) / self.model.dt)
        if n < 0 or abs(stamp - self.time - n * self.model.dt) > GRID_TOLERANCE:
            raise OutOfOrderError(
                f"stamp {stamp} s is before the current time {self.time} s or off the "
                f"{self.model.dt} s grid"
            )
        return n

    def advance_to(self, stamp: float) -> None:
        """Predict every target to ``stamp`` on the dt grid (eq. 8, u = 0).

        Each step goes through the ``predictor`` (default: plain filtering); the fusion
        agent passes its own, which also predicts and deflates the link channel filters
        in lockstep (conservative filtering, ddf-math §5.2). Steps are committed one by
        one, so the belief and the channel filters never disagree about the time.
        """
        steps = self._steps_to(stamp)
        for _ in range(steps):
            if self._targets:
                self._belief, local = self._predictor(self._belief, list(self._targets))
                if local != 1.0 and self.use_channel_filter:
                    self._cf.deflate(local)  # keeps belief − CF = tracking's own information
            self._step += 1

    # ------------------------------------------------------------------ steps 3-5
    def _slam_marginal(self, poses: list[tuple[float, str]]) -> InfoGaussian:
        """Steps 3-4: the SLAM engine's joint marginal over ``poses``, as a Gaussian."""
        stamps = [s for s, _ in poses]
        reply = self.slam.pose_marginal(stamps)
        if check_pose_factor(reply) != [stamp_ns(s) for s in stamps]:
            raise PoseFactorError(f"SLAM answered stamps {reply.stamps} for {stamps}")
        return to_gaussian(reply, [n for _, n in poses])

    def _absorb(
        self, belief: InfoGaussian, marginal: InfoGaussian
    ) -> tuple[InfoGaussian, ChannelFilter]:
        """Step 5: add marginal − CF to the belief; the CF becomes the marginal.

        The difference is added as computed (``ChannelFilter.difference``): cleaning it
        of roundoff here would drop small real information the CF then claims to hold,
        and the next pose information sent would come out indefinite by that much.
        """
        cf = ChannelFilter(self._cf.state.extended(marginal.blocks))
        if not self.use_channel_filter:
            return belief.add(marginal), ChannelFilter.uninformed(marginal.blocks)
        belief = belief.add(cf.difference(marginal))
        cf.replace(marginal)
        return belief, cf

    def refresh_poses(self) -> None:
        """Steps 3-5 without a detection: bring in what SLAM learnt about held poses."""
        self._let_go_of_forgotten_poses()
        if not self._poses:
            return
        self._belief, self._cf = self._absorb(self._belief, self._slam_marginal(self._poses))

    def on_detection(self, detection: TargetDetection) -> None:
        """Process one detection (steps 3-5 plus the eq. 9 factor); atomic on error."""
        self.on_detections([detection])

    def on_detections(self, detections: Sequence[TargetDetection]) -> None:
        """Process detections of one stamp: steps 3-5 once, then one eq. 9 factor each.

        Atomic on error: SLAM is asked first (one joint marginal for the whole batch —
        the pose is the same, so asking per detection would return the same answer);
        only when it answered are the targets predicted to the stamp (through the
        predictor, which may also advance the fusion agent's channel filters) and the
        marginal and the detections added. A malformed detection, or one of another
        stamp, rejects the batch before anything changes (the caller checks them one by
        one with ``check_detection`` first to keep the good ones).
        """
        dets = [self.check_detection(d) for d in detections]
        if not dets:
            return
        stamp = dets[0].stamp
        if any(abs(d.stamp - stamp) > GRID_TOLERANCE for d in dets):
            raise InvalidDetectionError("a detection batch must share one stamp")
        name = self.pose_variable(stamp)
        self._let_go_of_forgotten_poses()  # a state change of its own, kept on error
        poses = list(self._poses)
        if name not in {n for _, n in poses}:
            poses.append((float(stamp), name))
        marginal = self._slam_marginal(poses)
        self.advance_to(stamp)
        belief, targets = self._belief, list(self._targets)
        for det in dets:
            if det.target_id not in targets:
                assert self._default_prior is not None
                mean, cov = self._default_prior
                prior = InfoGaussian.from_moments([(det.target_id, TARGET_DIM)], mean, cov)
                belief = belief.add(prior)
                targets.append(det.target_id)
        belief, cf = self._absorb(belief, marginal)
        for det in dets:
            belief = belief.add(
                relative_position_factor(name, det.target_id, det.relative_position, det.covariance)
            )
        self._belief, self._cf, self._poses, self._targets = belief, cf, poses, targets

    def check_detection(self, detection: object) -> TargetDetection:
        """``detection`` if it can be processed now, else the ``TrackingError`` why not."""
        det = _check_detection(detection)
        if det.target_id not in self._targets and self._default_prior is None:
            raise UnknownTargetError(f"target {det.target_id!r} is not tracked")
        self._steps_to(det.stamp)
        return det

    # ------------------------------------------------------------------ step 6
    def add_target_information(self, factor: InfoGaussian) -> None:
        """Add a factor over tracked targets only (e.g. a fusion message minus link CF)."""
        unknown = [n for n in factor.names if n not in self._targets]
        if unknown:
            raise UnknownTargetError(f"factor over {unknown}, which are not tracked targets")
        self._belief = self._belief.add(factor)

    def apply_fused_belief(self, fused: InfoGaussian) -> None:
        """Replace the belief by a fusion result over the same variables (step 6)."""
        if sorted(fused.blocks) != sorted(self._belief.blocks):
            raise TrackingError(
                f"fused belief over {fused.names}, module holds {self._belief.names}"
            )
        try:
            fused.require_pd("fused belief")
        except GaussianError as exc:
            raise TrackingError(str(exc)) from None
        self._belief = fused.reorder(self._belief.names)

    # ------------------------------------------------------------------ step 7
    def send_pose_information(self) -> PoseFactor | None:
        """Step 7: send marginal − CF over the held poses to SLAM; ``None`` if no poses."""
        if not self._poses:
            return None
        stamps = [s for s, _ in self._poses]
        names = [n for _, n in self._poses]
        marginal = self._belief.marginal(names)
        delta = self._cf.new_information(marginal) if self.use_channel_filter else marginal
        factor = from_gaussian(
            delta,
            names,
            stamps,
            {"factor_id": f"{self.robot}/tracking/{self._sent}", "source": "tracking"},
        )
        self.slam.add_pose_factor(factor)  # raises before the CF changes
        self._sent += 1
        if self.use_channel_filter:
            self._cf.absorb(delta)
        self._forget_old_poses()
        return factor

    def exchange(self) -> PoseFactor | None:
        """Refresh from SLAM, then send back: both sides hold the joint posterior after it."""
        self.refresh_poses()
        return self.send_pose_information()

    def forget_old_poses(self) -> None:
        """Marginalize the oldest poses beyond ``max_poses`` (an approximation, see above)."""
        self._forget_old_poses()

    def _forget_old_poses(self) -> None:
        if self.max_poses is not None and len(self._poses) > self.max_poses:
            self._marginalize_oldest_poses(len(self._poses) - self.max_poses)

    def _let_go_of_forgotten_poses(self) -> None:
        """Poses older than SLAM's ``earliest()`` (its sliding window forgot them) leave
        the belief and the CF, as ``max_poses`` drops poses: SLAM cannot answer for
        them any more, and the next joint marginal asked for must not list them."""
        earliest = self.slam.earliest() - 1e-9
        count = sum(1 for stamp, _ in self._poses if stamp < earliest)
        if count:
            self._marginalize_oldest_poses(count)

    def _marginalize_oldest_poses(self, count: int) -> None:
        old = [n for _, n in self._poses[:count]]
        self._belief = self._belief.marginalize(old)
        if self.use_channel_filter:
            self._cf.remove_variables(old)
        else:
            self._cf = ChannelFilter.uninformed(
                self._belief.blocks_of(self._cf.variables[len(old) :])
            )
        self._poses = self._poses[len(old) :]
