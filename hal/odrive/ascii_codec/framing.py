"""ASCII line framing: checksums, framing a line to send, splitting received bytes into lines.

A line is ``command *checksum ; comment`` ended by ``\\r``, ``\\n`` or ``!``, at most
:data:`MAX_LINE` (256) characters, *not* counting the terminator. The checksum is optional:
the XOR of every byte before ``*``, written in decimal. A line with a wrong checksum is
dropped. Host commands end with ``\\n`` (:func:`frame_line`), drive replies with ``\\r\\n``
(:func:`frame_reply`). :class:`LineReader` splits and validates received bytes in either
direction.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from hal.odrive.codec_errors import LineError

__all__ = ["MAX_LINE", "Line", "LineReader", "checksum", "frame_line", "frame_reply"]

MAX_LINE: Final = 256
"""Maximum characters in a line, excluding its terminator."""


def checksum(payload: bytes) -> int:
    """XOR of all bytes of ``payload`` (0..255); written in decimal after ``*``."""
    c = 0
    for b in payload:
        c ^= b
    return c


# printable ASCII except the terminators and the checksum / comment markers
_FRAMEABLE_RE: Final = re.compile(r"[\x20-\x7e]*")
_FORBIDDEN_IN_TEXT: Final = frozenset("\r\n!*;")


def _frame(text: str, with_checksum: bool, what: str, terminator: bytes) -> bytes:
    """``text[*checksum]`` + ``terminator``; ``what`` names the line in errors."""
    if _FRAMEABLE_RE.fullmatch(text) is None or not _FORBIDDEN_IN_TEXT.isdisjoint(text):
        raise LineError("format", f"cannot frame {text!r}")
    raw = text.encode("ascii")
    if with_checksum:
        raw = b"%s*%d" % (raw, checksum(raw))
    if len(raw) > MAX_LINE:
        raise LineError("format", f"{what} of {len(raw)} characters exceeds {MAX_LINE}")
    return raw + terminator


def frame_line(command: str, with_checksum: bool = True) -> bytes:
    """Frame a host command: ``command[*checksum]\\n`` as bytes.

    Example: ``frame_line("c 0 0.15")`` -> ``b"c 0 0.15*73\\n"`` (checksum = XOR of the
    bytes of ``"c 0 0.15"``). Raises :class:`LineError` (``"format"``) if ``command``
    contains non-printable/non-ASCII characters, a terminator, ``*`` or ``;``, or the
    framed line would exceed :data:`MAX_LINE`.
    """
    return _frame(command, with_checksum, "line", b"\n")


def frame_reply(text: str, with_checksum: bool) -> bytes:
    """Frame a drive reply: ``text[*checksum]\\r\\n`` as bytes.

    Add the checksum iff the request carried one. Raises :class:`LineError` like
    :func:`frame_line`.
    """
    return _frame(text, with_checksum, "reply", b"\r\n")


@dataclass(frozen=True, slots=True)
class Line:
    """One accepted line from :class:`LineReader`.

    ``text``: the command/reply with checksum, comment and surrounding whitespace removed.
    ``checksummed``: the line carried a (valid) checksum, so a reply must carry one too.
    ``value`` / ``error``: set only when the reader has a ``parse`` function: the parsed
    value, or the :class:`LineError` it raised (such lines count as malformed but are still
    yielded so that the drive can send an error reply).
    """

    text: str
    checksummed: bool
    value: object = None
    error: LineError | None = None


_TERMINATOR_RE: Final = re.compile(rb"[\r\n!]")
# anything but printable ASCII and tab is garbage
_GARBAGE_RE: Final = re.compile(rb"[^\x20-\x7e\t]")


class LineReader:
    """Incremental line splitter/validator for either direction of the ASCII protocol.

    :meth:`feed` takes raw bytes as they arrive and returns the complete, valid lines as
    :class:`Line` objects. It never raises on bad input; problems are counted:

    * ``lines_ok``: lines accepted (and, with ``parse``, parsed);
    * ``malformed``: total of the following rejected lines;
    * ``overlong``: more than ``max_line`` characters before a terminator; the rest of the
      line up to the next terminator is discarded (resynchronisation);
    * ``garbage``: bytes that are not printable ASCII (or tab);
    * ``bad_checksum``: checksum present but wrong or not a decimal 0..255;
    * ``missing_checksum``: no checksum although ``require_checksum`` is set;
    * ``unparsable``: empty command before a checksum, or ``parse`` raised LineError.

    Empty lines (e.g. between ``\\r`` and ``\\n``) and comment-only lines are skipped
    without being counted.

    ``parse`` (optional) is applied to each accepted line's text, e.g. ``parse_command``
    on the drive side; only :class:`LineError` is caught.
    """

    __slots__ = (
        "require_checksum",
        "max_line",
        "parse",
        "lines_ok",
        "malformed",
        "overlong",
        "garbage",
        "bad_checksum",
        "missing_checksum",
        "unparsable",
        "_buf",
        "_discarding",
    )

    def __init__(
        self,
        require_checksum: bool = False,
        max_line: int = MAX_LINE,
        parse: Callable[[str], object] | None = None,
    ) -> None:
        self.require_checksum = require_checksum
        self.max_line = max_line
        self.parse = parse
        self.lines_ok = 0
        self.malformed = 0
        self.overlong = 0
        self.garbage = 0
        self.bad_checksum = 0
        self.missing_checksum = 0
        self.unparsable = 0
        self._buf = bytearray()
        self._discarding = False

    @property
    def pending(self) -> int:
        """Bytes buffered waiting for a terminator."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop any partial line (counters are kept)."""
        self._buf.clear()
        self._discarding = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[Line]:
        """Add received bytes; return the lines completed by them (possibly none)."""
        buf = self._buf
        buf += data
        out: list[Line] = []
        search = _TERMINATOR_RE.search
        start = 0
        while True:
            m = search(buf, start)
            if m is None:
                break
            end = m.start()
            if self._discarding:
                self._discarding = False  # end of an overlong line: resynchronised
            elif end > start:
                line = self._accept(bytes(buf[start:end]))
                if line is not None:
                    out.append(line)
            start = end + 1
        if start:
            del buf[:start]
        if len(buf) > self.max_line:
            if not self._discarding:
                self._reject_overlong()
                self._discarding = True
            buf.clear()
        return out

    def _reject_overlong(self) -> None:
        self.overlong += 1
        self.malformed += 1

    def _accept(self, raw: bytes) -> Line | None:
        if len(raw) > self.max_line:
            self._reject_overlong()
            return None
        if _GARBAGE_RE.search(raw) is not None:
            self.garbage += 1
            self.malformed += 1
            return None
        text = raw.decode("ascii")
        semi = text.find(";")
        if semi >= 0:
            text = text[:semi]
        star = text.find("*")
        if star >= 0:
            body = text[:star]
            digits = text[star + 1 :].strip()
            if (
                not digits.isdigit()
                or len(digits) > 3
                or int(digits) != checksum(body.encode("ascii"))
            ):
                self.bad_checksum += 1
                self.malformed += 1
                return None
            checksummed = True
        else:
            if self.require_checksum and text.strip():
                self.missing_checksum += 1
                self.malformed += 1
                return None
            body = text
            checksummed = False
        body = body.strip()
        if not body:
            if checksummed:
                self.unparsable += 1
                self.malformed += 1
            return None
        if self.parse is None:
            self.lines_ok += 1
            return Line(body, checksummed)
        try:
            value = self.parse(body)
        except LineError as exc:
            self.unparsable += 1
            self.malformed += 1
            return Line(body, checksummed, None, exc)
        self.lines_ok += 1
        return Line(body, checksummed, value)
