"""``rbfbot weights show|verify|reset --dir PATH``: inspect and manage weight checkpoints.

Wiring (in the main CLI)::

    sub = parser.add_subparsers(dest="command")
    add_weights_subparser(sub)          # sets func=run_weights on the "weights" parser
    ...
    args = parser.parse_args()
    return args.func(args)              # or: run_weights(args)

``--dir`` is a checkpoint folder; ``show`` and ``verify`` also accept a single weights file.
With ``--config DAEMON_FILE`` (which also gives the folder, ``weights_dir``) or
``--scenario NAME``, each generation must also fit that controller's network and robot
(:func:`~firmware_py.persistence.weights_file.check_fits`, the policy of the daemon's warm
start); without, only integrity is checked. ``verify`` and ``show`` also judge the health
each generation records (:mod:`firmware_py.persistence.health`; the daemon file's
``checkpoint_health`` with ``--config``) and say why a generation is refused.
Exit status: 0 success; 1 ``verify`` found the newest generation (or the file) invalid, or
there is no generation at all; 2 the path does not exist or ``reset`` was given a file.
"""

from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

if TYPE_CHECKING:  # imported where used: building the parser needs none of them (numpy)
    from firmware_py.persistence.checkpoint_store import GenerationInfo
    from firmware_py.persistence.health import HealthPolicy
    from firmware_py.persistence.weights_file import NetworkShape, RbfWeights

__all__ = ["add_weights_subparser", "run_weights", "format_time"]

FINGERPRINT_PREFIX = 10


def add_weights_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``weights {show,verify,reset} --dir PATH`` on an argparse subparsers object.

    The ``weights`` parser gets ``func=run_weights`` as a default; the subcommand is stored
    in ``args.weights_command`` and the path in ``args.dir``. Returns the ``weights`` parser.
    """
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "weights",
        help="inspect, verify or reset stored RBF weight checkpoints",
        description="Inspect, verify or reset the RBF weight checkpoints of a store folder.",
    )
    commands = parser.add_subparsers(dest="weights_command", metavar="COMMAND", required=True)
    specs = {
        "show": (
            "table of the generations in a folder (or one file)",
            "checkpoint folder, or a single weights file",
        ),
        "verify": (
            "check every file; exit 0 when the newest generation is valid, 1 otherwise",
            "checkpoint folder, or a single weights file",
        ),
        "reset": (
            "archive all generations into DIR/archive/<timestamp>/ so the next start is cold",
            "checkpoint folder",
        ),
    }
    for name, (help_text, dir_help) in specs.items():
        cmd = commands.add_parser(name, help=help_text, description=help_text)
        cmd.add_argument("--dir", type=Path, metavar="DIR",
                         help=dir_help + " (default: weights_dir of --config)")
        if name != "reset":
            cmd.add_argument("--config", metavar="FILE",
                             help="daemon file: check the fit to its network and robot at its "
                                  "rate")
            cmd.add_argument("--scenario", metavar="NAME",
                             help="check the fit to this scenario's network and robot")
    parser.set_defaults(func=run_weights)
    return parser


def format_time(unix_s: float | None) -> str:
    """UTC time as ``YYYY-MM-DD HH:MM:SS`` (``-`` for None)."""
    if unix_s is None:
        return "-"
    try:
        return datetime.fromtimestamp(unix_s, UTC).strftime("%Y-%m-%d %H:%M:%S")
    except (OverflowError, OSError, ValueError):
        return f"{unix_s!r} (out of range)"


def _infos(path: Path, shape: NetworkShape | None = None,
           health: HealthPolicy | None = None) -> list[GenerationInfo]:
    from firmware_py.persistence.checkpoint_store import CheckpointStore, inspect_file

    if path.is_dir():
        return CheckpointStore(path).verify(shape, health)
    return [inspect_file(path, shape, health)]


def _shape_and_dir(args: argparse.Namespace
                   ) -> tuple[NetworkShape | None, Path | None, HealthPolicy]:
    """The network to fit (from ``--config`` or ``--scenario``), the folder, and the
    health policy (the daemon file's ``checkpoint_health``, else the default)."""
    from firmware_py.persistence.health import HealthPolicy
    from firmware_py.scenario.spec import load_scenario

    folder = Path(args.dir) if getattr(args, "dir", None) else None
    config = getattr(args, "config", None)
    scenario = getattr(args, "scenario", None)
    if config:
        from firmware_py.daemon.daemon_config import load_daemon_config
        from firmware_py.daemon.loop import resolve_for_daemon

        cfg = load_daemon_config(config)
        shape = resolve_for_daemon(cfg).network_shape()
        return shape, folder or cfg.weights_path(), cfg.checkpoint_health
    if scenario:
        return load_scenario(scenario).network_shape(), folder, HealthPolicy()
    return None, folder, HealthPolicy()


def _rho_text(w: RbfWeights | None) -> str:
    from firmware_py.persistence.weights_file import gain_estimate_of

    rho = None if w is None else gain_estimate_of(w)
    return "-" if rho is None else f"{rho[0]:.2f}/{rho[1]:.2f}"


def _show(path: Path, console: Console, shape: NetworkShape | None = None,
          health: HealthPolicy | None = None) -> int:
    infos = _infos(path, shape, health)
    table = Table(
        title=f"RBF weights in {path}",
        title_justify="left",
        caption="shape: units,inputs->outputs; |W|_F: Frobenius norm of the weights; "
                "rho: the input-gain estimate rho_hat (v/w) learnt with them",
        caption_justify="left",
        box=box.SIMPLE_HEAD,
        show_edge=False,
        padding=(0, 1),
        collapse_padding=True,
        pad_edge=False,
    )
    table.add_column("gen", justify="right", no_wrap=True)
    table.add_column("saved (UTC)", no_wrap=True)
    table.add_column("updates", justify="right", no_wrap=True)
    table.add_column("|W|_F", justify="right", no_wrap=True)
    table.add_column("rho", justify="right", no_wrap=True)
    table.add_column("shape", no_wrap=True)
    table.add_column("fingerprint", no_wrap=True)
    table.add_column("valid", no_wrap=True)
    problems: list[GenerationInfo] = []
    for info in infos:
        w = info.weights
        if info.valid:
            verdict = Text("yes", style="green")
        else:
            verdict = Text(f"no ({info.code or 'invalid'})", style="bold red")
            problems.append(info)
        table.add_row(
            Text(str(info.generation) if info.generation >= 0 else "-"),
            Text(format_time(info.saved_unix_s)),
            Text("-" if info.update_count is None else str(info.update_count)),
            Text("-" if w is None else f"{w.frobenius_norm:.4g}"),
            Text(_rho_text(w)),
            Text("-" if w is None else f"{w.n_units},{w.n_inputs}->{w.n_outputs}"),
            Text("-" if w is None else w.fingerprint[:FINGERPRINT_PREFIX]),
            verdict,
        )
    if not infos:
        console.print(Text(f"no generations in {path}", style="yellow"))
    else:
        console.print(table)
    for info in problems:
        console.print(Text(f"{info.path.name}: {info.reason}", style="red"))
    if path.is_dir():
        from firmware_py.persistence.checkpoint_store import CheckpointStore

        store = CheckpointStore(path)
        notes = []
        for folder in (store.rejected_dir, store.archive_dir):
            if folder.is_dir():
                notes.append(f"{folder}: {sum(1 for _ in folder.iterdir())} entries")
        temps = store.temp_files()
        if temps:
            notes.append(f"{len(temps)} leftover *.tmp file(s) from an interrupted save")
        for note in notes:
            console.print(Text(note, style="dim"))
    return 0


def _verify(path: Path, console: Console, shape: NetworkShape | None = None,
            health: HealthPolicy | None = None) -> int:
    infos = _infos(path, shape, health)
    if not infos:
        console.print(Text(f"FAIL: no generations in {path}", style="bold red"))
        return 1
    for info in infos:
        if info.valid:
            line = Text("OK   ", style="green")
            line.append(f"{info.path.name} (update_count={info.update_count})")
        else:
            line = Text("BAD  ", style="bold red")
            line.append(f"{info.path.name}: {info.reason}")
        console.print(line)
    newest = infos[-1]
    if newest.valid:
        console.print(Text(f"newest {newest.path.name} is valid", style="green"))
        return 0
    console.print(Text(f"FAIL: newest {newest.path.name} is not valid", style="bold red"))
    return 1


def _reset(path: Path, console: Console) -> int:
    if not path.is_dir():
        console.print(Text(f"error: {path} is not a checkpoint folder", style="bold red"))
        return 2
    from firmware_py.persistence.checkpoint_store import CheckpointStore

    dest = CheckpointStore(path).reset()
    if dest is None:
        console.print(Text(f"nothing to archive in {path}; the next start is cold"))
    else:
        console.print(Text(f"archived all generations to {dest}; the next start is cold"))
    return 0


def run_weights(args: argparse.Namespace, console: Console | None = None) -> int:
    """Run ``weights show|verify|reset`` for parsed ``args``; return the exit status."""
    out = console if console is not None else Console()
    command = getattr(args, "weights_command", None)
    shape, path, health = _shape_and_dir(args)
    if path is None:
        out.print(Text("error: give --dir (or --config with a weights_dir)", style="bold red"))
        return 2
    if not path.exists():
        out.print(Text(f"error: {path} does not exist", style="bold red"))
        return 2
    if command == "show":
        return _show(path, out, shape, health)
    if command == "verify":
        return _verify(path, out, shape, health)
    if command == "reset":
        return _reset(path, out)
    out.print(Text(f"error: unknown weights command {command!r}", style="bold red"))
    return 2
