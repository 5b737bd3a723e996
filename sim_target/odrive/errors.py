"""Error words of the emulated ODrive axis: the bits it latches on each firmware line.

0.6 reports ``active_errors`` (Heartbeat, Get_Error); 0.5 reports ``axis.error``. The two
lines number the same conditions differently: :data:`ERROR_BITS` maps each condition this
model latches to the line's bit. All words are unsigned 32-bit.
"""

from __future__ import annotations

from hal.odrive import can_codec as _codec

__all__ = ["ERROR_BITS", "U32_MASK", "AxisError"]

U32_MASK = 0xFFFF_FFFF
"""Mask of an unsigned 32-bit error word."""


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
    WATCHDOG_TIMER_EXPIRED = _codec.WATCHDOG_TIMER_EXPIRED
    ESTOP_REQUESTED = _codec.ESTOP_REQUESTED
    SYSTEM_LEVEL = 0x0000_0002
    """0.6 SYSTEM_LEVEL: what the SIL latches when it sees a second master."""


ERROR_BITS: dict[str, dict[str, int]] = {
    "0.6": {"watchdog": _codec.WATCHDOG_TIMER_EXPIRED, "estop": _codec.ESTOP_REQUESTED,
            "missing_estimate": 0x8, "second_master": AxisError.SYSTEM_LEVEL},
    "0.5": {"watchdog": _codec.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED_V05,
            "estop": _codec.AXIS_ERROR_ESTOP_REQUESTED_V05, "missing_estimate": 0x100,
            "second_master": 0x1},
}
"""Per firmware line: the axis error bit of each condition (0.5: ``axis.error``;
``missing_estimate`` is 0.5's ENCODER_FAILED; ``second_master``, our SIL extension, is
0.6's SYSTEM_LEVEL and 0.5's INVALID_STATE)."""
