"""A fault-injecting link between the controller and the SIL target, on CAN or serial.

From a seeded schedule (a YAML file, :class:`LinkFaultsConfig`) the link drops, delays,
duplicates, reorders and corrupts frames (CAN) or bytes (serial), truncates lines, injects
foreign frames and cuts the link for a while. The decisions are a pure function of the
seed and the traffic (:class:`LinkFaults`); the relays only move what it decides:

* :class:`CanFaultRelay` bridges two python-can buses (the host's and the target's, each
  its own python-can-remote server), one thread per direction;
* :class:`SerialFaultRelay` puts a pty of its own in front of the target's pty.

Used by ``rbfbot sil --faults FILE`` and by the fault campaign (``make faults``). Example::

    seed: 7
    rules:
      - {kind: drop, rate: 0.01}                       # 1 % of frames, both directions
      - {kind: corrupt, rate: 0.005, direction: to_host}
      - {kind: delay, rate: 0.02, delay_s: 0.003}
      - {kind: cut, start_s: 2.0, duration_s: 0.3}     # the link is gone for 0.3 s
      - {kind: inject, rate: 0.01, direction: to_host} # a foreign frame after this one
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import os
import pty
import random
import select
import threading
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from firmware_py.core.config import build, choice, load, rng

__all__ = ["CanFaultRelay", "LinkFaults", "LinkFaultsConfig", "LinkStats", "SerialFaultRelay",
           "load_link_faults"]

KINDS = ("drop", "delay", "duplicate", "reorder", "corrupt", "truncate", "inject", "cut")
DIRECTIONS = ("both", "to_target", "to_host")


@dataclass(frozen=True, slots=True)
class FaultRule:
    """One kind of fault, applied to each frame (CAN) or line (serial) with ``rate``."""

    kind: str = field(metadata=choice(*KINDS))
    #: Probability per frame or line, in [0, 1] (``cut`` ignores it).
    rate: float = field(default=0.0, metadata=rng(0.0, 1.0))
    direction: str = field(default="both", metadata=choice(*DIRECTIONS))
    #: Active from this link time on, s.
    start_s: float = field(default=0.0, metadata=rng(0.0, 1e6))
    #: ... until this one (0 = to the end), s; ``cut``: ``start_s + duration_s``.
    end_s: float = field(default=0.0, metadata=rng(0.0, 1e6))
    #: ``cut``: how long the link is gone, s.
    duration_s: float = field(default=0.0, metadata=rng(0.0, 1e6))
    #: ``delay``: extra latency, s; ``reorder``: how long a frame is held back.
    delay_s: float = field(default=0.002, metadata=rng(0.0, 10.0))


@dataclass(frozen=True, slots=True)
class LinkFaultsConfig:
    seed: int = field(default=0, metadata=rng(0, 2**63 - 1))
    rules: tuple[FaultRule, ...] = ()


def load_link_faults(path: str | Path) -> LinkFaultsConfig:
    """A link-fault schedule file (raises ConfigError, naming the file and the key)."""
    return load(LinkFaultsConfig, Path(path))


@dataclass(slots=True)
class LinkStats:
    """What the link did, per kind (and what it passed through)."""

    passed: int = 0
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))

    def as_dict(self) -> dict[str, int]:
        return {"passed": self.passed, **self.counts}


class LinkFaults:
    """The decisions: for one frame going ``direction`` at link time ``t_s``, what to
    deliver and when. Pure apart from its seeded generator, so one seed and one traffic give
    one outcome. Frames are ``bytes`` (a serial line, or a CAN frame's data)."""

    def __init__(self, cfg: LinkFaultsConfig) -> None:
        self.cfg = cfg
        self.rng = random.Random(cfg.seed)
        self.stats = LinkStats()
        self._lock = threading.Lock()

    def _active(self, r: FaultRule, direction: str, t_s: float) -> bool:
        if r.direction not in ("both", direction):
            return False
        if r.kind == "cut":
            return r.start_s <= t_s < r.start_s + r.duration_s
        return t_s >= r.start_s and (r.end_s <= 0.0 or t_s < r.end_s)

    def decide(self, data: bytes, direction: str, t_s: float
               ) -> list[tuple[float, bytes, bool]]:
        """``[(delay_s, payload, foreign)]`` to deliver (empty: dropped). ``foreign``
        marks an injected frame that is not from either side."""
        with self._lock:
            out: list[tuple[float, bytes, bool]] = [(0.0, data, False)]
            for r in self.cfg.rules:
                if not self._active(r, direction, t_s):
                    continue
                if r.kind == "cut":
                    self.stats.counts["cut"] += 1
                    return []
                if self.rng.random() >= r.rate:
                    continue
                self.stats.counts[r.kind] += 1
                if r.kind == "drop":
                    return []
                delay, payload, _ = out[0]
                if r.kind == "delay":
                    out[0] = (delay + r.delay_s, payload, False)
                elif r.kind == "reorder":  # held back: the next frames overtake it
                    out[0] = (delay + max(r.delay_s, 1e-4), payload, False)
                elif r.kind == "duplicate":
                    out.append((delay, payload, False))
                elif r.kind == "corrupt" and payload:
                    b = bytearray(payload)
                    i = self.rng.randrange(len(b))
                    b[i] ^= 1 << self.rng.randrange(8)
                    out[0] = (delay, bytes(b), False)
                elif r.kind == "truncate" and len(payload) > 1:
                    out[0] = (delay, payload[: self.rng.randrange(1, len(payload))], False)
                elif r.kind == "inject":
                    junk = bytes(self.rng.randrange(256) for _ in range(max(1, len(payload))))
                    out.append((delay, junk, True))
            self.stats.passed += 1
            return out


class _Pump:
    """One direction of a relay: frames in, decisions applied, frames out on time."""

    def __init__(self, faults: LinkFaults, direction: str, t0: float) -> None:
        self.faults = faults
        self.direction = direction
        self.t0 = t0
        self._held: list[tuple[float, int, Any]] = []
        self._seq = itertools.count()

    def push(self, item: Any, data: bytes, make: Any) -> None:
        now = time.monotonic()
        for delay, payload, foreign in self.faults.decide(data, self.direction, now - self.t0):
            heapq.heappush(self._held, (now + delay, next(self._seq), make(item, payload,
                                                                           foreign)))

    def due(self) -> list[Any]:
        now, out = time.monotonic(), []
        while self._held and self._held[0][0] <= now:
            out.append(heapq.heappop(self._held)[2])
        return out

    def wait_s(self, default: float) -> float:
        if not self._held:
            return default
        return max(0.0, min(default, self._held[0][0] - time.monotonic()))


class CanFaultRelay:
    """Bridges ``host_channel`` and ``target_channel`` (python-can ``remote`` buses) with
    ``faults``; a context manager that starts and stops its two threads. An injected frame
    is a copy of the frame with random data and the arbitration ID of another node
    (``foreign_node``), as a second master or a stray device would send."""

    def __init__(self, host_channel: str, target_channel: str, faults: LinkFaults,
                 foreign_node: int = 0x3E, interface: str = "remote") -> None:
        self.faults = faults
        self.foreign_node = foreign_node
        self._buses = (can.Bus(interface=interface, channel=host_channel),
                       can.Bus(interface=interface, channel=target_channel))
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def _make(self, msg: can.Message, data: bytes, foreign: bool) -> can.Message:
        arb = msg.arbitration_id
        if foreign:
            arb = (self.foreign_node << 5) | (arb & 0x1F)
        return can.Message(arbitration_id=arb, data=data[:8], is_extended_id=False,
                           is_remote_frame=msg.is_remote_frame and not foreign,
                           dlc=len(data[:8]) if not msg.is_remote_frame else msg.dlc)

    def _run(self, src: can.BusABC, dst: can.BusABC, direction: str) -> None:
        pump = _Pump(self.faults, direction, time.monotonic())
        while not self._stop.is_set():
            try:
                msg = src.recv(pump.wait_s(0.02))
            except Exception:  # noqa: BLE001 - a lost server ends the relay, quietly
                return
            if msg is not None and not msg.is_error_frame:
                pump.push(msg, bytes(msg.data), self._make)
            for out in pump.due():
                with contextlib.suppress(Exception):
                    dst.send(out)

    def __enter__(self) -> CanFaultRelay:
        host, target = self._buses
        for src, dst, d in ((host, target, "to_target"), (target, host, "to_host")):
            th = threading.Thread(target=self._run, args=(src, dst, d), daemon=True,
                                  name=f"rbfbot-link-{d}")
            th.start()
            self._threads.append(th)
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(5.0)
        for b in self._buses:
            with contextlib.suppress(Exception):
                b.shutdown()


class SerialFaultRelay:
    """A pty of its own (``host_port``, for the HAL) relayed line by line to the target's
    pty ``target_port`` with ``faults``; a context manager."""

    def __init__(self, target_port: str, faults: LinkFaults) -> None:
        self.faults = faults
        self._target = os.open(target_port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self._master, slave = pty.openpty()
        tty.setraw(slave)
        self.host_port = os.ttyname(slave)
        self._slave = slave
        os.set_blocking(self._master, False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="rbfbot-link-pty")

    @staticmethod
    def _make(_item: Any, data: bytes, _foreign: bool) -> bytes:
        return data

    def _run(self) -> None:
        t0 = time.monotonic()
        pumps = {self._master: (_Pump(self.faults, "to_target", t0), self._target),
                 self._target: (_Pump(self.faults, "to_host", t0), self._master)}
        bufs = {self._master: b"", self._target: b""}
        while not self._stop.is_set():
            wait = min(p.wait_s(0.02) for p, _ in pumps.values())
            try:
                ready, _, _ = select.select(list(pumps), [], [], wait)
            except (OSError, ValueError):
                return
            for fd in ready:
                try:
                    chunk = os.read(fd, 4096)
                except BlockingIOError:
                    continue
                except OSError:
                    return
                bufs[fd] += chunk
                pump = pumps[fd][0]
                while b"\n" in bufs[fd]:
                    line, bufs[fd] = bufs[fd].split(b"\n", 1)
                    pump.push(None, line + b"\n", self._make)
            for pump, dst in pumps.values():
                for data in pump.due():
                    with contextlib.suppress(OSError):
                        os.write(dst, data)

    def __enter__(self) -> SerialFaultRelay:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5.0)
        for fd in (self._master, self._slave, self._target):
            with contextlib.suppress(OSError):
                os.close(fd)


def config_from(data: dict[str, Any], source: str = "<faults>") -> LinkFaultsConfig:
    """A schedule from plain data (tests, the campaign)."""
    return build(LinkFaultsConfig, data, source)
