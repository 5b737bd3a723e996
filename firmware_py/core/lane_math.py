"""exp and tanh over lanes of robots, written so that LLVM vectorises them (AVX2).

A lane kernel keeps one float64 per robot in arrays of L = 16..32 elements (SoA) and runs
each stage as a loop over the lanes, which LLVM turns into packed ``ymm`` operations. A
``math.exp`` or ``math.tanh`` in such a loop is a scalar libm call (numba has no SVML
here) and stops the vectorisation of the whole loop: 6 exp per robot cost the same in
lanes as robot by robot, about 7 ns each. :func:`exp_lanes` and :func:`tanh_lanes`
compute them with multiplications, additions, selects (``a if c else b``, if-converted
by LLVM) and integer shifts only, in loops over the lanes without calls or branches.

Both take ``(inp, out, m, work)``: ``out[i] = f(inp[i])`` for ``i < m`` (``out[m:]`` is
not touched), ``work`` an int64 array of at least ``m`` elements supplied by the caller
(nothing is allocated per call; it is also viewed as float64). ``inp`` and ``out`` may be
the same array (then LLVM's run-time alias check sends the loops to their scalar
version: correct, slower). Compiled with ``numba.njit(fastmath={'contract'},
inline='always')`` like :mod:`firmware_py.sim.batch_jit`'s stages: fused
multiply-add allowed, nothing else of fastmath (NaN, inf, signed zeros keep their IEEE
meaning). Without numba they are the same Python functions: correct and slow.

**exp** (Cody-Waite reduction, a Taylor polynomial and a power of two built in integers):

    k = round(z / ln2)                       (adding and subtracting 1.5 * 2^52)
    r = (z - k ln2_hi) - k ln2_lo            ln2_hi has 21 trailing zero bits, so
                                             z - k ln2_hi is exact; the rounding error
                                             of the subtraction of k ln2_lo is kept
                                             (fast-two-sum) and added to the result
    exp(r) = 1 + r + r^2 Q(r),  Q(r) = sum_{n=2..13} r^(n-2)/n!     |r| <= ln2/2 + eps

(Q by Estrin's scheme: Horner's chain made the loop latency-bound); the truncation is
below 6e-18 relative (0.05 ulp). 1 + r is split exactly into hi + lo (fast-two-sum) and
exp(r) = hi + ((lo + err) + r^2 Q), so the only full rounding is the last one. Then
``exp(z) = exp(r) * 2^k``, with 2^(k+a) made by writing ``k + a + 1023 + 2^52`` into
``work`` as a float, shifting its bits left by 52 (the low 12 bits become the exponent
field) and reading it back as a float; ``a = 60`` for k < -1000 and ``a = -2`` for
k > 1000 keeps that power normal, and ``exp(r) * 2^-a`` (exact) is multiplied by it in
one rounding, so results in the subnormal range are rounded once from the 53-bit
``exp(r)`` (an error of at most 1/2 ulp of the subnormal plus 2^-53 relative).
z is clamped to [-746, 710] first: below -745.1332 the result rounds to +0.0, from
709.7828 on it overflows to inf.

Guaranteed (tested, ``tests/unit/test_lane_math.py``): for every finite z the result is
within 1 ulp of ``math.exp`` (glibc's, itself within about 0.51 ulp). Measured over 2.5
million points spread over [-745.13, 709.78] (uniform, log-uniform magnitudes of both
signs, near 0, near multiples of ln2/2, the subnormal range, the ends): 2,471,173
(98.8%) equal to ``math.exp``, 28,839 1 ulp apart, none 2; the largest error against a
long-double exp is 0.69 ulp (glibc's 0.51). exp(-inf) = 0.0, exp(+inf) = inf,
exp(NaN) = NaN, exp(z) = inf for z > 709.7828 and 0.0 for z < -745.1332 (as
``math.exp``, without its OverflowError).

**tanh**: with a = |x|,

    a < 0.55:   tanh x = x + x u P(u),  u = x^2, P of degree 10, fitted to
                (tanh x - x)/x^3 on [0, 0.55^2] (Chebyshev fit refined against a
                60-digit decimal tanh; 0.05 ulp before rounding); odd in x, so it keeps
                the sign (x = +-0.0 is selected as is: -0.0 + +0.0 would be +0.0)
    a >= 0.55:  E = exp(-2a) (the exp above, clamped at -2a = -64),
                tanh a = 1 - 2E/(1 + E) <= 1, then the sign of x

both computed for every lane and one selected (the division is ``np.divide``: ``/``
would add numba's ZeroDivisionError branch, which stops the vectorisation). Guaranteed:
within 2 ulp of ``math.tanh`` everywhere, tanh(+-inf) = +-1, tanh(NaN) = NaN,
tanh(+-0.0) = +-0.0, |tanh x| <= 1, the sign of x. Measured over 2.2 million points
(uniform on [-25, 25], log-uniform magnitudes from 1e-300 to 30, [0.5, 0.6] around the
switch): 2,035,419 (92.5%) equal to ``math.tanh``, 156,067 1 ulp apart, 8,514 2 ulp
(all near the switch, where glibc's tanh itself is up to 2.1 ulp off); against a
long-double tanh the largest error is 1.41 ulp (glibc's 2.12).

**Speed** (:func:`bench`, ``python -m firmware_py.core.lane_math``: a compiled loop of
``math.exp`` / ``math.tanh`` against these, same process, alternating rounds, best of 5;
ns per element, AMD EPYC (znver3, AVX2 + FMA, 3.2 GHz), numba 0.68)::

    L        math.exp  exp_lanes          math.tanh  tanh_lanes
    16       4.9       3.0  (1.6x)        14.7       4.0  (3.7x)
    32       4.9       2.55 (1.9x)        15.1       3.65 (4.1x)
    1024     4.85      2.38 (2.0x)        14.6       3.4  (4.3x)

Every loop is vectorised (``<4 x double>`` / ``<4 x i64>`` loops, ``vfmadd...pd ymm``,
``vpsllq ymm``, tanh's ``vdivpd ymm``; no call left). exp is bound by the two FMA pipes
(about 21 multiplications or FMAs per 4 lanes in the first loop, which alone takes about
1.5 ns per element) and, at L = 16, by the fixed cost of three loops (the run-time alias
checks and remainders, about 0.5 ns per element); a minimax polynomial instead of the
Taylor one would save two or three FMAs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from firmware_py.core import jit

try:  # the optional extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is missing
    numba = None

__all__ = ["exp_lanes", "tanh_lanes", "bench"]


def _jit(**kw: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """numba.njit with ``kw`` and ``fastmath={'contract'}`` only (fused multiply-add), as
    :mod:`firmware_py.sim.batch_jit`; the plain function where numba is missing."""
    def wrap(f: Callable[..., Any]) -> Callable[..., Any]:
        if numba is None:
            return f
        return numba.njit(cache=jit.CACHE, fastmath={"contract"}, **kw)(f)
    return wrap


#: 1/ln2 and ln2 split in a head with 21 trailing zero bits and a tail (fdlibm's)
_INV_LN2 = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
#: 1.5 * 2^52: x + _ROUND - _ROUND is x rounded to an integer (|x| < 2^51)
_ROUND = 6755399441055744.0
#: 2^52: the bits of n + 2^52 (0 <= n < 2^52 an integer) are those of 2^52 plus n
_TWO52 = 4503599627370496.0
#: 1/n! for n = 2..13 (Q of the module doc)
_E2, _E3, _E4, _E5 = 1.0 / 2.0, 1.0 / 6.0, 1.0 / 24.0, 1.0 / 120.0
_E6, _E7, _E8 = 1.0 / 720.0, 1.0 / 5040.0, 1.0 / 40320.0
_E9, _E10, _E11 = 1.0 / 362880.0, 1.0 / 3628800.0, 1.0 / 39916800.0
_E12, _E13 = 1.0 / 479001600.0, 1.0 / 6227020800.0
#: exp's argument is clamped to [_Z_MIN, _Z_MAX] (the results there are 0.0 and inf)
_Z_MIN, _Z_MAX = -746.0, 710.0
#: k beyond these uses 2^(k + 60) * 2^-60 and 2^(k - 2) * 2^2 (keeps 2^(k + a) normal)
_K_LOW, _K_HIGH = -1000.0, 1000.0
#: tanh: the polynomial below this |x|, 1 - 2E/(1 + E) from it on
_TANH_SMALL = 0.55
#: tanh: -2|x| clamped here (tanh is 1.0 to the last bit from |x| = 19.1 on)
_TANH_ZMIN = -64.0
#: P(u) = (tanh x - x)/x^3 ~ sum _T[i] u^i on [0, 0.55^2] (module doc)
_T0 = -0.3333333333333333
_T1 = 0.13333333333332728
_T2 = -0.05396825396744951
_T3 = 0.0218694884943202
_T4 = -0.008863234411806288
_T5 = 0.0035921105508989835
_T6 = -0.0014556631208771447
_T7 = 0.0005889420415795445
_T8 = -0.00023465154066026225
_T9 = 8.51392291261716e-05
_T10 = -2.061999156936858e-05


@_jit(inline="always")
def _round_k(zc: float) -> float:
    """round(zc / ln2) as a float (zc finite or NaN, |zc| < 2^50)."""
    return (zc * _INV_LN2 + _ROUND) - _ROUND


@_jit(inline="always")
def _exp_reduced(zc: float, kf: float) -> tuple[float, float]:
    """exp(zc - kf ln2) = hi + lo (hi = fl(1 + r), |lo| < 0.1) for |zc - kf ln2| <= ln2/2
    (+ a little); hi + lo rounded is within about 0.6 ulp."""
    rh = zc - kf * _LN2_HI  # exact
    rl = kf * _LN2_LO
    r = rh - rl
    err = (rh - r) - rl  # fast-two-sum: (rh - rl) - r (exact where |rh| >= |rl|, and
    #                      negligible where not: there |r| < 3e-7)
    # Q(r) by Estrin's scheme (short dependency chains: the loop is latency-bound else)
    r2 = r * r
    r4 = r2 * r2
    b0 = (_E2 + r * _E3) + r2 * (_E4 + r * _E5)
    b1 = (_E6 + r * _E7) + r2 * (_E8 + r * _E9)
    b2 = (_E10 + r * _E11) + r2 * (_E12 + r * _E13)
    q = (b0 + r4 * b1) + (r4 * r4) * b2
    # 1 + r + r^2 Q + err: 1 + r as hi + yl (fast-two-sum, |r| < 1), the rest summed
    hi = 1.0 + r
    yl = (1.0 - hi) + r
    return hi, (yl + err) + r2 * q


@_jit(inline="always")
def exp_lanes(z: np.ndarray, out: np.ndarray, m: int, work: np.ndarray) -> None:
    """out[i] = exp(z[i]) for i < m, within 1 ulp of math.exp (module doc); ``work`` an
    int64 array of at least ``m`` elements (overwritten)."""
    fw = work.view(np.float64)
    for i in range(m):
        zz = z[i]
        zc = _Z_MAX if zz > _Z_MAX else zz  # NaN stays NaN
        zc = _Z_MIN if zc < _Z_MIN else zc
        kf = _round_k(zc)
        hi, lo = _exp_reduced(zc, kf)
        low = kf < _K_LOW
        high = kf > _K_HIGH
        adj = 60.0 if low else (-2.0 if high else 0.0)
        corr = 8.673617379884035e-19 if low else (4.0 if high else 1.0)  # 2^-adj
        out[i] = hi * corr + lo * corr  # = (hi + lo) 2^-adj: the products are exact
        fw[i] = ((kf + adj) + 1023.0) + _TWO52
    for i in range(m):
        work[i] = work[i] << 52  # k + a + 1023 into the exponent field: 2^(k + a)
    for i in range(m):
        out[i] = out[i] * fw[i]


@_jit(inline="always")
def tanh_lanes(x: np.ndarray, out: np.ndarray, m: int, work: np.ndarray) -> None:
    """out[i] = tanh(x[i]) for i < m, within 2 ulp of math.tanh (module doc); ``work`` an
    int64 array of at least ``m`` elements (overwritten)."""
    fw = work.view(np.float64)
    for i in range(m):
        zc = -2.0 * abs(x[i])
        zc = _TANH_ZMIN if zc < _TANH_ZMIN else zc  # NaN stays NaN
        kf = _round_k(zc)
        hi, lo = _exp_reduced(zc, kf)
        out[i] = hi + lo
        fw[i] = (kf + 1023.0) + _TWO52
    for i in range(m):
        work[i] = work[i] << 52
    for i in range(m):
        xx = x[i]
        e = out[i] * fw[i]  # exp(-2|x|)
        big = 1.0 - np.divide(2.0 * e, 1.0 + e)  # no ZeroDivisionError branch
        big = -big if xx < 0.0 else big
        u = xx * xx
        p = _T9 + u * _T10
        p = _T8 + u * p
        p = _T7 + u * p
        p = _T6 + u * p
        p = _T5 + u * p
        p = _T4 + u * p
        p = _T3 + u * p
        p = _T2 + u * p
        p = _T1 + u * p
        p = _T0 + u * p
        small = xx + xx * (u * p)
        small = xx if xx == 0.0 else small  # -0.0 + +0.0 would be +0.0
        out[i] = small if abs(xx) < _TANH_SMALL else big


# ------------------------------------------------------------------------------------------
# Benchmark (not a test)
# ------------------------------------------------------------------------------------------
def _bench_kernels() -> dict[str, Callable[..., float]]:
    """The timed loops: ``reps`` passes over ``z[:m]``, each kind in its own kernel."""
    assert numba is not None

    @numba.njit(fastmath={"contract"})
    def libm_exp(z: np.ndarray, out: np.ndarray, m: int, work: np.ndarray,
                 reps: int) -> float:
        acc = 0.0
        for _ in range(reps):
            for i in range(m):
                out[i] = math.exp(z[i])
            acc += out[m - 1]
        return acc

    @numba.njit(fastmath={"contract"})
    def lanes_exp(z: np.ndarray, out: np.ndarray, m: int, work: np.ndarray,
                  reps: int) -> float:
        acc = 0.0
        for _ in range(reps):
            exp_lanes(z, out, m, work)
            acc += out[m - 1]
        return acc

    @numba.njit(fastmath={"contract"})
    def libm_tanh(z: np.ndarray, out: np.ndarray, m: int, work: np.ndarray,
                  reps: int) -> float:
        acc = 0.0
        for _ in range(reps):
            for i in range(m):
                out[i] = math.tanh(z[i])
            acc += out[m - 1]
        return acc

    @numba.njit(fastmath={"contract"})
    def lanes_tanh(z: np.ndarray, out: np.ndarray, m: int, work: np.ndarray,
                   reps: int) -> float:
        acc = 0.0
        for _ in range(reps):
            tanh_lanes(z, out, m, work)
            acc += out[m - 1]
        return acc

    return {"math.exp": libm_exp, "exp_lanes": lanes_exp,
            "math.tanh": libm_tanh, "tanh_lanes": lanes_tanh}


def bench(sizes: tuple[int, ...] = (16, 32, 1024), rounds: int = 5,
          elements: int = 4_000_000) -> dict[tuple[str, int], float]:
    """Print and return the best ns per element of each kernel and size over ``rounds``
    alternating rounds (each timing about ``elements`` evaluations). Arguments: exp of
    uniform z in [-20, 0] (the RBF units' exp(-q/2)), tanh of uniform x in [-3, 3].

    Figures: the module doc.
    """
    if numba is None:
        raise RuntimeError("bench needs numba")
    kernels = _bench_kernels()
    rng = np.random.default_rng(1)
    # arrays of exactly m elements per size, as a lane kernel has them
    arrays = {m: (rng.uniform(-20.0, 0.0, m), rng.uniform(-3.0, 3.0, m), np.zeros(m),
                  np.zeros(m, dtype=np.int64)) for m in sizes}
    for f in kernels.values():  # compile
        ze, _, out, work = arrays[sizes[0]]
        f(ze, out, sizes[0], work, 1)
    best: dict[tuple[str, int], float] = {}
    for _ in range(rounds):
        for m in sizes:
            ze, zt, out, work = arrays[m]
            reps = max(1, elements // m)
            for name, f in kernels.items():
                z = ze if "exp" in name else zt
                t0 = time.perf_counter()
                f(z, out, m, work, reps)
                ns = (time.perf_counter() - t0) * 1e9 / (reps * m)
                key = (name, m)
                best[key] = min(best.get(key, math.inf), ns)
    for m in sizes:
        e0, e1 = best[("math.exp", m)], best[("exp_lanes", m)]
        t0, t1 = best[("math.tanh", m)], best[("tanh_lanes", m)]
        print(f"L={m:5d}  math.exp {e0:6.2f}  exp_lanes {e1:6.2f} ns/el ({e0 / e1:4.1f}x)   "
              f"math.tanh {t0:6.2f}  tanh_lanes {t1:6.2f} ns/el ({t0 / t1:4.1f}x)")
    return best


if __name__ == "__main__":
    bench()
