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


class FilteredDerivativePair:
    """Two :class:`FilteredDerivative` of the same ``tau_s`` updated in one call (the hot
    path's X_d' = (v_d', w_d') and the PD laws' error derivatives): the same equation,
    d_k = (tau d_{k-1} + (u_k - u_{k-1})) / (tau + dt), per channel, in the same order of
    operations, so results are bit for bit those of two single filters. The first sample
    (or dt <= 0) gives the previous value (0 at start)."""

    __slots__ = ("tau_s", "_pa", "_pb", "_da", "_db", "_primed")

    def __init__(self, tau_s: float) -> None:
        self.tau_s = float(tau_s)
        self.reset()

    def reset(self) -> None:
        self._pa = self._pb = self._da = self._db = 0.0
        self._primed = False

    @property
    def values(self) -> tuple[float, float]:
        return self._da, self._db

    def update(self, a: float, b: float, dt_s: float) -> tuple[float, float]:
        """(a', b') for the new samples ``a``, ``b`` after ``dt_s`` s."""
        if not self._primed or dt_s <= 0.0:
            self._pa, self._pb = a, b
            self._primed = True
            return self._da, self._db
        tau = self.tau_s
        den = tau + dt_s
        da = self._da = (tau * self._da + (a - self._pa)) / den
        db = self._db = (tau * self._db + (b - self._pb)) / den
        self._pa, self._pb = a, b
        return da, db
