"""Message validation (typed errors, state untouched) and byte accounting (check 14)."""

import dataclasses

import numpy as np
import pytest

from estimation.channel import ChannelFilter
from estimation.fusion import (
    FusionMessage,
    MalformedMessageError,
    MessageDimensionError,
    MessageKind,
    MessageNonFiniteError,
    MessageNotPsdError,
    MessageNotSymmetricError,
    MessageRoutingError,
    MessageVariableError,
    full_matrix_floats,
    fuse_cf_message,
    fuse_ci_message,
    prepare_cf_message,
    upper_triangle_floats,
)
from estimation.fusion.accounting import reduction
from estimation.gaussian import InfoGaussian
from estimation.scenarios.definitions import five_targets_chain, team, two_targets_two_robots


def setup():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    joint = InfoGaussian([("T1", 4), ("S1", 2)], a @ a.T + 6 * np.eye(6), rng.normal(size=6))
    cf = ChannelFilter(InfoGaussian([("T1", 4)], 0.01 * np.eye(4), np.zeros(4)))
    msg = prepare_cf_message(joint, cf, sender="r1", recipient="r0", seq=3)
    return joint, cf, msg


def corrupt(msg, **changes):
    return dataclasses.replace(msg, **changes)


@pytest.mark.parametrize(
    ("change", "error"),
    [
        ({"upper": np.zeros(3)}, MessageDimensionError),
        ({"vector": np.zeros(5)}, MessageDimensionError),
        ({"vector": np.array([0, np.nan, 0, 0.0])}, MessageNonFiniteError),
        ({"upper": np.full(10, np.inf)}, MessageNonFiniteError),
        ({"blocks": (("T10", 4),)}, MessageVariableError),
        ({"recipient": "r2"}, MessageRoutingError),
        ({"kind": MessageKind.HS_CI}, MessageRoutingError),
        ({"upper": -np.eye(4)[np.triu_indices(4)] * 1e3}, MessageNotPsdError),
    ],
)
def test_malformed_cf_messages_are_rejected_and_state_untouched(change, error) -> None:
    joint, cf, msg = setup()
    before_joint, before_cf = joint.information.copy(), cf.state.information.copy()
    before_eta, before_cf_eta = joint.information_vector.copy(), cf.state.information_vector.copy()
    with pytest.raises(error):
        fuse_cf_message(joint, corrupt(msg, **change), cf, receiver="r0")
    assert np.array_equal(joint.information, before_joint)
    assert np.array_equal(cf.state.information, before_cf)
    assert np.array_equal(joint.information_vector, before_eta)
    assert np.array_equal(cf.state.information_vector, before_cf_eta)
    assert issubclass(error, (MalformedMessageError, MessageRoutingError))


def test_hs_ci_message_must_be_psd() -> None:
    joint, _, _ = setup()
    bad = FusionMessage.from_gaussian(
        InfoGaussian([("T1", 4)], -np.eye(4), np.zeros(4)),
        sender="r1", recipient="r0", seq=0, epoch=0, kind=MessageKind.HS_CI)
    with pytest.raises(MessageNotPsdError):
        fuse_ci_message(joint, bad, ["T1"], receiver="r0")


def test_full_matrix_decoding_checks_symmetry() -> None:
    lam = np.eye(4)
    lam[0, 1] = 0.5
    with pytest.raises(MessageNotSymmetricError):
        FusionMessage.from_full_matrix(sender="a", recipient="b", seq=0, epoch=0,
                                       kind=MessageKind.HS_CF, blocks=[("T1", 4)],
                                       information=lam, vector=np.zeros(4))
    ok = FusionMessage.from_full_matrix(sender="a", recipient="b", seq=0, epoch=0,
                                        kind=MessageKind.HS_CF, blocks=[("T1", 4)],
                                        information=np.eye(4), vector=np.ones(4))
    assert np.array_equal(ok.information(), np.eye(4))


def test_check14_payload_counts() -> None:
    sc = five_targets_chain()
    n_team = sum(d for _, d in sc.team_blocks)
    assert n_team == 26
    assert upper_triangle_floats(4) == 14 and upper_triangle_floats(n_team) == 377
    assert full_matrix_floats(4) == 20 and full_matrix_floats(n_team) == 702
    assert reduction(14, 377) == pytest.approx(0.963, abs=5e-4)
    assert upper_triangle_floats(sum(d for _, d in two_targets_two_robots().team_blocks)) == 90
    big = team()
    n_big = sum(d for _, d in big.team_blocks)
    n_c = max(len(big.common(a, b)) * 4 for a, b in big.edges)
    assert reduction(upper_triangle_floats(n_c), upper_triangle_floats(n_big)) >= 0.995
