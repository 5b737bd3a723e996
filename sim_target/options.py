"""The options of ``rbfbot sim`` / ``python -m sim_target.main``, apart from the target.

Building the command line's parser imports this module only; the target itself
(:mod:`sim_target.main`: python-can, the front-ends, the plant and its compiled kernel) is
imported when the command runs.
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["DEFAULT_BUS_CONFIGS", "DESCRIPTION", "add_sim_arguments", "add_sim_subparser"]

DESCRIPTION = "``rbfbot sim``: run the SIL target (two emulated ODrives on the simulated plant)."

DEFAULT_BUS_CONFIGS = {"can": "can_remote", "serial": "serial_pty"}
"""Bus file (config/bus/<name>.yaml) used per transport when ``--bus-config`` is not given."""

_LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


def add_sim_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``rbfbot sim`` to ``parser``."""
    parser.add_argument(
        "--bus", choices=("can", "serial"), default=None,
        help="transport (default: the bus file's, else can)")
    parser.add_argument(
        "--bus-config", metavar="NAME|PATH", default=None,
        help="bus file: a name in config/bus/ or a path (default: can_remote for CAN, "
             "serial_pty for serial)")
    parser.add_argument(
        "--scenario", metavar="NAME|PATH", default="lemniscate",
        help="scenario: plant start pose, events, encoder and control rate "
             "(default: lemniscate)")
    parser.add_argument(
        "--rate-hz", metavar="HZ", type=float, default=None,
        help="control rate: the plant advances 1/HZ s per SYNC (lockstep) or per deadline; "
             "must equal the controller's rate (default: the scenario's control_rate_hz)")
    parser.add_argument(
        "--channel", metavar="URL", default=None,
        help="override the python-can channel of the bus file, e.g. ws://127.0.0.1:PORT/")
    parser.add_argument(
        "--start-bus-server", action="store_true",
        help="CAN over python-can-remote: also host the bus (a python-can-remote server on "
             "127.0.0.1 at the port of the channel, stopped on exit), so that a daemon and a "
             "monitor can join it")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--realtime", action="store_true",
        help="advance on the wall clock, ignoring SYNC / 'y' (default: the bus file's "
             "lockstep; without --bus-config real time until the first SYNC / 'y')")
    mode.add_argument(
        "--lockstep", action="store_true",
        help="advance one period per SYNC / 'y' line only, from the start")
    parser.add_argument(
        "--odrive-fw", choices=("0.5", "0.6"), default=None,
        help="ODrive firmware line to emulate (default: the bus file's odrive_fw, else 0.6)")
    parser.add_argument(
        "--pty-file", metavar="PATH", default=None,
        help="serial: also write the pty slave path to this file (atomically)")
    parser.add_argument(
        "--fault", metavar="SPEC", action="append", default=[],
        help="inject a fault at a simulated time, KIND:AXIS[:BITS][@SECONDS] with KIND "
             "drive_error|heartbeat_stop|feedback_freeze|feedback_stop and AXIS right|left, "
             "e.g. drive_error:right@5.0 (repeatable; heartbeat_stop is CAN only)")
    parser.add_argument(
        "--max-seconds", metavar="S", type=float, default=None,
        help="exit after S seconds of simulated time (default: run until SIGTERM/SIGINT)")
    parser.add_argument(
        "--log-level", choices=_LOG_LEVELS, default="INFO", type=str.upper,
        help="logging level on stderr (default: INFO)")


def add_sim_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``sim`` subcommand on an ``argparse`` subparsers object.

    Sets ``func`` to :func:`sim_target.main.run_sim` (imported when the command runs) as
    the parser default; returns the new parser.
    """
    parser = subparsers.add_parser(
        "sim", help="run the SIL target (emulated ODrives on the simulated plant)",
        description=DESCRIPTION)
    add_sim_arguments(parser)
    parser.set_defaults(func=_run_sim)
    return parser


def _run_sim(args: argparse.Namespace) -> int:
    from sim_target.main import run_sim

    return run_sim(args)
