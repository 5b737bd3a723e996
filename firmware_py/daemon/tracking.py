"""The control daemon's tracking errors: those of the latest cycle, and their RMS trend.

Each cycle :meth:`TrackingMonitor.track` adds the distance between the pose (odometry) and
the reference sample, m, to the RMS of the current window (``rms_window_s`` of control
time); a full window's RMS goes into :attr:`TrackingMonitor.trend` (the newest
``trend_len`` of them). The rest of the errors - ex, ey, heading error (zero while the
reference stands still), body speeds against the kinematic law's targets (zero while not
driving) - is worked out only when read (:attr:`TrackingMonitor.err`), from what the cycle
kept.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from firmware_py.control.odometry import Odometry
from firmware_py.control.references import RefView

__all__ = ["TrackingErrors", "TrackingMonitor"]


@dataclass(slots=True)
class TrackingErrors:
    """Errors of one cycle: position (m), heading (rad), body speeds (m/s, rad/s)."""

    ex: float = 0.0
    ey: float = 0.0
    dist: float = 0.0
    eth: float = 0.0
    ev: float = 0.0
    ew: float = 0.0


class TrackingMonitor:
    """The tracking errors of ``odo`` against ``rs`` (both updated in place by the control
    cycle), per cycle and as an RMS trend over windows of ``rms_window_s``."""

    def __init__(self, odo: Odometry, rs: RefView, rms_window_s: float,
                 trend_len: int) -> None:
        self.odo = odo
        self.rs = rs
        self.window_s = rms_window_s
        #: RMS distance error of each full window, m (newest last).
        self.trend: deque[float] = deque(maxlen=trend_len)
        self._err = TrackingErrors()
        # what :attr:`err` needs of the latest cycle beyond the pose and the reference
        self._vd = self._wd = 0.0
        self._allowed = False
        self._stale = False
        self._rms_sum = 0.0
        self._rms_n = 0
        self._rms_t0 = 0.0

    def track(self, vd: float, wd: float, allowed: bool, t_ctrl: float) -> None:
        """The tracking error of this cycle (control time ``t_ctrl``, s): its distance goes
        into the RMS trend now; the rest of :attr:`err` is worked out when it is read, from
        what it needs kept here."""
        odo, rs = self.odo, self.rs
        dist = math.hypot(rs.x - odo.x, rs.y - odo.y)
        self._vd, self._wd, self._allowed = vd, wd, allowed
        self._stale = True
        if math.isfinite(dist):
            self._rms_sum += dist * dist
            self._rms_n += 1
        if t_ctrl - self._rms_t0 >= self.window_s and self._rms_n:
            self.trend.append(math.sqrt(self._rms_sum / self._rms_n))
            self._rms_sum, self._rms_n, self._rms_t0 = 0.0, 0, t_ctrl

    @property
    def err(self) -> TrackingErrors:
        """The tracking errors of the latest cycle (pose against the reference sample, and
        body speeds against the kinematic law's targets; zero while not driving)."""
        return self.settle() if self._stale else self._err

    def settle(self) -> TrackingErrors:
        """Work out :attr:`err` from the pose and reference sample of the latest cycle
        (call it before anything moves them between cycles)."""
        odo, rs, e = self.odo, self.rs, self._err
        if self._stale:
            e.ex, e.ey = rs.x - odo.x, rs.y - odo.y
            e.dist = math.hypot(e.ex, e.ey)
            e.eth = (math.remainder(rs.heading - odo.theta, 2.0 * math.pi)
                     if rs.speed > 1e-9 else 0.0)
            e.ev, e.ew = ((self._vd - odo.v, self._wd - odo.w) if self._allowed
                          else (0.0, 0.0))
            self._stale = False
        return e

    def recent_rms(self, window_s: float, t_ctrl: float,
                   period_s: float) -> tuple[float, float] | None:
        """(RMS distance error m, over how long s) of the newest full windows covering
        ``window_s`` (or as many as there are); in a run shorter than one window, that of
        the window in progress (control time ``t_ctrl``, at least one ``period_s``). None
        before any finite error."""
        n = min(len(self.trend), max(1, math.ceil(window_s / self.window_s)))
        if n:
            rms = math.sqrt(sum(v * v for v in list(self.trend)[-n:]) / n)
            return rms, n * self.window_s
        if self._rms_n:  # a short run: the RMS window in progress
            rms = math.sqrt(self._rms_sum / self._rms_n)
            return rms, max(t_ctrl - self._rms_t0, period_s)
        return None
