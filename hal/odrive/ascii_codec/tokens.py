"""The words of an ASCII line: numbers, axis numbers, property names and property values.

Both directions use the same grammar, so that no line one side writes is refused by the
other:

* Parsers accept any plain decimal number (optional sign, ASCII digits, optional fraction,
  optional exponent) and reject NaN/inf, hex, underscores, other scripts' digits and other
  ``float()`` extras; integers of more than :data:`MAX_INT_DIGITS` digits are out of range.
* Host commands write floats with 6 significant digits (``format(x, ".6g")``, e.g.
  ``0.15``, ``-1.5e-07``, :func:`format_cmd_float`): a relative resolution of 1e-6 is far
  finer than a drive's torque/velocity resolution and keeps the lines short.
* An axis is 0 or 1; a property is a dotted name (``axis0.controller.config.vel_limit``); a
  written value is letters, digits and ``_.+-``, never NaN/inf.

Every refusal raises :class:`~hal.odrive.codec_errors.LineError`.
"""

from __future__ import annotations

import math
import re
from typing import Final

from hal.odrive.codec_errors import LineError

__all__ = ["INT_RE", "MAX_INT_DIGITS", "N_AXES", "NONFINITE_RE", "U32_MAX", "check_axis",
           "check_value_text", "format_cmd_float", "parse_axis", "parse_float",
           "parse_property", "parse_uint"]

N_AXES: Final = 2
U32_MAX: Final = 0xFFFF_FFFF
MAX_INT_DIGITS: Final = 40
"""Longest integer text converted (far beyond u64; Python refuses > 4300 digits)."""
_CMD_FLOAT_FMT: Final = ".6g"

# re.ASCII: ``\d`` is 0-9 only (str.isdigit, int() and float() also take other scripts'
# digits, such as "\uff11", which no drive sends).
_FLOAT_RE: Final = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
NONFINITE_RE: Final = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE | re.ASCII)
_UINT_RE: Final = re.compile(r"\d+", re.ASCII)
INT_RE: Final = re.compile(r"[+-]?\d+", re.ASCII)
_PROPERTY_RE: Final = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*")
_VALUE_RE: Final = re.compile(r"[A-Za-z0-9_.+\-]+")
_isfinite = math.isfinite


def parse_float(tok: str) -> float:
    """A plain decimal number; ``"non_finite"`` for NaN/inf (and 1e999), else ``"number"``."""
    if _FLOAT_RE.fullmatch(tok) is None:
        if NONFINITE_RE.fullmatch(tok) is not None:
            raise LineError("non_finite", tok)
        raise LineError("number", tok)
    v = float(tok)
    if not _isfinite(v):  # e.g. 1e999
        raise LineError("non_finite", tok)
    return v


def parse_uint(tok: str, limit: int) -> int:
    """Unsigned decimal digits, at most ``limit`` (``"range"`` beyond)."""
    if _UINT_RE.fullmatch(tok) is None:
        raise LineError("number", tok[:40])
    if len(tok) > MAX_INT_DIGITS:
        raise LineError("range", f"{tok[:20]}... ({len(tok)} digits)")
    v = int(tok)
    if v > limit:
        raise LineError("range", tok)
    return v


def parse_axis(tok: str) -> int:
    """An axis number, 0 or 1 (``"axis"`` for another number)."""
    if _UINT_RE.fullmatch(tok) is None:
        raise LineError("number", f"axis {tok!r}")
    if len(tok) > 3 or int(tok) >= N_AXES:
        raise LineError("axis", f"axis {tok!r} is not 0 or 1")
    return int(tok)


def parse_property(tok: str) -> str:
    """A dotted property name, returned as it is (``"property"`` if it is not one)."""
    if _PROPERTY_RE.fullmatch(tok) is None:
        raise LineError("property", tok)
    return tok


def check_value_text(value: str) -> str:
    """The value text of ``w``: letters, digits, ``_.+-``; not NaN/inf (nor 1e999)."""
    if NONFINITE_RE.fullmatch(value) is not None:
        raise LineError("non_finite", value)
    if _VALUE_RE.fullmatch(value) is None:
        raise LineError("format", f"value {value[:40]!r}")
    if _FLOAT_RE.fullmatch(value) is not None and not _isfinite(float(value)):
        raise LineError("non_finite", value[:40])
    return value


def format_cmd_float(x: float) -> str:
    """A float of a host command, with 6 significant digits (NaN/inf: ``"non_finite"``)."""
    if not _isfinite(x):
        raise LineError("non_finite", repr(x))
    return format(x, _CMD_FLOAT_FMT)


def check_axis(axis: int) -> int:
    """``axis`` if it is 0 or 1, else ``"axis"``."""
    if axis not in (0, 1):
        raise LineError("axis", f"axis {axis!r} is not 0 or 1")
    return axis
