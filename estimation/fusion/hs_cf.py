"""Heterogeneous channel-filter fusion, HS-CF (ddf-math §5.1; paper eqs. 4 and 6).

The fused density at robot i is

    p_f^i(χ^i) ∝ p^i(χ_L^i | χ_C) · p^i(χ_C) p^j(χ_C) / p_c^{ij}(χ_C)          (eq. 4)

In information form with C = χ_C^{ij} and the link channel filter CF_ij = (Λ_ij, η_ij):

1. message i→j: m_ij = (Λ̄_C^i − Λ_ij, η̄_C^i − η_ij), Λ̄_C^i the Schur marginal
   (:func:`prepare_cf_message`);
2. receiver j: Λ_j ← Λ_j + E_C (Λ̄_C^i − Λ_ij) E_Cᵀ, and η likewise (:func:`fuse_cf_message`);
   only the C block changes, so p^j(χ_L | χ_C) is preserved;
3. channel filters absorb m_ij at **both** ends, but only once the exchange is known to
   have happened: the receiver when it fused (:func:`cf_update_on_receipt`), the sender
   on acknowledgement (:func:`cf_update_on_ack`), never at send time (ddf-math §13).
   After a two-way exchange both copies equal Λ̄_C^i + Λ̄_C^j − CF_old, the fused common
   marginal.

All functions take plain :class:`InfoGaussian` joints, so the tracking module, the
simulation harness and the testbed can call them. Messages of one round must be
prepared from the pre-fusion states (check 15).
"""

from __future__ import annotations

from collections.abc import Iterable

from estimation.channel import ChannelFilter
from estimation.fusion.messages import (
    FusionMessage,
    MessageKind,
    MessageRoutingError,
    MessageVariableError,
    require_fused_pd,
    require_psd,
)
from estimation.gaussian import InfoGaussian


def common_variables(mine: Iterable[str], theirs: Iterable[str]) -> tuple[str, ...]:
    """χ_C^{ij} = χ^i ∩ χ^j by exact name (never substring), in sorted order (§3)."""
    return tuple(sorted(set(mine) & set(theirs)))


def prepare_cf_message(
    joint: InfoGaussian,
    cf: ChannelFilter,
    *,
    sender: str,
    recipient: str,
    seq: int,
    epoch: int = 0,
    stamp: float = 0.0,
) -> FusionMessage:
    """m_ij = Schur marginal of ``joint`` over the CF's variables minus the CF (§5.1 step 1)."""
    delta = cf.new_information(joint.marginal(list(cf.variables)))
    return FusionMessage.from_gaussian(
        delta,
        sender=sender,
        recipient=recipient,
        seq=seq,
        epoch=epoch,
        kind=MessageKind.HS_CF,
        stamp=stamp,
    )


def validate_cf_message(
    message: FusionMessage, cf: ChannelFilter, *, receiver: str, sender: str | None = None
) -> InfoGaussian:
    """Validate an HS-CF message against the receiver's CF copy; return it as a factor.

    m_ij may be indefinite; CF_ji + m_ij (the sender's common marginal as the receiver
    can reconstruct it) must be PSD.
    """
    if message.kind is not MessageKind.HS_CF:
        raise MessageRoutingError(f"expected an HS-CF message, got {message.kind}")
    message.validate(recipient=receiver, sender=sender, variables=dict(cf.state.blocks))
    delta = message.to_gaussian().reorder(list(cf.variables))
    require_psd(cf.state.add(delta).information, "sender marginal CF + m")
    return delta


def fuse_cf_message(
    joint: InfoGaussian,
    message: FusionMessage,
    cf: ChannelFilter,
    *,
    receiver: str,
    sender: str | None = None,
) -> InfoGaussian:
    """The receiver's new joint Λ_j + E_C m_ij E_Cᵀ (§5.1 step 3); ``joint`` is untouched.

    Raises a :class:`~estimation.fusion.messages.MalformedMessageError` subclass or
    :class:`MessageRoutingError` for a bad message and :class:`MessageNotPsdError` if the
    fused information would not be positive definite; nothing changes then.
    """
    delta = validate_cf_message(message, cf, receiver=receiver, sender=sender)
    for name, dim in delta.blocks:
        if name not in joint or joint.dim_of(name) != dim:
            raise MessageVariableError(f"receiver joint does not hold {name!r} with dim {dim}")
    fused = joint.add(delta)
    require_fused_pd(fused, "fused joint")
    return fused


def cf_update_on_receipt(cf: ChannelFilter, message: FusionMessage) -> None:
    """Receiver side: CF_ji ← CF_ji + m_ij after a successful fusion (§5.1 step 3)."""
    cf.absorb(message.to_gaussian().reorder(list(cf.variables)))


def cf_update_on_ack(cf: ChannelFilter, message: FusionMessage) -> None:
    """Sender side: CF_ij ← CF_ij + m_ij once the recipient acknowledged m_ij (§13)."""
    cf.absorb(message.to_gaussian().reorder(list(cf.variables)))
