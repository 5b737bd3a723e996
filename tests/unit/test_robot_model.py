"""Robot model: the paper's coefficients from config/robot/paper.yaml, eq. (2) both ways,
and angle wrapping (firmware_py.core.robot)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.core.config import CONFIG_DIR, load
from firmware_py.core.robot import RobotParams, body_from_wheels, wheels_from_body, wrap_angle

PAPER_YAML = CONFIG_DIR / "robot" / "paper.yaml"


@pytest.fixture(scope="module")
def paper() -> RobotParams:
    return load(RobotParams, PAPER_YAML)


# --- the paper's numbers (Section VI.A, eq. 9-10; docs/paper.md, Errata, E6) ------------


def test_paper_yaml_holds_the_papers_parameters(paper: RobotParams) -> None:
    assert paper.wheel_radius_m == 0.08
    assert paper.track_width_m == 0.4
    assert paper.com_offset_m == 0.1
    assert paper.mass_kg == 5.0
    assert paper.yaw_inertia_kgm2 == 0.05
    assert paper.wheel_inertia_kgm2 == 0.0005
    assert paper.half_track_m == pytest.approx(0.2, rel=1e-15)


def test_coefficients_a_b_k1(paper: RobotParams) -> None:
    # A = M r^2/4 + (I_A + M d^2) r^2/(4 R^2) + I0 = 0.008 + 0.004 + 0.0005 = 0.0125
    # B = M r^2/4 - (I_A + M d^2) r^2/(4 R^2)      = 0.008 - 0.004          = 0.004
    assert paper.yaw_inertia_about_axle == pytest.approx(0.1, rel=1e-12)
    assert paper.coeff_a == pytest.approx(0.0125, rel=1e-12)
    assert paper.coeff_b == pytest.approx(0.004, rel=1e-12)
    # K1/A = 0.5 1/s (Section IV.A)
    assert paper.friction_nms_per_rad == pytest.approx(0.00625, rel=1e-12)
    assert paper.friction_nms_per_rad / paper.coeff_a == pytest.approx(0.5, rel=1e-12)


def test_ax_diag_matches_the_notes(paper: RobotParams) -> None:
    ax_v, ax_w = paper.ax_diag
    assert ax_v == pytest.approx(-0.3788, abs=5e-5)
    assert ax_w == pytest.approx(-0.7353, abs=5e-5)
    # the exact fractions: -K1/(A+B) = -0.00625/0.0165, -K1/(A-B) = -0.00625/0.0085
    assert ax_v == pytest.approx(-0.00625 / 0.0165, rel=1e-12)
    assert ax_w == pytest.approx(-0.00625 / 0.0085, rel=1e-12)


def test_bu_matches_the_notes(paper: RobotParams) -> None:
    (b00, b01), (b10, b11) = paper.bu
    assert b00 == pytest.approx(2.424, abs=5e-4)
    assert b01 == pytest.approx(2.424, abs=5e-4)
    assert b10 == pytest.approx(23.53, abs=5e-3)
    assert b11 == pytest.approx(-23.53, abs=5e-3)
    assert b00 == pytest.approx(0.08 / (2 * 0.0165), rel=1e-12)
    assert b10 == pytest.approx(0.08 / (2 * 0.2 * 0.0085), rel=1e-12)
    # Bu must be invertible for the control law U = Bu^-1 (...)
    assert abs(np.linalg.det(np.array(paper.bu))) > 1.0


def test_decoupled_form_equals_the_mass_matrix_form(paper: RobotParams) -> None:
    """[[A, B], [B, A]] wheel form of eq. (7)-(8) mapped to (v, w) gives Ax and Bu."""
    a, b, k1 = paper.coeff_a, paper.coeff_b, paper.friction_nms_per_rad
    r, track = paper.wheel_radius_m, paper.track_width_m
    m_inv = np.linalg.inv(np.array([[a, b], [b, a]]))
    t_body = np.array([[r / 2, r / 2], [r / track, -r / track]])  # (v, w) = T (wR, wL)
    ax = t_body @ (-k1 * m_inv) @ np.linalg.inv(t_body)
    bu = t_body @ m_inv
    np.testing.assert_allclose(ax, np.diag(paper.ax_diag), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(bu, np.array(paper.bu), rtol=1e-12)


def test_payload_changes_mass_and_inertia_only(paper: RobotParams) -> None:
    heavy = paper.with_payload(3.0, 0.03)
    assert heavy.mass_kg == pytest.approx(8.0)
    assert heavy.yaw_inertia_kgm2 == pytest.approx(0.08)
    assert heavy.wheel_radius_m == paper.wheel_radius_m
    assert heavy.coeff_a + heavy.coeff_b == pytest.approx(8.0 * 0.08**2 / 2 + 0.0005, rel=1e-12)
    # the paper_payload60.yaml robot is exactly this one
    shipped = load(RobotParams, CONFIG_DIR / "robot" / "paper_payload60.yaml")
    assert shipped.coeff_a == pytest.approx(heavy.coeff_a, rel=1e-12)
    assert shipped.coeff_b == pytest.approx(heavy.coeff_b, rel=1e-12)


# --- kinematics, eq. (2) corrected ------------------------------------------------------------


R_WHEEL, TRACK = 0.08, 0.4


def test_equal_wheel_speeds_translate() -> None:
    for wheel in (-7.5, -1.0, 0.0, 2.0, 12.5):
        v, w = body_from_wheels(wheel, wheel, R_WHEEL, TRACK)
        assert v == pytest.approx(R_WHEEL * wheel, rel=1e-15, abs=1e-300)
        assert w == 0.0


def test_opposite_wheel_speeds_rotate() -> None:
    for wheel in (-6.0, -0.5, 1.0, 3.0, 10.0):
        v, w = body_from_wheels(wheel, -wheel, R_WHEEL, TRACK)
        assert v == 0.0
        # w = r/D (wR - wL) = 0.08/0.4 * 2 wheel = 0.4 wheel
        assert w == pytest.approx(R_WHEEL / TRACK * 2 * wheel, rel=1e-15)
        assert w == pytest.approx(0.4 * wheel, rel=1e-12)


def test_hand_computed_mixed_case() -> None:
    # wR = 10, wL = 5: v = 0.04 * 15 = 0.6 m/s, w = 0.2 * 5 = 1.0 rad/s
    v, w = body_from_wheels(10.0, 5.0, R_WHEEL, TRACK)
    assert v == pytest.approx(0.6, rel=1e-12)
    assert w == pytest.approx(1.0, rel=1e-12)
    wr, wl = wheels_from_body(0.6, 1.0, R_WHEEL, TRACK)
    assert wr == pytest.approx(10.0, rel=1e-12)
    assert wl == pytest.approx(5.0, rel=1e-12)
    # turning left (w > 0) needs the right wheel faster
    wr, wl = wheels_from_body(0.0, 1.0, R_WHEEL, TRACK)
    assert wr == pytest.approx(2.5, rel=1e-12)
    assert wl == pytest.approx(-2.5, rel=1e-12)


def test_kinematics_round_trip() -> None:
    g = np.random.default_rng(20240601)
    for _ in range(500):
        r = float(g.uniform(0.02, 0.3))
        track = float(g.uniform(0.1, 1.5))
        v, w = float(g.uniform(-2.0, 2.0)), float(g.uniform(-5.0, 5.0))
        wr, wl = wheels_from_body(v, w, r, track)
        v2, w2 = body_from_wheels(wr, wl, r, track)
        assert v2 == pytest.approx(v, rel=1e-12, abs=1e-12)
        assert w2 == pytest.approx(w, rel=1e-12, abs=1e-12)
        wr0, wl0 = float(g.uniform(-20, 20)), float(g.uniform(-20, 20))
        wr2, wl2 = wheels_from_body(*body_from_wheels(wr0, wl0, r, track), r, track)
        assert wr2 == pytest.approx(wr0, rel=1e-12, abs=1e-11)
        assert wl2 == pytest.approx(wl0, rel=1e-12, abs=1e-11)


def test_wheel_rim_speeds_follow_the_body_motion() -> None:
    """Rim speeds r wR, r wL equal the ground speed at each wheel contact, v +- w D/2."""
    wr, wl = wheels_from_body(0.3, -0.7, R_WHEEL, TRACK)
    assert R_WHEEL * wr == pytest.approx(0.3 - 0.7 * 0.2, rel=1e-12)
    assert R_WHEEL * wl == pytest.approx(0.3 + 0.7 * 0.2, rel=1e-12)


# --- wrap_angle --------------------------------------------------------------------------------


def _assert_wrapped(a: float) -> None:
    out = wrap_angle(a)
    assert -math.pi <= out < math.pi, (a, out)
    turns = (a - out) / (2.0 * math.pi)
    # congruent mod 2 pi: an integer number of turns, up to the rounding of a itself
    assert abs(turns - round(turns)) <= 1e-15 * max(1.0, abs(a)) * 4 + 1e-15, (a, out)


def test_wrap_angle_random_values() -> None:
    g = np.random.default_rng(7)
    for a in np.concatenate([g.uniform(-4.0, 4.0, 400), g.uniform(-1000.0, 1000.0, 400)]):
        _assert_wrapped(float(a))


def test_wrap_angle_exact_cases() -> None:
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(1.0) == pytest.approx(1.0, abs=1e-15)
    assert wrap_angle(-1.0) == pytest.approx(-1.0, abs=1e-15)
    assert wrap_angle(3.0) == pytest.approx(3.0, abs=1e-15)
    assert wrap_angle(3.5) == pytest.approx(3.5 - 2 * math.pi, abs=1e-15)
    assert wrap_angle(-3.5) == pytest.approx(-3.5 + 2 * math.pi, abs=1e-15)
    assert wrap_angle(2 * math.pi) == pytest.approx(0.0, abs=1e-15)
    assert wrap_angle(7.0) == pytest.approx(7.0 - 2 * math.pi, abs=1e-14)
    assert wrap_angle(-7.0) == pytest.approx(-7.0 + 2 * math.pi, abs=1e-14)
    assert wrap_angle(101.0) == pytest.approx(101.0 - 16 * 2 * math.pi, abs=1e-12)
    # the half-open interval: +pi maps to -pi, -pi stays
    assert wrap_angle(math.pi) == -math.pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi, abs=1e-15)


@pytest.mark.parametrize("a", [
    0.0, 1e-300, -1e-300, -1e-17, 1e-17, math.pi - 1e-15, -math.pi + 1e-15,
    math.nextafter(math.pi, 10.0), math.nextafter(math.pi, -10.0), -math.pi, math.pi,
    2 * math.pi, -2 * math.pi, 5 * math.pi, -5 * math.pi, 1e6, -1e6,
])
def test_wrap_angle_edge_values(a: float) -> None:
    _assert_wrapped(a)


def test_wrap_angle_just_below_minus_pi() -> None:
    _assert_wrapped(math.nextafter(-math.pi, -10.0))
