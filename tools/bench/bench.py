"""`make bench`: what one control step costs, against baselines run in the same process.

Prints microseconds per call (best of 5 repeats) and the ratio to the stable PD torque
law's full stack step, so figures compare across machines, and a second baseline: a bare
Python call with the step's arguments. Writes ``out/bench/steps.json``. The simulation
rows (our runner against scipy and python-control) are
:mod:`tools.bench.bench_sim`.
Run: ``python -m tools.bench.bench`` (``--quick``: a few calls each, to prove it
works; the figures then mean nothing).
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
import timeit
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from firmware_py.control.references import Reference, RefSample
from firmware_py.control.stack import ControlStack
from firmware_py.core import dynamics, jit
from firmware_py.sim.scenario import SimScenario, load_sim_scenario
from hal.odrive import can_codec as codec
from sim_target.physics import plant as plant_mod
from sim_target.physics.plant import Plant

if TYPE_CHECKING:
    from firmware_py.daemon.loop import ControlDaemon

_SCALE = {"n": 1.0, "repeat": 5}


def _per_call_us(fn, n: int = 20000) -> float:
    n = max(1, int(n * _SCALE["n"]))
    return min(timeit.repeat(fn, number=n, repeat=int(_SCALE["repeat"]))) / n * 1e6


def _daemon_rows() -> list[tuple[str, float]]:
    """A daemon cycle in-process (plant included, simulated clock, no sockets), the same
    with the telemetry and command sockets open (a snapshot published at the telemetry
    rate, 20 Hz of simulated time, the command inbox looked at every cycle; no client), and
    a telemetry snapshot (build + JSON line), which runs in a cycle's slack."""
    from firmware_py.daemon.telemetry import encode_line

    log = logging.getLogger("rbfbot")
    level = log.level
    log.setLevel(logging.ERROR)  # the cold-start warning; restored after (the caller's)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            d = _started_daemon(Path(tmp), sockets=False)
            rows = [("daemon cycle, in-process (plant included)", _per_call_us(d.cycle, 2000)),
                    ("telemetry snapshot + JSON line", _per_call_us(
                        lambda: encode_line(d.snapshot()), 500))]
            d.shutdown()
            d = _started_daemon(Path(tmp), sockets=True)
            rows.insert(1, ("daemon cycle, in-process, sockets open",
                            _per_call_us(d.cycle, 2000)))
            d.shutdown()
    finally:
        log.setLevel(level)
    return rows


def _python_plant_us(plant: Plant) -> float:
    """The plant step on the kernels' Python functions instead of the compiled ones (what
    runs without numba or with RBFBOT_JIT=0), in this process: a plant like ``plant``
    built while :func:`~sim_target.physics.plant.plant_step` and the RK4 it calls are
    their Python functions (so its container is a list, its coefficients a tuple)."""
    saved = plant_mod.plant_step, plant_mod.rk4_body_steps
    plant_mod.plant_step = jit.python_of(saved[0])
    plant_mod.rk4_body_steps = jit.python_of(saved[1])
    try:
        py = Plant(plant.params, plant.options)
        py._coef = tuple(float(c) for c in py._coef)  # the Python kernel's form
        return _per_call_us(lambda: py.step(0.1, 0.1, 1e-3))
    finally:
        plant_mod.plant_step, plant_mod.rk4_body_steps = saved


def _started_daemon(tmp: Path, sockets: bool) -> ControlDaemon:
    """The lemniscate's daemon at 1 kHz on in-process drives and the simulated clock,
    RUNNING, its statistics windows filled."""
    from firmware_py.daemon.clock import SimClock
    from firmware_py.daemon.daemon_config import DaemonConfig
    from firmware_py.daemon.loop import ControlDaemon, resolve_for_daemon
    from firmware_py.sim.runner import make_inprocess

    tag = "s" if sockets else "n"
    cfg = DaemonConfig(scenario="lemniscate", transport="inprocess", bus="", rate_hz=1000.0,
                       weights_dir=str(tmp / f"w{tag}"), checkpoint_interval_s=0.0,
                       command_socket=str(tmp / f"c{tag}.sock"),
                       telemetry_socket=str(tmp / f"t{tag}.sock"))
    res = resolve_for_daemon(cfg, load_sim_scenario(cfg.scenario))
    _, drives = make_inprocess(res)
    d = ControlDaemon(cfg, drives, res, SimClock(), lockstep=True, sockets=sockets,
                      checkpoint_thread=False)
    d.start()
    for _ in range(max(16, int(4096 * _SCALE["n"]))):  # fill the statistics windows
        d.cycle()
    return d


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench.bench")
    p.add_argument("--quick", action="store_true",
                   help="a few calls per row: proves the bench runs, measures nothing")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for steps.json (default out/bench; --quick: none)")
    args = p.parse_args(argv)
    if args.quick:
        _SCALE.update(n=0.005, repeat=1)
    res = load_sim_scenario("lemniscate")
    ref = Reference(res.scenario.reference)
    rs = ref.sample(3.0, RefSample())
    rows: list[tuple[str, float]] = []
    for law in ("pd", "rbf", "ct"):
        stack = ControlStack(res.with_laws(law).controller, res.nominal, res.true_robot)
        state = {"k": 0}

        def step(stack=stack, state=state) -> None:
            state["k"] += 1
            stack.step(1.0, 3.0, 0.5, 0.2, 0.1, rs, 1e-3)

        rows.append((f"control step, {law} torque law (kanayama)", _per_call_us(step)))
    c = res.with_laws("rbf").controller  # the default identifies the input gain
    nominal_bu = ControlStack(replace(c, rbf=replace(c.rbf, gain_adapt=False)), res.nominal,
                              res.true_robot)
    rows.append(("control step, rbf, nominal Bu (gain_adapt off)", _per_call_us(
        lambda: nominal_bu.step(1.0, 3.0, 0.5, 0.2, 0.1, rs, 1e-3))))
    plant = Plant(res.true_robot, res.plant.config.plant)
    rows.append(("plant step (RK4, 2 substeps)", _per_call_us(lambda: plant.step(0.1, 0.1, 1e-3))))
    if jit.is_compiled(dynamics.rk4_body_steps):
        rows.append(("plant step, the same RK4 as Python (no numba)", _python_plant_us(plant)))
    rows.append(("reference sample (lemniscate)", _per_call_us(lambda: ref.sample(3.0, rs))))
    msg = codec.SetInputTorque(0.25)
    rows.append(("CAN encode Set_Input_Torque", _per_call_us(lambda: codec.encode(1, msg))))
    arb, data = codec.encode(1, codec.EncoderEstimates(1.5, 0.25))
    rows.append(("CAN decode Encoder_Estimates", _per_call_us(lambda: codec.decode(arb, data))))
    rows += _daemon_rows()
    bare = _per_call_us(_bare_call)
    base = rows[0][1]
    print(f"{'what':48s} {'us/call':>9s} {'x pd step':>10s}")
    for name, us in rows:
        print(f"{name:48s} {us:9.2f} {us / base:10.2f}")
    rbf = dict(rows)["control step, rbf torque law (kanayama)"]
    law = _rbf_law_us(res)
    print(f"baseline, a bare Python call with 7 arguments: {bare:.3f} us; the Kanayama + RBF "
          f"step is {rbf / bare:.0f} of them, the RBF law alone {law:.2f} us = "
          f"{law / bare:.0f} (bar for the step: 3 us)")
    if args.out is not None or not args.quick:
        out = args.out if args.out is not None else Path("out/bench")
        out.mkdir(parents=True, exist_ok=True)
        doc = {"rows": [{"what": n, "us_per_call": us, "x_pd_step": us / base,
                         "x_bare_call": us / bare} for n, us in rows],
               "bare_call_us": bare, "rbf_law_us": law}
        (out / "steps.json").write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {out / 'steps.json'}")
    return 0


def _rbf_law_us(res: SimScenario) -> float:
    """us per call of the RBF law's update alone (eq. 12 and 22)."""
    law = ControlStack(res.with_laws("rbf").controller, res.nominal).torque
    return _per_call_us(lambda: law.update(0.2, 0.1, 0.25, 0.05, 0.01, 0.0, 1e-3))


def _bare_call() -> None:
    """The baseline: one call of an empty function with a step's 7 arguments."""
    _empty(1.0, 3.0, 0.5, 0.2, 0.1, None, 1e-3)


def _empty(*_args: object) -> None:
    return None


if __name__ == "__main__":
    raise SystemExit(main())
