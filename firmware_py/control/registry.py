"""Every control law by name: its settings class, the key of its settings in a controller
file, how to build it and the engines it runs on.

The tables are assembled from :mod:`firmware_py.control.law_names` (one line per law: its
name, module and summary) and each law module's ``LAW`` entry
(:class:`~firmware_py.control.laws.LawEntry`), so adding a law is its module, one line in
law_names and its test. The controller file's schema
(:data:`firmware_py.control.stack.ControllerConfig`), the scenario files' law overrides,
the CLI's ``--kinematic`` and ``--controller`` choices and the daemon's set of kinematic
laws are all read from these two tables. What each engine can run is read from here too:
every law runs in single runs, the daemon and the serial batch; the compiled lanes kernel
of ``rbfbot batch`` and ``rbfbot sweep`` runs the laws whose entry has ``lanes=True`` and
refuses the others by name.
"""

from __future__ import annotations

import dataclasses
from importlib import import_module
from typing import Any

from firmware_py.control import law_names
from firmware_py.control.laws import KinematicLaw, LawContext, LawEntry, TorqueLaw

__all__ = ["KINEMATIC_LAWS", "TORQUE_LAWS", "LawContext", "LawEntry", "make_kinematic",
           "make_torque", "register", "settings_of"]


def _table(modules: dict[str, str], summaries: dict[str, str]) -> dict[str, LawEntry]:
    """name -> the ``LAW`` of the module law_names gives, with its summary."""
    out: dict[str, LawEntry] = {}
    for name, module in modules.items():
        entry = import_module(module).LAW
        if entry.section != name:
            raise ImportError(f"{module}.LAW is for {entry.section!r}, law_names says {name!r}")
        out[name] = dataclasses.replace(entry, summary=summaries[name])
    return out


_K, _T = law_names.KINEMATIC, law_names.TORQUE

KINEMATIC_LAWS: dict[str, LawEntry] = _table(law_names.KINEMATIC_MODULES, _K)
TORQUE_LAWS: dict[str, LawEntry] = _table(law_names.TORQUE_MODULES, _T)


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
