"""Number checks and limits shared by the emulated axis' configuration and controller."""

from __future__ import annotations

import math

__all__ = ["clamp", "is_finite_number", "move_toward", "require_finite"]


def require_finite(name: str, value: float, *, minimum: float | None = None,
                   strictly: bool = False) -> float:
    """Return ``value`` as float, raising ``ValueError`` if not finite or below ``minimum``
    (at or below it when ``strictly``)."""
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


def is_finite_number(value: object) -> bool:
    """True if ``value`` converts to a finite float."""
    try:
        return math.isfinite(float(value))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


def clamp(value: float, low: float, high: float) -> float:
    """Clamp ``value`` to ``[low, high]``."""
    return max(low, min(high, value))


def move_toward(current: float, target: float, max_step: float) -> float:
    """Move ``current`` toward ``target`` by at most ``max_step`` (>= 0)."""
    if target > current:
        return min(target, current + max_step)
    return max(target, current - max_step)
