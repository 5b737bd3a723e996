"""``rbfbot sweep SPEC``: the command of :mod:`firmware_py.sim.sweep`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from firmware_py.cli.errors import require_module

__all__ = ["add_sweep_subparser", "cmd_sweep"]


def add_sweep_subparser(sub: Any) -> None:
    p = sub.add_parser("sweep", help="a grid or Monte Carlo of runs on Dask (batched)")
    p.add_argument("spec", help="sweep file: a name in config/sweeps or a path")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="a Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, default=2,
                   help="workers of the local cluster (default 2)")
    p.add_argument("--out", default=None, help="output folder (default out/sweep/NAME)")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv",
                   help="rows as CSV, or also Parquet (needs the parquet extra)")
    p.add_argument("--resume", action="store_true",
                   help="keep the rows already in the output folder, run only the rest")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    from rich.console import Console

    from firmware_py.sim.batch_jit import KernelUnsupported
    from firmware_py.sim.scenario import load_sim_scenario
    from firmware_py.sim.sweep import check_engine, load_spec, run_sweep

    require_module("dask", "rbfbot sweep", "pip install 'rbfbot[sweep]'")
    if args.format == "parquet":
        require_module("pyarrow", "--format parquet", "pip install 'rbfbot[parquet]'")
    spec = load_spec(args.spec)
    load_sim_scenario(spec.scenario)  # a bad base scenario fails before any work
    try:
        check_engine(spec)
    except KernelUnsupported as exc:
        print(f"rbfbot sweep: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("out") / "sweep" / spec.name
    s = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers, fmt=args.format,
                  resume=args.resume)
    con = Console()
    for law, v in s["laws"].items():
        rate = v["pass_rate"]
        con.print(f"[bold]{law}[/]: {v['runs']} runs, pass rate "
                  f"{'-' if rate is None else f'{100 * rate:.1f} %'}")
        for name, sh in list(v["failures_share"].items())[:3]:
            edge = sh["fails_beyond"]
            where = ("most runs fail beyond " + f"{edge:.4g}") if edge is not None else (
                "no range where most fail")
            con.print(f"  failures sit {sh['failing_side']} in {name} (separation "
                      f"{sh['separation']:.2f}; {where})")
    con.print(f"rows: {out / 'rows.csv'}  summary: {out / 'summary.json'}"
              + (f"  figure: {s['figure']}" if s.get("figure") else ""))
    return 0
