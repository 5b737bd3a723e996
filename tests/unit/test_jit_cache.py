"""numba's cache is versioned by the kernels' sources (firmware_py.core.jit).

numba keys a cached kernel on its own file only, while the layout's positions and the
kernels it calls from other modules are compiled into it; a cache folder named by a hash
of all those sources is what keeps an edit of one of them from running old machine code.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_py.core import jit

pytestmark = pytest.mark.timeout(60)

ROOT = Path(__file__).resolve().parents[2]


def test_the_fingerprint_covers_every_module_compiled_into_a_kernel() -> None:
    names = {f.relative_to(ROOT).as_posix() for f in jit.kernel_sources()}
    for needed in ("firmware_py/control/layout.py", "firmware_py/control/stack.py",
                   "firmware_py/control/kanayama.py", "firmware_py/control/cycle.py",
                   "firmware_py/core/dynamics.py", "firmware_py/core/pymath.py",
                   "sim_target/physics/plant.py", "sim_target/physics/encoder.py",
                   "firmware_py/sim/batch_jit.py"):
        assert needed in names


def test_any_change_of_a_source_changes_the_fingerprint(tmp_path: Path) -> None:
    files = []
    for name in ("layout.py", "stack.py"):
        f = tmp_path / name
        f.write_text("X = 1\n")
        files.append(f)
    before = jit.kernel_fingerprint(files)
    assert jit.kernel_fingerprint(files) == before
    files[0].write_text("X = 2\n")  # a position moved, the caller's file unchanged
    assert jit.kernel_fingerprint(files) != before


@pytest.mark.skipif(not jit.ENABLED, reason="numba not installed (or RBFBOT_JIT=0)")
def test_compiled_kernels_cache_in_the_folder_of_this_fingerprint() -> None:
    from numba.core import config

    from firmware_py.control.stack import stack_step

    folder = jit._cache_root() / jit.kernel_fingerprint()
    assert jit.CACHE and Path(config.CACHE_DIR) == folder
    assert Path(stack_step._cache._cache_path).is_relative_to(folder)


@pytest.mark.skipif(not jit.ENABLED, reason="numba not installed (or RBFBOT_JIT=0)")
def test_an_unwritable_cache_root_caches_nothing(tmp_path: Path) -> None:
    """The root is a file, not a folder: nothing is cached, and the kernels still run."""
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    code = ("from firmware_py.core import jit\n"
            "from firmware_py.core.dynamics import rk4_body_steps\n"
            "print(jit.CACHE, jit.is_compiled(rk4_body_steps))")
    env = {**os.environ, "XDG_CACHE_HOME": str(blocker), "PYTHONPATH": str(ROOT)}
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=50, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "True"]
