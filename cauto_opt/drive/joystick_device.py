"""A USB joystick or gamepad through Linux evdev (``/dev/input/eventN``), no extra dependency.

The kernel delivers ``struct input_event`` records (``struct timeval time; __u16 type; __u16
code; __s32 value``: native ``"llHHi"``, 24 bytes on 64-bit Linux); this module parses them with
:mod:`struct`. The stick is the ``ABS_X``/``ABS_Y`` pair (configurable codes), normalised with the
axis range the kernel reports (``EVIOCGABS``; a recorded file has no ioctl, so its range is given
or defaults to the signed 16-bit range of most gamepads) to ``x`` right and ``y`` forward, each in
[-1, 1] (evdev's Y grows toward the user, so it is inverted by default). A frame of axis values
takes effect at its ``SYN_REPORT``; after a ``SYN_DROPPED`` (the kernel's buffer overflowed) the
events up to the next ``SYN_REPORT`` are discarded and, on a device, the axes re-read.

The deflection then goes through :class:`cauto_opt.analysis.trajectory.joystick.JoystickMapping`
(paper section 3.2: direction -> phi, displacement -> theta up to the workspace border, dead zone:
centre) after an optional first-order low-pass filter
(:class:`cauto_opt.analysis.trajectory.joystick.StickFilter`).

Safety: a stick that is released (spring-centred), a device that disappears (unplugged, read
error) and the end of the session (duration, Ctrl-C) all give the centre target, so the torso
returns to the straight pose through the jerk-limited planner before the stream stops.

:func:`read_event_file` turns a recording (``cat /dev/input/eventN > stick.evdev``) into stick
samples on the control grid, timed by the events' own timestamps; :class:`LiveJoystick` samples a
device once per control cycle without blocking; :func:`find_joystick` is ``--joystick auto``.
"""

from __future__ import annotations

import errno
import fcntl
import glob
import math
import os
import select
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cauto_opt.errors import InputError

__all__ = [
    "ABS_X",
    "ABS_Y",
    "EVENT_FORMAT",
    "EVENT_SIZE",
    "AxisRange",
    "EventDecoder",
    "LiveJoystick",
    "StickAxes",
    "encode_event",
    "find_joystick",
    "read_event_file",
]

EVENT_FORMAT = "llHHi"
EVENT_SIZE = struct.calcsize(EVENT_FORMAT)
EV_SYN, EV_KEY, EV_ABS = 0x00, 0x01, 0x03
SYN_REPORT, SYN_DROPPED = 0, 3
ABS_X, ABS_Y = 0x00, 0x01
BTN_JOYSTICK, BTN_GAMEPAD, BTN_DIGI, BTN_TOUCH = 0x120, 0x130, 0x140, 0x14A
ABS_CNT, KEY_CNT = 0x40, 0x300
_ABSINFO = "6i"  # value, minimum, maximum, fuzz, flat, resolution


def _ioc(direction: int, typ: str, nr: int, size: int) -> int:
    return (direction << 30) | (size << 16) | (ord(typ) << 8) | nr


def _eviocgabs(code: int) -> int:
    return _ioc(2, "E", 0x40 + code, struct.calcsize(_ABSINFO))


def _eviocgbit(ev: int, nbytes: int) -> int:
    return _ioc(2, "E", 0x20 + ev, nbytes)


def encode_event(sec: float, typ: int, code: int, value: int) -> bytes:
    """One ``struct input_event`` (recording fixtures, tests)."""
    s = int(math.floor(sec))
    return struct.pack(EVENT_FORMAT, s, int(round((sec - s) * 1e6)), typ, code, value)


@dataclass(frozen=True)
class AxisRange:
    """Raw range of an axis; :meth:`normalise` maps it linearly to [-1, 1] (centre 0)."""

    minimum: int = -32768
    maximum: int = 32767

    def __post_init__(self) -> None:
        if not self.maximum > self.minimum:
            raise InputError("--joystick-range", (self.minimum, self.maximum), "MIN,MAX with MAX > MIN")

    def normalise(self, value: int) -> float:
        c = 0.5 * (self.minimum + self.maximum)
        h = 0.5 * (self.maximum - self.minimum)
        return max(-1.0, min(1.0, (value - c) / h))


@dataclass(frozen=True)
class StickAxes:
    """Which evdev axes are the stick and how they map to ``(x right, y forward)``."""

    x_code: int = ABS_X
    y_code: int = ABS_Y
    x_range: AxisRange = AxisRange()
    y_range: AxisRange = AxisRange()
    invert_x: bool = False
    invert_y: bool = True


class EventDecoder:
    """Incremental decoder: :meth:`feed` raw bytes, read :attr:`deflection` (the last full frame).

    Attributes
    ----------
    deflection : tuple of float
        ``(x, y)`` in [-1, 1] as of the last ``SYN_REPORT``.
    frames, dropped : int
        ``SYN_REPORT`` frames applied; ``SYN_DROPPED`` seen.
    time_us : int or None
        Timestamp of the last applied frame [us] (integer: epoch seconds in a double lose the
        microseconds).
    """

    def __init__(self, axes: StickAxes) -> None:
        self.axes = axes
        self._buf = b""
        self._raw = {axes.x_code: self._centre(axes.x_range), axes.y_code: self._centre(axes.y_range)}
        self._pending: dict[int, int] = {}
        self._dropping = False
        self.frames = 0
        self.dropped = 0
        self.time_us: int | None = None
        self.deflection = (0.0, 0.0)

    @staticmethod
    def _centre(r: AxisRange) -> int:
        return int(round(0.5 * (r.minimum + r.maximum)))

    def set_raw(self, code: int, value: int) -> None:
        """Set an axis directly (after a resynchronisation through ``EVIOCGABS``)."""
        if code in self._raw:
            self._raw[code] = value
            self._update()

    def _update(self) -> None:
        a = self.axes
        x = a.x_range.normalise(self._raw[a.x_code])
        y = a.y_range.normalise(self._raw[a.y_code])
        self.deflection = (-x if a.invert_x else x, -y if a.invert_y else y)

    def feed(self, data: bytes) -> list[tuple[int, tuple[float, float]]]:
        """Decode ``data``; the ``(time [us], deflection)`` of every frame completed by it."""
        self._buf += data
        n = len(self._buf) // EVENT_SIZE
        out = []
        for k in range(n):
            sec, usec, typ, code, value = struct.unpack_from(EVENT_FORMAT, self._buf, k * EVENT_SIZE)
            if typ == EV_SYN and code == SYN_DROPPED:
                self.dropped += 1
                self._dropping = True
                self._pending.clear()
            elif typ == EV_SYN and code == SYN_REPORT:
                if not self._dropping:
                    self._raw.update(self._pending)
                    self._update()
                    self.frames += 1
                    self.time_us = sec * 1_000_000 + usec
                    out.append((self.time_us, self.deflection))
                self._dropping = False
                self._pending.clear()
            elif typ == EV_ABS and code in self._raw and not self._dropping:
                self._pending[code] = value
        self._buf = self._buf[n * EVENT_SIZE:]
        return out


def read_event_file(path: str | Path, rate_hz: float, axes: StickAxes | None = None) -> np.ndarray:
    """Stick deflections of a recorded event stream on the control grid (sample and hold).

    Time 0 is the first event; the grid runs to the last frame. Before the first frame the stick
    is centred.

    Returns
    -------
    ndarray, shape (N, 2)
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise InputError("--joystick", str(p), f"a readable event recording ({e.strerror})") from None
    if not data or len(data) % EVENT_SIZE:
        raise InputError("--joystick", str(p), f"a recording of {EVENT_SIZE}-byte input_event records "
                         f"({len(data)} bytes is not a multiple), or a CSV file time_s,x,y")
    t0 = struct.unpack_from(EVENT_FORMAT, data, 0)
    start_us = t0[0] * 1_000_000 + t0[1]
    frames = EventDecoder(axes or StickAxes()).feed(data)
    if not frames:
        raise InputError("--joystick", str(p), "a recording with at least one SYN_REPORT frame")
    t = np.array([f[0] - start_us for f in frames], dtype=np.int64)
    if np.any(np.diff(t) < 0):
        raise InputError("--joystick", str(p), "event timestamps that do not go back")
    xy = np.array([f[1] for f in frames])
    grid_us = np.rint(np.arange(int(math.floor(t[-1] * 1e-6 * rate_hz + 1e-9)) + 1) * 1e6 / rate_hz).astype(np.int64)
    idx = np.searchsorted(t, grid_us, side="right") - 1
    out = np.where((idx >= 0)[:, None], xy[np.clip(idx, 0, None)], 0.0)
    return out


def _bits(fd: int, ev: int, count: int) -> bytes:
    buf = bytearray((count + 7) // 8)
    fcntl.ioctl(fd, _eviocgbit(ev, len(buf)), buf, True)
    return bytes(buf)


def _has(bits: bytes, code: int) -> bool:
    return bool(bits[code // 8] >> (code % 8) & 1) if code // 8 < len(bits) else False


def _is_joystick(path: str) -> bool:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError:
        return False
    try:
        absb, keyb = _bits(fd, EV_ABS, ABS_CNT), _bits(fd, EV_KEY, KEY_CNT)
    except OSError:
        return False
    finally:
        os.close(fd)
    if not (_has(absb, ABS_X) and _has(absb, ABS_Y)) or _has(keyb, BTN_TOUCH):
        return False  # touchpads and tablets have X/Y too
    return any(_has(keyb, c) for c in range(BTN_JOYSTICK, BTN_DIGI))


def find_joystick(root: str = "/dev/input") -> str:
    """``--joystick auto``: the first joystick udev names (``by-id/*-event-joystick``), else the first
    ``eventN`` with X/Y axes and joystick or gamepad buttons; :class:`InputError` if none."""
    named = sorted(glob.glob(os.path.join(root, "by-id", "*-event-joystick")))
    for p in named:
        return os.path.realpath(p)
    events = sorted(glob.glob(os.path.join(root, "event*")), key=lambda s: (len(s), s))
    for p in events:
        if _is_joystick(p):
            return p
    why = "no event devices" if not events else f"none of {len(events)} event devices is a joystick or readable"
    raise InputError("--joystick", "auto", f"a joystick or gamepad under {root} ({why}; "
                     "is the user in the 'input' group?)")


class LiveJoystick:
    """A device sampled once per control cycle (non-blocking); iterate for ``(x, y)`` per cycle.

    The iteration ends (with one centred sample, so the planner brings the torso back to the
    centre) after ``duration_s``, when :meth:`request_stop` is called (e.g. from a SIGINT handler)
    or when the device fails (unplugged). ``end_reason`` says which.

    Parameters
    ----------
    path : str
        ``/dev/input/eventN`` (or any readable stream of input_event records, e.g. a FIFO).
    axes : StickAxes or None
        None: the stick is ABS_X/ABS_Y with the ranges the kernel reports (EVIOCGABS).
    duration_s : float or None
        Session length (None: until stopped).
    """

    def __init__(self, path: str, axes: StickAxes | None = None, duration_s: float | None = None,
                 rate_hz: float = 100.0) -> None:
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
            raise InputError("--joystick-duration-s", duration_s, "a positive time [s]")
        try:
            self.fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as e:
            raise InputError("--joystick", path, f"a readable input device ({e.strerror}; "
                             "is the user in the 'input' group?)") from None
        self.path = path
        self.kernel_ranges = False
        if axes is None:
            axes = StickAxes()
            try:
                xr, yr = self._absinfo(ABS_X), self._absinfo(ABS_Y)
                axes = StickAxes(x_range=AxisRange(xr[1], xr[2]), y_range=AxisRange(yr[1], yr[2]))
                self.kernel_ranges = True
            except (OSError, InputError):
                pass  # not an evdev device (a FIFO, a file): the default range
        self.axes = axes
        self.decoder = EventDecoder(axes)
        if self.kernel_ranges:
            self._resync()
        self.duration_s = duration_s
        self.rate_hz = rate_hz
        self.end_reason: str | None = None
        self._stop = threading.Event()

    def _absinfo(self, code: int) -> tuple[int, ...]:
        buf = bytearray(struct.calcsize(_ABSINFO))
        fcntl.ioctl(self.fd, _eviocgabs(code), buf, True)
        return struct.unpack(_ABSINFO, bytes(buf))

    def _resync(self) -> None:
        for code in (self.axes.x_code, self.axes.y_code):
            try:
                self.decoder.set_raw(code, self._absinfo(code)[0])
            except OSError:
                pass

    def request_stop(self) -> None:
        self._stop.set()

    def sample(self) -> tuple[float, float] | None:
        """Read what is available; the current deflection (None once the device failed)."""
        while True:
            try:
                r, _, _ = select.select([self.fd], [], [], 0.0)
                if not r:
                    break
                data = os.read(self.fd, 64 * EVENT_SIZE)
            except OSError as e:
                if e.errno in (errno.EAGAIN, errno.EINTR):
                    break
                self.end_reason = f"device failed ({e.strerror})"
                return None
            if not data:  # end of a FIFO / file: the writer is gone
                self.end_reason = "device closed"
                return None
            dropped = self.decoder.dropped
            self.decoder.feed(data)
            if self.decoder.dropped != dropped and self.kernel_ranges:
                self._resync()
        return self.decoder.deflection

    def __iter__(self) -> Iterator[tuple[float, float]]:
        t_end = None if self.duration_s is None else time.monotonic() + self.duration_s
        try:
            while True:
                if self._stop.is_set():
                    self.end_reason = "stopped (interrupt)"
                    break
                if t_end is not None and time.monotonic() >= t_end:
                    self.end_reason = "duration reached"
                    break
                s = self.sample()
                if s is None:
                    break
                yield s
        finally:
            self.close()
        yield (0.0, 0.0)  # released: the planner brings the torso back to the centre

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
