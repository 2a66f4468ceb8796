"""The synchronous multi-robot DDF protocol on a scenario (ddf-math §5.2).

Per 0-based step k (k = 0 starts from the priors and has no prediction):

1. every robot predicts its targets (k ≥ 1): plain filtering, conservative filtering
   (then its CFs are predicted and deflated by the same factor, "code order"), or the
   augmented state (past common targets kept as ``"T@<k-1>"``); CFs are predicted with
   the same model and u = 0;
2. every robot adds its local measurements (the same factors also go to the
   centralized estimator, the yardstick);
3. every robot prepares one message per neighbour from its pre-fusion state; each is
   delivered with probability ``delivery`` (a Bernoulli draw from the run's RNG);
   receivers fuse what arrived; with HS-CF the receiver's CF absorbs the message on
   receipt and the sender's on acknowledgement (acks are modelled as reliable).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from estimation.centralized import CentralizedEstimator
from estimation.channel import ChannelFilter
from estimation.fusion import (
    FusionMessage,
    cf_update_on_ack,
    cf_update_on_receipt,
    conservative_predict,
    fuse_cf_message,
    fuse_ci_message,
    message_bytes,
    predict_targets,
    prepare_cf_message,
    prepare_ci_message,
)
from estimation.gaussian import InfoGaussian
from estimation.models import (
    TARGET_DIM,
    TARGET_POSITION,
    ConstantVelocityModel,
    linear_measurement_factor,
    position_fix_factor,
    target_position_factor,
)
from estimation.scenarios.definitions import (
    BIAS_PRIOR_COV,
    BIAS_PRIOR_MEAN,
    TARGET_PRIOR_COV,
    RobotSpec,
    Scenario,
)
from estimation.scenarios.truth import Truth, bias_measurement, target_measurement

Mode = Literal["hs_cf", "hs_cf_conservative", "hs_cf_split", "hs_cf_augmented", "hs_ci"]
MODES: tuple[Mode, ...] = (
    "hs_cf", "hs_cf_conservative", "hs_cf_split", "hs_cf_augmented", "hs_ci"
)


def prior(blocks: Sequence[tuple[str, int]]) -> InfoGaussian:
    """The shared prior: targets N(0, 100 I₄), biases N((5, 5), 10 I₂)."""
    g = InfoGaussian.zeros([])
    for name, dim in blocks:
        if dim == TARGET_DIM:
            g = g.add(InfoGaussian.from_moments([(name, dim)], np.zeros(dim),
                                                TARGET_PRIOR_COV * np.eye(dim)))
        else:
            g = g.add(InfoGaussian.from_moments([(name, dim)], np.array(BIAS_PRIOR_MEAN),
                                                BIAS_PRIOR_COV * np.eye(dim)))
    return g


def measurement_factors(
    scenario: Scenario, spec: RobotSpec, truth: Truth, k: int, rng: np.random.Generator
) -> list[InfoGaussian]:
    """One robot's measurements at step k as factors (targets, then its bias)."""
    out = []
    for t in spec.targets:
        z = target_measurement(scenario, spec.name, t, truth, k, rng)
        bias = spec.bias_of(t)
        if spec.measurement == "biased" and bias:
            out.append(target_position_factor(t, bias, z, spec.target_R))
        else:
            out.append(linear_measurement_factor([(t, TARGET_POSITION)], z, spec.target_R))
    for b in spec.biases:
        z = bias_measurement(scenario, spec.name, b, truth, rng)
        out.append(position_fix_factor(b, z, spec.bias_R))
    return out


def sum_factors(blocks: Sequence[tuple[str, int]], factors: Sequence[InfoGaussian]) -> InfoGaussian:
    """Σ factors as one factor over ``blocks`` (one add into a large joint instead of many)."""
    offsets = np.cumsum([0] + [d for _, d in blocks])
    where = {n: offsets[i] for i, (n, _) in enumerate(blocks)}
    n = int(offsets[-1])
    lam, eta = np.zeros((n, n)), np.zeros(n)
    for f in factors:
        idx = np.concatenate([np.arange(where[b], where[b] + d) for b, d in f.blocks])
        lam[np.ix_(idx, idx)] += f.information
        eta[idx] += f.information_vector
    return InfoGaussian(blocks, lam, eta)


def _predict_cf(cf: ChannelFilter, model: ConstantVelocityModel, targets: Sequence[str]) -> None:
    """CF prediction with the robots' model and u = 0 (batch form of ``ChannelFilter.predict``)."""
    cf.replace(predict_targets(cf.state, [v for v in cf.variables if v in set(targets)], model))


@dataclass
class RobotNode:
    spec: RobotSpec
    joint: InfoGaussian
    cfs: dict[str, ChannelFilter] = field(default_factory=dict)
    seq: int = 0
    lambdas: list[float] = field(default_factory=list)
    omegas: list[float] = field(default_factory=list)


class Fleet:
    """All robots of a scenario plus the centralized estimator, stepped synchronously."""

    def __init__(
        self,
        scenario: Scenario,
        mode: Mode,
        *,
        zero_cf: bool = False,
        delivery: float = 1.0,
        common_weight: float = 1.0,
    ) -> None:
        self.scenario = scenario
        self.mode = mode
        self.delivery = delivery
        self.common_weight = common_weight
        self.k = 0
        self.bytes_sent: list[int] = []
        self.messages: list[FusionMessage] = []
        self.central = CentralizedEstimator()
        self.central.add_factor(prior(scenario.team_blocks))
        self.nodes: dict[str, RobotNode] = {}
        for spec in scenario.robots:
            node = RobotNode(spec, prior(spec.blocks))
            if mode != "hs_ci":
                for j in scenario.neighbours(spec.name):
                    common = scenario.common(spec.name, j)
                    start = prior([(c, node.joint.dim_of(c)) for c in common])
                    node.cfs[j] = ChannelFilter(start.scaled(0.0) if zero_cf else start)
            self.nodes[spec.name] = node

    # ------------------------------------------------------------------ protocol
    def shared(self, robot: str) -> set[str]:
        """The robot's current targets that some other robot also tracks."""
        return self.scenario.shared_anywhere(robot)

    def predict(self) -> None:
        model = self.scenario.model
        aug = self.mode == "hs_cf_augmented"
        past = {t: f"{t}@{self.k - 1}" for t in self.scenario.targets}
        for name, node in self.nodes.items():
            targets = list(node.spec.targets)
            if self.mode in ("hs_cf_conservative", "hs_cf_split"):
                step = conservative_predict(
                    node.joint, targets, model, self.shared(name),
                    policy="uniform" if self.mode == "hs_cf_conservative" else "split",
                    common_weight=self.common_weight,
                )
                node.joint = step.state
                node.lambdas.append(step.cf_scale)
                for cf in node.cfs.values():
                    _predict_cf(cf, model, targets)
                    cf.deflate(step.cf_scale)
            elif aug:
                shared = [t for t in targets if t in self.shared(name)]
                local = [t for t in targets if t not in self.shared(name)]
                node.joint = predict_targets(node.joint, shared, model, keep_past_as=past)
                node.joint = predict_targets(node.joint, local, model)
                for j, cf in node.cfs.items():
                    now = [v for v in cf.variables if v in targets]
                    node.cfs[j] = ChannelFilter(
                        predict_targets(cf.state, now, model, keep_past_as=past)
                    )
            else:
                node.joint = predict_targets(node.joint, targets, model)
                for cf in node.cfs.values():
                    _predict_cf(cf, model, targets)
        if aug:
            keep = {t: past[t] for t in self.scenario.targets if self._shared_by_any(t)}
            self.central.predict(list(keep), model, keep_past_as=keep)
            rest = [t for t in self.scenario.targets if t not in keep]
            self.central.predict(rest, model)
        else:
            self.central.predict(list(self.scenario.targets), model)

    def _shared_by_any(self, target: str) -> bool:
        return sum(target in r.targets for r in self.scenario.robots) > 1

    def measure(self, truth: Truth, rng: np.random.Generator) -> None:
        for node in self.nodes.values():
            factors = measurement_factors(self.scenario, node.spec, truth, self.k, rng)
            node.joint = node.joint.add(sum_factors(node.spec.blocks, factors))
            for f in factors:
                self.central.add_factor(f)

    def prepare(self) -> list[FusionMessage]:
        """Every robot's messages, all from the pre-fusion states (check 15)."""
        out = []
        for name in sorted(self.nodes):
            node = self.nodes[name]
            for j in self.scenario.neighbours(name):
                if self.mode == "hs_ci":
                    common = self.scenario.common(name, j)
                    msg = prepare_ci_message(node.joint, common, sender=name, recipient=j,
                                             seq=node.seq, epoch=self.k)
                else:
                    msg = prepare_cf_message(node.joint, node.cfs[j], sender=name, recipient=j,
                                             seq=node.seq, epoch=self.k)
                node.seq += 1
                out.append(msg)
        return out

    def deliver(self, messages: Sequence[FusionMessage]) -> None:
        """Fuse delivered messages in the given order; CF bookkeeping on receipt / ack."""
        for msg in messages:
            receiver = self.nodes[msg.recipient]
            self.bytes_sent.append(message_bytes(msg))
            if self.mode == "hs_ci":
                common = self.scenario.common(msg.recipient, msg.sender)
                receiver.joint, omega = fuse_ci_message(
                    receiver.joint, msg, common, receiver=msg.recipient, sender=msg.sender
                )
                receiver.omegas.append(omega)
                continue
            cf = receiver.cfs[msg.sender]
            receiver.joint = fuse_cf_message(receiver.joint, msg, cf, receiver=msg.recipient,
                                             sender=msg.sender)
            cf_update_on_receipt(cf, msg)
            cf_update_on_ack(self.nodes[msg.sender].cfs[msg.recipient], msg)

    def exchange(self, rng: np.random.Generator | None = None) -> list[FusionMessage]:
        messages = self.prepare()
        if self.delivery < 1.0:
            if rng is None:
                raise ValueError("dropouts need an RNG")
            messages = [m for m in messages if rng.random() < self.delivery]
        self.deliver(messages)
        self.messages = messages
        return messages

    def step(self, truth: Truth, rng: np.random.Generator) -> None:
        """One full step k (predict if k ≥ 1, measure, exchange), then k += 1."""
        if self.k > 0 and self.scenario.dynamic:
            self.predict()
        self.measure(truth, rng)
        self.exchange(rng)
        self.k += 1
