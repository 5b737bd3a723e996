"""The errors of the ODrive codecs, one typed hierarchy for CAN Simple and ASCII.

Both codecs raise a subclass of :class:`CodecError` (a ``ValueError``) for every byte
sequence, line or value they refuse, and nothing else. Each error carries a short machine
``reason`` (the rule that was broken, e.g. ``"dlc"`` or ``"number"``) and a human
``detail``; ``str(err)`` is ``"reason: detail"``.

* :class:`FrameError`: a CAN frame, or a message to encode as one
  (:mod:`hal.odrive.can_codec`);
* :class:`LineError`: an ASCII line, or a value to format into one
  (:mod:`hal.odrive.ascii_codec`).
"""

from __future__ import annotations

__all__ = ["CodecError", "FrameError", "LineError"]


class CodecError(ValueError):
    """Input an ODrive codec refuses: ``reason`` names the rule, ``detail`` the instance."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason: str = reason
        self.detail: str = detail


class FrameError(CodecError):
    """A CAN frame (or a message to encode) is invalid.

    ``reason`` is one of:

    * ``"dlc"``: data length not valid for the command (includes truncated frames);
    * ``"unknown_id"``: arbitration ID outside 11 bits, or a cmd id the line does not have;
    * ``"non_finite"``: NaN or +-inf in a float field;
    * ``"rtr"``: RTR frame on an ID that is not requestable;
    * ``"range"``: value does not fit its field (encode side), e.g. u32 < 0, float32 overflow;
    * ``"node"``: node id outside 0..63 (or cmd id outside 0..31);
    * ``"type"``: object given to ``encode`` is not a message of the CAN codec, or not
      one of the line ``fw``.
    """


class LineError(CodecError):
    """An ASCII line (or a value to format) is invalid.

    ``reason`` is one of ``"unknown_command"``, ``"arg_count"``, ``"number"`` (not a
    plain decimal number), ``"non_finite"`` (NaN/inf), ``"axis"`` (axis not 0/1),
    ``"property"`` (bad property name), ``"range"`` (integer out of range), ``"format"``
    (other malformed text, e.g. forbidden characters), ``"error_reply"`` (the drive
    answered with an error string where a value was expected).
    """
