"""Moving targets of the emulated world, paper eq. 8.

State ``t = [X, Xdot, Y, Ydot]``; every ``dt`` seconds of sim time

    t_{k+1} = F t_k + G u_k + w_k,   w_k ~ N(0, q I_4),

with F, G the constant-velocity matrices of eq. 8 and ``u_k`` the input (m/s^2 on
X and Y) the target's script holds at time ``k dt``. Between grid points the state
is propagated without noise (``F(tau) t_k + G(tau) u_k``), so ``state_at`` is
continuous in time yet the noisy steps sit on a fixed grid and do not depend on how
often the world is stepped. Each target draws from its own seeded generator.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np


def transition(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """F and G of paper eq. 8 for time step ``dt``."""
    F = np.array(
        [[1.0, dt, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, dt], [0.0, 0.0, 0.0, 1.0]]
    )
    G = np.array([[0.5 * dt * dt, 0.0], [dt, 0.0], [0.0, 0.5 * dt * dt], [0.0, dt]])
    return F, G


@dataclass(frozen=True)
class InputScript:
    """Piecewise-constant input: ``inputs[i]`` holds from ``times[i]`` on (zero before)."""

    times: tuple[float, ...] = ()
    inputs: tuple[tuple[float, float], ...] = ()

    def at(self, t: float) -> np.ndarray:
        i = bisect.bisect_right(self.times, t + 1e-9) - 1
        return np.zeros(2) if i < 0 else np.asarray(self.inputs[i], dtype=np.float64)


class Target:
    """One target stepped on the grid ``k * dt`` by eq. 8."""

    def __init__(
        self,
        initial: np.ndarray,
        script: InputScript,
        dt: float,
        process_noise: float,
        rng: np.random.Generator,
    ) -> None:
        self.dt = dt
        self.script = script
        self._F, self._G = transition(dt)
        self._q_std = float(np.sqrt(process_noise))
        self._rng = rng
        self._k = 0
        self._state = np.asarray(initial, dtype=np.float64).copy()

    @property
    def grid_time(self) -> float:
        return self._k * self.dt

    def advance_to(self, t: float) -> None:
        """Take every eq. 8 step whose end lies at or before ``t``."""
        while (self._k + 1) * self.dt <= t + 1e-9:
            u = self.script.at(self.grid_time)
            w = self._q_std * self._rng.standard_normal(4)
            self._state = self._F @ self._state + self._G @ u + w
            self._k += 1

    def state_at(self, t: float) -> np.ndarray:
        """State at ``t`` (>= the last grid point): noise-free propagation from it."""
        tau = max(0.0, t - self.grid_time)
        F, G = transition(tau)
        return F @ self._state + G @ self.script.at(self.grid_time)
