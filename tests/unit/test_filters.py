"""The pair filter is two independent channels of d_k = (tau d_{k-1} + (u_k - u_{k-1})) /
(tau + dt), bit for bit: checked against that recursion written out here."""

from __future__ import annotations

import math
import random

from firmware_py.control.filters import FilteredDerivativePair


def _reference(samples: list[tuple[float, float]], tau: float) -> list[float]:
    """One channel: the equation, with the first sample (and dt <= 0) holding the value."""
    out, prev, d, primed = [], 0.0, 0.0, False
    for u, dt in samples:
        if not primed or dt <= 0.0:
            prev, primed = u, True
        else:
            d = (tau * d + (u - prev)) / (tau + dt)
            prev = u
        out.append(d)
    return out


def test_the_pair_is_two_independent_channels_bit_for_bit() -> None:
    g = random.Random(5)
    for tau in (0.0, 0.02, 1.0):
        a_in, b_in, got = [], [], []
        pair = FilteredDerivativePair(tau)
        for k in range(500):
            u, w = math.sin(0.01 * k) + g.gauss(0, 0.1), g.uniform(-3, 3)
            dt = 0.0 if k % 97 == 5 else 1e-3 * g.uniform(0.5, 1.5)  # dt <= 0 holds
            a_in.append((u, dt))
            b_in.append((w, dt))
            got.append(pair.update(u, w, dt))
        assert [a for a, _ in got] == _reference(a_in, tau)
        assert [b for _, b in got] == _reference(b_in, tau)
        assert pair.values == got[-1]
