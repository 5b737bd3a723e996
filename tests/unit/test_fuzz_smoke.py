"""Smoke tests of the atheris fuzz module (tools.fuzz.fuzz).

The long runs are ``python -m tools.fuzz.fuzz TARGET --seconds S`` by hand or
``make fuzz``; here one target runs a few hundred inputs when atheris is installed (the
``fuzz`` extra), and the targets and the CLI's paths that need no atheris always run.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from tools.fuzz import fuzz

HAVE_ATHERIS = importlib.util.find_spec("atheris") is not None


@pytest.mark.subprocess
@pytest.mark.timeout(120)
@pytest.mark.skipif(not HAVE_ATHERIS, reason="atheris not installed (pip install -e '.[fuzz]')")
@pytest.mark.parametrize("target", ["can", "ascii"])
def test_a_target_runs_a_few_hundred_inputs(tmp_path: Path, target: str) -> None:
    art = tmp_path / "artifacts"
    res = subprocess.run(
        [sys.executable, "-m", "tools.fuzz.fuzz", target, "--runs", "400",
         "--artifacts", str(art)],
        cwd=tmp_path, capture_output=True, text=True, timeout=100)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"fuzz {target}: 400 inputs" in res.stdout and "nothing found" in res.stdout
    assert not any(art.iterdir())  # no crash file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["artifacts"]  # nothing else left


@pytest.mark.parametrize("name", sorted(fuzz.TARGETS))
def test_every_target_takes_its_seeds_and_junk(name: str) -> None:
    one, _ = fuzz.TARGETS[name]
    for data in [*fuzz._SEEDS[name], b"", b"\x00", b"\xff" * 64, bytes(range(256)),
                 b"\x00" + b"9" * 5000, b"\x01y " + b"9" * 5000]:
        one(data)  # only the target's documented error may occur, and it is caught inside


def test_replay_needs_no_atheris(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "input"
    f.write_bytes(b"\x01c 0 0.5")
    assert fuzz.main(["ascii", "--replay", str(f)]) == 0
    assert "ok" in capsys.readouterr().out


def test_without_atheris_it_says_how_to_install(monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "atheris" else real(name, *a))
    assert fuzz.main(["can", "--runs", "10"]) == 2
    assert capsys.readouterr().err.strip() == "atheris not installed: pip install -e '.[fuzz]'"
