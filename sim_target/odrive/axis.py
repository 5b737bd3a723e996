"""Pure-logic emulation of one ODrive motor axis for the software-in-the-loop (SIL) target.

The model is transport-agnostic: it knows nothing about CAN frames, serial lines, bytes or
clocks. The CAN Simple and ASCII front-ends decode their wire format, then call the methods
here with the current simulation time passed explicitly as ``now_s`` (seconds, float, any
epoch, expected non-decreasing). The plant calls :meth:`OdriveAxis.update` once per simulation
step with the measured motor velocity and applies the returned torque.

Units follow ODrive: velocities in turns/s, torques in Nm, times in s, currents in A.

What is emulated (as ODrive's ASCII protocol documentation, ODrive firmware fw-v0.5.6
``can_simple.cpp`` and the 0.6 documentation describe it):

* Axis states IDLE (1), CLOSED_LOOP_CONTROL (8) and the calibration-type states (a
  client waiting for them sees them; there is no real calibration): see
  :mod:`~sim_target.odrive.state_machine`.
* Control modes TORQUE, VELOCITY, POSITION (ODrive's cascade), VOLTAGE (zero torque) and
  the input modes: see :mod:`~sim_target.odrive.controller`. The power-up modes are the
  configuration's (``initial_control_mode`` / ``initial_input_mode``; a factory ODrive:
  POSITION / PASSTHROUGH).
* Limits: ``vel_limit``, ``min(torque_lim, current_lim * torque_constant)``, the torque-mode
  velocity limiter; Set_Absolute_Position moves the position estimate.
* Latched errors with the bits of the firmware line (``fw``,
  :data:`~sim_target.odrive.errors.ERROR_BITS`); any latched error disarms the axis to
  IDLE and refuses re-arming until the errors are cleared. Clearing does not re-arm.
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
* ASCII property writes (``w``) never feed the watchdog (a choice of this model: ODrive's
  ASCII protocol documentation names ``c``/``v``/``u`` as the feeding commands); the
  serial front-end should call the setter methods or :meth:`OdriveAxis.feed_watchdog`
  for those.

:class:`OdriveAxis` puts together the parts, each in its module: the configuration
(:mod:`~sim_target.odrive.axis_config`), the state machine with errors, calibration and
watchdog (:mod:`~sim_target.odrive.state_machine`), the controller's modes
(:mod:`~sim_target.odrive.controller`), the position estimate
(:mod:`~sim_target.odrive.estimate`) and the property tree
(:mod:`~sim_target.odrive.properties`).
"""

from __future__ import annotations

import dataclasses

from hal.odrive.firmware import AxisState, ControlMode, InputMode
from sim_target.odrive.axis_config import AxisConfig
from sim_target.odrive.controller import Controller, parse_control_mode, parse_input_mode
from sim_target.odrive.errors import U32_MASK, AxisError
from sim_target.odrive.estimate import PositionEstimate
from sim_target.odrive.numeric import is_finite_number, require_finite
from sim_target.odrive.properties import PropertyTable, ReadOnlyPropertyError
from sim_target.odrive.state_machine import (
    CALIBRATION_STATES,
    AxisStateMachine,
    ProcedureResult,
    parse_state,
)

# The types of the axis' arguments, results and exceptions, re-exported so that a user of
# the axis imports them with it; AxisState, ControlMode and InputMode are the protocol's
# enums of hal.odrive.firmware.
__all__ = [
    "CALIBRATION_STATES",
    "U32_MASK",
    "AxisConfig",
    "AxisError",
    "AxisState",
    "ControlMode",
    "InputMode",
    "OdriveAxis",
    "ProcedureResult",
    "ReadOnlyPropertyError",
]


class OdriveAxis:
    """One emulated ODrive axis: the commands of the drive on its state machine, watchdog,
    errors and controller.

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
        self._est = PositionEstimate()
        self._ctrl = Controller(self._cfg, self._est)
        self._sm = AxisStateMachine(self._cfg, self._ctrl)
        self._power_up()

    def _power_up(self) -> None:
        """The state after power-up or a reboot (configuration from :attr:`_saved`)."""
        for field in dataclasses.fields(AxisConfig):
            setattr(self._cfg, field.name, getattr(self._saved, field.name))
        self._sm.power_up()
        self._ctrl.power_up()
        self._properties = PropertyTable(self._cfg, self._sm, self._ctrl, self._est)

    # ------------------------------------------------------------------ read-only state

    @property
    def config(self) -> AxisConfig:
        """A copy of the current configuration (mutating it has no effect on the axis)."""
        return dataclasses.replace(self._cfg)

    @property
    def state(self) -> AxisState:
        """Current axis state (IDLE, CLOSED_LOOP_CONTROL or a calibration state)."""
        return self._sm.state

    @property
    def errors(self) -> int:
        """Latched error bit mask (u32, the line's layout; see :class:`AxisError`)."""
        return self._sm.errors & U32_MASK

    @property
    def disarm_reason(self) -> int:
        """Error bits of the fault that last disarmed the axis from closed loop (u32).

        0 if the last disarm was a requested IDLE, or since :meth:`clear_errors`.
        Intended for the 0.6 Get_Error frame's second word.
        """
        return self._sm.disarm_reason & U32_MASK

    @property
    def procedure_result(self) -> ProcedureResult:
        """Result of the last state request: SUCCESS (0), BUSY (1, calibrating), CANCELLED
        (2) or DISARMED (3).

        DISARMED means closed loop was refused because errors were latched, or the closed
        loop was ended by a fault (watchdog, estop, injected error, missing estimate).
        """
        return self._sm.procedure_result

    @property
    def control_mode(self) -> ControlMode:
        """Current control mode."""
        return self._ctrl.control_mode

    @property
    def input_mode(self) -> InputMode:
        """Current input mode."""
        return self._ctrl.input_mode

    @property
    def input_torque_nm(self) -> float:
        """Last accepted torque input [Nm] (torque command, or torque_ff of Set_Input_Vel)."""
        return self._ctrl.input_torque

    @property
    def input_vel_turns_s(self) -> float:
        """Last accepted velocity input [turns/s]."""
        return self._ctrl.input_vel

    @property
    def torque_setpoint_nm(self) -> float:
        """Controller torque setpoint [Nm] after the input mode (e.g. ramp), before limits.

        In TORQUE mode this is the torque demand; in VELOCITY mode it is the feed-forward
        added to the velocity loop (as ``controller.torque_setpoint`` on the drive). Updated
        by :meth:`update`; zero while disarmed.
        """
        return self._ctrl.torque_setpoint

    @property
    def vel_setpoint_turns_s(self) -> float:
        """Controller velocity setpoint [turns/s] after the input mode; zero while disarmed."""
        return self._ctrl.vel_setpoint

    @property
    def vel_integrator_nm(self) -> float:
        """Velocity integrator [Nm] of the velocity and position loops."""
        return self._ctrl.integrator

    @property
    def torque_output_nm(self) -> float:
        """Torque [Nm] returned by the last :meth:`update`; zeroed immediately on disarm."""
        return self._ctrl.torque_output

    @property
    def iq_setpoint_a(self) -> float:
        """Motor current [A] equivalent to :attr:`torque_output_nm` (torque / torque constant)."""
        return self._ctrl.torque_output / self._cfg.torque_constant_nm_per_a

    @property
    def trajectory_done(self) -> bool:
        """False while a TRAP_TRAJ move is under way (``controller.trajectory_done``)."""
        return self._ctrl.trajectory_done

    @property
    def pos_estimate_turns(self) -> float:
        """Position estimate [turns]: the last measured position plus the offset set by
        Set_Absolute_Position / Set_Linear_Count."""
        return self._est.pos_turns

    @property
    def pos_offset_turns(self) -> float:
        """Offset [turns] added to the measured position (Set_Absolute_Position)."""
        return self._est.offset_turns

    @property
    def input_pos_turns(self) -> float:
        """Last accepted position input [turns]."""
        return self._ctrl.input_pos

    @property
    def pos_setpoint_turns(self) -> float:
        """Controller position setpoint [turns] after the input mode."""
        return self._ctrl.pos_setpoint

    @property
    def effective_torque_limit_nm(self) -> float:
        """``min(torque_lim, current_lim * torque_constant)`` [Nm]."""
        return self._cfg.effective_torque_limit_nm

    @property
    def rejected_setpoints(self) -> int:
        """Number of setpoints refused because a value was not a finite number."""
        return self._ctrl.rejected_setpoints

    @property
    def last_feed_s(self) -> float:
        """Time [s] of the last watchdog feed (arming counts as a feed)."""
        return self._sm.last_feed_s

    def heartbeat(self) -> tuple[int, int, int, bool]:
        """Heartbeat content: ``(axis_error u32, axis_state, procedure_result, trajectory_done)``.

        Reflects the state as of the last time-taking call; the front-end should call
        :meth:`update` or :meth:`advance` before sending it.
        """
        return (self.errors, int(self._sm.state), int(self._sm.procedure_result),
                self.trajectory_done)

    # ------------------------------------------------------------------ state and errors

    def advance(self, now_s: float) -> None:
        """Process time-driven events up to ``now_s`` (end of a calibration, watchdog
        expiry) without computing torque.

        Args:
            now_s: Current simulation time [s].
        """
        self._sm.advance(now_s)

    def request_state(self, state: int, now_s: float) -> bool:
        """Handle Set_Axis_State / ``w requested_state``.

        * IDLE: always accepted; disarms and zeroes the output torque.
        * CLOSED_LOOP_CONTROL: refused while any error is latched (the axis stays IDLE and
          ``procedure_result`` becomes DISARMED, 3); otherwise arms, resets the velocity
          integrator and setpoints, and (re)starts the watchdog as if fed at ``now_s``.
          Requesting it while already armed changes nothing (but may feed the watchdog).
        * Calibration-type states (:data:`CALIBRATION_STATES`): refused like closed loop while
          errors are latched; otherwise the axis is in that state (``procedure_result``
          BUSY) for ``calibration_time_s``, then IDLE with SUCCESS (0).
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
        self._sm.advance(now_s)
        requested = parse_state(state)
        self._sm.command_feed(now_s)
        return self._sm.request(requested, now_s)

    def clear_errors(self, now_s: float) -> None:
        """Handle Clear_Errors / ASCII ``sc``: clear latched errors and the disarm reason.

        The axis state is not changed: a disarmed axis stays IDLE and must be re-armed with
        :meth:`request_state`. Feeds the watchdog only if ``watchdog_fed_by_any_command``.

        Args:
            now_s: Current simulation time [s].
        """
        self._sm.advance(now_s)
        self._sm.clear_errors()
        self._sm.command_feed(now_s)

    def estop(self, now_s: float) -> None:
        """Handle Estop: disarm to IDLE and latch ``ESTOP_REQUESTED`` (even if already IDLE).

        Args:
            now_s: Current simulation time [s].
        """
        self._sm.advance(now_s)
        self._sm.fault_condition("estop")

    def feed_watchdog(self, now_s: float) -> None:
        """Feed the watchdog (ASCII ``u``, or any setpoint-like frame the front-end maps here).

        A feed arriving after the timeout elapsed is too late: the axis is already disarmed.

        Args:
            now_s: Current simulation time [s].
        """
        self._sm.advance(now_s)
        self._sm.setpoint_feed(now_s)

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
        self._sm.advance(now_s)
        self._sm.fault(bits)

    # ------------------------------------------------------------------ setpoints and modes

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
        self._sm.advance(now_s)
        cm = parse_control_mode(control_mode)
        im = parse_input_mode(input_mode)
        self._ctrl.set_modes(cm, im)
        self._sm.command_feed(now_s)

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
        self._sm.advance(now_s)
        if not self._ctrl.set_input_torque(torque_nm):
            return False
        self._sm.setpoint_feed(now_s)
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
        self._sm.advance(now_s)
        if not self._ctrl.set_input_vel(vel_turns_s, torque_ff_nm):
            return False
        self._sm.setpoint_feed(now_s)
        return True

    def set_input_pos(self, pos_turns: float, vel_ff_turns_s: float, torque_ff_nm: float,
                      now_s: float) -> bool:
        """Handle Set_Input_Pos / ASCII ``p``: position input [turns] with velocity [turns/s]
        and torque [Nm] feed-forwards. In TRAP_TRAJ input mode a new move starts from the
        current setpoints. Non-finite values are refused (counted, no feed). Returns True
        if accepted."""
        self._sm.advance(now_s)
        if not self._ctrl.set_input_pos(pos_turns, vel_ff_turns_s, torque_ff_nm, now_s):
            return False
        self._sm.setpoint_feed(now_s)
        return True

    # ------------------------------------------------------------------ limits and gains

    def set_limits(self, vel_limit_turns_s: float, current_limit_a: float,
                   now_s: float) -> None:
        """Handle Set_Limits: ``controller.config.vel_limit`` [turns/s] and
        ``motor.config.current_lim`` [A] (both finite and > 0, else ``ValueError``)."""
        self._sm.advance(now_s)
        v = require_finite("vel_limit", vel_limit_turns_s, minimum=0.0, strictly=True)
        c = require_finite("current_lim", current_limit_a, minimum=0.0, strictly=True)
        self._cfg.vel_limit_turns_s = v
        self._cfg.current_limit_a = c
        self._sm.command_feed(now_s)

    def set_traj_vel_limit(self, vel_limit_turns_s: float, now_s: float) -> None:
        """Handle Set_Traj_Vel_Limit [turns/s] (finite, > 0)."""
        self._sm.advance(now_s)
        self._cfg.traj_vel_limit_turns_s = require_finite(
            "traj vel_limit", vel_limit_turns_s, minimum=0.0, strictly=True)
        self._sm.command_feed(now_s)

    def set_traj_accel_limits(self, accel_turns_s2: float, decel_turns_s2: float,
                              now_s: float) -> None:
        """Handle Set_Traj_Accel_Limits [turns/s^2] (finite, > 0)."""
        self._sm.advance(now_s)
        a = require_finite("traj accel_limit", accel_turns_s2, minimum=0.0, strictly=True)
        d = require_finite("traj decel_limit", decel_turns_s2, minimum=0.0, strictly=True)
        self._cfg.traj_accel_limit_turns_s2 = a
        self._cfg.traj_decel_limit_turns_s2 = d
        self._sm.command_feed(now_s)

    def set_traj_inertia(self, inertia: float, now_s: float) -> None:
        """Handle Set_Traj_Inertia [Nm/(turn/s^2)] (finite, >= 0)."""
        self._sm.advance(now_s)
        self._cfg.inertia_nm_per_turn_s2 = require_finite("inertia", inertia, minimum=0.0)
        self._sm.command_feed(now_s)

    def set_pos_gain(self, pos_gain: float, now_s: float) -> None:
        """Handle Set_Pos_Gain [(turns/s)/turn] (finite, >= 0)."""
        self._sm.advance(now_s)
        self._cfg.pos_gain = require_finite("pos_gain", pos_gain, minimum=0.0)
        self._sm.command_feed(now_s)

    def set_vel_gains(self, vel_gain: float, vel_integrator_gain: float, now_s: float) -> None:
        """Handle Set_Vel_Gains: ``vel_gain`` [Nm/(turn/s)], ``vel_integrator_gain``
        [Nm/turn] (finite, >= 0)."""
        self._sm.advance(now_s)
        g = require_finite("vel_gain", vel_gain, minimum=0.0)
        i = require_finite("vel_integrator_gain", vel_integrator_gain, minimum=0.0)
        self._cfg.vel_gain_nm_per_turn_s = g
        self._cfg.vel_integrator_gain_nm_per_turn = i
        self._sm.command_feed(now_s)

    # ------------------------------------------------------------------ position estimate

    def set_absolute_position(self, pos_turns: float, now_s: float) -> None:
        """Handle Set_Absolute_Position (0.6) / Set_Linear_Count (0.5, converted by the
        front-end): the position estimate reads ``pos_turns`` from now on; the setpoints
        move with it so that an armed position loop does not jump."""
        self._sm.advance(now_s)
        p = require_finite("position", pos_turns)
        shift = p - self._est.pos_turns
        self._est.offset_turns += shift
        self._ctrl.shift_position(shift)
        self._sm.command_feed(now_s)

    def observe_position(self, pos_turns_measured: float,
                         vel_turns_s_measured: float | None = None) -> None:
        """Record the measured motor position [turns] and, if given, velocity [turns/s]
        (the plant's encoder, drive frame) for the position loop and the ``r`` estimates."""
        self._est.observe(pos_turns_measured, vel_turns_s_measured)

    # ------------------------------------------------------------------ configuration

    def reboot(self, action: int, now_s: float) -> None:
        """Handle Reboot / ASCII ``sr``: 0 reboot, 1 save the configuration then reboot,
        2 erase it (factory settings) then reboot. The axis comes back as after power-up:
        IDLE, no errors, modes and settings from the saved configuration; the position
        offset does not survive (a 0.6 board keeps ``pos_estimate`` across nothing, so it
        restarts from the raw encoder). ``ValueError`` for another action."""
        if action not in (0, 1, 2):
            raise ValueError(f"unknown reboot action {action!r}")
        if action == 1:
            self.save_configuration()
        elif action == 2:
            self._saved = dataclasses.replace(self._factory)
        self._est.offset_turns = 0.0
        self._power_up()

    def save_configuration(self) -> None:
        """ASCII ``ss``: the current configuration becomes the power-up one."""
        self._saved = dataclasses.replace(
            self._cfg, initial_control_mode=int(self._ctrl.control_mode),
            initial_input_mode=int(self._ctrl.input_mode))

    # ------------------------------------------------------------------ one update

    def update(self, now_s: float, vel_turns_s_measured: float) -> float:
        """Advance the axis to ``now_s`` and return the motor torque [Nm] to apply.

        Checks the watchdog first (in closed loop, with the watchdog enabled, if
        ``now_s - last_feed > watchdog_timeout``: disarm to IDLE and latch
        ``WATCHDOG_TIMER_EXPIRED``). Then, only in CLOSED_LOOP_CONTROL:

        * the input mode moves the setpoints (PASSTHROUGH copies, ramps slew by rate * dt,
          POS_FILTER filters, TRAP_TRAJ follows the move);
        * TORQUE mode: the torque setpoint, optionally limited by the torque-mode velocity
          limiter;
        * VELOCITY mode: ``vel_gain * e + integrator + torque_setpoint`` with
          ``e = clamp(vel_setpoint, +-vel_limit) - measured``; the integrator integrates
          ``vel_integrator_gain * e * dt`` (dt = time since the previous update, or since
          arming), is clamped to +-torque_limit and stops integrating while the output is
          saturated in the direction of the error (anti-windup);
        * POSITION mode: ODrive's cascade, position P -> velocity PI -> torque;
        * VOLTAGE: 0 (not emulated).

        The result is always finite and within +-torque_limit; it is 0 unless armed.

        Args:
            now_s: Current simulation time [s].
            vel_turns_s_measured: Measured motor velocity [turns/s]. A non-finite value
                latches ``MISSING_ESTIMATE`` and disarms.

        Returns:
            Torque [Nm] the motor applies (also stored in :attr:`torque_output_nm`).
        """
        sm = self._sm
        sm.advance(now_s)
        if not sm.armed:
            self._ctrl.torque_output = 0.0
            return 0.0
        dt = sm.update_interval(now_s)
        if not is_finite_number(vel_turns_s_measured):
            sm.fault_condition("missing_estimate")
            return 0.0
        return self._ctrl.output_torque(float(vel_turns_s_measured), dt, float(now_s))

    # ------------------------------------------------------------------ ASCII property view

    def property_names(self) -> tuple[str, ...]:
        """Names accepted by :meth:`read_property` / :meth:`write_property` (after ``axisN.``)."""
        return self._properties.names()

    def is_property_writable(self, name: str) -> bool:
        """True if ``name`` is a known, writable property.

        Raises:
            KeyError: Unknown property.
        """
        return self._properties.is_writable(name)

    def read_property(self, name: str) -> str:
        """Read an ODrive property as ASCII ``r`` reply text.

        ``name`` is the path after the ``axisN.`` prefix, e.g. ``current_state`` or
        ``controller.config.control_mode``. Integers are decimal, floats have 6 decimals
        (as printf's ``%f``), booleans are ``1``/``0``. ``requested_state`` reads ``0``:
        requests are consumed immediately, as on the drive.

        Raises:
            KeyError: Unknown property.
        """
        return self._properties.read(name)

    def read_property_exact(self, name: str) -> str:
        """Like :meth:`read_property`, but floats in full (shortest round-trip text), as a
        binary read (CAN SDO) returns them rather than printf's 6 decimals.

        Raises:
            KeyError: Unknown property.
        """
        return self._properties.read_exact(name)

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
        write = self._properties.writer(name)
        self._sm.advance(now_s)
        write(value, float(now_s))
