"""The compiled kernels give the Python functions' numbers to the last bit
(firmware_py/core/jit.py): the plant's RK4 and its step with the encoders, the control
step, the control cycle's (odometry, reference, the fused stack) and CPython's hypot;
and RBFBOT_JIT=0 turns compiling off."""

from __future__ import annotations

import dataclasses
import math
import os
import random
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from python_kernels import use_python_kernels

from firmware_py.control import cycle, stack
from firmware_py.control import gain_identifier as gi
from firmware_py.control.cycle import ControlCycle
from firmware_py.control.references import ReferenceSpec, RefSample
from firmware_py.control.stack import ControllerConfig, ControlStack
from firmware_py.core import jit, pymath
from firmware_py.core.dynamics import Dynamics, rk4_body_steps
from firmware_py.core.robot import RobotParams
from sim_target.physics import plant as plant_mod
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.events import EventSpec
from sim_target.physics.plant import Plant, PlantOptions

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


def _nbits(values: Any) -> bytes:
    """:func:`_bits` with every NaN the same NaN."""
    a = np.array(values, dtype=np.float64)
    a[np.isnan(a)] = math.nan
    return a.tobytes()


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


def test_cpython_hypot_is_math_hypot_to_the_last_bit() -> None:
    """The port of CPython's hypot (what the compiled kernels call for v_r = |r'|) against
    math.hypot: pairs at every scale, near-equal pairs, subnormals, huge ones, the special
    values; compiled and as Python."""
    kernel = pymath.hypot_kernel
    py = pymath.cpython_hypot
    g = random.Random(11)
    pairs: list[tuple[float, float]] = []
    for _ in range(60000):
        pairs.append((g.uniform(-3.0, 3.0), g.uniform(-3.0, 3.0)))
        e1, e2 = g.randint(-40, 40), g.randint(-40, 40)
        pairs.append((g.gauss(0.0, 1.0) * 10.0 ** e1, g.gauss(0.0, 1.0) * 10.0 ** e2))
        a = g.uniform(-0.2, 0.2)
        pairs.append((a, a * g.uniform(0.999, 1.001)))
    for _ in range(3000):
        pairs.append((g.gauss(0.0, 1.0) * 1e-310, g.gauss(0.0, 1.0) * 1e-310))
        pairs.append((g.gauss(0.0, 1.0) * 1e300, g.gauss(0.0, 1.0) * 1e300))
    pairs += [(0.0, 0.0), (-0.0, 0.0), (0.0, -3.0), (math.inf, math.nan),
              (math.nan, -math.inf), (math.nan, 1.0), (1e-320, 0.0), (5e-324, 5e-324),
              (1.7e308, 1.7e308), (3.0, 4.0)]
    want = [math.hypot(a, b) for a, b in pairs]
    got = [kernel(a, b) for a, b in pairs]
    assert _bits(got) == _bits(want)
    assert _bits([py(a, b) for a, b in pairs[::7]]) == _bits(want[::7])
    if jit.ENABLED:
        assert jit.is_compiled(kernel)


def _cycle_pair(cfg: Any, spec: ReferenceSpec) -> tuple[ControlCycle, ControlCycle]:
    """The same control cycle on the compiled kernels and on their Python functions."""
    params = RobotParams()
    fast = ControlCycle(ControlStack(cfg, params), (1.0, 3.0, 0.5), spec)
    python = pytest.MonkeyPatch()
    use_python_kernels(python)
    try:
        slow = ControlCycle(ControlStack(cfg, params), (1.0, 3.0, 0.5), spec)
    finally:
        python.undo()
    return fast, slow


@needs_numba
@pytest.mark.parametrize("k", [0, 2, 4], ids=["default", "gradient", "paper_sign"])
def test_cycle_kernels_are_compiled_and_bit_identical_to_python(k: int) -> None:
    """ControlCycle's kernels (odometry + reference + the fused stack: observe_step,
    act_step, cycle_step) against the same cycle on the Python functions and lists, over
    3000 periods of wheel feedback (drifting, jumping, a non-finite speed now and then),
    by step() and by observe() + act() in turn, with the odometry held now and then, a
    reference change and a pose reset: the torques, every output, the record row and
    both containers, bit for bit (a NaN as any NaN: its sign bit is not a number)."""
    spec = ReferenceSpec(kind="lemniscate", centre=(0.5, 2.5), amplitude_m=1.5,
                         period_s=20.0)
    fast, slow = _cycle_pair(_stack_configs()[k], spec)
    assert fast.fused and jit.is_compiled(cycle.cycle_step)
    assert isinstance(fast._c, np.ndarray) and isinstance(slow._c, list)
    python = pytest.MonkeyPatch()
    g = random.Random(200 + k)
    pr = pl = 0.0
    for i in range(3000):
        t = i * 1e-3
        if i == 1500:
            new = ReferenceSpec(kind="circle", centre=(1.0, 3.0), amplitude_m=0.5,
                                period_s=9.0)
            for c in (fast, slow):
                c.set_reference(new, t)
        if i == 2200:
            for c in (fast, slow):
                c.odo.reset((1.2, 3.1, -0.4))
        vr, vl = g.gauss(0.5, 0.3), g.gauss(0.45, 0.3)
        pr += vr * 1e-3 + (g.uniform(-0.1, 0.1) if g.random() < 0.01 else 0.0)
        pl += vl * 1e-3
        if g.random() < 0.01:
            vr = math.nan  # the speed estimate only: the positions stay finite
        dt = 0.0 if g.random() < 0.01 else g.uniform(5e-4, 2e-3)
        adapt = g.random() > 0.05
        args = (i % 3 == 0, g.random() > 0.03, pr, pl, vr, vl, t, dt, adapt)
        a = _run_cycle(fast, *args)
        use_python_kernels(python)
        try:
            b = _run_cycle(slow, *args)
        finally:
            python.undo()
        assert _nbits(a) == _nbits(b), i
        assert _nbits(fast.record_row()) == _nbits(slow.record_row()), i
        if i % 100 == 0:
            assert _nbits(fast._c) == _nbits(slow._c), i
            assert _nbits(fast._s) == _nbits(slow._s), i
    assert _nbits(fast._c) == _nbits(slow._c) and _nbits(fast._s) == _nbits(slow._s)
    assert np.frombuffer(fast.record_buffer() or b"", dtype=float).tobytes() == \
        _bits(fast.record_row())


def _run_cycle(c: ControlCycle, by_step: bool, odometry: bool, pr: float, pl: float,
               vr: float, vl: float, t: float, dt: float, adapt: bool) -> tuple[float, ...]:
    """One period of ``c`` by step() (odometry on), or by observe() + act()."""
    if by_step:
        return c.step(pr, pl, vr, vl, t, dt, adapt)
    c.observe((_Fb(pr, vr), _Fb(pl, vl)), t, odometry)
    o = c.act(dt, adapt)
    return (o.vd, o.wd, o.dvd, o.dwd, o.tau_r, o.tau_l, float(o.ok))


def _wheel_walk(seed: int, n: int) -> Iterator[tuple[float, float, float, float, float]]:
    """``n`` periods of 1 ms of random wheel speeds (turns/s, seeded) and the positions
    they integrate to: (t s, pos_R, pos_L turns, vel_R, vel_L turns/s)."""
    g = random.Random(seed)
    pr = pl = 0.0
    for i in range(n):
        vr, vl = g.gauss(0.5, 0.2), g.gauss(0.4, 0.2)
        pr, pl = pr + vr * 1e-3, pl + vl * 1e-3
        yield i * 1e-3, pr, pl, vr, vl


class _Fb:
    __slots__ = ("pos_turns", "vel_turns_s")

    def __init__(self, pos: float, vel: float) -> None:
        self.pos_turns, self.vel_turns_s = pos, vel


def test_cycle_step_is_observe_then_act() -> None:
    """ControlCycle.step (one call of cycle_step when fused) gives what observe() + act()
    give, and the record row holds what the runner's general loop records."""
    spec = ReferenceSpec(kind="lemniscate", centre=(0.5, 2.5), amplitude_m=1.5)
    cfg = ControllerConfig()
    one = ControlCycle(ControlStack(cfg, RobotParams()), (1.0, 3.0, 0.5), spec)
    two = ControlCycle(ControlStack(cfg, RobotParams()), (1.0, 3.0, 0.5), spec)
    assert one.fused
    for i, (t, pr, pl, vr, vl) in enumerate(_wheel_walk(5, 2000)):
        tau = one.step(pr, pl, vr, vl, t, 1e-3)
        two.observe((_Fb(pr, vr), _Fb(pl, vl)), t)
        o = two.act(1e-3)
        assert tau == (o.tau_r, o.tau_l)
        odo, rs, kin = two.odo, two.rs, two.stack.kinematic
        e_1, e_th = kin.tracking_errors()
        rbf = two.stack.rbf
        assert rbf is not None
        row = (t, odo.x, odo.y, odo.theta, rs.x, rs.y, rs.x - odo.x, rs.y - odo.y, odo.v,
               odo.w, o.vd, o.wd, o.tau_r, o.tau_l, e_1, e_th, rbf.weight_norm)
        assert _bits(one.record_row()) == _bits(row) == _bits(two.record_row()), i


def _python_plant_kernels(mp: pytest.MonkeyPatch) -> None:
    """The plant's kernels (and the RK4 and encoder kernels they call) as their Python
    functions, in the plant's module."""
    for name in ("plant_step", "plant_encoders", "plant_advance", "rk4_body_steps",
                 "encoder_sample"):
        mp.setattr(plant_mod, name, jit.python_of(getattr(plant_mod, name)))


def _plant(python: bool) -> Plant:
    events = (EventSpec(at_s=0.2, kind="force", duration_s=0.5, magnitude_n=3.0),
              EventSpec(at_s=0.1, kind="wheel_torque", duration_s=1.0, right_nm=0.1),
              EventSpec(at_s=1.5, kind="payload", mass_kg=2.0, inertia_kgm2=0.05))
    args = dict(options=PlantOptions(substeps=3, delay_steps=2), events=events,
                pose=(1.0, 3.0, 0.5), velocity=(0.1, 1.0), encoder_signs=(1, -1),
                encoder=EncoderSpec(counts_per_rev=2048, vel_noise_turns_s=0.01,
                                    vel_filter_tau_s=0.004))
    if not python:
        return Plant(RobotParams(), **args)  # type: ignore[arg-type]
    mp = pytest.MonkeyPatch()
    _python_plant_kernels(mp)
    try:
        p = Plant(RobotParams(), **args)  # type: ignore[arg-type]
    finally:
        mp.undo()
    p._coef = tuple(float(c) for c in p._coef)  # what Dynamics gives without numba
    return p


@needs_numba
def test_plant_kernels_are_compiled_and_bit_identical_to_python() -> None:
    """Plant.advance / step / read_encoders (clip, pulses, RK4, both encoders; the delay
    line, payloads and noise in Python) on the compiled kernels against the same plant on
    their Python functions, over 3000 periods of torques inside and beyond the limit:
    readings, state, applied torque and force, the whole container, bit for bit."""
    fast, slow = _plant(False), _plant(True)
    assert jit.is_compiled(plant_mod.plant_advance) and isinstance(fast._q, np.ndarray)
    assert isinstance(slow._q, list)
    mp = pytest.MonkeyPatch()
    g = random.Random(3)
    for i in range(3000):
        tr, tl = g.uniform(-4.0, 4.0), g.uniform(-4.0, 4.0)
        dt = g.uniform(5e-4, 2e-3)

        def run(p: Plant, tr: float = tr, tl: float = tl, dt: float = dt,
                i: int = i) -> tuple[float, ...]:
            if i % 2:
                return p.advance(tr, tl, dt)
            p.step(tr, tl, dt)
            (a, b), (c, d) = p.read_encoders(dt)
            return (a, b, c, d)

        a = run(fast)
        _python_plant_kernels(mp)
        try:
            b = run(slow)
        finally:
            mp.undo()
        assert _bits(a) == _bits(b), i
        assert fast.state == slow.state and fast.t_s == slow.t_s, i
        assert fast.applied_torque_nm == slow.applied_torque_nm, i
        assert fast.external_force_n == slow.external_force_n, i
    assert _bits(fast._q) == _bits(slow._q)
    assert fast.params == slow.params and fast.params != RobotParams()  # the payload


def test_plant_advance_is_step_then_read_encoders() -> None:
    """One compiled call (Plant.advance) gives what step() then read_encoders() give."""
    one, two = _plant(False), _plant(False)
    g = random.Random(4)
    for i in range(2000):
        tr, tl = g.uniform(-3.0, 3.0), g.uniform(-3.0, 3.0)
        pos_r, vel_r, pos_l, vel_l = one.advance(tr, tl, 1e-3)
        two.step(tr, tl, 1e-3)
        assert ((pos_r, vel_r), (pos_l, vel_l)) == two.read_encoders(1e-3), i
        assert one.state == two.state, i
    assert one.pose == two.pose and one.pose == one.state[:3]
    view = one.pose_buffer()
    if view is not None:
        assert np.frombuffer(view, dtype=float).tolist() == list(one.pose)


@pytest.mark.parametrize("torque, kinematic", [("pd", "kanayama"), ("rbf", "positioning_pd")])
def test_cycle_record_row_without_the_fused_stack(torque: str, kinematic: str) -> None:
    """With a stack that is not fused, act() + complete_record() give the record row the
    runner built from the odometry, the reference sample and the step's output."""
    spec = ReferenceSpec(kind="lemniscate", centre=(0.5, 2.5), amplitude_m=1.5)
    cfg = dataclasses.replace(ControllerConfig(), torque=torque, kinematic=kinematic)
    c = ControlCycle(ControlStack(cfg, RobotParams()), (1.0, 3.0, 0.5), spec)
    assert not c.fused and c.fused_step() is None
    for i, (t, pr, pl, vr, vl) in enumerate(_wheel_walk(6, 500)):
        c.observe((_Fb(pr, vr), _Fb(pl, vl)), t)
        o = c.act(1e-3)
        c.complete_record(o)
        odo, rs = c.odo, c.rs
        e_1, e_th = c.stack.kinematic.tracking_errors()
        rbf = c.stack.rbf
        row = (t, odo.x, odo.y, odo.theta, rs.x, rs.y, rs.x - odo.x, rs.y - odo.y, odo.v,
               odo.w, o.vd, o.wd, o.tau_r, o.tau_l, e_1, e_th,
               rbf.weight_norm if rbf is not None else 0.0)
        assert _bits(c.record_row()) == _bits(row), i


def test_a_kernels_signature_comes_from_its_type_hints() -> None:
    """compiled() reads the one signature from the annotations: the state container (Any)
    is a float64 array, tuples of one type are UniTuples, of several Tuples."""

    from firmware_py.control.stack import stack_step
    from firmware_py.core.dynamics import rk4_body_steps

    assert jit.signature_of(jit.python_of(rk4_body_steps)) == (
        "UniTuple(float64, 7)(" + ", ".join(["float64"] * 8 + ["int64"] + ["float64"] * 4)
        + ", float64[::1])")
    assert jit.signature_of(jit.python_of(stack_step)).startswith(
        "Tuple((float64, float64, float64, float64, float64, float64, boolean))("
        "float64[::1], float64")

    def f(s: Any, n: int, on: bool) -> None: ...

    def g(x: list[float]) -> float: ...

    assert jit.signature_of(f) == "void(float64[::1], int64, boolean)"
    with pytest.raises(TypeError, match="no numba type"):
        jit.signature_of(g)
