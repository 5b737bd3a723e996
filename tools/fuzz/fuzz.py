"""Coverage-guided fuzzing (atheris, libFuzzer) of everything that parses outside input.

Run: ``python -m tools.fuzz.fuzz TARGET [--runs N | --seconds S]
[--corpus DIR] [--artifacts DIR] [--seed K]``, or ``--replay FILE...`` to run saved inputs
(a crash file) through a target without atheris.

Targets, and the one documented error each may raise (anything else escaping, or a
failed consistency check, is a finding: libFuzzer stops and writes the input to
``--artifacts``):

=========  ==========================================================  ===================
target     what it feeds                                                may raise
=========  ==========================================================  ===================
can        ``hal.odrive.can_codec.decode`` (both firmware lines, any   ``FrameError``
           id, RTR, any length); a decoded message must encode to a
           frame that decodes to it again
ascii      ``LineReader`` (with ``parse_command``) on raw bytes,        ``LineError``
           ``parse_command`` on any text, the reply parsers; a parsed
           command must format to a line that parses to it again
config     ``read_yaml`` (the strict YAML loader) and ``build`` of a   ``ConfigError``
           scenario and a daemon file
command    ``firmware_py.daemon.command_socket.parse_request``          ``RequestError``
weights    ``firmware_py.persistence.weights_file.loads``               ``WeightsError``
=========  ==========================================================  ===================

atheris is an optional extra (``pip install -e '.[fuzz]'``); without it this prints how to
install it and exits 2. Exit status: 0 nothing found, 1 a finding (libFuzzer's own status
for a crash is passed on), 2 usage / atheris missing.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

__all__ = ["TARGETS", "main"]

INSTALL_HINT = "atheris not installed: pip install -e '.[fuzz]'"

# --------------------------------------------------------------------------- targets
# Each takes the fuzzer's bytes; it returns normally or raises the documented error
# (caught here) and nothing else. Imports are inside, so that atheris can instrument them.


def _can(data: bytes) -> None:
    from hal.odrive import can_codec as c

    if len(data) < 3:
        return
    fw = c.FW_LINES[data[0] & 1]
    rtr = bool(data[0] & 2)
    if data[0] & 4:  # now and then an id outside 11 bits
        arb = int.from_bytes(data[1:5], "little", signed=bool(data[0] & 8))
        payload = data[5:]
    else:
        arb = int.from_bytes(data[1:3], "little") & 0x7FF
        payload = data[3:]
    try:
        node, msg = c.decode(arb, payload, rtr, fw)
    except c.FrameError:
        return
    if isinstance(msg, c.Sync | c.Request):
        return
    assert 0 <= node <= c.MAX_NODE_ID, (node, msg)
    for f in fields(msg):
        v = getattr(msg, f.name)
        assert not isinstance(v, float) or math.isfinite(v), msg
    arb2, data2 = c.encode(node, msg, fw)
    assert arb2 == arb and c.decode(arb2, data2, False, fw) == (node, msg), (arb, payload)


def _ascii(data: bytes) -> None:
    from hal.odrive import ascii_codec as a

    if not data:
        return
    mode, rest = data[0] % 3, data[1:]
    if mode == 0:
        reader = a.LineReader(require_checksum=bool(data[0] & 4), parse=a.parse_command)
        for line in reader.feed(rest):
            assert 0 < len(line.text) <= a.MAX_LINE and line.text.isascii(), line
            if line.error is None:
                _ascii_fixpoint(line.value)
        return
    text = rest.decode("utf-8", "surrogateescape")
    if mode == 1:
        try:
            cmd = a.parse_command(text)
        except a.LineError:
            return
        _ascii_fixpoint(cmd)
        return
    for parse in (a.parse_feedback_reply, a.parse_float_reply, a.parse_int_reply):
        try:
            parse(text)
        except a.LineError:
            pass


def _ascii_fixpoint(cmd: Any) -> None:
    from hal.odrive import ascii_codec as a

    text = a.format_command(cmd)
    assert a.format_command(a.parse_command(text)) == text, (cmd, text)


_TMP: list[Path] = []
_TMP_ENV = "RBFBOT_FUZZ_TMP"  # the parent's temporary folder (libFuzzer skips clean-up)


def _config(data: bytes) -> None:
    from firmware_py.core.config import ConfigError, build, read_yaml
    from firmware_py.daemon.daemon_config import DaemonConfig
    from firmware_py.scenario.spec import ScenarioConfig

    if not _TMP:
        folder = os.environ.get(_TMP_ENV)
        if folder is None:  # --replay: a folder of our own, removed at exit
            d = tempfile.TemporaryDirectory(prefix="rbf-fuzz-")
            _KEEP.append(d)
            folder = d.name
        _TMP.append(Path(folder) / "fuzz.yaml")
    path = _TMP[0]
    path.write_bytes(data)
    try:
        doc = read_yaml(path)
    except ConfigError:
        return
    for cls in (ScenarioConfig, DaemonConfig):
        try:
            build(cls, doc, str(path))
        except ConfigError:
            pass


_KEEP: list[tempfile.TemporaryDirectory[str]] = []


def _command(data: bytes) -> None:
    from firmware_py.daemon.command_socket import RequestError, parse_request

    try:
        parse_request(data)
    except RequestError:
        pass


def _weights(data: bytes) -> None:
    from firmware_py.persistence import weights_file

    try:
        weights_file.loads(data, source="<fuzz>")
    except weights_file.WeightsError:
        pass


TARGETS: dict[str, tuple[Callable[[bytes], None], tuple[str, ...]]] = {
    "can": (_can, ("hal",)),
    "ascii": (_ascii, ("hal",)),
    "config": (_config, ("firmware_py", "yaml")),
    "command": (_command, ("firmware_py",)),
    "weights": (_weights, ("firmware_py",)),
}
"""Target name -> (one input, the packages atheris instruments for coverage)."""

_SEEDS: dict[str, list[bytes]] = {
    "can": [b"\x00\x0e\x00\x00\x00\x80\x3f", b"\x01\x21\x00" + bytes(8), b"\x02\x09\x00",
            b"\x00\x80\x00\x01\x00\x00\x00"],
    "ascii": [b"\x00c 0 0.15*73\nf 1\r", b"\x01w axis0.requested_state 8", b"\x021.5 -2.0",
              b"\x00y 4294967295\n", b"\x01q 1 2.5 3 4"],
    "config": [b"name: x\nduration_s: 1\nreference: {kind: setpoint}\n",
               b"bus: can_remote\nrate_hz: 500\n", b"a: &a [1, 2]\nb: *a\n"],
    "command": [b'{"cmd": "goto", "x": 1, "y": 2}', b'{"cmd": "status"}',
                b'{"cmd": "follow", "scenario": "lemniscate"}'],
    "weights": [b"{}", b'{"format": "rbfbot-weights", "version": 1}'],
}


# --------------------------------------------------------------------------- main


def _replay(name: str, files: list[Path]) -> int:
    one, _ = TARGETS[name]
    for f in files:
        try:
            one(f.read_bytes())
        except Exception as exc:  # a finding: say which input and what
            print(f"fuzz {name}: {f}: {type(exc).__name__}: {str(exc)[:200]}", file=sys.stderr)
            return 1
        print(f"fuzz {name}: {f}: ok")
    return 0


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m tools.fuzz.fuzz",
                                description="Fuzz a parser with atheris (libFuzzer).")
    p.add_argument("target", choices=sorted(TARGETS), help="what to fuzz")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--runs", type=int, default=None, help="stop after N inputs")
    g.add_argument("--seconds", type=int, default=None,
                   help="stop after S seconds (default 60 when --runs is not given)")
    p.add_argument("--corpus", type=Path, default=None,
                   help="corpus folder: read, and new interesting inputs added (default: "
                        "a temporary one, removed at the end)")
    p.add_argument("--artifacts", type=Path, default=None,
                   help="folder for a crashing input (default: the current folder)")
    p.add_argument("--seed", type=int, default=1, help="libFuzzer's -seed (default 1)")
    p.add_argument("--max-len", type=int, default=4096, help="longest input [bytes]")
    p.add_argument("--replay", type=Path, nargs="+", default=None, metavar="FILE",
                   help="run these inputs once (no atheris needed)")
    p.add_argument("--libfuzzer", default=None, help=argparse.SUPPRESS)  # the child's flags
    return p.parse_args(argv)


def _child(args: argparse.Namespace) -> int:
    """In the child: instrument the target's packages, hand over to libFuzzer (which ends
    the process)."""
    import atheris  # type: ignore[import-not-found]

    one, packages = TARGETS[args.target]
    with atheris.instrument_imports(include=list(packages)):
        one(b"")  # imports the target's modules, instrumented
    atheris.Setup([sys.argv[0], *args.libfuzzer.split("\x1f")], one)
    atheris.Fuzz()
    return 0  # pragma: no cover - atheris.Fuzz does not return


_DONE_RE = re.compile(r"^Done (\d+) runs in (\d+) second")
_EXEC_RE = re.compile(r"^stat::number_of_executed_units:\s*(\d+)")


def main(argv: list[str] | None = None) -> int:
    args = _parse_args(argv)
    if args.replay:
        return _replay(args.target, args.replay)
    if importlib.util.find_spec("atheris") is None:
        print(INSTALL_HINT, file=sys.stderr)
        return 2
    if args.libfuzzer is not None:
        return _child(args)
    # libFuzzer ends its process with exit(), past Python's clean-up: it runs in a child,
    # and this process owns (and removes) the temporary corpus. (Imported here: the child
    # must import the project's modules only under atheris' instrumentation.)
    from firmware_py.core.processes import die_with_parent

    with tempfile.TemporaryDirectory(prefix="rbf-fuzz-corpus-") as tmp:
        corpus = args.corpus or Path(tmp)
        corpus.mkdir(parents=True, exist_ok=True)
        for i, seed in enumerate(_SEEDS[args.target]):
            (corpus / f"seed-{i}").write_bytes(seed)
        flags = [f"-seed={args.seed}", f"-max_len={args.max_len}", "-print_final_stats=1"]
        if args.runs is not None:
            flags.append(f"-runs={args.runs}")
        else:
            flags.append(f"-max_total_time={args.seconds or 60}")
        if args.artifacts is not None:
            args.artifacts.mkdir(parents=True, exist_ok=True)
            flags.append(f"-artifact_prefix={args.artifacts.resolve()}{os.sep}")
        flags.append(str(corpus))
        cmd = [sys.executable, "-m", "tools.fuzz.fuzz", args.target,
               "--libfuzzer=" + "\x1f".join(flags)]
        runs, seconds = 0, 0
        env = {**os.environ, _TMP_ENV: tmp}
        with subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, errors="replace",
                              env=env, preexec_fn=die_with_parent()) as proc:
            assert proc.stderr is not None
            try:
                for line in proc.stderr:
                    sys.stderr.write(line)
                    if m := _DONE_RE.match(line):
                        runs, seconds = int(m[1]), int(m[2])
                    elif m := _EXEC_RE.match(line):
                        runs = int(m[1])
            except KeyboardInterrupt:
                proc.terminate()
            rc = proc.wait()
        entries = sum(1 for _ in corpus.iterdir())
    verdict = "nothing found" if rc == 0 else f"FINDING (libFuzzer exit {rc})"
    print(f"fuzz {args.target}: {runs} inputs in {seconds} s, corpus {entries}: {verdict}")
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
