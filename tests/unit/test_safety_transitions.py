"""The supervisor's state machine: the diagram in the module doc of
``firmware_py.daemon.safety`` is its transition table, edge for edge; every event the table
does not list for a state is refused; and every state-changing method, called in every
state, either takes the table's edge for it or is refused (told methods raise
:class:`IllegalTransition`, asking ones answer as documented and change nothing)."""

from __future__ import annotations

import math
import random
import re
from collections.abc import Callable
from typing import Any

import pytest

from firmware_py.daemon import safety
from firmware_py.daemon.safety import (
    TRANSITIONS,
    FaultKind,
    IllegalTransition,
    LoopFigures,
    SafetyConfig,
    SafetyEvent,
    SafetyState,
    SafetySupervisor,
    next_state,
)
from hal.interface import DriveSet

P = 0.002
T = 0.01  # when each method under test is called, loop clock s
#: Recovery ``none`` (a fault ends in SAFE_STOP once IDLE is requested) and ``rearm``
#: (FAULT waits for a re-arm, at once: no delay).
NO_RECOVERY = SafetyConfig(recovery="none")
REARM = SafetyConfig(recovery="rearm", rearm_delay_s=0.0, max_rearms=1000)

EDGE = re.compile(r"^ {4}([A-Z_]+) +--([a-z_]+)--> +([A-Z_]+) +\(([a-z_, ]+)\)$")


def diagram() -> list[tuple[SafetyState, SafetyEvent, SafetyState, tuple[str, ...]]]:
    """The edges drawn in the module doc: (from, event, to, the methods named)."""
    assert safety.__doc__ is not None
    edges = []
    for line in safety.__doc__.splitlines():
        m = EDGE.match(line)
        if m:
            frm, event, to, methods = m.groups()
            edges.append((SafetyState(frm), SafetyEvent(event), SafetyState(to),
                          tuple(name.strip() for name in methods.split(","))))
    return edges


def methods_of_events() -> dict[str, set[SafetyEvent]]:
    """Per method named in the diagram, the events it takes."""
    out: dict[str, set[SafetyEvent]] = {}
    for _, event, _, methods in diagram():
        for name in methods:
            out.setdefault(name, set()).add(event)
    return out


def healthy(t: float) -> DriveSet:
    ds = DriveSet()
    for i in (0, 1):
        ds.status[i].axis_state = 8
        ds.status[i].stamp_s = t
        ds.feedback[i].stamp_s = t
        ds.feedback[i].pos_turns = 1.0 + i
        ds.feedback[i].vel_turns_s = 0.5
    return ds


def broken(t: float) -> DriveSet:
    ds = healthy(t)
    ds.status[0].axis_error = 0x40
    return ds


def reach(state: SafetyState, cfg: SafetyConfig) -> SafetySupervisor:
    """A supervisor brought to ``state`` the way the daemon brings it there."""
    sup = SafetySupervisor(cfg)
    if state is SafetyState.INIT:
        return sup
    sup.begin_connect(0.0)
    if state is not SafetyState.CONNECTING:
        sup.connected(0.0)
        if state is not SafetyState.ARMING:
            sup.armed(0.0, bus_errors=0)
    if state is SafetyState.FAULT:
        sup.report(0.001, FaultKind.BUS_ERROR, "write failed")
        if cfg.recovery == "rearm":
            sup.idle_requested(0.001)  # acknowledged; FAULT waits for the re-arm
    elif state is SafetyState.SAFE_STOP:
        sup.disarm(0.001)
        sup.idle_requested(0.001)
    assert sup.state is state
    return sup


def _check_output(sup: SafetySupervisor) -> bool:
    sup.check(T, healthy(T), (), LoopFigures(P))
    return sup.check_output(T, math.nan, 0.0)


#: Each state-changing method, called with what makes it act (the configuration to use,
#: the call); then the answer it gives when the table has no edge for it (None: it raises).
Act = Callable[[SafetySupervisor], Any]
METHODS: dict[str, tuple[SafetyConfig, Act, object]] = {
    "begin_connect": (NO_RECOVERY, lambda s: s.begin_connect(T), None),
    "connected": (NO_RECOVERY, lambda s: s.connected(T), None),
    "connect_failed": (NO_RECOVERY, lambda s: s.connect_failed(T, "no drives"), None),
    "armed": (NO_RECOVERY, lambda s: s.armed(T, 0), None),
    "arm_failed": (NO_RECOVERY, lambda s: s.arm_failed(T, "refused"), None),
    "request_stop": (NO_RECOVERY, lambda s: s.request_stop(T, "SIGTERM"), None),
    "check": (NO_RECOVERY, lambda s: s.check(T, broken(T), (), LoopFigures(P)), False),
    "check_output": (NO_RECOVERY, _check_output, False),
    "report": (NO_RECOVERY, lambda s: s.report(T, FaultKind.BUS_ERROR, "read failed"), "none"),
    "idle_requested": (NO_RECOVERY, lambda s: s.idle_requested(T), "none"),
    "poll_recovery": (REARM, lambda s: s.poll_recovery(T), False),
    "request_rearm": (REARM, lambda s: s.request_rearm(T, healthy(T)), "reason"),
    "disarm": (NO_RECOVERY, lambda s: s.disarm(T), False),
}


def test_the_diagram_is_the_table_both_ways() -> None:
    edges = diagram()
    assert len(edges) >= 10, "the diagram was not found in the module doc"
    drawn = [(frm, event, to) for frm, event, to, _ in edges]
    assert len(set(drawn)) == len(drawn), "an edge is drawn twice"
    table = {(frm, event, to) for (frm, event), to in TRANSITIONS.items()}
    assert set(drawn) - table == set(), "drawn but not in the table"
    assert table - set(drawn) == set(), "in the table but not drawn"


def test_the_diagram_names_the_state_changing_methods() -> None:
    named = methods_of_events()
    assert set(named) == set(METHODS)
    for name in named:
        assert callable(getattr(SafetySupervisor, name))
    # every state is reached from INIT, every event is used
    seen, todo = {SafetyState.INIT}, [SafetyState.INIT]
    while todo:
        frm = todo.pop()
        for (s, _), to in TRANSITIONS.items():
            if s is frm and to not in seen:
                seen.add(to)
                todo.append(to)
    assert seen == set(SafetyState)
    assert {event for _, event in TRANSITIONS} == set(SafetyEvent)


@pytest.mark.parametrize("state", list(SafetyState))
@pytest.mark.parametrize("event", list(SafetyEvent))
def test_next_state_refuses_what_the_table_does_not_list(state: SafetyState,
                                                         event: SafetyEvent) -> None:
    if (state, event) in TRANSITIONS:
        assert next_state(state, event) is TRANSITIONS[state, event]
        return
    with pytest.raises(IllegalTransition) as info:
        next_state(state, event)
    assert isinstance(info.value, RuntimeError)  # what callers caught before
    assert (info.value.state, info.value.event) == (state, event)
    assert state.value in str(info.value) and event.value in str(info.value)


def _snapshot(sup: SafetySupervisor) -> tuple[object, ...]:
    return (sup.state, list(sup.transitions), sup.fault_count, sup.idle_pending,
            sup.torque_allowed, sup.stop_requested, sup.rearms, repr(sup.running_since_s),
            repr(sup.state_since_s))


@pytest.mark.parametrize("state", list(SafetyState))
@pytest.mark.parametrize("method", list(METHODS))
def test_every_method_in_every_state(method: str, state: SafetyState) -> None:
    """The method takes the table's edge for it from ``state`` (the transition recorded
    unless it is a self-loop), or is refused: raises, or answers and changes no state."""
    cfg, act, declined = METHODS[method]
    sup = reach(state, cfg)
    edges = [(state, e) for e in methods_of_events()[method] if (state, e) in TRANSITIONS]
    assert len(edges) <= 1
    before = _snapshot(sup)
    if edges:
        to = TRANSITIONS[edges[0]]
        act(sup)
        assert sup.state is to
        if to is not state:
            assert sup.last_transition is not None
            assert sup.last_transition[:3] == (T, state.value, to.value)
            assert sup.state_since_s == T
        else:
            assert list(sup.transitions) == before[1]
    elif declined is None:
        with pytest.raises(IllegalTransition):
            act(sup)
        assert _snapshot(sup) == before  # refused before anything changed
    else:
        answer = act(sup)
        if declined == "reason":
            assert isinstance(answer, str) and answer
        elif declined == "none":
            assert answer is None
        else:
            assert answer is declined
        assert sup.state is state and list(sup.transitions) == before[1]
        assert not sup.torque_allowed


@pytest.mark.parametrize("state", list(SafetyState))
def test_screening_feedback_never_changes_the_state(state: SafetyState) -> None:
    sup = reach(state, NO_RECOVERY)
    ds = healthy(T)
    sup.screen_feedback(T, ds)
    ds.feedback[0].seq += 1
    ds.feedback[0].stamp_s = T + P
    ds.feedback[0].pos_turns += 100.0  # an encoder jump
    assert not sup.screen_feedback(T + P, ds)
    assert sup.state is state and sup.odometry_hold


@pytest.mark.parametrize("seed", range(4))
def test_random_walks_stay_on_the_table(seed: int) -> None:
    """Methods called in a random order with random inputs: every recorded transition is
    an edge of the table for an event of the method that made it."""
    rng = random.Random(seed)
    cfg = SafetyConfig(recovery=rng.choice(("none", "rearm")), rearm_delay_s=0.0,
                       max_rearms=3)
    sup = SafetySupervisor(cfg)
    events = methods_of_events()
    t = 0.0
    calls: dict[str, Callable[[], Any]] = {
        "begin_connect": lambda: sup.begin_connect(t),
        "connected": lambda: sup.connected(t),
        "connect_failed": lambda: sup.connect_failed(t, "no drives"),
        "armed": lambda: sup.armed(t, 0),
        "arm_failed": lambda: sup.arm_failed(t, "refused"),
        "request_stop": lambda: sup.request_stop(t),
        "check": lambda: sup.check(t, rng.choice((healthy, broken))(t), (), LoopFigures(P)),
        "check_output": lambda: sup.check_output(t, rng.choice((0.1, math.nan)), 0.0),
        "report": lambda: sup.report(t, FaultKind.BUS_ERROR, "read failed"),
        "idle_requested": lambda: sup.idle_requested(t),
        "poll_recovery": lambda: sup.poll_recovery(t),
        "request_rearm": lambda: sup.request_rearm(t, healthy(t)),
        "disarm": lambda: sup.disarm(t),
    }
    assert set(calls) == set(METHODS)
    names = sorted(calls)
    visited = set()
    for _ in range(3000):
        t += P
        name = rng.choice(names)
        frm = sup.state
        try:
            calls[name]()
        except IllegalTransition as exc:
            assert exc.state is frm and (frm, exc.event) not in TRANSITIONS
            assert exc.event in events[name]
            assert sup.state is frm
            continue
        visited.add(sup.state)
        if sup.state is frm:
            continue
        assert sup.last_transition is not None
        assert sup.last_transition[:3] == (t, frm.value, sup.state.value)
        assert any(TRANSITIONS.get((frm, e)) is sup.state for e in events[name]), (name, frm)
    assert len(visited) >= 4
