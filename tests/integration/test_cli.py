"""The command line as a newcomer meets it: one error format, help on every option,
optional outputs checked before the run, output folders that do not collide."""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_py.cli.main import build_parser, main
from firmware_py.persistence import weights_file
from firmware_py.sim.runner import run_scenario
from firmware_py.sim.scenario import load_sim_scenario

SHORT = "lemniscate_short"


def _short(tmp_path: Path, seconds: float = 1.0) -> Path:
    """A copy of lemniscate_short that runs ``seconds``."""
    src = load_sim_scenario(SHORT).source
    text = Path(src).read_text().replace("duration_s: 20", f"duration_s: {seconds:g}")
    text = text.replace("settle_s: 10", "settle_s: 0").replace("vel_settle_s: 10",
                                                                  "vel_settle_s: 0")
    text = text.replace("windows_s: [[0, 10], [10, 20]]", "windows_s: []")
    p = tmp_path / "short.yaml"
    p.write_text(text)
    return p


def _walk(parser: argparse.ArgumentParser, path: str = "rbfbot"):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, f"{path} {name}")


def test_every_option_has_help_text() -> None:
    missing = []
    for where, parser in _walk(build_parser()):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction | argparse._HelpAction):
                continue
            if not action.help or action.help == argparse.SUPPRESS and action.option_strings:
                missing.append(f"{where} {'/'.join(action.option_strings) or action.dest}")
    assert not missing, missing


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.startswith("rbfbot ")


def test_log_level_in_any_case(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = _short(tmp_path, 0.2)
    assert main(["--log-level", "DEBUG", "scenario", str(scen), "--out", str(tmp_path / "o")]) == 0


@pytest.mark.skipif(importlib.util.find_spec("pyarrow") is not None,
                    reason="pyarrow is installed here")
def test_parquet_without_pyarrow_fails_before_the_run(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    assert main(["scenario", SHORT, "--format", "parquet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["rbfbot scenario: --format parquet needs pyarrow, which is not installed: "
                   "pip install 'rbfbot[parquet]'"]
    assert not out.exists()  # nothing ran


def test_output_folders_name_the_laws(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    scen = _short(tmp_path, 0.2)
    for kin in ("kanayama", "positioning_pd"):
        assert main(["scenario", str(scen), "--kinematic", kin, "--controller", "pd"]) == 0
    assert sorted(p.name for p in (tmp_path / "out" / SHORT).iterdir()) == [
        "kanayama-pd", "positioning_pd-pd"]


def test_config_error_is_one_line_with_exit_2(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nduration_s: -1\nreference: {kind: setpoint}\n")
    assert main(["scenario", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"rbfbot scenario: config error: {bad}: "
                                               "duration_s: ")


def test_load_weights_refusals_are_clean(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    scen = _short(tmp_path, 0.2)
    assert main(["scenario", str(scen), "--load-weights", str(tmp_path / "none.json")]) == 2
    assert "cannot read" in capsys.readouterr().err
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text("{not json")
    assert main(["scenario", str(scen), "--load-weights", str(corrupt)]) == 2
    assert capsys.readouterr().err.startswith("rbfbot scenario: ")
    # learnt for another robot (a payload) -> refused unless --force
    res = load_sim_scenario("payload")
    other = tmp_path / "other.json"
    weights_file.save(other, run_scenario(res.with_rate(200.0)).weights())
    assert main(["scenario", str(scen), "--load-weights", str(other),
                 "--out", str(tmp_path / "o1")]) == 2
    assert "fingerprint" in capsys.readouterr().err
    assert main(["scenario", str(scen), "--load-weights", str(other), "--force",
                 "--out", str(tmp_path / "o2")]) == 0
    summary = json.loads((tmp_path / "o2" / "summary.json").read_text())
    assert summary["warm_start"] is True


def test_ctl_without_a_daemon_says_what_to_do(short_dir: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "firmware_py.cli.main", "ctl", "--socket",
                           str(short_dir / "none.sock"), "status"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no daemon at" in lines[0] and "rbfbot run" in lines[0]


def test_a_closed_pipe_ends_the_command_quietly(tmp_path: Path) -> None:
    """`rbfbot ... | head`: the reader goes away; the command stops with no traceback
    (141 = 128 + SIGPIPE from our own prints; rich's console exits 1 on its own)."""
    scen = _short(tmp_path, 0.2)
    proc = subprocess.Popen([sys.executable, "-m", "firmware_py.cli.main", "scenario",
                             str(scen), "--out", str(tmp_path / "o")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # nobody reads what it prints
    err = proc.stderr.read().decode()
    assert proc.wait(60) in (1, 141), err
    assert "Traceback" not in err and "BrokenPipeError" not in err, err


def test_ctl_into_a_closed_pipe_exits_141_quietly(short_dir: Path) -> None:
    """`rbfbot ctl status | head -c 100`: our own print meets a closed pipe (a stand-in
    daemon socket answers with a large status)."""
    import socket
    import threading

    path = short_dir / "c.sock"
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(str(path))
    srv.listen(1)

    def answer() -> None:
        conn, _ = srv.accept()
        with conn:
            conn.recv(4096)
            conn.sendall((json.dumps({"ok": True, "status": {"pad": "x" * 400_000}})
                          + "\n").encode())

    th = threading.Thread(target=answer, daemon=True)
    th.start()
    try:
        proc = subprocess.Popen([sys.executable, "-m", "firmware_py.cli.main", "ctl",
                                 "--socket", str(path), "status"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE)
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.read(100)
        proc.stdout.close()
        err = proc.stderr.read().decode()
        assert proc.wait(60) == 141, err
        assert err == "", err
    finally:
        th.join(10.0)
        srv.close()


def test_docs_list_every_option() -> None:
    from firmware_py.cli.options_doc import markdown

    options = (Path(__file__).resolve().parents[2] / "docs" / "options.md").read_text()
    assert options == markdown(), \
        "regenerate: python -m firmware_py.cli.options_doc > docs/options.md"
