"""Last stage of every torque output: finite-value guard and saturation."""

from __future__ import annotations

import math

from firmware_py.core.jit import compiled, equation


def guard_torques(tau_r: float, tau_l: float, limit_nm: float) -> tuple[float, float, bool]:
    """(tau_R, tau_L, ok): both clipped to +-limit_nm; a non-finite value zeroes BOTH
    torques and returns ok = False, so a fault never reaches the motors as torque."""
    if not (math.isfinite(tau_r) and math.isfinite(tau_l)):
        return 0.0, 0.0, False
    lim = limit_nm
    tau_r = lim if tau_r > lim else -lim if tau_r < -lim else tau_r
    tau_l = lim if tau_l > lim else -lim if tau_l < -lim else tau_l
    return tau_r, tau_l, True


#: :func:`guard_torques` for kernels that inline the laws' equations (the batch's lanes).
guard_equation = equation(guard_torques)

#: :func:`guard_torques` compiled for the control step's kernel
#: (:func:`firmware_py.control.stack.stack_step`); the same function without numba.
guard_kernel = compiled(guard_torques)
