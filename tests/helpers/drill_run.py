"""The law drill's engines in a fresh interpreter: ``python -m drill_run OUT`` (with
``tests/helpers`` on the path) imports the drill's law module (its one ``register``
line), then runs the law on each engine and leaves what each gave in OUT:

- ``scenario/timeseries.csv``: ``rbfbot scenario lemniscate_short --controller drill_pi``,
  and ``scenario.npy``: the record of the function it calls, at full precision;
- ``daemon.json``: the torques the daemon sent, cycle by cycle, in lockstep on an
  in-process plant (the same scenario);
- ``batch.json``: ``rbfbot batch ... --controller drill_pi --engine serial``;
- ``refusals.json``: what ``rbfbot batch --engine jit`` and ``rbfbot sweep`` said of the
  law (status and stderr).

Run once with numba (compiled) and once with ``RBFBOT_JIT=0`` (the interpreter).
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
from pathlib import Path

import drill_law
import numpy as np

from firmware_py.cli.main import main
from firmware_py.daemon.clock import SimClock
from firmware_py.daemon.daemon_config import DaemonConfig
from firmware_py.daemon.loop import ControlDaemon, resolve_for_daemon
from firmware_py.sim.runner import make_inprocess, run_scenario
from firmware_py.sim.scenario import load_sim_scenario

DURATION_S = 5.0
#: The lemniscate from rest, off the path (the daemon reads the encoders while it arms, so
#: a start at speed would filter a different first sample than a single run).
SCENARIO_YAML = f"""name: drill
duration_s: {DURATION_S}
reference: {{kind: lemniscate, centre: [0.5, 2.5], amplitude_m: 1.5, period_s: 60}}
start: {{pose: [0.9, 2.7, 20.0], velocity: [0.0, 0.0]}}
metrics: {{settle_s: 2, vel_settle_s: 2}}
"""


def _cli(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        status = main(argv)
    return status, err.getvalue()


def _daemon(out: Path, scenario: str) -> list[list[float]]:
    rate = load_sim_scenario(scenario).scenario.control_rate_hz
    cfg = DaemonConfig(scenario=scenario, transport="inprocess", bus="", rate_hz=rate,
                       weights_dir=str(out / "weights"), checkpoint_interval_s=0.0,
                       command_socket=str(out / "c.sock"), telemetry_socket=str(out / "t.sock"),
                       connect_wait_s=0.0, warm_start=False)
    res = resolve_for_daemon(cfg, load_sim_scenario(scenario)).with_laws(drill_law.NAME)
    plant, drives = make_inprocess(res)
    sent: list[list[float]] = []
    send = drives.send_torques

    def spy(tau_r: float, tau_l: float) -> None:
        sent.append([tau_r, tau_l])
        send(tau_r, tau_l)

    drives.send_torques = spy  # type: ignore[method-assign]
    daemon = ControlDaemon(cfg, drives, res, SimClock(), lockstep=True, sockets=False,
                           truth=lambda: plant.pose, checkpoint_thread=False)
    if not daemon.start():
        raise SystemExit("the daemon did not arm")
    n = int(round(DURATION_S * cfg.rate_hz))
    for _ in range(n):
        daemon.cycle()
    state = daemon.supervisor.state.value
    calls = daemon.stack.torque.calls  # type: ignore[attr-defined]
    daemon.shutdown()
    if state != "RUNNING":
        raise SystemExit(f"the daemon ended in {state}")
    return sent + [[float(calls), float(n)]]


def run(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "drill.yaml").write_text(SCENARIO_YAML)
    scenario = str(out / "drill.yaml")
    law = ["--controller", drill_law.NAME]
    status, err = _cli(["scenario", scenario, *law, "--out", str(out / "scenario")])
    if status != 0:
        raise SystemExit(f"rbfbot scenario: {status} {err}")
    np.save(out / "scenario.npy", run_scenario(load_sim_scenario(scenario), drill_law.NAME).data)
    (out / "daemon.json").write_text(json.dumps(_daemon(out, scenario)))
    batch = ["batch", scenario, "-n", "3", "--duration", str(DURATION_S), *law]
    status, err = _cli([*batch, "--engine", "serial", "--json", str(out / "batch.json")])
    if status != 0:
        raise SystemExit(f"rbfbot batch: {status} {err}")
    spec = out / "drill_sweep.yaml"
    spec.write_text(f"name: drill\nscenario: {scenario}\ntorque_laws: [{drill_law.NAME}]\n"
                    "samples: 2\n")
    refusals = {"batch_jit": _cli([*batch, "--engine", "jit"]),
                "batch_auto": _cli(batch),
                "sweep": _cli(["sweep", str(spec), "--out", str(out / "sweep")])}
    (out / "refusals.json").write_text(json.dumps(refusals))


if __name__ == "__main__":
    run(Path(sys.argv[1]))
