"""The inertial factor graph of the lidar-inertial engine: nodes, IMU edges, splits.

States (GTSAM ``symbol_shorthand`` keys, style-anchors.md "GTSAM Python examples"):
``X(i)`` Pose3 (ENU world, FLU body), ``V(i)`` world velocity, ``B(j)`` IMU bias at
keyframes. Consecutive nodes are joined by an ``ImuFactor`` (and a wheel-odometry
``BetweenFactorPose3`` when wheel data cover the interval), tagged by their start
node so a split can remove them (estimation/slam/imu_chain.py explains splitting).
Biases follow a random walk, ``BetweenFactorConstantBias`` with sigma
``rw * sqrt(dt)`` between consecutive bias nodes.

All new factors and values go into one ``gtsam_support.UpdateBatch`` that the owner
commits with one ``ISAM2.update`` (only new factors per update).

``noise_scale`` k (the engine's ``noise_inflation``) multiplies the covariance of every
factor built here: the priors, the bias random walk and the wheel edges; the IMU
edges get it from the ``ImuBuffer`` (built with the same k by the owner).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import Any

import gtsam
import numpy as np
import numpy.typing as npt
from gtsam.symbol_shorthand import B, V, X

from estimation.slam import gtsam_support as gs
from estimation.slam.base import SlamError
from estimation.slam.imu_chain import ImuBuffer, ImuConfig, Node, NodeChain, WheelBuffer

Bias = gtsam.imuBias.ConstantBias


class InertialGraph:
    """iSAM2 graph of IMU states with stamp-indexed nodes created on demand."""

    def __init__(
        self,
        imu: ImuBuffer,
        wheel: WheelBuffer | None,
        noise_scale: float = 1.0,
        window: tuple[float, float] | None = None,
    ) -> None:
        self.graph = gs.IsamGraph()  # QR factorization: gtsam_support.default_isam2_params
        self.batch = gs.UpdateBatch()
        self.chain = NodeChain()
        self.imu = imu
        self.wheel = wheel
        self.noise_scale = noise_scale
        self._next_index = 0
        self._bias_stamps: list[float] = []
        self.degraded_edges = 0
        self.splits = 0
        self.last_edge_degraded = False
        #: (window_s, step_s) of the sliding window (``forget_before``); None: keep all
        self.window = window
        #: the oldest stamp the window must keep (the engine's keyframe jobs' nodes)
        self.pinned: Callable[[], float] = lambda: np.inf
        self.forgotten = 0

    @property
    def imu_config(self) -> ImuConfig:
        return self.imu.config

    def commit(self, root_nodes: Sequence[Node] = ()) -> None:
        """One iSAM2 update; the poses of ``root_nodes`` are eliminated last (the top of
        the Bayes tree) and the states from the oldest of them on after all older ones
        (``IsamGraph.commit``, ``recent_keys``)."""
        if not root_nodes:
            self.graph.commit(self.batch)
            return
        oldest = min(node.stamp for node in root_nodes)
        recent = [
            int(key)
            for node in self.chain.since(oldest)
            for key in (X(node.index), V(node.index), B(node.bias_index))
        ]
        self.graph.commit(self.batch, [X(node.index) for node in root_nodes], recent)

    def slide(self) -> None:
        """Keep ``window_s`` behind the newest node: once the oldest node is
        ``window_s + step_s`` behind, forget the nodes more than ``window_s`` behind
        (and not ``pinned``). The owner calls it where no query holds nodes (the
        lidar-inertial engine: after a keyframe), so a replay slides where live did."""
        if not self.chain.nodes:
            return
        cut = gs.window_cutoff(self.chain.nodes[0].stamp, self.chain.last.stamp, self.window)
        if cut is not None:
            self.forget_before(min(cut, self.pinned()))

    def forget_before(self, stamp: float) -> int:
        """Marginalize the nodes before ``stamp`` (never the newest), the bias nodes only
        they use, and the IMU and wheel samples only their edges needed, out of the
        graph (``IsamGraph.marginalize``); returns how many nodes went. Their
        information stays as a marginal on the oldest kept states; stamps before the
        first kept node are then out of range (``SlamError``), as before the start."""
        old = self.chain.drop_before(stamp)
        if not old:
            return 0
        kept_bias = {node.bias_index for node in self.chain.nodes}
        keys = [int(k(node.index)) for node in old for k in (X, V)]
        keys += [int(B(j)) for j in sorted({n.bias_index for n in old} - kept_bias)]
        order: dict[int, None] = {}  # the kept states oldest first, a bias at its first use
        for n in self.chain.nodes:
            order.update(dict.fromkeys((int(X(n.index)), int(V(n.index)), int(B(n.bias_index)))))
        self.graph.commit(self.batch)
        self.graph.marginalize(keys, list(order))
        first = self.chain.nodes[0].stamp
        self.imu.drop_before(first)
        if self.wheel is not None:
            self.wheel.drop_before(first)
        self.forgotten += len(old)
        return len(old)

    # ------------------------------------------------------------------ values
    def value(self, kind: str, index: int) -> Any:
        """Current value of ``X``/``V``/``B`` (``kind`` "x", "v", "b"), pending ones first."""
        key = {"x": X, "v": V, "b": B}[kind](index)
        vals = self.batch.values
        if vals.exists(key):
            return {"x": vals.atPose3, "v": vals.atVector, "b": vals.atConstantBias}[kind](key)
        isam = self.graph.isam
        getter = {
            "x": isam.calculateEstimatePose3,
            "v": isam.calculateEstimateVector,
            "b": isam.calculateEstimateConstantBias,
        }[kind]
        return getter(key)

    def nav(self, node: Node) -> tuple[gtsam.NavState, Bias]:
        pose, vel = self.value("x", node.index), self.value("v", node.index)
        state = gtsam.NavState(pose.rotation(), pose.translation(), vel)
        return state, self.value("b", node.bias_index)

    def predict(self, stamp: float) -> tuple[gtsam.NavState, Bias]:
        """IMU prediction from the node at or before ``stamp`` (no node is created)."""
        before, _ = self.chain.bracket(stamp + 1e-9)
        if before is None:
            raise SlamError(f"stamp {stamp} is before the first pose")
        nav, bias = self.nav(before)
        if stamp - before.stamp <= 1e-9:
            return nav, bias
        pim, _ = self.imu.preintegrate(before.stamp, stamp, bias, nav.attitude())
        return pim.predict(nav, bias), bias

    # ------------------------------------------------------------------ nodes
    def start(
        self,
        stamp: float,
        nav: gtsam.NavState,
        pose_covariance: npt.ArrayLike,
        velocity_sigma: float,
        bias_sigmas: Sequence[float],
    ) -> Node:
        """First node with priors (pose covariance 6x6 in Pose3 tangent order [r, t];
        covariances times noise_scale, sigmas times its square root)."""
        if self.chain.nodes:
            raise SlamError("the graph has already started")
        node = self._new_node(stamp, keyframe=True)
        b = self.batch
        root = np.sqrt(self.noise_scale)
        pose_cov = self.noise_scale * np.asarray(pose_covariance, dtype=float)
        pose_noise = gtsam.noiseModel.Gaussian.Covariance(pose_cov)
        vel_noise = gtsam.noiseModel.Isotropic.Sigma(3, root * velocity_sigma)
        bias_noise = gtsam.noiseModel.Diagonal.Sigmas(root * np.asarray(bias_sigmas, dtype=float))
        b.add(gtsam.PriorFactorPose3(X(0), nav.pose(), pose_noise))
        b.add(gtsam.PriorFactorVector(V(0), nav.velocity(), vel_noise))
        b.add(gtsam.PriorFactorConstantBias(B(0), Bias(), bias_noise))
        b.values.insert(X(0), nav.pose())
        b.values.insert(V(0), nav.velocity())
        b.values.insert(B(0), Bias())
        return node

    def _new_node(self, stamp: float, keyframe: bool, bias_index: int | None = None) -> Node:
        if bias_index is None:
            bias_index = len(self._bias_stamps)
            self._bias_stamps.append(stamp)
        node = Node(self._next_index, stamp, bias_index, keyframe)
        self._next_index += 1
        self.chain.insert(node)
        return node

    def append(self, stamp: float, pose: gtsam.Pose3, vel: Any, keyframe: bool) -> Node:
        """A node after the newest one; a keyframe also gets its own bias node."""
        last = self.chain.last
        if stamp <= last.stamp:
            raise SlamError(f"stamp {stamp} is not after the newest node ({last.stamp})")
        node = self._new_node(stamp, keyframe, None if keyframe else last.bias_index)
        self.batch.values.insert(X(node.index), pose)
        self.batch.values.insert(V(node.index), np.asarray(vel, dtype=float))
        if keyframe:
            self._add_bias_node(last.bias_index, node.bias_index, stamp)
        self._add_edge(last, node)
        return node

    def add_keyframe(self, stamp: float, pose: gtsam.Pose3, vel: Any) -> Node:
        """A keyframe at ``stamp``, after the newest keyframe, with its own bias node.

        After the newest node it is appended. Before it (a scan stamped at its sweep
        start arrives after queries created nodes up to the sweep end), the keyframe
        takes the node a query created at ``stamp`` or splits the edge around it; the
        keyframe and every node after it then start their edges on the new bias, so
        the edges are what they would have been had the scan come first.
        """
        if stamp > self.chain.last.stamp + 1e-9:
            return self.append(stamp, pose, vel, keyframe=True)
        if stamp <= self._bias_stamps[-1] + 1e-9:
            raise SlamError(f"stamp {stamp} is not after the newest keyframe")
        previous_bias = self.chain.last.bias_index
        node = self.chain.find(stamp)
        if node is None:
            before, _ = self.chain.bracket(stamp)
            assert before is not None  # stamp is after the newest keyframe
            self._remove_edge(before)
            node = self._new_node(stamp, keyframe=True)
            self.batch.values.insert(X(node.index), pose)
            self.batch.values.insert(V(node.index), np.asarray(vel, dtype=float))
            self._add_bias_node(previous_bias, node.bias_index, stamp)
            self._add_edge(before, node)
            self.splits += 1
        else:
            node.keyframe = True
            node.bias_index = len(self._bias_stamps)
            self._bias_stamps.append(stamp)
            self._add_bias_node(previous_bias, node.bias_index, stamp)
        later = self.chain.nodes[self.chain.nodes.index(node) :]
        for start, end in itertools.pairwise(later):
            end.bias_index = node.bias_index
            self._remove_edge(start)
            self._add_edge(start, end)
        return node

    def _add_bias_node(self, previous: int, index: int, stamp: float) -> None:
        """``B(index)`` at ``stamp``, a random walk from ``B(previous)``."""
        ic = self.imu_config
        dt = max(stamp - self._bias_stamps[previous], 1e-3)
        sig = np.array([ic.accel_bias_rw] * 3 + [ic.gyro_bias_rw] * 3)
        sig = sig * np.sqrt(dt * self.noise_scale)
        self.batch.values.insert(B(index), self.value("b", previous))
        self.batch.add(
            gtsam.BetweenFactorConstantBias(
                B(previous), B(index), Bias(), gtsam.noiseModel.Diagonal.Sigmas(sig)
            )
        )

    def ensure_node(self, stamp: float) -> Node:
        """The node at ``stamp``, created by appending or by splitting an edge.

        The caller checks that ``stamp`` is in range (not before the first node).
        """
        found = self.chain.find(stamp)
        if found is not None:
            return found
        before, after = self.chain.bracket(stamp)
        if before is None:
            raise SlamError(f"stamp {stamp} is before the first pose")
        nav, _ = self.predict(stamp)
        if after is None:
            return self.append(stamp, nav.pose(), nav.velocity(), keyframe=False)
        self._remove_edge(before)
        node = self._new_node(stamp, keyframe=False, bias_index=before.bias_index)
        self.batch.values.insert(X(node.index), nav.pose())
        self.batch.values.insert(V(node.index), nav.velocity())
        self._add_edge(before, node)
        self._add_edge(node, after)
        self.splits += 1
        return node

    # ------------------------------------------------------------------ edges
    def _add_edge(self, start: Node, end: Node) -> None:
        nav, bias = self.nav(start)
        pim, degraded = self.imu.preintegrate(start.stamp, end.stamp, bias, nav.attitude())
        self.degraded_edges += int(degraded)
        self.last_edge_degraded = degraded
        s, e, b = start.index, end.index, start.bias_index
        self.batch.add(gtsam.ImuFactor(X(s), V(s), X(e), V(e), B(b), pim), ("imu", s))
        if self.wheel is not None and self.wheel.covers(start.stamp, end.stamp):
            delta, cov = self.wheel.between(start.stamp, end.stamp)
            noise = gtsam.noiseModel.Gaussian.Covariance(self.noise_scale * cov)
            self.batch.add(gtsam.BetweenFactorPose3(X(s), X(e), delta, noise), ("wheel", s))

    def _remove_edge(self, start: Node) -> None:
        for tag in (("imu", start.index), ("wheel", start.index)):
            if not self.batch.drop(tag) and self.graph.has_tag(tag):
                self.batch.remove_tags.append(tag)
