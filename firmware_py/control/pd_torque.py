"""The paper's dynamic PD baseline (Section VI.B), literal and stable forms.

Literal, as printed:  tau_R = kv e_v + kvd e_v',  tau_L = kw e_w + kwd e_w'.
With the paper's parameters that loop has a pole near +10.7 1/s (a larger tau_L lowers w):
it is unstable and kept only to show it (PAPER_NOTES.md).
Stable reading: the two PD outputs are a "forward" and a "turn" torque mapped through the
wheel map, tv = kv e_v + kvd e_v', tw = kw e_w + kwd e_w', tau_R = (tv + tw)/2,
tau_L = (tv - tw)/2.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_py.control.filters import FilteredDerivative
from firmware_py.core.config import choice, rng


@dataclass(frozen=True, slots=True)
class PdConfig:
    form: str = field(default="stable", metadata=choice("stable", "literal"))
    kv: float = field(default=0.8, metadata=rng(0.0, 1e3))
    kvd: float = field(default=0.53, metadata=rng(0.0, 1e3))
    kw: float = field(default=0.2, metadata=rng(0.0, 1e3))
    kwd: float = field(default=0.01, metadata=rng(0.0, 1e3))
    deriv_tau_s: float = field(default=0.02, metadata=rng(0.0, 10.0))


class PdTorqueController:
    __slots__ = ("cfg", "_dv", "_dw")

    def __init__(self, cfg: PdConfig) -> None:
        self.cfg = cfg
        self._dv = FilteredDerivative(cfg.deriv_tau_s)
        self._dw = FilteredDerivative(cfg.deriv_tau_s)

    def update(self, v: float, w: float, vd: float, wd: float, dvd: float, dwd: float,
               dt_s: float, adapt: bool = True) -> tuple[float, float]:
        """(tau_R, tau_L) in Nm; X_d' and ``adapt`` are unused (same signature as RBF)."""
        c = self.cfg
        ev, ew = vd - v, wd - w
        tv = c.kv * ev + c.kvd * self._dv.update(ev, dt_s)
        tw = c.kw * ew + c.kwd * self._dw.update(ew, dt_s)
        if c.form == "literal":
            return tv, tw
        return 0.5 * (tv + tw), 0.5 * (tv - tw)
