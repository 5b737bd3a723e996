"""Instructions per step, counted by valgrind's callgrind: the hot path's cost as a number
that does not move with the machine's load (wall-clock figures here vary by 2x between
runs on a shared VM; callgrind gives the same count twice).

Each row runs a child Python under ``valgrind --tool=callgrind`` twice, with ``n0`` and
``n0 + n`` repetitions of the step, and reports (I(n0 + n) - I(n0)) / n: the set-up, the
imports and the interpreter's start cancel out. Rows: the control step (Kanayama + stable
PD, Kanayama + RBF), the plant step, a whole scenario period (runner, plant, encoders,
odometry, control, record), and a daemon cycle in-process (plant included, simulated
clock, no sockets). The baseline row is an empty Python call with the step's 7
arguments, counted the same way.

Run: ``python -m tools.bench.bench_icount [--n 2000] [--out out/bench]``
(``--quick``: n = 500, to prove it works). Needs valgrind (Debian: ``apt install
valgrind``); without it, it says so and exits 2.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROWS = ("bare_call", "pd_step", "rbf_step", "plant_step", "scenario_period", "daemon_cycle")
LABELS = {
    "bare_call": "baseline: an empty call with 7 arguments",
    "pd_step": "control step, Kanayama + PD",
    "rbf_step": "control step, Kanayama + RBF",
    "plant_step": "plant step (RK4, 2 substeps)",
    "scenario_period": "scenario period (rbfbot scenario, all of it)",
    "daemon_cycle": "daemon cycle, in-process (plant included)",
}


def _child(what: str, n: int) -> None:
    """The measured work (runs under valgrind)."""
    import logging
    from dataclasses import replace

    from firmware_py.control.references import Reference, RefSample
    from firmware_py.control.stack import ControlStack
    from firmware_py.sim.scenario import load_sim_scenario

    res = load_sim_scenario("lemniscate")
    rs = Reference(res.scenario.reference).sample(3.0, RefSample())
    if what == "bare_call":
        def empty(*_a: object) -> None:
            return None
        for _ in range(n):
            empty(1.0, 3.0, 0.5, 0.2, 0.1, rs, 1e-3)
    elif what in ("pd_step", "rbf_step"):
        st = ControlStack(res.with_laws(what[:-5]).controller, res.nominal, res.true_robot)
        step = st.step
        for _ in range(n):
            step(1.0, 3.0, 0.5, 0.2, 0.1, rs, 1e-3)
    elif what == "plant_step":
        from sim_target.physics.plant import Plant

        p = Plant(res.true_robot, res.plant.config.plant)
        for _ in range(n):
            p.step(0.1, 0.1, 1e-3)
    elif what == "scenario_period":
        from firmware_py.sim.runner import run_scenario

        r = load_sim_scenario("lemniscate_short")
        run_scenario(replace(r, scenario=replace(r.scenario, duration_s=(n + 200) / 1e3)))
    elif what == "daemon_cycle":
        from firmware_py.daemon.clock import SimClock
        from firmware_py.daemon.daemon_config import DaemonConfig
        from firmware_py.daemon.loop import ControlDaemon, resolve_for_daemon
        from firmware_py.sim.runner import make_inprocess

        logging.getLogger("rbfbot").setLevel(logging.ERROR)
        with tempfile.TemporaryDirectory() as tmp:
            cfg = DaemonConfig(scenario="lemniscate", transport="inprocess", bus="",
                               rate_hz=1000.0, weights_dir=str(Path(tmp) / "w"),
                               checkpoint_interval_s=0.0)
            rd = resolve_for_daemon(cfg, res)
            _, drives = make_inprocess(rd)
            d = ControlDaemon(cfg, drives, rd, SimClock(), lockstep=True, sockets=False,
                              checkpoint_thread=False)
            d.start()
            for _ in range(200 + n):
                d.cycle()
            d.shutdown()
    else:
        raise SystemExit(f"unknown row {what!r}")


def _count(what: str, n: int) -> int:
    """Instructions callgrind collected for ``n`` repetitions (plus the fixed part)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cg.out"
        proc = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable,
             "-m", "tools.bench.bench_icount", "--child", what, str(n)],
            capture_output=True, text=True, timeout=1800,
            env={**os.environ, "PYTHONHASHSEED": "0"})
        m = re.search(r"Collected\s*:\s*(\d+)", proc.stderr)
        if proc.returncode != 0 or m is None:
            raise RuntimeError(f"callgrind run of {what} failed ({proc.returncode}): "
                               f"{proc.stderr[-800:]}")
        return int(m.group(1))


def measure(n: int, n0: int = 0) -> dict[str, float]:
    """Instructions per repetition of each row."""
    return {what: (_count(what, n0 + n) - _count(what, n0)) / n for what in ROWS}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench.bench_icount")
    p.add_argument("--n", type=int, default=2000, help="repetitions per row (default 2000)")
    p.add_argument("--quick", action="store_true", help="n = 500: proves it runs")
    p.add_argument("--out", type=Path, default=Path("out/bench"),
                   help="folder for icount.json (default out/bench)")
    p.add_argument("--child", nargs=2, metavar=("ROW", "N"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        _child(args.child[0], int(args.child[1]))
        return 0
    if shutil.which("valgrind") is None:
        print("bench_icount: valgrind not found (apt install valgrind)", file=sys.stderr)
        return 2
    n = 500 if args.quick else max(1, args.n)
    counts = measure(n)
    bare = counts["bare_call"]
    t = Table(title=f"instructions per repetition (callgrind, n = {n})")
    for col in ("what", "instructions", "x bare call"):
        t.add_column(col)
    for what in ROWS:
        t.add_row(LABELS[what], f"{counts[what]:,.0f}", f"{counts[what] / bare:.0f}")
    Console().print(t)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "icount.json"
    path.write_text(json.dumps({"n": n, "instructions": counts}, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
