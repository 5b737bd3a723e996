"""`make faults`: the daemon against a fault-injecting link at rising rates.

For each fault kind and rate, the control daemon (a real process) drives the SIL target
(another) over the cross-process virtual CAN bus through
:class:`~firmware_py.sil.fault_link.CanFaultRelay`, in lockstep on plant time, for
a few seconds of the lemniscate. From the daemon's own CAN log and telemetry each row
says: the state it ended in and the faults it raised, the last tracking error seen while
RUNNING, and what went on the wire: the largest torque and whether any torque was non-
finite or over the limit (it must never be).
Run: ``python -m firmware_py.sil.fault_campaign
[--quick] [--seconds S] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can

from firmware_py.core.processes import die_with_parent
from firmware_py.daemon.monitor import fetch_snapshot
from firmware_py.sil.fault_link import config_from
from firmware_py.sil.harness import sil_daemon
from hal.odrive import can_codec as codec

__all__ = ["main", "run_row", "stress_row"]

#: A busy loop for one core; a memory hog that keeps touching 4 GiB.
_HOGS = {
    "cpu": "while True:\n    pass\n",
    "memory": ("import time\nb = bytearray(4 << 30)\nwhile True:\n"
               "    for i in range(0, len(b), 4096):\n        b[i] = (b[i] + 1) & 255\n"),
}

#: (kind, direction) per row family; the rates rise along each.
FAMILIES = (("drop", "both"), ("corrupt", "to_host"), ("duplicate", "both"),
            ("delay", "both"), ("inject", "to_host"))
RATES = (0.0, 0.001, 0.01, 0.05)
QUICK = ((("corrupt", "to_host"), (0.0, 0.05)),)


def wire_torques(log_path: Path, node_ids: tuple[int, int] = (0, 1)) -> list[float]:
    """Every Set_Input_Torque the daemon sent, from its CAN log, Nm."""
    out = []
    for m in can.LogReader(str(log_path)):
        if m.is_rx:
            continue
        try:
            node, msg = codec.decode(m.arbitration_id, bytes(m.data), m.is_remote_frame)
        except Exception:  # noqa: BLE001 - not ours to judge here
            continue
        if node in node_ids and isinstance(msg, codec.SetInputTorque):
            out.append(msg.torque_nm)
    return out


def run_row(kind: str, direction: str, rate: float, seconds: float, seed: int = 1
            ) -> dict[str, Any]:
    """One daemon run through the link; the row of the table."""
    folder = Path(tempfile.mkdtemp(prefix="rbff-", dir="/tmp"))
    link = config_from({"seed": seed, "rules": [{"kind": kind, "rate": rate,
                                                  "direction": direction}]})
    try:
        with sil_daemon(folder, rate_hz=500.0, timing="lockstep", clock="simulated",
                        link_faults=link, run_for_s=seconds) as d:
            sock = Path(d.cfg["telemetry_socket"])
            last: dict[str, Any] | None = None
            final_err = math.nan
            deadline = time.monotonic() + 60.0 + 10.0 * seconds
            while d.proc.poll() is None and time.monotonic() < deadline:
                snap = fetch_snapshot(sock, 1.0)
                if snap is not None:
                    last = snap
                    if snap["state"] == "RUNNING":
                        err = snap["errors"]["pos_m"]
                        if isinstance(err, float) and math.isfinite(err):
                            final_err = err
                time.sleep(0.05)
            if d.proc.poll() is None:
                d.proc.terminate()
            d.proc.wait(20.0)
            stats = d.target.link.stats.as_dict() if d.target.link is not None else {}
            taus = wire_torques(Path(d.cfg["can_log"]))
        limit = (last or {}).get("torque", {}).get("limit_nm", 2.0)
        faults = (last or {}).get("faults", {})
        bad = [t for t in taus if not math.isfinite(t) or abs(t) > limit + 1e-9]
        return {"kind": kind, "direction": direction, "rate": rate,
                "state": (last or {}).get("state"), "faults": faults.get("count", 0),
                "last_fault": (faults.get("last") or {}).get("kind"),
                "last_tracking_error_m": final_err, "torque_frames": len(taus),
                "max_abs_torque_nm": max((abs(t) for t in taus if math.isfinite(t)),
                                         default=0.0),
                "bad_torque_frames": len(bad), "link": stats}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@contextlib.contextmanager
def _hog(kind: str | None) -> Iterator[None]:
    """A child loading the machine (pinned to CPU 0 for ``cpu``), reaped after."""
    if kind is None:
        yield
        return
    pre = die_with_parent()

    def preexec() -> None:
        if pre is not None:
            pre()
        if kind == "cpu" and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {0})

    proc = subprocess.Popen([sys.executable, "-c", _HOGS[kind]], preexec_fn=preexec,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)  # let it bite
        yield
    finally:
        proc.kill()
        proc.wait()


def stress_row(load: str | None, seconds: float) -> dict[str, Any]:
    """The daemon in real time at 500 Hz over the SIL CAN bus, idle or under a CPU hog on
    one core or memory pressure: overruns, the longest period, the tracking error."""
    folder = Path(tempfile.mkdtemp(prefix="rbfs-", dir="/tmp"))
    limit = 25  # 50 ms at 500 Hz, as the daemon bench
    try:
        with _hog(load), sil_daemon(folder, rate_hz=500.0, timing="realtime", clock="wall",
                                    can_log="", run_log="", run_for_s=seconds + 30.0,
                                    stats_window=int(500 * (seconds + 40)),
                                    safety={"feedback_stale_periods": limit,
                                            "max_consecutive_overruns": limit,
                                            "max_missed_deadlines": limit,
                                            "max_period_s": 0.05}) as d:
            sock = Path(d.cfg["telemetry_socket"])
            deadline = time.monotonic() + 30.0
            snap = None
            while time.monotonic() < deadline:
                snap = fetch_snapshot(sock, 1.0)
                if snap is not None and snap["state"] == "RUNNING":
                    break
                time.sleep(0.1)
            time.sleep(seconds)
            snap = fetch_snapshot(sock, 5.0) or snap
            d.proc.terminate()
            d.proc.wait(20.0)
        assert snap is not None
        lp = snap["loop"]
        return {"load": load or "idle", "state": snap["state"],
                "last_fault": ((snap["faults"] or {}).get("last") or {}).get("kind"),
                "overruns": lp["overruns"], "cycles": lp["cycles"],
                "max_period_ms": lp["period_s"]["max"] * 1e3,
                "rms_err_m": (snap.get("rms_err_m") or {}).get("last"),
                "tracking_error_m": snap["errors"]["pos_m"]}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m firmware_py.sil.fault_campaign")
    p.add_argument("--quick", action="store_true",
                   help="one family at two rates (what make test runs)")
    p.add_argument("--seconds", type=float, default=12.0,
                   help="run time of each daemon, s of plant time")
    p.add_argument("--out", default="out/faults", help="folder for campaign.json")
    p.add_argument("--no-stress", action="store_true",
                   help="skip the rows under a CPU hog and under memory pressure")
    args = p.parse_args(argv)
    plan = QUICK if args.quick else tuple((f, RATES) for f in FAMILIES)
    rows = []
    print(f"{'fault':>10s} {'to':>9s} {'rate':>6s} {'state':>10s} {'faults':>6s} "
          f"{'last fault':>20s} {'err m':>8s} {'max |tau|':>9s} {'bad tau':>7s}")
    for (kind, direction), rates in plan:
        for rate in rates:
            r = run_row(kind, direction, rate, args.seconds)
            rows.append(r)
            print(f"{kind:>10s} {direction:>9s} {rate:6.3f} {r['state']!s:>10s} "
                  f"{r['faults']:6d} {r['last_fault']!s:>20s} "
                  f"{r['last_tracking_error_m']:8.4f} {r['max_abs_torque_nm']:9.3f} "
                  f"{r['bad_torque_frames']:7d}", flush=True)
    stress = []
    if not args.quick and not args.no_stress:
        print(f"\n{'load':>8s} {'state':>10s} {'last fault':>16s} {'overruns':>14s} "
              f"{'max period':>10s} {'RMS err 1 s':>11s}")
        for load in (None, "cpu", "memory"):
            s = stress_row(load, 20.0)
            stress.append(s)
            pct = 100.0 * s["overruns"] / max(1, s["cycles"])
            print(f"{s['load']:>8s} {s['state']:>10s} {s['last_fault']!s:>16s} "
                  f"{s['overruns']:6d} ({pct:4.1f} %) {s['max_period_ms']:8.2f}ms "
                  f"{s['rms_err_m'] or math.nan:11.4f}", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "campaign.json").write_text(json.dumps({"link": rows, "stress": stress},
                                                  indent=2) + "\n")
    print(f"rows: {out / 'campaign.json'}")
    return 1 if any(r["bad_torque_frames"] for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
