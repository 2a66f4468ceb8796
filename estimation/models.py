"""Motion and measurement models of the paper, as information-form factors.

- Target constant-velocity model, paper eq. 8: state t = [X, Ẋ, Y, Ẏ],
  t_{k+1} = F t_k + G u_k + w_k, w_k ~ N(0, Q), Q = 0.08 I by default. The control
  input u is unknown to the tracker (and to every channel filter), so trackers
  predict with u = 0 and the unknown input is absorbed by Q.
- Relative position measurement, paper eq. 9: y = [X_r − X_t, Y_r − Y_t] + v,
  v ~ N(0, R), in the world-aligned frame (robot minus target).
- Linear measurements z = Σ H_b x_b + v of any blocks (GPS-like fixes, odometry,
  landmark observations in the linear testbed).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from estimation.gaussian import (
    DimensionMismatchError,
    FloatArray,
    InfoGaussian,
    NotPositiveDefiniteError,
)

TARGET_DIM = 4
POSITION_DIM = 2

#: Selects the position (X, Y) from a target state [X, Ẋ, Y, Ẏ].
TARGET_POSITION = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def _inverse_pd(matrix: FloatArray, what: str) -> FloatArray:
    try:
        chol = np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError as exc:
        raise NotPositiveDefiniteError(f"{what} must be positive definite") from exc
    inv_chol = np.linalg.inv(chol)
    inv = inv_chol.T @ inv_chol
    return np.asarray(0.5 * (inv + inv.T))


@dataclass(frozen=True)
class ConstantVelocityModel:
    """Paper eq. 8 with time step ``dt`` and process noise ``Q = q I₄``."""

    dt: float = 0.1
    q: float = 0.08
    F: FloatArray = field(init=False, repr=False)
    G: FloatArray = field(init=False, repr=False)
    Q: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (self.dt > 0 and self.q > 0):
            raise ValueError(f"dt={self.dt} and q={self.q} must be positive")
        dt = self.dt
        F = np.array([[1, dt, 0, 0], [0, 1, 0, 0], [0, 0, 1, dt], [0, 0, 0, 1]], dtype=float)
        G = np.array([[dt**2 / 2, 0], [dt, 0], [0, dt**2 / 2], [0, dt]], dtype=float)
        object.__setattr__(self, "F", F)
        object.__setattr__(self, "G", G)
        object.__setattr__(self, "Q", self.q * np.eye(TARGET_DIM))

    def prediction_factor(
        self, previous: str, current: str, u: npt.ArrayLike | None = None
    ) -> InfoGaussian:
        """The factor over [t_k; t_{k+1}] of ddf-math §2:

        Λ_f = [[FᵀQ⁻¹F, −FᵀQ⁻¹], [−Q⁻¹F, Q⁻¹]],   η_f = [−FᵀQ⁻¹Gu; Q⁻¹Gu]
        """
        Qi = _inverse_pd(self.Q, "Q")
        F = self.F
        lam = np.block([[F.T @ Qi @ F, -F.T @ Qi], [-Qi @ F, Qi]])
        gu = self.G @ np.zeros(2) if u is None else self.G @ np.asarray(u, dtype=float)
        eta = np.concatenate([-F.T @ Qi @ gu, Qi @ gu])
        return InfoGaussian([(previous, TARGET_DIM), (current, TARGET_DIM)], lam, eta)


def predict(
    g: InfoGaussian,
    variable: str,
    model: ConstantVelocityModel,
    *,
    keep_past_as: str | None = None,
    u: npt.ArrayLike | None = None,
) -> InfoGaussian:
    """Predict ``variable`` one step in information form and keep its name.

    The prediction factor is added over (past, current); then the past state is
    either marginalized (filtering, ``filterPastState``; ddf-math §2) or kept under
    the name ``keep_past_as`` (augmented state / smoothing, ddf-math §5.3). Other
    variables are untouched except for the fill-in that marginalization creates.
    """
    scratch = f"{variable}\x00next"
    joint = g.add(model.prediction_factor(variable, scratch, u))
    if keep_past_as is None:
        joint = joint.marginalize([variable])
        return joint.rename({scratch: variable})
    return joint.rename({variable: keep_past_as, scratch: variable})


def linear_measurement_factor(
    blocks: Sequence[tuple[str, FloatArray]], z: npt.ArrayLike, R: npt.ArrayLike
) -> InfoGaussian:
    """Factor of z = Σ_b H_b x_b + v, v ~ N(0, R):  Λ = HᵀR⁻¹H, η = HᵀR⁻¹z (ddf-math §2)."""
    zv = np.asarray(z, dtype=float).reshape(-1)
    Rm = np.asarray(R, dtype=float)
    if Rm.shape != (zv.size, zv.size):
        raise DimensionMismatchError(f"R has shape {Rm.shape}, z has {zv.size} entries")
    H = np.hstack([np.asarray(h, dtype=float) for _, h in blocks])
    if H.shape[0] != zv.size:
        raise DimensionMismatchError(f"H has {H.shape[0]} rows, z has {zv.size} entries")
    Ri = _inverse_pd(Rm, "measurement covariance R")
    return InfoGaussian(
        [(name, np.asarray(h).shape[1]) for name, h in blocks], H.T @ Ri @ H, H.T @ Ri @ zv
    )


def relative_position_factor(
    robot: str, target: str, z: npt.ArrayLike, R: npt.ArrayLike
) -> InfoGaussian:
    """Paper eq. 9: y = x_robot − H_t t + v with H_t selecting (X, Y) of the target."""
    return linear_measurement_factor(
        [(robot, np.eye(POSITION_DIM)), (target, -TARGET_POSITION)], z, R
    )


def position_fix_factor(variable: str, z: npt.ArrayLike, R: npt.ArrayLike) -> InfoGaussian:
    """A direct (GPS-like) fix of a planar position variable: z = x + v."""
    return linear_measurement_factor([(variable, np.eye(POSITION_DIM))], z, R)


def target_position_factor(
    target: str, bias: str, z: npt.ArrayLike, R: npt.ArrayLike
) -> InfoGaussian:
    """The fgDDF hardware scenarios' target measurement z = [X + s_E, Y + s_N] (ddf-math §9)."""
    return linear_measurement_factor(
        [(target, TARGET_POSITION), (bias, np.eye(POSITION_DIM))], z, R
    )
