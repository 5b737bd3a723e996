"""exp_lanes and tanh_lanes (firmware_py.core.lane_math) against math.exp and math.tanh.

Seeded samples over the whole ranges (uniform, log-uniform magnitudes, near 0, near the
multiples of ln2/2, the subnormal and overflow ends): exp within 1 ulp of math.exp, tanh
within 2 ulp of math.tanh; the special values; ``out[m:]`` untouched; the Python
functions (what runs without numba) give the same; a lane kernel calling them inline
compiles to vector loops.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from firmware_py.core import lane_math

LANES = 32


def _ulp_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Number of doubles between a and b (0 for equal, +0.0 and -0.0 one apart)."""
    def ordered(x: np.ndarray) -> np.ndarray:
        i = x.view(np.int64)
        return np.where(i < 0, np.int64(-2**63) - i, i)
    return np.abs(ordered(a) - ordered(b))


def _in_lanes(f, x: np.ndarray) -> np.ndarray:
    """f over x, LANES elements per call (the last call with m < LANES)."""
    out = np.empty_like(x)
    work = np.zeros(LANES, dtype=np.int64)
    zbuf, obuf = np.empty(LANES), np.empty(LANES)
    for s in range(0, x.size, LANES):
        m = min(LANES, x.size - s)
        zbuf[:m] = x[s:s + m]
        f(zbuf, obuf, m, work)
        out[s:s + m] = obuf[:m]
    return out


@pytest.fixture(scope="module")
def lanes_loop():
    """A compiled loop over chunks calling exp_lanes / tanh_lanes inline (fast)."""
    numba = pytest.importorskip("numba")

    @numba.njit(fastmath={"contract"})
    def run(which: int, x: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
        for s in range(0, x.size, LANES):
            m = min(LANES, x.size - s)
            if which == 0:
                lane_math.exp_lanes(x[s:s + m], out[s:s + m], m, work)
            else:
                lane_math.tanh_lanes(x[s:s + m], out[s:s + m], m, work)

    def call(which: int, x: np.ndarray) -> np.ndarray:
        out = np.empty_like(x)
        run(which, x, out, np.zeros(LANES, dtype=np.int64))
        return out
    return call


def _exp_sample(n: int) -> np.ndarray:
    rng = np.random.default_rng(20240611)
    k = rng.integers(-2150, 2048, n // 8)
    z = np.concatenate([
        rng.uniform(-745.1, 709.7, n // 4),
        -np.exp(rng.uniform(math.log(1e-300), math.log(745.1), n // 8)),
        np.exp(rng.uniform(math.log(1e-300), math.log(709.7), n // 8)),
        rng.uniform(-1e-6, 1e-6, n // 8),
        k * (math.log(2) / 2) * (1.0 + rng.uniform(-1e-12, 1e-12, k.size)),
        rng.uniform(-745.13, -708.0, n // 8),  # subnormal and near-subnormal results
        rng.uniform(700.0, 709.78, n // 8),
        [0.0, -0.0, 5e-324, -5e-324, 709.78, 709.782712893384, -745.1,
         -745.1332191019411, -745.1332191019412, -744.44, -708.39],
    ])
    return z[(z >= -745.134) & (z <= 709.782712893384)]


def _tanh_sample(n: int) -> np.ndarray:
    rng = np.random.default_rng(20240612)
    sign = rng.choice([-1.0, 1.0], n // 2)
    return np.concatenate([
        rng.uniform(-25.0, 25.0, n // 4),
        sign * np.exp(rng.uniform(math.log(1e-300), math.log(30.0), n // 2)),
        rng.uniform(0.5, 0.6, n // 8), -rng.uniform(0.5, 0.6, n // 8),  # the switch
        [5e-324, -5e-324, 0.55, -0.55, np.nextafter(0.55, 0.0), 19.0, 19.1, 20.0],
    ])


@pytest.mark.timeout(120)
def test_exp_within_one_ulp_of_math_exp(lanes_loop) -> None:
    z = _exp_sample(200_000)
    got = lanes_loop(0, z)
    ref = np.array([math.exp(v) for v in z])
    d = _ulp_distance(got, ref)
    assert d.max() <= 1, (z[d.argmax()], got[d.argmax()], ref[d.argmax()])
    assert (d == 0).mean() > 0.98  # nearly all equal to math.exp
    # the subnormal range and the underflow to +0.0 included
    sub = ref < 2.2250738585072014e-308
    assert sub.sum() > 10_000 and (ref[sub] == 0.0).any() and (got[sub] > 0.0).any()


@pytest.mark.timeout(120)
def test_tanh_within_two_ulp_of_math_tanh(lanes_loop) -> None:
    x = _tanh_sample(200_000)
    got = lanes_loop(1, x)
    ref = np.array([math.tanh(v) for v in x])
    d = _ulp_distance(got, ref)
    assert d.max() <= 2, (x[d.argmax()], got[d.argmax()], ref[d.argmax()])
    assert (d == 0).mean() > 0.8
    assert np.all(np.signbit(got) == np.signbit(x)) and np.all(np.abs(got) <= 1.0)


@pytest.mark.timeout(120)
def test_special_values() -> None:
    work = np.zeros(16, dtype=np.int64)
    z = np.array([-np.inf, np.inf, np.nan, 1e308, -1e308, 709.79, 710.0, 1e4, -745.2, -746.0,
                  -1e4, 0.0, -0.0, 1.0])
    out = np.empty_like(z)
    lane_math.exp_lanes(z, out, z.size, work)
    assert out[0] == 0.0 and out[1] == math.inf and math.isnan(out[2])
    assert out[3] == math.inf and out[4] == 0.0
    assert np.all(out[5:8] == math.inf) and np.all(out[8:11] == 0.0)
    assert out[11] == 1.0 and out[12] == 1.0 and out[13] == math.exp(1.0)
    assert not np.signbit(out[8:11]).any()

    x = np.array([-np.inf, np.inf, np.nan, 0.0, -0.0, 1e-310, -1e-310, 1e300, -1e300])
    out = np.empty_like(x)
    lane_math.tanh_lanes(x, out, x.size, work)
    assert out[0] == -1.0 and out[1] == 1.0 and math.isnan(out[2])
    assert out[3] == 0.0 and not np.signbit(out[3])
    assert out[4] == 0.0 and np.signbit(out[4])  # tanh(-0.0) = -0.0
    assert out[5] == 1e-310 and out[6] == -1e-310
    assert out[7] == 1.0 and out[8] == -1.0


@pytest.mark.timeout(120)
@pytest.mark.parametrize("f", [lane_math.exp_lanes, lane_math.tanh_lanes])
def test_only_the_first_m_lanes_are_written(f) -> None:
    x = np.linspace(-3.0, 0.5, 32)
    out = np.full(32, 7.25)
    work = np.zeros(32, dtype=np.int64)
    for m in (0, 1, 5, 17, 31):
        out[:] = 7.25
        f(x, out, m, work)
        assert np.all(out[m:] == 7.25)
        ref = [math.exp(v) if f is lane_math.exp_lanes else math.tanh(v) for v in x[:m]]
        assert np.all(_ulp_distance(out[:m], np.array(ref)) <= 2)


@pytest.mark.timeout(120)
def test_python_functions_without_numba_agree() -> None:
    """What runs where numba is missing: the same source as Python (``py_func`` where
    compiled; the function itself where not), on a few points."""
    z = np.array([-745.0, -700.0, -20.5, -1.0, -1e-9, 0.0, 0.3, 1.0, 100.0, 709.7, -np.inf,
                  np.inf, np.nan])
    x = np.array([-30.0, -0.6, -0.55, -0.2, -1e-5, -0.0, 0.0, 1e-300, 0.1, 0.549, 0.7, 3.0,
                  np.nan])
    work = np.zeros(z.size, dtype=np.int64)
    for f, arg, ref_f in ((lane_math.exp_lanes, z, math.exp),
                          (lane_math.tanh_lanes, x, math.tanh)):
        py = getattr(f, "py_func", f)
        got_py = np.empty_like(arg)
        got_jit = np.empty_like(arg)
        with np.errstate(all="ignore"):
            py(arg, got_py, arg.size, work)
        f(arg, got_jit, arg.size, work)
        assert np.array_equal(got_py, got_jit, equal_nan=True)
        fin = np.isfinite(arg)
        ref = np.array([ref_f(v) for v in arg[fin]])
        assert np.all(_ulp_distance(got_py[fin], ref) <= 2)
        assert math.isnan(got_py[-1])


@pytest.mark.timeout(120)
def test_a_lane_kernel_compiles_to_vector_loops() -> None:
    """The point of the module: inlined in a lane loop, every loop is vectorised (vector
    types in the optimised IR, no call to exp or tanh)."""
    numba = pytest.importorskip("numba")

    @numba.njit(fastmath={"contract"})
    def kernel(z: np.ndarray, out: np.ndarray, m: int, work: np.ndarray) -> None:
        lane_math.exp_lanes(z, out, m, work)
        lane_math.tanh_lanes(out, z, m, work)

    z, out, work = np.zeros(LANES), np.zeros(LANES), np.zeros(LANES, dtype=np.int64)
    kernel(z, out, LANES, work)
    ir = kernel.inspect_llvm(kernel.signatures[0])
    assert len(re.findall(r"^vector\.body\d*:", ir, re.M)) >= 6  # 3 loops each
    assert re.search(r"fdiv contract <\d+ x double>", ir)  # tanh's division too
    assert not re.search(r"@(llvm\.)?(exp|tanh)(\.f64)?\(", ir)
