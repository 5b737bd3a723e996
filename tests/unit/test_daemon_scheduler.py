"""FixedRateScheduler on SimClock: absolute deadlines, overruns, phase-kept skipping, stats."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from firmware_py.daemon.clock import Clock, MonotonicClock, SimClock
from firmware_py.daemon.scheduler import FixedRateScheduler, LoopStats, RingStats

P = 0.002  # 500 Hz


def on_grid(sched: FixedRateScheduler, t: float) -> bool:
    n = (t - sched.t0_s) / sched.period_s
    return abs(n - round(n)) < 1e-9


# --------------------------------------------------------------------------- clocks


def test_simclock_jumps_and_never_goes_back() -> None:
    c = SimClock(5.0)
    assert isinstance(c, Clock)
    assert c.now() == 5.0
    c.sleep_until(6.5)
    assert c.now() == 6.5
    c.sleep_until(6.0)  # in the past: returns at once, time unchanged
    assert c.now() == 6.5
    c.advance(0.25)
    assert c.now() == 6.75
    with pytest.raises(ValueError):
        c.advance(-1.0)


def test_simclock_injected_delays() -> None:
    c = SimClock()
    c.inject_delay(0.1)
    assert c.now() == pytest.approx(0.1)
    assert c.now() == pytest.approx(0.1)  # applied once
    c.inject_delay(0.5, at_s=2.0)
    c.sleep_until(1.0)
    assert c.now() == pytest.approx(1.0)  # not due yet
    c.sleep_until(2.0)
    assert c.now() == pytest.approx(2.5)  # due at 2.0: time jumps


def test_monotonic_clock_sleeps_until_deadline() -> None:
    for spin in (0.0, 200e-6):
        c = MonotonicClock(spin_s=spin)
        target = c.now() + 0.003
        c.sleep_until(target)
        assert c.now() >= target
        assert c.now() - target < 0.5  # not grossly late (a wrong deadline is seconds off)
    c.sleep_until(c.now() - 1.0)  # past: returns at once
    with pytest.raises(ValueError):
        MonotonicClock(spin_s=-1.0)


# --------------------------------------------------------------------------- deadlines


def test_absolute_deadlines_and_measured_period() -> None:
    clock = SimClock(10.0)
    s = FixedRateScheduler(P, clock)
    s.start()
    for k in range(50):
        info = s.wait_next()
        assert info.k == k
        assert info.deadline_s == pytest.approx(10.0 + k * P, abs=1e-12)
        assert info.now_s == info.deadline_s
        assert info.measured_period_s == pytest.approx(P)
        assert info.missed == 0 and not info.overrun
        clock.advance(0.3 * P)  # the work of the cycle
    assert s.stats.overruns == 0
    assert s.stats.cycles == 50
    # deadlines do not drift although every cycle "worked" 0.3 P
    assert s.deadline(50) == pytest.approx(10.0 + 50 * P)


def test_wake_jitter_does_not_accumulate() -> None:
    clock = SimClock()
    s = FixedRateScheduler(P, clock)
    s.start()
    s.wait_next()
    clock.inject_delay(0.4 * P, at_s=P)  # late wake-up of cycle 1
    info = s.wait_next()
    assert info.k == 1
    assert info.late_s == pytest.approx(0.4 * P)
    assert info.measured_period_s == pytest.approx(1.4 * P)
    info = s.wait_next()  # cycle 2 is back on the grid
    assert info.k == 2
    assert info.now_s == pytest.approx(2 * P)
    assert info.measured_period_s == pytest.approx(0.6 * P)
    assert s.stats.overruns == 0


def test_overrun_is_counted_and_missed_cycles_skipped_keeping_phase() -> None:
    clock = SimClock()
    s = FixedRateScheduler(P, clock)
    s.start()
    for _ in range(3):
        s.wait_next()  # k = 0, 1, 2
    clock.advance(2.5 * P)  # cycle 2 ends at 4.5 P: deadlines 3 P and 4 P are gone
    info = s.wait_next()
    assert info.overrun
    assert info.missed == 2
    assert info.k == 5
    assert info.now_s == pytest.approx(5 * P)
    assert on_grid(s, info.now_s)
    assert info.measured_period_s == pytest.approx(3 * P)
    assert s.stats.overruns == 1
    assert s.stats.missed == 2
    assert s.stats.consecutive_overruns == 1
    info = s.wait_next()
    assert info.k == 6 and not info.overrun
    assert s.stats.consecutive_overruns == 0
    assert s.stats.max_consecutive_overruns == 1


def test_ending_exactly_on_the_deadline_is_not_an_overrun() -> None:
    clock = SimClock()
    s = FixedRateScheduler(0.5, clock)  # binary-exact period
    s.start()
    s.wait_next()
    clock.advance(0.5)
    info = s.wait_next()
    assert info.k == 1 and not info.overrun
    assert s.stats.overruns == 0


def test_consecutive_overruns() -> None:
    clock = SimClock()
    s = FixedRateScheduler(P, clock)
    s.start()
    s.wait_next()
    for n in range(1, 6):
        clock.advance(1.2 * P)
        info = s.wait_next()
        assert info.overrun and info.missed == 1
        assert on_grid(s, info.deadline_s)
        assert s.stats.consecutive_overruns == n
    s.wait_next()
    assert s.stats.consecutive_overruns == 0
    assert s.stats.max_consecutive_overruns == 5
    assert s.stats.overruns == 5


def test_restart_reanchors_without_counting() -> None:
    clock = SimClock()
    s = FixedRateScheduler(P, clock)
    s.start()
    s.wait_next()
    clock.advance(1.0)  # a deliberate blocking pause (re-arming)
    s.restart()
    info = s.wait_next()
    assert info.k == 0 and not info.overrun
    assert info.now_s == pytest.approx(1.0)
    assert s.stats.overruns == 0
    assert s.slack_s() == pytest.approx(P)


def test_rejects_bad_period() -> None:
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            FixedRateScheduler(bad, SimClock())


# --------------------------------------------------------------------------- statistics


def test_ring_stats_preallocated_and_wrapping() -> None:
    r = RingStats(4)
    buf = r.buf
    assert math.isnan(r.summary()["mean"]) and math.isnan(r.last())
    for v in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        r.add(v)
    assert r.buf is buf  # never reallocated
    assert r.count == 4
    assert sorted(r.values().tolist()) == [3.0, 4.0, 5.0, 6.0]
    assert r.last() == 6.0
    sm = r.summary()
    assert sm["mean"] == pytest.approx(4.5)
    assert sm["std"] == pytest.approx(np.std([3.0, 4.0, 5.0, 6.0]))
    assert sm["max"] == 6.0 and sm["min"] == 3.0
    assert sm["p99"] == pytest.approx(np.percentile([3.0, 4.0, 5.0, 6.0], 99))
    with pytest.raises(ValueError):
        RingStats(0)


def test_loop_stats_figures_from_the_scheduler() -> None:
    clock = SimClock()
    s = FixedRateScheduler(P, clock, stats_len=1000)
    s.start()
    exec_times = [0.1 * P, 0.2 * P, 0.3 * P, 0.4 * P] * 25
    s.wait_next()
    for e in exec_times:
        clock.advance(e)
        s.wait_next()
    sm = s.stats.summary()
    assert sm["cycles"] == 101
    assert sm["exec_s"]["mean"] == pytest.approx(0.25 * P)
    assert sm["exec_s"]["max"] == pytest.approx(0.4 * P)
    assert sm["period_s"]["mean"] == pytest.approx(P)
    assert sm["period_s"]["std"] == pytest.approx(0.0, abs=1e-12)
    assert sm["overruns"] == 0
    # one overrun shows in the period statistics
    clock.advance(1.5 * P)
    s.wait_next()
    sm = s.stats.summary()
    assert sm["overruns"] == 1
    assert sm["period_s"]["max"] == pytest.approx(2 * P)
    assert sm["exec_s"]["max"] == pytest.approx(1.5 * P)
    assert LoopStats(16).summary()["cycles"] == 0


def test_real_clock_smoke() -> None:
    """A short run on the real clock keeps the grid (loose bounds: CI machines are noisy)."""
    clock = MonotonicClock(spin_s=0.0)
    s = FixedRateScheduler(0.005, clock)
    t = time.monotonic()
    s.start()
    for _ in range(20):
        info = s.wait_next()
    assert info.k >= 19
    assert time.monotonic() - t >= 19 * 0.005
    assert on_grid(s, info.deadline_s)


def test_wake_up_latency_is_recorded_as_cyclictest_measures_it() -> None:
    """late = wake-up time - deadline, one value per primed cycle, in the telemetry summary."""
    clock = SimClock()
    s = FixedRateScheduler(P, clock)
    s.start()
    s.wait_next()  # cycle 0 runs at once: not a wake-up from a sleep
    for late in (0.0, 0.3 * P, 0.1 * P):
        clock.inject_delay(late, at_s=s.next_deadline())
        assert s.wait_next().late_s == pytest.approx(late)
    sm = s.stats.summary()["late_s"]
    assert s.stats.late.count == 3
    assert sm["max"] == pytest.approx(0.3 * P) and sm["min"] == pytest.approx(0.0)
    assert sm["mean"] == pytest.approx(0.4 * P / 3)
