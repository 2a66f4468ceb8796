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

from estimation.gaussian import GaussianError, InfoGaussian
from estimation.models import ConstantVelocityModel, predict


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

    def new_information(self, marginal: InfoGaussian) -> InfoGaussian:
        """What ``marginal`` adds to the common information: marginal − CF (eq. 4/6)."""
        self._require_same_variables(marginal)
        return marginal.reorder(self.variables).subtract(self._state)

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
        state = self._state
        for target in targets:
            state = predict(state, target, model)
        self._state = state

    def deflate(self, lam: float) -> None:
        """Scale the CF's information by λ with its robot (conservative filtering, §6 step 5)."""
        self._state = self._state.scaled(lam)

    def _require_same_variables(self, g: InfoGaussian) -> None:
        if sorted(g.names) != sorted(self.variables):
            raise GaussianError(
                f"channel filter holds {sorted(self.variables)}, got {sorted(g.names)}"
            )
