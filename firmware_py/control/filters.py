"""Small discrete filters with explicit state and no clock (the caller passes dt)."""

from __future__ import annotations

from typing import Any

from firmware_py.core import jit
from firmware_py.core.jit import compiled

# The pair's state in a flat container from an offset (FilteredDerivativePair._s, _o):
# tau s, the previous samples (a, b), the derivatives (a', b'), primed (1.0) or not.
D_TAU, D_PA, D_PB, D_DA, D_DB, D_PRIMED = range(6)
#: Floats of one pair's block.
D_SIZE = 6


@compiled("UniTuple(float64, 2)(float64[::1], int64, float64, float64, float64)")
def derivative_pair(s: Any, o: int, a: float, b: float, dt_s: float) -> tuple[float, float]:
    """:meth:`FilteredDerivativePair.update` on the block at ``o`` of ``s`` (the ``D_``
    positions): (a', b') for the new samples ``a``, ``b`` after ``dt_s`` s,
    d_k = (tau d_{k-1} + (u_k - u_{k-1})) / (tau + dt); compiled with numba when installed,
    the same function as Python on a list (:mod:`firmware_py.core.jit`)."""
    if s[o + D_PRIMED] == 0.0 or dt_s <= 0.0:
        s[o + D_PA], s[o + D_PB] = a, b
        s[o + D_PRIMED] = 1.0
        return s[o + D_DA], s[o + D_DB]
    tau = s[o + D_TAU]
    den = tau + dt_s
    da = s[o + D_DA] = (tau * s[o + D_DA] + (a - s[o + D_PA])) / den
    db = s[o + D_DB] = (tau * s[o + D_DB] + (b - s[o + D_PB])) / den
    s[o + D_PA], s[o + D_PB] = a, b
    return da, db


class FilteredDerivativePair:
    """Derivatives of two signals through the same first-order low-pass, s/(tau s + 1):
    the hot path's X_d' = (v_d', w_d') and the PD laws' error derivatives, in one call.

    Discrete form (backward Euler), per channel: d_k = (tau d_{k-1} + (u_k - u_{k-1})) /
    (tau + dt). With tau = 0 this is the plain backward difference. The first sample (and
    a sample with dt <= 0, a repeated time stamp) gives the previous value: 0 at start.
    The state is a ``D_SIZE`` block of a flat container (:func:`derivative_pair`).
    """

    __slots__ = ("tau_s", "_s", "_o")

    def __init__(self, tau_s: float) -> None:
        self.tau_s = float(tau_s)
        self._s: Any = jit.buffer_for(derivative_pair, D_SIZE)
        self._o = 0
        self.reset()

    def bind(self, s: Any, o: int) -> None:
        """Move the state into ``s`` (a container of the same kind) at offset ``o``."""
        s[o:o + D_SIZE] = self._s[self._o:self._o + D_SIZE]
        self._s, self._o = s, o

    def reset(self) -> None:
        s, o = self._s, self._o
        s[o + D_TAU] = self.tau_s
        for k in (D_PA, D_PB, D_DA, D_DB, D_PRIMED):
            s[o + k] = 0.0

    @property
    def values(self) -> tuple[float, float]:
        return float(self._s[self._o + D_DA]), float(self._s[self._o + D_DB])

    def update(self, a: float, b: float, dt_s: float) -> tuple[float, float]:
        """(a', b') for the new samples ``a``, ``b`` after ``dt_s`` s."""
        return derivative_pair(self._s, self._o, a, b, dt_s)
