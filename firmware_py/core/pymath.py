"""CPython's own ``math.hypot`` for the compiled kernels, to the last bit.

numba's ``math.hypot`` calls the C library's hypot, which differs from CPython's in the
last bit now and then (about one pair in a thousand); the reference speed
v_r = |(x_r', y_r')| feeds Kanayama's law, so a kernel that forms it must round as the
interpreter does. :func:`cpython_hypot` is CPython 3.11's algorithm (``vector_norm`` of
Modules/mathmodule.c for two coordinates): scale by a power of two, square exactly
(Dekker's product, from a Veltkamp split), sum with the lost parts kept, one square root
and one differential correction; subnormal inputs divide by the larger instead.
``tests/unit/test_jit_kernels.py`` compares it with ``math.hypot`` over millions of pairs.

:data:`hypot_kernel` is what a kernel calls: the port compiled when numba is on
(:mod:`firmware_py.core.jit`), ``math.hypot`` itself when kernels run as Python (the same
numbers, at the interpreter's speed).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from firmware_py.core import jit
from firmware_py.core.jit import compiled

__all__ = ["cpython_hypot", "hypot_kernel"]

_SPLIT = 134217729.0  # 2^27 + 1, Veltkamp's constant
_DBL_MIN = 2.2250738585072014e-308


def cpython_hypot(x: float, y: float) -> float:
    """sqrt(x^2 + y^2) rounded as CPython 3.11's ``math.hypot(x, y)`` rounds it (see the
    module doc): inf if either is infinite, else nan if either is nan."""
    x, y = abs(x), abs(y)
    if math.isinf(x) or math.isinf(y):
        return math.inf
    if math.isnan(x) or math.isnan(y):
        return math.nan
    mx = x if x > y else y
    if mx == 0.0:
        return mx
    e = math.frexp(mx)[1]
    if e < -1023:  # subnormal: 2^-e would overflow; CPython divides by the larger
        csum, frac = 1.0, 0.0
        for v in (x, y):
            v = v / mx
            v = v * v
            old = csum
            csum += v
            frac += (old - csum) + v
        return mx * math.sqrt(csum - 1.0 + frac)
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x, y):
        v = v * scale  # lossless
        p = v * v  # v^2 = p + err exactly (Dekker)
        t = v * _SPLIT
        hi = t - (t - v)
        lo = v - hi
        err = ((hi * hi - p) + 2.0 * hi * lo) + lo * lo
        s = csum + p  # csum + p = s + ((csum - s) + p) exactly (|csum| >= |p|)
        frac2 += (csum - s) + p
        csum = s
        frac1 += err
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    nh = -h
    p = nh * h
    t = nh * _SPLIT
    ah = t - (t - nh)
    al = nh - ah
    t = h * _SPLIT
    bh = t - (t - h)
    bl = h - bh
    err = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    s = csum + p
    frac2 += (csum - s) + p
    csum = s
    frac1 += err
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h / scale


#: ``math.hypot`` for kernels: :func:`cpython_hypot` compiled, or ``math.hypot`` itself
#: without numba (see the module doc).
hypot_kernel: Callable[[float, float], float] = (
    compiled(cpython_hypot) if jit.ENABLED else math.hypot)
