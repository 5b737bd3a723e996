"""rbfbot: adaptive RBF-network torque control for differential-drive robots.

The controller's packages, each one idea (the layering is checked by import-linter, see
``[tool.importlinter]`` in pyproject.toml):

* :mod:`firmware_py.core`: what every layer shares: config files, the robot model and its
  equations of motion, crash-safe files, logging.
* :mod:`firmware_py.control`: the control laws, their registry, the stack, the loop body.
* :mod:`firmware_py.scenario`: the controller's side of scenario files.
* :mod:`firmware_py.persistence`: the RBF weights on disk.
* :mod:`firmware_py.daemon`: the real-time controller process and its sockets.
* :mod:`firmware_py.sim`: the simulation engine: single runs, metrics, batches, sweeps.
* :mod:`firmware_py.paper`: the paper's experiments and figures.
* :mod:`firmware_py.sil`: software-in-the-loop runs: the target, the daemon, fault links.
* :mod:`firmware_py.cli`: the ``rbfbot`` command.

Benchmarks and fuzz targets live outside the package, in ``tools/`` of the checkout.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rbfbot")
except PackageNotFoundError:  # a checkout that was never installed
    __version__ = "0+unknown"
