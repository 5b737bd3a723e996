"""The package works outside the checkout: build the wheel, install it (not editable) into
a fresh virtualenv, and run ``rbfbot`` from another folder.

Third-party dependencies come from this interpreter's environment through a path entry in
the new venv (nothing is downloaded); the project itself comes only from the wheel, which
the test checks by where ``firmware_py`` is imported from.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SKIP = shutil.ignore_patterns(".git", ".venv", "out", "build", "*.egg-info", "__pycache__",
                              ".pytest_cache", ".ruff_cache")

pytestmark = [pytest.mark.subprocess, pytest.mark.slow, pytest.mark.timeout(300)]


def run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None,
        check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=240)
    if check and proc.returncode != 0:
        raise AssertionError(f"{cmd} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(venv bin folder, a working folder outside the checkout)."""
    root = tmp_path_factory.mktemp("install")
    src = root / "src"
    shutil.copytree(REPO, src, symlinks=True, ignore=SKIP)
    wheels = root / "wheels"
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(wheels), str(src)], cwd=root)
    (wheel,) = wheels.glob("rbfbot-*.whl")
    venv = root / "venv"
    run([sys.executable, "-m", "venv", str(venv)], cwd=root)
    bin_dir = venv / "bin"
    site = Path(run([str(bin_dir / "python"), "-c", "import sysconfig; "
                     "print(sysconfig.get_paths()['purelib'])"], cwd=root).stdout.strip())
    (site / "zz_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run([str(bin_dir / "python"), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
         str(wheel)], cwd=root)
    work = root / "elsewhere"
    work.mkdir()
    return bin_dir, work


def env_without_checkout() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RBFBOT_CONFIG_DIR")}
    return env


def test_the_wheel_is_what_runs(installed: tuple[Path, Path]) -> None:
    bin_dir, work = installed
    out = run([str(bin_dir / "python"), "-c", "import firmware_py, hal, sim_target, json; "
               "print(json.dumps([firmware_py.__file__, hal.__file__, sim_target.__file__, "
               "firmware_py.__version__]))"], cwd=work, env=env_without_checkout()).stdout
    *files, version = json.loads(out)
    for f in files:
        assert str(REPO) not in f and str(bin_dir.parent) in f
    assert version == "0.1.0"


def test_scenario_and_help_from_another_folder(installed: tuple[Path, Path]) -> None:
    bin_dir, work = installed
    rbfbot = str(bin_dir / "rbfbot")
    proc = run([rbfbot, "scenario", "lemniscate_short", "--out", "o"], cwd=work,
               env=env_without_checkout())
    summary = json.loads((work / "o" / "summary.json").read_text())
    assert summary["scenario"] == "lemniscate_short"
    assert summary["rms_pos_err_after_settle_m"] < 0.005  # the control core's bar
    assert "RMS position error" in proc.stdout
    helptext = run([rbfbot, "paper", "--help"], cwd=work, env=env_without_checkout()).stdout
    assert "--out" in helptext
    assert run([rbfbot, "--version"], cwd=work).stdout.strip() == "rbfbot 0.1.0"


def test_shipped_config_files_and_an_override_folder(installed: tuple[Path, Path]) -> None:
    bin_dir, work = installed
    env = env_without_checkout()
    probe = ("from firmware_py.core.config import known_names, resolve; import json; "
             "print(json.dumps([known_names('scenario'), known_names('daemon'), "
             "known_names('bus'), str(resolve('robot', 'daemon'))]))")
    scenarios, daemons, buses, robot = json.loads(
        run([str(bin_dir / "python"), "-c", probe], cwd=work, env=env).stdout)
    assert {"lemniscate", "lemniscate_short", "payload"} <= set(scenarios)
    assert {"robot", "sil"} <= set(daemons) and "can_remote" in buses
    assert str(bin_dir.parent) in robot
    # The robot's daemon file resolves its scenario and bus by name, as under systemd.
    daemon = ("from firmware_py.daemon.daemon_config import load_daemon_config; "
              "from firmware_py.daemon.loop import resolve_for_daemon; "
              "from hal.bus_config import load_bus; c = load_daemon_config('robot'); "
              "print(resolve_for_daemon(c).scenario.name, load_bus(c.bus).can.channel)")
    assert run([str(bin_dir / "python"), "-c", daemon], cwd=work, env=env).stdout.split() == [
        "lemniscate", "can0"]
    # A robot's own folder is searched first, by option and by environment variable.
    own = work / "site-config" / "scenario"
    own.mkdir(parents=True)
    text = (REPO / "config" / "scenario" / "lemniscate_short.yaml").read_text()
    (own / "mine.yaml").write_text(
        text.replace("duration_s: 20", "duration_s: 2").replace("settle_s: 10", "settle_s: 1")
        .replace("windows_s: [[0, 10], [10, 20]]", "windows_s: []"))
    rbfbot = str(bin_dir / "rbfbot")
    run([rbfbot, "--config-dir", str(own.parent), "scenario", "mine", "--out", "m1"], cwd=work,
        env=env)
    assert json.loads((work / "m1" / "summary.json").read_text())["duration_s"] == 2
    run([rbfbot, "scenario", "mine", "--out", "m2"], cwd=work,
        env={**env, "RBFBOT_CONFIG_DIR": str(own.parent)})
    assert json.loads((work / "m2" / "summary.json").read_text())["duration_s"] == 2
    missing = run([rbfbot, "scenario", "mine"], cwd=work, env=env, check=False)
    assert missing.returncode == 2 and "no such scenario" in missing.stderr
