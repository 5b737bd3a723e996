"""The control laws' names and one-line summaries, without the laws.

The command line's ``--kinematic`` / ``--controller`` choices and help come from here, so
that building the parser (``rbfbot --version``, ``rbfbot ctl``, ``rbfbot monitor``) does not
import the laws and their compiled kernels. :mod:`firmware_py.control.registry` builds
each law's entry from these names and refuses to import when the two disagree.
"""

from __future__ import annotations

__all__ = ["KINEMATIC", "TORQUE", "help_list"]

#: Kinematic laws: name -> one line for ``--help``.
KINEMATIC: dict[str, str] = {
    "kanayama": "Kanayama's tracking law with reference feedforward",
    "positioning_pd": "the paper's positioning PD, eq. (4)-(5)",
}

#: Torque laws: name -> one line for ``--help``.
TORQUE: dict[str, str] = {
    "rbf": "adaptive RBF network, eq. (12)-(22)",
    "pd": "stable reading of the paper's dynamic PD",
    "ct": "computed torque with the true model (the oracle)",
}


def help_list(laws: dict[str, str]) -> str:
    """``name = summary, ...`` for an option's help."""
    return ", ".join(f"{k} = {v}" for k, v in laws.items())
