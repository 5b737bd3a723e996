"""The command line starts without the laws, the kernels, the plant or the daemon.

``rbfbot --version``, ``rbfbot ctl`` and ``rbfbot monitor`` are what a user types again and
again next to a running daemon; they import only what they run (the parser's modules and,
for ``ctl``, the daemon file's loader and the command socket). Checked by what a fresh
interpreter has imported, not by timing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(60)

#: Modules that cost seconds to import (numba, the compiled kernels) or that no client
#: command needs: none of them may be loaded by a client command.
HEAVY = ("numba", "numpy", "can", "serial", "scipy", "firmware_py.control.stack",
         "firmware_py.control.registry", "firmware_py.daemon.loop", "sim_target.main",
         "sim_target.physics.plant", "firmware_py.sim.runner")


def _loaded_after(code: str, tmp_path: Path) -> list[str]:
    """The HEAVY modules a fresh interpreter has loaded after running ``code``."""
    probe = (f"import sys, json\n{code}\n"
             f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))")
    env = {"PATH": "/usr/bin:/bin", "XDG_RUNTIME_DIR": str(tmp_path),
           "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    # the same numba cache as this process (the batch kernel compiled at the session's
    # start, tests/conftest.py): a cold one would compile it here, for a minute or two
    env.update({k: os.environ[k] for k in ("HOME", "NUMBA_CACHE_DIR", "XDG_CACHE_HOME")
                if k in os.environ})
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=50, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_building_the_parser_imports_nothing_heavy(tmp_path: Path) -> None:
    loaded = _loaded_after("from firmware_py.cli.main import build_parser\nbuild_parser()",
                           tmp_path)
    assert loaded == []


@pytest.mark.parametrize("argv", [
    ["ctl", "--socket", "{tmp}/none.sock", "status"],
    ["ctl", "--config", "sil", "status"],
    ["monitor", "--socket", "{tmp}/none.sock", "--once", "--timeout", "0.2"],
])
def test_client_commands_import_nothing_heavy(tmp_path: Path, argv: list[str]) -> None:
    """No daemon: each command fails with its message (status 1), having loaded none of
    the heavy modules."""
    args = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code = ("from firmware_py.cli.main import main\n"
            f"status = main({args!r})\n"
            "assert status == 1, status")
    assert _loaded_after(code, tmp_path) == []


def test_the_simulation_commands_still_get_their_modules(tmp_path: Path) -> None:
    """The other half: the handlers import what they run when they run."""
    code = ("from firmware_py.cli.main import build_parser\n"
            "a = build_parser().parse_args(['batch', 'lemniscate_short', '-n', '1', "
            "'--duration', '0.01'])\n"
            "assert a.func(a) == 0")
    loaded = _loaded_after(code, tmp_path)
    assert "firmware_py.sim.runner" in loaded and "numpy" in loaded


def test_batch_engine_choices_are_the_runners() -> None:
    from firmware_py.cli import batch as cli_batch
    from firmware_py.sim import batch

    assert cli_batch.ENGINES == batch.ENGINES
