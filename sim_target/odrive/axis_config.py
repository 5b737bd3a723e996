"""Configuration of one emulated ODrive axis: the drive's settings that the model uses.

Each field names the ODrive property it stands for (``motor.config.torque_lim``,
``controller.config.vel_gain`` ...). Units follow ODrive: turns, turns/s, Nm, A, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hal.odrive.firmware import ControlMode, InputMode
from sim_target.odrive.numeric import require_finite

__all__ = ["AxisConfig"]


@dataclass
class AxisConfig:
    """Static configuration of one emulated axis.

    Attributes:
        torque_limit_nm: Symmetric output torque limit [Nm] (``motor.config.torque_lim``),
            finite and > 0.
        watchdog_enabled: Whether the watchdog is active (``config.enable_watchdog``).
        watchdog_timeout_s: Watchdog timeout [s] (``config.watchdog_timeout``), > 0. The axis
            trips when strictly more than this has elapsed since the last feed.
        vel_gain_nm_per_turn_s: Velocity loop proportional gain [Nm/(turn/s)]
            (``controller.config.vel_gain``), >= 0. Also scales the torque-mode velocity
            limiter, as on the real drive.
        vel_integrator_gain_nm_per_turn: Velocity loop integral gain [Nm/turn], i.e.
            [Nm/(turn/s)/s] (``controller.config.vel_integrator_gain``), >= 0.
        vel_limit_turns_s: Velocity limit [turns/s] (``controller.config.vel_limit``), > 0.
            Clamps the velocity setpoint; in torque mode see ``enable_torque_mode_vel_limit``.
        watchdog_fed_by_any_command: True (0.5.x behaviour): every accepted command addressed
            to the axis feeds the watchdog (``set_input_torque``, ``set_input_vel``,
            ``set_controller_mode``, ``request_state``, ``clear_errors``, ``feed_watchdog``).
            False (0.6 behaviour): only setpoints feed it (``set_input_torque``,
            ``set_input_vel``, ``feed_watchdog``). Feedback requests never feed it: the
            front-ends simply do not call any feeding method for them.
        torque_constant_nm_per_a: Motor torque constant [Nm/A]
            (``motor.config.torque_constant``), > 0; default 8.27/270 (a 270 KV motor).
            Only used to report currents.
        vel_ramp_rate_turns_s2: Velocity setpoint slew rate in VEL_RAMP input mode
            [turns/s^2] (``controller.config.vel_ramp_rate``), >= 0.
        torque_ramp_rate_nm_s: Torque setpoint slew rate in TORQUE_RAMP input mode [Nm/s]
            (``controller.config.torque_ramp_rate``), >= 0.
        enable_torque_mode_vel_limit: In TORQUE mode, limit the torque to
            ``[(-vel_limit - vel) * vel_gain, (vel_limit - vel) * vel_gain]`` like the real
            drive (``controller.config.enable_torque_mode_vel_limit``). With the defaults this
            only bites above about 6 turns/s.
        pos_gain: Position loop gain [(turns/s)/turn] (``controller.config.pos_gain``).
        initial_control_mode, initial_input_mode: Modes at power-up and after a reboot
            (``controller.config.control_mode`` / ``input_mode`` as saved on the board).
        current_limit_a: ``motor.config.current_lim`` [A], or None for "no tighter than
            ``torque_limit_nm``": the output is limited to
            ``min(torque_limit, current_limit * torque_constant)``.
        traj_vel_limit_turns_s, traj_accel_limit_turns_s2, traj_decel_limit_turns_s2:
            ``trap_traj.config.vel_limit`` / ``accel_limit`` / ``decel_limit`` (TRAP_TRAJ).
        inertia_nm_per_turn_s2: ``controller.config.inertia`` [Nm/(turn/s^2)]: torque
            feed-forward of the POS_FILTER and TRAP_TRAJ accelerations.
        input_filter_bandwidth_hz: ``controller.config.input_filter_bandwidth`` [1/s]
            (POS_FILTER).
        calibration_time_s: How long a calibration-type state lasts [s] before the axis
            returns to IDLE (a real board takes seconds; the states a client waits for are
            gone through all the same).
        vel_integrator_limit_nm: ``controller.config.vel_integrator_limit`` [Nm]: the
            velocity integrator is clamped to +-this (inf, the default: no clamp).
        fw: Firmware line, ``"0.5"`` or ``"0.6"``: which error bits are latched.
    """

    torque_limit_nm: float = 2.0
    watchdog_enabled: bool = True
    watchdog_timeout_s: float = 0.1
    vel_gain_nm_per_turn_s: float = 0.5
    vel_integrator_gain_nm_per_turn: float = 2.0
    vel_limit_turns_s: float = 10.0
    watchdog_fed_by_any_command: bool = True
    torque_constant_nm_per_a: float = 8.27 / 270.0
    vel_ramp_rate_turns_s2: float = 1.0
    torque_ramp_rate_nm_s: float = 0.01
    enable_torque_mode_vel_limit: bool = True
    pos_gain: float = 20.0
    initial_control_mode: int = 3
    initial_input_mode: int = 1
    current_limit_a: float | None = None
    traj_vel_limit_turns_s: float = 2.0
    traj_accel_limit_turns_s2: float = 0.5
    traj_decel_limit_turns_s2: float = 0.5
    inertia_nm_per_turn_s2: float = 0.0
    input_filter_bandwidth_hz: float = 2.0
    calibration_time_s: float = 0.2
    vel_integrator_limit_nm: float = math.inf
    fw: str = "0.6"

    def __post_init__(self) -> None:
        """Validate the numeric fields (``ValueError`` on a bad value)."""
        self.torque_limit_nm = require_finite(
            "torque_limit_nm", self.torque_limit_nm, minimum=0.0, strictly=True)
        self.watchdog_timeout_s = require_finite(
            "watchdog_timeout_s", self.watchdog_timeout_s, minimum=0.0, strictly=True)
        self.vel_gain_nm_per_turn_s = require_finite(
            "vel_gain_nm_per_turn_s", self.vel_gain_nm_per_turn_s, minimum=0.0)
        self.vel_integrator_gain_nm_per_turn = require_finite(
            "vel_integrator_gain_nm_per_turn", self.vel_integrator_gain_nm_per_turn, minimum=0.0)
        self.vel_limit_turns_s = require_finite(
            "vel_limit_turns_s", self.vel_limit_turns_s, minimum=0.0, strictly=True)
        self.torque_constant_nm_per_a = require_finite(
            "torque_constant_nm_per_a", self.torque_constant_nm_per_a, minimum=0.0, strictly=True)
        self.vel_ramp_rate_turns_s2 = require_finite(
            "vel_ramp_rate_turns_s2", self.vel_ramp_rate_turns_s2, minimum=0.0)
        self.torque_ramp_rate_nm_s = require_finite(
            "torque_ramp_rate_nm_s", self.torque_ramp_rate_nm_s, minimum=0.0)
        for name in ("pos_gain", "traj_vel_limit_turns_s", "traj_accel_limit_turns_s2",
                     "traj_decel_limit_turns_s2", "inertia_nm_per_turn_s2",
                     "input_filter_bandwidth_hz", "calibration_time_s"):
            setattr(self, name, require_finite(name, getattr(self, name), minimum=0.0))
        lim = float(self.vel_integrator_limit_nm)
        if math.isnan(lim) or lim < 0.0:
            raise ValueError(f"vel_integrator_limit_nm must be >= 0 (inf: none), got {lim!r}")
        self.vel_integrator_limit_nm = lim
        if self.current_limit_a is not None:
            self.current_limit_a = require_finite(
                "current_limit_a", self.current_limit_a, minimum=0.0, strictly=True)
        ControlMode(self.initial_control_mode)
        InputMode(self.initial_input_mode)
        if self.fw not in ("0.5", "0.6"):
            raise ValueError(f"fw must be '0.5' or '0.6', got {self.fw!r}")
        self.watchdog_enabled = bool(self.watchdog_enabled)
        self.watchdog_fed_by_any_command = bool(self.watchdog_fed_by_any_command)
        self.enable_torque_mode_vel_limit = bool(self.enable_torque_mode_vel_limit)

    @property
    def effective_torque_limit_nm(self) -> float:
        """``min(torque_lim, current_lim * torque_constant)`` [Nm]."""
        lim = self.torque_limit_nm
        if self.current_limit_a is not None:
            lim = min(lim, self.current_limit_a * self.torque_constant_nm_per_a)
        return lim
