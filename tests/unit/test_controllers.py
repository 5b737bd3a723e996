"""Kinematic and torque controllers, filters, torque guard and odometry.

Covers firmware_py.control.positioning_pd (eq. 4-6), kanayama, filters, torque_guard, pd_torque
(literal vs stable reading), computed_torque (eq. 12 with the true model) and odometry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.control.computed_torque import ComputedTorqueController, CtConfig
from firmware_py.control.filters import FilteredDerivativePair
from firmware_py.control.kanayama import Kanayama, KanayamaGains
from firmware_py.control.odometry import Odometry
from firmware_py.control.pd_torque import PdConfig, PdTorqueController
from firmware_py.control.positioning_pd import PositioningPd, PositioningPdGains
from firmware_py.control.rbf_torque import RbfConfig, RbfTorqueController
from firmware_py.control.references import Reference, ReferenceSpec, RefSample
from firmware_py.control.torque_guard import guard_torques
from firmware_py.core.robot import RobotParams
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.plant import Plant, PlantOptions

P = RobotParams()
DT = 1e-3


def _target(x: float, y: float) -> RefSample:
    return RefSample(x=x, y=y)


# --- positioning PD, eq. (4)-(6) --------------------------------------------------------------


def test_positioning_pd_first_step_is_proportional() -> None:
    g = PositioningPdGains()
    pd = PositioningPd(g)
    vd, wd = pd.update(0.0, 0.0, 0.0, _target(3.0, 4.0), DT)
    e_th = math.atan2(4.0, 3.0)
    e_s = 5.0 * math.cos(e_th)  # = 3
    assert pd.e_theta == pytest.approx(e_th, rel=1e-15)
    assert pd.e_s == pytest.approx(3.0, rel=1e-14)
    assert pd.distance == pytest.approx(5.0, rel=1e-15)
    # the derivative filters start at 0
    assert vd == pytest.approx(g.ks * e_s, rel=1e-14)
    assert wd == pytest.approx(g.kth * e_th, rel=1e-14)


def test_positioning_pd_derivative_terms() -> None:
    g = PositioningPdGains(deriv_tau_s=0.02)
    pd = PositioningPd(g)
    ref = _target(3.0, 4.0)
    pd.update(0.0, 0.0, 0.0, ref, DT)
    es1, eth1 = pd.e_s, pd.e_theta
    vd, wd = pd.update(0.01, 0.0, 0.02, ref, DT)
    es2, eth2 = pd.e_s, pd.e_theta
    # backward-Euler filtered derivative from 0: (e2 - e1)/(tau + dt)
    de_s = (es2 - es1) / (g.deriv_tau_s + DT)
    de_th = (eth2 - eth1) / (g.deriv_tau_s + DT)
    assert de_th < 0  # turned towards the target
    assert abs(de_s) > 1.0  # e_s changed by 0.066 m in 1 ms (through the 21 ms filter)
    assert vd == pytest.approx(g.ks * es2 + g.ksd * de_s, rel=1e-12)
    assert wd == pytest.approx(g.kth * eth2 + g.kthd * de_th, rel=1e-12)


def test_positioning_pd_heading_error_wraps_across_pi() -> None:
    pd = PositioningPd(PositioningPdGains())
    # robot heading 3.0 rad (just below pi); target behind-left at atan2(-0.1, -1) ~ -3.04:
    # the raw difference -6.04 must wrap to +0.2413 (a small left turn), not a full turn
    pd.update(0.0, 0.0, 3.0, _target(-1.0, -0.1), DT)
    raw = math.atan2(-0.1, -1.0) - 3.0
    assert raw < -6.0
    assert pd.e_theta == pytest.approx(raw + 2 * math.pi, rel=1e-12)
    assert pd.e_theta == pytest.approx(0.2413, abs=1e-3)
    assert pd.e_s > 0.0  # the target is ahead of this heading
    # and the mirror case: heading -3.0, target at atan2(+0.1, -1) ~ +3.04
    pd2 = PositioningPd(PositioningPdGains())
    pd2.update(0.0, 0.0, -3.0, _target(-1.0, 0.1), DT)
    assert pd2.e_theta == pytest.approx(-(raw + 2 * math.pi), rel=1e-12)
    for th in np.linspace(-20.0, 20.0, 81):
        pd3 = PositioningPd(PositioningPdGains())
        pd3.update(0.3, -0.2, float(th), _target(1.0, 2.0), DT)
        assert -math.pi <= pd3.e_theta <= math.pi


def test_positioning_pd_target_behind_gives_negative_e_s() -> None:
    g = PositioningPdGains()
    pd = PositioningPd(g)
    # heading +x, target 2 m behind and slightly to the left
    vd, _ = pd.update(0.0, 0.0, 0.0, _target(-2.0, 0.2), DT)
    dist = math.hypot(2.0, 0.2)
    assert abs(pd.e_theta) > math.pi / 2
    assert pd.e_s == pytest.approx(-2.0, rel=1e-12)  # dist cos(e_theta) = projection = -2
    assert pd.e_s == pytest.approx(dist * math.cos(pd.e_theta), rel=1e-12)
    assert vd < 0.0  # drives backwards
    # target ahead: positive
    pd.reset()
    pd.update(0.0, 0.0, 0.0, _target(2.0, 0.2), DT)
    assert pd.e_s == pytest.approx(2.0, rel=1e-12)


def test_positioning_pd_stops_inside_the_stop_radius() -> None:
    g = PositioningPdGains(stop_radius_m=0.05)
    pd = PositioningPd(g)
    assert pd.update(0.0, 0.0, 0.4, _target(0.03, 0.03), DT) == (0.0, 0.0)  # 4.2 cm
    assert pd.update(0.0, 0.0, 0.4, _target(0.0, 0.0), DT) == (0.0, 0.0)  # on target
    vd, wd = pd.update(0.0, 0.0, 0.4, _target(0.06, 0.0), DT)  # 6 cm: outside
    assert vd != 0.0 and wd != 0.0
    assert vd == pytest.approx(g.ks * 0.06 * math.cos(-0.4), rel=1e-12)


# --- Kanayama ---------------------------------------------------------------------------------


def test_kanayama_on_the_reference_gives_the_feedforward_exactly() -> None:
    law = Kanayama(KanayamaGains())
    for spec in (ReferenceSpec(kind="lemniscate", centre=(0.5, 2.5), amplitude_m=1.5,
                               period_s=60.0),
                 ReferenceSpec(kind="circle", amplitude_m=1.0, period_s=40.0),
                 ReferenceSpec(kind="sinusoid", amplitude_m=1.0, period_s=30.0)):
        ref = Reference(spec)
        for t in np.linspace(0.0, 60.0, 61):
            s = ref.sample(float(t))
            assert s.speed > 0.01
            vd, wd = law.update(s.x, s.y, s.heading, s, DT)
            assert vd == s.speed
            assert wd == s.turn_rate
            assert (law.e_x, law.e_y, law.e_theta) == (0.0, 0.0, 0.0)


def test_kanayama_corrects_towards_the_reference() -> None:
    g = KanayamaGains(kx=1.0, ky=8.0, kth=3.0)
    law = Kanayama(g)
    s = RefSample(x=0.0, y=0.0, dx=0.3, dy=0.0)  # straight along +x at 0.3 m/s
    # robot 0.1 m to the right of the path (y = -0.1), same heading: turn left
    vd, wd = law.update(0.0, -0.1, 0.0, s, DT)
    assert law.e_y == pytest.approx(0.1)
    assert vd == pytest.approx(0.3, rel=1e-12)
    assert wd == pytest.approx(0.3 * 8.0 * 0.1, rel=1e-12)
    # robot 0.2 m behind: speed up by kx e_x
    vd, wd = law.update(-0.2, 0.0, 0.0, s, DT)
    assert vd == pytest.approx(0.3 + 0.2, rel=1e-12)
    assert wd == pytest.approx(0.0, abs=1e-15)
    # heading 0.3 rad off to the right: v_r cos(e), w = v_r kth sin(e)
    vd, wd = law.update(0.0, 0.0, -0.3, s, DT)
    assert vd == pytest.approx(0.3 * math.cos(0.3), rel=1e-12)
    assert wd == pytest.approx(0.3 * 3.0 * math.sin(0.3), rel=1e-12)


# --- filtered derivative ----------------------------------------------------------------------


def test_filtered_derivative_of_a_ramp_converges_to_the_slope() -> None:
    tau, slope = 0.02, 0.7
    f = FilteredDerivativePair(tau)
    both = [f.update(slope * k * DT + 3.0, -2.0 * slope * k * DT, DT) for k in range(501)]
    out = [a for a, _ in both]
    assert all(b == pytest.approx(-2.0 * a, rel=1e-12, abs=1e-15) for a, b in both)
    assert out[0] == 0.0  # the first sample gives 0
    # error decays by tau/(tau + dt) per step: after one time constant (20 steps)
    # (20/21)^20 = 0.377 of the slope is left (continuous: e^-1 = 0.368)
    assert slope - out[20] == pytest.approx(slope * (20 / 21) ** 20, rel=1e-9)
    assert out[20] == pytest.approx(slope * (1 - math.exp(-1)), rel=0.03)
    # after 500 steps, (20/21)^500 ~ 2.5e-11
    assert out[500] == pytest.approx(slope, rel=1e-9)
    assert all(b >= a for a, b in zip(out, out[1:]))  # monotone approach, no overshoot


def test_filtered_derivative_without_filter_is_the_backward_difference() -> None:
    f = FilteredDerivativePair(0.0)
    f.update(1.0, 2.0, DT)
    assert f.update(1.5, 1.0, DT) == pytest.approx((500.0, -1000.0), rel=1e-12)
    f.reset()
    assert f.values == (0.0, 0.0)
    assert f.update(10.0, -10.0, DT) == (0.0, 0.0)  # primed again, no spike from the reset
    # dt <= 0 (a repeated time stamp) does not divide by zero
    g = FilteredDerivativePair(0.0)
    g.update(0.0, 0.0, DT)
    assert all(math.isfinite(x) for x in g.update(1.0, 1.0, 0.0))


# --- torque guard -----------------------------------------------------------------------------


def test_guard_clips_each_torque() -> None:
    assert guard_torques(3.0, -3.0, 2.0) == (2.0, -2.0, True)
    assert guard_torques(0.5, -1.0, 2.0) == (0.5, -1.0, True)
    assert guard_torques(-2.5, 1.9, 2.0) == (-2.0, 1.9, True)
    assert guard_torques(2.0, -2.0, 2.0) == (2.0, -2.0, True)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_guard_zeroes_both_on_a_non_finite_value(bad: float) -> None:
    assert guard_torques(bad, 0.5, 2.0) == (0.0, 0.0, False)
    assert guard_torques(-1.0, bad, 2.0) == (0.0, 0.0, False)
    assert guard_torques(bad, bad, 2.0) == (0.0, 0.0, False)


# --- dynamic PD baseline ----------------------------------------------------------------------


def _velocity_loop(ctrl, plant: Plant, vd: float, wd: float, t_end: float  # type: ignore[no-untyped-def]
                   ) -> tuple[np.ndarray, np.ndarray]:
    n = int(round(t_end / DT))
    ev, ew = np.empty(n), np.empty(n)
    for k in range(n):
        v, w = plant.body_velocity
        tr, tl = ctrl.update(v, w, vd, wd, 0.0, 0.0, DT)
        plant.step(tr, tl, DT)
        ev[k], ew[k] = vd - v, wd - w
    return ev, ew


def test_pd_stable_form_reaches_its_analytic_steady_state() -> None:
    """On the literal linear plant, tR + tL = tv and tR - tL = tw, so in steady state
    v = bv kv vd / (bv kv - ax_v) and w = bw kw wd / (bw kw - ax_w) (no integral action)."""
    cfg = PdConfig(form="stable")
    plant = Plant(P, PlantOptions(offset_terms=False))
    vd, wd = 0.2, 0.5
    _velocity_loop(PdTorqueController(cfg), plant, vd, wd, 15.0)
    (bv, _), (bw, _) = P.bu
    ax_v, ax_w = P.ax_diag
    v, w = plant.body_velocity
    assert v == pytest.approx(bv * cfg.kv * vd / (bv * cfg.kv - ax_v), rel=1e-4)  # 0.837 vd
    assert w == pytest.approx(bw * cfg.kw * wd / (bw * cfg.kw - ax_w), rel=1e-4)  # 0.865 wd


def test_pd_stable_form_is_stable_and_literal_form_is_not() -> None:
    vd, wd = 0.2, 0.5
    stable = _velocity_loop(PdTorqueController(PdConfig(form="stable")), Plant(P), vd, wd, 6.0)
    literal_plant = Plant(P)
    literal = _velocity_loop(PdTorqueController(PdConfig(form="literal")), literal_plant, vd, wd,
                             6.0)
    s_err = np.hypot(*stable)
    l_err = np.hypot(*literal)
    # stable: the error shrinks, stays bounded by the initial error and settles (to the
    # proportional-only steady error of ~15 %, see the test above)
    assert np.max(s_err) <= s_err[0] + 1e-12
    assert s_err[-1] < 0.3 * s_err[0]
    assert abs(s_err[-1] - s_err[-1001]) < 1e-3
    # literal: the error grows (the loop has a real positive pole), torques saturate
    assert l_err[-1] > 10.0 * l_err[0]
    assert max(abs(t) for t in literal_plant.applied_torque_nm) == pytest.approx(
        P.torque_limit_nm)


def test_pd_literal_form_closed_loop_has_a_positive_pole() -> None:
    """Linearised literal loop (offsets off, derivatives included): M x' = A x with the
    derivative terms on the left. An eigenvalue with positive real part: unstable."""
    c = PdConfig(form="literal")
    ax_v, ax_w = P.ax_diag
    # tR = kv ev + kvd ev', tL = kw ew + kwd ew'; with X_d constant, e = -x (deviation),
    # so x' = Ax x + Bu (-Kp x - Kd x'), i.e. (I + Bu Kd) x' = (Ax - Bu Kp) x
    bu = np.array(P.bu)
    kp = np.diag([c.kv, c.kw])
    kd = np.diag([c.kvd, c.kwd])
    m = np.eye(2) + bu @ kd
    a = np.diag([ax_v, ax_w]) - bu @ kp
    poles = np.linalg.eigvals(np.linalg.solve(m, a))
    assert max(poles.real) > 5.0  # docs/paper.md, Errata, E11: near +10.7 1/s
    assert max(poles.real) == pytest.approx(10.7, abs=0.2)
    stable = np.array([[0.5, 0.5], [0.5, -0.5]])
    poles_s = np.linalg.eigvals(np.linalg.solve(np.eye(2) + bu @ stable @ kd,
                                                np.diag([ax_v, ax_w]) - bu @ stable @ kp))
    assert max(poles_s.real) < 0.0


# --- computed torque --------------------------------------------------------------------------


@pytest.mark.parametrize("offset_terms", [True, False])
def test_computed_torque_gives_the_k_error_dynamics(offset_terms: bool) -> None:
    """On the plant it was built for, U = Bu^-1(-f + Xd' + K e) leaves e' = -K e exactly
    (up to the 1 ms zero-order hold): e(t) = e0 exp(-1.5 t), in both channels, even with
    the nonlinear offset terms."""
    ctrl = ComputedTorqueController(CtConfig(gain_k=(1.5, 1.5)), P, offset_terms)
    plant = Plant(P, PlantOptions(offset_terms=offset_terms), velocity=(0.0, 0.5))
    vd, wd = 0.3, 2.0
    ev, ew = _velocity_loop(ctrl, plant, vd, wd, 3.0)
    t = np.arange(ev.size) * DT
    ev0, ew0 = ev[0], ew[0]
    # hold error: each step e_{k+1} = e_k (1 - K dt + (K dt)^2/2 ...) -> relative O(K^2 dt t/2)
    np.testing.assert_allclose(ev, ev0 * np.exp(-1.5 * t), rtol=0, atol=2e-3 * abs(ev0))
    np.testing.assert_allclose(ew, ew0 * np.exp(-1.5 * t), rtol=0, atol=2e-3 * abs(ew0))
    assert max(abs(x) for x in plant.applied_torque_nm) < P.torque_limit_nm  # never clipped


def test_computed_torque_with_wrong_model_misses_the_k_dynamics() -> None:
    """The check above has teeth: ignoring the offset terms on the full plant leaves a
    visible steady error (M d w^2/M' = 0.39 m/s^2 unmodelled drive on v)."""
    ctrl = ComputedTorqueController(CtConfig(), P, offset_terms=False)
    plant = Plant(P, PlantOptions(offset_terms=True))
    ev, _ = _velocity_loop(ctrl, plant, 0.3, 2.0, 3.0)
    t = np.arange(ev.size) * DT
    assert np.max(np.abs(ev - ev[0] * np.exp(-1.5 * t))) > 0.05 * abs(ev[0])


# --- odometry ---------------------------------------------------------------------------------


def test_odometry_integrates_a_circle_from_wheel_turns() -> None:
    r, track = P.wheel_radius_m, P.track_width_m
    radius, v = 1.2, 0.3
    w = v / radius
    period = 2 * math.pi / w
    n = 2000
    dt = period / n
    odo = Odometry(r, track, pose=(0.5, -0.25, 0.0))
    wr, wl = (v + w * track / 2) / r, (v - w * track / 2) / r
    max_err = 0.0
    for k in range(n + 1):
        t = k * dt
        odo.update(wr * t / (2 * math.pi), wl * t / (2 * math.pi), wr / (2 * math.pi),
                   wl / (2 * math.pi))
        x_exp = 0.5 + radius * math.sin(w * t)
        y_exp = -0.25 + radius * (1 - math.cos(w * t))
        max_err = max(max_err, math.hypot(odo.x - x_exp, odo.y - y_exp))
        assert odo.theta == pytest.approx(w * t, abs=1e-9)
    # midpoint heading: per step the chord is taken as the arc, error R dth^3/24; over a
    # full turn 2 pi R dth^2/24 = 3e-6 m for dth = 2 pi/2000
    assert max_err < 2e-5
    assert odo.v == pytest.approx(v, rel=1e-12)
    assert odo.w == pytest.approx(w, rel=1e-12)
    assert (odo.x, odo.y) == pytest.approx((0.5, -0.25), abs=2e-5)  # back at the start


def test_odometry_from_plant_encoders_follows_the_plant() -> None:
    plant = Plant(P, pose=(1.0, 3.0, math.radians(30.0)),
                  encoder=EncoderSpec(counts_per_rev=8192))
    odo = Odometry(P.wheel_radius_m, P.track_width_m, pose=plant.pose)
    for _ in range(8000):  # 8 s of an arc under constant torques
        (pr, vr), (pl, vl) = plant.read_encoders(DT)
        odo.update(pr, pl, vr, vl)
        plant.step(0.25, 0.15, DT)
    (pr, vr), (pl, vl) = plant.read_encoders(DT)
    odo.update(pr, pl, vr, vl)
    x, y, th = plant.pose
    travelled = math.hypot(x - 1.0, y - 3.0)
    assert travelled > 0.5
    assert abs(th - math.radians(30.0)) > 1.0  # it really turned
    # quantisation: one count is 2 pi r/8192 = 61 um; heading error ~ count/D
    assert math.hypot(odo.x - x, odo.y - y) < 2e-3
    assert odo.theta == pytest.approx(th, abs=2e-3)
    v, w = plant.body_velocity
    assert odo.v == pytest.approx(v, rel=1e-9)
    assert odo.w == pytest.approx(w, rel=1e-9)


def test_odometry_reset_keeps_no_stale_wheel_position() -> None:
    odo = Odometry(0.08, 0.4)
    odo.update(0.0, 0.0, 0.0, 0.0)
    odo.update(5.0, 5.0, 0.0, 0.0)
    assert odo.x == pytest.approx(5.0 * 2 * math.pi * 0.08, rel=1e-12)
    odo.reset((0.0, 0.0, 0.0))
    odo.update(9.0, 9.0, 0.0, 0.0)  # first sample after reset: no jump
    assert (odo.x, odo.y, odo.theta) == (0.0, 0.0, 0.0)


# --- RBF law, eq. (12)-(22): the lean float step against the numpy reference ----------------


class _NumpyRbf:
    """The RBF law as it was written on numpy arrays (eq. 12, 20, 22 with the options):
    the reference the plain-float :class:`RbfTorqueController` is checked against."""

    def __init__(self, cfg: RbfConfig, nominal: RobotParams) -> None:
        self.cfg = cfg
        self.centres = np.array(cfg.centres, dtype=float)
        self.inv_widths = 1.0 / np.array(cfg.widths, dtype=float)
        self.bu_inv = np.linalg.inv(np.array(nominal.bu, dtype=float))
        self.k = np.array(cfg.gain_k, dtype=float)
        self.weights = np.full((cfg.n_units, 2), cfg.initial_weight, dtype=float)
        self.sign = 1.0 if cfg.paper_sign else -1.0

    def features(self, v: float, w: float) -> np.ndarray:
        z = (np.array([v, w]) - self.centres) * self.inv_widths
        return np.exp(np.sum(z * z, axis=1) * -0.5)

    def update(self, v: float, w: float, vd: float, wd: float, dvd: float, dwd: float,
               dt_s: float, adapt: bool = True) -> tuple[float, float]:
        phi = self.features(v, w)
        e = np.array([vd - v, wd - w])
        a = -(phi @ self.weights) + np.array([dvd, dwd]) + self.k * e
        tau = self.bu_inv @ a
        if adapt:
            cfg = self.cfg
            dw = np.outer(phi, e) * (self.sign * cfg.learning_rate * dt_s)
            if cfg.sigma > 0.0:
                self.weights *= 1.0 - cfg.learning_rate * cfg.sigma * dt_s
            self.weights += dw
            if cfg.weight_bound > 0.0:
                n = float(np.linalg.norm(self.weights))
                if n > cfg.weight_bound:
                    self.weights *= cfg.weight_bound / n
        return float(tau[0]), float(tau[1])


@pytest.mark.parametrize("cfg", [
    RbfConfig(),
    RbfConfig(sigma=0.05, initial_weight=0.1),
    RbfConfig(weight_bound=0.8, learning_rate=400.0),
    RbfConfig(paper_sign=True, learning_rate=5.0),
    RbfConfig(centres=((0.0, 0.0), (0.5, -2.0), (-0.1, 0.7)), widths=(0.2, 0.5),
              gain_k=(2.0, 0.7)),
], ids=["default", "sigma", "projection", "paper_sign", "three_units"])
def test_rbf_float_step_equals_the_numpy_reference(cfg: RbfConfig) -> None:
    """Torques, weights, |W| and phi agree to 1e-12 over 3000 steps of random inputs,
    with adaptation on and (every 7th step) off."""
    lean, ref = RbfTorqueController(cfg, P), _NumpyRbf(cfg, P)
    g = np.random.default_rng(3)
    for k in range(3000):
        v, w, vd, wd = (float(x) for x in g.uniform(-1.5, 1.5, 4))
        dvd, dwd = (float(x) for x in g.uniform(-3, 3, 2))
        adapt = k % 7 != 3
        t_lean = lean.update(v, w, vd, wd, dvd, dwd, DT, adapt)
        t_ref = ref.update(v, w, vd, wd, dvd, dwd, DT, adapt)
        assert t_lean == pytest.approx(t_ref, rel=1e-12, abs=1e-12)
        # |W|_F is kept with the rows, not recomputed: it must follow every step
        assert lean.weight_norm == pytest.approx(float(np.linalg.norm(ref.weights)),
                                                 rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(lean.weights, ref.weights, rtol=1e-12, atol=1e-12)
    assert lean.weight_norm == pytest.approx(float(np.linalg.norm(ref.weights)), rel=1e-12)
    np.testing.assert_allclose(lean.features(0.1, -0.4), ref.features(0.1, -0.4), rtol=1e-15)
    assert lean.update_count == sum(1 for k in range(3000) if k % 7 != 3)
    if cfg.weight_bound > 0.0:
        assert lean.weight_norm <= cfg.weight_bound * (1 + 1e-12)


def test_rbf_weights_array_is_a_read_only_view_of_the_state() -> None:
    """``weights`` is a numpy snapshot of W, always current; writing into it fails loudly,
    and load_weights / reset_weights change the state."""
    ctrl = RbfTorqueController(RbfConfig(initial_weight=0.25), P)
    assert ctrl.weights.shape == (6, 2) and np.all(ctrl.weights == 0.25)
    ctrl.update(0.1, 0.2, 0.3, 0.4, 0.0, 0.0, DT)
    w1 = ctrl.weights
    assert not np.all(w1 == 0.25) and ctrl.weight_norm == pytest.approx(np.linalg.norm(w1))
    with pytest.raises(ValueError):
        w1[0, 0] = 1.0
    new = np.arange(12.0).reshape(6, 2)
    ctrl.load_weights(new, 7)
    assert np.array_equal(ctrl.weights, new) and ctrl.update_count == 7
    assert ctrl.weight_norm == pytest.approx(float(np.linalg.norm(new)), rel=1e-15)
    with pytest.raises(ValueError, match="does not fit"):
        ctrl.load_weights(np.zeros((5, 2)))
    ctrl.reset_weights()
    assert np.all(ctrl.weights == 0.25) and ctrl.update_count == 0
    assert ctrl.weight_norm == pytest.approx(float(np.linalg.norm(ctrl.weights)), rel=1e-15)


def test_the_rbf_units_must_end_the_container() -> None:
    """rbf_update runs the units from U_0 to the container's end: a longer container
    (another block after them) is refused where it would be bound, not read as units."""
    from firmware_py.control.rbf_torque import RbfConfig, RbfTorqueController, rbf_update
    from firmware_py.core import jit
    from firmware_py.core.robot import load_robot

    law = RbfTorqueController(RbfConfig(), load_robot("paper"))
    with pytest.raises(ValueError, match="units run to the container's end"):
        law.bind(jit.buffer_for(rbf_update, law.size + 4))
    law.bind(jit.buffer_for(rbf_update, law.size))  # the right length binds
    tau = law.update(0.1, 0.0, 0.2, 0.0, 0.0, 0.0, 1e-3)
    assert all(math.isfinite(x) for x in tau) and law.update_count == 1
