"""The law drill's torque law: a new law as a user would add one (tests/unit/test_law_drill.py).

A velocity PI law with its own settings and state, nothing else of the project's but the
registry: its module and the one ``register`` line below.

    e = X_d - X,  z' = e                                     integrator, m and rad
    tau_v = kp e_v + ki z_v,  tau_w = kw e_w + kwi z_w       Nm
    (tau_R, tau_L) = ((tau_v + tau_w) / 2, (tau_v - tau_w) / 2)
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_py.control.registry import LawEntry, register
from firmware_py.core.config import rng

NAME = "drill_pi"


@dataclass(frozen=True, slots=True)
class DrillSettings:
    kp: float = field(default=3.0, metadata=rng(0.0, 100.0, doc="Nm s/m"))
    ki: float = field(default=6.0, metadata=rng(0.0, 1000.0, doc="Nm/m"))
    kw: float = field(default=0.4, metadata=rng(0.0, 100.0, doc="Nm s/rad"))
    kwi: float = field(default=1.0, metadata=rng(0.0, 1000.0, doc="Nm/rad"))


class DrillPi:
    """The law above; ``calls`` counts its updates (the drill checks each engine ran it)."""

    def __init__(self, cfg: DrillSettings) -> None:
        self.cfg = cfg
        self.z_v = self.z_w = 0.0
        self.calls = 0

    def update(self, v: float, w: float, vd: float, wd: float, dvd: float, dwd: float,
               dt_s: float, adapt: bool = True) -> tuple[float, float]:
        ev, ew = vd - v, wd - w
        self.z_v += ev * dt_s
        self.z_w += ew * dt_s
        self.calls += 1
        c = self.cfg
        tv = c.kp * ev + c.ki * self.z_v
        tw = c.kw * ew + c.kwi * self.z_w
        return 0.5 * (tv + tw), 0.5 * (tv - tw)


register("torque", NAME, LawEntry(NAME, DrillSettings, lambda s, _c: DrillPi(s),
                                  "the law drill's velocity PI"))
