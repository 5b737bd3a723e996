"""Wheel encoder and velocity estimate as a motor driver reports them.

Position is quantised to ``counts_per_rev`` (turns = floor(counts)/cpr); the velocity
estimate is the true wheel speed through a first-order low-pass of time constant
``vel_filter_tau_s`` plus Gaussian noise of ``vel_noise_turns_s`` (std, turns/s), drawn
from a generator seeded per encoder so that runs repeat exactly.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Any

from firmware_py.core import jit
from firmware_py.core.config import rng
from firmware_py.core.jit import compiled

TWO_PI = 2.0 * math.pi

#: An encoder's block, from its base index: the mounting sign (+1.0/-1.0), counts per
#: revolution (0 = not quantised), the filter's time constant s, the filtered speed
#: turns/s, 1.0 until the first sample.
E_SIGN, E_CPR, E_TAU, E_VEL_F, E_FIRST = range(5)
E_SIZE = 5


@dataclass(frozen=True, slots=True)
class EncoderSpec:
    counts_per_rev: int = field(default=8192, metadata=rng(0, 1 << 24))
    vel_noise_turns_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    vel_filter_tau_s: float = field(default=0.0, metadata=rng(0.0, 1.0))
    seed: int = field(default=1, metadata=rng(0, 2**31 - 1))


@compiled
def encoder_sample(q: Any, i: int, phi_rad: float, omega_rad_s: float, dt_s: float
                   ) -> tuple[float, float]:
    """The encoder whose block starts at ``q[i]`` sampled at wheel angle ``phi_rad`` and
    speed ``omega_rad_s`` after ``dt_s`` s: (position turns, filtered velocity turns/s) in
    the drive's direction, before noise. turns = sign phi/(2 pi), floored to 1/cpr; the
    speed through v_f += (v - v_f) min(1, dt/tau) (v_f = v at the first sample or with
    tau <= 0)."""
    sign = q[i + E_SIGN]
    turns = sign * phi_rad / TWO_PI
    cpr = q[i + E_CPR]
    if cpr > 0.0:
        turns = math.floor(turns * cpr) / cpr
    vel = sign * omega_rad_s / TWO_PI
    tau = q[i + E_TAU]
    if q[i + E_FIRST] != 0.0 or tau <= 0.0:
        q[i + E_VEL_F] = vel
        q[i + E_FIRST] = 0.0
    else:
        g = dt_s / tau
        q[i + E_VEL_F] += (vel - q[i + E_VEL_F]) * (g if g < 1.0 else 1.0)  # min(1, g)
    return turns, q[i + E_VEL_F]


class Encoder:
    """One wheel's encoder. ``sign`` is the mounting direction (+1 or -1)."""

    __slots__ = ("spec", "sign", "_rng", "_q", "_i")

    def __init__(self, spec: EncoderSpec, sign: int = 1, stream: int = 0) -> None:
        self.spec = spec
        self.sign = 1 if sign >= 0 else -1
        self._rng = random.Random(spec.seed * 1000 + stream)
        self._q: Any = jit.buffer_for(encoder_sample, E_SIZE)
        self._i = 0
        q = self._q
        q[E_SIGN], q[E_CPR] = float(self.sign), float(spec.counts_per_rev)
        q[E_TAU], q[E_VEL_F], q[E_FIRST] = float(spec.vel_filter_tau_s), 0.0, 1.0

    def bind(self, q: Any, i: int) -> None:
        """Move the block into ``q`` (a container of the same kind) at base index ``i``."""
        for k in range(E_SIZE):
            q[i + k] = self._q[self._i + k]
        self._q, self._i = q, i

    def draw_noise(self) -> float:
        """The next velocity noise sample, turns/s (0.0 without noise)."""
        sd = self.spec.vel_noise_turns_s
        return self._rng.gauss(0.0, sd) if sd > 0.0 else 0.0

    def sample(self, phi_rad: float, omega_rad_s: float, dt_s: float) -> tuple[float, float]:
        """(position in turns, velocity estimate in turns/s) in the drive's direction."""
        turns, out = encoder_sample(self._q, self._i, phi_rad, omega_rad_s, dt_s)
        if self.spec.vel_noise_turns_s > 0.0:
            out += self._rng.gauss(0.0, self.spec.vel_noise_turns_s)
        return turns, out
