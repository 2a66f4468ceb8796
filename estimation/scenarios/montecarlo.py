"""Monte Carlo runs of a scenario/mode against the centralized estimator (ddf-math §11, §12.16).

Each run draws its own truth and measurements from a seeded generator, steps a
:class:`~estimation.scenarios.fleet.Fleet` (which feeds the centralized estimator the
same factors) and records, per robot and step, the errors against truth and against
the centralized mean, the NEES ε = eᵀΛe of the robot's current state (and of every
variable's marginal), and the covariance traces of both estimators.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from estimation.fusion import FusionMessage
from estimation.fusion.accounting import blocks_bytes, upper_triangle_floats
from estimation.gaussian import FloatArray
from estimation.metrics import chi2_bounds, fraction_outside, nees, rmse
from estimation.scenarios.definitions import RobotSpec, Scenario
from estimation.scenarios.fleet import DEFAULT_WINDOW, EXACT_AUGMENTED_MODES, Fleet, Mode
from estimation.scenarios.truth import Truth, generate_truth


@dataclass
class McResult:
    scenario: str
    mode: Mode
    runs: int
    steps: int
    #: (robot) -> [M, K] NEES of the robot's whole current state; ``dims`` its dimension
    nees_robot: dict[str, FloatArray] = field(default_factory=dict)
    nees_central: dict[str, FloatArray] = field(default_factory=dict)
    dims: dict[str, int] = field(default_factory=dict)
    #: (robot, var) -> [M, K, d] errors against truth / against the centralized mean
    err_truth: dict[tuple[str, str], FloatArray] = field(default_factory=dict)
    err_central: dict[tuple[str, str], FloatArray] = field(default_factory=dict)
    err_central_truth: dict[tuple[str, str], FloatArray] = field(default_factory=dict)
    #: (robot, var) -> [M, K] marginal NEES; traces of DDF and centralized covariances
    nees_var: dict[tuple[str, str], FloatArray] = field(default_factory=dict)
    trace: dict[tuple[str, str], FloatArray] = field(default_factory=dict)
    trace_central: dict[tuple[str, str], FloatArray] = field(default_factory=dict)
    max_info_error: float = 0.0
    bytes_per_message: float = 0.0
    payload_floats_per_message: float = 0.0  #: upper triangle of Λ plus η, mean
    seconds_per_step: float = 0.0
    lambdas: dict[str, FloatArray] = field(default_factory=dict)

    def nees_summary(
        self, robot: str, confidence: float = 0.95, *, centralized: bool = False
    ) -> tuple[float, float, float]:
        """(mean NEES over runs and steps, fraction of steps above, below the bounds) of
        the robot's state, or with ``centralized`` of the centralized estimator's
        marginal over the same variables: the yardstick's own excursions at this M, N."""
        avg = (self.nees_central if centralized else self.nees_robot)[robot].mean(axis=0)
        above, below = fraction_outside(avg, self.runs, self.dims[robot], confidence)
        return float(avg.mean()), above, below

    def bounds(self, robot: str, confidence: float = 0.95) -> tuple[float, float]:
        return chi2_bounds(self.runs, self.dims[robot], confidence)

    def rmse_truth(self, robot: str, var: str) -> float:
        return float(rmse(self.err_truth[(robot, var)]))

    def rmse_central(self, robot: str, var: str) -> float:
        return float(rmse(self.err_central[(robot, var)]))

    def trace_ratio(self, robot: str, var: str, step: int = -1) -> float:
        return float(self.trace[(robot, var)][step] / self.trace_central[(robot, var)][step])


def run_monte_carlo(
    scenario: Scenario,
    mode: Mode,
    *,
    runs: int,
    steps: int,
    seed: int = 0,
    delivery: float = 1.0,
    common_weight: float = 1.0,
    window: int = DEFAULT_WINDOW,
    replicas: int = 10,
    timer: Callable[[], float] | None = None,
) -> McResult:
    """M = ``runs`` independent runs of ``steps`` steps each (k = 0 … steps − 1).

    Runs are evaluated ``replicas`` at a time as independent replicas of every variable
    (:meth:`Scenario.replicated`). The batch layout is part of the random stream: run m
    of a given seed is the same only for the same ``replicas``. With ``delivery`` < 1
    each batch shares its dropout
    draws (one Bernoulli draw per link message), so use ``replicas=1`` when the dropout
    pattern itself must vary from run to run.

    ``timer`` (e.g. ``time.perf_counter``, passed by the benchmark) times the fusion
    steps; ``estimation`` reads no clock of its own, so without it
    ``seconds_per_step`` is NaN.
    """
    res = McResult(scenario.name, mode, runs, steps)
    for r in scenario.robots:
        res.dims[r.name] = sum(d for _, d in r.blocks)
        res.nees_robot[r.name] = np.zeros((runs, steps))
        res.nees_central[r.name] = np.zeros((runs, steps))
        for name, d in r.blocks:
            for store in (res.err_truth, res.err_central, res.err_central_truth):
                store[(r.name, name)] = np.zeros((runs, steps, d))
            res.nees_var[(r.name, name)] = np.zeros((runs, steps))
            res.trace[(r.name, name)] = np.zeros(steps)
            res.trace_central[(r.name, name)] = np.zeros(steps)
    fusion_time = 0.0
    sizes: list[tuple[int, int]] = []  # (payload doubles, wire bytes) of each message
    first = 0
    while first < runs:
        copies = min(replicas, runs - first)
        batch = scenario.replicated(copies)
        rng = np.random.default_rng([seed, first])
        truth = generate_truth(batch, steps, rng)
        fleet = Fleet(batch, mode, delivery=delivery, common_weight=common_weight,
                      window=window)
        team = [n for n, _ in batch.team_blocks]
        offsets = np.cumsum([0] + [d for _, d in batch.team_blocks])
        where = {n: np.arange(offsets[i], offsets[i + 1]) for i, n in enumerate(team)}
        for k in range(steps):
            fusion_time += fleet.step(truth, rng, timer)
            c_mean, c_cov = _central_moments(fleet, team, offsets, copies)
            for spec, base in zip(batch.robots, scenario.robots, strict=True):
                _record(res, fleet, spec, base, truth, k, first, copies, c_mean, c_cov, where)
            sizes.extend(_one_copy_size(m) for m in fleet.messages)
        if first == 0:
            res.lambdas = {r: np.asarray(n.lambdas) for r, n in fleet.nodes.items()}
        first += copies
    if sizes:
        res.payload_floats_per_message = float(np.mean([f for f, _ in sizes]))
        res.bytes_per_message = float(np.mean([b for _, b in sizes]))
    n_steps = -(-runs // replicas) * steps
    res.seconds_per_step = fusion_time / n_steps if timer else float("nan")
    return res


def _one_copy_size(message: FusionMessage) -> tuple[int, int]:
    """(payload doubles, wire bytes) of the message one run (replica 0, names without
    the replica tag) would have sent: a replicated message is over every replica's copy
    of the common variables, and its upper triangle grows with the square of their
    number."""
    blocks = []
    for name, dim in message.blocks:
        base, rest = name.split("#", 1)
        tag, at, past = rest.partition("@")
        if tag == "0":
            blocks.append((base + at + past, dim))
    floats = upper_triangle_floats(sum(d for _, d in blocks))
    return floats, blocks_bytes(blocks, sender=message.sender, recipient=message.recipient)


def _replica(name: str) -> str:
    """The replica tag of a replicated variable: "T1#3" and its past "T1#3@7" → "3"."""
    return name.split("#", 1)[1].split("@", 1)[0]


def _central_moments(
    fleet: Fleet, team: list[str], offsets: np.ndarray, copies: int
) -> tuple[FloatArray, FloatArray]:
    """The centralized mean and covariance over ``team``, one replica block at a time.

    Replicas share no factor, so the team covariance is block-diagonal over them and
    each block comes from that replica's own (much smaller) information block.
    """
    mean = np.zeros(int(offsets[-1]))
    cov = np.zeros((mean.size, mean.size))
    groups: dict[str, list[str]] = {}
    for name in fleet.central.names:
        groups.setdefault(_replica(name), []).append(name)
    for c in range(copies):
        names = [n for n in team if _replica(n) == str(c)]
        mu, P = fleet.central.component_moments(groups[str(c)], names)
        idx = np.concatenate([np.arange(offsets[team.index(n)], offsets[team.index(n) + 1])
                              for n in names])
        mean[idx] = mu
        cov[np.ix_(idx, idx)] = P
    return mean, cov


def _record(
    res: McResult,
    fleet: Fleet,
    spec: RobotSpec,
    base: RobotSpec,
    truth: Truth,
    k: int,
    first: int,
    copies: int,
    c_mean: FloatArray,
    c_cov: FloatArray,
    where: dict[str, np.ndarray],
) -> None:
    """Per-replica errors, NEES and traces of one robot at step k (batched over replicas).

    The replicas never share a factor, so each replica's block of the robot's joint is
    its own joint: its information is the diagonal block of Λ and needs no inverse.
    """
    joint = fleet.nodes[spec.name].joint.marginal(list(spec.variables))
    mu_all, lam_all = joint.mean(), joint.information
    P_all = joint.covariance()
    idx = np.stack([joint.indices([f"{n}#{c}" for n in base.variables]) for c in range(copies)])
    names = [[f"{n}#{c}" for n in base.variables] for c in range(copies)]
    cidx = np.stack([np.concatenate([where[n] for n in row]) for row in names])
    mu, lam, P = mu_all[idx], lam_all[idx[:, :, None], idx[:, None, :]], P_all[
        idx[:, :, None], idx[:, None, :]]
    cmu, cP = c_mean[cidx], c_cov[cidx[:, :, None], cidx[:, None, :]]
    x = np.stack([np.concatenate([truth.value(n, k) for n in row]) for row in names])
    rows = slice(first, first + copies)
    res.nees_robot[base.name][rows, k] = nees(mu - x, lam)
    res.nees_central[base.name][rows, k] = nees(cmu - x, np.linalg.inv(cP))
    if res.mode in EXACT_AUGMENTED_MODES:  # every run of the batch
        err = float(np.max(np.abs(lam - np.linalg.inv(cP))))
        res.max_info_error = max(res.max_info_error, err)
    off = 0
    for name, d in base.blocks:
        s = slice(off, off + d)
        off += d
        key = (base.name, name)
        res.err_truth[key][rows, k] = mu[:, s] - x[:, s]
        res.err_central[key][rows, k] = mu[:, s] - cmu[:, s]
        res.err_central_truth[key][rows, k] = cmu[:, s] - x[:, s]
        res.nees_var[key][rows, k] = nees(mu[:, s] - x[:, s], np.linalg.inv(P[:, s, s]))
        if first == 0:
            res.trace[key][k] = np.trace(P[0, s, s])
            res.trace_central[key][k] = np.trace(cP[0, s, s])
