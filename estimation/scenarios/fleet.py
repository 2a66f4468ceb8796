"""The synchronous multi-robot DDF protocol on a scenario (ddf-math §5.2).

Per 0-based step k (k = 0 starts from the priors and has no prediction):

1. every robot predicts its targets (k ≥ 1): plain filtering, conservative filtering
   (then its CFs are predicted and deflated by the same factor, "code order"), or the
   augmented state (past common targets kept as ``"T@<k-1>"``); CFs are predicted with
   the same model and u = 0; ``hs_cf_window`` keeps the augmented state and, at every
   ``window``-th step, marginalizes the kept past conservatively
   (:func:`~estimation.fusion.conservative_marginalize`, split policy; CFs marginalized
   and deflated by the common factor), so its measurements and messages see at most
   ``window`` − 1 past states of each common target;
2. every robot adds its local measurements (the same factors also go to the
   centralized estimator, the yardstick);
3. every robot prepares one message per neighbour from its pre-fusion state; each is
   delivered with probability ``delivery`` (a Bernoulli draw from the run's RNG);
   receivers fuse what arrived; with HS-CF the receiver's CF absorbs the message on
   receipt and the sender's on acknowledgement (acks are modelled as reliable).
   ``hs_cf_augmented_diameter`` repeats step 3 ``diameter`` times per step (each round
   from that round's pre-fusion states), which makes the augmented state exact on any
   tree (a static-tree argument, check 4, applied to the smoothing joint).

Modes: ``hs_cf`` (plain filtering, overconfident, check 8), ``hs_cf_conservative``
(§6, one λ), ``hs_cf_split`` (§6, a common factor and the Schur local block),
``hs_cf_window`` (the augmented state within a window, split deflation per window),
``hs_cf_augmented`` (one round per step), ``hs_cf_augmented_diameter``, ``hs_ci`` (the
paper's §7 rule, with ω = ½ in the determinant's flat zone: ``ci_weight``),
``hs_ci_augmented`` (CI over the common targets' whole trajectories, past states kept
as in ``hs_cf_augmented``, each robot fusing a round's messages together over its whole
shared set: provably consistent, see :mod:`estimation.fusion.hs_ci`) and
``ci_full`` (full-joint CI, :mod:`estimation.fusion.ci_full`, provably consistent).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from estimation.centralized import CentralizedEstimator
from estimation.channel import ChannelFilter
from estimation.fusion import (
    FusionMessage,
    cf_update_on_ack,
    cf_update_on_receipt,
    conservative_marginalize,
    conservative_predict,
    fuse_cf_message,
    fuse_ci_message,
    predict_targets,
    prepare_cf_message,
    prepare_ci_message,
)
from estimation.fusion.ci_full import fuse_ci_full_message
from estimation.fusion.hs_ci import fuse_ci_messages
from estimation.gaussian import FloatArray, InfoGaussian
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

Mode = Literal[
    "hs_cf", "hs_cf_conservative", "hs_cf_split", "hs_cf_window", "hs_cf_augmented",
    "hs_cf_augmented_diameter", "hs_ci", "hs_ci_augmented", "ci_full",
]
MODES: tuple[Mode, ...] = (
    "hs_cf", "hs_cf_conservative", "hs_cf_split", "hs_cf_window", "hs_cf_augmented",
    "hs_cf_augmented_diameter", "hs_ci", "hs_ci_augmented", "ci_full",
)
#: modes whose messages are plain marginals (no channel filter)
CI_MODES = ("hs_ci", "hs_ci_augmented", "ci_full")
#: the augmented HS-CF modes, whose information the benchmark compares with centralized
EXACT_AUGMENTED_MODES = ("hs_cf_augmented", "hs_cf_augmented_diameter")
#: modes that keep the past common target states (the state grows every step)
AUGMENTED_MODES = (*EXACT_AUGMENTED_MODES, "hs_ci_augmented")
#: steps of past common target states ``hs_cf_window`` keeps before it marginalizes them
DEFAULT_WINDOW = 5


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


def measurement_factor(spec: RobotSpec, name: str, z: FloatArray) -> InfoGaussian:
    """The factor of one measurement z of target or bias ``name`` by robot ``spec``."""
    if name in spec.biases:
        return position_fix_factor(name, z, spec.bias_R)
    bias = spec.bias_of(name)
    if spec.measurement == "biased" and bias:
        return target_position_factor(name, bias, z, spec.target_R)
    return linear_measurement_factor([(name, TARGET_POSITION)], z, spec.target_R)


def measurements(
    scenario: Scenario, spec: RobotSpec, truth: Truth, k: int, rng: np.random.Generator
) -> list[FloatArray]:
    """One robot's measurement values at step k: its targets, then its biases."""
    out = [target_measurement(scenario, spec.name, t, truth, k, rng) for t in spec.targets]
    out += [bias_measurement(scenario, spec.name, b, truth, rng) for b in spec.biases]
    return out


def measurement_factors(
    scenario: Scenario, spec: RobotSpec, truth: Truth, k: int, rng: np.random.Generator
) -> list[InfoGaussian]:
    """One robot's measurements at step k as factors (targets, then its bias)."""
    values = measurements(scenario, spec, truth, k, rng)
    return [measurement_factor(spec, n, z)
            for n, z in zip((*spec.targets, *spec.biases), values, strict=True)]


@dataclass(frozen=True)
class SensorModel:
    """All of a robot's measurements at one step as one factor: Λ is fixed, η = M z.

    Linear measurements have Λ_m = H_mᵀR_m⁻¹H_m and η_m = H_mᵀR_m⁻¹z_m; both are read off
    :func:`measurement_factor` once (at z = 0 and the unit vectors), so a step costs one
    matrix-vector product instead of building one factor per measurement.
    """

    blocks: tuple[tuple[str, int], ...]
    information: FloatArray
    gain: FloatArray  #: M, (robot dim) × (2 · number of measurements)

    @classmethod
    def of(cls, spec: RobotSpec) -> SensorModel:
        names = (*spec.targets, *spec.biases)
        zero, unit = np.zeros(2), np.eye(2)
        factors = [measurement_factor(spec, n, zero) for n in names]
        columns = [
            sum_factors(spec.blocks, [measurement_factor(spec, n, unit[c])]).information_vector
            for n in names for c in range(2)
        ]
        lam = sum_factors(spec.blocks, factors).information
        return cls(tuple(spec.blocks), lam, np.column_stack(columns))

    def factor(self, values: Sequence[FloatArray]) -> InfoGaussian:
        return InfoGaussian(self.blocks, self.information, self.gain @ np.concatenate(values))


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
    """CF prediction with the robots' model and u = 0, for the CF's own targets."""
    cf.predict(model, [v for v in cf.variables if v in set(targets)])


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
        window: int = DEFAULT_WINDOW,
    ) -> None:
        if window < 1:
            raise ValueError(f"window must be at least 1 step, got {window}")
        self.scenario = scenario
        self.mode = mode
        self.window = window
        self.delivery = delivery
        self.common_weight = common_weight
        self.k = 0
        self.messages: list[FusionMessage] = []
        self.central = CentralizedEstimator()
        self.central.add_factor(prior(scenario.team_blocks))
        self.nodes: dict[str, RobotNode] = {}
        self.sensors = {spec.name: SensorModel.of(spec) for spec in scenario.robots}
        for spec in scenario.robots:
            node = RobotNode(spec, prior(spec.blocks))
            if mode not in CI_MODES:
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
        aug = self.mode in AUGMENTED_MODES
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
            elif aug or self.mode == "hs_cf_window":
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
        if self.mode == "hs_cf_window" and self.k % self.window == 0:
            self._marginalize_window()
        if self.mode in EXACT_AUGMENTED_MODES:
            keep = {t: past[t] for t in self.scenario.targets if self._shared_by_any(t)}
            self.central.predict(list(keep), model, keep_past_as=keep)
            rest = [t for t in self.scenario.targets if t not in keep]
            self.central.predict(rest, model)
        else:
            self.central.predict(list(self.scenario.targets), model)

    def _marginalize_window(self) -> None:
        """``hs_cf_window``: every robot marginalizes its kept past common states with
        the split conservative step; its CFs marginalize them and take the common factor."""
        for name, node in self.nodes.items():
            history = {n: n.split("@", 1)[0] for n in node.joint.names if "@" in n}
            step = conservative_marginalize(node.joint, history, self.shared(name),
                                            policy="split", common_weight=self.common_weight)
            node.joint = step.state
            node.lambdas.append(step.cf_scale)
            for j, cf in node.cfs.items():
                past = [n for n in cf.variables if "@" in n]
                node.cfs[j] = ChannelFilter(cf.state.marginalize(past).scaled(step.cf_scale))

    def link_variables(self, node: RobotNode, peer: str) -> list[str]:
        """The variables of a CI message between ``node`` and ``peer``: their common
        variables and, for ``hs_ci_augmented``, every kept past state of them."""
        common = self.scenario.common(node.spec.name, peer)
        if self.mode != "hs_ci_augmented":
            return list(common)
        keep = set(common)
        return [n for n in node.joint.names if n.split("@", 1)[0] in keep]

    def _shared_by_any(self, target: str) -> bool:
        return sum(target in r.targets for r in self.scenario.robots) > 1

    def measure(self, truth: Truth, rng: np.random.Generator) -> None:
        """Every robot's measurements into its joint and into the centralized estimator."""
        for node in self.nodes.values():
            values = measurements(self.scenario, node.spec, truth, self.k, rng)
            factor = self.sensors[node.spec.name].factor(values)
            node.joint = node.joint.add(factor)
            self.central.add_factor(factor)

    def prepare(self) -> list[FusionMessage]:
        """Every robot's messages, all from the pre-fusion states (check 15)."""
        out = []
        for name in sorted(self.nodes):
            node = self.nodes[name]
            for j in self.scenario.neighbours(name):
                if self.mode in CI_MODES:
                    common = self.link_variables(node, j)
                    msg = prepare_ci_message(node.joint, common, sender=name, recipient=j,
                                             seq=node.seq, epoch=self.k)
                else:
                    msg = prepare_cf_message(node.joint, node.cfs[j], sender=name, recipient=j,
                                             seq=node.seq, epoch=self.k)
                node.seq += 1
                out.append(msg)
        return out

    def deliver(self, messages: Sequence[FusionMessage]) -> None:
        """Fuse delivered messages in the given order; CF bookkeeping on receipt / ack.
        ``hs_ci_augmented`` fuses a receiver's messages of the round together, over its
        whole shared set (:func:`~estimation.fusion.hs_ci.fuse_ci_messages`); its
        ``omegas`` get 1 − (the message's weight) per message (the pairwise ω)."""
        if self.mode == "hs_ci_augmented":
            for name in dict.fromkeys(m.recipient for m in messages):
                node = self.nodes[name]
                mine = [m for m in messages if m.recipient == name]
                commons = [self.link_variables(node, m.sender) for m in mine]
                node.joint, weights = fuse_ci_messages(node.joint, mine, commons, receiver=name)
                node.omegas.extend(1.0 - float(w) for w in weights[1:])
            return
        for msg in messages:
            receiver = self.nodes[msg.recipient]
            if self.mode in CI_MODES:
                common = self.link_variables(receiver, msg.sender)
                fuse = fuse_ci_full_message if self.mode == "ci_full" else fuse_ci_message
                receiver.joint, omega = fuse(
                    receiver.joint, msg, common, receiver=msg.recipient, sender=msg.sender
                )
                receiver.omegas.append(omega)
                continue
            cf = receiver.cfs[msg.sender]
            receiver.joint = fuse_cf_message(receiver.joint, msg, cf, receiver=msg.recipient,
                                             sender=msg.sender)
            cf_update_on_receipt(cf, msg)
            cf_update_on_ack(self.nodes[msg.sender].cfs[msg.recipient], msg)

    @property
    def rounds(self) -> int:
        """Exchange rounds per step: the tree's diameter for ``hs_cf_augmented_diameter``."""
        return self.scenario.diameter() if self.mode == "hs_cf_augmented_diameter" else 1

    def exchange(self, rng: np.random.Generator | None = None) -> list[FusionMessage]:
        """``rounds`` rounds of prepare → (drop) → deliver; returns every delivered message."""
        delivered: list[FusionMessage] = []
        for _ in range(self.rounds):
            messages = self.prepare()
            if self.delivery < 1.0:
                if rng is None:
                    raise ValueError("dropouts need an RNG")
                messages = [m for m in messages if rng.random() < self.delivery]
            self.deliver(messages)
            delivered.extend(messages)
        self.messages = delivered
        return delivered

    def step(
        self, truth: Truth, rng: np.random.Generator, timer: Callable[[], float] | None = None
    ) -> float:
        """One full step k (predict if k ≥ 1, measure, exchange), then k += 1. Returns
        the seconds the exchange took by ``timer`` (the fusion: every robot's messages
        prepared and fused, CFs updated), 0.0 without one (this module reads no clock)."""
        if self.k > 0 and self.scenario.dynamic:
            self.predict()
        self.measure(truth, rng)
        start = timer() if timer else 0.0
        self.exchange(rng)
        took = (timer() - start) if timer else 0.0
        self.k += 1
        return took
