"""Configuration of the control daemon (config/daemon/*.yaml).

Loaded with :func:`firmware_py.core.config.load`: every key is checked, an unknown key or a value
out of range is a :class:`~firmware_py.core.config.ConfigError` naming the file and the key (the
CLI exits 2). Relative paths in the file are taken relative to the current directory.
Empty socket paths mean the defaults, in ``$XDG_RUNTIME_DIR/rbfbot/`` when that variable
is set, else in ``/tmp/rbfbot-<uid>/``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from firmware_py.control.reference_spec import ReferenceSpec
from firmware_py.core import config as cfgmod
from firmware_py.core.config import ConfigError, choice, rng
from firmware_py.core.runtime import runtime_dir
from firmware_py.daemon.safety import SafetyConfig
from firmware_py.daemon.telemetry import group_id
from firmware_py.persistence.health import HealthPolicy

__all__ = ["DaemonConfig", "RealtimeOptions", "default_socket_dir", "load_daemon_config",
           "COMMAND_SOCKET_NAME", "TELEMETRY_SOCKET_NAME"]

COMMAND_SOCKET_NAME = "command.sock"
TELEMETRY_SOCKET_NAME = "telemetry.sock"
#: sun_path of a Unix socket address holds 108 bytes including the terminating NUL.
MAX_SOCKET_PATH = 107


@dataclass(frozen=True, slots=True)
class RealtimeOptions:
    """Optional real-time set-up; each step is skipped with a warning when refused."""

    #: SCHED_FIFO priority 1..99 for the daemon process; 0 = keep the normal scheduler.
    sched_fifo_priority: int = field(default=0, metadata=rng(0, 99))
    #: CPUs to pin the daemon to; empty = no pinning.
    cpu_affinity: tuple[int, ...] = ()
    #: Lock all current and future pages in RAM (mlockall).
    mlockall: bool = False
    #: After start-up: gc.freeze() and gc.disable(); young-generation collections then run
    #: only in the slack of a cycle.
    gc_freeze: bool = True
    #: A young-generation collection needs at least this much slack, us.
    gc_slack_us: float = field(default=500.0, metadata=rng(0.0, 1e6))
    #: Busy-wait this long before each deadline instead of sleeping, us (0 = never spin).
    spin_us: float = field(default=200.0, metadata=rng(0.0, 1e5))

    def validate(self, source: str, prefix: str) -> None:
        for i, cpu in enumerate(self.cpu_affinity):
            if cpu < 0:
                raise ConfigError(source, f"{prefix}.cpu_affinity[{i}]", "must be >= 0")


@dataclass(frozen=True, slots=True)
class DaemonConfig:
    """What ``rbfbot run --config FILE`` runs."""

    #: Scenario (name in config/scenario or a path): robot, controller, start pose (and the
    #: plant for ``transport: inprocess``), and the reference followed at start.
    scenario: str = "lemniscate"
    #: Reference to follow at start instead of the scenario's own.
    reference: ReferenceSpec | None = None
    #: At start: ``follow`` the reference, or ``hold`` the start pose until commanded.
    task: str = field(default="follow", metadata=choice("follow", "hold"))
    #: Control rate, Hz (replaces the scenario's control_rate_hz).
    rate_hz: float = field(default=500.0, metadata=rng(1.0, 10_000.0))
    #: Bus file (name in config/bus or a path); empty = none (only with inprocess).
    bus: str = "can_remote"
    #: Override of the bus file's transport; ``inprocess`` builds the plant from the
    #: scenario and couples it straight to the loop (SIL without a bus, always lockstep).
    transport: str = field(default="", metadata=choice("", "can", "serial", "inprocess"))
    #: ``bus``: lockstep or not as the bus file says; ``lockstep``: one plant period per
    #: SYNC (SIL only); ``realtime``: free-running on the wall clock (real drives, or a SIL
    #: target started with --realtime).
    timing: str = field(default="bus", metadata=choice("bus", "lockstep", "realtime"))
    #: Lockstep only: ``wall`` paces the loop on the monotonic clock (watchable);
    #: ``simulated`` runs it on simulated time (cycle k at k / rate_hz s), as fast as the
    #: target answers and deterministic: every age, timeout and interval is in plant time.
    lockstep_clock: str = field(default="wall", metadata=choice("wall", "simulated"))
    #: Record the CAN traffic with python-can's logger (.asc, .log candump, .blf ...);
    #: empty = off. CAN transport only.
    can_log: str = ""
    #: Checkpoint store folder of the RBF weights; empty = $XDG_STATE_HOME/rbfbot/weights
    #: (default ~/.local/state/rbfbot/weights).
    weights_dir: str = ""
    #: Save a checkpoint this often, s; 0 = only at shutdown.
    checkpoint_interval_s: float = field(default=60.0, metadata=rng(0.0, 1e7))
    #: Intact generations the store keeps.
    keep_generations: int = field(default=5, metadata=rng(1, 100_000))
    #: Warm start from the newest valid checkpoint.
    warm_start: bool = True
    #: When weights are worth a checkpoint, and a generation worth a warm start.
    checkpoint_health: HealthPolicy = HealthPolicy()
    #: Command socket path; empty = <socket dir>/command.sock.
    command_socket: str = ""
    #: Telemetry socket path; empty = <socket dir>/telemetry.sock.
    telemetry_socket: str = ""
    #: Group allowed on both sockets (mode 0660); empty = owner only (mode 0600).
    socket_group: str = ""
    #: Telemetry snapshots per second.
    telemetry_rate_hz: float = field(default=20.0, metadata=rng(10.0, 50.0))
    #: RMS tracking error is computed over windows of this length, s.
    rms_window_s: float = field(default=1.0, metadata=rng(0.01, 3600.0))
    #: Number of RMS values in the telemetry trend.
    rms_trend_len: int = field(default=60, metadata=rng(2, 10_000))
    #: Cycles kept for the loop statistics.
    stats_window: int = field(default=4096, metadata=rng(16, 10_000_000))
    #: Full-rate run log file (binary float64 rows, see firmware_py.persistence.run_log);
    #: empty = off.
    run_log: str = ""
    #: Stop by itself after this long, s; 0 = run until stopped.
    run_for_s: float = field(default=0.0, metadata=rng(0.0, 1e9))
    #: Lockstep backends: wait this long for the feedback of a cycle, s.
    lockstep_timeout_s: float = field(default=1.0, metadata=rng(0.0, 60.0, lo_open=True))
    #: Wait this long for the drives at start, retrying (telemetry and commands are
    #: served meanwhile), s; 0 = one attempt (exit status 1 when it fails).
    connect_wait_s: float = field(default=30.0, metadata=rng(0.0, 1e9))
    #: Exit (status 1) once SAFE_STOP is reached after a fault, instead of staying up.
    exit_on_safe_stop: bool = False
    realtime: RealtimeOptions = RealtimeOptions()
    safety: SafetyConfig = SafetyConfig()

    def validate(self, source: str, prefix: str) -> None:
        if self.transport != "inprocess" and not self.bus:
            raise ConfigError(source, "bus", "a bus file is needed unless transport: inprocess")
        if self.transport == "inprocess" and self.timing == "realtime":
            raise ConfigError(source, "timing", "transport inprocess is always lockstep")
        if self.socket_group:
            try:
                group_id(self.socket_group)
            except ValueError as exc:
                raise ConfigError(source, "socket_group",
                                  f"{exc}; give an existing group, or '' for owner only") from None
        for key in ("command_socket", "telemetry_socket"):
            path = getattr(self, key)
            if len(os.fsencode(path)) > MAX_SOCKET_PATH:
                raise ConfigError(source, key, f"socket path longer than {MAX_SOCKET_PATH} "
                                               "bytes")

    @property
    def period_s(self) -> float:
        """Nominal control period, s."""
        return 1.0 / self.rate_hz

    def command_socket_path(self) -> Path:
        return Path(self.command_socket) if self.command_socket else (
            default_socket_dir() / COMMAND_SOCKET_NAME)

    def telemetry_socket_path(self) -> Path:
        return Path(self.telemetry_socket) if self.telemetry_socket else (
            default_socket_dir() / TELEMETRY_SOCKET_NAME)

    def weights_path(self) -> Path:
        if self.weights_dir:
            return Path(self.weights_dir)
        state = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
        return Path(state) / "rbfbot" / "weights"

    def run_log_path(self) -> Path | None:
        return Path(self.run_log) if self.run_log else None


def default_socket_dir() -> Path:
    """``$XDG_RUNTIME_DIR/rbfbot`` or ``/tmp/rbfbot-<uid>``."""
    return runtime_dir()


def load_daemon_config(name_or_path: str | os.PathLike[str]) -> DaemonConfig:
    """Load a daemon file: a path, or a name in config/daemon (raises ConfigError)."""
    path = cfgmod.resolve(str(name_or_path), "daemon")
    data = cfgmod.read_yaml(path)
    if isinstance(data.get("reference"), dict):
        # Built on its own first, so an error names the nested key (reference.xyz).
        cfgmod.build(ReferenceSpec, data["reference"], str(path), "reference")
    cfg = cfgmod.build(DaemonConfig, data, str(path))
    if "bus" not in data and data.get("transport") != "inprocess":
        # An empty or near-empty file must not start a daemon on every default.
        raise cfgmod.ConfigError(str(path), "bus", "required key is missing: name the bus "
                                 "file (e.g. bus: can_remote), or transport: inprocess")
    return cfg
