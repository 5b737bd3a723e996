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

from firmware_py.core.config import rng

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class EncoderSpec:
    counts_per_rev: int = field(default=8192, metadata=rng(0, 1 << 24))
    vel_noise_turns_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    vel_filter_tau_s: float = field(default=0.0, metadata=rng(0.0, 1.0))
    seed: int = field(default=1, metadata=rng(0, 2**31 - 1))


class Encoder:
    """One wheel's encoder. ``sign`` is the mounting direction (+1 or -1)."""

    __slots__ = ("spec", "sign", "_rng", "_vel_f", "_first")

    def __init__(self, spec: EncoderSpec, sign: int = 1, stream: int = 0) -> None:
        self.spec = spec
        self.sign = 1 if sign >= 0 else -1
        self._rng = random.Random(spec.seed * 1000 + stream)
        self._vel_f = 0.0
        self._first = True

    def sample(self, phi_rad: float, omega_rad_s: float, dt_s: float) -> tuple[float, float]:
        """(position in turns, velocity estimate in turns/s) in the drive's direction."""
        turns = self.sign * phi_rad / TWO_PI
        cpr = self.spec.counts_per_rev
        if cpr > 0:
            turns = math.floor(turns * cpr) / cpr
        vel = self.sign * omega_rad_s / TWO_PI
        tau = self.spec.vel_filter_tau_s
        if self._first or tau <= 0.0:
            self._vel_f = vel
            self._first = False
        else:
            self._vel_f += (vel - self._vel_f) * min(1.0, dt_s / tau)
        out = self._vel_f
        if self.spec.vel_noise_turns_s > 0.0:
            out += self._rng.gauss(0.0, self.spec.vel_noise_turns_s)
        return turns, out
