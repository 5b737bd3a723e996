"""Small discrete filters with explicit state and no clock (the caller passes dt)."""

from __future__ import annotations


class FilteredDerivative:
    """Derivative of a signal through a first-order low-pass, s/(tau s + 1).

    Discrete form (backward Euler): d_k = (tau d_{k-1} + (u_k - u_{k-1})) / (tau + dt).
    With tau = 0 this is the plain backward difference. The first sample gives 0.
    """

    __slots__ = ("tau_s", "_prev", "_d", "_primed")

    def __init__(self, tau_s: float) -> None:
        self.tau_s = tau_s
        self._prev = 0.0
        self._d = 0.0
        self._primed = False

    def reset(self) -> None:
        self._prev = 0.0
        self._d = 0.0
        self._primed = False

    @property
    def value(self) -> float:
        return self._d

    def update(self, u: float, dt_s: float) -> float:
        if not self._primed or dt_s <= 0.0:
            self._prev = u
            self._primed = True
            return self._d
        self._d = (self.tau_s * self._d + (u - self._prev)) / (self.tau_s + dt_s)
        self._prev = u
        return self._d
