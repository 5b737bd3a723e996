"""One classical RK4 step with the input held over the step, for the tests' ideal plants."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def rk4_held(f: Callable[[float, float, np.ndarray], np.ndarray], x: np.ndarray,
             u: np.ndarray, dt: float) -> np.ndarray:
    """x after ``dt`` s of x' = f(x[0], x[1], u) with ``u`` held (a zero-order hold, as
    the control loop applies a torque over one period)."""
    k1 = f(x[0], x[1], u)
    y = x + 0.5 * dt * k1
    k2 = f(y[0], y[1], u)
    y = x + 0.5 * dt * k2
    k3 = f(y[0], y[1], u)
    y = x + dt * k3
    k4 = f(y[0], y[1], u)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
