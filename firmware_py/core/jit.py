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
edit); numba's cache (``cache=True``,
files in the module's ``__pycache__``) makes later processes load it in milliseconds.
That cache is keyed on the kernel's own source file only: the positions of
:mod:`firmware_py.control.layout` and the kernels it calls from other modules are baked
into it, so after changing those alone, delete the ``*.nbi``/``*.nbc`` files (or touch the
caller's module), or it runs the old ones.
Each kernel has one explicit signature, so nothing is compiled inside a loop.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["ENABLED", "buffer_for", "compiled", "is_compiled", "python_of"]

F = TypeVar("F", bound=Callable[..., Any])


def _numba_njit() -> Callable[..., Any] | None:
    if os.environ.get("RBFBOT_JIT", "1").strip() in ("0", "off", "false", "no"):
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba.njit


_NJIT = _numba_njit()
#: True when kernels are compiled (numba installed and not switched off).
ENABLED = _NJIT is not None


def compiled(signature: str) -> Callable[[F], F]:
    """Decorator: the function compiled by numba for ``signature`` alone (numba's type
    syntax, e.g. ``"float64(float64, int64)"``), or the function itself without numba.

    The one signature is compiled (or loaded from the cache) when the module is imported,
    and arguments of other types are converted to it, so nothing is ever compiled later,
    inside a loop (an int where a float was passed before would otherwise compile a
    second version, about a second)."""
    def wrap(fn: F) -> F:
        if _NJIT is None:
            return fn
        return _NJIT(signature, cache=True)(fn)  # type: ignore[no-any-return]
    return wrap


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
