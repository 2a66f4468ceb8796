"""Channel filters: the information two parties already share (ddf-math §4, §5.1).

One channel filter (CF) sits on each inter-robot link, over the link's common
targets, and one inside each robot between SLAM and tracking, over the pose set
(paper Fig. 2, the pink CF; eq. 5's denominator). Whatever crosses the channel is
first reduced by the CF (``new_information``: marginal minus CF), so that nothing
is counted twice, and the CF then absorbs what crossed (``absorb``).

Rules kept here (ddf-math §5.1, §13):
- a CF starts from the *shared prior* over its variables (a zero CF would count
  the prior twice);
- a CF is predicted with the same model the robots use, with u = 0 (the other
  party does not know a target's input);
- a CF is updated when the exchange is known to have happened (on acknowledgement
  for links), never speculatively at send time.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from estimation.gaussian import GaussianError, InfoGaussian
from estimation.models import ConstantVelocityModel, predict

#: Eigenvalues of marginal − CF within this fraction of the operands' scale of zero
#: are roundoff of the subtraction (see ``without_roundoff``).
ROUNDOFF_RTOL = 1e-9


def without_roundoff(delta: InfoGaussian, scale: float) -> InfoGaussian:
    """``delta`` with the cancellation noise of a subtraction of size ``scale`` removed.

    ``marginal − CF`` is positive semidefinite in exact arithmetic (the CF is
    information the marginal already holds), and it is often singular: detections
    inform a robot's poses only in some directions. Computed in floating point from
    operands whose eigenvalues reach ``scale`` (1e7-1e8 for lidar poses, condition
    numbers near 1e6), its zero eigenvalues come out as ±1e-8 to ±5e-4 (measured in
    field runs: about 2e-11 · scale), and a PSD check relative to the small result
    rejects it. Eigenvalues with |λ| <= ROUNDOFF_RTOL · scale are set to 0 and η's
    component along their eigenvectors is removed (η = Λx lies in Λ's range). This
    changes the receiver's information (which includes the operands) by at most
    1e-9 of its largest eigenvalue; larger negative eigenvalues are kept, so a
    genuinely indefinite result still fails the receiver's check.
    """
    lam = delta.information
    if lam.size == 0:
        return delta
    tol = ROUNDOFF_RTOL * scale
    try:  # every eigenvalue above the tolerance: nothing to clean
        np.linalg.cholesky(lam - tol * np.eye(lam.shape[0]))
        return delta
    except np.linalg.LinAlgError:
        pass
    w, v = np.linalg.eigh(lam)
    keep = np.abs(w) > tol
    vk = v[:, keep]
    lam_clean = (vk * w[keep]) @ vk.T
    eta_clean = vk @ (vk.T @ delta.information_vector)
    return InfoGaussian(delta.blocks, lam_clean, eta_clean)


def _scale(*gs: InfoGaussian) -> float:
    """Largest diagonal entry of the operands' information (an eigenvalue-size bound)."""
    return max((float(np.max(np.abs(np.diag(g.information)))) for g in gs if g.dim), default=0.0)


class ChannelFilter:
    """The common information over a fixed set of variables."""

    def __init__(self, prior: InfoGaussian) -> None:
        self._state = prior

    @classmethod
    def uninformed(cls, blocks: Sequence[tuple[str, int]]) -> ChannelFilter:
        """A CF that holds nothing yet (e.g. SLAM-tracking before any pose was sent)."""
        return cls(InfoGaussian.zeros(blocks))

    @property
    def state(self) -> InfoGaussian:
        return self._state

    @property
    def variables(self) -> tuple[str, ...]:
        return self._state.names

    def difference(self, marginal: InfoGaussian) -> InfoGaussian:
        """marginal − CF exactly as computed, roundoff included: for a party that adds it
        to its own belief and then replaces the CF by ``marginal`` (tracking's step 5),
        so that belief − CF stays exactly what it was."""
        self._require_same_variables(marginal)
        return marginal.reorder(self.variables).subtract(self._state)

    def new_information(self, marginal: InfoGaussian) -> InfoGaussian:
        """What ``marginal`` adds to the common information: marginal − CF (eq. 4/6),
        without the subtraction's roundoff (``without_roundoff``)."""
        return without_roundoff(self.difference(marginal), _scale(marginal, self._state))

    def absorb(self, delta: InfoGaussian) -> None:
        """Add information that has now been shared (CF ← CF + δ)."""
        self._require_same_variables(delta)
        self._state = self._state.add(delta)

    def replace(self, common: InfoGaussian) -> None:
        """Set the CF to a known common estimate (e.g. the fused common marginal)."""
        self._require_same_variables(common)
        self._state = common.reorder(self.variables)

    def add_variables(self, prior: InfoGaussian) -> None:
        """Start tracking new common variables with their shared prior."""
        self._state = self._state.add(prior)

    def remove_variables(self, names: Sequence[str]) -> None:
        """Stop tracking variables by marginalizing them out of the CF."""
        self._state = self._state.marginalize(names)

    def predict(self, model: ConstantVelocityModel, targets: Sequence[str]) -> None:
        """Predict the CF's targets one step with ``model`` and u = 0 (ddf-math §5.2 step 2)."""
        self._state = self.predicted(model, targets)

    def predicted(self, model: ConstantVelocityModel, targets: Sequence[str]) -> InfoGaussian:
        """What ``predict`` would make the CF (pure)."""
        state = self._state
        for target in targets:
            state = predict(state, target, model)
        return state

    def deflate(self, lam: float) -> None:
        """Scale the CF's information by λ with its robot (conservative filtering, §6 step 5)."""
        self._state = self._state.scaled(lam)

    def _require_same_variables(self, g: InfoGaussian) -> None:
        if sorted(g.names) != sorted(self.variables):
            raise GaussianError(
                f"channel filter holds {sorted(self.variables)}, got {sorted(g.names)}"
            )
