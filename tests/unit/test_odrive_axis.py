"""Tests for the transport-agnostic ODrive axis emulation (sim_target.odrive.axis)."""

from __future__ import annotations

import math

import pytest

from sim_target.odrive.axis import (
    AxisConfig,
    AxisError,
    AxisState,
    ControlMode,
    InputMode,
    OdriveAxis,
    ProcedureResult,
    ReadOnlyPropertyError,
)

CL = AxisState.CLOSED_LOOP_CONTROL
IDLE = AxisState.IDLE


def armed_torque_axis(now_s: float = 0.0, **cfg: object) -> OdriveAxis:
    """An axis brought up the way ODrive's ros2_control plugin does it."""
    axis = OdriveAxis(AxisConfig(**cfg))  # type: ignore[arg-type]
    axis.set_controller_mode(ControlMode.TORQUE, InputMode.PASSTHROUGH, now_s)
    axis.clear_errors(now_s)
    assert axis.request_state(CL, now_s) is True
    return axis


def armed_velocity_axis(now_s: float = 0.0, **cfg: object) -> OdriveAxis:
    axis = OdriveAxis(AxisConfig(**cfg))  # type: ignore[arg-type]
    axis.set_controller_mode(ControlMode.VELOCITY, InputMode.PASSTHROUGH, now_s)
    assert axis.request_state(CL, now_s) is True
    return axis


# ---------------------------------------------------------------- arming and torque mode


def test_power_on_defaults() -> None:
    axis = OdriveAxis()
    assert axis.state == IDLE
    assert axis.errors == 0
    assert axis.control_mode == ControlMode.POSITION
    assert axis.input_mode == InputMode.PASSTHROUGH
    assert axis.heartbeat() == (0, 1, 0, True)
    assert axis.update(0.0, 0.0) == 0.0


def test_arm_sequence_and_torque_passthrough_with_clipping() -> None:
    axis = armed_torque_axis(torque_limit_nm=2.0)
    assert axis.state == CL
    assert axis.heartbeat() == (0, 8, 0, True)
    assert axis.set_input_torque(0.75, 0.001)
    assert axis.update(0.001, 0.0) == pytest.approx(0.75)
    assert axis.torque_setpoint_nm == pytest.approx(0.75)
    assert axis.torque_output_nm == pytest.approx(0.75)
    assert axis.set_input_torque(5.0, 0.002)
    assert axis.update(0.002, 0.0) == pytest.approx(2.0)
    assert axis.set_input_torque(-5.0, 0.003)
    assert axis.update(0.003, 0.0) == pytest.approx(-2.0)
    # The setpoint itself is kept unclipped; only the output is limited.
    assert axis.input_torque_nm == -5.0


def test_idle_request_zeroes_output_and_setpoints() -> None:
    axis = armed_torque_axis()
    axis.set_input_torque(1.0, 0.01)
    assert axis.update(0.01, 0.0) == pytest.approx(1.0)
    assert axis.request_state(IDLE, 0.02) is True
    assert axis.state == IDLE
    assert axis.torque_output_nm == 0.0
    assert axis.update(0.03, 0.0) == 0.0
    # Re-arming does not bring back the stale setpoint.
    assert axis.request_state(CL, 0.04)
    assert axis.update(0.05, 0.0) == 0.0


def test_setpoint_given_while_idle_is_cleared_on_arming() -> None:
    axis = OdriveAxis()
    axis.set_controller_mode(ControlMode.TORQUE, InputMode.PASSTHROUGH, 0.0)
    axis.set_input_torque(1.5, 0.0)
    axis.request_state(CL, 0.0)
    assert axis.update(0.001, 0.0) == 0.0


def test_calibration_requests_go_through_the_state_then_idle() -> None:
    for state in (
        AxisState.FULL_CALIBRATION_SEQUENCE,
        AxisState.MOTOR_CALIBRATION,
        AxisState.ENCODER_OFFSET_CALIBRATION,
        AxisState.HOMING,
    ):
        axis = armed_torque_axis(calibration_time_s=0.2)
        assert axis.request_state(state, 0.01) is True
        assert axis.state == state  # what a client waits for
        assert axis.procedure_result == ProcedureResult.BUSY
        assert axis.update(0.1, 0.0) == 0.0
        assert axis.state == state
        axis.advance(0.2100001)
        assert axis.state == IDLE
        assert axis.procedure_result == ProcedureResult.SUCCESS


def test_calibration_time_zero_completes_at_once() -> None:
    axis = armed_torque_axis(calibration_time_s=0.0)
    assert axis.request_state(AxisState.FULL_CALIBRATION_SEQUENCE, 0.01) is True
    assert axis.state == IDLE
    assert axis.procedure_result == ProcedureResult.SUCCESS


def test_idle_request_cancels_a_calibration() -> None:
    axis = armed_torque_axis(calibration_time_s=0.2)
    axis.request_state(AxisState.MOTOR_CALIBRATION, 0.0)
    axis.request_state(IDLE, 0.05)
    assert axis.state == IDLE


def test_unknown_state_and_modes_raise_and_change_nothing() -> None:
    axis = armed_torque_axis()
    with pytest.raises(ValueError):
        axis.request_state(5, 0.01)
    with pytest.raises(ValueError):
        axis.set_controller_mode(9, InputMode.PASSTHROUGH, 0.01)
    with pytest.raises(ValueError):
        axis.set_controller_mode(ControlMode.TORQUE, 9, 0.01)
    assert axis.state == CL
    assert axis.control_mode == ControlMode.TORQUE
    assert axis.request_state(AxisState.UNDEFINED, 0.02) is True
    assert axis.state == CL


def test_voltage_mode_gives_zero_torque() -> None:
    for mode in (ControlMode.VOLTAGE,):
        axis = OdriveAxis()
        axis.set_controller_mode(mode, InputMode.PASSTHROUGH, 0.0)
        axis.request_state(CL, 0.0)
        axis.set_input_torque(1.0, 0.001)
        assert axis.update(0.002, 0.0) == 0.0


# ---------------------------------------------------------------- watchdog


def test_watchdog_expiry_disarms_and_latches() -> None:
    axis = armed_torque_axis(watchdog_timeout_s=0.1)
    axis.set_input_torque(1.0, 0.0)
    assert axis.update(0.05, 0.0) == pytest.approx(1.0)
    assert axis.update(0.1, 0.0) == pytest.approx(1.0)  # exactly at the timeout: still armed
    assert axis.update(0.1001, 0.0) == 0.0
    assert axis.state == IDLE
    assert axis.errors & AxisError.WATCHDOG_TIMER_EXPIRED
    assert axis.disarm_reason == AxisError.WATCHDOG_TIMER_EXPIRED
    assert axis.procedure_result == ProcedureResult.DISARMED
    assert axis.torque_output_nm == 0.0
    err, state, result, _ = axis.heartbeat()
    assert (err, state, result) == (AxisError.WATCHDOG_TIMER_EXPIRED, 1, 3)


def test_late_command_finds_axis_expired_without_intermediate_update() -> None:
    axis = armed_torque_axis(watchdog_timeout_s=0.1)
    axis.set_input_torque(1.0, 0.0)
    # No update between t=0 and t=0.5: the late setpoint must not revive the axis.
    axis.set_input_torque(1.0, 0.5)
    assert axis.state == IDLE
    assert axis.errors & AxisError.WATCHDOG_TIMER_EXPIRED
    assert axis.update(0.5, 0.0) == 0.0


def test_regular_setpoints_keep_the_axis_armed() -> None:
    axis = armed_torque_axis(watchdog_timeout_s=0.1)
    t = 0.0
    for _ in range(1000):
        t += 0.01
        axis.set_input_torque(0.5, t)
        assert axis.update(t, 0.0) == pytest.approx(0.5)
    assert axis.state == CL and axis.errors == 0


def test_feed_watchdog_alone_keeps_armed() -> None:
    axis = armed_torque_axis(watchdog_timeout_s=0.1)
    for k in range(1, 50):
        axis.feed_watchdog(0.05 * k)
        axis.update(0.05 * k, 0.0)
    assert axis.state == CL


def test_watchdog_disabled_never_trips() -> None:
    axis = armed_torque_axis(watchdog_enabled=False)
    assert axis.update(100.0, 0.0) == 0.0
    assert axis.state == CL and axis.errors == 0


def test_watchdog_starts_at_arming_not_before() -> None:
    axis = OdriveAxis(AxisConfig(watchdog_timeout_s=0.1))
    axis.set_controller_mode(ControlMode.TORQUE, InputMode.PASSTHROUGH, 0.0)
    axis.update(5.0, 0.0)  # idle for a long time: nothing to trip
    assert axis.errors == 0
    axis.request_state(CL, 10.0)  # arming counts as a feed
    assert axis.update(10.09, 0.0) == 0.0
    assert axis.state == CL
    axis.update(10.11, 0.0)
    assert axis.state == IDLE


@pytest.mark.parametrize("fed_by_any", [True, False])
@pytest.mark.parametrize("command", ["set_controller_mode", "request_state", "clear_errors"])
def test_feeding_rule_0_5_vs_0_6(fed_by_any: bool, command: str) -> None:
    axis = armed_torque_axis(watchdog_timeout_s=0.1, watchdog_fed_by_any_command=fed_by_any)
    axis.set_input_torque(0.5, 0.0)
    # Only a non-setpoint command after arming at t=0.
    if command == "set_controller_mode":
        axis.set_controller_mode(ControlMode.TORQUE, InputMode.PASSTHROUGH, 0.08)
    elif command == "request_state":
        axis.request_state(CL, 0.08)
    else:
        axis.clear_errors(0.08)
    out = axis.update(0.15, 0.0)
    if fed_by_any:  # 0.5: the command fed it at 0.08
        assert axis.state == CL
        assert axis.errors == 0
        assert out == pytest.approx(0.5)
    else:  # 0.6: nothing fed it since arming at 0.0
        assert axis.state == IDLE
        assert axis.errors == AxisError.WATCHDOG_TIMER_EXPIRED
        assert out == 0.0


@pytest.mark.parametrize("fed_by_any", [True, False])
def test_setpoints_feed_under_both_rules(fed_by_any: bool) -> None:
    axis = armed_velocity_axis(watchdog_timeout_s=0.1, watchdog_fed_by_any_command=fed_by_any)
    axis.set_input_vel(1.0, 0.0, 0.08)
    axis.set_input_torque(0.0, 0.16)
    axis.update(0.24, 0.0)
    assert axis.state == CL


def test_time_going_backwards_is_harmless() -> None:
    axis = armed_velocity_axis(watchdog_enabled=False)
    axis.set_input_vel(1.0, 0.0, 1.0)
    axis.update(1.0, 0.0)
    out = axis.update(0.5, 0.0)  # dt clamps to 0: no integration, no crash
    assert math.isfinite(out)
    assert axis.state == CL


def test_non_finite_time_raises() -> None:
    axis = OdriveAxis()
    with pytest.raises(ValueError):
        axis.update(math.nan, 0.0)
    with pytest.raises(ValueError):
        axis.feed_watchdog(math.inf)


# ---------------------------------------------------------------- errors


def test_latched_error_refuses_rearm_until_cleared() -> None:
    axis = armed_torque_axis(watchdog_timeout_s=0.1)
    axis.update(0.2, 0.0)
    assert axis.errors == AxisError.WATCHDOG_TIMER_EXPIRED
    assert axis.request_state(CL, 0.3) is False
    assert axis.state == IDLE
    assert axis.procedure_result == ProcedureResult.DISARMED
    axis.clear_errors(0.4)
    assert axis.errors == 0 and axis.disarm_reason == 0
    assert axis.state == IDLE  # clearing does not re-arm
    assert axis.request_state(CL, 0.5) is True
    assert axis.state == CL
    assert axis.procedure_result == ProcedureResult.SUCCESS
    axis.set_input_torque(0.3, 0.55)
    assert axis.update(0.56, 0.0) == pytest.approx(0.3)


def test_latched_error_also_refuses_calibration() -> None:
    axis = OdriveAxis()
    axis.inject_error(AxisError.INJECTED_FAULT, 0.0)
    assert axis.request_state(AxisState.FULL_CALIBRATION_SEQUENCE, 0.0) is False
    assert axis.procedure_result == ProcedureResult.DISARMED
    assert axis.request_state(IDLE, 0.0) is True  # IDLE is always accepted


def test_estop_latches() -> None:
    axis = armed_torque_axis()
    axis.set_input_torque(1.0, 0.01)
    axis.update(0.01, 0.0)
    axis.estop(0.02)
    assert axis.state == IDLE
    assert axis.errors == AxisError.ESTOP_REQUESTED
    assert axis.torque_output_nm == 0.0
    assert axis.request_state(CL, 0.03) is False
    axis.clear_errors(0.04)
    assert axis.request_state(CL, 0.05) is True


def test_estop_while_idle_still_latches() -> None:
    axis = OdriveAxis()
    axis.estop(0.0)
    assert axis.errors == AxisError.ESTOP_REQUESTED
    assert axis.disarm_reason == 0  # it was not armed
    assert axis.request_state(CL, 0.0) is False


def test_inject_error_disarms() -> None:
    axis = armed_torque_axis()
    axis.set_input_torque(1.0, 0.01)
    assert axis.update(0.01, 0.0) == pytest.approx(1.0)
    axis.inject_error(AxisError.INJECTED_FAULT, 0.02)
    assert axis.state == IDLE
    assert axis.errors == AxisError.INJECTED_FAULT
    assert axis.disarm_reason == AxisError.INJECTED_FAULT
    assert axis.update(0.03, 0.0) == 0.0
    assert axis.heartbeat()[0] == AxisError.INJECTED_FAULT
    for bad in (0, -1, 1 << 32, 1.5, True):
        with pytest.raises(ValueError):
            axis.inject_error(bad, 0.04)  # type: ignore[arg-type]


def test_errors_accumulate_as_u32_mask() -> None:
    axis = OdriveAxis()
    axis.inject_error(0x8000_0000, 0.0)
    axis.estop(0.0)
    assert axis.errors == 0x8000_0000 | AxisError.ESTOP_REQUESTED
    assert 0 <= axis.errors <= 0xFFFF_FFFF


def test_non_finite_measured_velocity_latches_missing_estimate() -> None:
    axis = armed_velocity_axis()
    axis.set_input_vel(1.0, 0.0, 0.001)
    assert axis.update(0.001, math.nan) == 0.0
    assert axis.state == IDLE
    assert axis.errors == AxisError.MISSING_ESTIMATE


# ---------------------------------------------------------------- non-finite setpoints


def test_non_finite_setpoints_rejected_and_counted() -> None:
    axis = armed_torque_axis()
    assert axis.set_input_torque(0.5, 0.001)
    for bad in (math.nan, math.inf, -math.inf):
        assert axis.set_input_torque(bad, 0.002) is False
    assert axis.set_input_vel(math.nan, 0.0, 0.002) is False
    assert axis.set_input_vel(1.0, math.inf, 0.002) is False
    assert axis.set_input_torque("abc", 0.002) is False  # type: ignore[arg-type]
    assert axis.rejected_setpoints == 6
    out = axis.update(0.003, 0.0)
    assert math.isfinite(out)
    assert out == pytest.approx(0.5)  # the last good setpoint is kept
    assert axis.input_vel_turns_s == 0.0


def test_rejected_setpoints_do_not_feed_the_watchdog() -> None:
    axis = armed_torque_axis(watchdog_timeout_s=0.1, watchdog_fed_by_any_command=False)
    for k in range(1, 20):
        axis.set_input_torque(math.nan, 0.01 * k)
    axis.update(0.2, 0.0)
    assert axis.state == IDLE
    assert axis.errors == AxisError.WATCHDOG_TIMER_EXPIRED


# ---------------------------------------------------------------- velocity mode


def simulate_velocity_loop(
    axis: OdriveAxis,
    setpoint: float,
    duration_s: float,
    *,
    inertia: float = 0.002,
    damping: float = 0.02,
    load_nm: float = 0.0,
    omega0: float = 0.0,
    t0: float = 0.0,
    dt: float = 0.001,
) -> tuple[float, float, float]:
    """Euler-integrate J dw/dt = tau - b w - load; w in turns/s, J in Nm/(turn/s^2).

    Returns (final velocity, final torque, time)."""
    omega = omega0
    t = t0
    tau = 0.0
    for _ in range(round(duration_s / dt)):
        t += dt
        axis.set_input_vel(setpoint, 0.0, t)
        tau = axis.update(t, omega)
        omega += dt / inertia * (tau - damping * omega - load_nm)
    return omega, tau, t


def test_velocity_pi_converges_to_setpoint() -> None:
    axis = armed_velocity_axis()
    damping = 0.02
    omega, tau, _ = simulate_velocity_loop(axis, 3.0, 2.0, damping=damping)
    # A proportional-only loop would settle at kp*w_sp/(kp+b) = 2.885 turns/s (0.115 short);
    # the integrator must remove that error.
    assert omega == pytest.approx(3.0, abs=1e-3)
    assert tau == pytest.approx(damping * 3.0, abs=1e-3)
    assert axis.state == CL


def test_velocity_pi_rejects_constant_load() -> None:
    axis = armed_velocity_axis()
    omega, tau, _ = simulate_velocity_loop(axis, 2.0, 3.0, load_nm=0.5)
    assert omega == pytest.approx(2.0, abs=1e-3)
    assert tau == pytest.approx(0.5 + 0.02 * 2.0, abs=1e-3)


def test_velocity_setpoint_clamped_to_vel_limit() -> None:
    axis = armed_velocity_axis(vel_limit_turns_s=4.0)
    omega, _, _ = simulate_velocity_loop(axis, 50.0, 3.0)
    assert omega == pytest.approx(4.0, abs=1e-2)


def test_velocity_integrator_anti_windup() -> None:
    axis = armed_velocity_axis(watchdog_enabled=False, torque_limit_nm=2.0)
    t = 0.0
    # Stalled rotor for 10 s with a large error: output saturates at the limit.
    for _ in range(10_000):
        t += 0.001
        axis.set_input_vel(8.0, 0.0, t)
        assert axis.update(t, 0.0) == pytest.approx(2.0)
    # The rotor is released and instantly at speed: a wound-up integrator would keep
    # pushing the full 2 Nm; an anti-windup one gives (almost) nothing.
    t += 0.001
    out = axis.update(t, 8.0)
    assert abs(out) < 0.05


def test_velocity_integrator_is_clamped_to_torque_limit() -> None:
    axis = armed_velocity_axis(
        watchdog_enabled=False, torque_limit_nm=1.0, vel_gain_nm_per_turn_s=0.01,
        vel_integrator_gain_nm_per_turn=5.0)
    t = 0.0
    for _ in range(5000):
        t += 0.001
        axis.set_input_vel(0.05, 0.0, t)  # small error: P term never saturates
        axis.update(t, 0.0)
    t += 0.001
    out = axis.update(t, 0.05)  # zero error: the output is the integrator alone
    assert 0.99 <= out <= 1.0
    # The integrator is bounded so it unwinds quickly once the error reverses.
    for _ in range(300):
        t += 0.001
        axis.update(t, 1.05)
    assert axis.torque_output_nm < 0.0


def test_velocity_feed_forward_adds() -> None:
    axis = armed_velocity_axis()
    axis.set_input_vel(0.0, 0.4, 0.001)
    assert axis.update(0.001, 0.0) == pytest.approx(0.4)


def test_control_mode_change_resets_integrator() -> None:
    axis = armed_velocity_axis(watchdog_enabled=False)
    t = 0.0
    for _ in range(200):
        t += 0.001
        axis.set_input_vel(0.2, 0.0, t)
        axis.update(t, 0.0)
    axis.set_controller_mode(ControlMode.TORQUE, InputMode.PASSTHROUGH, t)
    axis.set_controller_mode(ControlMode.VELOCITY, InputMode.PASSTHROUGH, t)
    axis.set_input_vel(0.2, 0.0, t)
    assert axis.update(t, 0.2) == pytest.approx(0.0)


# ---------------------------------------------------------------- input modes and limiter


def test_torque_ramp_input_mode() -> None:
    axis = OdriveAxis(AxisConfig(torque_ramp_rate_nm_s=1.0, watchdog_enabled=False))
    axis.set_controller_mode(ControlMode.TORQUE, InputMode.TORQUE_RAMP, 0.0)
    axis.request_state(CL, 0.0)
    axis.set_input_torque(1.0, 0.0)
    axis.update(0.25, 0.0)
    assert axis.update(0.5, 0.0) == pytest.approx(0.5)
    assert axis.update(2.0, 0.0) == pytest.approx(1.0)


def test_vel_ramp_input_mode() -> None:
    axis = OdriveAxis(AxisConfig(vel_ramp_rate_turns_s2=2.0, watchdog_enabled=False))
    axis.set_controller_mode(ControlMode.VELOCITY, InputMode.VEL_RAMP, 0.0)
    axis.request_state(CL, 0.0)
    axis.set_input_vel(3.0, 0.0, 0.0)
    axis.update(0.5, 0.0)
    assert axis.vel_setpoint_turns_s == pytest.approx(1.0)
    axis.update(5.0, 0.0)
    assert axis.vel_setpoint_turns_s == pytest.approx(3.0)


def test_inactive_input_mode_holds_setpoints() -> None:
    axis = OdriveAxis(AxisConfig(watchdog_enabled=False))
    axis.set_controller_mode(ControlMode.TORQUE, InputMode.INACTIVE, 0.0)
    axis.request_state(CL, 0.0)
    axis.set_input_torque(1.0, 0.0)
    assert axis.update(0.01, 0.0) == 0.0


def test_torque_mode_velocity_limiter() -> None:
    axis = armed_torque_axis(vel_limit_turns_s=10.0, vel_gain_nm_per_turn_s=0.5,
                             watchdog_enabled=False)
    axis.set_input_torque(1.0, 0.0)
    assert axis.update(0.001, 0.0) == pytest.approx(1.0)
    assert axis.update(0.002, 9.0) == pytest.approx(0.5)  # (10 - 9) * 0.5
    assert axis.update(0.003, 10.0) == pytest.approx(0.0)
    assert axis.update(0.004, 11.0) == pytest.approx(-0.5)
    axis.set_input_torque(-1.0, 0.005)
    assert axis.update(0.005, 10.0) == pytest.approx(-1.0)  # braking is allowed

    plain = armed_torque_axis(enable_torque_mode_vel_limit=False, watchdog_enabled=False)
    plain.set_input_torque(1.0, 0.0)
    assert plain.update(0.001, 11.0) == pytest.approx(1.0)


# ---------------------------------------------------------------- configuration


def test_config_validation() -> None:
    for bad in (
        {"torque_limit_nm": 0.0},
        {"torque_limit_nm": math.inf},
        {"watchdog_timeout_s": -0.1},
        {"vel_gain_nm_per_turn_s": math.nan},
        {"vel_limit_turns_s": 0.0},
        {"torque_constant_nm_per_a": 0.0},
    ):
        with pytest.raises(ValueError):
            AxisConfig(**bad)  # type: ignore[arg-type]


def test_config_is_copied() -> None:
    cfg = AxisConfig(torque_limit_nm=1.0)
    axis = OdriveAxis(cfg)
    cfg.torque_limit_nm = 100.0
    axis.config.torque_limit_nm = 100.0
    assert axis.config.torque_limit_nm == 1.0


# ---------------------------------------------------------------- ASCII property view


def test_property_round_trips() -> None:
    axis = OdriveAxis()
    assert axis.read_property("current_state") == "1"
    axis.write_property("controller.config.control_mode", "1", 0.0)
    axis.write_property("controller.config.input_mode", "1", 0.0)
    assert axis.control_mode == ControlMode.TORQUE
    assert axis.read_property("controller.config.control_mode") == "1"
    assert axis.read_property("controller.config.input_mode") == "1"

    axis.write_property("requested_state", "8", 0.0)
    assert axis.read_property("current_state") == "8"
    assert axis.read_property("requested_state") == "0"  # consumed

    axis.write_property("controller.input_torque", "0.25", 0.0)
    assert axis.read_property("controller.input_torque") == "0.250000"  # printf %f
    assert axis.update(0.001, 0.0) == pytest.approx(0.25)

    axis.write_property("motor.config.torque_lim", "0.1", 0.001)
    assert axis.read_property("motor.config.torque_lim") == "0.100000"
    assert axis.update(0.002, 0.0) == pytest.approx(0.1)

    assert float(axis.read_property("motor.config.torque_constant")) == pytest.approx(
        8.27 / 270, abs=5e-7)  # printf %f: 6 decimals
    axis.write_property("motor.config.torque_constant", "0.05", 0.002)
    assert axis.read_property("motor.config.torque_constant") == "0.050000"
    assert float(axis.read_property("motor.current_control.Iq_setpoint")) == pytest.approx(2.0)

    axis.write_property("controller.input_vel", "1.5", 0.003)
    assert axis.read_property("controller.input_vel") == "1.500000"

    for name, text in (
        ("controller.config.vel_gain", "0.3"),
        ("controller.config.vel_integrator_gain", "1.25"),
        ("controller.config.vel_limit", "7.5"),
        ("controller.config.vel_ramp_rate", "4.0"),
        ("controller.config.torque_ramp_rate", "0.5"),
        ("config.watchdog_timeout", "0.25"),
    ):
        axis.write_property(name, text, 0.003)
        assert float(axis.read_property(name)) == float(text)
    assert axis.config.watchdog_timeout_s == 0.25
    assert axis.read_property("controller.trajectory_done") == "1"
    assert "current_state" in axis.property_names()


def test_property_watchdog_enable_and_timeout() -> None:
    axis = armed_torque_axis(watchdog_enabled=False)
    assert axis.read_property("config.enable_watchdog") == "0"
    axis.update(5.0, 0.0)
    assert axis.state == CL
    axis.write_property("config.enable_watchdog", "1", 5.0)  # restarts the timer at 5.0
    assert axis.read_property("config.enable_watchdog") == "1"
    axis.update(5.05, 0.0)
    assert axis.state == CL
    axis.update(5.2, 0.0)
    assert axis.state == IDLE
    assert axis.read_property("error") == str(AxisError.WATCHDOG_TIMER_EXPIRED)
    assert axis.read_property("active_errors") == str(AxisError.WATCHDOG_TIMER_EXPIRED)
    assert axis.read_property("procedure_result") == "3"
    assert axis.read_property("disarm_reason") == str(AxisError.WATCHDOG_TIMER_EXPIRED)


def test_property_writes_do_not_feed_the_watchdog() -> None:
    axis = armed_torque_axis(watchdog_timeout_s=0.1)
    axis.write_property("controller.input_torque", "0.5", 0.08)
    axis.update(0.15, 0.0)
    assert axis.state == IDLE


def test_property_error_write_clears_and_rearm_via_property() -> None:
    axis = armed_torque_axis()
    axis.inject_error(AxisError.INJECTED_FAULT, 0.01)
    assert axis.read_property("error") == "1024"
    axis.write_property("requested_state", "8", 0.02)  # refused silently, like the drive
    assert axis.read_property("current_state") == "1"
    with pytest.raises(ValueError):
        axis.write_property("error", "5", 0.03)
    axis.write_property("error", "0", 0.03)
    assert axis.read_property("error") == "0"
    axis.write_property("requested_state", "8", 0.04)
    assert axis.read_property("current_state") == "8"
    axis.write_property("requested_state", "1", 0.05)
    assert axis.read_property("current_state") == "1"


def test_property_errors() -> None:
    axis = OdriveAxis()
    for name in ("nonexistent", "axis0.current_state", "", "controller.config"):
        with pytest.raises(KeyError):
            axis.read_property(name)
        with pytest.raises(KeyError):
            axis.write_property(name, "1", 0.0)
    for name in ("current_state", "active_errors", "procedure_result",
                 "controller.torque_setpoint"):
        with pytest.raises(ReadOnlyPropertyError):
            axis.write_property(name, "1", 0.0)
        assert not axis.is_property_writable(name)
    assert axis.is_property_writable("controller.input_torque")

    bad_values = (
        ("controller.config.control_mode", "9"),
        ("controller.config.control_mode", "torque"),
        ("controller.config.input_mode", "9"),
        ("requested_state", "5"),
        ("requested_state", "x"),
        ("motor.config.torque_lim", "-1"),
        ("motor.config.torque_lim", "inf"),
        ("motor.config.torque_constant", "0"),
        ("config.watchdog_timeout", "0"),
        ("config.enable_watchdog", "maybe"),
        ("controller.config.vel_gain", "-0.1"),
        ("controller.config.vel_limit", "abc"),
    )
    before = {name: axis.read_property(name) for name, _ in bad_values}
    for name, text in bad_values:
        with pytest.raises(ValueError):
            axis.write_property(name, text, 0.0)
    assert {name: axis.read_property(name) for name, _ in bad_values} == before


def test_property_non_finite_setpoint_rejected_and_counted() -> None:
    axis = armed_torque_axis()
    axis.write_property("controller.input_torque", "0.5", 0.0)
    for text in ("nan", "inf", "-inf"):
        with pytest.raises(ValueError):
            axis.write_property("controller.input_torque", text, 0.0)
    with pytest.raises(ValueError):
        axis.write_property("controller.input_vel", "nan", 0.0)
    assert axis.rejected_setpoints == 4
    assert axis.read_property("controller.input_torque") == "0.500000"


# ---------------------------------------------------------------- position cascade, trajectories


def _integrate(traj: object, dt: float = 1e-4) -> tuple[float, float]:
    """Integrate the velocity of a trajectory; returns (end position, largest |jump|)."""
    from sim_target.odrive.trajectory import Trapezoid

    assert isinstance(traj, Trapezoid)
    x, worst = traj.start_pos, 0.0
    steps = int(traj.duration_s / dt) + 1
    for k in range(steps):
        pos, vel, _ = traj.at(k * dt)
        worst = max(worst, abs(pos - x))
        x = pos + vel * dt
    return traj.at(traj.duration_s + 1.0)[0], worst


@pytest.mark.parametrize(("x0", "v0", "x1"), [
    (0.0, 0.0, 2.0),     # accelerate, cruise, decelerate
    (0.0, 0.0, 0.1),     # too short to reach the cruise velocity: a triangle
    (1.0, 0.0, -3.0),    # backwards
    (0.0, 0.8, 0.05),    # moving towards the goal too fast to stop before it
    (0.0, -0.5, 1.0),    # moving away from the goal first
])
def test_trapezoid_ends_at_rest_at_the_goal_within_limits(x0: float, v0: float,
                                                          x1: float) -> None:
    from sim_target.odrive.trajectory import Trapezoid

    traj = Trapezoid.plan(x0, v0, x1, 1.0, 2.0, 2.0)
    end, worst_jump = _integrate(traj)
    assert end == x1
    pos, vel, acc = traj.at(traj.duration_s)
    assert pos == pytest.approx(x1, abs=1e-9) and vel == pytest.approx(0.0, abs=1e-9)
    assert worst_jump < 1e-3  # positions follow from the velocities (continuous)
    for k in range(200):
        _, v, a = traj.at(k * traj.duration_s / 200)
        assert abs(v) <= max(1.0, abs(v0)) + 1e-9 and abs(a) <= 2.0 + 1e-9


def test_position_cascade_gains_and_vel_limit() -> None:
    axis = OdriveAxis(AxisConfig(pos_gain=20.0, vel_gain_nm_per_turn_s=0.5,
                                 vel_integrator_gain_nm_per_turn=0.0, vel_limit_turns_s=2.0,
                                 torque_limit_nm=100.0))
    axis.observe_position(0.0)
    axis.set_controller_mode(ControlMode.POSITION, InputMode.PASSTHROUGH, 0.0)
    axis.request_state(CL, 0.0)
    axis.set_input_pos(0.05, 0.0, 0.0, 0.0)
    # vel demand 20 * 0.05 = 1 turn/s, torque 0.5 * (1 - 0) Nm
    assert axis.update(0.001, 0.0) == pytest.approx(0.5)
    axis.set_input_pos(1.0, 0.0, 0.0, 0.001)
    # demand 20 turns/s, clamped to vel_limit 2: torque 0.5 * 2
    assert axis.update(0.002, 0.0) == pytest.approx(1.0)
    axis.set_input_pos(1.0, 0.0, 0.25, 0.002)  # torque feed-forward adds
    assert axis.update(0.003, 0.0) == pytest.approx(1.25)


def test_position_integrator_decays_while_saturated() -> None:
    axis = OdriveAxis(AxisConfig(pos_gain=20.0, vel_gain_nm_per_turn_s=1.0,
                                 vel_integrator_gain_nm_per_turn=10.0, torque_limit_nm=0.5))
    axis.observe_position(0.0)
    axis.set_controller_mode(ControlMode.POSITION, InputMode.PASSTHROUGH, 0.0)
    axis.request_state(CL, 0.0)
    axis.set_input_pos(0.01, 0.0, 0.0, 0.0)  # demand 0.2 turn/s: torque 0.2, not limited
    for k in range(1, 11):
        axis.update(k * 0.001, 0.0)
    grown = axis.vel_integrator_nm
    assert grown == pytest.approx(10 * 10.0 * 0.001 * 0.2)
    axis.set_input_pos(5.0, 0.0, 0.0, 0.01)  # saturated from now on
    axis.update(0.011, 0.0)
    assert axis.vel_integrator_nm == pytest.approx(grown * 0.99)
    assert axis.torque_output_nm == 0.5


def test_set_absolute_position_shifts_estimate_and_setpoints() -> None:
    axis = armed_velocity_axis()
    axis.observe_position(3.0)
    axis.set_absolute_position(10.0, 0.001)
    assert axis.pos_estimate_turns == 10.0 and axis.pos_offset_turns == 7.0
    axis.observe_position(3.5)
    assert axis.pos_estimate_turns == 10.5
    with pytest.raises(ValueError):
        axis.set_absolute_position(math.nan, 0.002)


def test_limits_and_gains_setters_validate() -> None:
    axis = OdriveAxis()
    axis.set_limits(3.0, 20.0, 0.0)
    cfg = axis.config
    assert (cfg.vel_limit_turns_s, cfg.current_limit_a) == (3.0, 20.0)
    assert axis.effective_torque_limit_nm == pytest.approx(min(2.0, 20.0 * 8.27 / 270.0))
    for bad in ((0.0, 1.0), (1.0, -1.0), (math.inf, 1.0)):
        with pytest.raises(ValueError):
            axis.set_limits(*bad, 0.0)
    assert axis.config.vel_limit_turns_s == 3.0
    with pytest.raises(ValueError):
        axis.set_vel_gains(-1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        axis.set_traj_accel_limits(0.0, 1.0, 0.0)


@pytest.mark.parametrize("fw", ["0.5", "0.6"])
def test_error_bits_follow_the_firmware_line(fw: str) -> None:
    from sim_target.odrive.errors import ERROR_BITS

    axis = OdriveAxis(AxisConfig(fw=fw, watchdog_timeout_s=0.1))
    axis.set_controller_mode(ControlMode.TORQUE, InputMode.PASSTHROUGH, 0.0)
    axis.request_state(CL, 0.0)
    axis.update(0.2, 0.0)
    assert axis.errors == ERROR_BITS[fw]["watchdog"]
    axis.estop(0.3)
    assert axis.errors == ERROR_BITS[fw]["watchdog"] | ERROR_BITS[fw]["estop"]
    assert ERROR_BITS["0.5"]["watchdog"] == 0x800 and ERROR_BITS["0.6"]["estop"] == 0x0200_0000


def test_reboot_restores_saved_or_factory_configuration() -> None:
    axis = armed_velocity_axis()
    axis.estop(0.01)
    axis.set_pos_gain(5.0, 0.01)
    axis.reboot(0, 0.02)  # plain reboot: the saved (= initial) configuration
    assert axis.state == IDLE and axis.errors == 0 and axis.config.pos_gain == 20.0
    assert axis.control_mode == ControlMode.POSITION
    axis.set_pos_gain(5.0, 0.03)
    axis.set_controller_mode(ControlMode.VELOCITY, InputMode.VEL_RAMP, 0.03)
    axis.reboot(1, 0.04)  # save, then reboot
    assert axis.config.pos_gain == 5.0 and axis.control_mode == ControlMode.VELOCITY
    assert axis.input_mode == InputMode.VEL_RAMP
    axis.reboot(2, 0.05)  # erase
    assert axis.config.pos_gain == 20.0 and axis.control_mode == ControlMode.POSITION
    with pytest.raises(ValueError):
        axis.reboot(3, 0.06)
