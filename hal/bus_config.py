"""Bus configuration (config/bus/*.yaml), shared by the HAL (host) and the SIL target.

One file says how the controller reaches its two drives: which transport, which python-can
interface and channel (anything python-can supports: ``remote``, ``socketcan``, ``pcan``,
``kvaser``, ``slcan``, ``virtual`` ...; extra keyword arguments go through untouched), or
which serial port and baud rate; the CAN node IDs and direction signs of the two wheels;
and, in section ``target``, how the SIL target emulating those drives behaves: that
section is the simulator's (:mod:`sim_target.odrive.target_spec`) and skipped here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from firmware_py.core.config import ConfigError, choice, load, resolve, rng
from hal.odrive.can_codec import MAX_NODE_ID
from hal.odrive.firmware import DEFAULT_FW, FW_LINES

#: Section of a bus file read by the SIL target only.
TARGET_SECTION = "target"


@dataclass(frozen=True, slots=True)
class CanSpec:
    #: python-can interface name; nothing interface-specific lives in our code.
    interface: str = "remote"
    #: python-can channel: "auto" (the announced bus, see firmware_py.core.runtime) or a URL
    #: "ws://127.0.0.1:PORT/" for remote, "can0"/"vcan0" for socketcan.
    channel: str = "auto"
    bitrate: int = field(default=1_000_000, metadata=rng(10_000, 8_000_000))
    #: Extra keyword arguments for ``can.Bus(...)``.
    options: dict[str, Any] = field(default_factory=dict)
    #: For ``rbfbot sil``: host a python-can-remote server on this port (127.0.0.1 only)
    #: serving a python-can ``virtual`` bus; 0 = pick a free port.
    remote_server_port: int = field(default=0, metadata=rng(0, 65535))
    #: SocketCAN: pass python-can ``can_filters`` for our two node ids (``node << 5``,
    #: mask 0x7E0), so that the kernel drops every other frame before it reaches Python.
    kernel_filters: bool = True
    #: On connect, ask the drives which firmware line they run (Get_Version) and log it
    #: (a mismatch with ``odrive_fw`` is a warning).
    detect_firmware: bool = False
    #: Real time: what python-can's ``msg.timestamp`` is. ``wall``: ``time.time()`` (the
    #: virtual, remote and socketcan interfaces), so frames are stamped with their receive
    #: time; ``poll``: an interface of its own time base: frames are stamped at the poll.
    rx_timestamps: str = field(default="wall", metadata=choice("wall", "poll"))


@dataclass(frozen=True, slots=True)
class SerialSpec:
    #: Device path; empty = take it from the SIL target (``rbfbot sil``).
    port: str = ""
    baudrate: int = field(default=921_600, metadata=rng(1200, 12_000_000))
    #: The host appends a checksum to every line (the drive's replies then carry one).
    checksums: bool = True
    #: Read timeout for one reply line, s.
    reply_timeout_s: float = field(default=0.2, metadata=rng(0.001, 10.0))


@dataclass(frozen=True, slots=True)
class DriveLimits:
    """Limits the host sets on both drives when it arms them (CAN: Set_Limits; ASCII:
    ``controller.config.vel_limit`` and the current limit, ``motor.config.current_lim`` on
    0.5, ``config.motor.current_soft_max`` on 0.6). 0 and 0 = leave the
    drives' own settings alone; CAN Simple sets the two together, so both or neither.

    Why: in torque control a drive still limits the torque near its velocity limit
    (``enable_torque_mode_vel_limit``: ``|tau| <= (vel_limit - |vel|) * vel_gain``). A
    factory ODrive (vel_limit 2 turns/s, vel_gain 1/6) then delivers about 0.28 Nm at
    walking pace, not what the controller commands, and the input gain identifier
    (``rbf.gain_adapt``) would read the shortfall as a heavier robot.
    """

    #: ``controller.config.vel_limit`` [turns/s]; 0 = leave it.
    vel_limit_turns_s: float = field(default=0.0, metadata=rng(0.0, 1000.0))
    #: The motor's current limit [A] (0.5 ``motor.config.current_lim``, 0.6
    #: ``config.motor.current_soft_max``); 0 = leave it. Check the motor's rating.
    current_limit_a: float = field(default=0.0, metadata=rng(0.0, 1000.0))

    @property
    def pair(self) -> tuple[float, float] | None:
        """(vel_limit [turns/s], current_lim [A]) to set, or None to leave the drives'."""
        if self.vel_limit_turns_s > 0.0 and self.current_limit_a > 0.0:
            return (self.vel_limit_turns_s, self.current_limit_a)
        return None


@dataclass(frozen=True, slots=True)
class BusConfig:
    transport: str = field(default="can", metadata=choice("can", "serial", "inprocess"))
    #: ODrive firmware line of both drives: "0.6" (current) or "0.5" (fw-v0.5.x). The HAL
    #: encodes and decodes CAN Simple with this line's table; the SIL target emulates it.
    odrive_fw: str = field(default=DEFAULT_FW, metadata=choice(*FW_LINES))
    #: CAN node ID (or serial axis number) of the right and the left wheel drive.
    node_ids: tuple[int, int] = (0, 1)
    #: +1, or -1 for a motor mounted so that positive turns roll its wheel backwards.
    directions: tuple[int, int] = (1, -1)
    #: Advance the plant one control period per sync message (SIL only).
    lockstep: bool = True
    connect_timeout_s: float = field(default=3.0, metadata=rng(0.0, 600.0))
    arm_timeout_s: float = field(default=2.0, metadata=rng(0.0, 600.0))
    #: Drive watchdog timeout the host configures / expects, s.
    watchdog_timeout_s: float = field(default=0.1, metadata=rng(0.0, 10.0))
    #: How often the drives send a heartbeat, s, as configured on them
    #: (``can.heartbeat_rate_ms`` / 1000; ODrive's default 0.1): heartbeats of a node
    #: arriving faster come from a second source, a fault. 0 = no rate check. (What the SIL
    #: target sends is set in its section ``target``.)
    heartbeat_period_s: float = field(default=0.1, metadata=rng(0.0, 10.0))
    #: How often the drives send an encoder estimate, s (``can.encoder_rate_ms`` / 1000);
    #: 0 = once per control period (lockstep: one per SYNC). Faster is a fault.
    encoder_period_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    #: Ask the drives for bus voltage/current and Iq this often, s (the supervisor checks
    #: them against the daemon's bounds); 0 = never.
    electrical_poll_s: float = field(default=0.1, metadata=rng(0.0, 60.0))
    #: Limits set on the drives at arming (see :class:`DriveLimits`).
    drive_limits: DriveLimits = DriveLimits()
    can: CanSpec = CanSpec()
    serial: SerialSpec = SerialSpec()

    def validate(self, source: str, prefix: str) -> None:
        for i, d in enumerate(self.directions):
            if d not in (1, -1):
                raise ConfigError(source, f"directions[{i}]", f"{d} is not allowed; use 1 or -1")
        for i, n in enumerate(self.node_ids):
            if not 0 <= n <= MAX_NODE_ID:
                raise ConfigError(source, f"node_ids[{i}]",
                                  f"{n} is out of range; allowed [0, {MAX_NODE_ID}]")
        if self.node_ids[0] == self.node_ids[1]:
            raise ConfigError(source, "node_ids", "the two drives need different node IDs")
        lim = self.drive_limits
        if (lim.vel_limit_turns_s > 0.0) != (lim.current_limit_a > 0.0):
            key = "vel_limit_turns_s" if lim.vel_limit_turns_s <= 0.0 else "current_limit_a"
            raise ConfigError(source, f"drive_limits.{key}",
                              "give both vel_limit_turns_s and current_limit_a (> 0; CAN "
                              "Set_Limits sets the two together), or neither (0 and 0)")


def load_bus(name_or_path: str) -> BusConfig:
    """A bus file: a name in ``bus/`` of the config folders, or a path."""
    return load(BusConfig, resolve(name_or_path, "bus"), ignore={TARGET_SECTION})
