"""The pair filter of the hot path gives two single filters' numbers bit for bit."""

from __future__ import annotations

import math
import random

from firmware_py.control.filters import FilteredDerivative, FilteredDerivativePair


def test_the_pair_is_two_single_filters_bit_for_bit() -> None:
    g = random.Random(5)
    for tau in (0.0, 0.02, 1.0):
        pair, a, b = FilteredDerivativePair(tau), FilteredDerivative(tau), FilteredDerivative(tau)
        for k in range(500):
            u, w = math.sin(0.01 * k) + g.gauss(0, 0.1), g.uniform(-3, 3)
            dt = 0.0 if k % 97 == 5 else 1e-3 * g.uniform(0.5, 1.5)  # dt <= 0 holds
            assert pair.update(u, w, dt) == (a.update(u, dt), b.update(w, dt))
            if k == 250:
                pair.reset()
                a.reset()
                b.reset()
        assert pair.values == (a.value, b.value)
