"""Compile a pure float function with numba when it is installed, else run it as Python.

:func:`compiled` is for plain-float kernels of the hot path (the plant's step with its
encoders, :func:`sim_target.physics.plant.plant_advance` with the RK4
:func:`firmware_py.core.dynamics.rk4_body_steps`; the control period,
:func:`firmware_py.control.cycle.cycle_step`: odometry, the reference and the control step
:func:`firmware_py.control.stack.stack_step` with the laws' kernels it calls): functions of
floats and float arrays only (state in one flat container, :func:`buffer_for`), written
so that the same source is valid Python and valid numba. With the ``fast`` extra
(``pip install -e '.[fast]'``) they are compiled with ``numba.njit`` (no ``fastmath``,
so the operations, their order and the libm functions are the interpreter's: the results
are the same to the last bit, ``tests/unit/test_jit_kernels.py``); without it, or with
``RBFBOT_JIT=0`` in the environment, the Python function itself is used.

Compiling costs about a second per kernel, at import (about 7 s for all of them after an
edit); numba's cache (``cache=True``) makes later processes load it in milliseconds.

**The cache is versioned by the kernels' sources.** numba keys a cached kernel on its own
source file only, yet the positions of :mod:`firmware_py.control.layout` and the kernels
it calls from other modules are compiled into it: after an edit or an upgrade that
changed only those, numba would load the old machine code and run it on the new layout,
without a word. So the cache does not live in ``__pycache__`` but in a folder named by a
hash of every module that holds kernels or their constants (:func:`kernel_fingerprint`):
``$NUMBA_CACHE_DIR`` or ``$XDG_CACHE_HOME`` (default ``~/.cache``), then
``rbfbot/numba/<fingerprint>``; any change of those sources starts an empty folder, and
the oldest folders beyond :data:`KEEP_CACHES` are removed. Where no such folder can be
written, nothing is cached (every process compiles).
Each kernel has one signature, derived from its type hints (:func:`signature_of`), so nothing
is compiled inside a loop.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import shutil
import sys
import typing
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TypeVar

__all__ = ["CACHE", "ENABLED", "buffer_for", "compiled", "equation", "is_compiled",
           "kernel_fingerprint", "python_of"]

#: Cache folders of other fingerprints kept (other checkouts, the last versions).
KEEP_CACHES = 6

F = TypeVar("F", bound=Callable[..., Any])


def _numba_njit() -> Callable[..., Any] | None:
    if os.environ.get("RBFBOT_JIT", "1").strip() in ("0", "off", "false", "no"):
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba.njit  # type: ignore[no-any-return]


def kernel_sources() -> list[Path]:
    """The modules whose source goes into compiled kernels: every module of
    ``firmware_py/core``, ``firmware_py/control``, ``firmware_py/sim/lanes`` and
    ``sim_target/physics`` (kernels, the kernels they call, the layout's positions) and the
    batch kernel."""
    pkg = Path(__file__).resolve().parents[1]
    files = [pkg / "sim" / "batch_jit.py"]
    for folder in (pkg / "core", pkg / "control", pkg / "sim" / "lanes",
                   pkg.parent / "sim_target" / "physics"):
        files.extend(sorted(folder.glob("*.py")))
    return [f for f in files if f.is_file()]


def kernel_fingerprint(files: Iterable[Path] | None = None) -> str:
    """16 hex digits of a SHA-256 over the names and bytes of ``files`` (default
    :func:`kernel_sources`), the Python version and numba's."""
    h = hashlib.sha256(sys.version.encode())
    try:
        import numba
        h.update(numba.__version__.encode())
    except ImportError:
        pass
    for f in files if files is not None else kernel_sources():
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _cache_root() -> Path:
    base = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "rbfbot" / "numba"


def _versioned_cache() -> bool:
    """Point numba's cache at the folder of this fingerprint (module doc); False when it
    cannot be written (then nothing is cached)."""
    from numba.core import config

    root = _cache_root()
    folder = root / kernel_fingerprint()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        os.utime(folder)  # the folder in use is the newest
    except OSError:
        return False
    config.CACHE_DIR = str(folder)
    others = sorted((d for d in root.iterdir() if d.is_dir() and d != folder),
                    key=lambda d: d.stat().st_mtime)
    for old in others[:-KEEP_CACHES] if len(others) > KEEP_CACHES else []:
        shutil.rmtree(old, ignore_errors=True)
    return True


_NJIT = _numba_njit()
#: True when kernels are compiled (numba installed and not switched off).
ENABLED = _NJIT is not None
#: Whether compiled kernels are cached (in the versioned folder of the module doc).
CACHE = ENABLED and _versioned_cache()


#: numba's names of the types a kernel's annotations may use. ``Any`` is the kernels' flat
#: state container (:func:`buffer_for`): a contiguous float64 array.
_NUMBA_TYPES: dict[Any, str] = {float: "float64", int: "int64", bool: "boolean",
                                Any: "float64[::1]", type(None): "void", None: "void"}


def _numba_type(tp: Any) -> str:
    """numba's name of one annotation: a scalar, the state container, or a tuple of
    scalars (UniTuple when they are all the same)."""
    if tp in _NUMBA_TYPES:
        return _NUMBA_TYPES[tp]
    if typing.get_origin(tp) is tuple:
        items = [_numba_type(a) for a in typing.get_args(tp)]
        if len(set(items)) == 1:
            return f"UniTuple({items[0]}, {len(items)})"
        return f"Tuple(({', '.join(items)}))"
    raise TypeError(f"no numba type for the annotation {tp!r}")


def signature_of(fn: Callable[..., Any]) -> str:
    """The numba signature of ``fn`` from its type hints, e.g. ``float64(float64, int64)``
    for ``def f(x: float, n: int) -> float``."""
    hints = typing.get_type_hints(fn)
    params = list(inspect.signature(fn).parameters)
    args = ", ".join(_numba_type(hints[name]) for name in params)
    return f"{_numba_type(hints.get('return'))}({args})"


def compiled(fn: F) -> F:
    """Decorator: the function compiled by numba for the one signature its type hints give
    (:func:`signature_of`), or the function itself without numba.

    The one signature is compiled (or loaded from the cache) when the module is imported,
    and arguments of other types are converted to it, so nothing is ever compiled later,
    inside a loop (an int where a float was passed before would otherwise compile a
    second version, about a second)."""
    if _NJIT is None:
        return fn
    return _NJIT(signature_of(fn), cache=CACHE)(fn)  # type: ignore[no-any-return]


def equation(fn: F) -> F:
    """Decorator for a law's equations: a pure function of floats that every kernel calls,
    the single robot's compiled step and the batch's lanes kernel alike, so that the
    mathematics is written once. With numba it is inlined into each compiled caller
    (``inline='always'``: it takes the caller's compile options, so the lanes kernel's
    loop over robots still vectorises); without numba it is the function itself.

    Call it from kernels only. Python code calls ``python_of(fn)`` (a dispatcher called
    from Python would compile on its first call, uncached)."""
    if _NJIT is None:
        return fn
    return _NJIT(inline="always")(fn)  # type: ignore[no-any-return]


def is_compiled(fn: Callable[..., Any]) -> bool:
    """Whether ``fn`` is a numba dispatcher (compiled) rather than a Python function."""
    return hasattr(fn, "py_func")


def python_of(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The Python source function behind ``fn`` (``fn`` itself when not compiled)."""
    return getattr(fn, "py_func", fn)


def buffer_for(kernel: Callable[..., Any], n: int) -> Any:
    """A flat state container of ``n`` zeros for ``kernel``'s state argument: a float64
    numpy array when the kernel is compiled (numba takes arrays), a list of floats when it
    is the Python function (indexing a list is what runs fast in the interpreter; a numpy
    element would also come back as ``np.float64``). Kernels written with indexing only
    run on either."""
    if is_compiled(kernel):
        import numpy as np
        return np.zeros(n)
    return [0.0] * n
