"""ODrive's controller for one emulated axis: input modes move the setpoints, the control
mode turns them into a torque.

Control modes (:class:`ControlMode`): TORQUE (1), VELOCITY (2), POSITION (3) as ODrive's
cascade (position P -> velocity PI -> torque, ``pos_gain``, ``vel_gain``,
``vel_integrator_gain``, the velocity demand clamped to ``vel_limit``, the integrator
decaying by 1 % per update while the torque saturates). VOLTAGE (0) gives zero torque.

Input modes (:class:`InputMode`): INACTIVE (hold setpoints), PASSTHROUGH, VEL_RAMP,
POS_FILTER (critically damped second-order filter, ``input_filter_bandwidth_hz``),
TRAP_TRAJ (trapezoidal moves with ``trajectory_done``), TORQUE_RAMP; MIX_CHANNELS, MIRROR
and TUNING hold the setpoints.

Units follow ODrive: turns, turns/s, Nm, s.
"""

from __future__ import annotations

import math

from hal.odrive.firmware import ControlMode, InputMode
from sim_target.odrive.axis_config import AxisConfig
from sim_target.odrive.estimate import PositionEstimate
from sim_target.odrive.numeric import clamp, is_finite_number, move_toward
from sim_target.odrive.trajectory import Trapezoid

__all__ = ["Controller", "parse_control_mode", "parse_input_mode"]


def parse_control_mode(mode: int) -> ControlMode:
    """``mode`` as a :class:`ControlMode` (``ValueError`` for an unknown value)."""
    try:
        return ControlMode(int(mode))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"unknown control mode {mode!r}") from exc


def parse_input_mode(mode: int) -> InputMode:
    """``mode`` as an :class:`InputMode` (``ValueError`` for an unknown value)."""
    try:
        return InputMode(int(mode))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"unknown input mode {mode!r}") from exc


class Controller:
    """The inputs, setpoints, velocity integrator and trajectory of one axis.

    Reads its gains and limits from ``config`` and the position from ``estimate`` at each
    call (both are shared with the axis). Inputs are what the host sent; setpoints are what
    the input mode made of them.

    Attributes:
        control_mode, input_mode: The current modes.
        input_torque, input_vel, input_pos: Last accepted inputs [Nm, turns/s, turns].
        torque_setpoint, vel_setpoint, pos_setpoint: Setpoints after the input mode.
        integrator: Velocity integrator [Nm].
        torque_output: Torque [Nm] of the last :meth:`output_torque` (0 after a reset).
        trajectory_done: False while a TRAP_TRAJ move is under way.
        rejected_setpoints: Setpoints refused because a value was not a finite number
            (kept across :meth:`power_up`).
    """

    def __init__(self, config: AxisConfig, estimate: PositionEstimate) -> None:
        self._cfg = config
        self._estimate = estimate
        self.rejected_setpoints = 0
        self.power_up()

    def power_up(self) -> None:
        """The controller after power-up: the configured modes, inputs and setpoints zero,
        the position setpoint at the position estimate."""
        cfg = self._cfg
        self.control_mode = ControlMode(cfg.initial_control_mode)
        self.input_mode = InputMode(cfg.initial_input_mode)
        self.input_torque = 0.0
        self.input_vel = 0.0
        self.input_pos = self._estimate.pos_turns
        self.pos_setpoint = self.input_pos
        self.torque_setpoint = 0.0
        self.vel_setpoint = 0.0
        self.integrator = 0.0
        self.torque_output = 0.0
        self._traj: Trapezoid | None = None
        self._traj_t0 = 0.0
        self.trajectory_done = True

    def reset(self) -> None:
        """Zero the output, integrator, inputs and internal setpoints (on arming and
        disarming); the position input and setpoint go to the position estimate."""
        self.torque_output = 0.0
        self.integrator = 0.0
        self.input_torque = 0.0
        self.input_vel = 0.0
        self.torque_setpoint = 0.0
        self.vel_setpoint = 0.0
        self.input_pos = self.pos_setpoint = self._estimate.pos_turns
        self._traj = None
        self.trajectory_done = True

    # ------------------------------------------------------------------ inputs

    def set_modes(self, control_mode: ControlMode, input_mode: InputMode) -> None:
        """Switch modes; a new control mode resets the integrator, a new input mode ends
        a trajectory."""
        if control_mode != self.control_mode:
            self.integrator = 0.0
        if input_mode != self.input_mode:
            self._traj = None
            self.trajectory_done = True
        self.control_mode = control_mode
        self.input_mode = input_mode

    def set_input_torque(self, torque_nm: float) -> bool:
        """Set the torque input [Nm]; a value that is not finite is refused (counted)."""
        if not is_finite_number(torque_nm):
            self.rejected_setpoints += 1
            return False
        self.input_torque = float(torque_nm)
        return True

    def set_input_vel(self, vel_turns_s: float, torque_ff_nm: float) -> bool:
        """Set the velocity [turns/s] and torque [Nm] inputs; refused (counted) unless both
        are finite."""
        if not (is_finite_number(vel_turns_s) and is_finite_number(torque_ff_nm)):
            self.rejected_setpoints += 1
            return False
        self.input_vel = float(vel_turns_s)
        self.input_torque = float(torque_ff_nm)
        return True

    def set_input_pos(self, pos_turns: float, vel_ff_turns_s: float, torque_ff_nm: float,
                      now_s: float) -> bool:
        """Set the position [turns] input and its feed-forwards [turns/s, Nm]; refused
        (counted) unless all are finite. In TRAP_TRAJ a new move starts at ``now_s``."""
        if not all(is_finite_number(v) for v in (pos_turns, vel_ff_turns_s, torque_ff_nm)):
            self.rejected_setpoints += 1
            return False
        self.input_pos = float(pos_turns)
        self.input_vel = float(vel_ff_turns_s)
        self.input_torque = float(torque_ff_nm)
        if self.input_mode == InputMode.TRAP_TRAJ:
            self.plan_trajectory(now_s)
        return True

    def shift_position(self, shift_turns: float) -> None:
        """Move the position input and setpoint by ``shift_turns`` (the estimate moved)."""
        self.input_pos += shift_turns
        self.pos_setpoint += shift_turns

    def plan_trajectory(self, now_s: float) -> None:
        """Start a TRAP_TRAJ move from the current setpoints to ``input_pos`` at ``now_s``."""
        cfg = self._cfg
        self._traj = Trapezoid.plan(self.pos_setpoint, self.vel_setpoint, self.input_pos,
                                    cfg.traj_vel_limit_turns_s, cfg.traj_accel_limit_turns_s2,
                                    cfg.traj_decel_limit_turns_s2)
        self._traj_t0 = float(now_s)
        self.trajectory_done = False

    # ------------------------------------------------------------------ one update

    def output_torque(self, vel: float, dt: float, now_s: float) -> float:
        """One update: move the setpoints by the input mode, run the control mode with the
        measured velocity ``vel`` [turns/s] over ``dt`` [s], and return the torque [Nm]
        clipped to the effective torque limit (0 if the demand is not finite)."""
        self._advance_setpoints(dt, now_s)
        torque = self._control_law(vel, dt)
        limit = self._cfg.effective_torque_limit_nm
        torque = clamp(torque, -limit, limit) if math.isfinite(torque) else 0.0
        self.torque_output = torque
        return torque

    def _advance_setpoints(self, dt: float, now_s: float) -> None:
        """Move the internal setpoints toward the inputs according to the input mode."""
        mode = self.input_mode
        cfg = self._cfg
        if mode == InputMode.PASSTHROUGH:
            self.pos_setpoint = self.input_pos
            self.vel_setpoint = self.input_vel
            self.torque_setpoint = self.input_torque
        elif mode == InputMode.POS_FILTER:
            # Critically damped second-order filter of input_pos (ODrive's bandwidth rule:
            # ki = 2 * bw, kp = ki^2 / 4, bw at most a quarter of the update rate).
            bw = cfg.input_filter_bandwidth_hz
            if dt > 0.0:
                bw = min(bw, 0.25 / dt)
            ki = 2.0 * bw
            kp = 0.25 * ki * ki
            accel = (kp * (self.input_pos - self.pos_setpoint)
                     + ki * (self.input_vel - self.vel_setpoint))
            self.torque_setpoint = accel * cfg.inertia_nm_per_turn_s2 + self.input_torque
            self.vel_setpoint += dt * accel
            self.pos_setpoint += dt * self.vel_setpoint
        elif mode == InputMode.TRAP_TRAJ:
            self._follow_trajectory(now_s)
        elif mode == InputMode.VEL_RAMP:
            vlim = cfg.vel_limit_turns_s
            target = clamp(self.input_vel, -vlim, vlim)
            self.vel_setpoint = move_toward(
                self.vel_setpoint, target, cfg.vel_ramp_rate_turns_s2 * dt)
            self.torque_setpoint = self.input_torque
        elif mode == InputMode.TORQUE_RAMP:
            self.torque_setpoint = move_toward(
                self.torque_setpoint, self.input_torque, cfg.torque_ramp_rate_nm_s * dt)
        # INACTIVE, MIX_CHANNELS, MIRROR, TUNING: hold the setpoints.

    def _follow_trajectory(self, now_s: float) -> None:
        """TRAP_TRAJ: the setpoints of the move at ``now_s``; at its end, rest at the goal."""
        traj = self._traj
        if traj is None:
            return
        t = max(0.0, now_s - self._traj_t0)
        pos, vel, acc = traj.at(t)
        self.pos_setpoint, self.vel_setpoint = pos, vel
        self.torque_setpoint = acc * self._cfg.inertia_nm_per_turn_s2
        if t >= traj.duration_s:
            self._traj = None
            self.trajectory_done = True
            self.pos_setpoint, self.vel_setpoint = traj.end_pos, 0.0
            self.torque_setpoint = 0.0

    def _control_law(self, vel: float, dt: float) -> float:
        """Unclipped torque demand [Nm] for the current control mode."""
        if self.control_mode == ControlMode.POSITION:
            return self._position_loop(vel, dt)
        if self.control_mode == ControlMode.TORQUE:
            cfg = self._cfg
            torque = self.torque_setpoint
            if cfg.enable_torque_mode_vel_limit:
                kp = cfg.vel_gain_nm_per_turn_s
                t_max = (cfg.vel_limit_turns_s - vel) * kp
                t_min = (-cfg.vel_limit_turns_s - vel) * kp
                torque = clamp(torque, t_min, t_max)
            return torque
        if self.control_mode == ControlMode.VELOCITY:
            return self._velocity_loop(vel, dt)
        return 0.0

    def _position_loop(self, vel: float, dt: float) -> float:
        """ODrive's cascade: position P -> velocity PI -> torque. The velocity demand is
        clamped to +-vel_limit; the integrator decays by 1 % per update while the torque is
        saturated (the firmware's anti-windup) and integrates otherwise."""
        cfg = self._cfg
        limit = cfg.effective_torque_limit_nm
        vlim = cfg.vel_limit_turns_s
        vel_des = self.vel_setpoint + cfg.pos_gain * (
            self.pos_setpoint - self._estimate.pos_turns)
        vel_des = clamp(vel_des, -vlim, vlim)
        err = vel_des - vel
        torque = self.torque_setpoint + cfg.vel_gain_nm_per_turn_s * err + self.integrator
        if abs(torque) > limit:
            self.integrator *= 0.99
        else:
            self.integrator += cfg.vel_integrator_gain_nm_per_turn * dt * err
        ilim = cfg.vel_integrator_limit_nm
        self.integrator = clamp(self.integrator, -ilim, ilim)
        return torque

    def _velocity_loop(self, vel: float, dt: float) -> float:
        """Velocity PI with the torque setpoint as feed-forward; the integrator holds while
        the output is saturated in the direction of the error."""
        cfg = self._cfg
        limit = cfg.effective_torque_limit_nm
        vlim = cfg.vel_limit_turns_s
        err = clamp(self.vel_setpoint, -vlim, vlim) - vel
        p_term = cfg.vel_gain_nm_per_turn_s * err
        ff = self.torque_setpoint
        held = clamp(self.integrator, -limit, limit)
        candidate = clamp(held + cfg.vel_integrator_gain_nm_per_turn * err * dt, -limit, limit)
        unsat = p_term + candidate + ff
        saturated_with_error = abs(unsat) > limit and unsat * err > 0.0
        self.integrator = held if saturated_with_error else candidate
        ilim = cfg.vel_integrator_limit_nm
        self.integrator = clamp(self.integrator, -ilim, ilim)
        return p_term + self.integrator + ff
