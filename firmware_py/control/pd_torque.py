"""The paper's dynamic PD baseline (Section VI.B), literal and stable forms.

Literal, as printed:  tau_R = kv e_v + kvd e_v',  tau_L = kw e_w + kwd e_w'.
With the paper's parameters that loop has a pole near +10.7 1/s (a larger tau_L lowers w):
it is unstable and kept only to show it (docs/paper.md, Errata, E11).
Stable reading: the two PD outputs are a "forward" and a "turn" torque mapped through the
wheel map, tv = kv e_v + kvd e_v', tw = kw e_w + kwd e_w', tau_R = (tv + tw)/2,
tau_L = (tv - tw)/2.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_py.control.filters import FilteredDerivativePair, derivative_pair
from firmware_py.control.laws import LawEntry
from firmware_py.core.config import choice, rng
from firmware_py.core.jit import equation, python_of


@equation
def pd_torques(ev: float, ew: float, dev: float, dew: float, kv: float, kvd: float,
               kw: float, kwd: float, literal: bool) -> tuple[float, float]:
    """(tau_R Nm, tau_L Nm) of the module doc for the errors e_v m/s, e_w rad/s and their
    filtered derivatives: tv = kv e_v + kvd e_v', tw = kw e_w + kwd e_w'; literal
    (tv, tw), stable ((tv + tw)/2, (tv - tw)/2)."""
    tv = kv * ev + kvd * dev
    tw = kw * ew + kwd * dew
    if literal:
        return tv, tw
    return 0.5 * (tv + tw), 0.5 * (tv - tw)


#: :func:`pd_torques` for Python callers (the law's object).
_pd_torques = python_of(pd_torques)


@dataclass(frozen=True, slots=True)
class PdConfig:
    form: str = field(default="stable", metadata=choice("stable", "literal"))
    kv: float = field(default=0.8, metadata=rng(0.0, 1e3))
    kvd: float = field(default=0.53, metadata=rng(0.0, 1e3))
    kw: float = field(default=0.2, metadata=rng(0.0, 1e3))
    kwd: float = field(default=0.01, metadata=rng(0.0, 1e3))
    deriv_tau_s: float = field(default=0.02, metadata=rng(0.0, 10.0))


class PdTorqueController:
    __slots__ = ("cfg", "_de", "_literal", "_kv", "_kvd", "_kw", "_kwd")

    def __init__(self, cfg: PdConfig) -> None:
        self.cfg = cfg
        self._de = FilteredDerivativePair(cfg.deriv_tau_s)  # (e_v', e_w')
        self._literal = cfg.form == "literal"
        self._kv, self._kvd = float(cfg.kv), float(cfg.kvd)
        self._kw, self._kwd = float(cfg.kw), float(cfg.kwd)

    def update(self, v: float, w: float, vd: float, wd: float, dvd: float, dwd: float,
               dt_s: float, adapt: bool = True) -> tuple[float, float]:
        """(tau_R, tau_L) in Nm; X_d' and ``adapt`` are unused (same signature as RBF)."""
        ev, ew = vd - v, wd - w
        dev, dew = derivative_pair(self._de.state, ev, ew, dt_s)  # self._de.update's kernel
        return _pd_torques(ev, ew, dev, dew, self._kv, self._kvd, self._kw, self._kwd,
                           self._literal)


#: The law's registry entry (:mod:`firmware_py.control.registry`).
LAW = LawEntry("pd", PdConfig, lambda s, _c: PdTorqueController(s), lanes=True)
