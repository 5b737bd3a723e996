"""Every control law by name: its settings class, the key of its settings in a controller
file, and how to build it.

The controller file's schema (:data:`firmware_py.control.stack.ControllerConfig`), the
scenario files' law overrides, the CLI's ``--kinematic`` and ``--controller`` choices and
the daemon's set of kinematic laws are all read from these two tables, so adding a law is
one module plus one line here and its name and summary in
:mod:`firmware_py.control.law_names`. What each engine can run is read from here too:
every law runs in single runs, the daemon and the serial batch; the compiled lanes kernel
of ``rbfbot batch`` and ``rbfbot sweep`` runs the laws whose entry has ``lanes=True`` and
refuses the others by name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from firmware_py.control import law_names
from firmware_py.control.computed_torque import ComputedTorqueController, CtConfig
from firmware_py.control.kanayama import Kanayama, KanayamaGains
from firmware_py.control.laws import KinematicLaw, TorqueLaw
from firmware_py.control.pd_torque import PdConfig, PdTorqueController
from firmware_py.control.positioning_pd import PositioningPd, PositioningPdGains
from firmware_py.control.rbf_torque import RbfConfig, RbfTorqueController
from firmware_py.core.robot import RobotParams

__all__ = ["KINEMATIC_LAWS", "TORQUE_LAWS", "LawContext", "LawEntry", "make_kinematic",
           "make_torque", "register", "settings_of"]


@dataclass(frozen=True, slots=True)
class LawContext:
    """What a law may know besides its own settings."""

    #: The parameters the controller believes (Bu for the RBF law).
    nominal: RobotParams
    #: The plant's true parameters: only the computed-torque oracle uses them (None: the
    #: nominal ones, e.g. in the daemon, which knows no truth).
    truth: RobotParams | None = None
    #: The plant keeps the mass-centre offset terms (for the oracle's model).
    offset_terms: bool = True


@dataclass(frozen=True, slots=True)
class LawEntry:
    #: Key of the law's settings in a controller file.
    section: str
    #: The settings dataclass (its defaults are the law's defaults).
    settings: type
    #: ``make(settings, context)`` builds the law.
    make: Callable[[Any, LawContext], Any]
    #: One line for ``--help`` (:mod:`firmware_py.control.law_names`).
    summary: str
    #: The batch's compiled lanes kernel implements this law (``rbfbot batch``'s default
    #: engine); a law without it runs robot by robot (``--engine serial``).
    lanes: bool = False


_K, _T = law_names.KINEMATIC, law_names.TORQUE

KINEMATIC_LAWS: dict[str, LawEntry] = {
    "kanayama": LawEntry("kanayama", KanayamaGains, lambda s, _c: Kanayama(s), _K["kanayama"],
                         lanes=True),
    "positioning_pd": LawEntry("positioning_pd", PositioningPdGains,
                               lambda s, _c: PositioningPd(s), _K["positioning_pd"]),
}

TORQUE_LAWS: dict[str, LawEntry] = {
    "rbf": LawEntry("rbf", RbfConfig, lambda s, c: RbfTorqueController(s, c.nominal),
                    _T["rbf"], lanes=True),
    "pd": LawEntry("pd", PdConfig, lambda s, _c: PdTorqueController(s), _T["pd"],
                   lanes=True),
    "ct": LawEntry("ct", CtConfig,
                   lambda s, c: ComputedTorqueController(s, c.truth or c.nominal,
                                                         c.offset_terms), _T["ct"]),
}

if list(KINEMATIC_LAWS) != list(_K) or list(TORQUE_LAWS) != list(_T):  # one list of names
    raise ImportError("control.registry and control.law_names list different laws")


def register(kind: str, name: str, entry: LawEntry) -> None:
    """Add a law at run time (a plug-in, or a test's law): ``kind`` "kinematic" or
    "torque". Its name and summary join :mod:`firmware_py.control.law_names` (the
    command line's choices). A controller file's schema is built at import, so a law
    registered later is chosen by ``with_laws`` / the command line with its default
    settings."""
    table, names = ((KINEMATIC_LAWS, _K) if kind == "kinematic" else
                    (TORQUE_LAWS, _T) if kind == "torque" else (None, None))
    if table is None or names is None:
        raise ValueError(f"law kind {kind!r}: kinematic or torque")
    if name in table:
        raise ValueError(f"a {kind} law {name!r} is registered already")
    table[name] = entry
    names[name] = entry.summary


def settings_of(entry: LawEntry, controller_cfg: Any) -> Any:
    """The law's settings in ``controller_cfg``: its section, or the settings' defaults
    for a law registered after the controller file's schema was built (:func:`register`)."""
    found = getattr(controller_cfg, entry.section, None)
    return found if found is not None else entry.settings()


def make_kinematic(name: str, controller_cfg: Any) -> KinematicLaw:
    """The kinematic law ``name`` with its settings from ``controller_cfg``."""
    entry = KINEMATIC_LAWS[name]
    return entry.make(settings_of(entry, controller_cfg), None)


def make_torque(name: str, controller_cfg: Any, context: LawContext) -> TorqueLaw:
    """The torque law ``name`` with its settings from ``controller_cfg``."""
    entry = TORQUE_LAWS[name]
    return entry.make(settings_of(entry, controller_cfg), context)
