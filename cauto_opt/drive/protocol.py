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
    <channels> <sensors>*HH`` (``<sensors>``: what it found at boot, :class:`SensorSet`) or an
    error (``VERSION`` if it speaks another version, its text ending in that version; ``RANGE``
    if it has fewer channels).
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
    Acknowledgement of the host line ``seq`` (handshake payload: ``<version> <channels>
    <sensors>``; no payload otherwise). ``<sensors>`` is ``none`` or the sensors found at boot
    joined by ``+`` in this order: ``imu`` (MPU-6050 at 0x68), ``ina`` (INA219 at 0x40),
    ``lc<k>`` (``k`` HX711 load cells, on tendons 1..k), e.g. ``imu+ina+lc4``, ``imu``, ``ina+lc2``.
``D <n> <t> <ax> <ay> <az> <gx> <gy> <gz> <vbus> <cur> <pwr>[ <lc_1> .. <lc_k>]*HH``
    Sensor sample, unsolicited, ``SAMPLE_HZ`` times a second while a session is open (after an
    accepted ``H`` until ``S`` or the link watchdog) and the board found at least one sensor.
    Every field is fixed-width upper-case hexadecimal: ``n`` the sample counter mod 65536 (4
    digits; the host counts gaps: a sample the board could not send still counts), ``t`` the board
    time of the sample [us] mod 2**32 (8 digits), the six MPU-6050 registers ACCEL_X/Y/Z and
    GYRO_X/Y/Z (4 digits each, the 16 register bits: two's complement), the INA219 bus voltage,
    current and power registers (4 digits each, raw), then one field per load cell the handshake
    announced (6 digits, the HX711's 24 bits: two's complement). A field the board could not read
    this time (sensor absent, bus timed out, a silent load cell) is ``-``. Conversions:
    :func:`acc_m_s2`, :func:`gyro_rad_s`, :func:`bus_voltage_V`, :func:`current_A`,
    :func:`power_W`, :func:`tension_N`.
``E <seq> <code> <text>*HH``
    Error for the line ``seq`` (``-1`` if unreadable). ``code`` is one of :class:`ErrorCode`, the
    text one or more words. The controller keeps the last valid pulses; the host stops streaming.

:func:`parse_board_line` takes any controller line (``A``, ``E`` or ``D``); :func:`parse_reply`
accepts exactly this grammar: the kind, one space, the sequence number (no
sign, no leading zeros, below 65536, or ``-1`` in ``E``), fields of printable ASCII other than
``*`` separated by single spaces, the checksum, then ``\\n`` or ``\\r\\n``. A reply whose checksum
is missing, wrong or in lower case, or whose grammar is off, is refused with
:class:`ProtocolError` naming the line; the host then treats the peer as lost.

Versions: 1 had no checksum on replies; 2 has; 3 (this one) adds the sensors to the handshake
acknowledgement and the ``D`` sample lines, everything else as 2. A board of another version
refuses the handshake (``E 0 VERSION``); the host reports a version mismatch, also for a
version-1 board whose refusal carries no checksum, and for an acknowledgement naming another
version (:func:`parse_handshake_ack`: ``A 0 2 4`` from a version-2 board).

Flow
----
Stop-and-wait: the host sends one line and waits for its ``A`` before the next one (at 115200
baud a ``P`` line and its ``A`` take about 3 ms, well inside a 10 ms control period). No ``A``
within the acknowledgement timeout means the peer is lost: the host stops sending and closes the
port. ``D`` lines arrive between the replies at any time of a session; the host sets them aside
while it waits for an ``A`` (a ``D`` line is never a reply). A controller should also stop (hold
or detach) when no ``P`` arrives for several PWM frames.

Example::

    H 0 3 4 50*7A                ->  A 0 3 4 none*7C
    L 1 1 892 2108*74            ->  A 1*50
    ...                              (L 2 .. L 4)
    P 5 1500 1500 1500 1500*45   ->  A 5*54
    S 6*45                       ->  A 6*57
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from cauto_opt.errors import CautoOptError

__all__ = [
    "ACCEL_LSB_PER_G",
    "CHECKSUM_MARK",
    "GYRO_LSB_PER_DEG_S",
    "INA219_BUS_LSB_V",
    "INA219_CALIBRATION",
    "INA219_CONFIG",
    "INA219_CURRENT_LSB_A",
    "INA219_POWER_LSB_W",
    "INA219_SHUNT_OHM",
    "LOADCELLS_MAX",
    "LOADCELL_N_PER_COUNT",
    "MAX_LINE_BYTES",
    "PROTOCOL_VERSION",
    "SAMPLE_HZ",
    "STANDARD_GRAVITY",
    "BoardVersionError",
    "ErrorCode",
    "HandshakeAck",
    "ProtocolError",
    "Reply",
    "SensorSample",
    "SensorSet",
    "acc_m_s2",
    "bus_voltage_V",
    "checksum",
    "current_A",
    "encode_handshake",
    "encode_limits",
    "encode_pulses",
    "encode_sample_line",
    "encode_stop",
    "frame",
    "gyro_rad_s",
    "parse_board_line",
    "parse_handshake_ack",
    "parse_reply",
    "power_W",
    "tension_N",
]

#: 3: the handshake acknowledgement names the sensors, ``D`` sample lines (2: every reply carries
#: the ``*HH`` checksum; 1: host lines only).
PROTOCOL_VERSION = 3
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
    line = _checked_line(raw, name)
    body = line.rpartition(CHECKSUM_MARK.encode())[0]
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


# ---------------------------------------------------------------------------------------------
# Version 3: sensors

#: Rate of the ``D`` lines while a session is open [Hz] (the firmware's sampling schedule).
SAMPLE_HZ = 100
#: Kind letter of a sample line.
SAMPLE_KIND = "D"
#: Load cells (HX711, one per tendon) the protocol carries at most.
LOADCELLS_MAX = 4
#: ``<sensors>`` of a board that found none.
SENSORS_NONE = "none"

#: Standard gravity [m/s^2] (the accelerometer's g).
STANDARD_GRAVITY = 9.80665
#: MPU-6050 accelerometer at +-2 g (ACCEL_CONFIG 0x1C = 0x00): counts per g (datasheet table 6.2).
ACCEL_LSB_PER_G = 16384.0
#: MPU-6050 gyro at +-250 deg/s (GYRO_CONFIG 0x1B = 0x00): counts per deg/s (datasheet table 6.1).
GYRO_LSB_PER_DEG_S = 131.0
#: Registers the firmware writes at boot (address: value): PWR_MGMT_1 wake with the X gyro's
#: PLL as clock, SMPLRT_DIV 4 (1 kHz / 5 = 200 Hz), CONFIG DLPF 3 (44 Hz accel / 42 Hz gyro),
#: GYRO_CONFIG +-250 deg/s, ACCEL_CONFIG +-2 g.
MPU6050_INIT = {0x6B: 0x01, 0x19: 0x04, 0x1A: 0x03, 0x1B: 0x00, 0x1C: 0x00}
MPU6050_ADDRESS = 0x68
MPU6050_WHO_AM_I_REG = 0x75
MPU6050_WHO_AM_I = 0x68
MPU6050_ACCEL_XOUT_H = 0x3B
MPU6050_GYRO_XOUT_H = 0x43

INA219_ADDRESS = 0x40
#: Shunt of the usual INA219 module (R100) [ohm].
INA219_SHUNT_OHM = 0.1
#: Current register LSB [A] (0.1 mA: +-3.2768 A full scale, the +-320 mV PGA range over 0.1 ohm).
INA219_CURRENT_LSB_A = 1e-4
#: Power register LSB [W]: 20 x the current LSB (datasheet 8.5.1).
INA219_POWER_LSB_W = 20 * INA219_CURRENT_LSB_A
#: Calibration register: trunc(0.04096 / (current_LSB x R_shunt)) (datasheet equation 1) = 4096.
INA219_CALIBRATION = int(0.04096 / (INA219_CURRENT_LSB_A * INA219_SHUNT_OHM) + 1e-9)
#: Configuration register: 32 V bus range, PGA /8 (+-320 mV), 12-bit bus and shunt ADC
#: (532 us each), shunt and bus continuous (the power-on default 0x399F).
INA219_CONFIG = 0x399F
#: Bus voltage register: bits 15..3 in 4 mV (bit 1 CNVR, bit 0 OVF).
INA219_BUS_LSB_V = 0.004

#: Default HX711 scale [N per count]: a 5 kg bar load cell of 1 mV/V at 5 V excitation on channel
#: A, gain 128 (+-20 mV full scale over +-2**23 counts): 5 kg g over 5 mV -> 2**23 / 4 counts.
#: Per channel scale and offset are the host's (``parse_board_line(..., loadcell_scale=...)``).
LOADCELL_N_PER_COUNT = 5.0 * STANDARD_GRAVITY / (2**23 * 5.0 / 20.0)

_SENSORS_RE = re.compile(r"(?:(imu)(?:\+|$))?(?:(ina)(?:\+|$))?(?:lc([1-9])$)?")
_HEX_RE = {n: re.compile(rb"[0-9A-F]{%d}" % n) for n in (4, 6, 8)}
_N_IMU, _N_INA = 6, 3


class BoardVersionError(ProtocolError):
    """The board's handshake acknowledgement names another protocol version than the host's.

    Attributes
    ----------
    board_version : int or None
        The version the board named (None if unreadable).
    """

    def __init__(self, message: str, board_version: int | None) -> None:
        super().__init__(message)
        self.board_version = board_version


@dataclass(frozen=True)
class SensorSet:
    """The sensors a board found at boot (its handshake acknowledgement's ``<sensors>``).

    Attributes
    ----------
    imu : bool
        MPU-6050 at I2C 0x68 (WHO_AM_I 0x68).
    ina : bool
        INA219 at I2C 0x40.
    loadcells : int
        HX711 load cells on tendons 1..loadcells (0..LOADCELLS_MAX).
    """

    imu: bool = False
    ina: bool = False
    loadcells: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.loadcells, int) and 0 <= self.loadcells <= LOADCELLS_MAX):
            raise ValueError(f"loadcells: {self.loadcells!r}; allowed 0..{LOADCELLS_MAX}")

    @property
    def any(self) -> bool:
        """Whether the board has at least one sensor (then it sends ``D`` lines)."""
        return self.imu or self.ina or self.loadcells > 0

    def token(self) -> str:
        """The handshake field: ``none`` or e.g. ``imu+ina+lc4``."""
        parts = (["imu"] if self.imu else []) + (["ina"] if self.ina else []) + ([f"lc{self.loadcells}"] if self.loadcells else [])
        return "+".join(parts) or SENSORS_NONE

    @classmethod
    def parse(cls, text: str) -> SensorSet:
        """The inverse of :meth:`token`; :class:`ProtocolError` naming ``text`` otherwise."""
        if text == SENSORS_NONE:
            return cls()
        m = None if text.endswith("+") else _SENSORS_RE.fullmatch(text)
        if m is None or not any(m.groups()) or (m.group(3) is not None and int(m.group(3)) > LOADCELLS_MAX):
            raise ProtocolError(f"sensors field {text!r}: expected 'none' or imu, ina, lc1..lc{LOADCELLS_MAX} "
                                "joined by '+' in that order (e.g. 'imu+ina+lc4')")  # fmt: skip
        return cls(imu=m.group(1) is not None, ina=m.group(2) is not None, loadcells=int(m.group(3) or 0))


@dataclass(frozen=True)
class HandshakeAck:
    """A handshake acknowledgement of this protocol version: ``A 0 <version> <channels> <sensors>``."""

    version: int
    channels: int
    sensors: SensorSet


def parse_handshake_ack(reply: Reply) -> HandshakeAck:
    """The payload of the acknowledgement of ``H``.

    The version is checked first: an acknowledgement naming another version (``A 0 2 4`` from a
    version-2 board) raises :class:`BoardVersionError` naming both versions, whatever follows.

    Raises
    ------
    BoardVersionError
        Another version.
    ProtocolError
        Not an acknowledgement, or a payload other than ``<version> <channels> <sensors>``.
    """
    if reply.kind != "A" or not reply.payload:
        raise ProtocolError(f"handshake answered {reply.line!r}: expected 'A 0 {PROTOCOL_VERSION} <channels> <sensors>'")
    v = reply.payload[0]
    if v != str(PROTOCOL_VERSION):
        version = int(v) if v.isdigit() and len(v) <= 5 else None
        which = f"version {version}" if version is not None else f"an unreadable version {v!r}"
        raise BoardVersionError(f"handshake answered {reply.line!r}: the board speaks {which}, this host version "
                                f"{PROTOCOL_VERSION}", version)  # fmt: skip
    if len(reply.payload) != 3 or not reply.payload[1].isdigit():
        raise ProtocolError(f"handshake answered {reply.line!r}: a version-{PROTOCOL_VERSION} acknowledgement carries "
                            "3 fields (version, channels, sensors)")  # fmt: skip
    return HandshakeAck(int(v), int(reply.payload[1]), SensorSet.parse(reply.payload[2]))


def _s16(v: int) -> int:
    return v - 0x10000 if v & 0x8000 else v


def _s24(v: int) -> int:
    return v - 0x1000000 if v & 0x800000 else v


def acc_m_s2(counts: Sequence[int]) -> tuple[float, ...]:
    """Accelerometer counts (+-2 g) -> specific force [m/s^2] (+g along up at rest)."""
    return tuple(c / ACCEL_LSB_PER_G * STANDARD_GRAVITY for c in counts)


def gyro_rad_s(counts: Sequence[int]) -> tuple[float, ...]:
    """Gyro counts (+-250 deg/s) -> angular velocity [rad/s]."""
    return tuple(math.radians(c / GYRO_LSB_PER_DEG_S) for c in counts)


def bus_voltage_V(raw: int) -> float:
    """INA219 bus voltage register (raw 16 bits) -> volts (bits 15..3, 4 mV)."""
    return (raw >> 3) * INA219_BUS_LSB_V


def current_A(raw: int) -> float:
    """INA219 current register (raw 16 bits, two's complement) -> amperes."""
    return _s16(raw) * INA219_CURRENT_LSB_A


def power_W(raw: int) -> float:
    """INA219 power register (raw 16 bits, unsigned) -> watts."""
    return raw * INA219_POWER_LSB_W


def tension_N(counts: int, scale_N_per_count: float = LOADCELL_N_PER_COUNT, offset_counts: float = 0.0) -> float:
    """HX711 counts (signed 24 bit) -> tension [N]: ``(counts - offset) * scale``."""
    return (counts - offset_counts) * scale_N_per_count


_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True)
class SensorSample:
    """A parsed ``D`` line, in SI units (NaN where the board sent ``-``) and raw.

    Attributes
    ----------
    counter : int
        Sample counter mod 65536.
    board_time_us : int
        Board time of the sample [us] mod 2**32.
    acc_m_s2, gyro_rad_s : tuple of float, shape (3,)
        Specific force [m/s^2] and angular velocity [rad/s] in the IMU frame (NaN: not read).
    bus_V, current_A, power_W : float
        Servo supply (NaN: not read).
    tensions_N : tuple of float or None
        One per announced load cell (NaN: silent cell); None without load cells.
    imu_raw : tuple of (int or None), shape (6,)
        ACCEL_X/Y/Z, GYRO_X/Y/Z counts (signed).
    ina_raw : tuple of (int or None), shape (3,)
        Bus voltage, current, power registers (raw 16 bits).
    loadcell_raw : tuple of (int or None)
        HX711 counts (signed 24 bit).
    line : str
        The line as received without its line end.
    """

    counter: int
    board_time_us: int
    acc_m_s2: tuple[float, ...]
    gyro_rad_s: tuple[float, ...]
    bus_V: float
    current_A: float
    power_W: float
    tensions_N: tuple[float, ...] | None
    imu_raw: tuple[int | None, ...]
    ina_raw: tuple[int | None, ...]
    loadcell_raw: tuple[int | None, ...]
    line: str = field(default="", compare=False)


def _hex_field(v: int | None, digits: int) -> str:
    if v is None:
        return "-"
    return f"{int(v) & ((1 << (4 * digits)) - 1):0{digits}X}"


def encode_sample_line(counter: int, board_time_us: int, imu: Sequence[int | None] | None = None,
                       ina: Sequence[int | None] | None = None, loadcells: Sequence[int | None] = ()) -> bytes:  # fmt: skip
    """A ``D`` line as a board writes it (``None`` or an absent group: ``-`` fields).

    ``imu``: 6 signed counts, ``ina``: 3 raw registers, ``loadcells``: signed 24-bit counts."""
    imu = tuple(imu) if imu is not None else (None,) * _N_IMU
    ina = tuple(ina) if ina is not None else (None,) * _N_INA
    if len(imu) != _N_IMU or len(ina) != _N_INA or len(loadcells) > LOADCELLS_MAX:
        raise ValueError(f"a sample line has {_N_IMU} IMU, {_N_INA} INA219 and up to {LOADCELLS_MAX} load cell fields")
    fields = [_hex_field(counter % SEQ_MODULUS, 4), _hex_field(board_time_us % 2**32, 8)]
    fields += [_hex_field(v, 4) for v in (*imu, *ina)]
    fields += [_hex_field(v, 6) for v in loadcells]
    return frame(SAMPLE_KIND + " " + " ".join(fields))


def _parse_sample(raw: bytes, line: bytes, name: str, sensors: SensorSet | None,
                  loadcell_scale: float | Sequence[float], loadcell_offset: float | Sequence[float]) -> SensorSample:  # fmt: skip
    body = line[:-3]
    parts = body.split(b" ")
    n_lc = len(parts) - 3 - _N_IMU - _N_INA
    grammar = (f"expected 'D <n:4 hex> <t_us:8 hex> <6 IMU fields:4 hex> <3 INA219 fields:4 hex>"
               f"[ <load cell:6 hex> x 1..{LOADCELLS_MAX}]*HH', '-' for a field not read")  # fmt: skip
    if parts[0] != b"D" or not 0 <= n_lc <= LOADCELLS_MAX:
        raise ProtocolError(f"{name}: {len(parts) - 1} fields; {grammar}")
    if sensors is not None and n_lc != sensors.loadcells:
        raise ProtocolError(f"{name}: {n_lc} load cell fields, the handshake announced {sensors.loadcells}")

    def num(i: int, digits: int, what: str, optional: bool = True) -> int | None:
        f = parts[i]
        if optional and f == b"-":
            return None
        if _HEX_RE[digits].fullmatch(f) is None:
            raise ProtocolError(f"{name}: field {i} ({what}) {f.decode('latin-1')!r}; {grammar}")
        return int(f, 16)

    counter = num(1, 4, "sample counter", optional=False)
    t_us = num(2, 8, "board time", optional=False)
    imu_names = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
    imu = tuple(None if (v := num(3 + i, 4, imu_names[i])) is None else _s16(v) for i in range(_N_IMU))
    ina = tuple(num(9 + i, 4, ("bus voltage", "current", "power")[i]) for i in range(_N_INA))
    lc = tuple(None if (v := num(12 + i, 6, f"load cell {i + 1}")) is None else _s24(v) for i in range(n_lc))
    scales = [loadcell_scale] * n_lc if isinstance(loadcell_scale, (int, float)) else list(loadcell_scale)
    offsets = [loadcell_offset] * n_lc if isinstance(loadcell_offset, (int, float)) else list(loadcell_offset)
    if len(scales) < n_lc or len(offsets) < n_lc:
        raise ValueError(f"loadcell_scale/loadcell_offset: one per load cell ({n_lc}) needed")
    acc = _NAN3 if None in imu[:3] else acc_m_s2(imu[:3])  # type: ignore[arg-type]
    gyro = _NAN3 if None in imu[3:] else gyro_rad_s(imu[3:])  # type: ignore[arg-type]
    nan = math.nan
    tensions = None if n_lc == 0 else tuple(nan if c is None else tension_N(c, scales[i], offsets[i]) for i, c in enumerate(lc))
    return SensorSample(
        counter=counter, board_time_us=t_us, acc_m_s2=acc, gyro_rad_s=gyro,  # type: ignore[arg-type]
        bus_V=nan if ina[0] is None else bus_voltage_V(ina[0]), current_A=nan if ina[1] is None else current_A(ina[1]),
        power_W=nan if ina[2] is None else power_W(ina[2]), tensions_N=tensions, imu_raw=imu, ina_raw=ina,
        loadcell_raw=lc, line=line.decode("ascii"),
    )


def parse_board_line(raw: bytes, *, sensors: SensorSet | None = None,
                     loadcell_scale: float | Sequence[float] = LOADCELL_N_PER_COUNT,
                     loadcell_offset: float | Sequence[float] = 0.0) -> Reply | SensorSample:  # fmt: skip
    """Any controller line: a reply (``A``/``E``, :func:`parse_reply`) or a sample (``D``).

    The checksum is checked before the grammar. ``sensors`` (the handshake's) fixes the number of
    load cell fields; ``loadcell_scale`` [N per count] and ``loadcell_offset`` [counts], one value
    or one per cell, convert the load cells (:func:`tension_N`).

    Raises
    ------
    ProtocolError
        Naming the line: too long, no line end, no or a wrong checksum, a malformed field (which one).
    """
    if not raw.startswith(SAMPLE_KIND.encode()):
        return parse_reply(raw)
    shown = raw[:MAX_LINE_BYTES]
    name = f"sample line {shown!r}" + ("..." if len(raw) > MAX_LINE_BYTES else "")
    line = _checked_line(raw, name)
    return _parse_sample(raw, line, name, sensors, loadcell_scale, loadcell_offset)


def _checked_line(raw: bytes, name: str) -> bytes:
    """``raw`` without its line end, its length, line end and checksum checked."""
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
        raise ProtocolError(f"{name}: no checksum (every line ends in '*HH', protocol version {PROTOCOL_VERSION})")
    if _CHECKSUM_RE.fullmatch(digits) is None:
        raise ProtocolError(f"{name}: malformed checksum {digits!r} (two upper-case hex digits)")
    x = 0
    for b in body:
        x ^= b
    if int(digits, 16) != x:
        raise ProtocolError(f"{name}: wrong checksum {digits.decode()} (the XOR of the bytes before '*' is {x:02X})")
    return line
