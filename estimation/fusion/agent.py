"""One robot's side of peer-to-peer fusion: its links, their rules and channel filters.

The agent does not own the robot's belief; it transforms it. The tracking module
holds the joint over targets and observation poses, and hands it to the agent at
the three moments where fusion touches it (paper step 6, ddf-math §5.2):

- ``predict``: one prediction step of the targets — plain filtering, or conservative
  filtering (§6), after which every HS-CF link's CF is predicted with the same model
  and u = 0 and deflated by the same factor;
- ``prepare``: the message for a neighbour — HS-CF: marginal over the link's common
  targets minus the CF (§5.1); HS-CI: the marginal (§7);
- ``receive``: a neighbour's message, validated, then fused; an HS-CF receiver's CF
  absorbs the message and an :class:`Ack` is returned for the sender, whose CF
  absorbs its own message only when that ack arrives (never at send time, §13).

Link state machine. A link starts in its configured rule. An HS-CF link whose CF
copies may have diverged — a message of ours was never acknowledged before the next
round, a neighbour's message for a round was lost, or the neighbour restarted —
degrades to HS-CI for the rest of the epoch and records why (``LinkState.degraded``):
CI needs no common-information bookkeeping, so it is safe whatever was lost
(missed rounds alone keep the CF copies equal, but intermittent HS-CF is
overconfident in the dynamic case, ddf-math §4 and check 12). An end that receives
an HS-CI message on an HS-CF link degrades too, so both ends converge on HS-CI.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

from estimation.channel import ChannelFilter
from estimation.fusion.conservative import conservative_predict
from estimation.fusion.hs_cf import (
    cf_update_on_ack,
    cf_update_on_receipt,
    fuse_cf_message,
    prepare_cf_message,
)
from estimation.fusion.hs_ci import fuse_ci_message, prepare_ci_message
from estimation.fusion.messages import FusionMessage, MessageKind, MessageRoutingError
from estimation.fusion.prediction import predict_targets
from estimation.fusion.wire import Ack
from estimation.gaussian import InfoGaussian
from estimation.models import ConstantVelocityModel

PredictionMode = Literal["filter", "conservative"]

#: deflation factors λ an agent keeps, newest last (a robot node predicts for hours;
#: Monte Carlo runs and tests read them all: they run far fewer steps)
LAMBDA_HISTORY = 10_000


@dataclass
class LinkState:
    """What one robot knows about one of its links."""

    peer: str
    rule: MessageKind
    common: tuple[str, ...]
    cf: ChannelFilter | None
    seq: int = 0
    peer_epoch: int | None = None
    #: HS-CF messages sent and not yet acknowledged, by seq
    pending: dict[int, FusionMessage] = field(default_factory=dict)
    degraded: str | None = None
    sent: int = 0
    received: int = 0
    rejected: int = 0


@dataclass(frozen=True)
class _Prediction:
    """A prediction step computed from ``source`` (and the CF states in ``cfs``)."""

    source: InfoGaussian
    targets: tuple[str, ...]
    belief: InfoGaussian
    scale: float
    local: float
    cfs: dict[str, tuple[InfoGaussian, InfoGaussian]]  # peer -> (CF before, CF after)

    def matches(self, belief: InfoGaussian, targets: Sequence[str]) -> bool:
        return self.source is belief and self.targets == tuple(targets)


class FusionAgent:
    """Links, rules and channel filters of one robot (no belief of its own)."""

    def __init__(
        self,
        robot: str,
        model: ConstantVelocityModel,
        prior: Callable[[Sequence[str]], InfoGaussian],
        *,
        prediction: PredictionMode = "conservative",
        epoch: int = 0,
    ) -> None:
        self.robot = robot
        self.model = model
        self.prior = prior
        self.prediction = prediction
        self.epoch = epoch
        self.links: dict[str, LinkState] = {}
        self.lambdas: deque[float] = deque(maxlen=LAMBDA_HISTORY)  # newest deflations
        self._prepared: _Prediction | None = None

    # ------------------------------------------------------------------ set-up
    def add_link(self, peer: str, rule: MessageKind, common: Sequence[str]) -> None:
        names = tuple(sorted(common))
        if not names:
            raise ValueError(f"link {self.robot}<->{peer} has no common targets")
        cf = ChannelFilter(self.prior(names)) if rule is MessageKind.HS_CF else None
        self.links[peer] = LinkState(peer, rule, names, cf)

    @property
    def shared(self) -> set[str]:
        """Targets this robot shares with at least one neighbour (the 'common' set, §3)."""
        return {c for link in self.links.values() for c in link.common}

    # ------------------------------------------------------------------ step 1-3: predict
    def predict(self, belief: InfoGaussian, targets: Sequence[str]) -> tuple[InfoGaussian, float]:
        """One prediction step of ``targets`` in ``belief`` and of every CF (§5.2 steps 1-3).

        Returns the predicted belief and the factor its *local* (non-common) block was
        deflated by (1 without conservative filtering): the owner of any other channel
        filter over local variables — the tracking module's SLAM-tracking CF over the
        observation poses — must deflate it by the same factor, as the link CFs are
        deflated by the common block's factor (ddf-math §6 step 5). Uses what
        ``prepare_prediction`` computed when its inputs are still the same objects.
        """
        prepared, self._prepared = self._prepared, None
        if prepared is None or not prepared.matches(belief, targets):
            prepared = self._prepare(belief, targets)
        if self.prediction == "conservative" and self.shared:
            self.lambdas.append(prepared.scale)
        for peer, link in self.links.items():
            if link.cf is not None:
                cf_before, cf_after = prepared.cfs.get(peer, (None, None))
                if cf_after is None or cf_before is not link.cf.state:  # changed since
                    cf_after = self._predicted_cf(link, prepared.scale)
                link.cf.replace(cf_after)
        return prepared.belief, prepared.local

    def prepare_prediction(self, belief: InfoGaussian, targets: Sequence[str]) -> None:
        """Compute the next ``predict(belief, targets)`` ahead (the robot node does it
        while idle, so a detection does not wait for it). Changes nothing: ``predict``
        commits it if ``belief`` and the CFs are still the objects it was computed from,
        and the result is the same numbers as computing it then (pure functions)."""
        if self._prepared is None or not self._prepared.matches(belief, targets):
            self._prepared = self._prepare(belief, targets)

    def _prepare(self, belief: InfoGaussian, targets: Sequence[str]) -> _Prediction:
        scale = local = 1.0
        if self.prediction == "conservative" and self.shared:
            # uniform: the SLAM-tracking CF over the local poses needs a scalar local factor
            step = conservative_predict(belief, targets, self.model, self.shared,
                                        policy="uniform")
            assert step.lam_local is not None
            predicted, scale, local = step.state, step.cf_scale, step.lam_local
        else:
            predicted = predict_targets(belief, targets, self.model)
        cfs = {
            peer: (link.cf.state, self._predicted_cf(link, scale))
            for peer, link in self.links.items()
            if link.cf is not None
        }
        return _Prediction(belief, tuple(targets), predicted, scale, local, cfs)

    def _predicted_cf(self, link: LinkState, scale: float) -> InfoGaussian:
        assert link.cf is not None
        state = link.cf.predicted(self.model, link.common)
        return state.scaled(scale) if scale != 1.0 else state

    # ------------------------------------------------------------------ step 6: messages
    def close_round(self, peer: str) -> None:
        """Before a new round: an unacknowledged HS-CF message means the CFs may differ."""
        link = self.links[peer]
        if link.pending:
            self.degrade(peer, f"no acknowledgement for seq {sorted(link.pending)}")

    def prepare(self, belief: InfoGaussian, peer: str, stamp: float = 0.0) -> FusionMessage:
        link = self.links[peer]
        self.close_round(peer)
        seq = link.seq
        link.seq += 1
        if link.rule is MessageKind.HS_CF:
            assert link.cf is not None
            msg = prepare_cf_message(
                belief,
                link.cf,
                sender=self.robot,
                recipient=peer,
                seq=seq,
                epoch=self.epoch,
                stamp=stamp,
            )
            link.pending[seq] = msg
        else:
            msg = prepare_ci_message(
                belief,
                link.common,
                sender=self.robot,
                recipient=peer,
                seq=seq,
                epoch=self.epoch,
                stamp=stamp,
            )
        link.sent += 1
        return msg

    def receive(
        self, belief: InfoGaussian, message: FusionMessage
    ) -> tuple[InfoGaussian, Ack | None]:
        """Validate and fuse ``message``; returns the new belief and the ack to send.

        Raises a :class:`~estimation.fusion.messages.FusionError` for a message that must
        be rejected (``belief`` and every CF are then unchanged).
        """
        link = self.links.get(message.sender)
        if link is None:
            raise MessageRoutingError(f"{self.robot} has no link to {message.sender!r}")
        try:
            if message.kind is not link.rule:
                if message.kind is MessageKind.HS_CI and link.rule is MessageKind.HS_CF:
                    self.degrade(link.peer, "the neighbour switched to HS-CI")
                else:
                    raise MessageRoutingError(
                        f"link {self.robot}<->{link.peer} uses {link.rule.value}, "
                        f"got {message.kind.value}"
                    )
            if link.rule is MessageKind.HS_CF:
                assert link.cf is not None
                fused = fuse_cf_message(
                    belief, message, link.cf, receiver=self.robot, sender=link.peer
                )
                cf_update_on_receipt(link.cf, message)
                ack: Ack | None = Ack(self.robot, link.peer, message.seq, message.epoch)
            else:
                fused, _omega = fuse_ci_message(
                    belief, message, link.common, receiver=self.robot, sender=link.peer
                )
                ack = None
        except Exception:
            link.rejected += 1
            raise
        link.received += 1
        return fused, ack

    def acknowledged(self, ack: Ack) -> bool:
        """The neighbour fused our message ``ack.seq``: our CF copy absorbs it (§13)."""
        link = self.links.get(ack.sender)
        if link is None or ack.epoch != self.epoch:
            return False
        message = link.pending.pop(ack.seq, None)
        if message is None or link.cf is None or link.rule is not MessageKind.HS_CF:
            return False
        cf_update_on_ack(link.cf, message)
        return True

    # ------------------------------------------------------------------ failures
    def degrade(self, peer: str, reason: str) -> None:
        """Switch an HS-CF link to HS-CI for the rest of the epoch."""
        link = self.links[peer]
        if link.rule is MessageKind.HS_CF:
            link.rule = MessageKind.HS_CI
            link.cf = None
            link.pending.clear()
            link.degraded = reason

    def missed(self, peer: str, stamp: float) -> None:
        """The neighbour's message for the round at ``stamp`` did not arrive in time."""
        link = self.links[peer]
        if link.rule is MessageKind.HS_CF:
            self.degrade(peer, f"message for the round at {stamp:.3f} s missed")

    def peer_restarted(self, peer: str, epoch: int) -> None:
        """A new epoch of ``peer``: it lost what it had, so no CF copy can match it.

        The link degrades to HS-CI; the restarted robot's first HS-CF message is then
        rejected (routing error) and our HS-CI messages make it degrade too, so the two
        ends agree without any extra protocol and nothing is ever counted twice.
        """
        link = self.links[peer]
        link.peer_epoch = epoch
        self.degrade(peer, f"neighbour restarted (epoch {epoch})")
