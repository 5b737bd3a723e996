"""SafetySupervisor: each fault -> zero torque on the next write, IDLE, the right state;
the recovery policy; the state machine's transitions."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import replace

import pytest

from firmware_py.core.config import ConfigError, build
from firmware_py.daemon.safety import (
    Fault,
    FaultKind,
    LoopFigures,
    SafetyConfig,
    SafetyState,
    SafetySupervisor,
)
from hal.interface import DriveSet

P = 0.002
CFG = SafetyConfig(heartbeat_timeout_s=0.25, feedback_stale_periods=5,
                   max_consecutive_overruns=3, max_bus_errors=0)


def healthy(t: float) -> DriveSet:
    ds = DriveSet()
    for i in (0, 1):
        ds.status[i].axis_state = 8
        ds.status[i].stamp_s = t
        ds.feedback[i].stamp_s = t
        ds.feedback[i].pos_turns = 1.0 + i
        ds.feedback[i].vel_turns_s = 0.5
    return ds


def running(cfg: SafetyConfig = CFG, t: float = 0.0) -> SafetySupervisor:
    sup = SafetySupervisor(cfg)
    assert sup.state is SafetyState.INIT
    sup.begin_connect(t)
    assert sup.state is SafetyState.CONNECTING
    sup.connected(t)
    assert sup.state is SafetyState.ARMING
    sup.armed(t, bus_errors=0)
    assert sup.state is SafetyState.RUNNING
    return sup


def one_cycle(sup: SafetySupervisor, t: float, ds: DriveSet, overruns: int = 0,
              values: tuple[float, ...] = (0.0, 0.0, 0.0), tau: tuple[float, float] = (0.5, -0.5)
              ) -> tuple[float, float]:
    """What the loop does: check -> (controller) -> check_output -> gate -> write -> IDLE."""
    allowed = sup.check(t, ds, values, LoopFigures(P, overruns))
    if allowed:
        sup.check_output(t, *tau)
    written = sup.gate(*tau)
    if sup.idle_pending:
        sup.idle_requested(t)
    return written


# Each case: (name, how to break the drive state / loop figures at time t, expected kind, wheel)
Breaker = Callable[[DriveSet, float], dict[str, object]]


def _drive_error(ds: DriveSet, t: float) -> dict[str, object]:
    ds.status[1].axis_error = 0x800
    return {}


def _axis_state(ds: DriveSet, t: float) -> dict[str, object]:
    ds.status[0].axis_state = 1
    return {}


def _heartbeat(ds: DriveSet, t: float) -> dict[str, object]:
    ds.status[0].stamp_s = t - 0.3
    return {}


def _stale(ds: DriveSet, t: float) -> dict[str, object]:
    ds.feedback[1].stamp_s = t - 6 * P
    return {}


def _nan_feedback(ds: DriveSet, t: float) -> dict[str, object]:
    ds.feedback[0].vel_turns_s = math.nan
    return {}


def _nan_pose(ds: DriveSet, t: float) -> dict[str, object]:
    return {"values": (0.0, math.inf, 0.0)}


def _overruns(ds: DriveSet, t: float) -> dict[str, object]:
    return {"overruns": 4}


def _bus(ds: DriveSet, t: float) -> dict[str, object]:
    ds.stats.bus_errors = 1
    return {}


def _nan_output(ds: DriveSet, t: float) -> dict[str, object]:
    return {"tau": (math.nan, 0.1)}


CASES = [
    ("drive error bits", _drive_error, FaultKind.DRIVE_ERROR, 1),
    ("left closed loop", _axis_state, FaultKind.AXIS_STATE, 0),
    ("heartbeat too old", _heartbeat, FaultKind.HEARTBEAT_TIMEOUT, 0),
    ("feedback stale", _stale, FaultKind.FEEDBACK_STALE, 1),
    ("non-finite feedback", _nan_feedback, FaultKind.NONFINITE_STATE, 0),
    ("non-finite pose", _nan_pose, FaultKind.NONFINITE_STATE, None),
    ("overruns", _overruns, FaultKind.OVERRUNS, None),
    ("bus errors", _bus, FaultKind.BUS_ERROR, None),
    ("non-finite output", _nan_output, FaultKind.NONFINITE_OUTPUT, None),
]


@pytest.mark.parametrize("name,breaker,kind,wheel", CASES, ids=[c[0] for c in CASES])
def test_each_fault_zeroes_the_next_write_then_idle(name: str, breaker: Breaker,
                                                   kind: FaultKind, wheel: int | None) -> None:
    sup = running()
    t = 1.0  # well after the start of RUNNING (ages count from it at the earliest)
    for _ in range(10):  # healthy cycles pass the torque through
        t += P
        assert one_cycle(sup, t, healthy(t)) == (0.5, -0.5)
        assert sup.state is SafetyState.RUNNING
    t += P
    ds = healthy(t)
    extra = breaker(ds, t)
    allowed = sup.check(t, ds, extra.get("values", (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
                        LoopFigures(P, extra.get("overruns", 0)))  # type: ignore[arg-type]
    if allowed:  # only the output check can catch this one
        allowed = sup.check_output(t, *extra["tau"])  # type: ignore[misc]
    assert not allowed
    # the very write of this cycle is zero torque ...
    assert sup.gate(0.5, -0.5) == (0.0, 0.0)
    assert sup.state is SafetyState.FAULT
    # ... and IDLE is requested in the same cycle
    assert sup.idle_pending
    f = sup.last_fault
    assert f is not None and f.kind is kind and f.wheel == wheel and f.t_s == t
    json.dumps(f.as_dict())  # a JSON-able record
    sup.idle_requested(t)
    assert not sup.idle_pending
    assert sup.state is SafetyState.SAFE_STOP  # recovery: none
    # it stays stopped even if everything looks healthy again
    t += P
    assert one_cycle(sup, t, healthy(t)) == (0.0, 0.0)
    assert sup.state is SafetyState.SAFE_STOP
    assert not sup.poll_recovery(t + 100.0)


def test_thresholds_are_inclusive_limits() -> None:
    sup = running()
    t, period = 2.0, 0.125  # binary-exact figures
    ds = healthy(t)
    ds.status[0].stamp_s = t - 0.25  # exactly the timeout: still alive
    ds.feedback[0].stamp_s = t - 5 * period  # exactly the stale limit
    assert sup.check(t, ds, (), LoopFigures(period, 3))  # exactly max_consecutive_overruns
    assert sup.state is SafetyState.RUNNING


def test_bus_error_tolerance_counts_from_arming() -> None:
    sup = SafetySupervisor(replace(CFG, max_bus_errors=2))
    sup.begin_connect(0.0)
    sup.connected(0.0)
    sup.armed(0.0, bus_errors=10)  # errors before arming do not count
    ds = healthy(0.0)
    ds.stats.bus_errors = 12
    assert sup.check(0.0, ds, (), LoopFigures(P))
    ds.stats.bus_errors = 13
    assert not sup.check(0.0, ds, (), LoopFigures(P))
    assert sup.last_fault is not None and sup.last_fault.figures["bus_errors"] == 3


def test_simultaneous_faults_are_all_recorded() -> None:
    sup = running()
    ds = healthy(1.0)
    ds.status[0].axis_error = 1
    ds.status[1].axis_error = 2
    assert not sup.check(1.0, ds, (), LoopFigures(P))
    kinds = [(f.kind, f.wheel) for f in sup.faults]
    assert kinds == [(FaultKind.DRIVE_ERROR, 0), (FaultKind.DRIVE_ERROR, 1)]
    assert sup.fault_count == 2


def test_report_from_the_loop_faults_at_once() -> None:
    sup = running()
    sup.report(0.5, FaultKind.BUS_ERROR, "write failed: bus off")
    assert sup.state is SafetyState.FAULT and sup.idle_pending
    assert sup.gate(1.0, 1.0) == (0.0, 0.0)
    assert not sup.check(0.5, healthy(0.5), (), LoopFigures(P))


def test_no_torque_outside_running() -> None:
    sup = SafetySupervisor(CFG)
    assert not sup.check(0.0, healthy(0.0))
    assert sup.gate(1.0, 1.0) == (0.0, 0.0)
    sup.begin_connect(0.0)
    assert not sup.check(0.0, healthy(0.0))
    sup.connected(0.0)
    assert not sup.check(0.0, healthy(0.0))
    assert not sup.check_output(0.0, 0.1, 0.1)


def test_invalid_transitions_raise() -> None:
    sup = SafetySupervisor(CFG)
    with pytest.raises(RuntimeError):
        sup.armed(0.0)
    with pytest.raises(RuntimeError):
        sup.connected(0.0)
    sup.begin_connect(0.0)
    with pytest.raises(RuntimeError):
        sup.begin_connect(0.0)


def test_connect_failure_is_safe_stop() -> None:
    sup = SafetySupervisor(CFG)
    sup.begin_connect(0.0)
    sup.connect_failed(3.0, "no heartbeat from node 0")
    assert sup.state is SafetyState.SAFE_STOP
    assert sup.last_fault is not None and sup.last_fault.kind is FaultKind.CONNECT_FAILED
    assert not sup.idle_pending  # nothing was armed


def test_request_stop_from_running() -> None:
    sup = running()
    assert one_cycle(sup, P, healthy(P)) == (0.5, -0.5)
    sup.request_stop(2 * P, "SIGTERM")
    assert sup.state is SafetyState.SAFE_STOP and sup.stop_requested
    assert sup.idle_pending
    assert not sup.check(2 * P, healthy(2 * P))
    assert sup.gate(0.5, 0.5) == (0.0, 0.0)
    sup.idle_requested(2 * P)
    assert not sup.idle_pending
    assert sup.transitions[-1][1:] == ("RUNNING", "SAFE_STOP", "SIGTERM")


def test_recovery_rearm_policy() -> None:
    cfg = replace(CFG, recovery="rearm", rearm_delay_s=0.5, max_rearms=2)
    sup = running(cfg)
    t = 0.0
    for n in (1, 2):
        t += P
        ds = healthy(t)
        ds.status[0].axis_error = 0x40
        assert one_cycle(sup, t, ds) == (0.0, 0.0)
        assert sup.state is SafetyState.FAULT  # waiting for the re-arm delay
        assert not sup.poll_recovery(t + 0.25)
        assert sup.state is SafetyState.FAULT
        t += 0.5
        assert sup.poll_recovery(t)
        assert sup.state is SafetyState.ARMING and sup.rearms == n
        assert not sup.check(t, healthy(t))  # no torque while arming
        sup.armed(t, bus_errors=0)
        assert sup.state is SafetyState.RUNNING
        t += P
        assert one_cycle(sup, t, healthy(t)) == (0.5, -0.5)
    # re-arms used up: the next fault ends in SAFE_STOP
    t += P
    ds = healthy(t)
    ds.status[1].axis_error = 0x1
    assert one_cycle(sup, t, ds) == (0.0, 0.0)
    assert sup.state is SafetyState.SAFE_STOP
    assert not sup.poll_recovery(t + 10.0)


def test_failed_rearm_faults_again_and_counts() -> None:
    cfg = replace(CFG, recovery="rearm", rearm_delay_s=0.0, max_rearms=1)
    sup = running(cfg)
    ds = healthy(1.0)
    ds.status[0].axis_error = 1
    one_cycle(sup, 1.0, ds)
    assert sup.poll_recovery(1.0)
    sup.arm_failed(1.1, "drive 0 refused closed loop")
    assert sup.state is SafetyState.FAULT and sup.idle_pending
    assert sup.last_fault is not None and sup.last_fault.kind is FaultKind.ARM_FAILED
    sup.idle_requested(1.1)
    assert sup.state is SafetyState.SAFE_STOP


def test_stop_request_disables_recovery() -> None:
    cfg = replace(CFG, recovery="rearm", rearm_delay_s=0.0)
    sup = running(cfg)
    ds = healthy(1.0)
    ds.status[0].axis_error = 1
    one_cycle(sup, 1.0, ds)
    sup.request_stop(1.0)
    assert not sup.poll_recovery(5.0)
    assert sup.state is SafetyState.SAFE_STOP


def test_fault_record_and_config_validation() -> None:
    f = Fault(FaultKind.HEARTBEAT_TIMEOUT, 0, {"age_s": 0.3}, 1.5, "lost")
    assert f.as_dict() == {"kind": "heartbeat_timeout", "wheel": 0, "figures": {"age_s": 0.3},
                           "t_s": 1.5, "message": "lost"}
    cfg = build(SafetyConfig, {"recovery": "rearm", "max_rearms": 2}, "safety.yaml")
    assert cfg.recovery == "rearm" and cfg.max_rearms == 2
    with pytest.raises(ConfigError, match="safety.yaml: recover"):
        build(SafetyConfig, {"recover": "rearm"}, "safety.yaml")
    with pytest.raises(ConfigError, match="recovery"):
        build(SafetyConfig, {"recovery": "reboot"}, "safety.yaml")
    with pytest.raises(ConfigError, match="heartbeat_timeout_s"):
        build(SafetyConfig, {"heartbeat_timeout_s": 0.0}, "safety.yaml")


def test_ages_count_from_the_start_of_running() -> None:
    """Stamps from before RUNNING (e.g. on another clock reading while connecting) do not
    fault at once; silence since RUNNING began still does, heartbeat_timeout_s later."""
    sup = running(t=100.0)
    ds = healthy(0.0)  # everything stamped 100 s ago
    assert sup.check(100.0 + P, ds, (0.0,), LoopFigures(P))
    assert sup.check(100.0 + 4 * P, ds, (0.0,), LoopFigures(P))
    assert not sup.check(100.0 + 6 * P, ds, (0.0,), LoopFigures(P))  # 5 periods: stale
    assert sup.last_fault is not None and sup.last_fault.kind is FaultKind.FEEDBACK_STALE
    sup2 = running(t=100.0)
    ds = healthy(0.0)
    for k in range(1, 200):  # fresh feedback, no heartbeat since RUNNING began
        t = 100.0 + k * P
        for i in (0, 1):
            ds.feedback[i].stamp_s = t
        if not sup2.check(t, ds, (0.0,), LoopFigures(P)):
            break
    assert sup2.last_fault is not None
    assert sup2.last_fault.kind is FaultKind.HEARTBEAT_TIMEOUT
    assert t - 100.0 == pytest.approx(CFG.heartbeat_timeout_s, abs=1.5 * P)


@pytest.mark.parametrize("tau, moving, faults", [(0.3, False, True), (0.3, True, False),
                                                 (0.0, False, False)],
                         ids=["stuck under torque", "moving", "no torque"])
def test_feedback_frozen(tau: float, moving: bool, faults: bool) -> None:
    """Bit-identical estimates in feedback_frozen_count new messages under torque fault;
    changing estimates, or a wheel at rest without torque, do not."""
    sup = running()
    n = CFG.feedback_frozen_count
    found = None
    for k in range(1, n + 5):
        t = 1.0 + k * P
        ds = healthy(t)
        if moving:
            ds.feedback[0].pos_turns += k * 1e-4
        if not sup.check(t, ds, (0.0,), LoopFigures(P, last_tau_nm=(tau, 0.0))):
            found = k
            break
    if faults:
        assert found == n + 1  # the first message sets the reference, then n repeats
        f = sup.last_fault
        assert f is not None and f.kind is FaultKind.FEEDBACK_FROZEN and f.wheel == 0
        assert f.figures["tau_nm"] == tau
    else:
        assert found is None and sup.state is SafetyState.RUNNING


def test_a_latched_drive_error_is_not_hidden_by_a_later_ok_heartbeat() -> None:
    """An error seen in any heartbeat latches (HAL ``latched_error``) until clear_errors:
    a second sender's OK heartbeats do not mask it."""
    sup = running()
    ds = healthy(0.0)
    ds.status[1].latched_error = 0x800  # seen earlier; the newest heartbeat says 0
    assert ds.status[1].axis_error == 0
    assert one_cycle(sup, 0.0, ds) == (0.0, 0.0)
    f = sup.last_fault
    assert f is not None and f.kind is FaultKind.DRIVE_ERROR and f.wheel == 1
    assert f.figures["axis_error"] == 0x800


def test_a_second_master_on_the_bus_faults() -> None:
    sup = running()
    ds = healthy(0.0)
    ds.stats.foreign_commands = 3  # before arming: the baseline
    assert one_cycle(sup, 0.0, ds) == (0.5, -0.5)
    ds = healthy(P)
    ds.stats.foreign_commands = 4
    assert one_cycle(sup, P, ds) == (0.0, 0.0)
    f = sup.last_fault
    assert f is not None and f.kind is FaultKind.FOREIGN_MASTER and f.figures["frames"] == 1
