"""The evdev joystick: raw input_event parsing (recorded fixture written here), axis
normalisation, the low-pass filter, a live stream of events (a FIFO standing in for the device),
``cauto-opt stream --joystick`` with a recording and a live stream, and a virtual uinput device
where the machine has /dev/uinput."""

from __future__ import annotations

import fcntl
import glob
import json
import math
import os
import struct
import threading
import time

import numpy as np
import pytest

from cauto_opt.analysis.trajectory.joystick import StickFilter
from cauto_opt.cli.main import main
from cauto_opt.drive import joystick_device as jd
from cauto_opt.drive.emulator import BoardEmulator
from cauto_opt.errors import InputError

EV_SYN, EV_KEY, EV_ABS = 0, 1, 3
T0 = 1_700_000_000.0  # recordings carry absolute timestamps


def _ev(t: float, typ: int, code: int, value: int) -> bytes:
    """An input_event written independently of jd.encode_event (struct timeval = two C longs)."""
    sec = int(t)
    return struct.pack("@llHHi", sec, round((t - sec) * 1e6), typ, code, value)


def _frame(t: float, x: int | None = None, y: int | None = None) -> bytes:
    out = b""
    if x is not None:
        out += _ev(t, EV_ABS, 0, x)
    if y is not None:
        out += _ev(t, EV_ABS, 1, y)
    return out + _ev(t, EV_SYN, 0, 0)


def _recording() -> bytes:
    """Centre; full right at 0.10 s; full forward (evdev y = minimum) at 0.30 s; a dropped stretch
    (its values must be ignored) at 0.50 s; released at 0.70 s; a frame at 1.00 s ends it."""
    return b"".join([
        _frame(T0 + 0.00, 0, 0),
        _ev(T0 + 0.05, EV_KEY, 0x120, 1),  # a button: ignored
        _ev(T0 + 0.05, EV_SYN, 0, 0),
        _frame(T0 + 0.10, x=32767),
        _frame(T0 + 0.30, x=0, y=-32768),
        _ev(T0 + 0.50, EV_ABS, 0, -32768),
        _ev(T0 + 0.50, EV_SYN, 3, 0),  # SYN_DROPPED
        _ev(T0 + 0.52, EV_ABS, 1, 32767),
        _ev(T0 + 0.52, EV_SYN, 0, 0),  # ends the dropped stretch: not applied
        _frame(T0 + 0.70, x=0, y=0),
        _frame(T0 + 1.00, x=0, y=0),
    ])


def test_event_size_and_encoder():
    assert jd.EVENT_SIZE == struct.calcsize("@llHHi") == (24 if struct.calcsize("l") == 8 else 16)
    assert jd.encode_event(T0 + 0.25, EV_ABS, 1, -5) == _ev(T0 + 0.25, EV_ABS, 1, -5)


def test_recorded_file_on_the_control_grid(tmp_path):
    f = tmp_path / "stick.evdev"
    f.write_bytes(_recording())
    s = jd.read_event_file(f, 100.0)
    assert s.shape == (101, 2)
    np.testing.assert_allclose(s[0:10], 0.0, atol=1e-4)  # centre until 0.10 s
    np.testing.assert_allclose(s[10:30], [[1.0, 0.0]] * 20, atol=1e-4)  # right
    np.testing.assert_allclose(s[30:70], [[0.0, 1.0]] * 40, atol=1e-4)  # forward (y inverted), the dropped part ignored
    np.testing.assert_allclose(s[70:], 0.0, atol=1e-4)  # released


def test_decoder_counts_and_bad_files(tmp_path):
    dec = jd.EventDecoder(jd.StickAxes())
    frames = dec.feed(_recording()[:7])  # partial record: kept for the next feed
    assert frames == [] and dec.frames == 0
    dec.feed(_recording()[7:])
    assert dec.frames == 6 and dec.dropped == 1
    bad = tmp_path / "bad.evdev"
    bad.write_bytes(_recording()[:-3])
    with pytest.raises(InputError, match="multiple"):
        jd.read_event_file(bad, 100.0)
    empty = tmp_path / "nosyn.evdev"
    empty.write_bytes(_ev(T0, EV_ABS, 0, 5))
    with pytest.raises(InputError, match="SYN_REPORT"):
        jd.read_event_file(empty, 100.0)


def test_axis_range_normalisation_and_inversion():
    r = jd.AxisRange(0, 255)
    assert r.normalise(0) == -1.0 and r.normalise(255) == 1.0
    assert r.normalise(128) == pytest.approx(0.5 / 127.5)
    assert r.normalise(400) == 1.0  # saturates
    axes = jd.StickAxes(x_range=r, y_range=r, invert_x=True, invert_y=False)
    dec = jd.EventDecoder(axes)
    dec.feed(_frame(0.0, 0, 255))
    assert dec.deflection == (1.0, 1.0)
    with pytest.raises(InputError):
        jd.AxisRange(5, 5)


def test_stick_filter_is_a_first_order_lag():
    rate, fc = 100.0, 2.0
    f = StickFilter(fc, rate)
    out = [f.step(1.0, -1.0) for _ in range(200)]
    a = 1.0 - math.exp(-2 * math.pi * fc / rate)
    for n in (1, 5, 20):
        assert out[n - 1][0] == pytest.approx(1.0 - (1.0 - a) ** n)
        assert out[n - 1][1] == pytest.approx(-(1.0 - (1.0 - a) ** n))
    tau_steps = rate / (2 * math.pi * fc)  # about 63 % after one time constant
    assert out[round(tau_steps) - 1][0] == pytest.approx(1 - math.exp(-1), abs=0.03)
    assert StickFilter(0.0, rate).step(0.3, 0.4) == (0.3, 0.4)  # off
    noisy = np.random.default_rng(0).normal(0, 0.1, (2000, 2))
    smooth = np.array(list(StickFilter(fc, rate).apply(noisy)))
    assert smooth[100:].std() < 0.3 * noisy.std()
    assert StickFilter(fc, rate).step(float("nan"), 1.0) == (0.0, 0.0)
    with pytest.raises(InputError):
        StickFilter(60.0, rate)  # above Nyquist


def _fifo_writer(path: str, chunks: list[tuple[float, bytes]], start_when=None) -> tuple[int, threading.Thread]:
    """A thread writing ``chunks`` (delay [s], bytes) into the FIFO; with ``start_when``, only once it
    returns true (a stick moved while the stream still plans is stale by the time it streams: the
    stream starts from the stick's current state, as with a real device)."""
    fd = os.open(path, os.O_RDWR)  # does not block; the reader then never sees a premature EOF

    def run():
        deadline = time.monotonic() + 300.0
        while start_when is not None and not start_when() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
        for delay, data in chunks:
            time.sleep(delay)
            os.write(fd, data)
        time.sleep(0.1)
        os.close(fd)

    return fd, threading.Thread(target=run, daemon=True)


def test_live_joystick_samples_without_blocking_and_centres_at_the_end(tmp_path):
    path = str(tmp_path / "event-fifo")
    os.mkfifo(path)
    _, writer = _fifo_writer(path, [(0.0, _frame(0.0, 16384, 0)), (0.1, _frame(0.1, 32767, -32768))])
    live = jd.LiveJoystick(path, duration_s=10.0)
    assert not live.kernel_ranges  # a FIFO: no EVIOCGABS, default range
    writer.start()
    samples, t0 = [], time.monotonic()
    for s in live:
        samples.append(s)
        time.sleep(0.01)
    writer.join(2.0)
    assert time.monotonic() - t0 < 5.0
    assert live.end_reason == "device closed"
    assert samples[0] == (0.0, 0.0)  # nothing yet: centre, and the read did not block
    assert any(abs(x - 16384 / 32767.5) < 1e-3 and abs(y) < 1e-3 for x, y in samples)
    assert any(x == 1.0 and y == 1.0 for x, y in samples)
    assert samples[-1] == (0.0, 0.0)  # released at the end
    assert live.fd == -1


def test_missing_device_and_auto_without_joystick(tmp_path):
    with pytest.raises(InputError, match="--joystick"):
        jd.LiveJoystick(str(tmp_path / "event99"))
    with pytest.raises(InputError, match="auto"):
        jd.find_joystick(str(tmp_path))


@pytest.fixture()
def board():
    with BoardEmulator() as emu:
        yield emu


def _stream(port: str, joystick: str, capsys, *extra: str) -> dict:
    rc = main(["stream", "--port", port, "--joystick", joystick, "--no-realtime", "--report-json", *extra])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out
    return out


def test_cli_recording_streams_the_same_as_the_equivalent_csv(tmp_path, capsys):
    """The recording and a CSV of the deflections it holds (written by hand) give identical P lines."""
    rec = tmp_path / "stick.evdev"
    rec.write_bytes(_recording())
    csv = tmp_path / "stick.csv"
    csv.write_text("time_s,x,y\n0,0,0\n0.1,1,0\n0.3,0,1\n0.7,0,0\n1.0,0,0\n")
    outputs = []
    for joystick in (rec, csv):
        with BoardEmulator() as emu:
            out = _stream(emu.device, str(joystick), capsys)
            time.sleep(0.05)
            outputs.append(list(emu.outputs))
        assert out["link_status"] == "completed" and out["trajectory_status"] == "ok"
    assert out["joystick"]["source"] == "csv"
    assert len(outputs[0]) > 100 and outputs[0] == outputs[1]
    assert len({p for p in outputs[0]}) > 50  # the stick moved the servos


def test_cli_filter_changes_the_stream(tmp_path, capsys):
    rec = tmp_path / "stick.evdev"
    rec.write_bytes(_recording())
    outs = []
    for hz in ("0", "1"):
        with BoardEmulator() as emu:
            out = _stream(emu.device, str(rec), capsys, "--joystick-filter-hz", hz)
            time.sleep(0.05)
            outs.append(list(emu.outputs))
        assert out["joystick"]["filter_hz"] == float(hz)
    assert outs[0] != outs[1] and outs[0][-1] == outs[1][-1]  # both back at the centre


def test_cli_live_device_stream_ends_at_the_centre(tmp_path, capsys, board):
    """A live event stream (FIFO) through `stream`: streamed while it runs; when the device goes
    away the torso is brought back to the centre and the stream stops normally."""
    path = str(tmp_path / "event-fifo")
    os.mkfifo(path)
    # the stick is pushed once the board receives pulses (the stream plans first: its pretension
    # comes from the worst stick motion)
    _, writer = _fifo_writer(path, [(0.0, _frame(0.0, 0, -32768)), (0.8, _frame(0.8, 0, 0))], start_when=lambda: bool(board.outputs))
    writer.start()
    out = _stream(board.device, path, capsys, "--joystick-range", "-32768,32767")
    time.sleep(0.05)
    writer.join(2.0)
    assert out["joystick"]["source"] == "device" and out["joystick"]["end"] == "device closed"
    assert out["link_status"] == "completed" and out["trajectory_status"] == "ok"
    assert out["joystick"]["frames"] == 2
    first, last = board.outputs[0], board.outputs[-1]
    assert max(abs(a - b) for a, b in zip(first, last, strict=True)) <= 1  # back where it started
    assert len(set(board.outputs)) > 20  # and moved in between


# --------------------------------------------------------------------------------------- uinput
def _ioc(d: int, nr: int, size: int) -> int:
    return (d << 30) | (size << 16) | (ord("U") << 8) | nr


UI_SET_EVBIT, UI_SET_KEYBIT, UI_SET_ABSBIT = _ioc(1, 100, 4), _ioc(1, 101, 4), _ioc(1, 103, 4)
UI_DEV_CREATE, UI_DEV_DESTROY = _ioc(0, 1, 0), _ioc(0, 2, 0)


def _uinput_problem() -> str | None:
    if not os.path.exists("/dev/uinput"):
        return "uinput test SKIPPED: /dev/uinput does not exist here (no uinput module / not exposed to this container)"
    if not os.access("/dev/uinput", os.W_OK):
        return "uinput test SKIPPED: /dev/uinput is not writable by this user"
    return None


def test_uinput_virtual_joystick_is_found_and_read(tmp_path):
    why = _uinput_problem()
    if why:
        pytest.skip(why)
    name = f"cauto-opt test stick {os.getpid()}".encode()
    fd = os.open("/dev/uinput", os.O_WRONLY | os.O_NONBLOCK)
    try:
        fcntl.ioctl(fd, UI_SET_EVBIT, EV_KEY)
        fcntl.ioctl(fd, UI_SET_KEYBIT, 0x120)  # BTN_TRIGGER: a joystick
        fcntl.ioctl(fd, UI_SET_EVBIT, EV_ABS)
        for code in (0, 1):
            fcntl.ioctl(fd, UI_SET_ABSBIT, code)
        absmax, absmin = [0] * 64, [0] * 64
        absmax[0] = absmax[1] = 1023
        os.write(fd, struct.pack("80sHHHHi64i64i64i64i", name, 3, 0x1234, 0x5678, 1, 0, *absmax, *absmin, *[0] * 64, *[0] * 64))
        fcntl.ioctl(fd, UI_DEV_CREATE)
        node = None
        for _ in range(50):
            for n in glob.glob("/sys/class/input/event*/device/name"):
                with open(n, "rb") as fh:
                    if fh.read().strip() == name:
                        node = "/dev/input/" + n.split("/")[4]
            if node and os.path.exists(node):
                break
            time.sleep(0.1)
        assert node, "virtual device did not appear"
        live = jd.LiveJoystick(node, duration_s=5.0)
        assert live.kernel_ranges and live.axes.x_range == jd.AxisRange(0, 1023)
        os.write(fd, _frame(0.0, 1023, 0))
        time.sleep(0.1)
        assert live.sample() == (1.0, 1.0)
        live.close()
        assert jd.find_joystick() in {node} | {p for p in glob.glob("/dev/input/event*")}
    finally:
        try:
            fcntl.ioctl(fd, UI_DEV_DESTROY)
        finally:
            os.close(fd)


def test_live_stream_commands_equal_the_numpy_pulse_conversion():
    """JoystickStream's commands (the planner's plain-float pulse widths) equal
    pulse_widths_from_servo_angles (numpy, quantised) of the commanded state, every cycle."""
    from cauto_opt.analysis.trajectory import planning_space
    from cauto_opt.analysis.trajectory.joystick import JoystickMapping
    from cauto_opt.drive.live import JoystickStream
    from cauto_opt.model.design import PRESETS
    from cauto_opt.model.servo import pulse_widths_from_servo_angles

    space = planning_space(PRESETS["larmbot"])
    rng = np.random.default_rng(5)
    sticks = np.clip(np.cumsum(rng.normal(0.0, 0.08, (300, 2)), axis=0), -1.0, 1.0)
    stream = JoystickStream(JoystickMapping(space), sticks, 100.0)
    commands = list(stream)
    assert len(commands) >= 300
    servo_map = stream.planner._servo_map
    for k, cmd in enumerate(commands):
        ref = pulse_widths_from_servo_angles(space.design, servo_map.servo_angles(*stream._pos[k]), quantise=True).tolist()
        assert cmd == ref, f"seed 5, cycle {k}, position {stream._pos[k]}"
