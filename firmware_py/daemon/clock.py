"""Clocks for the control daemon: the real monotonic clock and a manual one for tests.

A :class:`Clock` gives the time in seconds (``now``) and sleeps until an absolute time
(``sleep_until``). The daemon never reads the system time directly: everything time-based
(the scheduler, the safety checks, the checkpoint interval, telemetry) goes through the
clock it was given, so the same loop runs on wall time and, deterministically, on
:class:`SimClock` time (the injectable-clock idea of simple-pid).
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "MonotonicClock", "SimClock"]


@runtime_checkable
class Clock(Protocol):
    """Time source of the daemon; seconds on an arbitrary but monotonic origin."""

    def now(self) -> float:
        """Current time in s."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Return at (or as soon as possible after) time ``t_s`` in s; at once if past."""
        ...


class MonotonicClock:
    """``time.monotonic`` with ``time.sleep``; optionally busy-waits the last ``spin_s``.

    ``time.sleep`` on Linux typically wakes 50-100 us late (more without SCHED_FIFO); with
    ``spin_s`` > 0 the clock sleeps until ``t - spin_s`` and spins on ``time.monotonic``
    for the rest, which trades CPU for wake-up jitter. ``spin_s = 0`` never spins.
    """

    __slots__ = ("spin_s",)

    def __init__(self, spin_s: float = 200e-6) -> None:
        if not spin_s >= 0.0:
            raise ValueError(f"spin_s must be >= 0, got {spin_s!r}")
        self.spin_s = float(spin_s)

    def now(self) -> float:
        """``time.monotonic()`` in s."""
        return time.monotonic()

    def sleep_until(self, t_s: float) -> None:
        """Sleep until ``t_s`` (monotonic s), spinning the last ``spin_s``."""
        remaining = t_s - time.monotonic()
        if remaining <= 0.0:
            return
        coarse = remaining - self.spin_s
        if coarse > 0.0:
            time.sleep(coarse)
        if self.spin_s > 0.0:
            while time.monotonic() < t_s:
                pass
        else:
            # time.sleep may return marginally early on some platforms; top up once.
            rest = t_s - time.monotonic()
            if rest > 0.0:
                time.sleep(rest)


class SimClock:
    """Manual time for tests: ``sleep_until`` jumps the time, nothing ever really waits.

    Work takes no time unless the test says so: :meth:`advance` moves time forward now
    (the current code "took" that long), :meth:`inject_delay` makes a later ``now()`` call
    jump forward, either at the next call or at the first call at or after a given time,
    which simulates a slow cycle (an overrun) inside code the test does not control.
    """

    __slots__ = ("_t", "_pending", "sleeps")

    def __init__(self, t0_s: float = 0.0) -> None:
        self._t = float(t0_s)
        #: Delays still to apply: (trigger time s or None = next call, delay s).
        self._pending: list[tuple[float | None, float]] = []
        #: Number of ``sleep_until`` calls that moved the time (for tests).
        self.sleeps = 0

    def now(self) -> float:
        """Current simulated time in s (applies any injected delay that is due)."""
        if self._pending:
            self._apply_due()
        return self._t

    def _apply_due(self) -> None:
        keep: list[tuple[float | None, float]] = []
        for at_s, delay in self._pending:
            if at_s is None or self._t >= at_s:
                self._t += delay
            else:
                keep.append((at_s, delay))
        self._pending = keep

    def sleep_until(self, t_s: float) -> None:
        """Jump to ``t_s`` if it is in the future; otherwise return at once."""
        if self._pending:
            self._apply_due()
        if t_s > self._t:
            self._t = float(t_s)
            self.sleeps += 1

    def advance(self, dt_s: float) -> None:
        """Move the time forward by ``dt_s`` s now (``dt_s`` >= 0)."""
        if not dt_s >= 0.0:
            raise ValueError(f"dt_s must be >= 0, got {dt_s!r}")
        self._t += dt_s

    def inject_delay(self, delay_s: float, at_s: float | None = None) -> None:
        """Let time jump by ``delay_s`` s at the next ``now()`` (``at_s`` None) or at the
        first ``now()`` / ``sleep_until`` call at or after simulated time ``at_s``."""
        if not delay_s >= 0.0:
            raise ValueError(f"delay_s must be >= 0, got {delay_s!r}")
        self._pending.append((None if at_s is None else float(at_s), float(delay_s)))
