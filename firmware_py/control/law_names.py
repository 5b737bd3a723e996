"""The index of the control laws: one line per law, its name, its module and its one-line
summary, without importing the laws.

The command line's ``--kinematic`` / ``--controller`` choices and help come from here, so
that building the parser (``rbfbot --version``, ``rbfbot ctl``, ``rbfbot monitor``) does not
import the laws and their compiled kernels. :mod:`firmware_py.control.registry` imports each
module named here and takes its ``LAW`` entry. Adding a law is its module (with ``LAW``),
one line here, and its test.
"""

from __future__ import annotations

__all__ = ["KINEMATIC", "KINEMATIC_MODULES", "TORQUE", "TORQUE_MODULES", "help_list"]

_KINEMATIC: dict[str, tuple[str, str]] = {
    "kanayama": ("firmware_py.control.kanayama",
                 "Kanayama's tracking law with reference feedforward"),
    "positioning_pd": ("firmware_py.control.positioning_pd",
                       "the paper's positioning PD, eq. (4)-(5)"),
}

_TORQUE: dict[str, tuple[str, str]] = {
    "rbf": ("firmware_py.control.rbf_torque", "adaptive RBF network, eq. (12)-(22)"),
    "pd": ("firmware_py.control.pd_torque", "stable reading of the paper's dynamic PD"),
    "ct": ("firmware_py.control.computed_torque",
           "computed torque with the true model (the oracle)"),
}

#: Kinematic laws: name -> one line for ``--help``; name -> the module that defines it.
KINEMATIC: dict[str, str] = {k: v[1] for k, v in _KINEMATIC.items()}
KINEMATIC_MODULES: dict[str, str] = {k: v[0] for k, v in _KINEMATIC.items()}
#: Torque laws: name -> one line for ``--help``; name -> the module that defines it.
TORQUE: dict[str, str] = {k: v[1] for k, v in _TORQUE.items()}
TORQUE_MODULES: dict[str, str] = {k: v[0] for k, v in _TORQUE.items()}


def help_list(laws: dict[str, str]) -> str:
    """``name = summary, ...`` for an option's help."""
    return ", ".join(f"{k} = {v}" for k, v in laws.items())
