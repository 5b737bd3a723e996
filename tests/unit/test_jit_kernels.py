"""The compiled kernels give the Python functions' numbers to the last bit
(firmware_py/core/jit.py), and RBFBOT_JIT=0 turns compiling off."""

from __future__ import annotations

import os
import random
import subprocess
import sys

import numpy as np
import pytest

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
