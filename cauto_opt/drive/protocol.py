"""Line protocol between the host and a servo controller (e.g. an Arduino driving PWM servos).

Transport
---------
Serial, 115200 baud, 8N1, no flow control. ASCII lines ending in ``\\n`` (a preceding ``\\r`` is
ignored). Fields are separated by one space. At most ``MAX_LINE_BYTES`` bytes per line.

Every line, in both directions, ends with ``*HH`` before its line end: the XOR of every byte before the ``*``, as two
upper-case hex digits (the NMEA 0183 checksum). Host lines carry a sequence number ``seq``
(decimal, 0 for the handshake, then +1 per line, wrapping at 65536); a reply carries the number of
the host line it answers.

Host -> controller
------------------
``H <seq> <version> <channels> <pwm_hz>*HH``
    Handshake. ``version`` is ``PROTOCOL_VERSION``; ``channels`` the number of servos; ``pwm_hz``
    the PWM frame rate (50). The controller resets its state and answers ``A <seq> <version>
    <channels>*HH`` or an error (``VERSION`` if it speaks another version, its text ending in
    that version; ``RANGE`` if it has fewer channels).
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
``A <seq>[ <payload>]*HH``
    Acknowledgement of the host line ``seq`` (handshake payload: ``<version> <channels>``; no
    payload otherwise).
``E <seq> <code> <text>*HH``
    Error for the line ``seq`` (``-1`` if unreadable). ``code`` is one of :class:`ErrorCode`, the
    text one or more words. The controller keeps the last valid pulses; the host stops streaming.

:func:`parse_reply` accepts exactly this grammar: the kind, one space, the sequence number (no
sign, no leading zeros, below 65536, or ``-1`` in ``E``), fields of printable ASCII other than
``*`` separated by single spaces, the checksum, then ``\\n`` or ``\\r\\n``. A reply whose checksum
is missing, wrong or in lower case, or whose grammar is off, is refused with
:class:`ProtocolError` naming the line; the host then treats the peer as lost.

Versions: 1 had no checksum on replies; 2 (this one) has. A board of another version refuses the
handshake (``E 0 VERSION``); the host reports a version mismatch, also for a version-1 board
whose refusal carries no checksum.

Flow
----
Stop-and-wait: the host sends one line and waits for its ``A`` before the next one (at 115200
baud a ``P`` line and its ``A`` take about 3 ms, well inside a 10 ms control period). No ``A``
within the acknowledgement timeout means the peer is lost: the host stops sending and closes the
port. A controller should also stop (hold or detach) when no ``P`` arrives for several PWM frames.

Example::

    H 0 2 4 50*7B                ->  A 0 2 4*57
    L 1 1 892 2108*74            ->  A 1*50
    ...                              (L 2 .. L 4)
    P 5 1500 1500 1500 1500*45   ->  A 5*54
    S 6*45                       ->  A 6*57
"""

from __future__ import annotations

import enum
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from cauto_opt.errors import CautoOptError

__all__ = [
    "CHECKSUM_MARK",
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
    "frame",
    "parse_reply",
]

#: 2: every reply carries the ``*HH`` checksum (1: host lines only).
PROTOCOL_VERSION = 2
MAX_LINE_BYTES = 96
SEQ_MODULUS = 65536
CHECKSUM_MARK = "*"
_CHECKSUM_DIGITS = 2


class ErrorCode(enum.Enum):
    """Error codes of the controller's ``E`` reply."""

    CHECKSUM = "CHECKSUM"
    PARSE = "PARSE"
    SEQ = "SEQ"
    RANGE = "RANGE"
    STATE = "STATE"
    VERSION = "VERSION"


class ProtocolError(CautoOptError):
    """A line that does not follow the protocol (the message names it)."""


@dataclass(frozen=True)
class Reply:
    """A parsed controller line.

    Attributes
    ----------
    kind : str
        ``"A"`` (acknowledgement) or ``"E"`` (error).
    seq : int
        Sequence number of the host line it answers (``-1``: an ``E`` to an unreadable line).
    payload : tuple of str
        Fields between the sequence number and the checksum (for ``E``: the code then the words
        of the text).
    line : str
        The line as received, checksum included, without its line end (for messages).
    """

    kind: str
    seq: int
    payload: tuple[str, ...]
    line: str = field(default="", compare=False)

    @property
    def error_code(self) -> ErrorCode | None:
        """The error code of an ``E`` reply (None for ``A``)."""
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


def frame(body: str) -> bytes:
    """``body`` as a protocol line: ``<body>*HH\\n``.

    Raises
    ------
    ProtocolError
        The line would be longer than ``MAX_LINE_BYTES``.
    """
    out = f"{body}{CHECKSUM_MARK}{checksum(body)}\n".encode("ascii")
    if len(out) > MAX_LINE_BYTES:
        raise ProtocolError(f"line longer than {MAX_LINE_BYTES} bytes: {out!r}")
    return out


def encode_handshake(seq: int, channels: int, pwm_hz: int) -> bytes:
    """``H`` line."""
    return frame(f"H {seq} {PROTOCOL_VERSION} {channels} {pwm_hz}")


def encode_limits(seq: int, channel: int, min_us: int, max_us: int) -> bytes:
    """``L`` line (channel is 1-based)."""
    return frame(f"L {seq} {channel} {min_us} {max_us}")


def encode_pulses(seq: int, pulses_us: Sequence[int]) -> bytes:
    """``P`` line; pulses must already be checked integers [us]."""
    return frame("P " + str(seq) + " " + " ".join(str(int(p)) for p in pulses_us))


def encode_stop(seq: int) -> bytes:
    """``S`` line."""
    return frame(f"S {seq}")


#: The body of a reply: kind, a decimal sequence number without sign, underscores or leading zeros
#: (``-1`` only in ``E``), then fields of printable ASCII other than ``*``, single spaces between.
_BODY_RE = re.compile(rb"(A|E) (0|[1-9][0-9]{0,4}|-1)((?: [!-)+-~]+)*)")
_CHECKSUM_RE = re.compile(rb"[0-9A-F]{2}")


def parse_reply(raw: bytes) -> Reply:
    """Parse one controller line strictly: ``A <seq>[ <payload>]*HH`` or ``E <seq> <code> <text>*HH``,
    then ``\\n`` (or ``\\r\\n``), at most ``MAX_LINE_BYTES`` bytes.

    The checksum is checked before the grammar (as the controller checks host lines): a damaged
    line is reported as damaged.

    Raises
    ------
    ProtocolError
        Naming the line: too long, no line end, no checksum, a wrong or lower-case checksum, an
        unknown kind, a malformed or out-of-range sequence number, a malformed field, an ``E``
        without a known code and a text.
    """
    shown = raw[:MAX_LINE_BYTES]
    name = f"reply {shown!r}" + ("..." if len(raw) > MAX_LINE_BYTES else "")
    if len(raw) > MAX_LINE_BYTES:
        raise ProtocolError(f"{name}: longer than {MAX_LINE_BYTES} bytes")
    if raw.endswith(b"\r\n"):
        line = raw[:-2]
    elif raw.endswith(b"\n"):
        line = raw[:-1]
    else:
        raise ProtocolError(f"{name}: no line end")
    if b"\n" in line or b"\r" in line:
        raise ProtocolError(f"{name}: a line end inside the line")
    body, star, digits = line.rpartition(CHECKSUM_MARK.encode())
    if not star or len(digits) != _CHECKSUM_DIGITS:
        raise ProtocolError(f"{name}: no checksum (a reply ends in '*HH', protocol version {PROTOCOL_VERSION})")
    if _CHECKSUM_RE.fullmatch(digits) is None:
        raise ProtocolError(f"{name}: malformed checksum {digits!r} (two upper-case hex digits)")
    x = 0
    for b in body:
        x ^= b
    if int(digits, 16) != x:
        raise ProtocolError(f"{name}: wrong checksum {digits.decode()} (the XOR of the bytes before '*' is {x:02X})")
    m = _BODY_RE.fullmatch(body)
    if m is None:
        raise ProtocolError(f"{name}: malformed (expected 'A <seq>[ <payload>]*HH' or 'E <seq> <code> <text>*HH')")
    kind, seq = m.group(1).decode(), int(m.group(2))
    payload = tuple(m.group(3).decode("ascii").split(" ")[1:])
    if seq >= SEQ_MODULUS or (seq < 0 and kind != "E"):
        raise ProtocolError(f"{name}: sequence number {seq} outside 0..{SEQ_MODULUS - 1}")
    reply = Reply(kind=kind, seq=seq, payload=payload, line=line.decode("ascii"))
    if kind == "E" and (len(payload) < 2 or reply.error_code is None):
        codes = ", ".join(c.value for c in ErrorCode)
        raise ProtocolError(f"{name}: an error reply needs a code ({codes}) and a text")
    return reply
