"""Plant physics: firmware_py.core.dynamics (full rigid-body model and RK4),
sim_target.physics.plant
(torque limits, force and payload events), sim_target.physics.encoder (quantisation and noise)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest

from firmware_py.core.dynamics import Dynamics, State, wheel_accel_mass_matrix
from firmware_py.core.robot import RobotParams, wheels_from_body
from sim_target.physics.encoder import Encoder, EncoderSpec
from sim_target.physics.events import EventSpec
from sim_target.physics.plant import Plant, PlantOptions

P = RobotParams()  # the paper's robot (same values as config/robot/paper.yaml)
FRICTIONLESS = dataclasses.replace(P, friction_nms_per_rad=0.0)
R, BIG_R = P.wheel_radius_m, P.half_track_m
M_EFF = P.mass_kg + 2 * P.wheel_inertia_kgm2 / R**2  # 5.15625 kg
J_EFF = (P.yaw_inertia_kgm2 + P.mass_kg * P.com_offset_m**2
         + 2 * BIG_R**2 * P.wheel_inertia_kgm2 / R**2)  # 0.10625 kg m^2


# --- the decoupled (v, w) form against the mass-matrix form of eq. (7)-(8) --------------------


@pytest.mark.parametrize("offset_terms", [True, False])
def test_body_accel_equals_mass_matrix_form(offset_terms: bool) -> None:
    dyn = Dynamics(P, offset_terms)
    g = np.random.default_rng(1234)
    for _ in range(300):
        v, w = float(g.uniform(-1.5, 1.5)), float(g.uniform(-4.0, 4.0))
        tr, tl = float(g.uniform(-2.0, 2.0)), float(g.uniform(-2.0, 2.0))
        dv, dw = dyn.body_accel(v, w, tr, tl)
        # body accelerations to wheel accelerations by the inverse of eq. (2)
        ar, al = wheels_from_body(dv, dw, R, 2 * BIG_R)
        wr, wl = wheels_from_body(v, w, R, 2 * BIG_R)
        er, el = wheel_accel_mass_matrix(P, wr, wl, tr, tl, offset_terms)
        scale = abs(er) + abs(el) + 1.0
        assert ar == pytest.approx(er, abs=1e-12 * scale)
        assert al == pytest.approx(el, abs=1e-12 * scale)


def test_mass_matrix_form_with_and_without_offsets_differ_by_the_offset_terms() -> None:
    """Guards against both forms silently dropping the offset terms together."""
    v, w = 0.4, 2.0
    wr, wl = wheels_from_body(v, w, R, 2 * BIG_R)
    on = wheel_accel_mass_matrix(P, wr, wl, 0.3, 0.1, True)
    off = wheel_accel_mass_matrix(P, wr, wl, 0.3, 0.1, False)
    d_v = P.mass_kg * P.com_offset_m * w * w / M_EFF  # extra v' from M d w^2
    d_w = -P.mass_kg * P.com_offset_m * v * w / J_EFF  # extra w' from -M d v w
    er, el = wheels_from_body(d_v, d_w, R, 2 * BIG_R)
    assert on[0] - off[0] == pytest.approx(er, rel=1e-10)
    assert on[1] - off[1] == pytest.approx(el, rel=1e-10)


def test_effective_mass_and_inertia() -> None:
    dyn = Dynamics(P)
    assert dyn.effective_mass == pytest.approx(5.15625, rel=1e-12)
    assert dyn.effective_inertia == pytest.approx(0.10625, rel=1e-12)
    # M' r^2/2 = A + B and J' r^2/(2 R^2) = A - B (eq. 9)
    assert dyn.effective_mass * R**2 / 2 == pytest.approx(P.coeff_a + P.coeff_b, rel=1e-12)
    assert dyn.effective_inertia * R**2 / (2 * BIG_R**2) == pytest.approx(
        P.coeff_a - P.coeff_b, rel=1e-12)


def test_offset_term_signs_from_newton_euler() -> None:
    """Spinning in place with no torque: the mass centre C (d ahead of A) circles A, the
    wheels give no longitudinal force, so C has no longitudinal acceleration:
    v' - d w^2 = 0 for the platform, i.e. M' v' = M d w^2 > 0 (A is pulled forward)."""
    dyn = Dynamics(FRICTIONLESS)
    w = 2.0
    dv, dw = dyn.body_accel(0.0, w, 0.0, 0.0)
    assert dv == pytest.approx(P.mass_kg * P.com_offset_m * w * w / M_EFF, rel=1e-12)
    assert dv > 0.0
    assert dw == 0.0
    # moving straight and turning left: -M d v w brakes the turn
    dv, dw = dyn.body_accel(0.5, 1.0, 0.0, 0.0)
    assert dw == pytest.approx(-P.mass_kg * P.com_offset_m * 0.5 * 1.0 / J_EFF, rel=1e-12)


def test_literal_model_is_linear_ax_x() -> None:
    dyn = Dynamics(P, offset_terms=False)
    ax_v, ax_w = P.ax_diag
    (b00, b01), (b10, b11) = P.bu
    g = np.random.default_rng(99)
    for _ in range(200):
        v, w = float(g.uniform(-2, 2)), float(g.uniform(-6, 6))
        dv, dw = dyn.body_accel(v, w, 0.0, 0.0)
        assert dv == pytest.approx(ax_v * v, rel=1e-12, abs=1e-15)
        assert dw == pytest.approx(ax_w * w, rel=1e-12, abs=1e-15)
        tr, tl = float(g.uniform(-2, 2)), float(g.uniform(-2, 2))
        dv, dw = dyn.body_accel(v, w, tr, tl)
        assert dv == pytest.approx(ax_v * v + b00 * tr + b01 * tl, rel=1e-12, abs=1e-12)
        assert dw == pytest.approx(ax_w * w + b10 * tr + b11 * tl, rel=1e-12, abs=1e-12)


def test_full_model_is_not_linear() -> None:
    dyn = Dynamics(P, offset_terms=True)
    ax_v, _ = P.ax_diag
    dv, _ = dyn.body_accel(0.2, 3.0, 0.0, 0.0)
    # Ax X gives -0.076 m/s^2; M d w^2 / M' adds 0.5 * 9 / 5.156 = 0.873 m/s^2
    assert dv - ax_v * 0.2 == pytest.approx(0.5 * 9.0 / M_EFF, rel=1e-12)


# --- energy -----------------------------------------------------------------------------------


def test_kinetic_energy_from_first_principles() -> None:
    """T = M |v_C|^2/2 + I_C w^2/2 + I0 (wR^2 + wL^2)/2, with v_C = v e + d w n."""
    dyn = Dynamics(P)
    g = np.random.default_rng(5)
    for _ in range(50):
        v, w = float(g.uniform(-1, 1)), float(g.uniform(-3, 3))
        wr, wl = wheels_from_body(v, w, R, 2 * BIG_R)
        vc2 = v * v + (P.com_offset_m * w) ** 2
        t = (0.5 * P.mass_kg * vc2 + 0.5 * P.yaw_inertia_kgm2 * w * w
             + 0.5 * P.wheel_inertia_kgm2 * (wr * wr + wl * wl))
        assert dyn.kinetic_energy(v, w) == pytest.approx(t, rel=1e-12)


def test_offset_terms_do_no_work() -> None:
    """With no torque and no friction the power M' v v' + J' w w' is zero at any state."""
    dyn = Dynamics(FRICTIONLESS, offset_terms=True)
    g = np.random.default_rng(11)
    for _ in range(200):
        v, w = float(g.uniform(-2, 2)), float(g.uniform(-6, 6))
        dv, dw = dyn.body_accel(v, w, 0.0, 0.0)
        p_v = dyn.effective_mass * v * dv  # = v M d w^2
        p_w = dyn.effective_inertia * w * dw  # = -w M d v w
        assert p_v == pytest.approx(v * P.mass_kg * P.com_offset_m * w * w, rel=1e-12, abs=1e-15)
        assert abs(p_v + p_w) <= 1e-12 * abs(p_v) + 1e-15
        # and each term on its own is not zero (the test can see a wrong sign)
        if abs(v) > 0.1 and abs(w) > 0.1:
            assert abs(p_v) > 1e-3


def reference_rk4(dyn: Dynamics, s: State, dt: float, tau_r: float, tau_l: float,
                  f_long: float = 0.0, f_lat: float = 0.0) -> State:
    """The textbook RK4 on :meth:`Dynamics.derivative` (the product's former, generic
    form): the reference the lean :meth:`Dynamics.rk4_steps` is checked against."""
    f = dyn.derivative
    k1 = f(s, tau_r, tau_l, f_long, f_lat)
    h = 0.5 * dt
    k2 = f(tuple(a + h * b for a, b in zip(s, k1)), tau_r, tau_l, f_long, f_lat)
    k3 = f(tuple(a + h * b for a, b in zip(s, k2)), tau_r, tau_l, f_long, f_lat)
    k4 = f(tuple(a + dt * b for a, b in zip(s, k3)), tau_r, tau_l, f_long, f_lat)
    c = dt / 6.0
    return tuple(a + c * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                 for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4))  # type: ignore[return-value]


@pytest.mark.parametrize("offset_terms", [True, False])
def test_lean_rk4_equals_the_reference_rk4(offset_terms: bool) -> None:
    """rk4_steps (plain floats, stages on (theta, v, w) only) gives the reference RK4's
    numbers: bit for bit here, and within 1e-12 is the contract."""
    dyn = Dynamics(P, offset_terms)
    g = np.random.default_rng(5)
    for _ in range(300):
        s = tuple(float(x) for x in g.uniform(-3, 3, 7))
        tr, tl, fl, ft = (float(x) for x in g.uniform(-2, 2, 4))
        n = int(g.integers(1, 5))
        h = float(g.uniform(1e-4, 5e-3))
        ref = s
        for _ in range(n):
            ref = reference_rk4(dyn, ref, h, tr, tl, fl, ft)
        lean = dyn.rk4_steps(s, h, n, tr, tl, fl, ft)  # type: ignore[arg-type]
        assert lean == pytest.approx(ref, rel=1e-12, abs=1e-12)
        assert lean == ref  # the same operations in the same order
        assert dyn.rk4(s, h, tr, tl, fl, ft) == reference_rk4(dyn, s, h, tr, tl, fl, ft)  # type: ignore[arg-type]


def _integrate(dyn: Dynamics, v0: float, w0: float, t_end: float, dt: float,
               stepper: Callable[..., State] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Energy and speeds along a torque-free run; ``stepper`` (default ``dyn.rk4``)."""
    step = stepper or dyn.rk4
    s: State = (0.0, 0.0, 0.3, v0, w0, 0.0, 0.0)
    n = int(round(t_end / dt))
    energy, vs, ws = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1)
    energy[0], vs[0], ws[0] = dyn.kinetic_energy(v0, w0), v0, w0
    for k in range(1, n + 1):
        s = step(s, dt, 0.0, 0.0)
        energy[k], vs[k], ws[k] = dyn.kinetic_energy(s[3], s[4]), s[3], s[4]
    return energy, vs, ws


def test_energy_conserved_without_torque_and_friction() -> None:
    dyn = Dynamics(FRICTIONLESS, offset_terms=True)
    energy, vs, ws = _integrate(dyn, -0.3, 1.5, 10.0, 2e-3)
    # the offset terms move energy between v and w: the motion is far from trivial
    # (v' = M d w^2/M' lifts v through zero, then -M d v w/J' spins w down)
    assert vs[-1] > 0.2
    assert abs(ws[-1]) < 0.5 * np.max(np.abs(ws))
    assert np.max(np.abs(ws)) > 1.5
    # RK4 at dt = 2 ms: local error ~ (dt |lambda|)^5 with |lambda| ~ a few 1/s, so the
    # drift over 5000 steps is ~1e-11 relative; 1e-8 leaves a wide margin
    assert np.max(np.abs(energy / energy[0] - 1.0)) < 1e-8


def test_energy_not_conserved_if_an_offset_term_had_the_wrong_sign() -> None:
    """The energy check has teeth: flipping the -M d v w term makes energy drift (the
    reference RK4 integrates the flipped body_accel; the lean rk4 inlines the model)."""

    class Flipped(Dynamics):
        __slots__ = ()

        def body_accel(self, v, w, tau_r, tau_l, f_long=0.0, f_lat=0.0):  # type: ignore[no-untyped-def]
            dv, dw = super().body_accel(v, w, tau_r, tau_l, f_long, f_lat)
            return dv, dw + 2.0 * self._md * v * w * self._inv_j

    flipped = Flipped(FRICTIONLESS, True)
    energy, _, _ = _integrate(flipped, 0.3, 1.5, 0.5, 2e-3,
                              lambda s, dt, tr, tl: reference_rk4(flipped, s, dt, tr, tl))
    assert np.all(np.isfinite(energy))
    assert np.max(np.abs(energy / energy[0] - 1.0)) > 1e-3


def test_energy_decreases_monotonically_with_friction() -> None:
    dyn = Dynamics(P, offset_terms=True)
    dt = 2e-3
    energy, vs, ws = _integrate(dyn, 0.3, 1.5, 10.0, dt)
    assert np.all(np.diff(energy) < 0.0)
    # the loss equals the friction work: dT/dt = -K1 (wR^2 + wL^2)
    wr = (vs + BIG_R * ws) / R
    wl = (vs - BIG_R * ws) / R
    p_loss = P.friction_nms_per_rad * (wr**2 + wl**2)
    work = float(np.sum(0.5 * (p_loss[1:] + p_loss[:-1])) * dt)  # trapezoid, error O(dt^2)
    assert energy[0] - energy[-1] == pytest.approx(work, rel=1e-5)
    assert energy[-1] < 0.5 * energy[0]


# --- Plant: torque limits, events -------------------------------------------------------------


def test_plant_clips_torques_to_the_limit() -> None:
    big = Plant(P)
    big.step(5.0, -7.0, 0.01)
    assert big.applied_torque_nm == (2.0, -2.0)
    ref = Plant(P)
    ref.step(2.0, -2.0, 0.01)
    assert big.state == ref.state
    small = Plant(P)
    small.step(1.2, -0.4, 0.01)
    assert small.applied_torque_nm == (1.2, -0.4)
    assert small.state != ref.state
    lower = Plant(dataclasses.replace(P, torque_limit_nm=0.5))
    lower.step(-3.0, 0.2, 0.01)
    assert lower.applied_torque_nm == (-0.5, 0.2)


def test_plant_step_matches_dynamics_rk4() -> None:
    plant = Plant(P, PlantOptions(substeps=4), pose=(1.0, 2.0, 0.5), velocity=(0.2, 0.3))
    dyn = Dynamics(P)
    s = plant.state
    for _ in range(4):
        s = dyn.rk4(s, 0.0025, 0.7, 0.1)
    plant.step(0.7, 0.1, 0.01)
    assert plant.state == pytest.approx(s, rel=1e-14, abs=1e-15)
    assert plant.t_s == pytest.approx(0.01)


def _run(plant: Plant, tau: tuple[float, float], t_end: float, dt: float = 1e-3) -> None:
    for _ in range(int(round(t_end / dt))):
        plant.step(tau[0], tau[1], dt)


def test_forward_force_pulse_gives_impulse_over_mass() -> None:
    f_n, dur = 10.0, 0.05
    ev = EventSpec(at_s=0.1, kind="force", magnitude_n=f_n, direction_deg=0.0, duration_s=dur)
    plant = Plant(P, events=[ev])
    _run(plant, (0.0, 0.0), 0.1)
    assert plant.body_velocity == (0.0, 0.0)  # nothing before the pulse
    _run(plant, (0.0, 0.0), dur)
    assert plant.external_force_n[0] == pytest.approx(f_n)
    # v' = F/M' - (fv/M') v, fv = 2 K1/r^2: exact solution of the linear ODE
    fv = 2 * P.friction_nms_per_rad / R**2
    v_exp = f_n / fv * (1.0 - math.exp(-fv * dur / M_EFF))
    v, w = plant.body_velocity
    assert v == pytest.approx(v_exp, rel=1e-6)
    assert v == pytest.approx(f_n * dur / M_EFF, rel=1e-2)
    assert w == 0.0
    _run(plant, (0.0, 0.0), 0.01)
    assert plant.external_force_n == (0.0, 0.0)  # the pulse is over


def test_lateral_force_pulse_turns_the_robot() -> None:
    """A force F across the heading at C gives the yaw torque d F (robot pushed leftwards
    at a point ahead of the axle turns left)."""
    f_n, dur = 15.0, 0.05
    ev = EventSpec(at_s=0.0, kind="force", magnitude_n=f_n, direction_deg=90.0, duration_s=dur)
    plant = Plant(P, options=PlantOptions(offset_terms=False), events=[ev])
    _run(plant, (0.0, 0.0), dur)
    fw = 2 * P.friction_nms_per_rad * BIG_R**2 / R**2
    w_exp = P.com_offset_m * f_n / fw * (1.0 - math.exp(-fw * dur / J_EFF))
    v, w = plant.body_velocity
    assert w == pytest.approx(w_exp, rel=1e-6)
    # impulse d F dur / J', less the 1.8 % friction loss over the pulse (fw dur/J' = 0.037)
    assert w == pytest.approx(P.com_offset_m * f_n * dur / J_EFF, rel=3e-2)
    assert v == pytest.approx(0.0, abs=1e-12)  # cos(90 deg) is 6e-17, not 0
    # pushed to the right (-90 deg): turns right
    ev2 = dataclasses.replace(ev, direction_deg=-90.0)
    plant2 = Plant(P, options=PlantOptions(offset_terms=False), events=[ev2])
    _run(plant2, (0.0, 0.0), dur)
    assert plant2.body_velocity[1] == pytest.approx(-w_exp, rel=1e-6)


def test_wheel_torque_pulse_adds_to_the_command() -> None:
    ev = EventSpec(at_s=0.0, kind="wheel_torque", right_nm=0.5, left_nm=-0.25, duration_s=0.02)
    pulsed = Plant(P, events=[ev])
    _run(pulsed, (0.1, 0.1), 0.02)
    ref = Plant(P)
    _run(ref, (0.6, -0.15), 0.02)
    assert pulsed.state == pytest.approx(ref.state, rel=1e-12, abs=1e-15)


def _accel_from_rest(plant: Plant, tau: tuple[float, float], dt: float) -> tuple[float, float]:
    v0, w0 = plant.body_velocity
    plant.step(tau[0], tau[1], dt)
    v1, w1 = plant.body_velocity
    return (v1 - v0) / dt, (w1 - w0) / dt


def test_payload_lowers_acceleration_by_the_mass_ratio() -> None:
    m_add, i_add = 3.0, 0.03
    ev = EventSpec(at_s=0.5, kind="payload", mass_kg=m_add, inertia_kgm2=i_add)
    dt = 1e-4
    loaded, bare = Plant(P, events=[ev]), Plant(P)
    _run(loaded, (0.0, 0.0), 0.5, dt=1e-3)
    _run(bare, (0.0, 0.0), 0.5, dt=1e-3)
    assert loaded.params.mass_kg == P.mass_kg  # not yet applied: due at the next step
    a_loaded, _ = _accel_from_rest(loaded, (0.5, 0.5), dt)
    a_bare, _ = _accel_from_rest(bare, (0.5, 0.5), dt)
    assert loaded.params.mass_kg == pytest.approx(8.0)
    m_new = M_EFF + m_add
    assert a_bare == pytest.approx(1.0 / R / M_EFF, rel=1e-3)  # (tR + tL)/r / M'
    assert a_loaded / a_bare == pytest.approx(M_EFF / m_new, rel=1e-3)  # 0.632
    # yaw: the payload at C adds m d^2 + I_payload to the inertia about A
    loaded2, bare2 = Plant(P, events=[dataclasses.replace(ev, at_s=0.0)]), Plant(P)
    _, aw_loaded = _accel_from_rest(loaded2, (0.5, -0.5), dt)
    _, aw_bare = _accel_from_rest(bare2, (0.5, -0.5), dt)
    j_new = J_EFF + m_add * P.com_offset_m**2 + i_add
    assert aw_bare == pytest.approx(BIG_R * 1.0 / R / J_EFF, rel=1e-3)
    assert aw_loaded / aw_bare == pytest.approx(J_EFF / j_new, rel=1e-3)


def test_payload_stays_and_applies_once() -> None:
    ev = EventSpec(at_s=0.01, kind="payload", mass_kg=1.0)
    plant = Plant(P, events=[ev])
    _run(plant, (0.0, 0.0), 0.1, dt=1e-3)
    assert plant.params.mass_kg == pytest.approx(6.0)
    assert plant.dynamics.effective_mass == pytest.approx(M_EFF + 1.0)


# --- encoders ---------------------------------------------------------------------------------


def test_encoder_quantises_position_to_counts() -> None:
    enc = Encoder(EncoderSpec(counts_per_rev=1000))
    two_pi = 2 * math.pi
    for turns_true, expect in [(0.12345, 0.123), (0.0004, 0.0), (2.5005, 2.5),
                               (-0.12345, -0.124), (-0.0004, -0.001), (10.9999, 10.999)]:
        pos, _ = enc.sample(turns_true * two_pi, 0.0, 1e-3)
        assert pos == pytest.approx(expect, abs=1e-12)
    g = np.random.default_rng(3)
    for cpr in (16, 4096, 8192):
        e = Encoder(EncoderSpec(counts_per_rev=cpr))
        for phi in g.uniform(-200.0, 200.0, 200):
            pos, _ = e.sample(float(phi), 0.0, 1e-3)
            true = float(phi) / two_pi
            assert true - 1.0 / cpr - 1e-12 <= pos <= true + 1e-12
            assert abs(pos * cpr - round(pos * cpr)) < 1e-6  # whole counts


def test_encoder_sign_and_unquantised() -> None:
    phi, omega = 3.7, -2.2
    raw = Encoder(EncoderSpec(counts_per_rev=0))
    pos, vel = raw.sample(phi, omega, 1e-3)
    assert pos == pytest.approx(phi / (2 * math.pi), rel=1e-15)
    assert vel == pytest.approx(omega / (2 * math.pi), rel=1e-15)
    rev = Encoder(EncoderSpec(counts_per_rev=0), sign=-1)
    pos, vel = rev.sample(phi, omega, 1e-3)
    assert pos == pytest.approx(-phi / (2 * math.pi), rel=1e-15)
    assert vel == pytest.approx(-omega / (2 * math.pi), rel=1e-15)


def test_encoder_velocity_filter_is_first_order() -> None:
    tau, dt = 0.01, 1e-3
    enc = Encoder(EncoderSpec(vel_filter_tau_s=tau, counts_per_rev=0))
    _, v = enc.sample(0.0, 0.0, dt)
    assert v == 0.0
    om = 2 * math.pi  # 1 turn/s step
    vals = [enc.sample(0.0, om, dt)[1] for _ in range(50)]
    # y_k = 1 - (1 - dt/tau)^k
    for k in (1, 10, 50):
        assert vals[k - 1] == pytest.approx(1.0 - (1.0 - dt / tau) ** k, rel=1e-12)


def test_encoder_noise_is_seeded_and_repeatable() -> None:
    spec = EncoderSpec(vel_noise_turns_s=0.05, seed=42)
    a, b = Encoder(spec), Encoder(spec)
    sa = [a.sample(0.0, 1.0, 1e-3)[1] for _ in range(2000)]
    sb = [b.sample(0.0, 1.0, 1e-3)[1] for _ in range(2000)]
    assert sa == sb
    other = Encoder(dataclasses.replace(spec, seed=43))
    so = [other.sample(0.0, 1.0, 1e-3)[1] for _ in range(2000)]
    assert so != sa
    left = Encoder(spec, stream=1)
    assert [left.sample(0.0, 1.0, 1e-3)[1] for _ in range(5)] != sa[:5]
    noise = np.array(sa) - 1.0 / (2 * math.pi)
    assert abs(float(np.mean(noise))) < 4 * 0.05 / math.sqrt(2000)
    assert float(np.std(noise)) == pytest.approx(0.05, rel=0.1)


def test_plant_encoder_readings_repeat_across_runs() -> None:
    spec = EncoderSpec(vel_noise_turns_s=0.02, seed=7, counts_per_rev=4096)

    def readings() -> list[tuple[tuple[float, float], tuple[float, float]]]:
        plant = Plant(P, encoder=spec, encoder_signs=(1, -1))
        out = []
        for _ in range(100):
            plant.step(0.3, 0.2, 1e-3)
            out.append(plant.read_encoders(1e-3))
        return out

    first, second = readings(), readings()
    assert first == second
    (pr, _), (pl, _) = first[-1]
    plant = Plant(P)
    _run(plant, (0.3, 0.2), 0.1)
    phr, phl = plant.wheel_angles
    assert pr == pytest.approx(phr / (2 * math.pi), abs=1.0 / 4096 + 1e-12)
    assert pl == pytest.approx(-phl / (2 * math.pi), abs=1.0 / 4096 + 1e-12)
    assert phr > 0 and phl > 0


def test_lean_plant_step_equals_the_reference_step() -> None:
    """Plant.step (pulses as float tuples, payload time cached, lean RK4) gives exactly
    what the generic step gives: EventSpec.active per pulse, a payload check every step,
    the reference RK4 per substep."""
    events = (EventSpec(at_s=0.05, kind="force", duration_s=0.05, magnitude_n=4.0,
                        direction_deg=60.0),
              EventSpec(at_s=0.08, kind="wheel_torque", duration_s=0.1, right_nm=0.3,
                        left_nm=-0.1),
              EventSpec(at_s=0.12, kind="payload", mass_kg=2.0, inertia_kgm2=0.01))
    plant = Plant(P, PlantOptions(substeps=3), events, pose=(0.5, -0.2, 0.4),
                  velocity=(0.1, 0.3))
    params, dyn, s, t, dt = P, Dynamics(P), plant.state, 0.0, 1e-3
    payloads = [events[2]]
    for k in range(300):
        tau = (1.5 * math.sin(k * 0.05), 2.5 * math.cos(k * 0.03))  # clips at 2 Nm
        plant.step(*tau, dt)
        if payloads and payloads[0].at_s <= t + 1e-12:
            params = params.with_payload(payloads[0].mass_kg, payloads[0].inertia_kgm2)
            dyn = Dynamics(params)
            payloads.pop(0)
        lim = params.torque_limit_nm
        tr, tl = (min(max(x, -lim), lim) for x in tau)
        xr = xl = fl = ft = 0.0
        for e in events:
            if e.kind != "payload" and e.active(t):
                if e.kind == "force":
                    fl, ft = fl + e.force_body_n[0], ft + e.force_body_n[1]
                else:
                    xr, xl = xr + e.right_nm, xl + e.left_nm
        for _ in range(3):
            s = reference_rk4(dyn, s, dt / 3, tr + xr, tl + xl, fl, ft)
        t += dt
        assert plant.state == s, k
        assert plant.applied_torque_nm == (tr, tl) and plant.external_force_n == (fl, ft)
    assert plant.params.mass_kg == P.mass_kg + 2.0
