"""Reference trajectories (firmware_py.control.references): analytic derivatives against central
finite differences, and the heading / speed / turn rate derived from them.

Tolerances. For a central difference of step h, (f(t+h) - f(t-h))/(2h) - f'(t) is
h^2/6 f'''(xi) (truncation) plus about eps |f| / h (rounding); for the second difference
(f(t+h) - 2 f(t) + f(t-h))/h^2 - f''(t) it is h^2/12 f''''(xi) plus about 4 eps |f| / h^2.
Each test computes that bound from the trajectory's own amplitudes and frequency and allows
ten times it. A derivative with a wrong factor or sign misses by O(|f'|), far above it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.control.references import Reference, ReferenceSpec, RefSample

EPS = np.finfo(float).eps

# Short periods so that the derivatives are large and a wrong one cannot hide.
SPECS = {
    "lemniscate": ReferenceSpec(kind="lemniscate", centre=(0.5, 2.5), amplitude_m=1.5,
                                period_s=7.0),
    "sinusoid": ReferenceSpec(kind="sinusoid", centre=(-1.0, 0.3), amplitude_m=1.2,
                              period_s=5.0, speed_m_s=0.4),
    "circle": ReferenceSpec(kind="circle", centre=(2.0, -1.0), amplitude_m=0.8, period_s=6.0),
    "lemniscate_paper": ReferenceSpec(kind="lemniscate", centre=(0.5, 2.5), amplitude_m=1.5,
                                      period_s=60.0),
}
TIMES = np.linspace(0.0, 40.0, 401) + 0.0137  # many t, not on special phases


def _bounds(spec: ReferenceSpec) -> tuple[float, float, float, float, float]:
    """(max |f|, max |f'|, max |f''|, max |f'''|, max |f''''|) over both coordinates."""
    a, w = spec.amplitude_m, 2.0 * math.pi / spec.period_s
    cx, cy = spec.centre
    if spec.kind == "lemniscate":
        # y = (a/2) sin(2 W t) has the larger derivatives: (a/2) (2W)^n
        k = 2.0 * w
        f0 = abs(cx) + abs(cy) + a
        return f0, a * k, 0.5 * a * k**2, 0.5 * a * k**3, 0.5 * a * k**4
    if spec.kind == "sinusoid":
        f0 = abs(cx) + abs(cy) + a + abs(spec.speed_m_s) * TIMES[-1]
        return f0, abs(spec.speed_m_s) + a * w, a * w**2, a * w**3, a * w**4
    f0 = abs(cx) + abs(cy) + 2 * a
    return f0, a * w, a * w**2, a * w**3, a * w**4


def _xy(s: RefSample) -> np.ndarray:
    return np.array([s.x, s.y])


@pytest.mark.parametrize("name", sorted(SPECS))
def test_first_derivative_matches_central_difference(name: str) -> None:
    spec = SPECS[name]
    ref = Reference(spec)
    f0, _, _, f3, _ = _bounds(spec)
    h = 1e-4
    tol = 10.0 * (h * h / 6.0 * f3 + 2.0 * EPS * f0 / h)
    for t in TIMES:
        fd = (_xy(ref.sample(t + h)) - _xy(ref.sample(t - h))) / (2 * h)
        s = ref.sample(t)
        np.testing.assert_allclose(fd, [s.dx, s.dy], rtol=0, atol=tol, err_msg=f"t={t}")


@pytest.mark.parametrize("name", sorted(SPECS))
def test_second_derivative_matches_central_differences(name: str) -> None:
    spec = SPECS[name]
    ref = Reference(spec)
    f0, f1, _, _, f4 = _bounds(spec)
    # of the velocity (first difference of the analytic dx, dy)
    h = 1e-4
    tol_v = 10.0 * (h * h / 6.0 * f4 + 2.0 * EPS * f1 / h)
    # of the position (second difference), h larger because rounding grows as 1/h^2
    h2 = 1e-3
    tol_p = 10.0 * (h2 * h2 / 12.0 * f4 + 4.0 * EPS * f0 / h2**2)
    for t in TIMES:
        sp, sm, s = ref.sample(t + h), ref.sample(t - h), ref.sample(t)
        fd = (np.array([sp.dx, sp.dy]) - np.array([sm.dx, sm.dy])) / (2 * h)
        np.testing.assert_allclose(fd, [s.ddx, s.ddy], rtol=0, atol=tol_v, err_msg=f"t={t}")
        fd2 = (_xy(ref.sample(t + h2)) - 2 * _xy(s) + _xy(ref.sample(t - h2))) / h2**2
        np.testing.assert_allclose(fd2, [s.ddx, s.ddy], rtol=0, atol=tol_p, err_msg=f"t={t}")


@pytest.mark.parametrize("name", sorted(SPECS))
def test_heading_speed_turn_rate_consistent_with_the_path(name: str) -> None:
    spec = SPECS[name]
    ref = Reference(spec)
    h = 1e-5
    for t in TIMES:
        s = ref.sample(t)
        vel = (_xy(ref.sample(t + h)) - _xy(ref.sample(t - h))) / (2 * h)
        assert s.speed == pytest.approx(float(np.hypot(*vel)), abs=1e-7)
        if s.speed < 1e-3:
            continue
        assert s.heading == pytest.approx(math.atan2(vel[1], vel[0]), abs=1e-7)
        assert -math.pi <= s.heading <= math.pi
        # turn rate = d(heading)/dt, the heading's change unwrapped over the short step
        hp, hm = ref.sample(t + h).heading, ref.sample(t - h).heading
        dh = math.remainder(hp - hm, 2 * math.pi)
        # truncation h^2/6 * heading''' plus rounding 1e-16/h: 1e-5 is ample for these paths
        assert s.turn_rate == pytest.approx(dh / (2 * h), rel=1e-5, abs=1e-5)


def test_circle_closed_form() -> None:
    spec = SPECS["circle"]
    ref = Reference(spec)
    a, w = spec.amplitude_m, 2 * math.pi / spec.period_s
    s0 = ref.sample(0.0)
    assert (s0.x, s0.y) == pytest.approx(spec.centre, abs=1e-15)
    assert s0.heading == 0.0  # starts heading along +x
    for t in TIMES:
        s = ref.sample(t)
        assert s.speed == pytest.approx(a * w, rel=1e-12)
        assert s.turn_rate == pytest.approx(w, rel=1e-12)  # counter-clockwise
        assert math.remainder(s.heading - w * t, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        # on the circle of radius a about (cx, cy + a)
        assert math.hypot(s.x - spec.centre[0], s.y - spec.centre[1] - a) == pytest.approx(
            a, rel=1e-12)


def test_lemniscate_closed_form() -> None:
    spec = SPECS["lemniscate"]
    ref = Reference(spec)
    a, w = spec.amplitude_m, 2 * math.pi / spec.period_s
    s0 = ref.sample(0.0)
    assert (s0.x, s0.y) == pytest.approx(spec.centre, abs=1e-15)
    assert s0.speed == pytest.approx(a * w * math.sqrt(2.0), rel=1e-12)
    assert s0.heading == pytest.approx(math.pi / 4, rel=1e-12)
    # Gerono: with u = (x - cx)/a = sin(W t), q = (y - cy)/a = sin(W t) cos(W t),
    # the implicit curve is q^2 = u^2 (1 - u^2)
    for t in TIMES:
        s = ref.sample(t)
        u, q = (s.x - spec.centre[0]) / a, (s.y - spec.centre[1]) / a
        assert q * q == pytest.approx(u * u * (1 - u * u), abs=1e-12)
    # periodic
    s1 = ref.sample(spec.period_s + 1.234)
    s2 = ref.sample(1.234)
    assert (s1.x, s1.y, s1.dx, s1.dy) == pytest.approx((s2.x, s2.y, s2.dx, s2.dy), abs=1e-12)


def test_sinusoid_closed_form() -> None:
    spec = SPECS["sinusoid"]
    ref = Reference(spec)
    for t in (0.0, 1.0, 12.5):
        s = ref.sample(t)
        assert s.x == pytest.approx(spec.centre[0] + spec.speed_m_s * t, rel=1e-14, abs=1e-14)
        assert s.dx == spec.speed_m_s
        assert s.ddx == 0.0
    # at the crests the path is horizontal
    s = ref.sample(spec.period_s / 4)
    assert s.dy == pytest.approx(0.0, abs=1e-12)
    assert s.heading == pytest.approx(0.0, abs=1e-12)


def test_setpoint_has_zero_derivatives() -> None:
    ref = Reference(ReferenceSpec(kind="setpoint", centre=(1.25, -0.5)))
    for t in TIMES:
        s = ref.sample(t)
        assert (s.x, s.y) == (1.25, -0.5)
        assert (s.dx, s.dy, s.ddx, s.ddy) == (0.0, 0.0, 0.0, 0.0)
        assert s.speed == 0.0
        assert s.heading == 0.0
        assert s.turn_rate == 0.0


def test_sample_fills_the_given_sample_in_place() -> None:
    ref = Reference(SPECS["lemniscate"])
    out = RefSample()
    got = ref.sample(3.3, out)
    assert got is out
    fresh = ref.sample(3.3)
    assert (out.x, out.y, out.dx, out.dy, out.ddx, out.ddy) == (
        fresh.x, fresh.y, fresh.dx, fresh.dy, fresh.ddx, fresh.ddy)
    # a setpoint sample overwrites every field of a reused sample
    Reference(ReferenceSpec(kind="setpoint", centre=(0.0, 0.0))).sample(0.0, out)
    assert (out.dx, out.dy, out.ddx, out.ddy) == (0.0, 0.0, 0.0, 0.0)


def test_the_kernel_samples_what_sample_does() -> None:
    """reference_sample (what the control cycle runs, compiled or not) on a container
    gives Reference.sample's numbers to the last bit, every kind, with a time offset."""
    from firmware_py.control.layout import CYCLE_END, F_DDX, F_DDY, F_DX, F_DY, F_X, F_Y
    from firmware_py.control.references import REF_KINDS, reference_sample
    from firmware_py.core import jit

    specs = [*SPECS.values(),
             ReferenceSpec(kind="lemniscate_bernoulli", centre=(0.2, -0.4), amplitude_m=1.3,
                           period_s=11.0),
             ReferenceSpec(kind="setpoint", centre=(1.5, -2.0))]
    assert {s.kind for s in specs} == set(REF_KINDS)
    for kernel in {reference_sample, jit.python_of(reference_sample)}:
        s = jit.buffer_for(kernel, CYCLE_END)
        for spec in specs:
            ref = Reference(spec)
            for t0 in (0.0, 3.25):
                ref.bind(s, t0)
                for t in TIMES:
                    tc = float(t) + t0  # control time; the reference's own is tc - t0
                    kernel(s, tc)
                    want = ref.sample(tc - t0)
                    got = [float(s[i]) for i in (F_X, F_Y, F_DX, F_DY, F_DDX, F_DDY)]
                    assert got == [want.x, want.y, want.dx, want.dy, want.ddx, want.ddy]
