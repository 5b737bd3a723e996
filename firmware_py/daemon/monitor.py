"""``rbfbot monitor``: a live terminal view of the daemon's telemetry (rich Live).

It attaches to the telemetry socket and renders each snapshot to fit the terminal: first
the supervisor state in colour, the mode, the last fault and any warnings (highlighted);
then, within 80x24, the loop (rate, overruns), both drives (state, error, heartbeat and
feedback age, velocity, torque), the bus counters, pose against reference (theta wrapped),
the errors, torque bars against the limit and the learning. A terminal of at least
:data:`WIDE` adds trends of the last minute (position error, torque, weight norm, kept by
the monitor from the snapshots it saw) and the counters. With no daemon there it says so
and waits; when the daemon goes away or restarts it reattaches by itself.

``--once`` prints one snapshot and exits (status 1 when no daemon answers within
``--timeout``); ``--json`` prints JSON instead (with ``--once`` one document, else one line
per snapshot, waiting messages on stderr). :func:`render` is a pure function of
a snapshot, so tests render it with ``rich.console.Console(record=True, width=80)``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections import deque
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

__all__ = ["STATE_STYLES", "History", "fetch_snapshot", "follow_snapshots", "render",
           "render_waiting", "run_monitor", "sparkline", "torque_bar"]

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


#: From this size on the view adds trends and the detailed figures.
WIDE = (120, 36)
#: Seconds of history the trends show.
TREND_S = 60.0


class History:
    """The last :data:`TREND_S` seconds of a few figures, kept by the monitor from the
    snapshots it sees (the daemon sends each snapshot once; trends are the client's)."""

    def __init__(self, span_s: float = TREND_S, maxlen: int = 2400) -> None:
        self.span_s = span_s
        self.rows: deque[tuple[float, float, float, float]] = deque(maxlen=maxlen)

    def add(self, snap: dict[str, Any]) -> None:
        t = _num(snap.get("t_s"))
        if not math.isfinite(t):
            return
        if self.rows and t < self.rows[-1][0]:
            self.rows.clear()  # another daemon (or a restart): its own clock
        err = _num((snap.get("errors") or {}).get("pos_m"))
        tq = snap.get("torque") or {}
        tau = max(abs(_num(tq.get("r_nm"))), abs(_num(tq.get("l_nm"))))
        wn = _num((snap.get("rbf") or {}).get("weight_norm"))
        self.rows.append((t, err, tau, wn))
        while self.rows and t - self.rows[0][0] > self.span_s:
            self.rows.popleft()

    def column(self, i: int) -> list[float]:
        return [r[i] for r in self.rows]


def _wrap(theta: Any) -> float:
    v = _num(theta)
    return math.remainder(v, 2.0 * math.pi) if math.isfinite(v) else math.nan


def _axis_state_name(code: Any) -> str:
    return _AXIS_STATES.get(code, str(code)) if isinstance(code, int) else "?"


def _error_text(d: dict[str, Any]) -> Text:
    err = d.get("axis_error") or 0
    names = d.get("axis_error_names") or []
    if not isinstance(err, int):
        return Text(str(err), style="yellow")
    if not err:
        return Text("none", style="green")
    label = ",".join(str(n) for n in names) if names else f"0x{err:x}"
    return Text(label if names else f"0x{err:x}", style="bold red")


def _header(snap: dict[str, Any]) -> Text:
    state = str(snap.get("state", "?"))
    head = Text(no_wrap=True, overflow="ellipsis")
    head.append(f" {state} ", style=STATE_STYLES.get(state, "bold"))
    target = str(snap.get("target", "?"))
    head.append(f" {snap.get('mode', '?')}: {target[:28]}", style="bold")
    head.append(f"  {snap.get('kinematic_law', '?')}/{snap.get('torque_law', '?')}")
    head.append("  lockstep" if snap.get("lockstep") else "  real time")
    head.append(f"  up {_fmt(snap.get('uptime_s'), '.1f', ' s')}  pid {snap.get('pid', '?')}",
                style="dim")
    if snap.get("scenario") not in (None, target):
        head.append(f"  scenario {snap.get('scenario')}", style="dim")
    return head


def _fault_and_warnings(snap: dict[str, Any]) -> list[Text]:
    lines: list[Text] = []
    faults = snap.get("faults") or {}
    last = faults.get("last") if isinstance(faults.get("last"), dict) else None
    if last is not None:
        wheel = last.get("wheel")
        where = "" if wheel is None else f" ({('right', 'left')[wheel]})" if wheel in (0, 1) \
            else f" ({wheel})"
        age = _fmt(faults.get("last_age_s"), ".1f", " s ago")
        lines.append(Text(f"last fault: {last.get('kind', '?')}{where} {age}: "
                          f"{last.get('message', '')}", style="bold red", no_wrap=True,
                          overflow="ellipsis"))
    for w in snap.get("warnings") or []:
        lines.append(Text(f"! {w}", style="bold yellow", no_wrap=True, overflow="ellipsis"))
    return lines


def _ms(value: Any) -> str:
    """Seconds shown in milliseconds."""
    v = _num(value)
    return "-" if not math.isfinite(v) else f"{v * 1e3:.1f} ms"


def _line(label: str) -> Text:
    """One view line: never wraps (cut with an ellipsis at the edge)."""
    return Text(f"{label:7s}", style="bold", no_wrap=True, overflow="ellipsis")


def _loop_line(snap: dict[str, Any]) -> Text:
    lp = snap.get("loop") or {}
    per = lp.get("period_s") or {}
    overruns = _num(lp.get("overruns"))
    line = _line("loop")
    line.append(f"{_fmt(lp.get('measured_rate_hz'), '.1f')} Hz (target "
                f"{_fmt(lp.get('rate_hz'), '.0f')} Hz)  ")
    line.append(f"overruns {lp.get('overruns', '-')} (missed {lp.get('missed', 0)}, in a row "
                f"{lp.get('consecutive_overruns', 0)})",
                style="red" if math.isfinite(overruns) and overruns and not snap.get("lockstep")
                else "")
    line.append(f"  p99 {_ms(per.get('p99'))}")
    return line


def _drives_table(snap: dict[str, Any]) -> Table:
    drv = Table(box=box.SIMPLE_HEAD, pad_edge=False, show_edge=False, padding=(0, 1))
    for col, just in (("drive", "left"), ("state", "left"), ("error", "left"),
                      ("heartbeat", "right"), ("feedback", "right"), ("vel turns/s", "right"),
                      ("torque Nm", "right")):
        drv.add_column(col, justify=just)  # type: ignore[arg-type]
    tq = snap.get("torque") or {}
    for d, key in zip(snap.get("drives") or [], ("r_nm", "l_nm")):
        code = d.get("axis_state")
        drv.add_row(str(d.get("wheel", "?")),
                    Text(_axis_state_name(code), style="green" if code == 8 else "yellow"),
                    _error_text(d), _fmt(d.get("heartbeat_age_s"), ".3f", " s"),
                    _fmt(d.get("feedback_age_s"), ".4f", " s"), _fmt(d.get("vel_turns_s")),
                    _fmt(tq.get(key), "+.3f"))
    return drv


#: Bus counters highlighted when non-zero.
_BAD_COUNTERS = frozenset({"dropped", "malformed", "timeouts", "bus_errors",
                           "foreign_commands", "conflicts", "bad_stamps"})
#: Bus counters a narrow terminal shows only when non-zero.
_RARE_COUNTERS = frozenset({"foreign_commands", "foreign", "conflicts", "bad_stamps"})


def _bus_line(snap: dict[str, Any], wide: bool = False) -> Text:
    bus = dict(snap.get("bus") or {})
    rate, load = bus.pop("frames_per_s", None), bus.pop("load_pct_max", None)
    text = _line("bus")
    if wide and rate is not None:
        text.append(f"{rate:.0f} frames/s" + (f" (load <= {load:.1f} %)" if load is not None
                                               else "") + "  ")
    names = {"received": "recv"}
    for k, v in bus.items():
        if not wide and not v and k in _RARE_COUNTERS:
            continue  # 80 columns: shown only once they count something
        bad = k in _BAD_COUNTERS and v
        text.append(f"{names.get(k, k)} {v}", style="bold yellow" if bad else "")
        text.append("  " if wide else " ")
    return text


def _tracking_lines(snap: dict[str, Any]) -> list[Text]:
    pose = snap.get("pose") or {}
    ref = snap.get("reference") or {}
    err = snap.get("errors") or {}
    vel = snap.get("velocity") or {}
    line = _line("pose")
    line.append(f"x {_fmt(pose.get('x_m'))} y {_fmt(pose.get('y_m'))} m theta "
                f"{_fmt(_wrap(pose.get('theta_rad')))} rad  ")
    line.append(f"ref x {_fmt(ref.get('x_m'))} y {_fmt(ref.get('y_m'))} theta "
                f"{_fmt(_wrap(ref.get('theta_rad')))}", style="dim")
    out = [line]
    truth = snap.get("truth")
    if truth:
        tl = _line("truth")
        tl.append(f"x {_fmt(truth.get('x_m'))} y {_fmt(truth.get('y_m'))} m theta "
                  f"{_fmt(_wrap(truth.get('theta_rad')))} rad", style="dim")
        out.append(tl)
    pos = _num(err.get("pos_m"))
    el = _line("error")
    el.append(f"position {_fmt(pos, '.4f', ' m')}",
              style="bold yellow" if math.isfinite(pos) and pos > 0.1 else "")
    el.append(f"  heading {_fmt(err.get('theta_rad'), '+.4f', ' rad')}  v "
              f"{_fmt(err.get('v_m_s'), '+.4f', ' m/s')}  w "
              f"{_fmt(err.get('w_rad_s'), '+.4f', ' rad/s')}")
    out.append(el)
    sl = _line("speed")
    sl.append(f"v {_fmt(vel.get('v_m_s'))} m/s (wanted {_fmt(vel.get('vd_m_s'))})  w "
              f"{_fmt(vel.get('w_rad_s'))} rad/s (wanted {_fmt(vel.get('wd_rad_s'))})")
    out.append(sl)
    return out


def _torque_line(snap: dict[str, Any], bar: int) -> Text:
    tq = snap.get("torque") or {}
    lim = tq.get("limit_nm")
    line = _line("torque")
    for key, name in (("r_nm", "right"), ("l_nm", "left")):
        line.append(f"{name} ")
        line.append_text(torque_bar(tq.get(key), lim, width=bar))
        line.append(f" {_fmt(tq.get(key), '+.3f')}  ")
    line.append(f"Nm, limit {_fmt(lim, '.2f', ' Nm')}")
    return line


def _learning_line(snap: dict[str, Any]) -> Text:
    rbf = snap.get("rbf")
    line = _line("learn")
    if rbf:
        line.append(f"weight norm {_fmt(rbf.get('weight_norm'), '.4f')} updates "
                    f"{rbf.get('update_count', '-')}  ")
        rho = rbf.get("gain_estimate")
        if rho:  # the learnt input gain: effective mass / yaw inertia over the nominal
            line.append(f"rho {_fmt(rho.get('rho_v'), '.3f')}/{_fmt(rho.get('rho_w'), '.3f')}"
                        "  ")
    else:
        line.append("no RBF network  ")
    rms = snap.get("rms_err_m") or {}
    line.append(f"RMS {_fmt(rms.get('last'), '.4f', ' m')}/{_fmt(rms.get('window_s'), 'g')} s"
                "  ")
    ck = snap.get("checkpoint") or {}
    line.append(f"ckpt {ck.get('last') or 'none'} {_fmt(ck.get('age_s'), '.0f', ' s')} "
                "ago", style="dim")
    return line


def _trends(history: History, width: int) -> Table:
    t = Table(box=box.SIMPLE_HEAD, pad_edge=False, show_edge=False, padding=(0, 1),
              title=f"last {history.span_s:.0f} s", title_justify="left")
    t.add_column("trend")
    t.add_column("now", justify="right")
    t.add_column("", no_wrap=True)
    span = max(10, width - 40)
    for i, name, spec in ((1, "position error m", ".4f"), (2, "peak |torque| Nm", ".3f"),
                          (3, "weight norm", ".4f")):
        col = history.column(i)
        now = col[-1] if col else math.nan
        t.add_row(name, _fmt(now, spec), Text(sparkline(col, span) or "-", style="cyan"))
    return t


def _details(snap: dict[str, Any]) -> Table:
    lp = snap.get("loop") or {}
    per = lp.get("period_s") or {}
    exe = lp.get("exec_s") or {}
    late = lp.get("late_s") or {}
    faults = snap.get("faults") or {}
    ck = snap.get("checkpoint") or {}
    tel = snap.get("telemetry") or {}
    t = _kv_table("Counters")
    t.add_row("jitter", _us(lp.get("jitter_s")))
    t.add_row("period", f"mean {_us(per.get('mean'))}  std {_us(per.get('std'))}  "
                        f"p99 {_us(per.get('p99'))}  max {_us(per.get('max'))}")
    t.add_row("exec", f"mean {_us(exe.get('mean'))}  p99 {_us(exe.get('p99'))}  "
                      f"max {_us(exe.get('max'))}")
    t.add_row("wake-up late", f"mean {_us(late.get('mean'))}  p99 {_us(late.get('p99'))}  "
                              f"max {_us(late.get('max'))}")
    t.add_row("cycles", f"{lp.get('cycles', '-')}  late in lockstep "
                        f"{snap.get('late_lockstep_cycles', 0)}")
    t.add_row("faults", f"{faults.get('count', 0)}  re-arms {faults.get('rearms', 0)}  "
                        f"io errors {faults.get('io_errors', 0)}")
    t.add_row("state", f"{snap.get('state', '?')} since "
                       f"{_fmt(snap.get('state_since_s'), '.1f', ' s')} "
                       f"({snap.get('state_reason') or '-'})")
    t.add_row("weights", f"{ck.get('dir', '-')}  warm start "
                         f"{ck.get('warm_start_from') or 'no (cold)'}  errors "
                         f"{ck.get('errors', 0)}")
    if isinstance(tel, dict) and tel:
        t.add_row("telemetry", "  ".join(f"{k} {v}" for k, v in tel.items()))
    return t


def render(snap: dict[str, Any], width: int = 80, height: int = 24,
           history: History | None = None) -> RenderableType:
    """The whole view for one telemetry snapshot (pure: no I/O), for a terminal of
    ``width`` x ``height``: state, mode, fault and warnings first; at 80x24 the loop, both
    drives, the bus, tracking, torques against their limit and the learning; from
    :data:`WIDE` on also the trends of ``history`` and the counters."""
    state = str(snap.get("state", "?"))
    wide = width >= WIDE[0] and height >= WIDE[1]
    parts: list[RenderableType] = [_header(snap), *_fault_and_warnings(snap), _loop_line(snap),
                                   _drives_table(snap), _bus_line(snap, wide),
                                   *_tracking_lines(snap),
                                   _torque_line(snap, 11 if width < 100 else 25),
                                   _learning_line(snap)]
    if wide:
        parts += [Text(""), _trends(history or History(), width), _details(snap)]
    border = ("red" if state == "FAULT" else "magenta" if state == "SAFE_STOP"
              else "yellow" if snap.get("warnings") else "green")
    return Panel(Group(*parts), title="rbfbot monitor", border_style=border, padding=(0, 0))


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
            size = console.size
            console.print(render(snap, size.width, size.height))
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
            history = History()
            with Live(render_waiting(f"connecting to {path} ..."), console=console,
                      refresh_per_second=refresh_hz, screen=True) as live:
                for snap, msg in follow_snapshots(path):
                    if snap is None:
                        live.update(render_waiting(msg))
                        continue
                    history.add(snap)
                    size = console.size
                    live.update(render(snap, size.width, size.height, history))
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
