"""How the SIL target's emulated drives behave: section ``target`` of a bus file.

Real drives ignore that section (the HAL skips it, :data:`hal.bus_config.TARGET_SECTION`);
it stands for what a user would set on a board with odrivetool. Every default is a
factory-fresh ODrive's: watchdog off, heartbeat every 100 ms, encoder estimates every
10 ms, position control with passthrough input, ASCII checksums optional. Our own SIL bus
files (``config/bus/can_remote.yaml``, ``serial_pty.yaml``) set what the daemon needs
(torque control, the watchdog, an encoder estimate every control period), the way a user
configures a board.

The firmware line (``odrive_fw``) is a top-level key of the bus file, shared with the HAL.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_py.core.config import build, choice, read_yaml, resolve, rng
from hal.bus_config import TARGET_SECTION

__all__ = ["CONTROL_MODES", "INPUT_MODES", "TargetSpec", "load_target_spec"]

CONTROL_MODES = ("voltage", "torque", "velocity", "position")
"""Names of ``controller.config.control_mode`` values 0..3, for ``control_mode``."""
INPUT_MODES = ("inactive", "passthrough", "vel_ramp", "pos_filter", "mix_channels",
               "trap_traj", "torque_ramp", "mirror", "tuning")
"""Names of ``controller.config.input_mode`` values 0..8, for ``input_mode``."""


@dataclass(frozen=True, slots=True)
class TargetSpec:
    """How the SIL target's emulated drives behave (section ``target`` of a bus file; real
    drives ignore it). Defaults are a factory-fresh ODrive's."""

    #: ``axis.config.watchdog_timeout`` [s] (used only when the watchdog is enabled).
    watchdog_timeout_s: float = field(default=0.1, metadata=rng(0.0, 10.0))
    #: ``axis.config.enable_watchdog``; off on a factory-fresh ODrive.
    watchdog_enabled: bool = False
    #: ``can.heartbeat_rate_ms`` / 1000 [s]; 0 = no cyclic heartbeats.
    heartbeat_period_s: float = field(default=0.1, metadata=rng(0.0, 10.0))
    #: ``can.encoder_rate_ms`` / 1000 [s]: cyclic encoder estimates; 0 = one per control
    #: period (what our daemon wants). Lockstep sends one per SYNC whatever this says.
    encoder_period_s: float = field(default=0.01, metadata=rng(0.0, 10.0))
    #: 0.6 cyclic messages, off (0) by default as on the board [s]: Get_Error, Get_Iq,
    #: Get_Temperature, Get_Bus_Voltage_Current, Get_Torques, Get_Powers.
    error_period_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    iq_period_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    temperature_period_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    bus_voltage_period_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    torques_period_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    powers_period_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    transport_delay_s: float = field(default=0.0, metadata=rng(0.0, 1.0))
    #: ``controller.config.control_mode`` / ``input_mode`` at power-up.
    control_mode: str = field(default="position", metadata=choice(*CONTROL_MODES))
    input_mode: str = field(default="passthrough", metadata=choice(*INPUT_MODES))
    #: ``controller.config.pos_gain`` [(turns/s)/turn], ``vel_gain`` [Nm/(turn/s)],
    #: ``vel_integrator_gain`` [Nm/turn] (ODrive's defaults 20, 1/6, 1/3).
    pos_gain: float = field(default=20.0, metadata=rng(0.0, 10_000.0))
    vel_gain_nm_per_turn_s: float = field(default=1.0 / 6.0, metadata=rng(0.0, 100.0))
    vel_integrator_gain_nm_per_turn: float = field(default=1.0 / 3.0,
                                                   metadata=rng(0.0, 1000.0))
    #: ``controller.config.vel_limit`` [turns/s] (ODrive's default 2).
    vel_limit_turns_s: float = field(default=2.0, metadata=rng(0.001, 1000.0))
    #: ``controller.config.vel_ramp_rate`` [turns/s^2] (VEL_RAMP) and ``torque_ramp_rate``
    #: [Nm/s] (TORQUE_RAMP).
    vel_ramp_rate_turns_s2: float = field(default=1.0, metadata=rng(0.0, 10_000.0))
    torque_ramp_rate_nm_s: float = field(default=0.01, metadata=rng(0.0, 10_000.0))
    #: ``trap_traj.config.vel_limit`` [turns/s], ``accel_limit`` / ``decel_limit``
    #: [turns/s^2] (TRAP_TRAJ).
    traj_vel_limit_turns_s: float = field(default=2.0, metadata=rng(0.001, 1000.0))
    traj_accel_limit_turns_s2: float = field(default=0.5, metadata=rng(0.001, 10_000.0))
    traj_decel_limit_turns_s2: float = field(default=0.5, metadata=rng(0.001, 10_000.0))
    #: ``controller.config.input_filter_bandwidth`` [1/s] (POS_FILTER).
    input_filter_bandwidth_hz: float = field(default=2.0, metadata=rng(0.0, 10_000.0))
    #: How long a calibration-type state lasts before the axis is IDLE again [s].
    calibration_time_s: float = field(default=0.2, metadata=rng(0.0, 60.0))
    #: Serial number of the right axis' drive (the left one is this + 1), 48 bits: what
    #: 0.6 discovery (Address) reports.
    serial_number: int = field(default=0x3A5F_0000_1000, metadata=rng(1, (1 << 48) - 2))
    #: ASCII: drop lines without a checksum (the firmware never requires one).
    require_checksums: bool = False
    #: Refuse a second master (our extension, not ODrive's): a command pattern no single
    #: master sends (``sim_target/frontends/master_guard.py``) disarms both drives with a
    #: latched error until Clear_Errors / ``sc`` (docs/odrive.md, "One master").
    single_master: bool = True


def load_target_spec(name_or_path: str) -> TargetSpec:
    """The ``target`` section of a bus file (a name in ``bus/`` or a path); defaults when
    the file has none."""
    path = resolve(name_or_path, "bus")
    section = read_yaml(path).get(TARGET_SECTION)
    return build(TargetSpec, section, str(path), TARGET_SECTION)
