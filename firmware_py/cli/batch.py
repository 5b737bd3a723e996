"""``rbfbot batch SCENARIO -n N``: the command of :mod:`firmware_py.sim.batch`
(imported when the command runs, not when the parser is built)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from firmware_py.control import law_names

__all__ = ["add_batch_subparser", "run_batch_command"]

#: ``--engine`` choices (:data:`firmware_py.sim.batch.ENGINES`; a test checks they
#: agree).
ENGINES = ("auto", "jit", "serial")


def add_batch_subparser(sub: Any) -> None:
    """``rbfbot batch SCENARIO -n N``: N robots spread around one scenario (see
    :func:`~firmware_py.sim.batch.spread`), in one batch; prints throughput and
    the spread of the figures."""
    p = sub.add_parser("batch", help="run N robots of one scenario at once (the compiled "
                       "kernel, or robot by robot)")
    p.add_argument("scenario", help="scenario name or path")
    p.add_argument("-n", "--robots", type=int, default=100, help="number of robots")
    p.add_argument("--seed", type=int, default=0, help="seed of the parameter spread")
    p.add_argument("--duration", type=float, default=0.0,
                   help="override the scenario's duration_s (s)")
    p.add_argument("--json", type=Path, default=None, help="write the summaries here")
    p.add_argument("--controller", choices=sorted(law_names.TORQUE), default=None,
                   help="torque law (default: the scenario's): "
                        + law_names.help_list(law_names.TORQUE))
    p.add_argument("--kinematic", choices=sorted(law_names.KINEMATIC), default=None,
                   help="kinematic law (default: the scenario's): "
                        + law_names.help_list(law_names.KINEMATIC))
    p.add_argument("--engine", choices=ENGINES, default="auto",
                   help="jit = the compiled lanes kernel (numba, the fast extra: pip "
                        "install -e '.[fast]'), serial = robot by robot (every law), auto "
                        "= jit when numba is installed, else serial (default)")
    p.set_defaults(func=run_batch_command)


def run_batch_command(args: argparse.Namespace) -> int:
    """The ``rbfbot batch`` command."""
    import numpy as np

    from firmware_py.sim import batch_jit
    from firmware_py.sim.batch import run_batch, spread
    from firmware_py.sim.scenario import load_sim_scenario

    res = load_sim_scenario(args.scenario)
    if args.duration > 0.0:
        res = dataclasses.replace(
            res, scenario=dataclasses.replace(res.scenario, duration_s=args.duration),
            plant=dataclasses.replace(res.plant, config=dataclasses.replace(
                res.plant.config, duration_s=args.duration)))
    robots = [r.with_laws(args.controller, args.kinematic)
              for r in spread(res, args.robots, args.seed)]
    try:
        if args.engine != "serial" and batch_jit.AVAILABLE:
            batch_jit.check_supported(robots)  # a refusal comes before any work
            note = batch_jit.compile_notice(args.robots)
            if note is not None:
                print(f"rbfbot batch: {note}", file=sys.stderr, flush=True)
        out = run_batch(robots, engine=args.engine)
    except (batch_jit.NumbaMissing, batch_jit.KernelUnsupported) as exc:
        print(f"rbfbot batch: {exc}", file=sys.stderr)
        return 2
    rms = np.array([s["rms_pos_err_after_settle_m"] for s in out.summaries])
    how = out.engine if out.note is None else f"{out.engine}: {out.note}"
    print(f"{out.n} robots x {res.scenario.duration_s:g} s in {out.wall_s:.2f} s wall: "
          f"{out.robot_seconds_per_s:.3g} robot-s/s ({how})")
    if np.isnan(rms).all():
        print(f"the run is shorter than settle_s ({res.scenario.metrics.settle_s:g} s): no "
              f"RMS position error after settling")
    else:
        print(f"RMS position error after settling: median {np.median(rms) * 1e3:.2f} mm, "
              f"max {np.max(rms) * 1e3:.2f} mm")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out.summaries, indent=2) + "\n")
    return 0
