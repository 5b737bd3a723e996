"""The errors about a weights file (:mod:`firmware_py.persistence.weights_file`), in a
module of their own so that the command line can catch them without importing numpy."""

from __future__ import annotations

__all__ = ["WeightsCorrupt", "WeightsError", "WeightsMismatch"]


class WeightsError(Exception):
    """Base class of every error about a weights file.

    The message starts with the source (``"<file>: what is wrong"``).

    Attributes:
        source: the file (or ``"<bytes>"``) the error is about.
        code: a short machine-readable reason, usable in file names (for example
            ``"checksum"``, ``"parse"``, ``"shape"``).
        detail: the message without the leading ``"<source>: "``.
    """

    def __init__(self, message: str, *, source: str = "<bytes>", code: str = "error") -> None:
        super().__init__(message)
        self.source = source
        self.code = code
        prefix = f"{source}: "
        self.detail = message[len(prefix) :] if message.startswith(prefix) else message


class WeightsCorrupt(WeightsError):
    """The data is not a valid version-1 weights document.

    Codes: ``parse`` (not UTF-8 / not JSON / truncated), ``format`` (not an rbfbot weights
    document), ``version`` (unsupported version), ``checksum`` (missing, malformed or wrong
    checksum), ``invalid`` (bad keys, types or shapes), ``nonfinite`` (NaN or infinity).
    """


class WeightsMismatch(WeightsError):
    """The file is intact but does not fit the network it is meant for.

    Codes: ``shape``, ``centres``, ``widths``, ``fingerprint``.
    """
