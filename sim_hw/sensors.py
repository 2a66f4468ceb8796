"""Noise models of emulated perception, paper eq. 9.

A robot at (X^i, Y^i) detecting target t at (X^t, Y^t) measures

    y = [X^i - X^t, Y^i - Y^t] + v,   v ~ N(0, R),

but only when the target lies within ``range_m`` of the robot (planar distance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RelativePositionNoise:
    """Eq. 9 detection model: covariance ``R`` (2x2, SPD) and a range limit."""

    R: np.ndarray
    range_m: float

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64)
        if R.shape != (2, 2) or not np.allclose(R, R.T) or np.linalg.eigvalsh(R).min() <= 0:
            raise ValueError(f"R must be a symmetric positive definite 2x2 matrix, got {R}")
        if self.range_m <= 0:
            raise ValueError(f"range_m must be positive, got {self.range_m}")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "_chol", np.linalg.cholesky(R))

    @classmethod
    def isotropic(cls, std_m: float, range_m: float) -> RelativePositionNoise:
        return cls(np.eye(2) * std_m**2, range_m)

    def measure(
        self,
        robot_xy: np.ndarray,
        targets: dict[str, np.ndarray],
        rng: np.random.Generator,
    ) -> list[tuple[str, np.ndarray]]:
        """Noisy relative positions of the targets (states [X, Xdot, Y, Ydot]) in range.

        Targets are taken in sorted id order so the noise draws are reproducible.
        """
        out = []
        chol: np.ndarray = self._chol  # type: ignore[attr-defined]
        for tid in sorted(targets):
            state = targets[tid]
            rel = np.asarray(robot_xy[:2], dtype=np.float64) - np.array([state[0], state[2]])
            if float(np.hypot(*rel)) > self.range_m:
                continue
            out.append((tid, rel + chol @ rng.standard_normal(2)))
        return out
