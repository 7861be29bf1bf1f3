"""Line protocol between the host and a servo controller (e.g. an Arduino driving PWM servos).

Transport
---------
Serial, 115200 baud, 8N1, no flow control. ASCII lines ending in ``\\n`` (a preceding ``\\r`` is
ignored). Fields are separated by one space. At most ``MAX_LINE_BYTES`` bytes per line.

Host lines carry a sequence number ``seq`` (decimal, 0 for the handshake, then +1 per line,
wrapping at 65536) and end with ``*HH``: the XOR of every byte before the ``*``, two upper-case
hex digits (the NMEA 0183 checksum).

Host -> controller
------------------
``H <seq> <version> <channels> <pwm_hz>*HH``
    Handshake. ``version`` is ``PROTOCOL_VERSION``; ``channels`` the number of servos; ``pwm_hz``
    the PWM frame rate (50). The controller resets its state and answers ``A <seq> <version>
    <channels>`` or an error (``VERSION`` if it speaks another version, ``RANGE`` if it has fewer
    channels).
``L <seq> <channel> <min_us> <max_us>*HH``
    Limits of one channel (1-based), sent once per channel after the handshake. The controller does
    not clamp: it refuses (``RANGE``) any later pulse outside them, so the limits are enforced
    twice (host and controller). The host checks them before writing any ``P`` line.
``P <seq> <us_1> ... <us_n>*HH``
    Pulse widths [integer microseconds], one per channel, applied from the next 50 Hz PWM frame
    (the latest ``P`` wins when several arrive within one frame).
``S <seq>*HH``
    Stop: hold the last pulses, accept no ``P`` until a new handshake. Sent at the end of a stream
    and, best effort, after any error.

Controller -> host
------------------
``A <seq> [payload]``
    Acknowledgement of the host line ``seq`` (handshake payload: ``<version> <channels>``).
``E <seq> <code> <text>``
    Error for the line ``seq`` (``-1`` if unreadable). ``code`` is one of :class:`ErrorCode`. The
    controller keeps the last valid pulses; the host stops streaming.

Flow
----
Stop-and-wait: the host sends one line and waits for its ``A`` before the next one (at 115200
baud a ``P`` line and its ``A`` take about 3 ms, well inside a 10 ms control period). No ``A``
within the acknowledgement timeout means the peer is lost: the host stops sending and closes the
port. A controller should also stop (hold or detach) when no ``P`` arrives for several PWM frames.

Example::

    H 0 1 4 50*78                ->  A 0 1 4
    L 1 1 892 2108*74            ->  A 1
    ...                              (L 2 .. L 4)
    P 5 1500 1500 1500 1500*45   ->  A 5
    S 6*45                       ->  A 6
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = [
    "MAX_LINE_BYTES",
    "PROTOCOL_VERSION",
    "ErrorCode",
    "ProtocolError",
    "Reply",
    "checksum",
    "encode_handshake",
    "encode_limits",
    "encode_pulses",
    "encode_stop",
    "parse_reply",
]

PROTOCOL_VERSION = 1
MAX_LINE_BYTES = 96
SEQ_MODULUS = 65536
_CHECKSUM_DIGITS = 2


class ErrorCode(enum.Enum):
    """Error codes of the controller's ``E`` reply."""

    CHECKSUM = "CHECKSUM"
    PARSE = "PARSE"
    SEQ = "SEQ"
    RANGE = "RANGE"
    STATE = "STATE"
    VERSION = "VERSION"


class ProtocolError(Exception):
    """A reply that does not follow the protocol."""


@dataclass(frozen=True)
class Reply:
    """A parsed controller line.

    Attributes
    ----------
    kind : str
        ``"A"`` (acknowledgement) or ``"E"`` (error).
    seq : int
    payload : tuple of str
        Remaining fields (for ``E``: the code then the words of the text).
    """

    kind: str
    seq: int
    payload: tuple[str, ...]

    @property
    def error_code(self) -> ErrorCode | None:
        """The error code of an ``E`` reply (None for ``A`` or an unknown code)."""
        if self.kind != "E" or not self.payload:
            return None
        try:
            return ErrorCode(self.payload[0])
        except ValueError:
            return None


def checksum(body: str) -> str:
    """XOR of the ASCII bytes of ``body``, as two upper-case hex digits."""
    x = 0
    for b in body.encode("ascii"):
        x ^= b
    return f"{x:0{_CHECKSUM_DIGITS}X}"


def _line(body: str) -> bytes:
    out = f"{body}*{checksum(body)}\n".encode("ascii")
    if len(out) > MAX_LINE_BYTES:
        raise ProtocolError(f"line longer than {MAX_LINE_BYTES} bytes: {out!r}")
    return out


def encode_handshake(seq: int, channels: int, pwm_hz: int) -> bytes:
    """``H`` line."""
    return _line(f"H {seq} {PROTOCOL_VERSION} {channels} {pwm_hz}")


def encode_limits(seq: int, channel: int, min_us: int, max_us: int) -> bytes:
    """``L`` line (channel is 1-based)."""
    return _line(f"L {seq} {channel} {min_us} {max_us}")


def encode_pulses(seq: int, pulses_us: Sequence[int]) -> bytes:
    """``P`` line; pulses must already be checked integers [us]."""
    return _line("P " + str(seq) + " " + " ".join(str(int(p)) for p in pulses_us))


def encode_stop(seq: int) -> bytes:
    """``S`` line."""
    return _line(f"S {seq}")


def parse_reply(raw: bytes) -> Reply:
    """Parse a controller line (``A ...`` or ``E ...``).

    Raises
    ------
    ProtocolError
        Not ASCII, unknown kind, missing or non-integer sequence number.
    """
    try:
        text = raw.decode("ascii").rstrip("\r\n")
    except UnicodeDecodeError:
        raise ProtocolError(f"non-ASCII reply {raw!r}") from None
    parts = text.split(" ")
    if len(parts) < 2 or parts[0] not in ("A", "E"):
        raise ProtocolError(f"malformed reply {text!r} (expected 'A <seq> ...' or 'E <seq> <code> <text>')")
    try:
        seq = int(parts[1])
    except ValueError:
        raise ProtocolError(f"malformed sequence number in reply {text!r}") from None
    return Reply(kind=parts[0], seq=seq, payload=tuple(parts[2:]))
