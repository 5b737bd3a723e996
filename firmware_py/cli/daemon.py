"""Command-line entry points of the control daemon: ``run``, ``ctl`` and ``monitor``.

Wiring (in the main CLI)::

    sub = parser.add_subparsers(dest="command")
    add_daemon_subparsers(sub, drives_factory=...)   # each parser gets func=<handler>
    args = parser.parse_args()
    return args.func(args)

* ``run --config FILE``: run the daemon until SIGTERM/SIGINT (exit 0 after zero torque,
  IDLE and a final checkpoint; a second signal exits at once, status 1). A configuration
  error is printed on stderr, exit 2; drives that cannot be connected, exit 1.
* ``ctl goto X Y | follow NAME | follow --reference JSON | stop | status``: one request on
  the command socket; prints the reply; exit 0 when it succeeded, 1 otherwise.
* ``monitor [--once] [--json]``: see :mod:`firmware_py.daemon.monitor`.

``ctl`` and ``monitor`` find the sockets from ``--socket PATH``, else from ``--config FILE``,
else at the default paths. ``transport: inprocess`` runs the plant of the scenario inside
the daemon (SIL without a bus). CAN and serial drives come from
:func:`hal.factory.open_drives` unless a ``drives_factory``
(``factory(bus_config, resolved, daemon_config)``) is handed to
:func:`add_daemon_subparsers`. The daemon itself is :mod:`firmware_py.cli.daemon_run`,
imported when ``run`` is called: ``ctl`` and ``monitor`` start without it.

Also runnable as ``python -m firmware_py.cli.daemon ...``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from firmware_py.core.config import ConfigError
from firmware_py.core.logs import LEVELS, setup_logging
from hal.errors import HalError

if TYPE_CHECKING:
    from firmware_py.cli.daemon_run import DrivesFactory

__all__ = ["add_daemon_subparsers", "main"]


# --------------------------------------------------------------------------- handlers


def _socket_from(args: argparse.Namespace, kind: str) -> Path:
    if getattr(args, "socket", None):
        return Path(args.socket)
    from firmware_py.daemon.daemon_config import DaemonConfig, load_daemon_config

    cfg = load_daemon_config(args.config) if getattr(args, "config", None) else DaemonConfig(
        transport="inprocess")
    return cfg.command_socket_path() if kind == "command" else cfg.telemetry_socket_path()


def _config_error(exc: ConfigError, command: str = "run") -> int:
    print(f"rbfbot {command}: config error: {exc}", file=sys.stderr)
    return 2


def cmd_run(args: argparse.Namespace) -> int:
    """Handler of ``run``."""
    from firmware_py.cli.daemon_run import run_daemon
    from firmware_py.daemon.daemon_config import load_daemon_config

    setup_logging(getattr(args, "log_level", None), "info", ("rbfbot",))
    factory = getattr(args, "drives_factory", None)
    try:
        cfg = load_daemon_config(args.config)
        return run_daemon(cfg, factory, source=str(args.config))
    except ConfigError as exc:
        return _config_error(exc)
    except (OSError, HalError) as exc:  # sockets in use, transport cannot be opened
        print(f"rbfbot run: {exc}", file=sys.stderr)
        return 1


def cmd_ctl(args: argparse.Namespace) -> int:
    """Handler of ``ctl``."""
    try:
        path = _socket_from(args, "command")
    except ConfigError as exc:
        return _config_error(exc, "ctl")
    from firmware_py.daemon.command_socket import send_request

    request: dict[str, Any]
    if args.ctl_command == "goto":
        request = {"cmd": "goto", "x": args.x, "y": args.y}
    elif args.ctl_command == "follow":
        if (args.name is None) == (args.reference is None):
            print("rbfbot ctl follow: give a scenario NAME or --reference JSON", file=sys.stderr)
            return 2
        request = {"cmd": "follow"}
        if args.name is not None:
            request["scenario"] = args.name
        else:
            try:
                request["reference"] = json.loads(args.reference)
            except ValueError as exc:
                print(f"rbfbot ctl follow: --reference is not JSON: {exc}", file=sys.stderr)
                return 2
    elif args.ctl_command == "rearm":
        request = {"cmd": "rearm"}
        if args.pose is not None:
            request["pose"] = list(args.pose)
    else:
        request = {"cmd": args.ctl_command}
    try:
        reply = send_request(path, request, args.timeout)
    except (OSError, ValueError) as exc:
        print(f"rbfbot ctl: no daemon at {path}: {exc}. Is it running (rbfbot run --config "
              "FILE)? Give the same --config here, or --socket PATH.", file=sys.stderr)
        return 1
    if not reply.get("ok"):
        state = reply.get("state")
        print(f"rbfbot ctl {args.ctl_command}: {reply.get('error', 'request failed')}"
              + (f" (daemon state {state})" if state else ""), file=sys.stderr)
        return 1
    print(json.dumps(reply, indent=2))
    return 0


def cmd_monitor(args: argparse.Namespace) -> int:
    """Handler of ``monitor``."""
    try:
        path = _socket_from(args, "telemetry")
    except ConfigError as exc:
        return _config_error(exc, "monitor")
    from firmware_py.daemon.monitor import run_monitor

    return run_monitor(path, once=args.once, as_json=args.json, timeout_s=args.timeout)


# --------------------------------------------------------------------------- parsers


def _ctl_options(parser: argparse.ArgumentParser, default: Any) -> None:
    """``--socket``, ``--config``, ``--timeout``; ``default=SUPPRESS`` on the subcommands
    so that an option given before the subcommand is not overwritten."""
    parser.add_argument("--socket", metavar="PATH", default=default,
                        help="command socket path")
    parser.add_argument("--config", metavar="FILE", default=default,
                        help="daemon file giving the socket path")
    parser.add_argument("--timeout", type=float, default=5.0 if default is None else default,
                        help="reply timeout, s (default 5; a rearm waits for the drives)")


def add_daemon_subparsers(subparsers: Any, drives_factory: DrivesFactory | None = None
                          ) -> dict[str, argparse.ArgumentParser]:
    """Register ``run``, ``ctl`` and ``monitor`` on an argparse subparsers object; each
    parser gets ``func`` (its handler, returning the exit status). Returns the parsers."""
    run = subparsers.add_parser("run", help="run the control daemon",
                                description="Run the control daemon until SIGTERM/SIGINT.")
    run.add_argument("--config", required=True, metavar="FILE",
                     help="daemon file (path, or a name in config/daemon)")
    run.add_argument("--log-level", default=argparse.SUPPRESS,
                     choices=LEVELS, type=str.lower,
                     help="log level of the daemon (default info)")
    run.set_defaults(func=cmd_run, drives_factory=drives_factory)

    ctl = subparsers.add_parser("ctl", help="send a command to the running daemon",
                                description="Send one request on the daemon's command socket.")
    _ctl_options(ctl, None)
    common = argparse.ArgumentParser(add_help=False)
    _ctl_options(common, argparse.SUPPRESS)
    sub = ctl.add_subparsers(dest="ctl_command", metavar="COMMAND", required=True)
    goto = sub.add_parser("goto", parents=[common], help="drive to the point X Y (m) and hold")
    goto.add_argument("x", type=float, metavar="X", help="goal x, m (world frame)")
    goto.add_argument("y", type=float, metavar="Y", help="goal y, m (world frame)")
    follow = sub.add_parser("follow", parents=[common],
                            help="follow a scenario's reference (or --reference)")
    follow.add_argument("name", nargs="?", metavar="NAME", help="scenario name or path")
    follow.add_argument("--reference", metavar="JSON",
                        help='reference spec, e.g. \'{"kind": "circle", "amplitude_m": 1}\'')
    sub.add_parser("stop", parents=[common], help="stop moving and hold the current pose")
    rearm = sub.add_parser("rearm", parents=[common],
                           help="leave FAULT or SAFE_STOP and arm again, when the cause is gone")
    rearm.add_argument("--pose", nargs=3, type=float, metavar=("X", "Y", "THETA_DEG"),
                       help="restart the odometry at this pose (m, m, deg)")
    sub.add_parser("disarm", parents=[common],
                   help="zero torque and IDLE now (SAFE_STOP, without a fault)")
    sub.add_parser("status", parents=[common], help="print the current status snapshot")
    ctl.set_defaults(func=cmd_ctl)

    mon = subparsers.add_parser("monitor", help="live view of the daemon's telemetry",
                                description="Live view of the daemon's telemetry.")
    mon.add_argument("--once", action="store_true", help="print one snapshot and exit")
    mon.add_argument("--json", action="store_true", help="print snapshots as JSON")
    mon.add_argument("--socket", metavar="PATH", help="telemetry socket path")
    mon.add_argument("--config", metavar="FILE", help="daemon file giving the socket path")
    mon.add_argument("--timeout", type=float, default=3.0,
                     help="--once: wait this long for a daemon, s")
    mon.set_defaults(func=cmd_monitor)
    return {"run": run, "ctl": ctl, "monitor": mon}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m firmware_py.cli.daemon``."""
    parser = argparse.ArgumentParser(prog="rbfbot", description="rbfbot control daemon")
    add_daemon_subparsers(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
