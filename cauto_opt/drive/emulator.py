"""Python emulator of the servo board: the controller side of :mod:`cauto_opt.drive.protocol`
without hardware and without simavr.

It is a line-by-line port of the firmware's parser (``cauto_opt/drive/firmware/link.c`` and the
line handling of ``main.c``), written independently of the host side: its own parser and XOR
checksum (host lines checked, replies sealed with ``*HH``), none of
:mod:`cauto_opt.drive.protocol`'s encoders or its reply parser, so an encoder bug cannot be hidden
by a matching decoder bug. The tests replay the golden transcript
(``tests/firmware_harness/golden_transcript.txt``) against it and against the firmware under
simavr, so the two boards answer alike.

What it does not emulate: the PWM timer (it records the pulses a frame would output, at the
moment a ``P`` line is accepted, not the pin waveform), the status LED, the AVR watchdog reset and
serial timing. The link watchdog is emulated: a session with no accepted line for
``link_timeout_ms`` of board time is stopped as the firmware does (last pulses held, ``P`` refused
with ``STATE`` until a new handshake). Like the firmware it counts board time, checked at every PWM
frame: on the wall clock that is the wall clock; in lockstep (below) board time stands still while
the host is silent, as the firmware's does under the simavr harness, so a host stalled by a loaded
machine does not lose a co-simulated session.

Sensing (protocol version 3): with a :class:`cauto_opt.drive.sensors.SensorSuite` the board
announces its devices in the handshake acknowledgement (``A 0 3 <channels> imu+ina+lc<k>``;
``none`` without one) and, while a session is open, sends a ``D`` sample line every
``1 / SAMPLE_HZ`` s of board time: it feeds the devices the plant's state at that instant and
reads their registers as the firmware does (the MPU-6050's 14-byte burst from ACCEL_XOUT_H, the
INA219's bus, current and power registers, each HX711's 24 bits), encoded by this module's own
formatter (fixed-width upper-case hex, ``-`` for a device not fitted), not by
:func:`cauto_opt.drive.protocol.encode_sample_line`. The plant is a callable ``plant(t_s,
pulses_us) -> PlantState``: advance to board time ``t_s`` with the pulses the board has been
outputting (None before the first) and return the physical state there. The board latches an
accepted ``P`` at the next 50 Hz PWM frame (frames start at multiples of 20 ms of board time, at a
sample instant, the sample read before the frame starts). A frame outputs the servos' pulses one
after the other (servo 1's, then servo 2's, ...: the firmware's ``pwm.c`` slots), and a servo takes
its new pulse when the pulse ends, as the simavr co-simulation's plant does at each pin's falling
edge: the plant runs servo ``i``'s old pulse until the frame's start plus the widths of servos 1..i.
The samples' phase within the frame is then the firmware's (its frames start about 0.1 ms after a
sample tick), and so is the 50 Hz ripple the servos' steps put into the IMU's readings, which the
100 Hz samples alias.

Board time runs on one of two clocks: the wall clock (from the emulator's start), or, with
``lockstep_period_s``, the co-simulation's clock: board time advances by exactly that period
after each accepted ``P`` line (the plant stepped, the samples of that period sent), and only
then is the line acknowledged, so the host and the plant advance in lockstep on simulated time
whatever the wall clock does (deterministic: the same seed gives the same lines).

:class:`BoardLogic` is the pure state machine (one host line in, one reply out);
:class:`BoardEmulator` runs it in a thread on the master side of a pseudo-terminal whose slave
device (:attr:`BoardEmulator.device`) a host opens like a serial port.
"""

from __future__ import annotations

import os
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["BoardEmulator", "BoardLogic", "EMULATOR_NAME", "sample_body", "seal"]

#: Name under which ``cauto-opt stream --port sim`` reports this board.
EMULATOR_NAME = "sim (python emulator)"

# The board's constants (firmware config.h / protocol_consts.h; the tests compare them with protocol.py).
VERSION = 3
CHANNELS = 4
PWM_HZ = 50
SAMPLE_HZ = 100
FRAME_US = 1_000_000 // PWM_HZ
SAMPLE_US = 1_000_000 // SAMPLE_HZ
MAX_LINE_BYTES = 96
SEQ_MODULUS = 65536
PULSE_ABS_MIN_US = 500
PULSE_ABS_MAX_US = 2500
DEFAULT_LINK_TIMEOUT_MS = 500
_MAX_FIELDS = 8

IDLE, LIMITS, RUN, STOPPED, LOST = "idle", "limits", "run", "stopped", "lost"


def _xor(data: bytes) -> int:
    x = 0
    for b in data:
        x ^= b
    return x


def seal(body: str) -> str:
    """A reply body with its checksum: ``<body>*HH`` (link.c seal; the newline is added on sending)."""
    return f"{body}*{_xor(body.encode('ascii')):02X}"


def _hex_digit(c: int) -> int:
    if 0x30 <= c <= 0x39:
        return c - 0x30
    if 0x41 <= c <= 0x46:  # upper case only
        return c - 0x41 + 10
    return -1


def _parse_seq(s: bytes) -> int:
    """Unsigned decimal without leading zeros, < 65536; -1 otherwise (link.c parse_seq)."""
    if not s or len(s) > 5 or (s[:1] == b"0" and len(s) > 1) or not all(0x30 <= c <= 0x39 for c in s):
        return -1
    v = int(s)
    return v if v < SEQ_MODULUS else -1


def _parse_int(s: bytes) -> int | None:
    """Optional '-', then 1..6 decimal digits (link.c parse_int)."""
    digits = s[1:] if s[:1] == b"-" else s
    if not digits or len(digits) > 6 or not all(0x30 <= c <= 0x39 for c in digits):
        return None
    return -int(digits) if s[:1] == b"-" else int(digits)


def _readable_seq(line: bytes) -> int:
    if len(line) < 3 or line[1:2] != b" ":
        return -1
    rest = line[2:]
    end = next((i for i, c in enumerate(rest) if c in b" *"), None)
    if end is None:
        return -1
    return _parse_seq(rest[:end])


@dataclass
class BoardLogic:
    """The board's protocol state machine (firmware ``link.c``).

    Attributes
    ----------
    state : str
        ``idle``, ``limits`` (handshake done, limits missing), ``run``, ``stopped`` or ``lost``.
    pulses : tuple of int or None
        The pulses the board outputs (None: no pulse since power-up; servos limp).
    """

    channels_available: int = CHANNELS
    sensors: str = "none"
    state: str = IDLE
    channels: int = 0
    expect_seq: int = 0
    min_us: list[int] = field(default_factory=lambda: [0] * CHANNELS)
    max_us: list[int] = field(default_factory=lambda: [0] * CHANNELS)
    have_limits: int = 0
    pulsed: bool = False
    pulses: tuple[int, ...] | None = None

    @property
    def session_open(self) -> bool:
        return self.state in (LIMITS, RUN)

    def reset(self) -> None:
        """Power-up / reset: idle, no pulses."""
        self.__init__(self.channels_available, self.sensors)  # type: ignore[misc]

    def timeout(self) -> bool:
        """The link watchdog fired: an open session is stopped (pulses held). True if it was open."""
        if not self.session_open:
            return False
        self.state = LOST
        return True

    def too_long(self) -> tuple[str, bool]:
        return seal("E -1 PARSE line too long or bytes lost"), False

    def _refuse_state(self, seq: int) -> tuple[str, bool]:
        why = {IDLE: "no handshake", LIMITS: "limits missing", STOPPED: "stopped, handshake first",
               LOST: "link lost, handshake first"}.get(self.state, "not now")
        return f"E {seq} STATE {why}", False

    def line(self, raw: bytes) -> tuple[str, bool]:
        """Handle one host line (without its newline): (reply with its checksum, without newline; accepted)."""
        body, accepted = self._line(raw)
        return seal(body), accepted

    def _line(self, raw: bytes) -> tuple[str, bool]:
        line = raw[:-1] if raw.endswith(b"\r") else raw
        rseq = _readable_seq(line)
        framed = len(line) >= 5 and line[-3:-2] == b"*"
        if framed:
            hi, lo = _hex_digit(line[-2]), _hex_digit(line[-1])
            framed = hi >= 0 and lo >= 0 and (hi << 4 | lo) == _xor(line[:-3])
        if not framed:
            if rseq >= 0 and rseq == self.expect_seq:
                self.expect_seq = (rseq + 1) % SEQ_MODULUS
            return f"E {rseq} CHECKSUM bad checksum", False
        if rseq < 0:
            return "E -1 PARSE bad sequence number", False
        seq, kind, body = rseq, line[:1], line[:-3]
        expected, self.expect_seq = self.expect_seq, (seq + 1) % SEQ_MODULUS
        if kind == b"H":
            if seq != 0:
                return f"E {seq} SEQ handshake must carry 0", False
        elif self.state != IDLE and seq != expected:
            return f"E {seq} SEQ expected {expected}", False
        fields: list[int] = []
        words = body[2:].split(b" ")[1:]  # past the sequence number: single spaces only
        for w in words:
            v = _parse_int(w)
            if len(fields) == _MAX_FIELDS or v is None:
                return f"E {seq} PARSE bad field", False
            fields.append(v)
        if kind in (b"H", b"L"):
            want = 3
        elif kind == b"P":
            want = self.channels if self.state == RUN else len(fields)
        elif kind == b"S":
            want = 0
        else:
            return f"E {seq} PARSE unknown line kind", False
        if len(fields) != want:
            return f"E {seq} PARSE wrong number of fields", False

        if kind == b"H":
            version, channels, pwm_hz = fields
            if version != VERSION:
                return f"E {seq} VERSION board speaks version {VERSION}", False
            if not 1 <= channels <= self.channels_available:
                return f"E {seq} RANGE board has {self.channels_available} channels", False
            if pwm_hz != PWM_HZ:
                return f"E {seq} RANGE board runs {PWM_HZ} Hz PWM only", False
            self.state, self.channels, self.have_limits, self.pulsed = LIMITS, channels, 0, False
            return f"A {seq} {VERSION} {channels} {self.sensors}", True
        if kind == b"L":
            if not (self.state == LIMITS or (self.state == RUN and not self.pulsed)):
                return (f"E {seq} STATE limits after pulses", False) if self.state == RUN else self._refuse_state(seq)
            ch, lo, hi = fields
            if not 1 <= ch <= self.channels:
                return f"E {seq} RANGE no such channel", False
            if lo < PULSE_ABS_MIN_US or hi > PULSE_ABS_MAX_US or lo > hi:
                return f"E {seq} RANGE limits outside {PULSE_ABS_MIN_US}..{PULSE_ABS_MAX_US} us", False
            self.min_us[ch - 1], self.max_us[ch - 1] = lo, hi
            self.have_limits |= 1 << (ch - 1)
            if self.have_limits == (1 << self.channels) - 1:
                self.state = RUN
            return f"A {seq}", True
        if kind == b"P":
            if self.state != RUN:
                return self._refuse_state(seq)
            for i, p in enumerate(fields):
                if not self.min_us[i] <= p <= self.max_us[i]:
                    return f"E {seq} RANGE servo{i + 1} {p} us outside {self.min_us[i]} {self.max_us[i]}", False
            self.pulses = tuple(fields)
            self.pulsed = True
            return f"A {seq}", True
        if self.state != IDLE:  # S
            self.state = STOPPED
        return f"A {seq}", True


def _hex(v: int | None, digits: int) -> str:
    """A field of a ``D`` line: ``digits`` upper-case hex digits of the value's low bits, ``-`` for None."""
    return "-" if v is None else format(v & ((1 << (4 * digits)) - 1), f"0{digits}X")


def sample_body(counter: int, t_us: int, raw: dict[str, Any]) -> str:
    """The body of a ``D`` line (without ``*HH``) from the devices' raw values
    (:meth:`cauto_opt.drive.sensors.SensorSuite.raw`): counter, board time, 6 IMU, 3 INA219, the load cells."""
    imu = raw.get("imu") or (None,) * 6
    ina = raw.get("ina") or (None,) * 3
    fields = [_hex(counter, 4), _hex(t_us, 8), *(_hex(v, 4) for v in imu), *(_hex(v, 4) for v in ina)]
    fields += [_hex(v, 6) for v in raw.get("lc") or ()]
    return "D " + " ".join(fields)


class BoardEmulator(threading.Thread):
    """:class:`BoardLogic` on a pseudo-terminal, in a daemon thread.

    Parameters
    ----------
    link_timeout_ms : int or None
        Link watchdog (None: off).
    sensors : SensorSuite, optional
        The board's devices (:mod:`cauto_opt.drive.sensors`); None: a servo-only board (``none``).
    plant : callable, optional
        ``plant(t_s, pulses_us) -> PlantState`` (see the module docstring); default: at rest.
    lockstep_period_s : float, optional
        Board time advances by this much per accepted ``P`` line (co-simulation); None: wall clock.

    Attributes
    ----------
    device : str
        The slave side of the pty: open it as the serial port.
    lines : list of bytes
        Every host line received (without the newline).
    replies : list of str
        Every reply sent.
    outputs : list of tuple of int
        The pulses of every accepted ``P`` line, in order (what the board would output).
    samples_sent : int
        ``D`` lines sent.
    """

    def __init__(self, link_timeout_ms: int | None = DEFAULT_LINK_TIMEOUT_MS, channels: int = CHANNELS,
                 sensors: Any = None, plant: Callable[[float, tuple[int, ...] | None], Any] | None = None,
                 lockstep_period_s: float | None = None) -> None:  # fmt: skip
        super().__init__(daemon=True, name="servo-board-emulator")
        import tty

        token = "none"
        if sensors is not None:
            sensors.configure()  # the firmware's boot-time register writes
            token = sensors.sensor_set.token()
        self.board = BoardLogic(channels, token)
        self.sensors = sensors if token != "none" else None
        self.plant = plant
        if lockstep_period_s is not None and not lockstep_period_s > 0:
            raise ValueError(f"lockstep_period_s: {lockstep_period_s!r}; allowed a positive period [s]")
        self.lockstep_us = None if lockstep_period_s is None else int(round(lockstep_period_s * 1e6))
        self.link_timeout_us = None if link_timeout_ms is None else int(link_timeout_ms) * 1000
        self.lines: list[bytes] = []
        self.replies: list[str] = []
        self.outputs: list[tuple[int, ...]] = []
        self.watchdog_fired = 0
        self.samples_sent = 0
        self.advance_wall_s = 0.0  # wall time spent running board time (plant, devices, sample lines)
        self.clock_us = 0  # board time
        self._next_frame_us = 0
        self._next_sample_us = 0
        self._counter = 0
        self._frame_pulses: tuple[int, ...] | None = None  # the pulses the servos have taken (None: not all yet)
        self._servo: list[int | None] = []  # each servo's last pulse (None: none yet)
        self._edges: list[tuple[int, int, int]] = []  # pulse ends to come: (board time [us], channel, width [us])
        self._wall0 = time.monotonic()
        self._last_valid_us = 0  # board time of the last accepted line (the link watchdog)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no newline translation: a serial line
        self.device = os.ttyname(self._slave)
        self._halt = threading.Event()
        self._lock = threading.Lock()
        self._out: list[bytes] = []

    # hook for fault injection (tests): return None to reply normally, "" to stay silent, else the
    # exact text to send (seal(body) for a well-formed reply; anything else tests the host's parser)
    def override_reply(self, line: bytes, reply: str, accepted: bool) -> str | None:
        return None

    # hook for fault injection (tests): None sends the sample line as is, "" drops it, else the text sent
    def override_sample(self, counter: int, text: str) -> str | None:
        return None

    def send(self, text: str) -> None:
        self.replies.append(text)
        self._out.append((text + "\n").encode("ascii"))

    def flush(self) -> None:
        """Write what :meth:`send` queued, in one write (a period's samples and its acknowledgement
        wake the host once)."""
        if self._out:
            data, self._out = b"".join(self._out), []
            os.write(self._master, data)

    # ------------------------------------------------------------------ board time
    def _state_at(self, t_us: int) -> Any:
        if self.plant is None:
            from cauto_opt.drive.sensors import PlantState

            return PlantState.at_rest(self.board.channels_available)
        return self.plant(t_us / 1e6, self._frame_pulses)

    def advance(self, t_end_us: int) -> None:
        """Run board time to ``t_end_us``: PWM frames latch the last accepted pulses, each sample instant
        feeds the plant's state to the devices and (session open) sends a ``D`` line."""
        wall0 = time.perf_counter()
        try:
            self._advance(t_end_us)
        finally:
            self.advance_wall_s += time.perf_counter() - wall0

    def _advance(self, t_end_us: int) -> None:
        while True:
            t = min(self._next_frame_us, self._next_sample_us)
            if self._edges and self._edges[0][0] <= t:
                t_edge, ch, width = self._edges[0]
                if t_edge > t_end_us:
                    break
                # a servo takes its pulse when the pulse ends: the plant runs the old one until then
                if self.plant is not None and self._frame_pulses is not None:
                    self.plant(t_edge / 1e6, self._frame_pulses)
                self._edges.pop(0)
                self._servo[ch] = width
                if all(w is not None for w in self._servo):
                    self._frame_pulses = tuple(self._servo)  # type: ignore[arg-type]
                continue
            if t > t_end_us:
                break
            sample = t == self._next_sample_us
            state = self._state_at(t) if (sample or self.plant is not None) else None  # the plant steps to t first
            if t == self._next_frame_us:
                self._latch_frame(t)
                self._next_frame_us += FRAME_US
                if self.link_timeout_us is not None and t - self._last_valid_us > self.link_timeout_us and self.board.timeout():
                    self.watchdog_fired += 1
            if sample:
                self._next_sample_us += SAMPLE_US
                if self.sensors is not None:
                    self.sensors.update(state)
                    if self.board.session_open:
                        self._send_sample(t)
        self.clock_us = t_end_us

    def _latch_frame(self, t_us: int) -> None:
        """A PWM frame starts at ``t_us`` with the last accepted pulses: its slots are servo 1's pulse,
        then servo 2's, ... (firmware pwm.c), so servo ``i``'s pulse ends, and the servo takes it, at
        the frame's start plus the widths of servos 1..i."""
        pulses = self.board.pulses
        if pulses is None:
            return
        if len(self._servo) != len(pulses):
            self._servo = [None] * len(pulses)
        edge = t_us
        for ch, width in enumerate(pulses):
            edge += int(width)
            self._edges.append((edge, ch, int(width)))

    def _send_sample(self, t_us: int) -> None:
        counter = self._counter
        self._counter = (self._counter + 1) % SEQ_MODULUS
        text = seal(sample_body(counter, t_us, self.sensors.raw()))
        override = self.override_sample(counter, text)
        if override == "":
            return
        self.samples_sent += 1
        self.send(override if override is not None else text)

    def handle(self, line: bytes, overflow: bool = False) -> None:
        with self._lock:
            self.lines.append(line)
            reply, accepted = self.board.too_long() if overflow else self.board.line(line)
            if accepted:
                wall_us = int((time.monotonic() - self._wall0) * 1e6)
                self._last_valid_us = self.clock_us if self.lockstep_us is not None else max(self.clock_us, wall_us)
                if line.startswith(b"P"):
                    self.outputs.append(self.board.pulses)  # type: ignore[arg-type]
                    if self.lockstep_us is not None:
                        self.advance(self.clock_us + self.lockstep_us)
            override = self.override_reply(line, reply, accepted)
            if override != "":
                self.send(override if override is not None else reply)
            self.flush()

    def run(self) -> None:
        buf = b""
        overflow = False
        wall_clock = self.lockstep_us is None
        wall_sampling = self.sensors is not None and wall_clock
        while not self._halt.is_set():
            try:
                r, _, _ = select.select([self._master], [], [], 0.005 if wall_sampling else 0.02)
                chunk = os.read(self._master, 4096) if r else b""
            except (OSError, ValueError):  # closed (a fault injected by a test, or close())
                return
            for c in chunk:
                if c == 0x0A:
                    self.handle(buf, overflow)
                    buf, overflow = b"", False
                elif len(buf) < MAX_LINE_BYTES - 1:  # the newline counts towards the limit
                    buf += bytes((c,))
                else:
                    overflow = True
            if wall_clock:  # board time follows the wall clock (PWM frames, the link watchdog, samples)
                try:
                    with self._lock:
                        self.advance(int((time.monotonic() - self._wall0) * 1e6))
                        self.flush()
                except OSError:
                    return

    def close(self) -> None:
        """Stop the thread and close both ends of the pty (idempotent)."""
        self._halt.set()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(1.0)
        for fd in (self._slave, self._master):
            try:
                os.close(fd)
            except OSError:
                pass
        self._slave = self._master = -1

    def __enter__(self) -> BoardEmulator:
        if not self.is_alive():
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
