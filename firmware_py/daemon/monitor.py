"""``rbfbot monitor``: a live terminal view of the daemon's telemetry (rich Live).

It attaches to the telemetry socket and renders each snapshot: the supervisor state in
colour, loop rate and jitter, a torque bar per wheel, pose against reference, tracking and
velocity errors, the weight norm, a sparkline of the RMS error trend, drive status and bus
statistics. With no daemon there it says so and waits; when the daemon goes away or
restarts it reattaches by itself.

``--once`` prints one snapshot and exits (status 1 when no daemon answers within
``--timeout``); ``--json`` prints JSON instead (with ``--once`` one document, else one line
per snapshot, waiting messages on stderr). :func:`render` is a pure function of
a snapshot, so tests render it with ``rich.console.Console(record=True, width=100)``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rich import box
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from firmware_py.daemon.telemetry import TelemetryReader

__all__ = ["STATE_STYLES", "fetch_snapshot", "follow_snapshots", "render", "render_waiting",
           "run_monitor", "sparkline", "torque_bar"]

STATE_STYLES = {"INIT": "dim", "CONNECTING": "yellow", "ARMING": "yellow",
                "RUNNING": "bold green", "FAULT": "bold white on red",
                "SAFE_STOP": "bold magenta"}
_BLOCKS = "▁▂▃▄▅▆▇█"
_AXIS_STATES = {0: "UNDEFINED", 1: "IDLE", 2: "STARTUP", 3: "FULL_CALIB", 4: "MOTOR_CALIB",
                6: "INDEX_SEARCH", 7: "OFFSET_CALIB", 8: "CLOSED_LOOP", 11: "HOMING"}


# --------------------------------------------------------------------------- pieces


def _num(value: Any) -> float:
    """A snapshot number (None -> nan)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return math.nan
    return float(value)


def _fmt(value: Any, spec: str = ".3f", unit: str = "") -> str:
    v = _num(value)
    if not math.isfinite(v):
        return "-"
    return f"{v:{spec}}{unit}"


def _us(value: Any) -> str:
    """Seconds shown in microseconds."""
    v = _num(value)
    return "-" if not math.isfinite(v) else f"{v * 1e6:.0f} us"


def sparkline(values: list[Any], width: int = 40) -> str:
    """Unicode-block sparkline of the last ``width`` values (min..max scaled)."""
    vals = [_num(v) for v in values][-width:]
    finite = [v for v in vals if math.isfinite(v)]
    if not finite:
        return ""
    lo, hi = min(finite), max(finite)
    span = hi - lo
    out = []
    for v in vals:
        if not math.isfinite(v):
            out.append(" ")
        elif span <= 0.0:
            out.append(_BLOCKS[0])
        else:
            out.append(_BLOCKS[min(len(_BLOCKS) - 1, int((v - lo) / span * len(_BLOCKS)))])
    return "".join(out)


def torque_bar(tau: Any, limit: Any, width: int = 30) -> Text:
    """A centred bar: left of the middle for negative torque, right for positive."""
    t, lim = _num(tau), _num(limit)
    half = width // 2
    if not (math.isfinite(t) and math.isfinite(lim) and lim > 0.0):
        return Text(" " * half + "?" + " " * half, style="dim")
    frac = max(-1.0, min(1.0, t / lim))
    n = int(round(abs(frac) * half))
    style = "red" if abs(frac) >= 0.99 else "cyan"
    bar = Text()
    if frac < 0:
        bar.append(" " * (half - n))
        bar.append("█" * n, style=style)
        bar.append("│")
        bar.append(" " * half)
    else:
        bar.append(" " * half)
        bar.append("│")
        bar.append("█" * n, style=style)
        bar.append(" " * (half - n))
    return bar


def _kv_table(title: str) -> Table:
    t = Table(title=title, box=box.SIMPLE, show_header=False, title_justify="left",
              pad_edge=False, expand=False)
    t.add_column(style="bold")
    t.add_column()
    return t


# --------------------------------------------------------------------------- render


def render_waiting(message: str) -> RenderableType:
    """The view while no daemon is attached."""
    return Panel(Text(message, style="yellow"), title="rbfbot monitor", border_style="yellow")


def render(snap: dict[str, Any]) -> RenderableType:
    """The whole view for one telemetry snapshot (pure: no I/O)."""
    state = str(snap.get("state", "?"))
    head = Text()
    head.append(" rbfbot daemon ", style="bold")
    head.append(f" {state} ", style=STATE_STYLES.get(state, "bold"))
    head.append(f"  {snap.get('mode', '?')}: {snap.get('target', '?')}")
    head.append(f"  scenario {snap.get('scenario', '?')}  "
                f"{snap.get('kinematic_law', '?')}/{snap.get('torque_law', '?')}")
    head.append(f"  up {_fmt(snap.get('uptime_s'), '.1f', ' s')}  pid {snap.get('pid', '?')}",
                style="dim")

    lp = snap.get("loop") or {}
    per = lp.get("period_s") or {}
    exe = lp.get("exec_s") or {}
    loop = _kv_table("Loop")
    loop.add_row("rate", f"{_fmt(lp.get('measured_rate_hz'), '.1f')} Hz "
                         f"(target {_fmt(lp.get('rate_hz'), '.0f')} Hz)"
                         + ("  lockstep" if snap.get("lockstep") else ""))
    loop.add_row("jitter", f"{_us(lp.get('jitter_s'))} std")
    loop.add_row("period", f"mean {_us(per.get('mean'))}  p99 {_us(per.get('p99'))}  "
                           f"max {_us(per.get('max'))}")
    loop.add_row("exec", f"mean {_us(exe.get('mean'))}  p99 {_us(exe.get('p99'))}  "
                         f"max {_us(exe.get('max'))}")
    overruns = int(_num(lp.get("overruns")) if math.isfinite(_num(lp.get("overruns"))) else 0)
    loop.add_row("overruns", Text(f"{overruns}  (missed {lp.get('missed', 0)}, "
                                  f"cycles {lp.get('cycles', 0)})",
                                  style="red" if overruns else ""))

    drv = Table(title="Drives", box=box.SIMPLE, title_justify="left", pad_edge=False)
    for col in ("wheel", "state", "error", "heartbeat", "feedback", "vel turns/s"):
        drv.add_column(col)
    for d in snap.get("drives") or []:
        code = d.get("axis_state")
        name = _AXIS_STATES.get(code, str(code)) if isinstance(code, int) else "?"
        err = d.get("axis_error") or 0
        drv.add_row(str(d.get("wheel", "?")),
                    Text(name, style="green" if code == 8 else "yellow"),
                    Text(f"0x{err:x}" if isinstance(err, int) else str(err),
                         style="bold red" if err else "green"),
                    _fmt(d.get("heartbeat_age_s"), ".3f", " s"),
                    _fmt(d.get("feedback_age_s"), ".4f", " s"), _fmt(d.get("vel_turns_s")))
    bus = dict(snap.get("bus") or {})
    rate, load = bus.pop("frames_per_s", None), bus.pop("load_pct_max", None)
    bus_text = "  ".join(f"{k} {v}" for k, v in bus.items())
    if rate is not None:
        bus_text = f"{rate:.0f} frames/s" + (f" (load <= {load:.1f} %)" if load is not None
                                             else "") + "  " + bus_text

    pose = snap.get("pose") or {}
    ref = snap.get("reference") or {}
    err = snap.get("errors") or {}
    vel = snap.get("velocity") or {}
    trk = Table(title="Tracking", box=box.SIMPLE, title_justify="left", pad_edge=False)
    for col in ("", "x m", "y m", "theta rad"):
        trk.add_column(col, justify="right")
    trk.add_row("pose", _fmt(pose.get("x_m")), _fmt(pose.get("y_m")), _fmt(pose.get("theta_rad")))
    trk.add_row("reference", _fmt(ref.get("x_m")), _fmt(ref.get("y_m")),
                _fmt(ref.get("theta_rad")))
    trk.add_row("error", _fmt(err.get("ex_m"), ".4f"), _fmt(err.get("ey_m"), ".4f"),
                _fmt(err.get("theta_rad"), ".4f"))
    truth = snap.get("truth")
    if truth:
        trk.add_row("truth", _fmt(truth.get("x_m")), _fmt(truth.get("y_m")),
                    _fmt(truth.get("theta_rad")))
    errs = _kv_table("Errors")
    errs.add_row("position", _fmt(err.get("pos_m"), ".4f", " m"))
    errs.add_row("velocity", f"v {_fmt(err.get('v_m_s'), '.4f', ' m/s')}  "
                             f"w {_fmt(err.get('w_rad_s'), '.4f', ' rad/s')}")
    errs.add_row("speeds", f"v {_fmt(vel.get('v_m_s'))} / {_fmt(vel.get('vd_m_s'))} m/s  "
                           f"w {_fmt(vel.get('w_rad_s'))} / {_fmt(vel.get('wd_rad_s'))} rad/s")

    tq = snap.get("torque") or {}
    lim = tq.get("limit_nm")
    torque = _kv_table(f"Torque (limit {_fmt(lim, '.2f', ' Nm')})")
    for key, name in (("r_nm", "right"), ("l_nm", "left")):
        row = Text()
        row.append_text(torque_bar(tq.get(key), lim, width=20))
        row.append(f" {_fmt(tq.get(key), '+.3f', ' Nm')}")
        torque.add_row(name, row)

    learn = _kv_table("Learning")
    rbf = snap.get("rbf")
    if rbf:
        learn.add_row("weight norm", _fmt(rbf.get("weight_norm"), ".4f"))
        learn.add_row("updates", str(rbf.get("update_count", "-")))
    else:
        learn.add_row("rbf", "not in use")
    rms = snap.get("rms_err_m") or {}
    learn.add_row("RMS error", f"{_fmt(rms.get('last'), '.4f', ' m')} per "
                               f"{_fmt(rms.get('window_s'), 'g', ' s')}")
    learn.add_row("trend", Text(sparkline(list(rms.get("trend") or [])) or "-", style="cyan"))
    ck = snap.get("checkpoint") or {}
    learn.add_row("checkpoint", f"{ck.get('last') or 'none'}  age "
                                f"{_fmt(ck.get('age_s'), '.1f', ' s')}  "
                                f"written {ck.get('written', 0)}")
    if ck.get("warm_start_from"):
        learn.add_row("warm start", str(ck["warm_start_from"]))

    faults = snap.get("faults") or {}
    grid = Table.grid(padding=(0, 3))
    grid.add_column()
    grid.add_column()
    grid.add_row(torque, learn)
    parts: list[RenderableType] = [head, loop, drv, Text(f"bus: {bus_text}", style="dim"),
                                   trk, errs, grid]
    last = faults.get("last")
    if faults.get("count"):
        msg = last.get("message", "") if isinstance(last, dict) else ""
        kind = last.get("kind", "") if isinstance(last, dict) else ""
        parts.append(Text(f"faults: {faults.get('count')} (re-arms {faults.get('rearms', 0)})"
                          f"  last: {kind}: {msg}", style="bold red"))
    border = "red" if state == "FAULT" else "magenta" if state == "SAFE_STOP" else "green"
    return Panel(Group(*parts), title="rbfbot monitor", border_style=border)


# --------------------------------------------------------------------------- running


def fetch_snapshot(path: Path | str, timeout_s: float) -> dict[str, Any] | None:
    """Attach, take one snapshot and leave; None when no daemon answered in time."""
    deadline = time.monotonic() + timeout_s
    while True:
        reader = TelemetryReader(path)
        try:
            reader.connect(max(0.05, deadline - time.monotonic()))
            snap = reader.read(max(0.0, deadline - time.monotonic()))
            if snap is not None:
                return snap
        except (OSError, ConnectionError, ValueError):
            pass
        finally:
            reader.close()
        if time.monotonic() >= deadline:
            return None
        time.sleep(min(0.1, max(0.0, deadline - time.monotonic())))


def run_monitor(path: Path | str, once: bool = False, as_json: bool = False,
                timeout_s: float = 3.0, console: Console | None = None,
                refresh_hz: float = 10.0) -> int:
    """The ``monitor`` command; returns the exit status."""
    console = console or Console()
    path = Path(path)
    if once:
        snap = fetch_snapshot(path, timeout_s)
        if snap is None:
            print(f"rbfbot monitor: no daemon at {path} (nothing answered within "
                  f"{timeout_s:g} s); is `rbfbot run` running?", file=sys.stderr)
            return 1
        if as_json:
            console.print_json(json.dumps(snap))
        else:
            console.print(render(snap))
        return 0
    try:
        if as_json:
            last_msg = ""
            for snap, msg in follow_snapshots(path):
                if snap is not None:
                    print(json.dumps(snap), flush=True)
                    last_msg = ""
                elif msg != last_msg:
                    print(f"rbfbot monitor: {msg}", file=sys.stderr, flush=True)
                    last_msg = msg
        else:
            with Live(render_waiting(f"connecting to {path} ..."), console=console,
                      refresh_per_second=refresh_hz, screen=False) as live:
                for snap, msg in follow_snapshots(path):
                    live.update(render(snap) if snap is not None else render_waiting(msg))
    except KeyboardInterrupt:
        pass
    return 0


def follow_snapshots(path: Path, silence_s: float = 2.0, retry_s: float = 0.5
                     ) -> Iterator[tuple[dict[str, Any] | None, str]]:
    """Endless ``(snapshot, "")`` or ``(None, message)`` while waiting for a daemon; attaches,
    and reattaches when the daemon goes away or restarts."""
    reader = TelemetryReader(path)
    waiting = f"no daemon at {path} - waiting for it to start ... (Ctrl-C to quit)"
    try:
        while True:
            if not reader.connected:
                try:
                    reader.connect(retry_s)
                except OSError:
                    yield None, waiting
                    time.sleep(retry_s)
                    continue
            try:
                snap = reader.latest(silence_s)
            except (ConnectionError, OSError, ValueError):
                reader.close()
                waiting = (f"the daemon at {path} went away - waiting to reattach ... "
                           "(Ctrl-C to quit)")
                yield None, waiting
                continue
            if snap is None:
                yield None, f"attached to {path} but no telemetry for {silence_s:g} s"
            else:
                yield snap, ""
    finally:
        reader.close()
