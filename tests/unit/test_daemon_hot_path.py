"""The daemon's own per-cycle path (issue 12, item 1): no allocation that outlives a cycle,
and the lazy parts (the second-source rate buckets, the tracking errors) give what the
eager ones gave.

The allocation probe is ``tests/helpers/alloc_probe.py``. The daemon runs in-process
(plant included) on the simulated clock; its windows (loop statistics, the RMS trend) are
filled first, so what stays allocated must not grow with the number of cycles.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from alloc_probe import traced

from firmware_py.daemon.clock import SimClock
from firmware_py.daemon.command_socket import DisarmRequest, RearmRequest
from firmware_py.daemon.daemon_config import DaemonConfig
from firmware_py.daemon.loop import ControlDaemon, resolve_for_daemon
from firmware_py.daemon.safety import Fault, FaultKind, SafetyConfig
from firmware_py.daemon.safety_screens import SecondSourceDetector
from firmware_py.sim.runner import make_inprocess
from firmware_py.sim.scenario import load_sim_scenario
from hal.interface import DriveSet

#: Bytes the latest figures of a cycle may hold (the floats its objects keep, 32 B each),
#: more a transient peak may take, and how much the held memory may differ between a short
#: and a long run.
HELD_B = 2048
BUDGET_B = 512
GROWTH_B = 128


def _daemon(tmp: Path) -> ControlDaemon:
    cfg = DaemonConfig(scenario="lemniscate", transport="inprocess", bus="", rate_hz=1000.0,
                       weights_dir=str(tmp / "w"), checkpoint_interval_s=0.0,
                       stats_window=256, rms_window_s=0.01, rms_trend_len=2)
    res = resolve_for_daemon(cfg, load_sim_scenario(cfg.scenario))
    _, drives = make_inprocess(res)
    d = ControlDaemon(cfg, drives, res, SimClock(), lockstep=True, sockets=False,
                      checkpoint_thread=False)
    d.start()
    return d


def test_daemon_cycle_allocates_nothing(tmp_path: Path) -> None:
    d = _daemon(tmp_path)
    for _ in range(1000):  # fills the statistics rings and the RMS trend
        d.cycle()
    empty_net, empty_peak = traced(lambda: None, 1000)
    net_short, peak_short = traced(d.cycle, 1000)
    net_long, peak_long = traced(d.cycle, 10000)
    assert d.supervisor.state.value == "RUNNING" and d.supervisor.fault_count == 0
    # What a cycle leaves is its latest figures (a float per attribute it updates): as much
    # after 10 000 cycles as after 1 000.
    assert abs(net_long - net_short) < GROWTH_B, (net_short, net_long)
    assert net_long - empty_net < HELD_B, (net_long, empty_net)
    assert max(peak_short, peak_long) - empty_peak < HELD_B + BUDGET_B, (peak_long, empty_peak)
    d.shutdown()


def test_tracking_errors_are_those_of_the_last_cycle(tmp_path: Path) -> None:
    """``err`` is worked out when read, from the last cycle's pose and reference."""
    d = _daemon(tmp_path)
    for _ in range(300):
        d.cycle()
    e, odo, rs = d.err, d.odo, d.rs
    assert (e.ex, e.ey) == (rs.x - odo.x, rs.y - odo.y)
    assert e.dist == math.hypot(e.ex, e.ey)
    assert e.eth == math.remainder(rs.heading - odo.theta, 2.0 * math.pi)
    assert (e.ev, e.ew) == (d.stack.out.vd - odo.v, d.stack.out.wd - odo.w)
    snap = d.snapshot()["errors"]
    assert snap["pos_m"] == e.dist and snap["theta_rad"] == e.eth
    before = (e.ex, e.ey, e.eth)
    assert d.command_handler.handle(DisarmRequest())["ok"]
    # the re-arm moves the pose between cycles: err stays the last cycle's until the next
    assert d.command_handler.handle(RearmRequest(pose=(0.0, 0.0, 0.0)))["ok"]
    assert (odo.x, odo.y) == (0.0, 0.0)
    assert (d.err.ex, d.err.ey, d.err.eth) == before
    d.shutdown()


class _Eager:
    """The per-cycle token bucket the lazy one must match: tokens += elapsed x rate /
    period - new messages, capped at full, every cycle; a fault when it goes negative."""

    def __init__(self, cfg: SafetyConfig, period: float) -> None:
        self.cfg, self.period = cfg, period
        self.full = cfg.frame_rate_burst + cfg.frame_rate_margin * (
            cfg.frame_rate_window_s / period)
        self.tokens, self.t, self.seq = self.full, math.nan, 0

    def step(self, t: float, seq: int) -> bool:
        if math.isnan(self.t):
            self.t, self.seq = t, seq
            return True
        rate = 1.0 + self.cfg.frame_rate_margin
        self.tokens += max(0.0, t - self.t) * rate / self.period - (seq - self.seq)
        self.t, self.seq = t, seq
        if self.tokens < 0.0:
            self.tokens = self.full
            return False
        self.tokens = min(self.tokens, self.full)
        return True


@pytest.mark.parametrize("every", [1, 7, 50])
def test_lazy_rate_bucket_faults_where_the_eager_one_does(every: int) -> None:
    """Heartbeats every ``every`` cycles with bursts between; the lazy bucket (touched only
    on cycles with new heartbeats) faults in the same cycles as one updated every cycle."""
    cfg = SafetyConfig(frame_rate_margin=0.5, frame_rate_burst=2, frame_rate_window_s=0.2)
    period, dt = every * 1e-3, 1e-3
    rate = SecondSourceDetector(cfg)
    rate.reset()  # as at arming
    found: list[Fault] = []
    ds = DriveSet(heartbeat_period_s=period)
    eager = _Eager(cfg, period)
    f = int(eager.full)
    bursts = {400: f // 2 + 1, 401: f // 2 + 1, 1500: f + 2,
              **{k: f // 3 + 1 for k in range(2600, 2604)}}
    lazy_faults, eager_faults = [], []
    for k in range(4000):
        t = k * dt
        n = (1 if k % every == 0 else 0) + bursts.get(k, 0)
        for st in ds.status:
            st.seq += n
        ok = rate.screen(t, ds, found)
        if not ok:
            lazy_faults.append(k)
            assert found and all(f.kind is FaultKind.SECOND_SOURCE for f in found)
            found.clear()
        assert not found
        if not eager.step(t, ds.status[0].seq):
            eager_faults.append(k)
    assert lazy_faults == eager_faults and lazy_faults
