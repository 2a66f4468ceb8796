"""``PoseFactorLedger``: each pose factor once; a sliding window forgets the old ones."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.slam.pose_factors import DuplicatePoseFactorError, PoseFactorLedger
from estimation.types import PoseFactor


def factor(*stamps: float, scale: float = 1.0, factor_id: str | None = None) -> PoseFactor:
    n = 2 * len(stamps)
    meta = {} if factor_id is None else {"factor_id": factor_id}
    return PoseFactor(tuple(stamps), scale * np.eye(n), np.zeros(n), meta)


def test_a_factor_is_refused_by_object_id_and_content() -> None:
    ledger = PoseFactorLedger(by_content=True)
    first = factor(1.0, 2.0, factor_id="a")
    ledger.check_new(first)
    ledger.record(first)
    for again in (first, factor(1.0, 2.0), factor(3.0, factor_id="a")):
        with pytest.raises(DuplicatePoseFactorError):
            ledger.check_new(again)
    ledger.check_new(factor(1.0, 2.0, scale=2.0))  # other content, no id: new


def test_forget_before_drops_the_factors_wholly_before_the_stamp() -> None:
    ledger = PoseFactorLedger(by_content=True)
    old, straddling, new = factor(1.0, 2.0, factor_id="a"), factor(2.5, 4.0), factor(5.0)
    for f in (old, straddling, new):
        ledger.record(f)
    ledger.forget_before(3.0)
    assert len(ledger) == 2
    ledger.check_new(factor(1.0, 2.0, factor_id="a"))  # forgotten: its id and content too
    with pytest.raises(DuplicatePoseFactorError):
        ledger.check_new(factor(2.5, 4.0))  # it reaches into the window: still known
