"""Fixed-rate cycle scheduling on absolute deadlines, and loop statistics.

Cycle ``k`` is due at ``t0 + k * period``. Deadlines are absolute, so wake-up jitter never
accumulates into drift. When the work of a cycle ends after the next deadline (an
*overrun*), the overrun is counted and the deadlines already in the past are skipped: the
next cycle is the first one whose deadline is still ahead, so the phase of the grid is kept
(the loop of ros2_control's controller manager does the same). The period handed to the
controller is the MEASURED one: the time between the starts of two executed cycles.

:class:`LoopStats` keeps the measured periods and execution times of the last ``n`` cycles
in preallocated ring buffers and reports mean, standard deviation, 99th percentile and
maximum, like the controller manager's statistics.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_py.daemon.clock import Clock

__all__ = ["CycleInfo", "FixedRateScheduler", "LoopStats", "RingStats"]


@dataclass(slots=True)
class CycleInfo:
    """What :meth:`FixedRateScheduler.wait_next` returns for one executed cycle.

    Attributes:
        k: index of the cycle on the deadline grid (skipped cycles leave gaps).
        deadline_s: its deadline ``t0 + k * period`` in clock s.
        now_s: the time the wait returned (the start of the cycle) in clock s.
        measured_period_s: ``now_s`` minus the start of the previous executed cycle, s
            (the nominal period for the first cycle).
        missed: cycles skipped just before this one because of an overrun (0 normally).
        overrun: True when the previous cycle's work ran past the deadline that was due
            next (then ``missed`` > 0).
        late_s: ``now_s - deadline_s``: the wake-up latency, s.
    """

    k: int = -1
    deadline_s: float = 0.0
    now_s: float = 0.0
    measured_period_s: float = 0.0
    missed: int = 0
    overrun: bool = False
    late_s: float = 0.0


def _p99(v: np.ndarray) -> float:
    """The 99th percentile of ``v`` as ``np.percentile`` computes it (linear interpolation
    between the two nearest order statistics), by a partial sort: about 5x faster, which
    matters in a snapshot built inside a 1 ms cycle."""
    pos = 0.99 * (v.shape[0] - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, v.shape[0] - 1)
    part = np.partition(v, (lo, hi))
    return float(part[lo] + (pos - lo) * (part[hi] - part[lo]))


class RingStats:
    """Last ``n`` values of one figure in a preallocated float64 ring buffer.

    The buffer is an ``array('d')``: storing a float there costs about half of a numpy
    item assignment, and the loop stores three a cycle; the statistics read it through a
    numpy view of the same memory.
    """

    __slots__ = ("buf", "count", "_i", "_n", "_view")

    def __init__(self, n: int) -> None:
        if n < 1:
            raise ValueError(f"ring length must be >= 1, got {n}")
        self.buf = array("d", bytes(8 * n))
        self._view = np.frombuffer(self.buf, dtype=np.float64)
        self._n = n
        self.count = 0
        self._i = 0

    def add(self, value: float) -> None:
        """Store one value (overwrites the oldest once full)."""
        i = self._i
        self.buf[i] = value
        i += 1
        self._i = 0 if i == self._n else i
        if self.count < self._n:
            self.count += 1

    def clear(self) -> None:
        self.count = 0
        self._i = 0

    def values(self) -> np.ndarray:
        """The stored values (a view, oldest-first order is NOT guaranteed)."""
        return self._view[: self.count]

    def last(self) -> float:
        """The newest value (nan when empty)."""
        if self.count == 0:
            return math.nan
        return float(self.buf[self._i - 1])

    def summary(self) -> dict[str, float]:
        """mean, std, p99, max and min of the stored values (nan when empty)."""
        if self.count == 0:
            nan = math.nan
            return {"mean": nan, "std": nan, "p99": nan, "max": nan, "min": nan}
        v = self.values()
        return {"mean": float(v.mean()), "std": float(v.std()), "p99": _p99(v),
                "max": float(v.max()), "min": float(v.min())}


class LoopStats:
    """Measured periods and execution times of the last ``n`` cycles, and overrun counts.

    Attributes:
        period: ring of measured periods, s.
        exec: ring of execution times (cycle start to the next ``wait_next`` call), s.
        late: ring of wake-up latencies (wake-up time minus the deadline), s; what
            cyclictest measures (``make bench``'s loop rows compare the two).
        cycles: executed cycles.
        overruns: cycles whose work ended after the next deadline.
        missed: deadlines skipped because of overruns.
        consecutive_overruns: overruns in a row up to the latest cycle (0 after a good one).
        max_consecutive_overruns: the longest such run so far.
    """

    __slots__ = ("period", "exec", "late", "cycles", "overruns", "missed",
                 "consecutive_overruns", "max_consecutive_overruns")

    def __init__(self, n: int = 4096) -> None:
        self.period = RingStats(n)
        self.exec = RingStats(n)
        self.late = RingStats(n)
        self.cycles = 0
        self.overruns = 0
        self.missed = 0
        self.consecutive_overruns = 0
        self.max_consecutive_overruns = 0

    def summary(self) -> dict[str, Any]:
        """Plain dict for telemetry: ``period_s``, ``exec_s`` and ``late_s`` summaries and
        counters."""
        return {"period_s": self.period.summary(), "exec_s": self.exec.summary(),
                "late_s": self.late.summary(),
                "cycles": self.cycles, "overruns": self.overruns, "missed": self.missed,
                "consecutive_overruns": self.consecutive_overruns,
                "max_consecutive_overruns": self.max_consecutive_overruns}


class FixedRateScheduler:
    """Absolute-deadline scheduler: cycle ``k`` is due at ``t0 + k * period_s``.

    Usage::

        sched = FixedRateScheduler(0.002, clock)
        sched.start()
        while running:
            info = sched.wait_next()   # sleeps until the next deadline
            ... one cycle, using info.measured_period_s ...

    ``start`` anchors the grid at the current time (cycle 0 runs at once). Call it again
    (:meth:`restart`) after a deliberate blocking operation such as re-arming the drives, so
    the pause is neither counted as an overrun nor measured as a period.
    """

    def __init__(self, period_s: float, clock: Clock, stats_len: int = 4096) -> None:
        if not (period_s > 0.0 and math.isfinite(period_s)):
            raise ValueError(f"period_s must be a finite number > 0, got {period_s!r}")
        self.period_s = float(period_s)
        self.clock = clock
        self.stats = LoopStats(stats_len)
        self.t0_s = math.nan
        self._k = -1
        self._last_start = math.nan
        self._started = False
        self.info = CycleInfo()

    @property
    def started(self) -> bool:
        return self._started

    def start(self, t0_s: float | None = None) -> None:
        """Anchor the grid at ``t0_s`` (default: now); the next ``wait_next`` is cycle 0."""
        self.t0_s = self.clock.now() if t0_s is None else float(t0_s)
        self._k = -1
        self._last_start = math.nan
        self._started = True
        self.stats.consecutive_overruns = 0

    restart = start

    def deadline(self, k: int) -> float:
        """Deadline of cycle ``k`` in clock s."""
        return self.t0_s + k * self.period_s

    def next_deadline(self) -> float:
        """Deadline of the cycle after the current one, s."""
        return self.deadline(self._k + 1)

    def slack_s(self) -> float:
        """Time left until the next deadline, s (negative when already late)."""
        return self.t0_s + (self._k + 1) * self.period_s - self.clock.now()

    def wait_next(self) -> CycleInfo:
        """Finish the current cycle and sleep until the next deadline; see the module doc.

        Returns the same :class:`CycleInfo` object every time, updated in place.
        """
        if not self._started:
            self.start()
        clock, st, info = self.clock, self.stats, self.info
        end = clock.now()
        start = self._last_start
        primed = not math.isnan(start)
        if primed:
            st.exec.add(end - start)
        k = self._k + 1
        deadline = self.t0_s + k * self.period_s
        missed = 0
        if primed and end > deadline:
            # Overrun: skip every deadline already reached, keep the phase of the grid.
            missed = int(math.floor((end - deadline) / self.period_s)) + 1
            k += missed
            deadline = self.t0_s + k * self.period_s
            st.overruns += 1
            st.missed += missed
            st.consecutive_overruns += 1
            if st.consecutive_overruns > st.max_consecutive_overruns:
                st.max_consecutive_overruns = st.consecutive_overruns
        elif primed:
            st.consecutive_overruns = 0
        clock.sleep_until(deadline)
        now = clock.now()
        if primed:
            measured = now - start
            st.period.add(measured)
        else:
            measured = self.period_s
        st.cycles += 1
        self._k = k
        self._last_start = now
        info.k, info.deadline_s, info.now_s = k, deadline, now
        info.measured_period_s, info.missed, info.overrun = measured, missed, missed > 0
        info.late_s = late = now - deadline
        if primed:
            st.late.add(late)
        return info
