"""Small discrete filters with explicit state and no clock (the caller passes dt)."""

from __future__ import annotations

from typing import Any

from firmware_py.control.layout import D_DA, D_DB, D_END, D_PA, D_PB, D_PRIMED, D_TAU
from firmware_py.core import jit
from firmware_py.core.jit import compiled, equation


@equation
def filtered_derivative(u: float, u_prev: float, d_prev: float, tau_s: float, den: float
                        ) -> float:
    """One step of the filtered derivative s/(tau s + 1), backward Euler:
    d_k = (tau d_{k-1} + (u_k - u_{k-1})) / (tau + dt), with den = tau + dt (s)."""
    return (tau_s * d_prev + (u - u_prev)) / den


@compiled
def derivative_pair(s: Any, a: float, b: float, dt_s: float) -> tuple[float, float]:
    """:meth:`FilteredDerivativePair.update` on the pair's block of ``s`` (the ``D_``
    positions of :mod:`~firmware_py.control.layout`): (a', b') for the new samples ``a``,
    ``b`` after ``dt_s`` s, each :func:`filtered_derivative`; compiled with numba when
    installed, the same function as Python on a list (:mod:`firmware_py.core.jit`)."""
    if s[D_PRIMED] == 0.0 or dt_s <= 0.0:
        s[D_PA], s[D_PB] = a, b
        s[D_PRIMED] = 1.0
        return s[D_DA], s[D_DB]
    tau = s[D_TAU]
    den = tau + dt_s
    da = s[D_DA] = filtered_derivative(a, s[D_PA], s[D_DA], tau, den)
    db = s[D_DB] = filtered_derivative(b, s[D_PB], s[D_DB], tau, den)
    s[D_PA], s[D_PB] = a, b
    return da, db


class FilteredDerivativePair:
    """Derivatives of two signals through the same first-order low-pass, s/(tau s + 1):
    the hot path's X_d' = (v_d', w_d') and the PD laws' error derivatives, in one call.

    Discrete form (backward Euler), per channel: d_k = (tau d_{k-1} + (u_k - u_{k-1})) /
    (tau + dt). With tau = 0 this is the plain backward difference. The first sample (and
    a sample with dt <= 0, a repeated time stamp) gives the previous value: 0 at start.
    The state is the ``D_`` block of a flat container (:func:`derivative_pair`).
    """

    __slots__ = ("tau_s", "state")

    def __init__(self, tau_s: float) -> None:
        self.tau_s = float(tau_s)
        #: The flat container that holds the pair's block: a caller on a hot path may run
        #: :func:`derivative_pair` on it itself (one call less than :meth:`update`).
        self.state: Any = jit.buffer_for(derivative_pair, D_END)
        self.reset()

    def bind(self, s: Any) -> None:
        """Move the state into ``s``, a container of the same kind (at the same
        positions): the control stack's."""
        s[D_TAU:D_END] = self.state[D_TAU:D_END]
        self.state = s

    def reset(self) -> None:
        s = self.state
        s[D_TAU] = self.tau_s
        for k in (D_PA, D_PB, D_DA, D_DB, D_PRIMED):
            s[k] = 0.0

    @property
    def values(self) -> tuple[float, float]:
        return float(self.state[D_DA]), float(self.state[D_DB])

    def update(self, a: float, b: float, dt_s: float) -> tuple[float, float]:
        """(a', b') for the new samples ``a``, ``b`` after ``dt_s`` s."""
        return derivative_pair(self.state, a, b, dt_s)
