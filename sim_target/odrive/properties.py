"""The ASCII property tree of one emulated ODrive axis (``r`` / ``w``, CAN SDO by name).

Each property is the ODrive path after ``axisN.`` (``current_state``,
``controller.config.vel_gain`` ...) with a reader and, if writable, a writer. Values are
text as the firmware's ASCII protocol prints them: integers decimal, floats with 6
decimals (printf ``%f``; :meth:`PropertyTable.read_exact` gives the shortest round-trip
text, as a binary read returns them), booleans ``1``/``0``.

Writes never feed the watchdog (a choice of this model: ODrive's ASCII protocol
documentation names ``c``/``v``/``u`` as the commands that feed it). Units are those of
the properties (turns, turns/s, Nm, A, s).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from hal.odrive.firmware import InputMode
from sim_target.odrive.axis_config import AxisConfig
from sim_target.odrive.controller import Controller, parse_control_mode, parse_input_mode
from sim_target.odrive.errors import U32_MASK
from sim_target.odrive.estimate import PositionEstimate
from sim_target.odrive.numeric import require_finite
from sim_target.odrive.state_machine import AxisStateMachine, parse_state

__all__ = ["PropertyTable", "ReadOnlyPropertyError"]


class ReadOnlyPropertyError(KeyError):
    """Raised by :meth:`PropertyTable.write` for a property that cannot be written.

    Subclasses ``KeyError`` so a front-end that maps ``KeyError`` to ``invalid property``
    needs no extra case.
    """


def parse_int(name: str, text: str) -> int:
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


def parse_float(name: str, text: str) -> float:
    """Parse a float property value; non-finite values are refused (``ValueError``)."""
    try:
        f = float(text.strip())
    except ValueError as exc:
        raise ValueError(f"{name}: not a number: {text!r}") from exc
    if not math.isfinite(f):
        raise ValueError(f"{name}: not finite: {text!r}")
    return f


def parse_bool(name: str, text: str) -> bool:
    """Parse a boolean property value: ``0``/``1``/``true``/``false`` (any case)."""
    s = text.strip().lower()
    if s in ("1", "true"):
        return True
    if s in ("0", "false"):
        return False
    raise ValueError(f"{name}: not a boolean: {text!r}")


def fmt_float(value: float) -> str:
    """Format a float for an ASCII ``r`` reply as the firmware does (printf ``%f``: 6
    decimals, e.g. ``24.000000``)."""
    return format(float(value), ".6f")


def fmt_bool(value: bool) -> str:
    """Format a boolean for an ASCII ``r`` reply (``1``/``0``)."""
    return "1" if value else "0"


@dataclass(frozen=True)
class Property:
    """One entry of the property tree: a reader and an optional writer ``(text, now_s)``."""

    read: Callable[[], str]
    write: Callable[[str, float], None] | None = None


class PropertyTable:
    """The readable and writable properties of one axis, by their ODrive path.

    Reads and writes go straight to the axis' parts (``config``, ``state``,
    ``controller``, ``estimate``); the axis checks time (watchdog, calibration) before a
    write. The name of the motor's current limit is the firmware line's
    (``motor.config.current_lim`` on 0.5, ``config.motor.current_soft_max`` on 0.6).
    """

    def __init__(self, config: AxisConfig, state: AxisStateMachine, controller: Controller,
                 estimate: PositionEstimate) -> None:
        # The closures read the objects at call time; none of them is ever replaced.
        self._cfg = config
        self._sm = state
        self._ctrl = controller
        self._est = estimate
        self._exact = False
        self._entries: dict[str, Property] = {
            **self._state_entries(), **self._controller_entries(),
            **self._config_entries(), **self._estimate_entries(),
        }

    # ------------------------------------------------------------------ access

    def names(self) -> tuple[str, ...]:
        """All property paths."""
        return tuple(self._entries)

    def is_writable(self, name: str) -> bool:
        """True if ``name`` can be written (``KeyError`` if unknown)."""
        return self._entries[name].write is not None

    def read(self, name: str) -> str:
        """The value text of ``name`` (``KeyError`` if unknown)."""
        try:
            prop = self._entries[name]
        except KeyError:
            raise KeyError(name) from None
        return prop.read()

    def read_exact(self, name: str) -> str:
        """Like :meth:`read`, but floats in full (shortest round-trip text)."""
        self._exact = True
        try:
            return self.read(name)
        finally:
            self._exact = False

    def writer(self, name: str) -> Callable[[str, float], None]:
        """The writer of ``name``: ``KeyError`` if unknown, :class:`ReadOnlyPropertyError`
        if it cannot be written."""
        try:
            prop = self._entries[name]
        except KeyError:
            raise KeyError(name) from None
        if prop.write is None:
            raise ReadOnlyPropertyError(name)
        return prop.write

    def _fmt(self, value: float) -> str:
        """Float text of a read: 6 decimals, or exact within :meth:`read_exact`."""
        return repr(float(value)) if self._exact else fmt_float(value)

    # ------------------------------------------------------------------ the entries

    def _state_entries(self) -> dict[str, Property]:
        """Axis state, errors and the watchdog switch."""
        sm, cfg = self._sm, self._cfg

        def write_requested_state(text: str, now: float) -> None:
            sm.request(parse_state(parse_int("requested_state", text)), now)

        def write_error(text: str, _now: float) -> None:
            if parse_int("error", text) != 0:
                raise ValueError("error: only 0 may be written (clears errors)")
            sm.clear_errors()

        def write_enable_watchdog(text: str, now: float) -> None:
            enable = parse_bool("enable_watchdog", text)
            if enable and not cfg.watchdog_enabled:
                sm.last_feed_s = now
            cfg.watchdog_enabled = enable

        return {
            "current_state": Property(lambda: str(int(sm.state))),
            "requested_state": Property(lambda: "0", write_requested_state),
            "error": Property(lambda: str(sm.errors & U32_MASK), write_error),
            "active_errors": Property(lambda: str(sm.errors & U32_MASK)),
            "disarm_reason": Property(lambda: str(sm.disarm_reason & U32_MASK)),
            "procedure_result": Property(lambda: str(int(sm.procedure_result))),
            "config.enable_watchdog": Property(
                lambda: fmt_bool(cfg.watchdog_enabled), write_enable_watchdog),
        }

    def _controller_entries(self) -> dict[str, Property]:
        """Modes, inputs and setpoints of the controller."""
        ctrl = self._ctrl
        fmt = self._fmt

        def write_control_mode(text: str, _now: float) -> None:
            ctrl.set_modes(parse_control_mode(parse_int("control_mode", text)),
                           ctrl.input_mode)

        def write_input_mode(text: str, _now: float) -> None:
            ctrl.set_modes(ctrl.control_mode,
                           parse_input_mode(parse_int("input_mode", text)))

        def parse_input(name: str, text: str) -> float:
            try:
                return parse_float(name, text)
            except ValueError:
                ctrl.rejected_setpoints += 1
                raise

        def write_input_torque(text: str, _now: float) -> None:
            ctrl.set_input_torque(parse_input("input_torque", text))

        def write_input_vel(text: str, _now: float) -> None:
            # Unlike Set_Input_Vel, writing input_vel leaves the torque input untouched.
            ctrl.input_vel = parse_input("input_vel", text)

        def write_input_pos(text: str, now: float) -> None:
            ctrl.input_pos = parse_input("input_pos", text)
            if ctrl.input_mode == InputMode.TRAP_TRAJ:
                ctrl.plan_trajectory(now)

        return {
            "controller.config.control_mode": Property(
                lambda: str(int(ctrl.control_mode)), write_control_mode),
            "controller.config.input_mode": Property(
                lambda: str(int(ctrl.input_mode)), write_input_mode),
            "controller.input_torque": Property(lambda: fmt(ctrl.input_torque),
                                                write_input_torque),
            "controller.input_vel": Property(lambda: fmt(ctrl.input_vel), write_input_vel),
            "controller.input_pos": Property(lambda: fmt(ctrl.input_pos), write_input_pos),
            "controller.torque_setpoint": Property(lambda: fmt(ctrl.torque_setpoint)),
            "controller.vel_setpoint": Property(lambda: fmt(ctrl.vel_setpoint)),
            "controller.pos_setpoint": Property(lambda: fmt(ctrl.pos_setpoint)),
            "controller.trajectory_done": Property(lambda: fmt_bool(ctrl.trajectory_done)),
        }

    def _config_float(self, attr: str, *, strictly: bool) -> Property:
        """A float field of the configuration; a write must be finite and > 0 (``strictly``)
        or >= 0."""
        cfg = self._cfg

        def write(text: str, _now: float) -> None:
            v = parse_float(attr, text)
            require_finite(attr, v, minimum=0.0, strictly=strictly)
            setattr(cfg, attr, v)

        return Property(lambda: self._fmt(getattr(cfg, attr)), write)

    def _config_entries(self) -> dict[str, Property]:
        """Gains, limits and the motor's constants."""
        cfg = self._cfg
        # path -> (field, whether it must be > 0 rather than >= 0)
        fields = {
            "controller.config.vel_gain": ("vel_gain_nm_per_turn_s", False),
            "controller.config.vel_integrator_gain": ("vel_integrator_gain_nm_per_turn", False),
            "controller.config.vel_limit": ("vel_limit_turns_s", True),
            "controller.config.vel_ramp_rate": ("vel_ramp_rate_turns_s2", False),
            "controller.config.torque_ramp_rate": ("torque_ramp_rate_nm_s", False),
            "controller.config.pos_gain": ("pos_gain", False),
            "controller.config.vel_integrator_limit": ("vel_integrator_limit_nm", False),
            "controller.config.inertia": ("inertia_nm_per_turn_s2", False),
            "controller.config.input_filter_bandwidth": ("input_filter_bandwidth_hz", False),
            "trap_traj.config.vel_limit": ("traj_vel_limit_turns_s", True),
            "trap_traj.config.accel_limit": ("traj_accel_limit_turns_s2", True),
            "trap_traj.config.decel_limit": ("traj_decel_limit_turns_s2", True),
            "config.watchdog_timeout": ("watchdog_timeout_s", True),
            "motor.config.torque_constant": ("torque_constant_nm_per_a", True),
            "motor.config.torque_lim": ("torque_limit_nm", True),
        }
        entries = {name: self._config_float(attr, strictly=strictly)
                   for name, (attr, strictly) in fields.items()}

        def write_torque_mode_vel_limit(text: str, _now: float) -> None:
            cfg.enable_torque_mode_vel_limit = parse_bool("enable_torque_mode_vel_limit", text)

        def read_current_lim() -> str:
            if cfg.current_limit_a is not None:
                return self._fmt(cfg.current_limit_a)
            return self._fmt(cfg.torque_limit_nm / cfg.torque_constant_nm_per_a)

        def write_current_lim(text: str, _now: float) -> None:
            v = parse_float("current_lim", text)
            cfg.current_limit_a = require_finite("current_lim", v, minimum=0.0, strictly=True)

        entries["controller.config.enable_torque_mode_vel_limit"] = Property(
            lambda: fmt_bool(cfg.enable_torque_mode_vel_limit), write_torque_mode_vel_limit)
        # the motor's current limit by the line's name (0.6 moved the motor's config
        # under axis.config); the other line's name is an invalid property
        current_lim = ("motor.config.current_lim" if cfg.fw == "0.5"
                       else "config.motor.current_soft_max")
        entries[current_lim] = Property(read_current_lim, write_current_lim)
        return entries

    def _estimate_entries(self) -> dict[str, Property]:
        """The encoder estimates and the motor current (read-only)."""
        est, ctrl, cfg, fmt = self._est, self._ctrl, self._cfg, self._fmt

        def iq() -> str:
            return fmt(ctrl.torque_output / cfg.torque_constant_nm_per_a)

        return {
            "encoder.pos_estimate": Property(lambda: fmt(est.pos_turns)),
            "encoder.vel_estimate": Property(lambda: fmt(est.vel_turns_s)),
            "pos_estimate": Property(lambda: fmt(est.pos_turns)),
            "vel_estimate": Property(lambda: fmt(est.vel_turns_s)),
            "motor.current_control.Iq_setpoint": Property(iq),
            "motor.current_control.Iq_measured": Property(iq),
        }
