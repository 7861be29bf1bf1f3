"""Issue 15: a strict serial link against a misbehaving board.

The acknowledgement timeout is a hard deadline (a board trickling bytes without a newline, or one
sending a 100 kB line, cannot hold the host); replies are parsed strictly; a design whose ``P``
lines do not fit the protocol is refused before anything is written; the announced and checked
pulse limits are the configured servo range rounded inward to the pulse resolution.
"""

from __future__ import annotations

import os
import select
import threading
import time
from types import SimpleNamespace

import pytest

from cauto_opt.drive.protocol import ProtocolError
from cauto_opt.drive.serial_link import (
    CommandLimits,
    CommandRejected,
    LinkLost,
    LinkSettings,
    ServoLink,
    check_reply,
    inward_pulse_range_us,
)
from cauto_opt.model.design import PRESETS

LIMITS4 = CommandLimits((900,) * 4, (2100,) * 4, 400.0)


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


def _ack(line: bytes, extra: bytes = b"") -> bytes:
    seq = line.split(b" ")[1].split(b"*")[0]
    if line.startswith(b"H"):
        return b"A " + seq + b" 1 4\n"
    return b"A " + seq + extra + b"\n"


def test_good_board_is_accepted() -> None:
    port = ScriptedPort(_ack)
    link = ServoLink(port, LIMITS4, LinkSettings(ack_timeout_s=0.2))
    link.handshake()
    link.send_pulses([1500] * 4)
    link.stop()
    assert port.written[-1].startswith(b"S ")


@pytest.mark.parametrize("bad", [b" *00", b"_0", b"  ", b" extra", b"\x01"])
def test_malformed_acknowledgements_are_refused(bad: bytes) -> None:
    def reply(line: bytes) -> bytes:
        return _ack(line, bad) if line.startswith(b"P") else _ack(line)

    port = ScriptedPort(reply)
    link = ServoLink(port, LIMITS4, LinkSettings(ack_timeout_s=0.2))
    link.handshake()
    with pytest.raises(LinkLost, match="protocol violation"):
        link.send_pulses([1500] * 4)
    assert link.closed


@pytest.mark.parametrize("raw", [b"A 1_0\n", b"A 5 *00 \n", b"A +5\n", b"A 05\n", b"A 70000\n", b"X 1\n", b"A 1\r\r\n"])
def test_check_reply_is_strict(raw: bytes) -> None:
    with pytest.raises(ProtocolError):
        check_reply(raw)


def test_check_reply_accepts_protocol_lines() -> None:
    assert check_reply(b"A 5\n").seq == 5
    assert check_reply(b"E -1 PARSE line too long or bytes lost\r\n").kind == "E"
    assert check_reply(b"A 0 1 4\n").payload == ("1", "4")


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
