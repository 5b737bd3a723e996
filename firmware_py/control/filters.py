"""Small discrete filters with explicit state and no clock (the caller passes dt)."""

from __future__ import annotations


class FilteredDerivativePair:
    """Derivatives of two signals through the same first-order low-pass, s/(tau s + 1):
    the hot path's X_d' = (v_d', w_d') and the PD laws' error derivatives, in one call.

    Discrete form (backward Euler), per channel: d_k = (tau d_{k-1} + (u_k - u_{k-1})) /
    (tau + dt). With tau = 0 this is the plain backward difference. The first sample (and
    a sample with dt <= 0, a repeated time stamp) gives the previous value: 0 at start.
    """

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
