"""Fixtures shared by the test modules."""

from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

# hypothesis keeps caches in .hypothesis/ of the working folder: give it a folder of its own
# that goes with the session, so that no test leaves a file behind.
_HYPOTHESIS_DIR = tempfile.mkdtemp(prefix="rbf-hypothesis-")
os.environ["HYPOTHESIS_STORAGE_DIRECTORY"] = _HYPOTHESIS_DIR
atexit.register(shutil.rmtree, _HYPOTHESIS_DIR, True)


@pytest.fixture
def short_dir() -> Iterator[Path]:
    """A short folder under /tmp for Unix socket paths (sun_path holds 107 bytes),
    removed after the test."""
    d = Path(tempfile.mkdtemp(prefix="rbf-", dir="/tmp"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


_FOLDER_DOC = {
    "unit": "one module or class, in-process",
    "integration": "several parts together: buses, ptys, child processes, the daemon",
    "paper": "the paper's experiments and their bars",
}


@pytest.fixture
def children() -> Iterator[list[subprocess.Popen[bytes]]]:
    """Child processes a test starts: terminated (then killed) AND waited for, whatever the
    test's outcome."""
    procs: list[subprocess.Popen[bytes]] = []
    try:
        yield procs
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests live in tests/unit, tests/integration or tests/paper (see ``_FOLDER_DOC``);
    the paper experiments are slow by nature, so that folder is marked ``slow``."""
    for item in items:
        if "paper" in Path(str(item.fspath)).parts:
            item.add_marker(pytest.mark.slow)


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the batch kernels (or load them from numba's cache) once, before any test's
    timeout runs: their first compile takes 1-2 min on a 2-core machine, longer than the
    timeout of the first short test that happens to call them. With a warm cache this
    costs a few hundredths of a second; without numba, nothing."""
    from firmware_py.sim import batch_jit

    if not batch_jit.AVAILABLE:
        return
    if batch_jit.compile_notice(1) is not None or batch_jit.compile_notice(64) is not None:
        print(f"\nconftest: {batch_jit.compile_notice(1) or batch_jit.compile_notice(64)}",
              flush=True)
    batch_jit.compile_kernel(parallel=False)
    batch_jit.compile_kernel(parallel=True)
