"""Serial transport of servo commands (pyserial), following :mod:`cauto_opt.drive.protocol`.

:class:`ServoLink` performs the handshake, sends the per-channel limits, then streams pulse
widths with stop-and-wait acknowledgements. Before a ``P`` line is written, every pulse is checked
against :class:`CommandLimits` (range and largest step per frame); a command outside them is never
sent: the link sends ``S`` and raises :class:`CommandRejected`. An ``E`` reply raises
:class:`PeerError` (:class:`VersionMismatch` for a board of another protocol version), a missing
acknowledgement :class:`LinkLost` (nothing more is written then), a reply that breaks the protocol
(:func:`cauto_opt.drive.protocol.parse_reply`: no or a wrong checksum, bad grammar, an unexpected
payload) :class:`ReplyRefused`, which is both a :class:`LinkLost` and a
:class:`~cauto_opt.drive.protocol.ProtocolError`. After an error reply or a refused one the link
writes a best-effort ``S``; in every case the port is closed.

Every reply is read against a hard deadline: a peer trickling bytes without a newline, or sending
more than a line's worth, cannot hold the host beyond the acknowledgement timeout.

Sensing (protocol version 3): the handshake acknowledgement names the board's sensors
(:attr:`ServoLink.sensors`); ``D`` sample lines, which arrive between the replies, are set aside
while the link waits for an acknowledgement and handed to :attr:`ServoLink.on_sample` with the
host time of their receipt and the pulses last sent. A sample line that is garbled, wrongly
checksummed or too long never ends the stream: it is counted in :attr:`ServoLink.sample_stats`,
with the first few named, and skipped; gaps in the sample counter are counted there too.
"""

from __future__ import annotations

import enum
import math
import re
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import serial

from cauto_opt.analysis.trajectory.space import PlanningSpace
from cauto_opt.drive.protocol import (
    LOADCELL_N_PER_COUNT,
    MAX_LINE_BYTES,
    PROTOCOL_VERSION,
    SEQ_MODULUS,
    BoardVersionError,
    ErrorCode,
    ProtocolError,
    Reply,
    SensorSample,
    SensorSet,
    encode_handshake,
    encode_limits,
    encode_pulses,
    encode_stop,
    parse_board_line,
    parse_handshake_ack,
    parse_reply,
)
from cauto_opt.errors import CautoOptError, InputError
from cauto_opt.model.servo import (
    held_tendon_compliance_m_per_N,
    pulse_us_per_rad,
    pulse_widths_from_servo_angles,
    servo_angles_from_tendon_lengths,
)

__all__ = [
    "AckTimeout",
    "CommandLimits",
    "CommandRejected",
    "LinkError",
    "LinkLost",
    "LinkSettings",
    "LinkStatus",
    "PeerError",
    "ReplyRefused",
    "SampleStats",
    "ServoLink",
    "StreamReport",
    "VersionMismatch",
    "stream_commands",
    "LOCKSTEP_STALL_S",
]

DEFAULT_BAUDRATE = 115200
DEFAULT_PWM_HZ = 50
#: Acknowledgement timeout [s]: 20 control periods at 100 Hz.
DEFAULT_ACK_TIMEOUT_S = 0.2
#: Longest wait for the handshake [s]: an Arduino resets when its port opens and its bootloader
#: (Optiboot: about 1 s; older ones up to 2 s) swallows what arrives meanwhile, so the host repeats
#: ``H`` every ``DEFAULT_HANDSHAKE_RETRY_S`` until the firmware answers or this much time has passed.
DEFAULT_HANDSHAKE_TIMEOUT_S = 3.0
DEFAULT_HANDSHAKE_RETRY_S = 0.25
#: Lockstep co-simulation: the longest wall-clock wait for an acknowledgement [s] (a stalled simulator),
#: in place of the acknowledgement timeout (:class:`LinkSettings`).
LOCKSTEP_STALL_S = 60.0
#: Extra allowance of the step check, in pulse quanta (rounding of both ends).
_STEP_QUANTA = 2


class LinkError(CautoOptError):
    """Base class of serial-link failures."""


class PeerError(LinkError):
    """The controller answered ``E``."""

    def __init__(self, reply: Reply) -> None:
        self.reply = reply
        super().__init__(f"controller error for line {reply.seq}: {' '.join(reply.payload)}")


class LinkLost(LinkError):
    """No (valid) acknowledgement within the timeout, or the port failed."""


class AckTimeout(LinkLost):
    """No acknowledgement within the timeout (the port itself works)."""


class ReplyRefused(LinkLost, ProtocolError):
    """The peer's reply breaks the protocol (checksum, grammar, length, payload); the message names
    the reply and the host line it answers. ``raw`` is the reply as read (None if it had no end)."""

    def __init__(self, message: str, raw: bytes | None = None) -> None:
        self.raw = raw
        super().__init__(message)


class VersionMismatch(PeerError):
    """The board speaks another protocol version than the host (:data:`PROTOCOL_VERSION`).

    Attributes
    ----------
    board_version : int or None
        The board's version as it states it (None if it does not say).
    reply : Reply or None
        The parsed reply (None for a version-1 board, whose replies carry no checksum).
    """

    def __init__(self, board_version: int | None, reply_text: str, reply: Reply | None = None) -> None:
        self.reply = reply  # type: ignore[assignment]
        self.board_version = board_version
        which = f"version {board_version}" if board_version is not None else "another version"
        LinkError.__init__(self, f"protocol version mismatch: the board speaks {which}, this host version "
                           f"{PROTOCOL_VERSION} (handshake answered {reply_text!r}); flash the firmware shipped "
                           "with this cauto_opt (cauto-opt firmware flash --port PORT)")  # fmt: skip


class CommandRejected(LinkError):
    """A command outside the limits was refused before sending."""


class LinkStatus(enum.Enum):
    """How a stream ended."""

    COMPLETED = "completed"
    PEER_ERROR = "peer_error"
    LOST = "lost"
    REJECTED = "rejected"


@dataclass(frozen=True)
class LinkSettings:
    """Serial parameters.

    Attributes
    ----------
    baudrate : int
    pwm_hz : int
        PWM frame rate announced in the handshake [Hz].
    ack_timeout_s : float
        Longest wait for an acknowledgement [s].
    handshake_timeout_s : float
        Longest wait for the handshake acknowledgement [s] (an Arduino resets when the port opens).
    handshake_retry_s : float
        ``H`` is sent again after this long without an answer, or after an answer that is boot-time
        noise (an unreadable line, or the firmware refusing a fragment: CHECKSUM, PARSE, SEQ) [s].
    lockstep_stall_s : float or None
        A board in lockstep on simulated time (the co-simulation: its time advances only with the
        host's lines, and it acknowledges a ``P`` line after simulating its control period): the
        acknowledgement timeout bounds the board's answer in the board's time, which lockstep meets
        by construction (one control period, whatever the wall clock does), while the wall-clock
        wait is only how fast this machine simulates a period (a loaded machine, a slow plant). The
        host then waits up to this long on the wall clock (default None: not in lockstep, the
        timeout is ``ack_timeout_s`` on the wall clock); a stalled simulator is still caught.
    """

    baudrate: int = DEFAULT_BAUDRATE
    pwm_hz: int = DEFAULT_PWM_HZ
    ack_timeout_s: float = DEFAULT_ACK_TIMEOUT_S
    handshake_timeout_s: float = DEFAULT_HANDSHAKE_TIMEOUT_S
    handshake_retry_s: float = DEFAULT_HANDSHAKE_RETRY_S
    lockstep_stall_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("ack_timeout_s", "handshake_timeout_s", "handshake_retry_s", "lockstep_stall_s"):
            v = getattr(self, name)
            if name == "lockstep_stall_s" and v is None:
                continue
            if not (math.isfinite(v) and v > 0):
                raise InputError(name, v, "a positive time [s]")

    def ack_wait_s(self, timeout_s: float) -> float:
        """The wall-clock wait for an acknowledgement due within ``timeout_s`` (lockstep: the stall limit)."""
        return timeout_s if self.lockstep_stall_s is None else max(timeout_s, self.lockstep_stall_s)
        if self.baudrate <= 0 or self.pwm_hz <= 0:
            raise InputError("baudrate/pwm_hz", (self.baudrate, self.pwm_hz), "positive integers")


def inward_pulse_range_us(min_us: float, max_us: float, resolution_us: float) -> tuple[int, int]:
    """``[min_us, max_us]`` rounded inward to whole microseconds on the ``resolution_us`` grid."""
    q = float(resolution_us) if resolution_us and resolution_us > 0 else 1.0
    lo = math.ceil(min_us / q - 1e-9) * q
    hi = math.floor(max_us / q + 1e-9) * q
    return int(math.ceil(lo - 1e-9)), int(math.floor(hi + 1e-9))


def _well_formed(raw: bytes) -> bool:
    """Whether ``raw`` is a reply line of the protocol (grammar and checksum), whatever it says."""
    try:
        parse_reply(raw)
    except ProtocolError:
        return False
    return True


#: Refusals of the handshake that a booting board gives to a line its bootloader cut: retried.
_BOOT_NOISE = (ErrorCode.CHECKSUM, ErrorCode.PARSE, ErrorCode.SEQ)
#: A version-1 board's refusal of a handshake: no checksum, the text ends in its version.
_V1_VERSION_REFUSAL = re.compile(rb"E 0 VERSION [ -~]*?([0-9]{1,5})\r?\n")


def _stated_version(words: Sequence[str]) -> int | None:
    """The version a VERSION refusal names (its last word), None if it names none."""
    return int(words[-1]) if words and words[-1].isdigit() and len(words[-1]) <= 5 else None


@dataclass(frozen=True)
class CommandLimits:
    """Admissible pulse widths per channel and the largest change between consecutive commands.

    Attributes
    ----------
    min_us, max_us : tuple of int, shape (n,)
        Inclusive pulse range per channel [us].
    max_step_us : float
        Largest absolute change of a pulse between consecutive ``P`` lines [us].
    """

    min_us: tuple[int, ...]
    max_us: tuple[int, ...]
    max_step_us: float

    @classmethod
    def from_space(cls, space: PlanningSpace, period_s: float) -> CommandLimits:
        """Limits implied by the design: the pulses of the commanded tendon-length range within the servo range,
        rounded to the nearest pulse quantum (what round-to-nearest quantisation of an admissible
        angle produces: at most half a quantum beyond the exact end), and the servo velocity limit
        over one command period (plus two pulse quanta for rounding)."""
        d = space.design
        # a held tendon stretches by c F (tendon, spool and servo loop): the servo winds it to l - c F,
        # so the commanded length reaches below l_min by up to c F_max (0 for rigid tendons and servos)
        short = d.tendon_length_min_m - held_tendon_compliance_m_per_N(d) * d.tension_max_N
        ends = servo_angles_from_tendon_lengths(d, np.array([[short] * d.n_tendons, [d.tendon_length_max_m] * d.n_tendons]))
        lo = np.clip(np.min(ends, axis=0), 0.0, math.radians(d.servo_range_deg))
        hi = np.clip(np.max(ends, axis=0), 0.0, math.radians(d.servo_range_deg))
        lo_us = pulse_widths_from_servo_angles(d, lo, quantise=True)
        hi_us = pulse_widths_from_servo_angles(d, hi, quantise=True)
        q = d.servo_pulse_resolution_us
        # the servo's configured pulse range rounded inward to the resolution: never announce or
        # accept a pulse beyond it (505-2495 us at 10 us -> 510-2490 us, not 500-2500 us)
        servo_lo, servo_hi = inward_pulse_range_us(d.servo_pulse_min_us, d.servo_pulse_max_us, q)
        lo_int = [max(int(math.floor(x)), servo_lo) for x in lo_us]
        hi_int = [min(int(math.ceil(x)), servo_hi) for x in hi_us]
        us_per_rad = pulse_us_per_rad(d)
        step = d.servo_max_velocity_rad_s * period_s * us_per_rad + _STEP_QUANTA * q
        return cls(tuple(lo_int), tuple(hi_int), float(step))

    def violation(self, pulses: Sequence[int], previous: Sequence[int] | None) -> str | None:
        """Why ``pulses`` may not be sent (None if they may)."""
        if len(pulses) != len(self.min_us):
            return f"{len(pulses)} pulses for {len(self.min_us)} channels"
        for i, p in enumerate(pulses):
            if not self.min_us[i] <= p <= self.max_us[i]:
                return f"servo{i + 1} pulse {p} us outside [{self.min_us[i]}, {self.max_us[i]}] us"
            if previous is not None and abs(p - previous[i]) > self.max_step_us:
                return f"servo{i + 1} step {p - previous[i]} us exceeds {self.max_step_us:.1f} us per command"
        return None


#: Garbled sample lines named in :class:`SampleStats` (the rest are only counted).
SAMPLE_ERRORS_NAMED = 5


@dataclass
class SampleStats:
    """What came of the board's ``D`` lines.

    Attributes
    ----------
    received : int
        Sample lines parsed.
    garbled : int
        Sample lines refused (checksum, grammar, length) and skipped.
    gaps : int
        Samples missing by the counter (the board counts every sample instant, sent or not; a
        garbled line is also a gap).
    errors : list of str
        The first :data:`SAMPLE_ERRORS_NAMED` refusals, each naming the line.
    """

    received: int = 0
    garbled: int = 0
    gaps: int = 0
    errors: list[str] = field(default_factory=list)
    _last_counter: int | None = None

    def count(self, sample: SensorSample) -> None:
        if self._last_counter is not None:
            self.gaps += (sample.counter - self._last_counter - 1) % SEQ_MODULUS
        self._last_counter = sample.counter
        self.received += 1

    def refuse(self, message: str) -> None:
        self.garbled += 1
        if len(self.errors) < SAMPLE_ERRORS_NAMED:
            self.errors.append(message)

    def summary(self) -> dict[str, object]:
        return {"received": self.received, "garbled": self.garbled, "gaps": self.gaps, "garbled_lines": list(self.errors)}


class ServoLink:
    """A servo controller on a serial port.

    Parameters
    ----------
    port : serial.Serial
        An open pyserial port (or any object with ``write``, ``read`` (or ``readline``), ``timeout``,
        ``reset_input_buffer``, ``close``). Replies are read against a hard deadline per
        acknowledgement and checked strictly (:func:`cauto_opt.drive.protocol.parse_reply`).
    limits : CommandLimits
    settings : LinkSettings
    on_sample : callable, optional
        ``on_sample(sample, host_time_s, pulses_sent)`` for every parsed ``D`` line (host time:
        ``time.monotonic()`` at its receipt; the pulses of the last ``P`` line written, None before).
    loadcell_scale, loadcell_offset : float or sequence of float
        HX711 counts -> N (:func:`cauto_opt.drive.protocol.tension_N`), one value or one per cell.

    Attributes
    ----------
    sensors : SensorSet or None
        What the handshake announced (None before it).
    sample_stats : SampleStats
    """

    def __init__(self, port: Any, limits: CommandLimits, settings: LinkSettings | None = None,
                 on_sample: Callable[[SensorSample, float, tuple[int, ...] | None], None] | None = None,
                 loadcell_scale: float | Sequence[float] = LOADCELL_N_PER_COUNT,
                 loadcell_offset: float | Sequence[float] = 0.0) -> None:  # fmt: skip
        self.port = port
        self.limits = limits
        self.settings = settings or LinkSettings()
        self._seq = 0
        self._last: tuple[int, ...] | None = None
        self._ready = False
        self.closed = False
        self.sent_lines: list[bytes] = []
        self._buffer = bytearray()
        self._discarding = False  # dropping the rest of an overlong sample line
        self.on_sample = on_sample
        self.loadcell_scale = loadcell_scale
        self.loadcell_offset = loadcell_offset
        self.sensors: SensorSet | None = None
        self.sample_stats = SampleStats()
        self.pulses_sent: tuple[int, ...] | None = None
        self.last_sample: SensorSample | None = None

    @classmethod
    def open(cls, device: str, limits: CommandLimits, settings: LinkSettings | None = None) -> ServoLink:
        """Open ``device`` with pyserial; :class:`InputError` if it cannot be opened."""
        settings = settings or LinkSettings()
        try:
            port = serial.Serial(device, baudrate=settings.baudrate, timeout=settings.ack_timeout_s, write_timeout=settings.ack_timeout_s)
        except (serial.SerialException, OSError, ValueError) as e:
            raise InputError("--port", device, f"a serial device that can be opened ({e})") from None
        return cls(port, limits, settings)

    # ------------------------------------------------------------------ low level
    def _transact(self, line: bytes, timeout_s: float, lockstep: bool = True) -> Reply:
        """Write ``line``, read to its acknowledgement (samples on the way handed on); ``lockstep``:
        the wait is :meth:`LinkSettings.ack_wait_s` (False: ``timeout_s`` as is, the handshake's retries)."""
        if self.closed:
            raise LinkLost("link is closed")
        seq = self._seq
        raw: bytes | None = None
        try:
            self.port.write(line)
            self.sent_lines.append(line)
            self._seq = (self._seq + 1) % SEQ_MODULUS
            wait = self.settings.ack_wait_s(timeout_s) if lockstep else timeout_s
            deadline = time.monotonic() + wait
            while True:
                raw = None  # a line too long to read names no stale reply
                raw = self._read_line(deadline)
                if raw is None:
                    if wait != timeout_s:
                        raise AckTimeout(f"no acknowledgement of line {seq} within {wait:g} s of wall time: the lockstep "
                                         "co-simulation stalled (it answers after simulating the control period)")  # fmt: skip
                    raise AckTimeout(f"no acknowledgement of line {seq} within {timeout_s:g} s")
                if raw[:1] == b"D":
                    self._sample(raw)
                    continue
                reply = parse_reply(raw)
                if reply.kind == "E":
                    raise PeerError(reply)
                if reply.seq == seq:
                    self._check_payload(line, reply, raw)
                    return reply
                # A stale acknowledgement (of an earlier line) is skipped.
        except (serial.SerialException, OSError) as e:
            raise LinkLost(f"serial port failed: {e}") from None
        except ProtocolError as e:
            sent = line.decode("ascii", "replace").rstrip("\n")
            raise ReplyRefused(f"protocol violation by the peer, answering {sent!r}: {e}", raw) from e

    def _sample(self, raw: bytes) -> None:
        """A ``D`` line: parsed and handed on, or counted as garbled (never fatal)."""
        try:
            sample = parse_board_line(raw, sensors=self.sensors, loadcell_scale=self.loadcell_scale,
                                      loadcell_offset=self.loadcell_offset)  # fmt: skip
        except ProtocolError as e:
            self.sample_stats.refuse(str(e))
            return
        if not isinstance(sample, SensorSample):  # pragma: no cover - a D line parses as a sample or fails
            return
        self.sample_stats.count(sample)
        self.last_sample = sample
        if self.on_sample is not None:
            self.on_sample(sample, time.monotonic(), self.pulses_sent)

    def _read_line(self, deadline: float) -> bytes | None:
        """One reply line by ``deadline`` (a hard deadline: a peer trickling bytes without a newline
        cannot hold the host), or None. A reply longer than the protocol allows is a violation; a
        sample line that long is counted as garbled and dropped up to its newline."""
        read = getattr(self.port, "read", None)
        while True:
            if self._discarding:
                nl = self._buffer.find(b"\n")
                if nl < 0:
                    self._buffer.clear()
                else:
                    del self._buffer[: nl + 1]
                    self._discarding = False
            nl = -1 if self._discarding else self._buffer.find(b"\n")
            if nl >= 0:
                line = bytes(self._buffer[: nl + 1])
                del self._buffer[: nl + 1]
                if len(line) > MAX_LINE_BYTES and line[:1] != b"D":
                    raise ProtocolError(f"reply longer than {MAX_LINE_BYTES} bytes")
                return line
            if len(self._buffer) > MAX_LINE_BYTES:
                if self._buffer[:1] == b"D":
                    shown = bytes(self._buffer[:MAX_LINE_BYTES])
                    self.sample_stats.refuse(f"sample line {shown!r}...: longer than {MAX_LINE_BYTES} bytes without a newline")
                    self._buffer.clear()
                    self._discarding = True
                    continue
                raise ProtocolError(f"reply longer than {MAX_LINE_BYTES} bytes without a newline")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self.port.timeout = remaining
            if read is None:  # a port object with readline only
                chunk = self.port.readline()
            else:
                waiting = getattr(self.port, "in_waiting", 0) or 0
                chunk = read(max(1, min(int(waiting), MAX_LINE_BYTES + 1 - len(self._buffer))))
            if chunk:
                self._buffer += chunk

    @staticmethod
    def _check_payload(line: bytes, reply: Reply, raw: bytes) -> None:
        """An acknowledgement carries a payload only for the handshake (``<version> <channels>``)."""
        if line[:1] == b"H":
            try:
                parse_handshake_ack(reply)
            except BoardVersionError as e:
                raise VersionMismatch(e.board_version, reply.line, reply) from None
        elif reply.payload:
            raise ProtocolError(f"reply {raw!r}: an acknowledgement of {line[:1].decode()} carries no payload")

    def _check_encodable(self) -> None:
        """Refuse, before anything is written, limits whose ``P`` lines exceed the protocol's line length."""
        widest = tuple(max(abs(a), abs(b), 9999) for a, b in zip(self.limits.min_us, self.limits.max_us, strict=True))
        try:
            encode_pulses(SEQ_MODULUS - 1, widest)
        except ProtocolError:
            n = len(widest)
            raise CommandRejected(f"{n} channels do not fit a P line of at most {MAX_LINE_BYTES} bytes "
                                  "(the protocol carries at most 15 servos)") from None  # fmt: skip

    def _fail(self, exc: LinkError) -> None:
        """Best-effort stop (unless the peer is silent or the port failed), then close; re-raise."""
        if not isinstance(exc, LinkLost) or isinstance(exc, ReplyRefused):
            try:
                self.port.write(encode_stop(self._seq))
                self.sent_lines.append(encode_stop(self._seq))
            except (serial.SerialException, OSError):
                pass
        self.close()
        raise exc

    # ------------------------------------------------------------------ API
    def handshake(self) -> None:
        """``H`` then one ``L`` per channel."""
        n = len(self.limits.min_us)
        try:
            self._check_encodable()
        except CommandRejected:
            self.close()  # nothing was sent: no stop line is owed
            raise
        try:
            self.port.reset_input_buffer()
            self._buffer.clear()
            self._handshake_reply(n)
            for ch in range(n):
                self._transact(encode_limits(self._seq, ch + 1, self.limits.min_us[ch], self.limits.max_us[ch]), self.settings.ack_timeout_s)
        except LinkError as e:
            self._fail(e)
        self._ready = True

    def _handshake_reply(self, n: int) -> Reply:
        """``H`` and its acknowledgement, repeated while the board boots (:class:`LinkSettings`);
        :class:`VersionMismatch` if the board speaks another version.

        Final at once: a version refusal, a RANGE or STATE refusal, a port failure. Retried until
        ``handshake_timeout_s``: silence, an unreadable line and the firmware refusing a fragment
        of a line the bootloader cut (CHECKSUM, PARSE, SEQ); after the timeout the last of those
        is raised (silence: :class:`AckTimeout` naming the attempts).
        """
        settings = self.settings
        deadline = time.monotonic() + settings.handshake_timeout_s
        attempts = 0
        noise: LinkError | None = None  # the last refused answer (more telling than silence)
        while True:
            attempts += 1
            started = time.monotonic()
            self._seq = 0  # every H carries 0 (a stale acknowledgement of an earlier attempt is as good)
            wait = max(min(settings.handshake_retry_s, deadline - started), 1e-3)
            try:
                reply = self._transact(encode_handshake(0, n, settings.pwm_hz), wait, lockstep=False)
                break
            except PeerError as e:
                if e.reply.error_code is ErrorCode.VERSION:
                    raise VersionMismatch(_stated_version(e.reply.payload), e.reply.line, e.reply) from None
                if e.reply.error_code not in _BOOT_NOISE:
                    raise
                noise = e
            except ReplyRefused as e:  # a version-1 board refuses without a checksum
                m = None if e.raw is None else _V1_VERSION_REFUSAL.fullmatch(e.raw)
                if m is not None:
                    raise VersionMismatch(int(m.group(1)), e.raw.decode("ascii").rstrip("\r\n")) from None
                if e.raw is not None and _well_formed(e.raw):
                    raise  # a checksummed reply with the wrong contents comes from the firmware: final
                noise = e
            except AckTimeout:
                pass
            now = time.monotonic()
            if now >= deadline:
                if noise is not None:
                    raise noise
                raise AckTimeout(f"no acknowledgement of the handshake within {settings.handshake_timeout_s:g} s "
                                 f"({attempts} attempts, one every {settings.handshake_retry_s:g} s)")  # fmt: skip
            time.sleep(max(0.0, min(started + settings.handshake_retry_s, deadline) - now))
            self.port.reset_input_buffer()
            self._buffer.clear()
        ack = parse_handshake_ack(reply)  # checked in _check_payload
        if ack.channels != n:
            raise ReplyRefused(f"handshake answered {reply.line!r}: {reply.payload[1]} channels, {n} announced")
        self.sensors = ack.sensors
        return reply

    def send_pulses(self, pulses_us: Iterable[float]) -> None:
        """Check then send one ``P`` line and wait for its acknowledgement.

        Raises
        ------
        CommandRejected, PeerError, LinkLost
            The link is closed afterwards.
        """
        if not self._ready:
            raise LinkLost("send_pulses before a successful handshake")
        pulses = tuple(int(round(p)) if math.isfinite(p) else -1 for p in pulses_us)
        why = self.limits.violation(pulses, self._last)
        if why is not None:
            self._fail(CommandRejected(why))
        try:
            line = encode_pulses(self._seq, pulses)
        except ProtocolError as e:
            self._fail(CommandRejected(str(e)))
        self.pulses_sent = pulses
        try:
            self._transact(line, self.settings.ack_timeout_s)
        except LinkError as e:
            self._fail(e)
        self._last = pulses

    def stop(self) -> None:
        """Send ``S`` (wait for its acknowledgement) and close."""
        try:
            if self._ready and not self.closed:
                self._transact(encode_stop(self._seq), self.settings.ack_timeout_s)
        except LinkError as e:
            self._fail(e)
        self.close()

    def close(self) -> None:
        """Close the port (idempotent)."""
        if not self.closed:
            self.closed = True
            self._ready = False
            try:
                self.port.close()
            except (serial.SerialException, OSError):
                pass

    def __enter__(self) -> ServoLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class StreamReport:
    """Outcome of :func:`stream_commands`.

    Attributes
    ----------
    status : LinkStatus
    frames_acknowledged : int
        ``P`` lines sent and acknowledged.
    message : str
    """

    status: LinkStatus
    frames_acknowledged: int
    message: str = ""


def stream_commands(
    link: ServoLink,
    commands: Iterable[Sequence[float]],
    period_s: float,
    realtime: bool = True,
    clock: Callable[[], float] = time.monotonic,
) -> StreamReport:
    """Handshake, send each command (pulse widths [us], one per channel) every ``period_s``, stop.

    Never raises a :class:`LinkError`: the outcome is in the report, and the port is closed.
    """
    count = 0
    try:
        link.handshake()
        t_next = clock()
        for cmd in commands:
            if realtime:
                delay = t_next - clock()
                if delay > 0:
                    time.sleep(delay)
                t_next += period_s
            link.send_pulses(cmd)
            count += 1
        link.stop()
    except CommandRejected as e:
        return StreamReport(LinkStatus.REJECTED, count, str(e))
    except PeerError as e:
        return StreamReport(LinkStatus.PEER_ERROR, count, str(e))
    except LinkLost as e:
        return StreamReport(LinkStatus.LOST, count, str(e))
    finally:
        link.close()
    return StreamReport(LinkStatus.COMPLETED, count, "")
