"""Pure-logic emulation of one ODrive motor axis for the software-in-the-loop (SIL) target.

The model is transport-agnostic: it knows nothing about CAN frames, serial lines, bytes or
clocks. The CAN Simple and ASCII front-ends decode their wire format, then call the methods
here with the current simulation time passed explicitly as ``now_s`` (seconds, float, any
epoch, expected non-decreasing). The plant calls :meth:`OdriveAxis.update` once per simulation
step with the measured motor velocity and applies the returned torque.

Units follow ODrive: velocities in turns/s, torques in Nm, times in s, currents in A.

What is emulated (facts from ``/work/shared/odrive/PROTOCOL.md``, ODrive's ``can_simple.cpp``
at fw-v0.5.6 and the 0.6 documentation):

* Axis states IDLE (1) and CLOSED_LOOP_CONTROL (8). Calibration-type requests
  (STARTUP_SEQUENCE, FULL_CALIBRATION_SEQUENCE, MOTOR_CALIBRATION, ENCODER_INDEX_SEARCH,
  ENCODER_OFFSET_CALIBRATION, HOMING ...) put the axis in that state with
  ``procedure_result`` BUSY for ``calibration_time_s`` (0.2 s by default), then IDLE with
  SUCCESS: a client waiting for the state sees it. There is no real calibration.
* Control modes: TORQUE (1), VELOCITY (2), POSITION (3) as ODrive's cascade (position P ->
  velocity PI -> torque, ``pos_gain``, ``vel_gain``, ``vel_integrator_gain``, the velocity
  demand clamped to ``vel_limit``, the integrator decaying by 1 % per update while the
  torque saturates). VOLTAGE (0) is accepted and gives zero torque. The power-up modes are
  the configuration's (``initial_control_mode`` / ``initial_input_mode``; a factory ODrive:
  POSITION / PASSTHROUGH).
* Input modes INACTIVE (hold setpoints), PASSTHROUGH, VEL_RAMP, POS_FILTER (critically damped
  second-order filter, ``input_filter_bandwidth_hz``), TRAP_TRAJ (trapezoidal moves with
  ``trajectory_done``), TORQUE_RAMP; MIX_CHANNELS, MIRROR and TUNING hold the setpoints.
* Limits: ``vel_limit``, ``min(torque_lim, current_lim * torque_constant)``, the torque-mode
  velocity limiter; Set_Absolute_Position moves the position estimate.
* Latched errors with the bits of the firmware line (``fw``, :data:`ERROR_BITS`); any
  latched error disarms the axis to IDLE and refuses re-arming until the errors are
  cleared. Clearing does not re-arm.
* Reboot (:meth:`OdriveAxis.reboot`): back to the power-up state, with the saved, current
  (save) or factory (erase) configuration.
* The watchdog (see :class:`AxisConfig` for which commands feed it; the CAN front-end adds
  the 0.5 rule that every frame feeds it).

Deliberate choices beyond the real firmware (all for a safe, deterministic SIL):

* Non-finite setpoints are refused (the previous setpoint is kept) and counted in
  :attr:`OdriveAxis.rejected_setpoints`; a refused setpoint does NOT feed the watchdog, so a
  host that only emits garbage gets its axis disarmed.
* Input and internal setpoints are zeroed whenever the axis disarms and again when it arms,
  so a stale setpoint never comes back after a fault; the host must stream fresh setpoints
  after the heartbeat reports CLOSED_LOOP_CONTROL.
* A non-finite measured velocity passed to :meth:`OdriveAxis.update` latches
  ``MISSING_ESTIMATE`` and disarms (the output torque stays finite).
* Every time-taking method first checks the watchdog at ``now_s``, so a command that arrives
  after the timeout elapsed finds the axis already disarmed even if ``update`` was not called
  in between; a late feed never revives an expired axis.
* ASCII property writes (``w``) never feed the watchdog (a choice of this model: PROTOCOL.md
  names ``c``/``v``/``u`` as the feeding ASCII commands); the serial front-end should call
  the setter methods or :meth:`OdriveAxis.feed_watchdog` for those.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

from hal.odrive import firmware as _firmware
from hal.odrive.firmware import AxisState, ControlMode, InputMode

__all__ = [
    "CALIBRATION_STATES",
    "AxisConfig",
    "AxisError",
    "AxisState",
    "ControlMode",
    "InputMode",
    "OdriveAxis",
    "ProcedureResult",
    "ReadOnlyPropertyError",
    "U32_MASK",
]

U32_MASK = 0xFFFF_FFFF
"""Mask of an unsigned 32-bit error word."""


# AxisState, ControlMode and InputMode are the protocol's enums, defined once in
# hal.odrive.firmware and re-exported here (``from sim_target.odrive.axis import AxisState``
# keeps working). Requesting AxisState.UNDEFINED (0, "no request") is a no-op in this model.


CALIBRATION_STATES: frozenset[AxisState] = frozenset(
    {
        AxisState.STARTUP_SEQUENCE,
        AxisState.FULL_CALIBRATION_SEQUENCE,
        AxisState.MOTOR_CALIBRATION,
        AxisState.ENCODER_INDEX_SEARCH,
        AxisState.ENCODER_OFFSET_CALIBRATION,
        AxisState.HOMING,
    }
)
"""Requests that complete instantly back to IDLE with ``procedure_result`` SUCCESS."""


class ProcedureResult(IntEnum):
    """ODrive ``procedure_result`` values reported in the heartbeat (the subset used here)."""

    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3
    """Closed loop was refused (errors latched) or ended by a fault."""


class AxisError:
    """Axis error bits, 0.6 layout (``active_errors``), as plain ``int`` constants.

    :data:`ERROR_BITS` maps the conditions this model latches to each line's bits.
    """

    NONE = 0x0000_0000
    MISSING_ESTIMATE = 0x0000_0008
    """The velocity estimate fed to :meth:`OdriveAxis.update` was not finite."""
    INJECTED_FAULT = 0x0000_0400
    """Test hook: drive error injected by the SIL target (:meth:`OdriveAxis.inject_error`).
    Not an ODrive error; front-ends and hosts should treat it as a generic drive fault."""
    WATCHDOG_TIMER_EXPIRED = _firmware.WATCHDOG_TIMER_EXPIRED
    ESTOP_REQUESTED = _firmware.ESTOP_REQUESTED
    SYSTEM_LEVEL = 0x0000_0002
    """0.6 SYSTEM_LEVEL: what the SIL latches when it sees a second master."""


ERROR_BITS: dict[str, dict[str, int]] = {
    "0.6": {"watchdog": _firmware.WATCHDOG_TIMER_EXPIRED, "estop": _firmware.ESTOP_REQUESTED,
            "missing_estimate": 0x8, "second_master": AxisError.SYSTEM_LEVEL},
    "0.5": {"watchdog": _firmware.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05,
            "estop": _firmware.AXIS_ERROR_ESTOP_REQUESTED_V05, "missing_estimate": 0x100,
            "second_master": 0x1},
}
"""Per firmware line: the axis error bit of each condition (0.5: ``axis.error``;
``missing_estimate`` is 0.5's ENCODER_FAILED; ``second_master``, our SIL extension, is
0.6's SYSTEM_LEVEL and 0.5's INVALID_STATE)."""

LINEAR_COUNT_CPR = 8192
"""Encoder counts per turn assumed by 0.5's Set_Linear_Count / Get_Encoder_Count."""


class ReadOnlyPropertyError(KeyError):
    """Raised by :meth:`OdriveAxis.write_property` for a property that cannot be written.

    Subclasses ``KeyError`` so a front-end that maps ``KeyError`` to ``invalid property``
    needs no extra case.
    """


def _require_finite(name: str, value: float, *, minimum: float | None = None,
                    strictly: bool = False) -> float:
    """Return ``value`` as float, raising ``ValueError`` if not finite or below ``minimum``."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    if minimum is not None and (v <= minimum if strictly else v < minimum):
        op = ">" if strictly else ">="
        raise ValueError(f"{name} must be {op} {minimum}, got {v!r}")
    return v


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
        self.torque_limit_nm = _require_finite(
            "torque_limit_nm", self.torque_limit_nm, minimum=0.0, strictly=True)
        self.watchdog_timeout_s = _require_finite(
            "watchdog_timeout_s", self.watchdog_timeout_s, minimum=0.0, strictly=True)
        self.vel_gain_nm_per_turn_s = _require_finite(
            "vel_gain_nm_per_turn_s", self.vel_gain_nm_per_turn_s, minimum=0.0)
        self.vel_integrator_gain_nm_per_turn = _require_finite(
            "vel_integrator_gain_nm_per_turn", self.vel_integrator_gain_nm_per_turn, minimum=0.0)
        self.vel_limit_turns_s = _require_finite(
            "vel_limit_turns_s", self.vel_limit_turns_s, minimum=0.0, strictly=True)
        self.torque_constant_nm_per_a = _require_finite(
            "torque_constant_nm_per_a", self.torque_constant_nm_per_a, minimum=0.0, strictly=True)
        self.vel_ramp_rate_turns_s2 = _require_finite(
            "vel_ramp_rate_turns_s2", self.vel_ramp_rate_turns_s2, minimum=0.0)
        self.torque_ramp_rate_nm_s = _require_finite(
            "torque_ramp_rate_nm_s", self.torque_ramp_rate_nm_s, minimum=0.0)
        for name in ("pos_gain", "traj_vel_limit_turns_s", "traj_accel_limit_turns_s2",
                     "traj_decel_limit_turns_s2", "inertia_nm_per_turn_s2",
                     "input_filter_bandwidth_hz", "calibration_time_s"):
            setattr(self, name, _require_finite(name, getattr(self, name), minimum=0.0))
        lim = float(self.vel_integrator_limit_nm)
        if math.isnan(lim) or lim < 0.0:
            raise ValueError(f"vel_integrator_limit_nm must be >= 0 (inf: none), got {lim!r}")
        self.vel_integrator_limit_nm = lim
        if self.current_limit_a is not None:
            self.current_limit_a = _require_finite(
                "current_limit_a", self.current_limit_a, minimum=0.0, strictly=True)
        ControlMode(self.initial_control_mode)
        InputMode(self.initial_input_mode)
        if self.fw not in ("0.5", "0.6"):
            raise ValueError(f"fw must be '0.5' or '0.6', got {self.fw!r}")
        self.watchdog_enabled = bool(self.watchdog_enabled)
        self.watchdog_fed_by_any_command = bool(self.watchdog_fed_by_any_command)
        self.enable_torque_mode_vel_limit = bool(self.enable_torque_mode_vel_limit)


def _clamp(value: float, low: float, high: float) -> float:
    """Clamp ``value`` to ``[low, high]``."""
    return max(low, min(high, value))


def _move_toward(current: float, target: float, max_step: float) -> float:
    """Move ``current`` toward ``target`` by at most ``max_step`` (>= 0)."""
    if target > current:
        return min(target, current + max_step)
    return max(target, current - max_step)


def _is_finite_number(value: object) -> bool:
    """True if ``value`` converts to a finite float."""
    try:
        return math.isfinite(float(value))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


def _parse_int(name: str, text: str) -> int:
    """Parse an integer property value (decimal, or an integral decimal float like ``8.0``)."""
    s = text.strip()
    try:
        return int(s, 10)
    except ValueError:
        pass
    try:
        f = float(s)
    except ValueError as exc:
        raise ValueError(f"{name}: not an integer: {text!r}") from exc
    if not math.isfinite(f) or f != int(f):
        raise ValueError(f"{name}: not an integer: {text!r}")
    return int(f)


def _parse_float(name: str, text: str) -> float:
    """Parse a float property value; non-finite values are refused (``ValueError``)."""
    try:
        f = float(text.strip())
    except ValueError as exc:
        raise ValueError(f"{name}: not a number: {text!r}") from exc
    if not math.isfinite(f):
        raise ValueError(f"{name}: not finite: {text!r}")
    return f


def _parse_bool(name: str, text: str) -> bool:
    """Parse a boolean property value: ``0``/``1``/``true``/``false`` (any case)."""
    s = text.strip().lower()
    if s in ("1", "true"):
        return True
    if s in ("0", "false"):
        return False
    raise ValueError(f"{name}: not a boolean: {text!r}")


def _fmt_float(value: float) -> str:
    """Format a float for an ASCII ``r`` reply as the firmware does (printf ``%f``: 6
    decimals, e.g. ``24.000000``)."""
    return format(float(value), ".6f")


def _fmt_bool(value: bool) -> str:
    """Format a boolean for an ASCII ``r`` reply (``1``/``0``)."""
    return "1" if value else "0"


@dataclass(frozen=True, slots=True)
class _Trapezoid:
    """A trapezoidal move: accelerate, cruise, decelerate to rest at ``end_pos``.

    Times in s, positions in turns, velocities in turns/s, accelerations in turns/s^2.
    """

    start_pos: float
    start_vel: float
    end_pos: float
    accel: float      # signed acceleration of the first phase
    cruise_vel: float  # signed
    decel: float      # signed acceleration of the last phase
    t_accel: float
    t_cruise: float
    t_decel: float

    @property
    def duration_s(self) -> float:
        """Total duration [s]."""
        return self.t_accel + self.t_cruise + self.t_decel

    @staticmethod
    def plan(x0: float, v0: float, x1: float, vmax: float, amax: float,
             dmax: float) -> _Trapezoid:
        """Plan a move from ``(x0, v0)`` to rest at ``x1`` within the given limits (> 0)."""
        vmax, amax, dmax = max(vmax, 1e-9), max(amax, 1e-9), max(dmax, 1e-9)
        dx = x1 - x0
        stop_dist = v0 * v0 / (2.0 * dmax)
        direction = 1.0 if dx - math.copysign(stop_dist, v0) >= 0.0 else -1.0
        a, vr, d = direction * amax, direction * vmax, -direction * dmax
        ta = (vr - v0) / a
        td = -vr / d
        dist_ad = 0.5 * (v0 + vr) * ta + 0.5 * vr * td
        tv = (dx - dist_ad) / vr
        if tv < 0.0:
            # No cruise: the peak velocity where the two ramps meet.
            sq = (d * v0 * v0 + 2.0 * a * d * dx) / (d - a)
            vr = direction * math.sqrt(max(0.0, sq))
            ta = max(0.0, (vr - v0) / a)
            td = max(0.0, -vr / d)
            tv = 0.0
        return _Trapezoid(x0, v0, x1, a, vr, d, ta, tv, td)

    def at(self, t: float) -> tuple[float, float, float]:
        """``(pos, vel, accel)`` at ``t`` s after the start."""
        if t < self.t_accel:
            return (self.start_pos + self.start_vel * t + 0.5 * self.accel * t * t,
                    self.start_vel + self.accel * t, self.accel)
        xa = self.start_pos + 0.5 * (self.start_vel + self.cruise_vel) * self.t_accel
        t -= self.t_accel
        if t < self.t_cruise:
            return xa + self.cruise_vel * t, self.cruise_vel, 0.0
        xc = xa + self.cruise_vel * self.t_cruise
        t -= self.t_cruise
        if t < self.t_decel:
            return (xc + self.cruise_vel * t + 0.5 * self.decel * t * t,
                    self.cruise_vel + self.decel * t, self.decel)
        return self.end_pos, 0.0, 0.0


@dataclass(frozen=True)
class _Property:
    """One entry of the ASCII property tree: a reader and an optional writer."""

    read: Callable[[], str]
    write: Callable[[str, float], None] | None = None


class OdriveAxis:
    """One emulated ODrive axis: state machine, watchdog, errors and torque/velocity control.

    All methods taking ``now_s`` expect the simulation time in seconds (finite; a
    ``ValueError`` is raised otherwise). Time going backwards is tolerated: it never trips
    the watchdog and never integrates a negative interval.

    Args:
        config: Axis configuration; it is copied, later changes go through
            :meth:`write_property`.
    """

    def __init__(self, config: AxisConfig | None = None) -> None:
        self._cfg = dataclasses.replace(config) if config is not None else AxisConfig()
        self._saved = dataclasses.replace(self._cfg)
        self._factory = dataclasses.replace(self._cfg)
        self._rejected_setpoints = 0
        self._pos_offset = 0.0
        self._pos_raw = 0.0
        self._vel_raw = 0.0
        self._exact = False
        self._power_up()
        self._properties = self._build_property_table()

    def _power_up(self) -> None:
        """The state after power-up or a reboot (configuration from :attr:`_saved`)."""
        self._cfg = dataclasses.replace(self._saved)
        self._bits = ERROR_BITS[self._cfg.fw]
        self._state = AxisState.IDLE
        self._errors = 0
        self._disarm_reason = 0
        self._procedure_result = ProcedureResult.SUCCESS
        self._control_mode = ControlMode(self._cfg.initial_control_mode)
        self._input_mode = InputMode(self._cfg.initial_input_mode)
        self._input_torque = 0.0
        self._input_vel = 0.0
        self._input_pos = self.pos_estimate_turns
        self._pos_setpoint = self._input_pos
        self._torque_setpoint = 0.0
        self._vel_setpoint = 0.0
        self._integrator = 0.0
        self._torque_output = 0.0
        self._last_feed_s = 0.0
        self._last_update_s: float | None = None
        self._calibration_end_s: float | None = None
        self._traj: _Trapezoid | None = None
        self._traj_t0 = 0.0
        self._traj_done = True

    # ------------------------------------------------------------------ read-only state

    @property
    def config(self) -> AxisConfig:
        """A copy of the current configuration (mutating it has no effect on the axis)."""
        return dataclasses.replace(self._cfg)

    @property
    def state(self) -> AxisState:
        """Current axis state (IDLE or CLOSED_LOOP_CONTROL)."""
        return self._state

    @property
    def errors(self) -> int:
        """Latched error bit mask (u32, 0.6 layout; see :class:`AxisError`)."""
        return self._errors & U32_MASK

    @property
    def disarm_reason(self) -> int:
        """Error bits of the fault that last disarmed the axis from closed loop (u32).

        0 if the last disarm was a requested IDLE, or since :meth:`clear_errors`.
        Intended for the 0.6 Get_Error frame's second word.
        """
        return self._disarm_reason & U32_MASK

    @property
    def procedure_result(self) -> ProcedureResult:
        """Result of the last state request: SUCCESS (0) or DISARMED (3).

        DISARMED means closed loop was refused because errors were latched, or the closed
        loop was ended by a fault (watchdog, estop, injected error, missing estimate).
        """
        return self._procedure_result

    @property
    def control_mode(self) -> ControlMode:
        """Current control mode."""
        return self._control_mode

    @property
    def input_mode(self) -> InputMode:
        """Current input mode."""
        return self._input_mode

    @property
    def input_torque_nm(self) -> float:
        """Last accepted torque input [Nm] (torque command, or torque_ff of Set_Input_Vel)."""
        return self._input_torque

    @property
    def input_vel_turns_s(self) -> float:
        """Last accepted velocity input [turns/s]."""
        return self._input_vel

    @property
    def torque_setpoint_nm(self) -> float:
        """Controller torque setpoint [Nm] after the input mode (e.g. ramp), before limits.

        In TORQUE mode this is the torque demand; in VELOCITY mode it is the feed-forward
        added to the velocity loop (as ``controller.torque_setpoint`` on the drive). Updated
        by :meth:`update`; zero while disarmed.
        """
        return self._torque_setpoint

    @property
    def vel_setpoint_turns_s(self) -> float:
        """Controller velocity setpoint [turns/s] after the input mode; zero while disarmed."""
        return self._vel_setpoint

    @property
    def torque_output_nm(self) -> float:
        """Torque [Nm] returned by the last :meth:`update`; zeroed immediately on disarm."""
        return self._torque_output

    @property
    def iq_setpoint_a(self) -> float:
        """Motor current [A] equivalent to :attr:`torque_output_nm` (torque / torque constant)."""
        return self._torque_output / self._cfg.torque_constant_nm_per_a

    @property
    def trajectory_done(self) -> bool:
        """False while a TRAP_TRAJ move is under way (``controller.trajectory_done``)."""
        return self._traj_done

    @property
    def pos_estimate_turns(self) -> float:
        """Position estimate [turns]: the last measured position plus the offset set by
        Set_Absolute_Position / Set_Linear_Count."""
        return self._pos_raw + self._pos_offset

    @property
    def pos_offset_turns(self) -> float:
        """Offset [turns] added to the measured position (Set_Absolute_Position)."""
        return self._pos_offset

    @property
    def input_pos_turns(self) -> float:
        """Last accepted position input [turns]."""
        return self._input_pos

    @property
    def pos_setpoint_turns(self) -> float:
        """Controller position setpoint [turns] after the input mode."""
        return self._pos_setpoint

    @property
    def effective_torque_limit_nm(self) -> float:
        """``min(torque_lim, current_lim * torque_constant)`` [Nm]."""
        cfg = self._cfg
        lim = cfg.torque_limit_nm
        if cfg.current_limit_a is not None:
            lim = min(lim, cfg.current_limit_a * cfg.torque_constant_nm_per_a)
        return lim

    @property
    def rejected_setpoints(self) -> int:
        """Number of setpoints refused because a value was not a finite number."""
        return self._rejected_setpoints

    @property
    def last_feed_s(self) -> float:
        """Time [s] of the last watchdog feed (arming counts as a feed)."""
        return self._last_feed_s

    def heartbeat(self) -> tuple[int, int, int, bool]:
        """Heartbeat content: ``(axis_error u32, axis_state, procedure_result, trajectory_done)``.

        Reflects the state as of the last time-taking call; the front-end should call
        :meth:`update` or :meth:`advance` before sending it.
        """
        return (self.errors, int(self._state), int(self._procedure_result), self.trajectory_done)

    # ------------------------------------------------------------------ commands

    def advance(self, now_s: float) -> None:
        """Process time-driven events up to ``now_s`` (watchdog expiry) without computing torque.

        Args:
            now_s: Current simulation time [s].
        """
        self._advance(now_s)

    def request_state(self, state: int, now_s: float) -> bool:
        """Handle Set_Axis_State / ``w requested_state``.

        * IDLE: always accepted; disarms and zeroes the output torque.
        * CLOSED_LOOP_CONTROL: refused while any error is latched (the axis stays IDLE and
          ``procedure_result`` becomes DISARMED, 3); otherwise arms, resets the velocity
          integrator and setpoints, and (re)starts the watchdog as if fed at ``now_s``.
          Requesting it while already armed changes nothing (but may feed the watchdog).
        * Calibration-type states (:data:`CALIBRATION_STATES`): refused like closed loop while
          errors are latched; otherwise complete instantly, ending in IDLE with
          ``procedure_result`` SUCCESS (0).
        * UNDEFINED (0): no-op.

        Accepted requests feed the watchdog only if ``watchdog_fed_by_any_command``.

        Args:
            state: Requested :class:`AxisState` value.
            now_s: Current simulation time [s].

        Returns:
            True if the request was carried out, False if it was refused.

        Raises:
            ValueError: ``state`` is not an :class:`AxisState` value (nothing happens).
        """
        self._advance(now_s)
        requested = self._parse_state(state)
        self._command_feed(now_s)
        return self._apply_state_request(requested, now_s)

    def set_controller_mode(self, control_mode: int, input_mode: int, now_s: float) -> None:
        """Handle Set_Controller_Mode. Resets the velocity integrator if the control mode changes.

        Feeds the watchdog only if ``watchdog_fed_by_any_command``.

        Args:
            control_mode: :class:`ControlMode` value.
            input_mode: :class:`InputMode` value.
            now_s: Current simulation time [s].

        Raises:
            ValueError: Unknown mode value (nothing is changed).
        """
        self._advance(now_s)
        cm = self._parse_control_mode(control_mode)
        im = self._parse_input_mode(input_mode)
        self._apply_modes(cm, im)
        self._command_feed(now_s)

    def set_input_torque(self, torque_nm: float, now_s: float) -> bool:
        """Handle Set_Input_Torque / ASCII ``c``: set the torque input [Nm].

        A non-finite (or non-numeric) value is ignored, counted in
        :attr:`rejected_setpoints`, and does not feed the watchdog. An accepted value feeds it.

        Args:
            torque_nm: Torque input [Nm] (clipped to the torque limit only at the output).
            now_s: Current simulation time [s].

        Returns:
            True if accepted.
        """
        self._advance(now_s)
        if not self._set_input_torque(torque_nm):
            return False
        self._setpoint_feed(now_s)
        return True

    def set_input_vel(self, vel_turns_s: float, torque_ff_nm: float, now_s: float) -> bool:
        """Handle Set_Input_Vel / ASCII ``v``: velocity input [turns/s] and torque ff [Nm].

        Both values must be finite, otherwise both are ignored, the rejection is counted in
        :attr:`rejected_setpoints` and the watchdog is not fed. An accepted pair feeds it.

        Args:
            vel_turns_s: Velocity input [turns/s] (clamped to ``vel_limit`` by the controller).
            torque_ff_nm: Torque feed-forward [Nm].
            now_s: Current simulation time [s].

        Returns:
            True if accepted.
        """
        self._advance(now_s)
        if not self._set_input_vel(vel_turns_s, torque_ff_nm):
            return False
        self._setpoint_feed(now_s)
        return True

    def set_input_pos(self, pos_turns: float, vel_ff_turns_s: float, torque_ff_nm: float,
                      now_s: float) -> bool:
        """Handle Set_Input_Pos / ASCII ``p``: position input [turns] with velocity [turns/s]
        and torque [Nm] feed-forwards. In TRAP_TRAJ input mode a new move starts from the
        current setpoints. Non-finite values are refused (counted, no feed). Returns True
        if accepted."""
        self._advance(now_s)
        if not all(_is_finite_number(v) for v in (pos_turns, vel_ff_turns_s, torque_ff_nm)):
            self._rejected_setpoints += 1
            return False
        self._input_pos = float(pos_turns)
        self._input_vel = float(vel_ff_turns_s)
        self._input_torque = float(torque_ff_nm)
        if self._input_mode == InputMode.TRAP_TRAJ:
            self._plan_trajectory(now_s)
        self._setpoint_feed(now_s)
        return True

    def set_limits(self, vel_limit_turns_s: float, current_limit_a: float,
                   now_s: float) -> None:
        """Handle Set_Limits: ``controller.config.vel_limit`` [turns/s] and
        ``motor.config.current_lim`` [A] (both finite and > 0, else ``ValueError``)."""
        self._advance(now_s)
        v = _require_finite("vel_limit", vel_limit_turns_s, minimum=0.0, strictly=True)
        c = _require_finite("current_lim", current_limit_a, minimum=0.0, strictly=True)
        self._cfg.vel_limit_turns_s = v
        self._cfg.current_limit_a = c
        self._command_feed(now_s)

    def set_traj_vel_limit(self, vel_limit_turns_s: float, now_s: float) -> None:
        """Handle Set_Traj_Vel_Limit [turns/s] (finite, > 0)."""
        self._advance(now_s)
        self._cfg.traj_vel_limit_turns_s = _require_finite(
            "traj vel_limit", vel_limit_turns_s, minimum=0.0, strictly=True)
        self._command_feed(now_s)

    def set_traj_accel_limits(self, accel_turns_s2: float, decel_turns_s2: float,
                              now_s: float) -> None:
        """Handle Set_Traj_Accel_Limits [turns/s^2] (finite, > 0)."""
        self._advance(now_s)
        a = _require_finite("traj accel_limit", accel_turns_s2, minimum=0.0, strictly=True)
        d = _require_finite("traj decel_limit", decel_turns_s2, minimum=0.0, strictly=True)
        self._cfg.traj_accel_limit_turns_s2 = a
        self._cfg.traj_decel_limit_turns_s2 = d
        self._command_feed(now_s)

    def set_traj_inertia(self, inertia: float, now_s: float) -> None:
        """Handle Set_Traj_Inertia [Nm/(turn/s^2)] (finite, >= 0)."""
        self._advance(now_s)
        self._cfg.inertia_nm_per_turn_s2 = _require_finite("inertia", inertia, minimum=0.0)
        self._command_feed(now_s)

    def set_pos_gain(self, pos_gain: float, now_s: float) -> None:
        """Handle Set_Pos_Gain [(turns/s)/turn] (finite, >= 0)."""
        self._advance(now_s)
        self._cfg.pos_gain = _require_finite("pos_gain", pos_gain, minimum=0.0)
        self._command_feed(now_s)

    def set_vel_gains(self, vel_gain: float, vel_integrator_gain: float, now_s: float) -> None:
        """Handle Set_Vel_Gains: ``vel_gain`` [Nm/(turn/s)], ``vel_integrator_gain``
        [Nm/turn] (finite, >= 0)."""
        self._advance(now_s)
        g = _require_finite("vel_gain", vel_gain, minimum=0.0)
        i = _require_finite("vel_integrator_gain", vel_integrator_gain, minimum=0.0)
        self._cfg.vel_gain_nm_per_turn_s = g
        self._cfg.vel_integrator_gain_nm_per_turn = i
        self._command_feed(now_s)

    def set_absolute_position(self, pos_turns: float, now_s: float) -> None:
        """Handle Set_Absolute_Position (0.6) / Set_Linear_Count (0.5, converted by the
        front-end): the position estimate reads ``pos_turns`` from now on; the setpoints
        move with it so that an armed position loop does not jump."""
        self._advance(now_s)
        p = _require_finite("position", pos_turns)
        shift = p - self.pos_estimate_turns
        self._pos_offset += shift
        self._input_pos += shift
        self._pos_setpoint += shift
        self._command_feed(now_s)

    def observe_position(self, pos_turns_measured: float,
                         vel_turns_s_measured: float | None = None) -> None:
        """Record the measured motor position [turns] and, if given, velocity [turns/s]
        (the plant's encoder, drive frame) for the position loop and the ``r`` estimates."""
        if _is_finite_number(pos_turns_measured):
            self._pos_raw = float(pos_turns_measured)
        if vel_turns_s_measured is not None and _is_finite_number(vel_turns_s_measured):
            self._vel_raw = float(vel_turns_s_measured)

    def reboot(self, action: int, now_s: float) -> None:
        """Handle Reboot / ASCII ``sr``: 0 reboot, 1 save the configuration then reboot,
        2 erase it (factory settings) then reboot. The axis comes back as after power-up:
        IDLE, no errors, modes and settings from the saved configuration; the position
        offset survives only when saved (a 0.6 board keeps ``pos_estimate`` across
        nothing, so it restarts from the raw encoder). ``ValueError`` for another action."""
        if action not in (0, 1, 2):
            raise ValueError(f"unknown reboot action {action!r}")
        if action == 1:
            self._saved = dataclasses.replace(
                self._cfg, initial_control_mode=int(self._control_mode),
                initial_input_mode=int(self._input_mode))
        elif action == 2:
            self._saved = dataclasses.replace(self._factory)
        self._pos_offset = 0.0
        self._power_up()
        self._properties = self._build_property_table()

    def save_configuration(self) -> None:
        """ASCII ``ss``: the current configuration becomes the power-up one."""
        self._saved = dataclasses.replace(
            self._cfg, initial_control_mode=int(self._control_mode),
            initial_input_mode=int(self._input_mode))

    def clear_errors(self, now_s: float) -> None:
        """Handle Clear_Errors / ASCII ``sc``: clear latched errors and the disarm reason.

        The axis state is not changed: a disarmed axis stays IDLE and must be re-armed with
        :meth:`request_state`. Feeds the watchdog only if ``watchdog_fed_by_any_command``.

        Args:
            now_s: Current simulation time [s].
        """
        self._advance(now_s)
        self._clear_errors()
        self._command_feed(now_s)

    def estop(self, now_s: float) -> None:
        """Handle Estop: disarm to IDLE and latch ``ESTOP_REQUESTED`` (even if already IDLE).

        Args:
            now_s: Current simulation time [s].
        """
        self._advance(now_s)
        self._fault(self._bits["estop"])

    def feed_watchdog(self, now_s: float) -> None:
        """Feed the watchdog (ASCII ``u``, or any setpoint-like frame the front-end maps here).

        A feed arriving after the timeout elapsed is too late: the axis is already disarmed.

        Args:
            now_s: Current simulation time [s].
        """
        self._advance(now_s)
        self._last_feed_s = float(now_s)

    def inject_error(self, bits: int, now_s: float) -> None:
        """SIL test hook: latch the error ``bits`` and disarm to IDLE.

        Args:
            bits: Non-zero u32 error mask, e.g. :attr:`AxisError.INJECTED_FAULT`.
            now_s: Current simulation time [s].

        Raises:
            ValueError: ``bits`` is not an int in ``1..0xFFFFFFFF``.
        """
        if isinstance(bits, bool) or not isinstance(bits, int) or not 0 < bits <= U32_MASK:
            raise ValueError(f"error bits must be a non-zero u32, got {bits!r}")
        self._advance(now_s)
        self._fault(bits)

    def update(self, now_s: float, vel_turns_s_measured: float) -> float:
        """Advance the axis to ``now_s`` and return the motor torque [Nm] to apply.

        Checks the watchdog first (in closed loop, with the watchdog enabled, if
        ``now_s - last_feed > watchdog_timeout``: disarm to IDLE and latch
        ``WATCHDOG_TIMER_EXPIRED``). Then, only in CLOSED_LOOP_CONTROL:

        * the input mode moves the setpoints (PASSTHROUGH copies, ramps slew by rate * dt);
        * TORQUE mode: the torque setpoint, optionally limited by the torque-mode velocity
          limiter;
        * VELOCITY mode: ``vel_gain * e + integrator + torque_setpoint`` with
          ``e = clamp(vel_setpoint, +-vel_limit) - measured``; the integrator integrates
          ``vel_integrator_gain * e * dt`` (dt = time since the previous update, or since
          arming), is clamped to +-torque_limit and stops integrating while the output is
          saturated in the direction of the error (anti-windup);
        * VOLTAGE / POSITION: 0 (not emulated).

        The result is always finite and within +-torque_limit; it is 0 unless armed.

        Args:
            now_s: Current simulation time [s].
            vel_turns_s_measured: Measured motor velocity [turns/s]. A non-finite value
                latches ``MISSING_ESTIMATE`` and disarms.

        Returns:
            Torque [Nm] the motor applies (also stored in :attr:`torque_output_nm`).
        """
        self._advance(now_s)
        if self._state != AxisState.CLOSED_LOOP_CONTROL:
            self._torque_output = 0.0
            return 0.0
        now = float(now_s)
        last = self._last_update_s if self._last_update_s is not None else now
        dt = max(0.0, now - last)
        self._last_update_s = max(now, last)
        if not _is_finite_number(vel_turns_s_measured):
            self._fault(self._bits["missing_estimate"])
            return 0.0
        vel = float(vel_turns_s_measured)
        self._advance_setpoints(dt, now)
        torque = self._control_law(vel, dt)
        limit = self.effective_torque_limit_nm
        torque = _clamp(torque, -limit, limit) if math.isfinite(torque) else 0.0
        self._torque_output = torque
        return torque

    # ------------------------------------------------------------------ ASCII property view

    def property_names(self) -> tuple[str, ...]:
        """Names accepted by :meth:`read_property` / :meth:`write_property` (after ``axisN.``)."""
        return tuple(self._properties)

    def is_property_writable(self, name: str) -> bool:
        """True if ``name`` is a known, writable property.

        Raises:
            KeyError: Unknown property.
        """
        return self._properties[name].write is not None

    def read_property(self, name: str) -> str:
        """Read an ODrive property as ASCII ``r`` reply text.

        ``name`` is the path after the ``axisN.`` prefix, e.g. ``current_state`` or
        ``controller.config.control_mode``. Integers are decimal, floats are the shortest
        round-trip text, booleans are ``1``/``0``. ``requested_state`` reads ``0``: requests
        are consumed immediately, as on the drive.

        Raises:
            KeyError: Unknown property.
        """
        try:
            prop = self._properties[name]
        except KeyError:
            raise KeyError(name) from None
        return prop.read()

    def write_property(self, name: str, value: str, now_s: float) -> None:
        """Write an ODrive property from ASCII ``w`` text.

        Writes never feed the watchdog. Notable effects: ``requested_state`` runs
        :meth:`request_state` logic (a refused arm is not an error: check ``current_state``
        / ``procedure_result``); writing ``0`` to ``error`` clears errors; writing
        ``config.enable_watchdog`` true while armed restarts the watchdog at ``now_s``;
        a non-finite ``controller.input_*`` value is counted in :attr:`rejected_setpoints`.

        Args:
            name: Property path after the ``axisN.`` prefix.
            value: Value text.
            now_s: Current simulation time [s].

        Raises:
            KeyError: Unknown property (:class:`ReadOnlyPropertyError` if read-only).
            ValueError: Bad value text or value out of range (nothing is changed).
        """
        try:
            prop = self._properties[name]
        except KeyError:
            raise KeyError(name) from None
        if prop.write is None:
            raise ReadOnlyPropertyError(name)
        self._advance(now_s)
        prop.write(value, float(now_s))

    # ------------------------------------------------------------------ internals

    def _advance(self, now_s: float) -> None:
        """Validate ``now_s``, end a calibration that is due, and trip the watchdog if it
        expired by then."""
        now = _require_finite("now_s", now_s)
        end = self._calibration_end_s
        if end is not None and now + 1e-12 >= end:
            self._calibration_end_s = None
            self._state = AxisState.IDLE
            self._procedure_result = ProcedureResult.SUCCESS
        if (
            self._cfg.watchdog_enabled
            and self._state == AxisState.CLOSED_LOOP_CONTROL
            and now - self._last_feed_s > self._cfg.watchdog_timeout_s
        ):
            self._fault(self._bits["watchdog"])

    def _command_feed(self, now_s: float) -> None:
        """Feed on a non-setpoint command, only under the 0.5 rule."""
        if self._cfg.watchdog_fed_by_any_command:
            self._last_feed_s = float(now_s)

    def _setpoint_feed(self, now_s: float) -> None:
        """Feed on an accepted setpoint (both rules)."""
        self._last_feed_s = float(now_s)

    def _fault(self, bits: int) -> None:
        """Latch ``bits`` and disarm; a closed loop ended this way reports DISARMED."""
        self._errors = (self._errors | bits) & U32_MASK
        if self._state == AxisState.CLOSED_LOOP_CONTROL:
            self._disarm_reason = bits & U32_MASK
            self._procedure_result = ProcedureResult.DISARMED
        self._disarm()

    def _disarm(self) -> None:
        """Go IDLE: zero output, integrator and all setpoints; abort a calibration."""
        if self._calibration_end_s is not None:
            self._calibration_end_s = None
            self._procedure_result = ProcedureResult.CANCELLED
        self._state = AxisState.IDLE
        self._reset_controller()
        self._last_update_s = None

    def _reset_controller(self) -> None:
        """Zero the output, integrator, inputs and internal setpoints."""
        self._torque_output = 0.0
        self._integrator = 0.0
        self._input_torque = 0.0
        self._input_vel = 0.0
        self._torque_setpoint = 0.0
        self._vel_setpoint = 0.0
        self._input_pos = self._pos_setpoint = self.pos_estimate_turns
        self._traj = None
        self._traj_done = True

    def _clear_errors(self) -> None:
        self._errors = 0
        self._disarm_reason = 0

    @staticmethod
    def _parse_state(state: int) -> AxisState:
        try:
            return AxisState(int(state))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"unknown axis state {state!r}") from exc

    @staticmethod
    def _parse_control_mode(mode: int) -> ControlMode:
        try:
            return ControlMode(int(mode))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"unknown control mode {mode!r}") from exc

    @staticmethod
    def _parse_input_mode(mode: int) -> InputMode:
        try:
            return InputMode(int(mode))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"unknown input mode {mode!r}") from exc

    def _apply_state_request(self, requested: AxisState, now_s: float) -> bool:
        if requested == AxisState.UNDEFINED:
            return True
        if requested == AxisState.IDLE:
            self._disarm()
            self._procedure_result = ProcedureResult.SUCCESS
            return True
        if self._errors:
            # Errors always disarm, so the axis is IDLE here already.
            self._procedure_result = ProcedureResult.DISARMED
            return False
        if requested == AxisState.CLOSED_LOOP_CONTROL:
            if self._state != AxisState.CLOSED_LOOP_CONTROL:
                self._state = AxisState.CLOSED_LOOP_CONTROL
                self._reset_controller()
                self._last_feed_s = float(now_s)
                self._last_update_s = float(now_s)
            self._procedure_result = ProcedureResult.SUCCESS
            return True
        # Calibration-type request: the axis is in that state (procedure BUSY) for
        # calibration_time_s, then IDLE with SUCCESS.
        self._disarm()
        if self._cfg.calibration_time_s <= 0.0:
            self._procedure_result = ProcedureResult.SUCCESS
            return True
        self._state = requested
        self._procedure_result = ProcedureResult.BUSY
        self._calibration_end_s = float(now_s) + self._cfg.calibration_time_s
        return True

    def _apply_modes(self, control_mode: ControlMode, input_mode: InputMode) -> None:
        if control_mode != self._control_mode:
            self._integrator = 0.0
        if input_mode != self._input_mode:
            self._traj = None
            self._traj_done = True
        self._control_mode = control_mode
        self._input_mode = input_mode

    def _set_input_torque(self, torque_nm: float) -> bool:
        if not _is_finite_number(torque_nm):
            self._rejected_setpoints += 1
            return False
        self._input_torque = float(torque_nm)
        return True

    def _set_input_vel(self, vel_turns_s: float, torque_ff_nm: float) -> bool:
        if not (_is_finite_number(vel_turns_s) and _is_finite_number(torque_ff_nm)):
            self._rejected_setpoints += 1
            return False
        self._input_vel = float(vel_turns_s)
        self._input_torque = float(torque_ff_nm)
        return True

    def _plan_trajectory(self, now_s: float) -> None:
        cfg = self._cfg
        self._traj = _Trapezoid.plan(self._pos_setpoint, self._vel_setpoint, self._input_pos,
                                     cfg.traj_vel_limit_turns_s, cfg.traj_accel_limit_turns_s2,
                                     cfg.traj_decel_limit_turns_s2)
        self._traj_t0 = float(now_s)
        self._traj_done = False

    def _advance_setpoints(self, dt: float, now_s: float) -> None:
        """Move the internal setpoints toward the inputs according to the input mode."""
        mode = self._input_mode
        cfg = self._cfg
        if mode == InputMode.PASSTHROUGH:
            self._pos_setpoint = self._input_pos
            self._vel_setpoint = self._input_vel
            self._torque_setpoint = self._input_torque
        elif mode == InputMode.POS_FILTER:
            # Critically damped second-order filter of input_pos (ODrive's bandwidth rule:
            # ki = 2 * bw, kp = ki^2 / 4, bw at most a quarter of the update rate).
            bw = cfg.input_filter_bandwidth_hz
            if dt > 0.0:
                bw = min(bw, 0.25 / dt)
            ki = 2.0 * bw
            kp = 0.25 * ki * ki
            accel = (kp * (self._input_pos - self._pos_setpoint)
                     + ki * (self._input_vel - self._vel_setpoint))
            self._torque_setpoint = accel * cfg.inertia_nm_per_turn_s2 + self._input_torque
            self._vel_setpoint += dt * accel
            self._pos_setpoint += dt * self._vel_setpoint
        elif mode == InputMode.TRAP_TRAJ:
            traj = self._traj
            if traj is not None:
                t = max(0.0, now_s - self._traj_t0)
                pos, vel, acc = traj.at(t)
                self._pos_setpoint, self._vel_setpoint = pos, vel
                self._torque_setpoint = acc * cfg.inertia_nm_per_turn_s2
                if t >= traj.duration_s:
                    self._traj = None
                    self._traj_done = True
                    self._pos_setpoint, self._vel_setpoint = traj.end_pos, 0.0
                    self._torque_setpoint = 0.0
        elif mode == InputMode.VEL_RAMP:
            vlim = self._cfg.vel_limit_turns_s
            target = _clamp(self._input_vel, -vlim, vlim)
            self._vel_setpoint = _move_toward(
                self._vel_setpoint, target, self._cfg.vel_ramp_rate_turns_s2 * dt)
            self._torque_setpoint = self._input_torque
        elif mode == InputMode.TORQUE_RAMP:
            self._torque_setpoint = _move_toward(
                self._torque_setpoint, self._input_torque, self._cfg.torque_ramp_rate_nm_s * dt)
        # INACTIVE, POS_FILTER, TRAP_TRAJ: hold the setpoints.

    def _control_law(self, vel: float, dt: float) -> float:
        """Unclipped torque demand [Nm] for the current control mode."""
        cfg = self._cfg
        limit = self.effective_torque_limit_nm
        if self._control_mode == ControlMode.POSITION:
            # ODrive's cascade: position P -> velocity PI -> torque. The velocity demand is
            # clamped to +-vel_limit; the integrator decays by 1 % per update while the
            # torque is saturated (the firmware's anti-windup) and integrates otherwise.
            vlim = cfg.vel_limit_turns_s
            vel_des = self._vel_setpoint + cfg.pos_gain * (
                self._pos_setpoint - self.pos_estimate_turns)
            vel_des = _clamp(vel_des, -vlim, vlim)
            err = vel_des - vel
            torque = self._torque_setpoint + cfg.vel_gain_nm_per_turn_s * err + self._integrator
            if abs(torque) > limit:
                self._integrator *= 0.99
            else:
                self._integrator += cfg.vel_integrator_gain_nm_per_turn * dt * err
            ilim = cfg.vel_integrator_limit_nm
            self._integrator = _clamp(self._integrator, -ilim, ilim)
            return torque
        if self._control_mode == ControlMode.TORQUE:
            torque = self._torque_setpoint
            if cfg.enable_torque_mode_vel_limit:
                kp = cfg.vel_gain_nm_per_turn_s
                t_max = (cfg.vel_limit_turns_s - vel) * kp
                t_min = (-cfg.vel_limit_turns_s - vel) * kp
                torque = _clamp(torque, t_min, t_max)
            return torque
        if self._control_mode == ControlMode.VELOCITY:
            vlim = cfg.vel_limit_turns_s
            err = _clamp(self._vel_setpoint, -vlim, vlim) - vel
            p_term = cfg.vel_gain_nm_per_turn_s * err
            ff = self._torque_setpoint
            held = _clamp(self._integrator, -limit, limit)
            candidate = _clamp(held + cfg.vel_integrator_gain_nm_per_turn * err * dt,
                               -limit, limit)
            unsat = p_term + candidate + ff
            saturated_with_error = abs(unsat) > limit and unsat * err > 0.0
            self._integrator = held if saturated_with_error else candidate
            ilim = cfg.vel_integrator_limit_nm
            self._integrator = _clamp(self._integrator, -ilim, ilim)
            return p_term + self._integrator + ff
        return 0.0

    # ------------------------------------------------------------------ property table

    def read_property_exact(self, name: str) -> str:
        """Like :meth:`read_property`, but floats in full (shortest round-trip text), as a
        binary read (CAN SDO) returns them rather than printf's 6 decimals.

        Raises:
            KeyError: Unknown property.
        """
        self._exact = True
        try:
            return self.read_property(name)
        finally:
            self._exact = False

    def _fmt(self, value: float) -> str:
        """Float text of a property read: 6 decimals, or exact within
        :meth:`read_property_exact`."""
        return repr(float(value)) if self._exact else _fmt_float(value)

    def _build_property_table(self) -> dict[str, _Property]:
        # The closures read self._cfg at call time; the config object is never replaced.
        def float_cfg(attr: str, *, minimum: float, strictly: bool) -> _Property:
            def read() -> str:
                return self._fmt(getattr(self._cfg, attr))

            def write(text: str, _now: float) -> None:
                v = _parse_float(attr, text)
                _require_finite(attr, v, minimum=minimum, strictly=strictly)
                setattr(self._cfg, attr, v)

            return _Property(read, write)

        def bool_cfg(attr: str) -> _Property:
            def read() -> str:
                return _fmt_bool(getattr(self._cfg, attr))

            def write(text: str, _now: float) -> None:
                setattr(self._cfg, attr, _parse_bool(attr, text))

            return _Property(read, write)

        def write_requested_state(text: str, now: float) -> None:
            requested = self._parse_state(_parse_int("requested_state", text))
            self._apply_state_request(requested, now)

        def write_error(text: str, _now: float) -> None:
            if _parse_int("error", text) != 0:
                raise ValueError("error: only 0 may be written (clears errors)")
            self._clear_errors()

        def write_control_mode(text: str, _now: float) -> None:
            cm = self._parse_control_mode(_parse_int("control_mode", text))
            self._apply_modes(cm, self._input_mode)

        def write_input_mode(text: str, _now: float) -> None:
            im = self._parse_input_mode(_parse_int("input_mode", text))
            self._apply_modes(self._control_mode, im)

        def write_input_torque(text: str, _now: float) -> None:
            try:
                v = _parse_float("input_torque", text)
            except ValueError:
                self._rejected_setpoints += 1
                raise
            self._set_input_torque(v)

        def write_input_vel(text: str, _now: float) -> None:
            try:
                v = _parse_float("input_vel", text)
            except ValueError:
                self._rejected_setpoints += 1
                raise
            # Unlike Set_Input_Vel, writing input_vel leaves the torque input untouched.
            self._input_vel = v

        def write_current_lim(text: str, _now: float) -> None:
            v = _parse_float("current_lim", text)
            self._cfg.current_limit_a = _require_finite("current_lim", v, minimum=0.0,
                                                        strictly=True)

        current_lim = _Property(
            lambda: self._fmt(self._cfg.current_limit_a
                              if self._cfg.current_limit_a is not None
                              else self._cfg.torque_limit_nm
                              / self._cfg.torque_constant_nm_per_a),
            write_current_lim)

        def write_input_pos(text: str, now: float) -> None:
            try:
                v = _parse_float("input_pos", text)
            except ValueError:
                self._rejected_setpoints += 1
                raise
            self._input_pos = v
            if self._input_mode == InputMode.TRAP_TRAJ:
                self._plan_trajectory(now)

        def write_enable_watchdog(text: str, now: float) -> None:
            enable = _parse_bool("enable_watchdog", text)
            if enable and not self._cfg.watchdog_enabled:
                self._last_feed_s = now
            self._cfg.watchdog_enabled = enable

        return {
            "current_state": _Property(lambda: str(int(self._state))),
            "requested_state": _Property(lambda: "0", write_requested_state),
            "error": _Property(lambda: str(self.errors), write_error),
            "active_errors": _Property(lambda: str(self.errors)),
            "disarm_reason": _Property(lambda: str(self.disarm_reason)),
            "procedure_result": _Property(lambda: str(int(self._procedure_result))),
            "controller.config.control_mode": _Property(
                lambda: str(int(self._control_mode)), write_control_mode),
            "controller.config.input_mode": _Property(
                lambda: str(int(self._input_mode)), write_input_mode),
            "controller.config.vel_gain": float_cfg(
                "vel_gain_nm_per_turn_s", minimum=0.0, strictly=False),
            "controller.config.vel_integrator_gain": float_cfg(
                "vel_integrator_gain_nm_per_turn", minimum=0.0, strictly=False),
            "controller.config.vel_limit": float_cfg(
                "vel_limit_turns_s", minimum=0.0, strictly=True),
            "controller.config.vel_ramp_rate": float_cfg(
                "vel_ramp_rate_turns_s2", minimum=0.0, strictly=False),
            "controller.config.torque_ramp_rate": float_cfg(
                "torque_ramp_rate_nm_s", minimum=0.0, strictly=False),
            "controller.config.enable_torque_mode_vel_limit": bool_cfg(
                "enable_torque_mode_vel_limit"),
            "controller.input_torque": _Property(
                lambda: self._fmt(self._input_torque), write_input_torque),
            "controller.input_vel": _Property(
                lambda: self._fmt(self._input_vel), write_input_vel),
            "controller.torque_setpoint": _Property(lambda: self._fmt(self._torque_setpoint)),
            "controller.vel_setpoint": _Property(lambda: self._fmt(self._vel_setpoint)),
            "controller.trajectory_done": _Property(lambda: _fmt_bool(self.trajectory_done)),
            "config.enable_watchdog": _Property(
                lambda: _fmt_bool(self._cfg.watchdog_enabled), write_enable_watchdog),
            "config.watchdog_timeout": float_cfg(
                "watchdog_timeout_s", minimum=0.0, strictly=True),
            "motor.config.torque_constant": float_cfg(
                "torque_constant_nm_per_a", minimum=0.0, strictly=True),
            "motor.config.torque_lim": float_cfg("torque_limit_nm", minimum=0.0, strictly=True),
            # the motor's current limit by the line's name (0.6 moved the motor's config
            # under axis.config); the other line's name is an invalid property
            ("motor.config.current_lim" if self._saved.fw == "0.5"
             else "config.motor.current_soft_max"): current_lim,
            "controller.config.pos_gain": float_cfg("pos_gain", minimum=0.0, strictly=False),
            "controller.config.vel_integrator_limit": float_cfg(
                "vel_integrator_limit_nm", minimum=0.0, strictly=False),
            "controller.config.inertia": float_cfg(
                "inertia_nm_per_turn_s2", minimum=0.0, strictly=False),
            "controller.config.input_filter_bandwidth": float_cfg(
                "input_filter_bandwidth_hz", minimum=0.0, strictly=False),
            "trap_traj.config.vel_limit": float_cfg(
                "traj_vel_limit_turns_s", minimum=0.0, strictly=True),
            "trap_traj.config.accel_limit": float_cfg(
                "traj_accel_limit_turns_s2", minimum=0.0, strictly=True),
            "trap_traj.config.decel_limit": float_cfg(
                "traj_decel_limit_turns_s2", minimum=0.0, strictly=True),
            "controller.input_pos": _Property(
                lambda: self._fmt(self._input_pos), write_input_pos),
            "controller.pos_setpoint": _Property(lambda: self._fmt(self._pos_setpoint)),
            "encoder.pos_estimate": _Property(lambda: self._fmt(self.pos_estimate_turns)),
            "encoder.vel_estimate": _Property(lambda: self._fmt(self._vel_raw)),
            "pos_estimate": _Property(lambda: self._fmt(self.pos_estimate_turns)),
            "vel_estimate": _Property(lambda: self._fmt(self._vel_raw)),
            "motor.current_control.Iq_setpoint": _Property(
                lambda: self._fmt(self.iq_setpoint_a)),
            "motor.current_control.Iq_measured": _Property(
                lambda: self._fmt(self.iq_setpoint_a)),
        }
