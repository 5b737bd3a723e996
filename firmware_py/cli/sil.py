"""``rbfbot sil``: a scenario over CAN or serial against a SIL target process (the
orchestration is :mod:`firmware_py.sil.harness`, imported when the command runs)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from firmware_py.control import law_names

__all__ = ["add_sil_subparser", "cmd_sil"]


def add_sil_subparser(sub: Any) -> None:
    p = sub.add_parser("sil", help="run a scenario over CAN or serial against a SIL target")
    p.add_argument("--bus", choices=("can", "serial"), required=True,
                   help="CAN (python-can-remote bus server, started here) or serial (a pty)")
    p.add_argument("--bus-config", default=None,
                   help="bus YAML (default config/bus/can_remote.yaml or serial_pty.yaml)")
    p.add_argument("--scenario", default="lemniscate_short",
                   help="scenario name or path (default lemniscate_short)")
    p.add_argument("--controller", choices=sorted(law_names.TORQUE), default=None,
                   help="torque law (default: the scenario's)")
    p.add_argument("--kinematic", choices=sorted(law_names.KINEMATIC), default=None,
                   help="kinematic law (default: the scenario's)")
    p.add_argument("--realtime", action="store_true", help="wall-clock time instead of lockstep")
    p.add_argument("--out", default=None,
                   help="output folder (default out/sil/SCENARIO/KINEMATIC-TORQUE-BUS-MODE)")
    p.add_argument("--plot", action="store_true",
                   help="write overview.png (path, error, torques; real time: the periods)")
    p.add_argument("--can-log", default=None, help="record CAN traffic (.asc or .log)")
    p.add_argument("--faults", metavar="FILE", default=None,
                   help="a fault-injecting link between controller and target, from a seeded "
                        "schedule (YAML: seed, rules of drop|delay|duplicate|reorder|corrupt|"
                        "truncate|inject|cut)")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="a fault for the SIL target, KIND:AXIS[:BITS][@SECONDS] "
                        "(see rbfbot sim --help; repeatable)")
    p.set_defaults(func=cmd_sil)


def cmd_sil(args: argparse.Namespace) -> int:
    from rich.console import Console

    from firmware_py.cli.report import check_plot, run_label, scenario_table, write_overview
    from firmware_py.core.config import check_path, resolve
    from firmware_py.sil.fault_link import load_link_faults
    from firmware_py.sil.harness import run_sil
    from firmware_py.sim.scenario import load_sim_scenario
    from hal.bus_config import load_bus

    if args.plot:
        check_plot()
    bus_path = str(resolve(args.bus_config or ("can_remote" if args.bus == "can"
                                               else "serial_pty"), "bus"))
    bus = load_bus(bus_path)
    if bus.transport != args.bus:
        bus = dataclasses.replace(bus, transport=args.bus)
    link = load_link_faults(check_path(args.faults)) if args.faults else None
    res = load_sim_scenario(args.scenario).with_laws(kinematic=args.kinematic)
    r = run_sil(res, args.scenario, bus, bus_path, realtime=args.realtime, torque=args.controller,
                can_log=Path(args.can_log) if args.can_log else None, faults=tuple(args.fault),
                link_faults=link)
    r.summary["can_log"] = args.can_log
    out = (Path(args.out) if args.out else Path("out") / "sil" / res.scenario.name
           / run_label(r.summary, args.bus))
    r.write(out)
    Console().print(scenario_table(r.summary))
    print(f"time series and summary: {out}")
    if args.plot:
        write_overview(r, out)
    return 0
