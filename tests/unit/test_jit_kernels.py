"""The compiled kernels give the Python functions' numbers to the last bit
(firmware_py/core/jit.py): the plant's RK4 and the control step; and RBFBOT_JIT=0 turns
compiling off."""

from __future__ import annotations

import dataclasses
import math
import os
import random
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from python_kernels import use_python_kernels

from firmware_py.control import gain_identifier as gi
from firmware_py.control import stack
from firmware_py.control.references import RefSample
from firmware_py.control.stack import ControllerConfig, ControlStack
from firmware_py.core import jit
from firmware_py.core.dynamics import Dynamics, rk4_body_steps
from firmware_py.core.robot import RobotParams

pytestmark = pytest.mark.timeout(120)
needs_numba = pytest.mark.skipif(not jit.ENABLED, reason="numba not installed (extra 'fast')")


def _kernel_coef(d: Dynamics) -> tuple[float, ...]:
    """The kernel's coefficient order (r, R, fv, fw, M d, 1/M', 1/J')."""
    r, big_r, inv_m, inv_j, fv, fw, md, _ = d.coefficients()
    return (r, big_r, fv, fw, md, inv_m, inv_j)


@needs_numba
def test_rk4_kernel_is_compiled_and_bit_identical_to_python() -> None:
    assert jit.is_compiled(rk4_body_steps)
    py = jit.python_of(rk4_body_steps)
    assert not jit.is_compiled(py)
    g = random.Random(7)
    for _ in range(2000):
        params = RobotParams(mass_kg=g.uniform(2.0, 20.0), com_offset_m=g.uniform(0.0, 0.1))
        coef = np.array(_kernel_coef(Dynamics(params)), dtype=np.float64)
        state = [g.uniform(-5.0, 5.0) for _ in range(7)]
        args = (*state, g.uniform(1e-5, 1e-2), g.randint(1, 4),
                *(g.uniform(-50.0, 50.0) for _ in range(4)))
        a = rk4_body_steps(*args, coef)
        b = py(*args, tuple(float(c) for c in coef))
        assert a == b  # every bit: same operations, same order, same libm


@needs_numba
def test_an_int_argument_does_not_compile_a_second_version() -> None:
    """One signature: an int where a float goes is converted, never compiled anew."""
    coef = np.ones(7)
    rk4_body_steps(0, 0, 0, 1, 0, 0, 0, 1e-3, 2, 1, 0, 0, 0, coef)
    assert len(rk4_body_steps.signatures) == 1


def test_rbfbot_jit_0_runs_the_python_functions() -> None:
    code = ("from firmware_py.core import jit; from firmware_py.core.dynamics import "
            "rk4_body_steps as k; print(jit.ENABLED, jit.is_compiled(k))")
    env = {**os.environ, "RBFBOT_JIT": "0"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=60, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_the_plant_step_is_the_same_compiled_or_not() -> None:
    """Dynamics.rk4_steps passes the coefficients the way each kernel takes them."""
    d = Dynamics(RobotParams())
    s = (0.1, -0.2, 0.3, 0.4, 0.5, 1.0, -1.0)
    out = d.rk4_steps(s, 5e-4, 2, 0.3, -0.2, 1.0, 0.5)
    r, big_r, *_, dd = d.coefficients()
    ref = jit.python_of(rk4_body_steps)(*s, 5e-4, 2, (0.3 - 0.2) / r, big_r * 0.5 / r, 1.0,
                                         dd * 0.5, _kernel_coef(d))
    assert out == ref
    assert all(type(x) is float for x in out)


def _stack_configs() -> list[Any]:
    """Controllers that take every branch of the step: the default (the identifier, its
    gate), the identifier always on (its least squares every block), the gradient law,
    no learnt gain with the sigma leak off and a tight projection, the printed sign; with
    the wheel-speed and acceleration limits biting."""
    base = ControllerConfig()
    lim = dataclasses.replace(base.limits, wheel_speed_rad_s=8.0, accel_m_s2=3.0)
    rbf = base.rbf
    variants = [rbf,
                dataclasses.replace(rbf, gain_id_gate_v_m_s=0.0, gain_id_gate_w_rad_s=0.0),
                dataclasses.replace(rbf, gain_law="gradient", gain_gate_v_m_s=0.0,
                                    gain_gate_w_rad_s=0.0),
                dataclasses.replace(rbf, gain_adapt=False, sigma=0.0, weight_bound=0.3),
                dataclasses.replace(rbf, paper_sign=True, weight_bound=0.0)]
    return [dataclasses.replace(base, rbf=r, limits=lim) for r in variants]


def _bits(values: Any) -> bytes:
    return np.array(values, dtype=np.float64).tobytes()


@needs_numba
@pytest.mark.parametrize("k", range(5), ids=["default", "ident_always", "gradient",
                                             "no_gain_projection", "paper_sign"])
def test_control_step_kernel_is_compiled_and_bit_identical_to_python(
        k: int) -> None:
    """ControlStack.step (Kanayama + limits + X_d' filter + RBF law + identifier + guard:
    one call of the compiled stack_step) against the same stack on the kernels' Python
    functions and lists, over 3000 periods of varied pose, speed, reference and dt (a
    repeated time stamp, a non-finite speed, learning frozen now and then): every output
    and the whole state block, bit for bit. (The Python stack steps with the kernels'
    Python functions in the modules, which its step and they look up at each call.)"""
    cfg = _stack_configs()[k]
    params = RobotParams()
    fast = ControlStack(cfg, params)
    assert jit.is_compiled(stack.stack_step) and isinstance(fast._s, np.ndarray)
    python = pytest.MonkeyPatch()
    use_python_kernels(python)
    slow = ControlStack(cfg, params)
    python.undo()
    assert isinstance(slow._s, list) and fast._s.tolist() == slow._s
    g = random.Random(100 + k)
    ref = RefSample()
    x = y = th = 0.0
    v = w = 0.0
    for i in range(3000):
        # a robot near a moving reference (the gates open), with jumps now and then
        t = i * 1e-3
        ref.x, ref.y = math.cos(t), math.sin(2.0 * t)
        ref.dx, ref.dy = -math.sin(t) * g.uniform(0.0, 1.0), 2.0 * math.cos(2.0 * t)
        ref.ddx, ref.ddy = g.uniform(-2.0, 2.0), g.uniform(-2.0, 2.0)
        if g.random() < 0.02:
            ref.dx = ref.dy = 0.0  # no heading, no turn rate
        near = g.random() < 0.9
        x = ref.x + (g.gauss(0.0, 0.01) if near else g.uniform(-1.0, 1.0))
        y = ref.y + (g.gauss(0.0, 0.01) if near else g.uniform(-1.0, 1.0))
        th = g.uniform(-7.0, 7.0) if g.random() < 0.1 else th + g.gauss(0.0, 0.05)
        o = fast.out
        v = o.vd + (g.gauss(0.0, 0.005) if near else g.uniform(-1.0, 1.0))
        w = o.wd + (g.gauss(0.0, 0.01) if near else g.uniform(-3.0, 3.0))
        if g.random() < 0.005:
            v = math.nan
        dt = 0.0 if g.random() < 0.01 else g.uniform(5e-4, 2e-3)
        adapt = g.random() > 0.05
        a = fast.step(x, y, th, v, w, ref, dt, adapt)
        a_out = (a.vd, a.wd, a.dvd, a.dwd, a.tau_r, a.tau_l, a.ok)
        use_python_kernels(python)
        try:
            b = slow.step(x, y, th, v, w, ref, dt, adapt)
        finally:
            python.undo()
        b_out = (b.vd, b.wd, b.dvd, b.dwd, b.tau_r, b.tau_l, b.ok)
        assert all(type(z) is float for z in a_out[:6]) and type(a.ok) is bool
        assert _bits(a_out) == _bits(b_out), i
        if i % 100 == 0:
            assert _bits(fast._s) == _bits(slow._s), i
            if fast.kinematic is not None:
                assert fast.kinematic.tracking_errors() == slow.kinematic.tracking_errors()
    assert _bits(fast._s) == _bits(slow._s)
    rf, rs = fast.rbf, slow.rbf
    assert rf is not None and rs is not None
    assert np.array_equal(rf.weights, rs.weights) and rf.update_count == rs.update_count
    assert rf.gain_estimate == rs.gain_estimate and rf.weight_norm == rs.weight_norm
    if k == 1:  # the identifier has learnt something: the least squares ran
        assert rf.identifier is not None and rf.identifier.information[0] > gi.RIDGE
