"""Encoding messages into CAN Simple frames and decoding received frames into messages.

A frame is ``(arbitration_id, data)``; the firmware line ``fw`` selects the command-id
table (:data:`~hal.odrive.can_codec.layouts.TABLES`). The rules at frame level:

* Accepted data lengths (DLC): every message has a natural payload length ``n``.
  :func:`decode` accepts ``n`` and also 8, because 0.5-era senders and ODrive's own DBC
  pad every frame to 8 bytes; padding bytes are ignored. Clear_Errors and Reboot accept
  DLC 0 on both lines (the 0.5 form; identify / action 0). Messages without a modelled
  payload accept any DLC 0..8, as the firmware reads nothing from them.
* An RTR frame, or (since firmware 0.5.5) an empty data frame, on a requestable ID asks
  the drive to answer on the same ID: :func:`decode` returns a :class:`Request`.
* SYNC (ID 0x080, u32 sequence number, DLC 4) is bus-wide: decoded with node id
  :data:`~hal.odrive.can_codec.ids.BROADCAST_NODE`.

Every problem raises :class:`~hal.odrive.codec_errors.FrameError`; :func:`decode` raises
nothing else for any bytes.
"""

from __future__ import annotations

import struct
from typing import Final, TypeAlias

from hal.odrive.can_codec.ids import (
    BROADCAST_NODE,
    MAX_ARBITRATION_ID,
    SYNC_ID,
    Cmd,
    arbitration_id,
    check_node_id,
)
from hal.odrive.can_codec.layouts import COMMAND_OF_CLASS, REQUESTABLE_BY_LINE, TABLES
from hal.odrive.can_codec.messages import CanMessage, Opaque, Request, Sync
from hal.odrive.codec_errors import FrameError
from hal.odrive.firmware import DEFAULT_FW

__all__ = ["decode", "decode_sync", "encode", "encode_request", "encode_sync"]

_Buf: TypeAlias = bytes | bytearray | memoryview
_EMPTY: Final = b""
_SYNC_STRUCT: Final = struct.Struct("<I")
_MAX_DLC: Final = 8


# --------------------------------------------------------------------------- encode


def encode_sync(seq: int) -> tuple[int, bytes]:
    """Encode our SYNC frame: returns ``(SYNC_ID, 4 bytes u32 seq little-endian)``.

    ``seq`` must be 0..2**32-1 (callers wrap it), else :class:`FrameError` ``"range"``.
    """
    try:
        return SYNC_ID, _SYNC_STRUCT.pack(seq)
    except struct.error as exc:
        raise FrameError("range", f"sync seq {seq!r}: {exc}") from None


def _opaque_data(msg: Opaque, fw: str) -> tuple[int, bytes]:
    """The command id and data of an :class:`Opaque` message of line ``fw``."""
    cmd = msg.cmd
    if (not isinstance(cmd, int) or cmd not in TABLES[fw]
            or TABLES[fw][cmd].cls is not Opaque):
        raise FrameError("type", f"cmd {cmd!r:.20} is not an opaque message on {fw}")
    if not isinstance(msg.data, bytes | bytearray | memoryview):
        raise FrameError("type", f"Opaque data must be bytes, not {type(msg.data).__name__}")
    data = bytes(msg.data)
    if len(data) > _MAX_DLC:
        raise FrameError("range", f"Opaque data of {len(data)} bytes (classic CAN: 0..8)")
    return cmd, data


def encode(node_id: int, msg: CanMessage, fw: str = DEFAULT_FW) -> tuple[int, bytes]:
    """Encode ``msg`` for axis ``node_id`` on firmware line ``fw``; returns
    ``(arbitration_id, data)``.

    ``data`` has the message's natural length (0.5 replies padded to 8, as the firmware
    sends them). For :class:`Sync` ``node_id`` is ignored and the ID is ``SYNC_ID``.
    Raises :class:`FrameError` with reason ``"node"``, ``"range"``, ``"non_finite"`` or
    ``"type"`` (also for a message the line ``fw`` does not have).
    """
    if type(msg) is Sync:
        return encode_sync(msg.seq)
    commands = COMMAND_OF_CLASS.get(fw)
    if commands is None:
        raise FrameError("type", f"unknown firmware line {fw!r}")
    if type(msg) is Opaque:
        cmd, data = _opaque_data(msg, fw)
    else:
        cmd_opt = commands.get(type(msg))
        if cmd_opt is None:
            raise FrameError("type", f"cannot encode {type(msg).__name__} for firmware {fw}")
        cmd = cmd_opt
        try:
            data = TABLES[fw][cmd].payload.pack(msg)
        except (struct.error, OverflowError) as exc:
            raise FrameError("range", f"{type(msg).__name__}: {exc}") from None
        except (TypeError, AttributeError) as exc:
            raise FrameError("type", f"{type(msg).__name__}: {exc}") from None
    check_node_id(node_id)
    return (node_id << 5) | cmd, data


def encode_request(node_id: int, cmd: int, fw: str = DEFAULT_FW) -> tuple[int, bytes]:
    """Build a request for message ``cmd`` on line ``fw``: returns ``(arbitration_id, b"")``.

    Send it as an RTR frame (or, for firmware >= 0.5.5, as an empty data frame). ``cmd``
    must be requestable on the line, else :class:`FrameError` ``"rtr"``.
    """
    if cmd not in REQUESTABLE_BY_LINE.get(fw, frozenset()):
        raise FrameError("rtr", f"cmd 0x{int(cmd):02X} cannot be requested on firmware {fw}")
    return arbitration_id(node_id, cmd), _EMPTY


# --------------------------------------------------------------------------- decode


def decode_sync(data: _Buf) -> Sync:
    """Decode the payload of a SYNC frame (exactly 4 bytes) to :class:`Sync`."""
    if len(data) != _SYNC_STRUCT.size:
        raise FrameError("dlc", f"Sync needs DLC 4, got {len(data)}")
    return Sync(_SYNC_STRUCT.unpack_from(data)[0])


def decode(
    arbitration_id: int, data: _Buf, is_remote: bool = False, fw: str = DEFAULT_FW,
) -> tuple[int, CanMessage | Request]:
    """Decode one received frame of firmware line ``fw``; returns ``(node_id, message)``.

    ``message`` is a payload dataclass, or a :class:`Request` for an RTR frame / empty data
    frame on a requestable ID (a requestable ID with a full payload decodes as the reply).
    SYNC frames return ``(BROADCAST_NODE, Sync(seq))``.

    Raises :class:`FrameError` with reason ``"unknown_id"``, ``"dlc"``, ``"non_finite"``
    or ``"rtr"``; never any other exception for any bytes.
    """
    if arbitration_id == SYNC_ID:
        if is_remote:
            raise FrameError("rtr", "RTR on the SYNC id")
        return BROADCAST_NODE, decode_sync(data)
    if not 0 <= arbitration_id <= MAX_ARBITRATION_ID:
        raise FrameError("unknown_id", f"arbitration id {arbitration_id!r} is not 11-bit")
    table = TABLES.get(fw)
    if table is None:
        raise FrameError("unknown_id", f"unknown firmware line {fw!r}")
    cmd = arbitration_id & 0x1F
    node_id = arbitration_id >> 5
    layout = table.get(cmd)
    if layout is None:
        raise FrameError("unknown_id", f"cmd id 0x{cmd:02X} (node {node_id}) on firmware {fw}")
    n = len(data)
    if is_remote or (n == 0 and layout.requestable):
        if not layout.requestable:
            raise FrameError("rtr", f"cmd id 0x{cmd:02X} cannot be requested on {fw}")
        return node_id, Request(node_id, Cmd(cmd))
    if not layout.fmt:  # no payload modelled: the firmware ignores whatever is there
        if n > _MAX_DLC:
            raise FrameError("dlc", f"cmd id 0x{cmd:02X} with DLC {n} (classic CAN: 0..8)")
    else:
        size = layout.size
        if n != size and n != _MAX_DLC and n not in layout.extra_dlcs:
            ok = sorted({size, _MAX_DLC} | layout.extra_dlcs)
            raise FrameError("dlc", f"cmd id 0x{cmd:02X} with DLC {n}, want one of {ok}")
    return node_id, layout.payload.unpack(cmd, bytes(data))
