"""rbfbot monitor: pure rendering of snapshots, --once with and without a daemon."""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from firmware_py.daemon.clock import SimClock
from firmware_py.daemon.daemon_config import DaemonConfig
from firmware_py.daemon.loop import ControlDaemon, resolve_for_daemon
from firmware_py.daemon.monitor import (
    History,
    follow_snapshots,
    render,
    render_waiting,
    run_monitor,
    sparkline,
    torque_bar,
)
from firmware_py.daemon.telemetry import TelemetryPublisher, jsonable
from firmware_py.sim.runner import make_inprocess
from firmware_py.sim.scenario import load_sim_scenario


def text_of(renderable: Any, width: int = 80) -> str:
    console = Console(record=True, width=width, color_system=None)
    console.print(renderable)
    return console.export_text()


@pytest.fixture(scope="module")
def live_snapshot(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A real snapshot: the daemon after 2 simulated seconds on the in-process plant."""
    tmp = tmp_path_factory.mktemp("mon")
    cfg = DaemonConfig(scenario="sinusoid_push", transport="inprocess", bus="",
                       weights_dir=str(tmp / "w"), checkpoint_interval_s=0.0,
                       rms_window_s=0.1)
    res = resolve_for_daemon(cfg, load_sim_scenario(cfg.scenario))
    plant, drives = make_inprocess(res)
    d = ControlDaemon(cfg, drives, res, SimClock(), lockstep=True, sockets=False,
                      checkpoint_thread=False, truth=lambda: plant.pose)
    d.start()
    for _ in range(1000):
        d.cycle()
    snap = json.loads(json.dumps(jsonable(d.snapshot())))  # exactly what goes on the wire
    d.shutdown()
    return snap


def test_render_live_snapshot(live_snapshot: dict[str, Any]) -> None:
    text = text_of(render(live_snapshot))
    assert "RUNNING" in text
    assert "Hz (target 500 Hz)" in text
    assert "500.0 Hz" in text
    assert "p99" in text and "overruns" in text
    tq = live_snapshot["torque"]
    assert f"{tq['r_nm']:+.3f}" in text and f"{tq['l_nm']:+.3f}" in text and "limit" in text
    assert "right" in text and "left" in text
    assert "CLOSED_LOOP" in text
    assert "weight norm" in text and f"{live_snapshot['rbf']['weight_norm']:.4f}" in text
    rho = live_snapshot["rbf"]["gain_estimate"]  # learnt by default: on the learn row
    assert f"rho {rho['rho_v']:.3f}/{rho['rho_w']:.3f}" in text
    assert "pose" in text and "ref x" in text
    assert "sent" in text and "bus_errors" in text
    assert "sinusoid_push" in text
    assert f"up {live_snapshot['uptime_s']:.1f} s" in text


def test_render_bus_load(live_snapshot: dict[str, Any]) -> None:
    snap = json.loads(json.dumps(live_snapshot))
    snap["bus"].update(frames_per_s=4012.4, load_pct_max=54.17)
    text = text_of(render(snap, 160, 50), width=160)
    assert "4012 frames/s (load <= 54.2 %)" in text
    snap["bus"].update(load_pct_max=None)  # not CAN: no load figure
    text = text_of(render(snap, 160, 50), width=160)
    assert "4012 frames/s  sent" in text and "load" not in text


def test_render_fault_snapshot(live_snapshot: dict[str, Any]) -> None:
    snap = json.loads(json.dumps(live_snapshot))
    snap["state"] = "FAULT"
    snap["drives"][1]["axis_error"] = 0x800
    snap["faults"] = {"count": 1, "rearms": 0, "last": {
        "kind": "drive_error", "wheel": 1, "figures": {}, "t_s": 2.0,
        "message": "left drive reports error 0x800"}}
    snap["faults"]["last_age_s"] = 1.25
    text = text_of(render(snap))
    assert "FAULT" in text
    assert "0x800" in text
    assert "last fault: drive_error (left) 1.2 s ago: left drive reports error 0x800" in text


def test_render_tolerates_missing_and_null_fields() -> None:
    text = text_of(render({}))
    assert "rbfbot monitor" in text
    text = text_of(render({"state": "SAFE_STOP", "loop": {"measured_rate_hz": None},
                           "torque": {"r_nm": None, "l_nm": math.nan, "limit_nm": 2.0},
                           "rms_err_m": {"trend": [None, 0.1, 0.2]}}))
    assert "SAFE_STOP" in text
    assert "no daemon" in text_of(render_waiting("no daemon at /x - waiting"))


def test_sparkline_and_torque_bar() -> None:
    assert sparkline([]) == ""
    assert sparkline([1.0, 1.0]) == "▁▁"
    line = sparkline([0.0, 0.5, 1.0])
    assert line[0] == "▁" and line[-1] == "█" and len(line) == 3
    assert len(sparkline(list(range(100)), width=40)) == 40
    assert sparkline([None, 1.0, 2.0])[0] == " "
    bar = torque_bar(1.0, 2.0, width=20).plain
    assert bar.index("│") == 10 and bar.count("█") == 5
    bar = torque_bar(-2.0, 2.0, width=20).plain
    assert bar.count("█") == 10 and bar.index("│") == 10
    assert "?" in torque_bar(None, 2.0).plain


def test_once_without_daemon_exits_1(short_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t = time.monotonic()
    assert run_monitor(short_dir / "t.sock", once=True, timeout_s=0.3) == 1
    assert time.monotonic() - t < 3.0
    err = capsys.readouterr().err
    assert "no daemon at" in err and str(short_dir / "t.sock") in err


def test_cli_once_without_daemon(short_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from firmware_py.cli.daemon import main

    assert main(["monitor", "--once", "--socket", str(short_dir / "t.sock"),
                 "--timeout", "0.2"]) == 1
    assert "no daemon" in capsys.readouterr().err


def _serve(pub: TelemetryPublisher, snap: dict[str, Any], stop: threading.Event) -> None:
    while not stop.is_set():
        pub.publish(snap)
        time.sleep(0.02)


@pytest.mark.parametrize("as_json", [False, True])
def test_once_against_a_live_publisher(short_dir: Path, live_snapshot: dict[str, Any],
                                       as_json: bool) -> None:
    path = short_dir / "t.sock"
    pub = TelemetryPublisher(path)
    pub.open()
    stop = threading.Event()
    th = threading.Thread(target=_serve, args=(pub, live_snapshot, stop))
    th.start()
    console = Console(record=True, width=100, color_system=None)
    try:
        assert run_monitor(path, once=True, as_json=as_json, timeout_s=5.0,
                           console=console) == 0
    finally:
        stop.set()
        th.join()
        pub.close()
    out = console.export_text()
    if as_json:
        doc = json.loads(out)
        assert doc["state"] == "RUNNING" and doc["torque"] == live_snapshot["torque"]
    else:
        assert "RUNNING" in out and "torque" in out and "500.0 Hz" in out


def _next_where(events: Iterator[tuple[Any, str]], pred: Any, timeout_s: float = 5.0
                ) -> tuple[Any, str]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ev = next(events)
        if pred(ev):
            return ev
    raise AssertionError("no such event in time")


def test_follow_waits_and_reattaches_when_the_daemon_restarts(short_dir: Path) -> None:
    path = short_dir / "t.sock"
    events = follow_snapshots(path, silence_s=0.5, retry_s=0.05)
    snap, msg = next(events)
    assert snap is None and "no daemon at" in msg
    for pid in (111, 222):  # two daemon lifetimes on the same socket path
        pub = TelemetryPublisher(path)
        pub.open()
        stop = threading.Event()
        th = threading.Thread(target=_serve, args=(pub, {"state": "RUNNING", "pid": pid}, stop))
        th.start()
        try:
            snap, msg = _next_where(events, lambda ev: ev[0] is not None)
            assert snap is not None and snap["pid"] == pid
        finally:
            stop.set()
            th.join()
            pub.close()
        snap, msg = _next_where(events, lambda ev: ev[0] is None)
        assert "went away" in msg or "no daemon" in msg
    events.close()


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


def test_80x24_shows_what_matters_first(live_snapshot: dict[str, Any]) -> None:
    snap = json.loads(json.dumps(live_snapshot))
    snap["pose"]["theta_rad"] = -4.73  # unwrapped in the snapshot; shown wrapped
    snap["state"] = "SAFE_STOP"
    snap["faults"] = {"count": 1, "rearms": 0, "last_age_s": 3.0, "last": {
        "kind": "feedback_stale", "wheel": 0, "figures": {}, "t_s": 2.0,
        "message": "right feedback is 0.0200 s old"}}
    snap["warnings"] = ["not driving: rbfbot ctl rearm when the cause is gone"]
    snap["bus"]["dropped"] = 3
    lines = _lines(text_of(render(snap, 80, 24), width=80))
    assert len(lines) <= 24 and all(len(ln) <= 80 for ln in lines)
    assert "SAFE_STOP" in lines[1]
    assert "last fault: feedback_stale (right)" in lines[2]
    assert "rearm" in lines[3]
    body = "\n".join(lines)
    for label in ("loop", "right", "left", "CLOSED_LOOP", "heartbeat", "feedback",
                  "vel turns/s", "torque", "limit 2.00 Nm", "weight norm", "position",
                  "dropped 3"):
        assert label in body, label
    assert "theta 1.553 rad" in body and "-4.73" not in body
    assert "last 60 s" not in body  # no trends in 80x24


def test_a_wide_terminal_adds_trends_and_counters(live_snapshot: dict[str, Any]) -> None:
    history = History()
    for k in range(50):
        snap = json.loads(json.dumps(live_snapshot))
        snap["t_s"] = 10.0 + k
        snap["errors"]["pos_m"] = 0.001 * k
        history.add(snap)
    text = text_of(render(snap, 160, 50, history), width=160)
    lines = _lines(text)
    assert len(lines) <= 50
    assert "last 60 s" in text and "position error m" in text and "weight norm" in text
    assert any(ch in text for ch in "▁▂▃▄▅▆▇█")
    assert "Counters" in text and "re-arms" in text
    # the history keeps one minute and restarts with another daemon's clock
    assert history.rows[0][0] == 10.0
    snap["t_s"] = 80.0
    history.add(snap)
    assert history.rows[0][0] >= 20.0
    snap["t_s"] = 1.0
    history.add(snap)
    assert len(history.rows) == 1


def test_render_shows_the_learnt_input_gain(live_snapshot: dict[str, Any]) -> None:
    """With ``rbf.gain_adapt: true`` (the default) the snapshot carries rho_hat and the
    learn row shows it (effective mass / yaw inertia over the nominal robot's); without it
    (``gain_estimate`` None) the row has no rho."""
    snap = json.loads(json.dumps(live_snapshot))
    snap["rbf"]["gain_estimate"] = {"rho_v": 1.5, "rho_w": 0.9}
    assert "rho 1.500/0.900" in text_of(render(snap))
    snap["rbf"]["gain_estimate"] = None
    assert "rho " not in text_of(render(snap))
