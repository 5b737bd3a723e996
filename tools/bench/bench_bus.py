"""`make bench`, buses: round trips, what a cycle puts on the wire, and the fastest loop.

Three tables, each row beside its limit measured or computed in the same run:

* **Round trip** per backend: a request and its reply against the SIL target, which runs
  in lockstep with no SYNC, so it sends nothing but replies. CAN: an RTR
  Get_Encoder_Estimates to node 0 over the python-can-remote bus server, timed until the
  Encoder_Estimates frame arrives. Serial: ``f 0`` (with its checksum) over the pty, timed
  until the reply line. In-process: ``sync`` then ``poll`` of the in-process drives (one
  plant step and the encoder reading: no bus at all). The limit is the wire time of the
  same request and reply: CAN at 500 kbit/s and 1 Mbit/s (worst-case stuffing), serial at
  the bus file's baud rate (10 bits a byte).
* **Bits and bytes per cycle**: the daemon's loop (as in :mod:`bench_loop`, normal
  scheduling, limits widened) at 500 Hz and 1 kHz over CAN and serial, every frame it sends
  and receives counted by wrapping its bus (or port) object, divided by the periods of the
  measured window (wall time x rate: the target sends on its own clock, so dividing by the
  executed cycles would count a skipped cycle's frames twice). CAN: the frames' worst-case
  bits per cycle against 500 kbit/s and 1 Mbit/s (the bus load and the fastest rate the bus
  could carry); serial: bytes per cycle each way against the baud rate.
* **The fastest loop each backend holds**: the daemon with its shipped safety limits, in
  trials of a few seconds at 500 Hz and 1 kHz, then doubling while a trial holds (or
  halving from 500 Hz while it does not); a rate is held when the daemon is still RUNNING
  with no fault and fewer than 0.1 % overruns. Under SCHED_FIFO where the system grants it.

Every daemon row says the state the daemon ended in and why.

Run: ``python -m tools.bench.bench_bus [--seconds S] [--out DIR] [--quick]``
(``--quick``: 0.5 s trials, few round trips, one rate: proves it runs, measures nothing).
Writes ``bus.json`` into ``--out`` (default ``out/bench``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.core.jsonable import jsonable
from tools.bench.bench_loop import (
    BACKENDS,
    FIFO_PRIORITY,
    daemon_row,
    frame_bits,
    machine_info,
    stop_on_sigterm,
)

__all__ = ["load_rows", "main", "max_rate_rows", "round_trip_rows"]

CAN_BITRATES = (500_000, 1_000_000)
#: A rate is held below this overrun rate, percent.
MAX_OVERRUN_PCT = 0.1
#: The rates a search may try, Hz.
LADDER = (125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0)
#: Bits of one serial byte: start, 8 data bits, stop.
SERIAL_BITS_PER_BYTE = 10


def _stats_us(samples_s: list[float]) -> dict[str, Any]:
    if not samples_s:
        return {"n": 0, "median_us": None, "p99_us": None, "max_us": None}
    us = np.asarray(samples_s) * 1e6
    p50, p99 = np.percentile(us, (50.0, 99.0))
    return {"n": int(us.size), "median_us": float(p50), "p99_us": float(p99),
            "max_us": float(us.max())}


# --------------------------------------------------------------------------- round trips


def _rt_inprocess(n: int) -> dict[str, Any]:
    from firmware_py.sim.runner import make_inprocess
    from firmware_py.sim.scenario import load_sim_scenario

    _, drives = make_inprocess(load_sim_scenario("lemniscate"))
    drives.connect(1.0)
    drives.arm(1.0)
    out = []
    for k in range(n):
        t = time.perf_counter()
        drives.send_torques(0.01, 0.01)
        drives.sync(k)
        drives.poll(t)
        out.append(time.perf_counter() - t)
    drives.close()
    return {"request": "send_torques + sync + poll (one plant step, no bus)", "ok": True,
            **_stats_us(out), "limit": "none: no bus"}


def _rt_can(n: int, folder: Path) -> dict[str, Any]:
    import can

    from firmware_py.core.config import resolve
    from firmware_py.sil.harness import sil_target
    from hal.bus_config import load_bus
    from hal.odrive import can_codec as codec

    bus_path = str(resolve("can_remote", "bus"))
    cfg = load_bus(bus_path)
    node = cfg.node_ids[0]
    arb, data = codec.encode_request(node, codec.Cmd.GET_ENCODER_ESTIMATES)
    reply_id = (node << 5) | codec.Cmd.GET_ENCODER_ESTIMATES
    work = folder / "rt-can"
    work.mkdir(exist_ok=True)
    out: list[float] = []
    lost = 0
    with sil_target(cfg, bus_path, "lemniscate", work, realtime=False) as tgt, \
            can.Bus(interface="remote", channel=tgt.channel) as bus:
        req = can.Message(arbitration_id=arb, data=data, is_remote_frame=True, dlc=len(data),
                          is_extended_id=False)
        for k in range(n + 5):  # the first five warm the path up and are not counted
            while bus.recv(0.0) is not None:  # nothing stale in front of the reply
                pass
            t = time.perf_counter()
            bus.send(req)
            end = t + 1.0
            got = False
            while (left := end - time.perf_counter()) > 0.0:
                msg = bus.recv(left)
                if (msg is not None and msg.arbitration_id == reply_id
                        and not msg.is_remote_frame):
                    got = True
                    break
            dt = time.perf_counter() - t
            if k >= 5:
                if got:
                    out.append(dt)
                else:
                    lost += 1
    wire = {f"{b // 1000} kbit/s": (frame_bits(8, True) + frame_bits(8)) / b * 1e6
            for b in CAN_BITRATES}
    return {"request": "RTR Get_Encoder_Estimates (node 0) -> Encoder_Estimates", "ok": True,
            "lost": lost, **_stats_us(out), "wire_us": wire,
            "limit": "wire time of the RTR and its 8-byte reply, worst-case stuffing: "
                     + ", ".join(f"{v:.0f} us at {k}" for k, v in wire.items())}


def _rt_serial(n: int, folder: Path) -> dict[str, Any]:
    import serial

    from firmware_py.core.config import resolve
    from firmware_py.sil.harness import sil_target
    from hal.bus_config import load_bus
    from hal.odrive import ascii_codec as ac

    bus_path = str(resolve("serial_pty", "bus"))
    cfg = load_bus(bus_path)
    req = ac.frame_line(ac.format_feedback_request(cfg.node_ids[0]), True)
    work = folder / "rt-serial"
    work.mkdir(exist_ok=True)
    out: list[float] = []
    lost = 0
    reply_len: list[int] = []
    with sil_target(cfg, bus_path, "lemniscate", work, realtime=False) as tgt, \
            contextlib.closing(serial.serial_for_url(tgt.serial_port,
                                                     baudrate=cfg.serial.baudrate,
                                                     timeout=1.0)) as ser:
        for k in range(n + 5):
            ser.reset_input_buffer()
            t = time.perf_counter()
            ser.write(req)
            line = ser.read_until(b"\n")
            dt = time.perf_counter() - t
            ok = line.endswith(b"\n")
            if ok:
                text = line.split(b"*")[0].decode(errors="replace")
                try:
                    ac.parse_feedback_reply(text)
                except ac.LineError:
                    ok = False
            if k >= 5:
                if ok:
                    out.append(dt)
                    reply_len.append(len(line))
                else:
                    lost += 1
    nbytes = len(req) + (int(np.median(reply_len)) if reply_len else 0)
    wire = nbytes * SERIAL_BITS_PER_BYTE / cfg.serial.baudrate * 1e6
    return {"request": f"{req.decode().strip()!r} -> '<pos> <vel>' reply", "ok": True,
            "lost": lost, **_stats_us(out), "wire_us": {f"{cfg.serial.baudrate} baud": wire},
            "limit": f"wire time of {nbytes} bytes at {cfg.serial.baudrate} baud: "
                     f"{wire:.0f} us"}


def round_trip_rows(n: int, folder: Path) -> list[dict[str, Any]]:
    """One round-trip row per backend (a row that could not run says why)."""
    rows = []
    for backend in BACKENDS:
        try:
            if backend == "inprocess":
                r = _rt_inprocess(n)
            elif backend == "can":
                r = _rt_can(n, folder)
            else:
                r = _rt_serial(n, folder)
        except Exception as exc:  # a target that did not start: the row says so
            r = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        rows.append({"kind": "round_trip", "backend": backend, **r})
    return rows


# --------------------------------------------------------------------------- load


def load_rows(rates: tuple[float, ...], seconds: float, folder: Path) -> list[dict[str, Any]]:
    """Bits (CAN) and bytes (serial) per cycle of the daemon's own traffic."""
    from hal.bus_config import load_bus

    baud = load_bus("serial_pty").serial.baudrate
    rows = []
    for backend in ("can", "serial"):
        for rate in rates:
            d = daemon_row(backend, rate, 0, seconds, folder)
            row: dict[str, Any] = {"kind": "load", "backend": backend, "rate_hz": rate,
                                   "ok": d["ok"], "state": d.get("state"),
                                   "why": d.get("why"), "fault": d.get("fault")}
            if not d["ok"] or not d.get("cycles"):
                rows.append({**row, "ok": False, "error": d.get("error", "no cycles")})
                continue
            # Per period of the grid (window / period), not per executed cycle: the target
            # sends on its own clock, so cycles skipped after an overrun would inflate it.
            cyc = d["periods"]
            row.update(cycles=d["cycles"], periods=cyc, overrun_pct=d["overrun_pct"])
            if backend == "can":
                bits = d["frame_bits"] / cyc
                row.update(frames_tx_per_cycle=d["frames_tx"] / cyc,  # per period
                           frames_rx_per_cycle=d["frames_rx"] / cyc, bits_per_cycle=bits,
                           frame_kinds=d["frame_kinds"],
                           load_pct={f"{b // 1000} kbit/s": 100.0 * bits * rate / b
                                     for b in CAN_BITRATES},
                           max_rate_hz={f"{b // 1000} kbit/s": b / bits if bits else None
                                        for b in CAN_BITRATES})
            else:
                tx, rx = d["bytes_tx"] / cyc, d["bytes_rx"] / cyc
                worst = max(tx, rx)
                row.update(bytes_tx_per_cycle=tx, bytes_rx_per_cycle=rx, baud=baud,
                           load_pct={"host->drive": 100.0 * tx * SERIAL_BITS_PER_BYTE * rate
                                     / baud,
                                     "drive->host": 100.0 * rx * SERIAL_BITS_PER_BYTE * rate
                                     / baud},
                           max_rate_hz={f"{baud} baud": baud / (worst * SERIAL_BITS_PER_BYTE)
                                        if worst else None})
            rows.append(row)
    return rows


# --------------------------------------------------------------------------- max rate


def _holds(d: dict[str, Any]) -> bool:
    return bool(d["ok"] and d.get("came_up") and d.get("state") == "RUNNING"
                and not d.get("faults_in_window") and d["overrun_pct"] < MAX_OVERRUN_PCT)


def max_rate_rows(seconds: float, folder: Path, fifo: int, *,
                  start: tuple[float, ...] = (500.0, 1000.0),
                  backends: tuple[str, ...] = BACKENDS) -> list[dict[str, Any]]:
    """Per backend, the trials of the search and the highest rate held (None: none)."""
    rows = []
    for backend in backends:
        trials: list[dict[str, Any]] = []

        def trial(rate: float, backend: str = backend,
                  trials: list[dict[str, Any]] = trials) -> bool:
            d = daemon_row(backend, rate, fifo, seconds, folder, wide_limits=False)
            ok = _holds(d)
            trials.append({"rate_hz": rate, "held": ok, "ok": d["ok"],
                           "overrun_pct": d.get("overrun_pct"), "state": d.get("state"),
                           "why": d.get("why"), "fault": d.get("fault"),
                           "p99_us": d.get("p99_us"), "fifo_granted": d.get("fifo_granted")})
            return ok

        held = [r for r in start if trial(r)]
        if held and held[-1] == start[-1]:
            rate = start[-1] * 2.0
            while rate <= LADDER[-1] and trial(rate):
                held.append(rate)
                rate *= 2.0
        elif not held:
            rate = start[0] / 2.0
            while rate >= LADDER[0]:
                if trial(rate):
                    held.append(rate)
                    break
                rate /= 2.0
        best = max(held) if held else None
        failed_above = min((t["rate_hz"] for t in trials
                            if not t["held"] and (best is None or t["rate_hz"] > best)),
                           default=None)
        rows.append({"kind": "max_rate", "backend": backend, "fifo_priority": fifo,
                     "max_rate_hz": best, "first_failed_hz": failed_above, "trials": trials})
    return rows


# --------------------------------------------------------------------------- tables


def _f(v: Any, spec: str = ".0f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(
        v, spec)


def print_tables(doc: dict[str, Any]) -> None:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    con = Console(width=200)
    t = Table(title="round trip: a request and its reply (SIL target)", box=box.SIMPLE_HEAVY)
    for col in ("backend", "request", "n", "median us", "p99 us", "max us", "lost",
                "x wire (fastest)", "limit"):
        t.add_column(col, overflow="fold")
    for r in doc["round_trip"]:
        if not r["ok"]:
            t.add_row(r["backend"], "-", "-", "-", "-", "-", "-", "-", r["error"])
            continue
        wire = min((r.get("wire_us") or {}).values(), default=None)
        x = _f(r["median_us"] / wire, ".1f") if wire and r["median_us"] else "-"
        t.add_row(r["backend"], r["request"], str(r["n"]), _f(r["median_us"]),
                  _f(r["p99_us"]), _f(r["max_us"]), str(r.get("lost", 0)), x, r["limit"])
    con.print(t)
    t = Table(title="what one cycle puts on the wire (the daemon's own frames and bytes)",
              box=box.SIMPLE_HEAVY)
    for col in ("backend", "rate", "per period", "load", "fastest rate the link carries",
                "state: why"):
        t.add_column(col, overflow="fold")
    for r in doc["load"]:
        if not r["ok"]:
            t.add_row(r["backend"], _f(r["rate_hz"]), "-", "-", "-", r.get("error", "?"))
            continue
        if r["backend"] == "can":
            per = (f"{r['frames_tx_per_cycle']:.2f} tx + {r['frames_rx_per_cycle']:.2f} rx "
                   f"frames, {r['bits_per_cycle']:.0f} bits")
        else:
            per = (f"{r['bytes_tx_per_cycle']:.1f} B host->drive, "
                   f"{r['bytes_rx_per_cycle']:.1f} B drive->host")
        load = ", ".join(f"{v:.1f} % {k}" for k, v in r["load_pct"].items())
        fastest = ", ".join(f"{_f(v)} Hz at {k}" for k, v in r["max_rate_hz"].items())
        t.add_row(r["backend"], _f(r["rate_hz"]), per, load, fastest,
                  f"{r['state']}: {r['why']}")
    con.print(t)
    t = Table(title=f"fastest loop held (< {MAX_OVERRUN_PCT} % overruns, RUNNING, no fault; "
                    "shipped safety limits)", box=box.SIMPLE_HEAVY)
    for col in ("backend", "sched", "held", "trials: rate overruns state (why)"):
        t.add_column(col, overflow="fold")
    for r in doc["max_rate"]:
        sched = "normal" if not r["fifo_priority"] else (
            f"FIFO {r['fifo_priority']}" if any(x.get("fifo_granted") for x in r["trials"])
            else "FIFO refused")
        trials = "; ".join(
            f"{x['rate_hz']:.0f} Hz {_f(x['overrun_pct'], '.2f')} % {x['state']}"
            + ("" if x["held"] else f" ({x['why']})") for x in r["trials"])
        t.add_row(r["backend"], sched, f"{_f(r['max_rate_hz'])} Hz" if r["max_rate_hz"]
                  else "none tried", trials)
    con.print(t)


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench.bench_bus")
    p.add_argument("--seconds", type=float, default=3.0, help="measured time per trial, s")
    p.add_argument("--round-trips", type=int, default=300, help="round trips per backend")
    p.add_argument("--quick", action="store_true",
                   help="0.5 s trials at one rate, 20 round trips: proves it runs")
    p.add_argument("--out", type=Path, default=Path("out/bench"),
                   help="folder for bus.json (default out/bench)")
    p.add_argument("--normal", action="store_true",
                   help="search the fastest loop with the normal scheduler (default: "
                        "SCHED_FIFO where granted)")
    args = p.parse_args(argv)
    stop_on_sigterm()
    seconds, n, rates = args.seconds, args.round_trips, (500.0, 1000.0)
    if args.quick:
        seconds, n, rates = 0.5, 20, (500.0,)
    machine = machine_info()
    fifo = 0 if args.normal or not machine["sched_fifo_granted"] else FIFO_PRIORITY
    t0 = time.monotonic()
    folder = Path(tempfile.mkdtemp(prefix="rbfb-bus-"))  # $TMPDIR, else /tmp
    try:
        print("round trips ...", flush=True)
        rt = round_trip_rows(n, folder)
        print("bits and bytes per cycle ...", flush=True)
        load = load_rows(rates, seconds, folder)
        print("fastest loop ...", flush=True)
        if args.quick:  # one trial per backend: proves the search's trial runs
            mr = [{"kind": "max_rate", "backend": b, "fifo_priority": fifo, **_one(b, fifo,
                                                                                   folder)}
                  for b in BACKENDS]
        else:
            mr = max_rate_rows(seconds, folder, fifo)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    doc = {"bench": "bus", "seconds_per_trial": seconds, "machine": machine,
           "loadavg_at_end": list(os.getloadavg()), "wall_s": time.monotonic() - t0,
           "round_trip": rt, "load": load, "max_rate": mr}
    print_tables(doc)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "bus.json"
    path.write_text(json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n")
    print(f"wrote {path}")
    return 0


def _one(backend: str, fifo: int, folder: Path) -> dict[str, Any]:
    """--quick: a single 0.5 s trial at 500 Hz, reported in the search's form."""
    d = daemon_row(backend, 500.0, fifo, 0.5, folder, wide_limits=False)
    held = _holds(d)
    return {"max_rate_hz": 500.0 if held else None, "first_failed_hz": None if held else 500.0,
            "trials": [{"rate_hz": 500.0, "held": held, "ok": d["ok"],
                        "overrun_pct": d.get("overrun_pct"), "state": d.get("state"),
                        "why": d.get("why"), "fault": d.get("fault"),
                        "p99_us": d.get("p99_us"), "fifo_granted": d.get("fifo_granted")}]}


if __name__ == "__main__":
    raise SystemExit(main())
