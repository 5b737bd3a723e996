"""The `rbfbot` command line. Configuration errors exit with status 2.

Building the parser imports no law, kernel, plant or daemon (each command imports what it
runs), so ``rbfbot --version``, ``rbfbot ctl`` and ``rbfbot monitor`` start in a fraction
of the time the simulation commands take (``tests/unit/test_cli_startup.py``)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from firmware_py import __version__
from firmware_py.cli.batch import add_batch_subparser
from firmware_py.cli.daemon import add_daemon_subparsers
from firmware_py.cli.errors import UsageError, require_module
from firmware_py.cli.sil import add_sil_subparser
from firmware_py.cli.sweep import add_sweep_subparser
from firmware_py.cli.weights import add_weights_subparser
from firmware_py.control import law_names
from firmware_py.core.config import ConfigError, set_config_dir
from firmware_py.core.logs import LEVELS, setup_logging
from firmware_py.persistence.weights_errors import WeightsError
from hal.errors import HalError
from sim_target.options import add_sim_subparser

if TYPE_CHECKING:
    from firmware_py.persistence.weights_file import RbfWeights


def _load_weights(path: Path) -> RbfWeights:
    from firmware_py.persistence import weights_file

    try:
        return weights_file.load(path)
    except OSError as exc:
        raise UsageError(f"--load-weights {path}: cannot read: {exc.strerror or exc}") from exc


def cmd_scenario(args: argparse.Namespace) -> int:
    from rich.console import Console

    from firmware_py.cli.report import check_plot, run_label, scenario_table, write_overview
    from firmware_py.persistence import weights_file
    from firmware_py.sim.runner import run_scenario
    from firmware_py.sim.scenario import load_sim_scenario

    if args.format == "parquet":
        require_module("pyarrow", "--format parquet", "pip install 'rbfbot[parquet]'")
    if args.plot:
        check_plot()
    res = load_sim_scenario(args.name)
    init = None
    if args.load_weights:
        init = _load_weights(Path(args.load_weights))
        laws = res.with_laws(args.controller, args.kinematic)
        shape = laws.network_shape()
        if shape is None:
            raise UsageError(f"--load-weights needs the rbf torque law, not "
                             f"{laws.controller.torque!r}")
        weights_file.check_fits(init, shape, source=args.load_weights, force=args.force)
    r = run_scenario(res, torque=args.controller, kinematic=args.kinematic, initial_weights=init,
                     force_weights=args.force)
    out = Path(args.out) if args.out else Path("out") / res.scenario.name / run_label(r.summary)
    path = r.write(out, args.format)
    Console().print(scenario_table(r.summary))
    print(f"time series: {path}\nsummary: {out / 'summary.json'}")
    if args.save_weights:
        weights_file.save(Path(args.save_weights), r.weights())
        print(f"weights: {args.save_weights}")
    if args.plot:
        write_overview(r, out)
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    from firmware_py.cli.report import check_plot
    from firmware_py.paper.experiments import run_paper

    if not args.no_plot:
        check_plot()
    run_paper(Path(args.out), plot=not args.no_plot)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rbfbot", description=__doc__)
    p.add_argument("--version", action="version", version=f"rbfbot {__version__}")
    p.add_argument("--log-level", default=None, choices=LEVELS, type=str.lower,
                   help="debug, info, warning or error (default: warning; info for run)")
    p.add_argument("--config-dir", metavar="DIR", default=None,
                   help="search DIR (bus/, controller/, daemon/, robot/, scenario/) for config "
                        "names before the shipped files (default: $RBFBOT_CONFIG_DIR)")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scenario", help="run one scenario in-process (deterministic)")
    s.add_argument("name", help="scenario name (config/scenario/NAME.yaml) or a YAML path")
    s.add_argument("--controller", choices=sorted(law_names.TORQUE), default=None,
                   help="torque law (default: the scenario's): "
                        + law_names.help_list(law_names.TORQUE))
    s.add_argument("--kinematic", choices=sorted(law_names.KINEMATIC), default=None,
                   help="kinematic law (default: the scenario's): "
                        + law_names.help_list(law_names.KINEMATIC))
    s.add_argument("--out", default=None,
                   help="output folder (default out/SCENARIO/KINEMATIC-TORQUE)")
    s.add_argument("--format", choices=("csv", "parquet"), default="csv",
                   help="time-series format (parquet needs the parquet extra)")
    s.add_argument("--plot", action="store_true", help="write overview.png (needs matplotlib)")
    s.add_argument("--save-weights", default=None, help="save the final RBF weights here")
    s.add_argument("--load-weights", default=None,
                   help="start from these RBF weights (must fit the network and the robot)")
    s.add_argument("--force", action="store_true",
                   help="--load-weights: accept weights learnt for another robot, RBF setting "
                        "or rate (the network's shape must still fit)")
    s.set_defaults(func=cmd_scenario)

    pp = sub.add_parser("paper", help="run every experiment of the paper, table + figures")
    pp.add_argument("--out", default="out/paper",
                    help="folder for summary.json and the figures (default out/paper)")
    pp.add_argument("--no-plot", action="store_true",
                    help="skip the figures (no matplotlib needed)")
    pp.set_defaults(func=cmd_paper)

    add_weights_subparser(sub)
    add_batch_subparser(sub)
    add_sweep_subparser(sub)
    add_sim_subparser(sub)
    add_sil_subparser(sub)
    add_daemon_subparsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    set_config_dir(args.config_dir)
    cmd = f"rbfbot {args.command}"
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"{cmd}: config error: {exc}", file=sys.stderr)
        return 2
    except (UsageError, WeightsError) as exc:
        print(f"{cmd}: {exc}", file=sys.stderr)
        return 2
    except HalError as exc:
        print(f"{cmd}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{cmd}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `rbfbot ... | head`: the reader left; say nothing more
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush is quiet
        return 141  # 128 + SIGPIPE, as a shell reports it


if __name__ == "__main__":
    sys.exit(main())
