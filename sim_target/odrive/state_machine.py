"""The state machine of one emulated ODrive axis: states, latched errors, calibration, watchdog.

* States IDLE (1) and CLOSED_LOOP_CONTROL (8). Calibration-type requests
  (:data:`CALIBRATION_STATES`) put the axis in that state with ``procedure_result`` BUSY
  for ``calibration_time_s``, then IDLE with SUCCESS: a client waiting for the state sees
  it. There is no real calibration. Requesting UNDEFINED (0, "no request") is a no-op.
* Latched errors (the bits of :data:`~sim_target.odrive.errors.ERROR_BITS`): any latched
  error disarms the axis to IDLE and refuses arming until the errors are cleared;
  clearing does not re-arm.
* The watchdog: in closed loop, strictly more than ``watchdog_timeout_s`` since the last
  feed latches WATCHDOG_TIMER_EXPIRED. Which commands feed it is the configuration's
  (``watchdog_fed_by_any_command``); a feed after expiry is too late.

Arming and disarming reset the controller (inputs and setpoints zeroed), so a stale
setpoint never comes back after a fault. Times in s.
"""

from __future__ import annotations

from enum import IntEnum

from hal.odrive.firmware import AxisState
from sim_target.odrive.axis_config import AxisConfig
from sim_target.odrive.controller import Controller
from sim_target.odrive.errors import ERROR_BITS, U32_MASK
from sim_target.odrive.numeric import require_finite

__all__ = ["CALIBRATION_STATES", "AxisStateMachine", "ProcedureResult", "parse_state"]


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
"""Requests that complete back to IDLE with ``procedure_result`` SUCCESS after
``calibration_time_s``."""


class ProcedureResult(IntEnum):
    """ODrive ``procedure_result`` values reported in the heartbeat (the subset used here)."""

    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3
    """Closed loop was refused (errors latched) or ended by a fault."""


def parse_state(state: int) -> AxisState:
    """``state`` as an :class:`AxisState` (``ValueError`` for an unknown value)."""
    try:
        return AxisState(int(state))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"unknown axis state {state!r}") from exc


class AxisStateMachine:
    """State, latched errors, procedure result, calibration timer and watchdog of one axis.

    Attributes:
        state: Current :class:`AxisState`.
        errors: Latched error bits (u32).
        disarm_reason: Error bits of the fault that last ended closed loop (u32); 0 after a
            requested IDLE or a clear.
        procedure_result: Result of the last state request.
        last_feed_s: Time [s] of the last watchdog feed (arming counts as a feed).
    """

    def __init__(self, config: AxisConfig, controller: Controller) -> None:
        self._cfg = config
        self._ctrl = controller
        self.power_up()

    def power_up(self) -> None:
        """IDLE, no errors, SUCCESS; the error bits of the configured firmware line."""
        self._bits = ERROR_BITS[self._cfg.fw]
        self.state = AxisState.IDLE
        self.errors = 0
        self.disarm_reason = 0
        self.procedure_result = ProcedureResult.SUCCESS
        self.last_feed_s = 0.0
        self._last_update_s: float | None = None
        self._calibration_end_s: float | None = None

    @property
    def armed(self) -> bool:
        """True in CLOSED_LOOP_CONTROL."""
        return self.state == AxisState.CLOSED_LOOP_CONTROL

    def advance(self, now_s: float) -> None:
        """Validate ``now_s`` (finite, else ``ValueError``), end a calibration that is due,
        and trip the watchdog if it expired by then."""
        now = require_finite("now_s", now_s)
        end = self._calibration_end_s
        if end is not None and now + 1e-12 >= end:
            self._calibration_end_s = None
            self.state = AxisState.IDLE
            self.procedure_result = ProcedureResult.SUCCESS
        if (
            self._cfg.watchdog_enabled
            and self.state == AxisState.CLOSED_LOOP_CONTROL
            and now - self.last_feed_s > self._cfg.watchdog_timeout_s
        ):
            self.fault(self._bits["watchdog"])

    def update_interval(self, now_s: float) -> float:
        """Seconds [s] since the previous update in closed loop (0 at the first one after
        arming, never negative); books ``now_s`` as the latest update."""
        now = float(now_s)
        last = self._last_update_s if self._last_update_s is not None else now
        self._last_update_s = max(now, last)
        return max(0.0, now - last)

    # ------------------------------------------------------------------ watchdog

    def command_feed(self, now_s: float) -> None:
        """Feed on a non-setpoint command, only under the 0.5 rule."""
        if self._cfg.watchdog_fed_by_any_command:
            self.last_feed_s = float(now_s)

    def setpoint_feed(self, now_s: float) -> None:
        """Feed on an accepted setpoint or an explicit feed (both rules)."""
        self.last_feed_s = float(now_s)

    # ------------------------------------------------------------------ errors

    def fault(self, bits: int) -> None:
        """Latch ``bits`` and disarm; a closed loop ended this way reports DISARMED."""
        self.errors = (self.errors | bits) & U32_MASK
        if self.state == AxisState.CLOSED_LOOP_CONTROL:
            self.disarm_reason = bits & U32_MASK
            self.procedure_result = ProcedureResult.DISARMED
        self.disarm()

    def fault_condition(self, condition: str) -> None:
        """Latch the line's bit of ``condition`` (a key of ``ERROR_BITS[fw]``) and disarm."""
        self.fault(self._bits[condition])

    def clear_errors(self) -> None:
        """Clear the latched errors and the disarm reason (the state is not changed)."""
        self.errors = 0
        self.disarm_reason = 0

    # ------------------------------------------------------------------ states

    def disarm(self) -> None:
        """Go IDLE: reset the controller; abort a calibration (CANCELLED)."""
        if self._calibration_end_s is not None:
            self._calibration_end_s = None
            self.procedure_result = ProcedureResult.CANCELLED
        self.state = AxisState.IDLE
        self._ctrl.reset()
        self._last_update_s = None

    def request(self, requested: AxisState, now_s: float) -> bool:
        """Carry out a state request at ``now_s``; False if it was refused (errors latched).

        IDLE always succeeds; CLOSED_LOOP_CONTROL arms (resetting the controller and
        feeding the watchdog) unless already armed; a calibration-type state runs for
        ``calibration_time_s``; UNDEFINED does nothing.
        """
        if requested == AxisState.UNDEFINED:
            return True
        if requested == AxisState.IDLE:
            self.disarm()
            self.procedure_result = ProcedureResult.SUCCESS
            return True
        if self.errors:
            # Errors always disarm, so the axis is IDLE here already.
            self.procedure_result = ProcedureResult.DISARMED
            return False
        if requested == AxisState.CLOSED_LOOP_CONTROL:
            if self.state != AxisState.CLOSED_LOOP_CONTROL:
                self.state = AxisState.CLOSED_LOOP_CONTROL
                self._ctrl.reset()
                self.last_feed_s = float(now_s)
                self._last_update_s = float(now_s)
            self.procedure_result = ProcedureResult.SUCCESS
            return True
        # Calibration-type request: the axis is in that state (procedure BUSY) for
        # calibration_time_s, then IDLE with SUCCESS.
        self.disarm()
        if self._cfg.calibration_time_s <= 0.0:
            self.procedure_result = ProcedureResult.SUCCESS
            return True
        self.state = requested
        self.procedure_result = ProcedureResult.BUSY
        self._calibration_end_s = float(now_s) + self._cfg.calibration_time_s
        return True
