"""A strict serial link against a misbehaving board.

The acknowledgement timeout is a hard deadline (a board trickling bytes without a newline, or one
sending a 100 kB line, cannot hold the host); replies are parsed strictly and carry the ``*HH``
checksum (protocol version 2 and later; a missing or wrong one is refused, from a fake board on a pty and
from a scripted port); a board of another version is a clear version mismatch; a design whose
``P`` lines do not fit the protocol is refused before anything is written; the announced and
checked pulse limits are the configured servo range rounded inward to the pulse resolution.

The fake boards here seal their replies with their own XOR (:func:`_seal`), not protocol.py's.
"""

from __future__ import annotations

import functools
import operator
import os
import select
import threading
import time
from types import SimpleNamespace

import pytest

from cauto_opt.drive.protocol import PROTOCOL_VERSION, ProtocolError, parse_reply
from cauto_opt.drive.serial_link import (
    CommandLimits,
    CommandRejected,
    LinkLost,
    LinkSettings,
    ReplyRefused,
    ServoLink,
    VersionMismatch,
    inward_pulse_range_us,
)
from cauto_opt.model.design import PRESETS

LIMITS4 = CommandLimits((900,) * 4, (2100,) * 4, 400.0)


def _seal(body: bytes) -> bytes:
    """``body*HH\n`` with the NMEA XOR written out here (not protocol.checksum)."""
    return body + b"*%02X\n" % functools.reduce(operator.xor, body, 0)


#: What a fake board on a pty answers the handshake with, and how the host must end.
HANDSHAKE_REPLIES = {
    "no-checksum": (b"A 0 2 4\n", ReplyRefused, "no checksum"),
    "wrong-checksum": (b"A 0 2 4*56\n", ReplyRefused, "wrong checksum 56"),
    "lower-case": (_seal(b"E 0 STATE stopped, handshake first").lower().replace(b"e 0 state", b"E 0 STATE"),
                   ReplyRefused, "malformed checksum"),
    "version-1": (b"E 0 VERSION board speaks version 1\n", VersionMismatch, "board speaks version 1, this host version 3"),
    "version-4": (_seal(b"E 0 VERSION board speaks version 4"), VersionMismatch, "board speaks version 4"),
    "version-2-ack": (_seal(b"A 0 2 4"), VersionMismatch, "board speaks version 2, this host version 3"),
}  # fmt: skip


class BadBoard(threading.Thread):
    """Answers the handshake with ``behaviour`` on the pty master."""

    def __init__(self, fd: int, behaviour: str) -> None:
        super().__init__(daemon=True)
        self.fd, self.behaviour = fd, behaviour
        self.stop = threading.Event()

    def _write(self, data: bytes) -> bool:
        while data and not self.stop.is_set():
            _, w, _ = select.select([], [self.fd], [], 0.05)
            if not w:
                continue
            try:
                n = os.write(self.fd, data)
            except OSError:
                return False
            data = data[n:]
        return True

    def run(self) -> None:
        while not self.stop.is_set():  # wait for the handshake line
            r, _, _ = select.select([self.fd], [], [], 0.05)
            if r:
                try:
                    os.read(self.fd, 4096)
                except OSError:
                    return
                break
        if self.behaviour == "trickle":
            while not self.stop.is_set() and self._write(b"A"):
                time.sleep(0.1)
        elif self.behaviour == "long":
            self._write(b"A 0 " + b"x" * 100_000 + b"\n")
        else:
            self._write(HANDSHAKE_REPLIES[self.behaviour][0])


@pytest.fixture()
def pty_pair():
    master, slave = os.openpty()
    yield master, os.ttyname(slave)
    os.close(slave)
    try:
        os.close(master)
    except OSError:
        pass


@pytest.mark.parametrize("behaviour", ["trickle", "long"])
def test_ack_timeout_is_a_hard_deadline(pty_pair, behaviour: str) -> None:
    master, dev = pty_pair
    board = BadBoard(master, behaviour)
    board.start()
    link = ServoLink.open(dev, LIMITS4, LinkSettings(ack_timeout_s=0.2, handshake_timeout_s=0.3))
    t0 = time.monotonic()
    with pytest.raises(LinkLost):
        link.handshake()
    elapsed = time.monotonic() - t0
    board.stop.set()
    board.join(2)
    assert elapsed < 1.5, elapsed  # before: 45 s (trickle) and 90 s (100 kB line)
    assert link.closed


class ScriptedPort:
    """A port whose replies are scripted per written line (``reply(line) -> bytes``)."""

    def __init__(self, reply) -> None:
        self.reply, self.written, self.inbox, self.timeout, self.closed = reply, [], bytearray(), 0.1, False

    def write(self, line: bytes) -> int:
        self.written.append(line)
        self.inbox += self.reply(line)
        return len(line)

    def read(self, n: int) -> bytes:
        if not self.inbox:
            time.sleep(min(self.timeout, 0.01))
            return b""
        out = bytes(self.inbox[:n])
        del self.inbox[:n]
        return out

    @property
    def in_waiting(self) -> int:
        return len(self.inbox)

    def reset_input_buffer(self) -> None:
        self.inbox.clear()

    def close(self) -> None:
        self.closed = True


@pytest.mark.parametrize("behaviour", list(HANDSHAKE_REPLIES))
def test_fake_board_on_a_pty_bad_checksum_or_version(pty_pair, behaviour: str) -> None:
    """A board on a pty answering the handshake without a checksum, with a wrong or lower-case
    one, or in another protocol version: refused with a message naming the reply."""
    raw, error, why = HANDSHAKE_REPLIES[behaviour]
    master, dev = pty_pair
    board = BadBoard(master, behaviour)
    board.start()
    link = ServoLink.open(dev, LIMITS4, LinkSettings(ack_timeout_s=0.2, handshake_timeout_s=1.0))
    with pytest.raises(error, match=why) as info:
        link.handshake()
    board.stop.set()
    board.join(2)
    assert raw.rstrip(b"\n").decode() in str(info.value), str(info.value)
    if error is ReplyRefused:
        assert isinstance(info.value, ProtocolError) and isinstance(info.value, LinkLost)
        assert "answering 'H 0 3 4 50*7A'" in str(info.value)
    else:
        assert "cauto-opt firmware flash" in str(info.value)
    assert link.closed


def _ack(line: bytes, extra: bytes = b"", seal=_seal) -> bytes:
    seq = line.split(b" ")[1].split(b"*")[0]
    if line.startswith(b"H"):
        return seal(b"A " + seq + b" %d 4 none" % PROTOCOL_VERSION)
    return seal(b"A " + seq + extra)


def test_good_board_is_accepted() -> None:
    port = ScriptedPort(_ack)
    link = ServoLink(port, LIMITS4, LinkSettings(ack_timeout_s=0.2))
    link.handshake()
    link.send_pulses([1500] * 4)
    link.stop()
    assert port.written[-1].startswith(b"S ")


def _unsealed(body: bytes) -> bytes:
    return body + b"\n"


def _wrong(body: bytes) -> bytes:
    good = _seal(body)
    return good[:-3] + b"%02X\n" % (int(good[-3:-1], 16) ^ 0x80)


# (extra after "A <seq>", how the reply is sealed, what the refusal says)
BAD_ACKS = [
    (b" *00", _unsealed, "wrong checksum"),  # 'A 5 *00' was once accepted
    (b"_0", _unsealed, "no checksum"),  # 'A 1_0' was once accepted
    (b"", _unsealed, "no checksum"),  # a version-1 acknowledgement
    (b"", _wrong, "wrong checksum"),
    (b" ", _seal, "malformed"),  # checksum right, grammar off
    (b"_0", _seal, "malformed"),
    (b"  ", _seal, "malformed"),
    (b" extra", _seal, "carries no payload"),
    (b"\x01", _seal, "malformed"),
    (b"*00", _seal, "malformed"),  # a second '*'
]


@pytest.mark.parametrize(("bad", "seal", "why"), BAD_ACKS)
def test_malformed_acknowledgements_are_refused(bad: bytes, seal, why: str) -> None:
    def reply(line: bytes) -> bytes:
        return _ack(line, bad, seal) if line.startswith(b"P") else _ack(line)

    port = ScriptedPort(reply)
    link = ServoLink(port, LIMITS4, LinkSettings(ack_timeout_s=0.2))
    link.handshake()
    with pytest.raises(ReplyRefused, match=f"protocol violation by the peer, answering 'P 5 1500 1500 1500 1500\\*45': .*{why}"):
        link.send_pulses([1500] * 4)
    assert link.closed
    assert port.written[-1].startswith(b"S ")  # best-effort stop after the refused reply


@pytest.mark.parametrize(
    ("raw", "why"),
    [(b"A 1_0\n", "no checksum"), (b"A 5 *00 \n", "no checksum"), (b"A 5 *00\n", "wrong checksum 00"),
     (b"A 5\n", "no checksum"), (b"A 5*5\n", "no checksum"), (b"A 5*054\n", "no checksum"),
     (b"A 5*54 \n", "no checksum"), (b"A 1*50", "no line end"), (b"A 1*50\r\r\n", "line end inside"),
     (b"A 1*50\n\n", "line end inside"), (b"E 7 STATE stopped, handshake first*4d\n", "malformed checksum"),
     (_seal(b"A 1_0"), "malformed"), (_seal(b"A 5 "), "malformed"), (_seal(b"A +5"), "malformed"),
     (_seal(b"A 05"), "malformed"), (_seal(b"X 1"), "malformed"), (_seal(b"A  5"), "malformed"),
     (_seal(b"A 5\t1"), "malformed"), (_seal(b"A 5 caf\xe9"), "malformed"), (_seal(b"A 5 a*b"), "malformed"),
     (_seal(b"A 70000"), "outside 0..65535"), (_seal(b"A 65536"), "outside 0..65535"), (_seal(b"A -1"), "outside"),
     (_seal(b"E 3 STATE"), "a code .* and a text"), (_seal(b"E 3 NOPE x"), "a code .* and a text"),
     (_seal(b"A 0 2 4") + b" " * 100, "longer than 96 bytes")],
)  # fmt: skip
def test_parse_reply_is_strict(raw: bytes, why: str) -> None:
    with pytest.raises(ProtocolError, match=f"^reply b.*: .*{why}"):
        parse_reply(raw)


def test_parse_reply_accepts_protocol_lines() -> None:
    """Checksums from docs/protocol.md (worked by hand there) and the golden transcript."""
    assert parse_reply(b"A 5*54\n").seq == 5
    assert parse_reply(b"E -1 PARSE line too long or bytes lost*1C\r\n").kind == "E"
    r = parse_reply(b"A 0 2 4*57\n")
    assert r.payload == ("2", "4") and r.line == "A 0 2 4*57"
    assert parse_reply(b"E 7 STATE stopped, handshake first*4D\n").payload[0] == "STATE"


def test_unchecksummed_acknowledgement_is_not_read_as_a_version() -> None:
    """Only a version-1 board's refusal is recognised without a checksum; an unchecksummed
    acknowledgement of the handshake stays a refused reply."""
    port = ScriptedPort(lambda line: b"A 0 1 4\n")
    with pytest.raises(ReplyRefused, match="no checksum"):
        ServoLink(port, LIMITS4, LinkSettings(ack_timeout_s=0.2)).handshake()


def test_handshake_acknowledging_other_channels_is_refused() -> None:
    port = ScriptedPort(lambda line: _seal(b"A 0 3 3 none"))
    with pytest.raises(ReplyRefused, match="3 channels, 4 announced"):
        ServoLink(port, LIMITS4, LinkSettings(ack_timeout_s=0.2)).handshake()


def test_twenty_channels_refused_before_anything_is_sent() -> None:
    port = ScriptedPort(_ack)
    link = ServoLink(port, CommandLimits((500,) * 20, (2500,) * 20, 50.0), LinkSettings(ack_timeout_s=0.2))
    with pytest.raises(CommandRejected, match="do not fit a P line"):
        link.handshake()
    assert port.written == [] and port.closed


def test_limits_are_the_servo_range_rounded_inward() -> None:
    assert inward_pulse_range_us(505, 2495, 10) == (510, 2490)
    assert inward_pulse_range_us(500, 2500, 10) == (500, 2500)
    assert inward_pulse_range_us(500, 2500, 1) == (500, 2500)
    # a stroke wider than the servo range (small spool): the range ends bind
    d = PRESETS["larmbot"].replace(servo_pulse_resolution_us=10.0, servo_pulse_min_us=505.0, servo_pulse_max_us=2495.0,
                                   spool_radius_m=0.005)  # fmt: skip
    limits = CommandLimits.from_space(SimpleNamespace(design=d), 0.01)
    assert min(limits.min_us) >= 510 and max(limits.max_us) <= 2490
    assert 510 in limits.min_us or 2490 in limits.max_us  # the servo range is what binds here
    assert limits.violation((500, 1500, 1500, 1500), None) is not None  # 500 us is beyond 505 us
