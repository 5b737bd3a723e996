"""Pure-logic emulation of one ODrive motor axis for the software-in-the-loop (SIL) target.

The model is transport-agnostic: it knows nothing about CAN frames, serial lines, bytes or
clocks. The CAN Simple and ASCII front-ends decode their wire format, then call the methods
here with the current simulation time passed explicitly as ``now_s`` (seconds, float, any
epoch, expected non-decreasing). The plant calls :meth:`OdriveAxis.update` once per simulation
step with the measured motor velocity and applies the returned torque.

Units follow ODrive: velocities in turns/s, torques in Nm, times in s, currents in A.

What is emulated (facts from ``/work/shared/odrive/PROTOCOL.md``):

* Axis states IDLE (1) and CLOSED_LOOP_CONTROL (8). Calibration-type requests
  (STARTUP_SEQUENCE, FULL_CALIBRATION_SEQUENCE, MOTOR_CALIBRATION, ENCODER_INDEX_SEARCH,
  ENCODER_OFFSET_CALIBRATION, HOMING) complete *instantly*: the axis ends in IDLE with
  ``procedure_result`` SUCCESS (0). There is no real calibration to perform in the SIL.
* Control modes TORQUE (1) and VELOCITY (2). VOLTAGE (0) and POSITION (3) are accepted, as a
  real drive accepts them, but are not emulated: in closed loop they produce zero torque.
  The power-on control mode is POSITION / PASSTHROUGH as on a factory-fresh ODrive, so a host
  that forgets Set_Controller_Mode gets zero torque instead of silently working.
* Input modes INACTIVE (hold setpoints), PASSTHROUGH, VEL_RAMP and TORQUE_RAMP. The position
  input modes POS_FILTER and TRAP_TRAJ are accepted and behave like INACTIVE.
* Latched errors with the 0.6 bit layout; any latched error disarms the axis to IDLE and
  refuses re-arming until the errors are cleared. Clearing does not re-arm.
* The watchdog (see :class:`AxisConfig` for which commands feed it).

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

from hal.odrive import can_codec as _codec
from hal.odrive.can_codec import AxisState, ControlMode, InputMode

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
# hal.odrive.can_codec and re-exported here (``from sim_target.odrive.axis import AxisState``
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
    """Axis error bits, 0.6 layout (``active_errors``), as plain ``int`` constants."""

    NONE = 0x0000_0000
    MISSING_ESTIMATE = 0x0000_0008
    """The velocity estimate fed to :meth:`OdriveAxis.update` was not finite."""
    INJECTED_FAULT = 0x0000_0400
    """Test hook: drive error injected by the SIL target (:meth:`OdriveAxis.inject_error`).
    Not an ODrive error; front-ends and hosts should treat it as a generic drive fault."""
    WATCHDOG_TIMER_EXPIRED = _codec.WATCHDOG_TIMER_EXPIRED
    ESTOP_REQUESTED = _codec.ESTOP_REQUESTED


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
    """Format a float for an ASCII ``r`` reply (shortest round-trip text)."""
    return repr(float(value))


def _fmt_bool(value: bool) -> str:
    """Format a boolean for an ASCII ``r`` reply (``1``/``0``)."""
    return "1" if value else "0"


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
        self._state = AxisState.IDLE
        self._errors = 0
        self._disarm_reason = 0
        self._procedure_result = ProcedureResult.SUCCESS
        self._control_mode = ControlMode.POSITION
        self._input_mode = InputMode.PASSTHROUGH
        self._input_torque = 0.0
        self._input_vel = 0.0
        self._torque_setpoint = 0.0
        self._vel_setpoint = 0.0
        self._integrator = 0.0
        self._torque_output = 0.0
        self._last_feed_s = 0.0
        self._last_update_s: float | None = None
        self._rejected_setpoints = 0
        self._properties = self._build_property_table()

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
        """Always True: no trajectories are emulated."""
        return True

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
        self._fault(AxisError.ESTOP_REQUESTED)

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
            self._fault(AxisError.MISSING_ESTIMATE)
            return 0.0
        vel = float(vel_turns_s_measured)
        self._advance_setpoints(dt)
        torque = self._control_law(vel, dt)
        limit = self._cfg.torque_limit_nm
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
        """Validate ``now_s`` and trip the watchdog if it expired by then."""
        now = _require_finite("now_s", now_s)
        if (
            self._cfg.watchdog_enabled
            and self._state == AxisState.CLOSED_LOOP_CONTROL
            and now - self._last_feed_s > self._cfg.watchdog_timeout_s
        ):
            self._fault(AxisError.WATCHDOG_TIMER_EXPIRED)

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
        """Go IDLE: zero output, integrator and all setpoints."""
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
        # Calibration-type request: completes instantly, ends IDLE.
        self._disarm()
        self._procedure_result = ProcedureResult.SUCCESS
        return True

    def _apply_modes(self, control_mode: ControlMode, input_mode: InputMode) -> None:
        if control_mode != self._control_mode:
            self._integrator = 0.0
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

    def _advance_setpoints(self, dt: float) -> None:
        """Move the internal setpoints toward the inputs according to the input mode."""
        mode = self._input_mode
        if mode == InputMode.PASSTHROUGH:
            self._vel_setpoint = self._input_vel
            self._torque_setpoint = self._input_torque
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
        limit = cfg.torque_limit_nm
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
            return p_term + self._integrator + ff
        return 0.0

    # ------------------------------------------------------------------ property table

    def _build_property_table(self) -> dict[str, _Property]:
        # The closures read self._cfg at call time; the config object is never replaced.
        def float_cfg(attr: str, *, minimum: float, strictly: bool) -> _Property:
            def read() -> str:
                return _fmt_float(getattr(self._cfg, attr))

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
                lambda: _fmt_float(self._input_torque), write_input_torque),
            "controller.input_vel": _Property(
                lambda: _fmt_float(self._input_vel), write_input_vel),
            "controller.torque_setpoint": _Property(lambda: _fmt_float(self._torque_setpoint)),
            "controller.vel_setpoint": _Property(lambda: _fmt_float(self._vel_setpoint)),
            "controller.trajectory_done": _Property(lambda: _fmt_bool(self.trajectory_done)),
            "config.enable_watchdog": _Property(
                lambda: _fmt_bool(self._cfg.watchdog_enabled), write_enable_watchdog),
            "config.watchdog_timeout": float_cfg(
                "watchdog_timeout_s", minimum=0.0, strictly=True),
            "motor.config.torque_constant": float_cfg(
                "torque_constant_nm_per_a", minimum=0.0, strictly=True),
            "motor.config.torque_lim": float_cfg("torque_limit_nm", minimum=0.0, strictly=True),
            "motor.current_control.Iq_setpoint": _Property(
                lambda: _fmt_float(self.iq_setpoint_a)),
            "motor.current_control.Iq_measured": _Property(
                lambda: _fmt_float(self.iq_setpoint_a)),
        }
