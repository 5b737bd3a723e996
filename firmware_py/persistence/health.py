"""Weights worth keeping: the health a checkpoint was taken in, and the policy that judges it.

A generation is written only while the controller is healthy (the daemon checks
:func:`judge` before it saves) and records how healthy (``meta`` of the weights file, so
the format stays version 1): the supervisor state, the RMS tracking error over a window,
the weight norm, the faults in that window. ``rbfbot weights verify`` and the daemon's warm
start judge each generation again and refuse one that is not healthy, or that does not say.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from firmware_py.core.config import rng

__all__ = ["Health", "HealthPolicy", "judge"]

_KEYS = ("health_state", "health_rms_err_m", "health_weight_norm", "health_faults",
         "health_window_s")


@dataclass(frozen=True, slots=True)
class HealthPolicy:
    """When weights are worth keeping (section ``checkpoint_health`` of the daemon file)."""

    #: RMS position error over the window at most this, m.
    max_rms_err_m: float = field(default=0.05, metadata=rng(0.0, 1e3, lo_open=True))
    #: The window the RMS error and the faults are taken over, s.
    window_s: float = field(default=10.0, metadata=rng(0.0, 1e6, lo_open=True))
    #: Frobenius norm of the weights at most this (the projection bound when it is set).
    max_weight_norm: float = field(default=100.0, metadata=rng(0.0, 1e9, lo_open=True))
    #: Refuse generations that do not record their health (written before this check).
    require_record: bool = True


@dataclass(frozen=True, slots=True)
class Health:
    """The figures a checkpoint was taken with."""

    state: str
    rms_err_m: float
    weight_norm: float
    faults: int
    window_s: float

    def as_meta(self) -> dict[str, str]:
        return {"health_state": self.state, "health_rms_err_m": repr(self.rms_err_m),
                "health_weight_norm": repr(self.weight_norm),
                "health_faults": str(self.faults), "health_window_s": repr(self.window_s)}

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> Health | None:
        """The record in a weights file's meta; None when it has none or a broken one."""
        if not all(k in meta for k in _KEYS):
            return None
        try:
            return cls(str(meta["health_state"]), float(meta["health_rms_err_m"]),
                       float(meta["health_weight_norm"]), int(meta["health_faults"]),
                       float(meta["health_window_s"]))
        except (TypeError, ValueError):
            return None


def judge(health: Health | None, policy: HealthPolicy) -> str | None:
    """None when ``health`` is worth keeping under ``policy``, else the reason why not."""
    if health is None:
        return "no health record" if policy.require_record else None
    if health.state != "RUNNING":
        return f"taken in state {health.state}, not RUNNING"
    if not (math.isfinite(health.rms_err_m) and health.rms_err_m <= policy.max_rms_err_m):
        return (f"RMS tracking error {health.rms_err_m:.4g} m over {health.window_s:g} s "
                f"(at most {policy.max_rms_err_m:g} m)")
    if not (math.isfinite(health.weight_norm) and health.weight_norm <= policy.max_weight_norm):
        return f"weight norm {health.weight_norm:.4g} (at most {policy.max_weight_norm:g})"
    if health.faults:
        return f"{health.faults} fault(s) in the {health.window_s:g} s before it"
    return None
