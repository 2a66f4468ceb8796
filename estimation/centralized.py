"""The centralized estimator: the yardstick of every accuracy claim (DESIGN.md §4).

One information-form joint holds *every* robot's variables and receives *every*
robot's factors (priors, measurements, prediction factors), as if all data reached a
single computer. Its posterior p(χ | Z_k), Z_k = ∪_i Z_k^i (paper eq. 1), is what
each decentralized estimate is compared against (ddf-math §12): a robot's DDF
marginal over its own variables should equal the centralized marginal (exact modes)
or be conservative with respect to it (approximate modes).

The estimator is generic over named variable blocks, so the linear SLAM testbed can
use it as well (robots' variables carry robot-unique names, e.g. ``"r1/x@3"``).

Independence from the code under test: the centralized joint is kept in its own
mutable dense arrays and its prediction and marginalization are implemented here
with their own Cholesky/Schur code (batch prediction over all dynamic variables at
once, ddf-math §2), not through :meth:`InfoGaussian.marginal` or
:func:`estimation.models.predict`, which the fusion code uses. Input factors are
:class:`InfoGaussian` values (a shared, separately tested data type).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import scipy.linalg

from estimation.gaussian import (
    DimensionMismatchError,
    FloatArray,
    InfoGaussian,
    NotPositiveDefiniteError,
    UnknownVariableError,
)
from estimation.models import ConstantVelocityModel


class CentralizedEstimator:
    """A dense information-form joint over named blocks that only ever grows or predicts."""

    def __init__(self) -> None:
        self._slices: dict[str, slice] = {}
        self._order: list[str] = []
        self._lam: FloatArray = np.zeros((0, 0))
        self._eta: FloatArray = np.zeros(0)
        self.factor_count = 0

    # ------------------------------------------------------------------ variables
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._order)

    @property
    def dim(self) -> int:
        return int(self._eta.size)

    def __contains__(self, name: object) -> bool:
        return name in self._slices

    def _grow(self, name: str, dim: int) -> None:
        n = self.dim
        lam = np.zeros((n + dim, n + dim))
        lam[:n, :n] = self._lam
        eta = np.zeros(n + dim)
        eta[:n] = self._eta
        self._lam, self._eta = lam, eta
        self._slices[name] = slice(n, n + dim)
        self._order.append(name)

    def _index(self, names: Sequence[str]) -> np.ndarray:
        try:
            parts = [np.arange(self._slices[n].start, self._slices[n].stop) for n in names]
        except KeyError as exc:
            raise UnknownVariableError(f"centralized joint does not hold {exc.args[0]!r}") from None
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)

    # ------------------------------------------------------------------ data
    def add_factor(self, factor: InfoGaussian) -> None:
        """Multiply a factor (prior, measurement, CF-free data) into the joint: Λ += EΛ'Eᵀ."""
        for name, dim in factor.blocks:
            if name not in self._slices:
                self._grow(name, dim)
            elif self._slices[name].stop - self._slices[name].start != dim:
                raise DimensionMismatchError(f"variable {name!r} already has another dimension")
        idx = self._index(factor.names)
        self._lam[np.ix_(idx, idx)] += factor.information
        self._eta[idx] += factor.information_vector
        self.factor_count += 1

    def predict(
        self,
        variables: Sequence[str],
        model: ConstantVelocityModel,
        *,
        keep_past_as: Mapping[str, str] | None = None,
    ) -> None:
        """Predict ``variables`` one step with ``model`` (u = 0), all at once.

        Filtering (``keep_past_as`` is None): with d the stacked dynamic states,
        o the others, A = Λ_dd + FᵀQ⁻¹F and B = [Λ_od; −Q⁻¹F],

            Λ' = blkdiag(Λ_oo, Q⁻¹) − B A⁻¹ Bᵀ,   η' = [η_o; 0] − B A⁻¹ η_d

        (the prediction factor of ddf-math §2 followed by a Schur complement over the
        past). Augmented (``keep_past_as`` maps each variable to its past name): the
        past states are kept under the new names and nothing is marginalized.
        """
        variables = list(variables)
        if not variables:
            return
        d = self._index(variables)
        m = d.size
        # block-diagonal F and Q⁻¹ over the stacked states (Kronecker form, one 4×4 inverse)
        eye = np.eye(len(variables))
        F: FloatArray = np.kron(eye, model.F).astype(np.float64)
        Qi: FloatArray = np.kron(eye, np.linalg.inv(model.Q)).astype(np.float64)
        if keep_past_as is not None:
            self._predict_augmented(variables, keep_past_as, F, Qi)
            return
        o = np.setdiff1d(np.arange(self.dim), d)
        A = self._lam[np.ix_(d, d)] + F.T @ Qi @ F
        B = np.vstack([self._lam[np.ix_(o, d)], -Qi @ F])
        try:
            chol = scipy.linalg.cho_factor(A)
        except np.linalg.LinAlgError as exc:
            raise NotPositiveDefiniteError("prediction: Λ_dd + FᵀQ⁻¹F is not PD") from exc
        sol = scipy.linalg.cho_solve(chol, np.column_stack([B.T, self._eta[d]]))
        top = scipy.linalg.block_diag(self._lam[np.ix_(o, o)], Qi)
        lam = top - B @ sol[:, :-1]
        eta = np.concatenate([self._eta[o], np.zeros(m)]) - B @ sol[:, -1]
        new = np.concatenate([o, d])  # positions of the reduced joint's rows in the old layout
        self._lam = np.empty_like(self._lam)
        self._eta = np.empty_like(self._eta)
        self._lam[np.ix_(new, new)] = 0.5 * (lam + lam.T)
        self._eta[new] = eta

    def _predict_augmented(
        self, variables: list[str], past: Mapping[str, str], F: FloatArray, Qi: FloatArray
    ) -> None:
        for v in variables:
            if past[v] in self._slices:
                raise DimensionMismatchError(f"past name {past[v]!r} already in use")
        old = self._index(variables)
        # the current values move to the past names; fresh slots take the new states
        for v in variables:
            self._slices[past[v]] = self._slices.pop(v)
            self._order[self._order.index(v)] = past[v]
        for v in variables:
            self._grow(v, self._slices[past[v]].stop - self._slices[past[v]].start)
        new = self._index(variables)
        self._lam[np.ix_(old, old)] += F.T @ Qi @ F
        self._lam[np.ix_(old, new)] -= F.T @ Qi
        self._lam[np.ix_(new, old)] -= Qi @ F
        self._lam[np.ix_(new, new)] += Qi

    # ------------------------------------------------------------------ results
    def joint(self) -> InfoGaussian:
        blocks = [(n, self._slices[n].stop - self._slices[n].start) for n in self._order]
        return InfoGaussian(blocks, self._lam, self._eta)

    def moments(self, names: Sequence[str]) -> tuple[FloatArray, FloatArray]:
        """Mean and covariance of the marginal over ``names`` (in that order)."""
        try:
            chol = scipy.linalg.cho_factor(self._lam)
        except np.linalg.LinAlgError as exc:
            raise NotPositiveDefiniteError("centralized joint is not positive definite") from exc
        idx = self._index(names)
        rhs = np.zeros((self.dim, idx.size))
        rhs[idx, np.arange(idx.size)] = 1.0
        cols = scipy.linalg.cho_solve(chol, np.column_stack([rhs, self._eta]))
        cov = cols[idx, :-1]
        return cols[idx, -1], 0.5 * (cov + cov.T)

    def component_moments(
        self, component: Sequence[str], names: Sequence[str]
    ) -> tuple[FloatArray, FloatArray]:
        """Mean and covariance of ``names`` from the block of an independent ``component``.

        ``component`` (which holds ``names``) must share no information with the other
        variables (e.g. one Monte Carlo replica of a replicated scenario); then its
        marginal is its own block and costs a factorisation of that block only.
        Raises :class:`UnknownVariableError` for unknown names and ``ValueError`` if the
        component is coupled to the rest.
        """
        comp = self._index(component)
        rest = np.setdiff1d(np.arange(self.dim), comp)
        if rest.size and np.any(self._lam[np.ix_(comp, rest)] != 0.0):
            raise ValueError("component shares information with other variables")
        try:
            chol = scipy.linalg.cho_factor(self._lam[np.ix_(comp, comp)])
        except np.linalg.LinAlgError as exc:
            raise NotPositiveDefiniteError("component block is not positive definite") from exc
        position = {int(g): i for i, g in enumerate(comp)}
        local = np.array([position[int(g)] for g in self._index(names)], dtype=np.intp)
        rhs = np.zeros((comp.size, local.size))
        rhs[local, np.arange(local.size)] = 1.0
        cols = scipy.linalg.cho_solve(chol, np.column_stack([rhs, self._eta[comp]]))
        cov = cols[local, :-1]
        return cols[local, -1], 0.5 * (cov + cov.T)

    def marginal(self, names: Sequence[str]) -> InfoGaussian:
        """The centralized marginal over ``names`` in information form (inverse covariance)."""
        mean, cov = self.moments(names)
        blocks = [(n, self._slices[n].stop - self._slices[n].start) for n in names]
        return InfoGaussian.from_moments(blocks, mean, cov)
