"""The `rbfbot` command line. Configuration errors exit with status 2."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from firmware_py.config import ConfigError
from firmware_py.daemon.cli import add_daemon_subparsers
from firmware_py.sil import add_sil_subparser
from firmware_py.weights_cli import add_weights_subparser
from hal.errors import HalError
from sim_target.main import add_sim_subparser

if TYPE_CHECKING:
    from firmware_py.runner import RunResult


def _scenario_table(summary: dict) -> Table:
    t = Table(title=f"{summary['scenario']}: {summary['kinematic_law']} + {summary['torque_law']}")
    t.add_column("figure")
    t.add_column("value", justify="right")
    rows = [
        ("RMS position error, whole run", summary["rms_pos_err_m"] * 1e3, "mm"),
        (f"RMS position error after {summary['settle_s']:g} s",
         summary["rms_pos_err_after_settle_m"] * 1e3, "mm"),
        ("max position error", summary["max_pos_err_m"] * 1e3, "mm"),
        ("final position error", summary["final_pos_err_m"] * 1e3, "mm"),
        (f"RMS v error after {summary['vel_settle_s']:g} s", summary["rms_vel_err_m_s"], "m/s"),
        (f"RMS w error after {summary['vel_settle_s']:g} s", summary["rms_angvel_err_rad_s"],
         "rad/s"),
        ("peak |torque|", summary["peak_torque_nm"], "Nm"),
        ("RMS torque", summary["rms_torque_nm"], "Nm"),
        ("control step cost (whole loop incl. plant)", summary["step_cost_us"], "us"),
    ]
    for name, v, unit in rows:
        t.add_row(name, f"{v:.4g} {unit}")
    for w in summary.get("windows", []):
        t.add_row(f"RMS position error [{w['t0_s']:g}, {w['t1_s']:g}) s",
                  f"{w['rms_pos_err_m'] * 1e3:.4g} mm")
    for d in summary.get("disturbances", []):
        rec = d["recovery_s"]
        t.add_row(f"{d['kind']} at {d['at_s']:g} s: recovery to band / peak error",
                  f"{'never' if rec is None else f'{rec:.2f} s'} / "
                  f"{d['peak_err_after_m'] * 1e3:.1f} mm")
    if "payload" in summary:
        p = summary["payload"]
        t.add_row("payload: RMS before / after", f"{p['rms_before_m'] * 1e3:.3g} / "
                  f"{p['rms_after_m'] * 1e3:.3g} mm")
    return t


def cmd_scenario(args: argparse.Namespace) -> int:
    from firmware_py import weights_file
    from firmware_py.runner import run_scenario
    from firmware_py.scenario import load_scenario

    res = load_scenario(args.name)
    init = None
    if args.load_weights:
        init = weights_file.load(Path(args.load_weights))
    r = run_scenario(res, torque=args.controller, kinematic=args.kinematic, initial_weights=init)
    out = Path(args.out) if args.out else Path("out") / res.scenario.name / r.torque_law
    path = r.write(out, args.format)
    Console().print(_scenario_table(r.summary))
    print(f"time series: {path}\nsummary: {out / 'summary.json'}")
    if args.save_weights:
        weights_file.save(Path(args.save_weights), r.weights())
        print(f"weights: {args.save_weights}")
    if args.plot:
        write_overview(r, out)
    return 0


def write_overview(r: RunResult, out: Path) -> None:
    """``--plot``: the overview figure of a run (matplotlib is an optional extra)."""
    try:
        from firmware_py import plots
    except ImportError as exc:
        print(f"no plot: {exc} (pip install 'rbfbot[plot]')", file=sys.stderr)
    else:
        print(f"figure: {plots.scenario_figure(r, out)}")


def cmd_paper(args: argparse.Namespace) -> int:
    from firmware_py.paper import run_paper

    run_paper(Path(args.out), plot=not args.no_plot)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rbfbot", description=__doc__)
    p.add_argument("--log-level", default=None,
                   help="debug, info, warning or error (default: warning; info for run)")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scenario", help="run one scenario in-process (deterministic)")
    s.add_argument("name", help="scenario name (config/scenario/NAME.yaml) or a YAML path")
    s.add_argument("--controller", choices=("rbf", "pd", "ct"), default=None,
                   help="torque law (default: the scenario's)")
    s.add_argument("--kinematic", choices=("kanayama", "positioning_pd"), default=None)
    s.add_argument("--out", default=None, help="output folder (default out/SCENARIO/LAW)")
    s.add_argument("--format", choices=("csv", "parquet"), default="csv")
    s.add_argument("--plot", action="store_true", help="write overview.png (needs matplotlib)")
    s.add_argument("--save-weights", default=None, help="save the final RBF weights here")
    s.add_argument("--load-weights", default=None, help="start from these RBF weights")
    s.set_defaults(func=cmd_scenario)

    pp = sub.add_parser("paper", help="run every experiment of the paper, table + figures")
    pp.add_argument("--out", default="out/paper")
    pp.add_argument("--no-plot", action="store_true")
    pp.set_defaults(func=cmd_paper)

    add_weights_subparser(sub)
    add_sim_subparser(sub)
    add_sil_subparser(sub)
    add_daemon_subparsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=getattr(logging, str(args.log_level or "warning").upper(),
                                      logging.WARNING),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"rbfbot: config error: {exc}", file=sys.stderr)
        return 2
    except HalError as exc:
        print(f"rbfbot: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
