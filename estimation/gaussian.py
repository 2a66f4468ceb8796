"""Information-form Gaussians over named variable blocks.

The canonical form is

    p(x) ∝ exp(-1/2 xᵀ Λ x + ηᵀ x),   Λ = P⁻¹,  η = Λ μ          (ddf-math.md §2)

Every fusion rule of the paper (eq. 4 and its tracking version eq. 6) is a sum or
difference of such factors followed by marginalization, so this one type carries
all of ``estimation``. Variables are named blocks (``"T1"`` is a 4-D target state,
``"x@1500000000"`` a 2-D robot position); names are compared exactly, never by
substring (``"T1"`` is not ``"T10"``), and every result is independent of the order
in which variables were added.

Instances are immutable: each operation returns a new ``InfoGaussian``, so a rejected
update can never leave a half-modified estimate behind.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import numpy.typing as npt
import scipy.linalg

FloatArray = npt.NDArray[np.float64]

#: Relative tolerance for symmetry checks of supplied matrices.
SYMMETRY_RTOL = 1e-9
#: Relative tolerance (to the largest eigenvalue) for PSD checks.
PSD_RTOL = 1e-10


class GaussianError(ValueError):
    """Base class of every error raised for malformed Gaussians or requests."""


class UnknownVariableError(GaussianError):
    """A variable name that the Gaussian does not hold."""


class DimensionMismatchError(GaussianError):
    """Array shapes that do not match the declared variable blocks."""


class NonFiniteError(GaussianError):
    """NaN or infinite entries."""


class NotSymmetricError(GaussianError):
    """An information (or covariance) matrix that is not symmetric."""


class NotPositiveDefiniteError(GaussianError):
    """An indefinite matrix where a positive (semi)definite one is required."""


Block = tuple[str, int]


def _symmetrize(a: FloatArray) -> FloatArray:
    return 0.5 * (a + a.T)


def _check_finite(a: FloatArray, what: str) -> None:
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{what} has non-finite entries")


def _check_symmetric(a: FloatArray, what: str) -> None:
    if not a.size:
        return
    scale = max(1.0, float(np.max(np.abs(a))))
    # same test as np.allclose(a, a.T, rtol=0, atol=...) without its per-call overhead
    if not float(np.max(np.abs(a - a.T))) <= SYMMETRY_RTOL * scale:
        raise NotSymmetricError(
            f"{what} is not symmetric (max |A - Aᵀ| = {np.max(np.abs(a - a.T)):.3e})"
        )


def min_eigenvalue(a: FloatArray) -> float:
    """Smallest eigenvalue of a symmetric matrix (``inf`` for an empty one)."""
    return float(np.linalg.eigvalsh(a).min()) if a.size else float("inf")


class InfoGaussian:
    """A Gaussian (or a Gaussian factor) in information form over named blocks.

    A factor need not be normalisable: channel-filter differences such as
    ``marginal - CF`` (ddf-math.md §5.1) are symmetric but may be indefinite.
    Use :meth:`require_psd` / :meth:`require_pd` where a proper density is needed.
    """

    __slots__ = ("_blocks", "_eta", "_lam", "_slices")

    def __init__(
        self,
        blocks: Sequence[Block],
        information: npt.ArrayLike,
        information_vector: npt.ArrayLike,
    ) -> None:
        names = [name for name, _ in blocks]
        if len(set(names)) != len(names):
            raise GaussianError(f"duplicate variable names in {names}")
        slices: dict[str, slice] = {}
        offset = 0
        for name, dim in blocks:
            if not isinstance(name, str) or not name:
                raise GaussianError(f"variable names must be non-empty strings, got {name!r}")
            if int(dim) <= 0:
                raise DimensionMismatchError(f"variable {name!r} has non-positive dimension {dim}")
            slices[name] = slice(offset, offset + int(dim))
            offset += int(dim)
        lam = np.array(information, dtype=np.float64, copy=True)
        eta = np.array(information_vector, dtype=np.float64, copy=True).reshape(-1)
        if lam.shape != (offset, offset):
            raise DimensionMismatchError(
                f"information has shape {lam.shape}, variables {names} need ({offset}, {offset})"
            )
        if eta.shape != (offset,):
            raise DimensionMismatchError(
                f"information vector has shape {eta.shape}, variables {names} need ({offset},)"
            )
        _check_finite(lam, "information matrix")
        _check_finite(eta, "information vector")
        _check_symmetric(lam, "information matrix")
        lam = _symmetrize(lam)
        lam.setflags(write=False)
        eta.setflags(write=False)
        self._blocks: tuple[Block, ...] = tuple((n, int(d)) for n, d in blocks)
        self._slices = slices
        self._lam: FloatArray = lam
        self._eta: FloatArray = eta

    # ------------------------------------------------------------------ construction
    @classmethod
    def zeros(cls, blocks: Sequence[Block]) -> InfoGaussian:
        """The uninformative factor (Λ = 0, η = 0) over ``blocks``."""
        n = sum(d for _, d in blocks)
        return cls(blocks, np.zeros((n, n)), np.zeros(n))

    @classmethod
    def from_moments(
        cls, blocks: Sequence[Block], mean: npt.ArrayLike, covariance: npt.ArrayLike
    ) -> InfoGaussian:
        """Λ = P⁻¹, η = P⁻¹ μ from a mean and a symmetric positive definite covariance."""
        mu = np.asarray(mean, dtype=np.float64).reshape(-1)
        cov = np.asarray(covariance, dtype=np.float64)
        n = sum(d for _, d in blocks)
        if cov.shape != (n, n) or mu.shape != (n,):
            raise DimensionMismatchError(
                f"mean {mu.shape} / covariance {cov.shape} do not match dimension {n}"
            )
        _check_finite(cov, "covariance")
        _check_finite(mu, "mean")
        _check_symmetric(cov, "covariance")
        try:
            factor = scipy.linalg.cho_factor(_symmetrize(cov))
        except np.linalg.LinAlgError as exc:
            raise NotPositiveDefiniteError("covariance is not positive definite") from exc
        lam = scipy.linalg.cho_solve(factor, np.eye(n))
        return cls(blocks, _symmetrize(lam), lam @ mu)

    # ------------------------------------------------------------------ accessors
    @property
    def blocks(self) -> tuple[Block, ...]:
        return self._blocks

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self._blocks)

    @property
    def dim(self) -> int:
        return int(self._lam.shape[0])

    @property
    def information(self) -> FloatArray:
        """Λ (read-only view)."""
        return self._lam

    @property
    def information_vector(self) -> FloatArray:
        """η (read-only view)."""
        return self._eta

    def __contains__(self, name: object) -> bool:
        return name in self._slices

    def dim_of(self, name: str) -> int:
        s = self._slice(name)
        return s.stop - s.start

    def _slice(self, name: str) -> slice:
        try:
            return self._slices[name]
        except KeyError:
            raise UnknownVariableError(
                f"unknown variable {name!r}; this Gaussian holds {list(self.names)}"
            ) from None

    def indices(self, names: Iterable[str]) -> npt.NDArray[np.intp]:
        """Flat indices of ``names`` in the given order."""
        parts = [np.arange(self._slice(n).start, self._slice(n).stop) for n in names]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)

    def blocks_of(self, names: Iterable[str]) -> list[Block]:
        return [(n, self.dim_of(n)) for n in names]

    def information_block(
        self, rows: Sequence[str], cols: Sequence[str] | None = None
    ) -> FloatArray:
        """Λ restricted to ``rows`` × ``cols`` (a copy)."""
        r = self.indices(rows)
        c = r if cols is None else self.indices(cols)
        return self._lam[np.ix_(r, c)].copy()

    def vector_block(self, names: Sequence[str]) -> FloatArray:
        return self._eta[self.indices(names)].copy()

    def __repr__(self) -> str:
        return f"InfoGaussian({', '.join(f'{n}:{d}' for n, d in self._blocks)})"

    # ------------------------------------------------------------------ moments
    def mean(self) -> FloatArray:
        """μ = Λ⁻¹ η (requires Λ positive definite)."""
        return self._solve(self._eta)

    def covariance(self) -> FloatArray:
        """P = Λ⁻¹ (requires Λ positive definite)."""
        return _symmetrize(self._solve(np.eye(self.dim)))

    def to_moments(self) -> tuple[FloatArray, FloatArray]:
        return self.mean(), self.covariance()

    def mean_of(self, name: str) -> FloatArray:
        return self.mean()[self._slice(name)]

    def _solve(self, rhs: FloatArray) -> FloatArray:
        try:
            factor = scipy.linalg.cho_factor(self._lam)
        except np.linalg.LinAlgError as exc:
            raise NotPositiveDefiniteError(
                f"information over {list(self.names)} is not positive definite"
            ) from exc
        return np.asarray(scipy.linalg.cho_solve(factor, rhs))

    # ------------------------------------------------------------------ checks
    def require_psd(self, what: str = "information") -> InfoGaussian:
        """Raise :class:`NotPositiveDefiniteError` unless Λ ⪰ 0 (to a relative tolerance)."""
        if self.dim:
            eig = np.linalg.eigvalsh(self._lam)
            if eig.min() < -PSD_RTOL * max(1.0, float(np.abs(eig).max())):
                raise NotPositiveDefiniteError(
                    f"{what} over {list(self.names)} is indefinite (min eigenvalue {eig.min():.3e})"
                )
        return self

    def require_pd(self, what: str = "information") -> InfoGaussian:
        """Raise :class:`NotPositiveDefiniteError` unless Λ ≻ 0."""
        try:
            scipy.linalg.cho_factor(self._lam)
        except np.linalg.LinAlgError as exc:
            raise NotPositiveDefiniteError(
                f"{what} over {list(self.names)} is not positive definite"
            ) from exc
        return self

    # ------------------------------------------------------------------ structure
    def reorder(self, names: Sequence[str]) -> InfoGaussian:
        """The same Gaussian with its blocks in ``names`` order (must name every variable)."""
        if sorted(names) != sorted(self.names):
            raise UnknownVariableError(
                f"reorder needs exactly {sorted(self.names)}, got {list(names)}"
            )
        idx = self.indices(names)
        return InfoGaussian(self.blocks_of(names), self._lam[np.ix_(idx, idx)], self._eta[idx])

    def rename(self, mapping: Mapping[str, str]) -> InfoGaussian:
        """Rename variables (names not in ``mapping`` are kept)."""
        for old in mapping:
            self._slice(old)
        blocks = [(mapping.get(n, n), d) for n, d in self._blocks]
        return InfoGaussian(blocks, self._lam, self._eta)

    def extended(self, blocks: Sequence[Block]) -> InfoGaussian:
        """Append new variables with zero information (known ones must match in dimension)."""
        new: list[Block] = []
        for name, dim in blocks:
            if name in self._slices:
                if self.dim_of(name) != dim:
                    raise DimensionMismatchError(
                        f"variable {name!r} has dimension {self.dim_of(name)}, not {dim}"
                    )
            elif all(name != n for n, _ in new):
                new.append((name, int(dim)))
        if not new:
            return self
        extra = sum(d for _, d in new)
        n = self.dim + extra
        lam = np.zeros((n, n))
        lam[: self.dim, : self.dim] = self._lam
        eta = np.zeros(n)
        eta[: self.dim] = self._eta
        return InfoGaussian(list(self._blocks) + new, lam, eta)

    # ------------------------------------------------------------------ algebra
    def add(self, factor: InfoGaussian) -> InfoGaussian:
        """Product of densities: embed ``factor`` by zero padding and add (ddf-math §2).

        Variables of ``factor`` that are new are appended, in ``factor``'s order.
        """
        joint = self.extended(factor.blocks)
        idx = joint.indices(factor.names)
        lam = joint._lam.copy()
        eta = joint._eta.copy()
        lam[np.ix_(idx, idx)] += factor._lam
        eta[idx] += factor._eta
        return InfoGaussian(joint.blocks, lam, eta)

    def subtract(self, factor: InfoGaussian) -> InfoGaussian:
        """Division of densities: subtract ``factor``, whose variables must all be held."""
        for name, dim in factor.blocks:
            if self.dim_of(name) != dim:
                raise DimensionMismatchError(
                    f"variable {name!r} has dimension {self.dim_of(name)}, not {dim}"
                )
        return self.add(factor.scaled(-1.0))

    def scaled(self, factor: float) -> InfoGaussian:
        """(cΛ, cη): information deflation by c (conservative filtering, ddf-math §6)."""
        if not np.isfinite(factor):
            raise NonFiniteError(f"scale factor {factor} is not finite")
        return InfoGaussian(self._blocks, factor * self._lam, factor * self._eta)

    def marginal(self, keep: Sequence[str]) -> InfoGaussian:
        """Marginal over ``keep`` (in that order) by the Schur complement (ddf-math §2):

        Λ̄_a = Λ_aa − Λ_ab Λ_bb⁻¹ Λ_ba,    η̄_a = η_a − Λ_ab Λ_bb⁻¹ η_b
        """
        keep = list(keep)
        if len(set(keep)) != len(keep):
            raise GaussianError(f"duplicate names in {keep}")
        a = self.indices(keep)
        drop = [n for n in self.names if n not in set(keep)]
        if not drop:
            return self.reorder(keep) if keep != list(self.names) else self
        b = self.indices(drop)
        lam_aa = self._lam[np.ix_(a, a)]
        lam_ab = self._lam[np.ix_(a, b)]
        lam_bb = self._lam[np.ix_(b, b)]
        try:
            factor = scipy.linalg.cho_factor(lam_bb)
        except np.linalg.LinAlgError as exc:
            raise NotPositiveDefiniteError(
                f"cannot marginalize {drop}: their information is not positive definite"
            ) from exc
        rhs = np.column_stack([lam_ab.T, self._eta[b]])
        sol = scipy.linalg.cho_solve(factor, rhs)
        lam = lam_aa - lam_ab @ sol[:, :-1]
        eta = self._eta[a] - lam_ab @ sol[:, -1]
        return InfoGaussian(self.blocks_of(keep), _symmetrize(lam), eta)

    def marginalize(self, remove: Iterable[str]) -> InfoGaussian:
        """Remove ``remove`` by marginalization; the rest keeps its order."""
        gone = set(remove)
        for n in gone:
            self._slice(n)
        return self.marginal([n for n in self.names if n not in gone])

    def condition(self, values: Mapping[str, npt.ArrayLike]) -> InfoGaussian:
        """Condition on known values x_b: Λ_a|b = Λ_aa, η_a|b = η_a − Λ_ab x_b."""
        fixed = list(values)
        keep = [n for n in self.names if n not in set(fixed)]
        xb = (
            np.concatenate([np.asarray(values[n], dtype=np.float64).reshape(-1) for n in fixed])
            if fixed
            else np.zeros(0)
        )
        b = self.indices(fixed)
        if xb.shape != b.shape:
            raise DimensionMismatchError(
                f"conditioning values have {xb.size} entries, need {b.size}"
            )
        _check_finite(xb, "conditioning values")
        a = self.indices(keep)
        lam = self._lam[np.ix_(a, a)]
        eta = self._eta[a] - self._lam[np.ix_(a, b)] @ xb
        return InfoGaussian(self.blocks_of(keep), lam, eta)

    def max_abs_difference(self, other: InfoGaussian) -> float:
        """max |ΔΛ|, |Δη| after aligning ``other``'s variables to this order."""
        if sorted(other.names) != sorted(self.names):
            raise UnknownVariableError(f"variables differ: {self.names} vs {other.names}")
        o = other.reorder(self.names)
        lam, eta = np.abs(self._lam - o._lam), np.abs(self._eta - o._eta)
        return float(max(np.max(lam, initial=0.0), np.max(eta, initial=0.0)))
