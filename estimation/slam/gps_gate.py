"""The GPS gate both SLAM engines apply, with re-acquisition.

A fix z with horizontal covariance R is compared with the graph's position marginal
(mean, P) at its stamp: d² = (z − mean)ᵀ (P + R)⁻¹ (z − mean) against the χ²₂ gate
(13.82 = 99.9 %). A gate protects the graph from a bad fix, but when the *graph* is
wrong and confident, every good fix is gated out and the error never comes back
(measured in a field run: 18 of 53 fixes gated out while a lidar robot drifted to
1.7 m). So after ``reacquire_after`` consecutive rejections the next fix is taken
with R scaled by d²/gate — its Mahalanobis distance then sits at the gate: a bounded
pull towards GPS rather than a jump — and the count starts over.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from estimation.gaussian import FloatArray


class GateOutcome(StrEnum):
    ACCEPTED = "accepted"
    REACQUIRED = "reacquired"
    REJECTED = "rejected"


class GpsGate:
    def __init__(self, chi2: float, reacquire_after: int) -> None:
        if not chi2 > 0 or reacquire_after < 1:
            raise ValueError(f"gate {chi2} must be > 0, reacquire_after {reacquire_after} >= 1")
        self.chi2 = chi2
        self.reacquire_after = reacquire_after
        self.rejections_in_row = 0

    def check(
        self, residual: FloatArray, P: FloatArray, R: FloatArray
    ) -> tuple[GateOutcome, FloatArray]:
        """The outcome for a fix and the covariance to add it with (R, or R scaled)."""
        d2 = float(residual @ np.linalg.solve(P + R, residual))
        if d2 <= self.chi2:
            self.rejections_in_row = 0
            return GateOutcome.ACCEPTED, R
        self.rejections_in_row += 1
        if self.rejections_in_row < self.reacquire_after:
            return GateOutcome.REJECTED, R
        self.rejections_in_row = 0
        return GateOutcome.REACQUIRED, R * (d2 / self.chi2)
