"""`make bench`, part 2: the control daemon in real time over the SIL CAN bus.

Runs the daemon (`rbfbot run`) and the SIL target as real processes over the cross-process
virtual CAN bus (python-can-remote), in real time, at 500 Hz and 1 kHz, each with the
normal scheduler and with SCHED_FIFO (where the system allows it), and prints what the
loop measured of itself over the whole run: achieved rate, overruns, execution time, the
longest period and the longest gap in the encoder feedback, from the daemon's own
telemetry. The safety limits on stale feedback, overruns, missed deadlines and the longest
period are widened to 50 ms so that a run goes through and its timing is measured (the
daemon would otherwise stop the robot at the first long stall, as it should).

Run: ``python -m tools.bench.bench_daemon [--seconds S] [--quick]`` (``--quick``:
one short run at 500 Hz with the normal scheduler, to prove it works).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from firmware_py.daemon.monitor import fetch_snapshot
from firmware_py.sil.harness import sil_daemon


def measure(rate_hz: float, fifo: int, seconds: float) -> dict:
    """One run: the daemon's telemetry after ``seconds`` of RUNNING."""
    folder = Path(tempfile.mkdtemp(prefix="rbfb-", dir="/tmp"))
    try:
        limit = round(0.05 * rate_hz)
        with sil_daemon(folder, rate_hz=rate_hz, timing="realtime", clock="wall", can_log="",
                        run_log="", realtime={"sched_fifo_priority": fifo},
                        stats_window=round(rate_hz * (seconds + 30.0)),  # the whole run
                        safety={"feedback_stale_periods": limit,
                                "max_consecutive_overruns": limit,
                                "max_missed_deadlines": limit, "max_period_s": 0.05}) as d:
            sock = Path(d.cfg["telemetry_socket"])
            deadline = time.monotonic() + 30.0
            while True:
                snap = fetch_snapshot(sock, 2.0)
                if snap is not None and snap["state"] == "RUNNING":
                    break
                if d.proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the daemon did not come up: {d.log_path.read_text()}")
                time.sleep(0.1)
            time.sleep(seconds)
            snap = fetch_snapshot(sock, 5.0)
            d.proc.terminate()
            d.proc.wait(10.0)
        assert snap is not None
        return snap
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench.bench_daemon")
    p.add_argument("--seconds", type=float, default=8.0, help="measured time per run, s")
    p.add_argument("--quick", action="store_true",
                   help="one 500 Hz run with the normal scheduler only")
    args = p.parse_args(argv)
    rates, fifos = ((500.0,), (0,)) if args.quick else ((500.0, 1000.0), (0, 50))
    print(f"{'rate':>7s} {'scheduler':>14s} {'achieved':>9s} {'overruns':>13s} "
          f"{'exec mean':>10s} {'exec p99':>9s} {'max period':>11s} {'max fb gap':>11s} "
          f"{'state':>9s}")
    for rate in rates:
        for fifo in fifos:
            s = measure(rate, fifo, args.seconds)
            lp = s["loop"]
            applied = s["realtime"]["applied"]
            sched = "SCHED_FIFO 50" if any("SCHED_FIFO" in a for a in applied) else (
                "normal" if fifo == 0 else "FIFO refused")
            pct = 100.0 * lp["overruns"] / max(1, lp["cycles"])
            gap = max(d["feedback_age_max_s"] for d in s["drives"])
            print(f"{rate:5.0f}Hz {sched:>14s} {lp['measured_rate_hz']:7.1f}Hz "
                  f"{lp['overruns']:5d} ({pct:4.1f} %) {lp['exec_s']['mean'] * 1e6:8.0f}us "
                  f"{lp['exec_s']['p99'] * 1e6:7.0f}us {lp['period_s']['max'] * 1e3:9.2f}ms "
                  f"{gap * 1e3:9.2f}ms {s['state']:>9s}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
