"""Hardware in the loop without hardware: the built servo firmware (.hex) runs on a simulated
ATmega328P (simavr, tests/firmware_harness/sim_board.c) with its UART on a pty, driven by the real
``cauto-opt stream``; every simulated PWM pulse is measured from the pin trace (cycle timestamps
at 16 MHz, 62.5 ns).

Skipped, with a warning naming the missing packages, only where gcc-avr/avr-libc/libsimavr are not
installed (.ci/run installs them).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

from cauto_opt.drive import firmware, protocol
from tests.firmware_harness.hil import (
    CPU_HZ,
    FRAME_CYCLES,
    LED_PIN,
    SERVO_PINS,
    Host,
    SimBoard,
    accepted_pulses,
    acknowledged_seq,
    build_harness,
    check_pulses,
    frame_periods_us,
    stream_cli,
    toolchain_problem,
)
from tests.firmware_harness.transcript import read_transcript

RATE_HZ = 100.0
MS = CPU_HZ // 1000


@pytest.fixture(scope="module")
def hil(tmp_path_factory):
    why = toolchain_problem()
    if why:
        warnings.warn(why, stacklevel=1)
        pytest.skip(why)
    d = tmp_path_factory.mktemp("hil")
    return SimpleNamespace(dir=d, fw=firmware.build(d / "fw"), harness=build_harness(d))


def _board(hil, tmp_path, hex_path=None) -> SimBoard:
    return SimBoard(hil.harness, hex_path or hil.fw.hex_path, tmp_path / "sim.log")


def _assert_frame_rate(log, since: int, until: int) -> int:
    """Servo 1 rises exactly every 20 ms (+-1 us) in [since, until], no frame missing."""
    periods = frame_periods_us(log, since, until)
    assert periods, "no PWM frames"
    assert max(abs(p - 20000.0) for p in periods) <= 1.0, f"frame periods {min(periods)}..{max(periods)} us"
    return len(periods)


@pytest.mark.slow
def test_stream_experiment_every_pulse_as_commanded(hil, tmp_path):
    """`cauto-opt stream --joystick experiment` (paper §3.2, real time at 100 Hz) through the
    simulated board: every PWM frame's four pulses are the widths of an acknowledged P line to
    +-1 us, the frame rate holds at 50 Hz under the serial traffic, the pose is held after S."""
    from cauto_opt.analysis.trajectory.joystick import experiment_stick_script

    with _board(hil, tmp_path) as sim:
        rc, summary, err = stream_cli(sim.pty, "--joystick", "experiment", "--rate", str(RATE_HZ))
        time.sleep(0.3)
        log = sim.stop()
    n = len(experiment_stick_script(RATE_HZ))
    assert summary["link_status"] == "completed", (summary["message"], err[-2000:])
    assert summary["frames_acknowledged"] == n
    acc = accepted_pulses(log)
    assert len(acc) == n  # the board acknowledged every P the host sent, no error reply
    assert not [t.text for t in log.tx if t.text.startswith("E")]
    stats = check_pulses(log, tolerance_us=1.0)
    session_s = (acc[-1][1] - acc[0][1]) / CPU_HZ
    assert stats["frames"] >= 50 * session_s - 2
    # distinct commanded poses were really output (the stream moves the servos)
    widths = np.array([w for _, w in log.frames()])
    assert np.ptp(widths, axis=0).min() > 100.0
    frames = _assert_frame_rate(log, acc[0][1], log.end)
    assert frames >= 50 * session_s
    # after S (last line): LED off, last pulses held until the end of the run
    s_ack = next(t for t in reversed(log.tx) if acknowledged_seq(t) == summary["frames_acknowledged"] + 5)
    led = [e for e in log.edges[LED_PIN] if e[0] > acc[0][1]]
    assert led == [(led[0][0], 0)] and led[0][0] >= s_ack.first - MS
    held = [w for start, w in log.frames() if start > s_ack.cycle + FRAME_CYCLES]
    assert len(held) >= 10
    assert all(max(abs(a - b) for a, b in zip(w, acc[-1][2], strict=True)) <= 1.0 for w in held)


@pytest.mark.slow
@pytest.mark.parametrize("timeout_ms", [firmware.DEFAULT_LINK_TIMEOUT_MS, 200])
def test_watchdog_on_a_silent_link_holds_the_pose(hil, tmp_path, timeout_ms):
    """No valid line for the link timeout: the board stops the session (LED off, then blinking),
    keeps outputting the last pulses (hold last pose), refuses P until a new handshake."""
    hexf = hil.fw.hex_path if timeout_ms == firmware.DEFAULT_LINK_TIMEOUT_MS else \
        firmware.build(hil.dir / f"fw{timeout_ms}", link_timeout_ms=timeout_ms).hex_path
    limits = [(900, 2100)] * 4
    last = [1519, 1400, 1600, 1700]
    with _board(hil, tmp_path, hexf) as sim:
        host = Host(sim.pty)
        host.handshake(limits)
        for k in range(20):
            assert host.pulses([1500 + k, 1400, 1600, 1700]).startswith("A ")
            time.sleep(0.01)

        def fired(log):
            acc = accepted_pulses(log)
            return len(acc) == 20 and any(c > acc[-1][1] and v == 0 for c, v in log.edges[LED_PIN])

        sim.wait_for(fired, timeout_s=10 * timeout_ms / 1000 + 5)
        time.sleep(0.5)  # silent for a while longer: blinking, pose held
        refused = host.pulses([1600, 1400, 1600, 1700])
        assert refused.startswith(f"E {host.seq - 1} STATE") and "link lost" in refused, refused
        host.handshake(limits)
        assert host.pulses([1650, 1450, 1650, 1750]).startswith("A ")
        time.sleep(0.1)
        host.close()
        log = sim.stop()
    acc = accepted_pulses(log)
    assert len(acc) == 21 and acc[19][2] == tuple(last)
    t_last, t_new = acc[19][1], acc[20][1]
    t_h = next(r for r in reversed(log.rx) if r.text.startswith("H ")).cycle  # the new handshake
    off = [c for c, v in log.edges[LED_PIN] if t_last < c < t_h]
    # fires between the timeout and one PWM frame later, measured from the last acknowledged line
    delay_ms = (off[0] - t_last) / MS
    assert timeout_ms <= delay_ms <= timeout_ms + 20.5, delay_ms
    # then blinks (toggles every 200 ms) until the new handshake turns it on steadily
    toggles = np.diff(off) / MS
    assert len(off) >= 2 and np.all(np.abs(toggles - 200.0) < 0.5), toggles
    led_after = [v for c, v in log.edges[LED_PIN] if c < t_new][-1:] + [v for c, v in log.edges[LED_PIN] if c >= t_new]
    assert led_after == [1], "LED not steadily on in the new session"
    # the pose is held through the silence and the refusal: every frame, no gap in the frames
    held = [w for start, w in log.frames() if t_last + FRAME_CYCLES < start < t_new]
    silent_s = (t_new - t_last) / CPU_HZ
    assert len(held) >= 50 * silent_s - 3
    assert all(max(abs(a - b) for a, b in zip(w, last, strict=True)) <= 1.0 for w in held)
    _assert_frame_rate(log, acc[0][1], log.end)
    check_pulses(log)


def test_golden_transcript_and_refused_frames_never_output(hil, tmp_path):
    """Replay tests/firmware_harness/golden_transcript.txt (handshake refusals, limits, range,
    corrupt and malformed lines, sequence errors, stop): every reply exactly as written there
    (checksum included), accepted by the host's strict parser; refused pulses never reach a pin,
    accepted ones do."""
    steps = read_transcript()
    with _board(hil, tmp_path) as sim:
        host = Host(sim.pty)
        for line, expect in steps:
            reply = host.send(line)
            assert len(reply) + 1 <= protocol.MAX_LINE_BYTES
            r = protocol.parse_reply((reply + "\n").encode())
            assert reply == expect, f"{line!r}: {reply!r}, expected {expect!r}"
            assert (r.kind == "E") == (r.error_code is not None)
            if reply.startswith("A") and line.startswith(b"P"):
                time.sleep(0.08)  # let it reach the pins (at most two frame starts + its pulses)
        host.close()
        log = sim.stop()
    acc = accepted_pulses(log)
    accepted = {p for _, _, p in acc}
    assert len(accepted) == sum(1 for line, e in steps if line.startswith(b"P") and e.startswith("A"))
    check_pulses(log)  # every frame shows an acknowledged P
    seen = {tuple(round(x) for x in w) for _, w in log.frames()}
    assert seen == accepted, "each accepted P was output, nothing else"
    refused = [tuple(int(x) for x in line.split(b"*")[0].split()[2:]) for line, e in steps
               if line.startswith(b"P") and "RANGE" in e]
    assert refused and not seen & set(refused)


@pytest.mark.slow
def test_reset_mid_stream_is_recovered(hil, tmp_path):
    """The board resets while `cauto-opt stream` runs: the host stops with an error, no pulse
    leaves the board until a new session commands one, and the next stream runs normally."""
    csv = tmp_path / "stick.csv"
    csv.write_text("time_s,x,y\n0,0,0\n0.2,0.6,0.2\n1.2,0,0\n2.0,0,0\n")
    long_csv = tmp_path / "long.csv"
    long_csv.write_text("time_s,x,y\n0,0,0\n0.2,0.5,0\n1.5,0,0.5\n3,-0.5,0\n4.5,0,-0.5\n6,0,0\n8,0,0\n")
    with _board(hil, tmp_path) as sim:
        cmd = [sys.executable, "-m", "cauto_opt.cli.main", "stream", "--port", sim.pty, "--json", "--joystick", str(long_csv)]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=dict(os.environ, MPLBACKEND="Agg"))
        try:
            sim.wait_for(lambda log: len(accepted_pulses(log)) >= 150, timeout_s=60)
            sim.reset()
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        first = json.loads(out)
        assert first["link_status"] in ("peer_error", "lost"), first
        assert 150 <= first["frames_acknowledged"] < 801
        time.sleep(0.3)  # the fresh board, unattended
        rc, second, err2 = stream_cli(sim.pty, "--joystick", str(csv))
        time.sleep(0.2)
        log = sim.stop()
    assert second["link_status"] == "completed", (second["message"], err2[-2000:])
    assert second["frames_acknowledged"] == 201
    (reset,) = log.resets
    acc = accepted_pulses(log)
    before = [a for a in acc if a[1] < reset]
    after = [a for a in acc if a[1] > reset]
    assert len(before) == first["frames_acknowledged"] and len(after) == 201
    # the line in flight at the reset: refused by the fresh board (it was sent after the reset) or
    # lost with the UART's buffer (cut by the reset: the host times out); never output
    second_h = next(r for r in log.rx if r.first > reset and r.text.startswith("H "))
    between = [t.text for t in log.tx if reset < t.first < second_h.cycle]
    if first["link_status"] == "peer_error":
        assert between and between[0].startswith("E ") and " STATE " in between[0], between
        # after the error the host sends its best-effort stop (protocol.py: ``S`` after any error);
        # the fresh board may acknowledge it before the next handshake, depending on timing
        stops = {r.text.split()[1].split("*")[0] for r in log.rx if reset < r.first < second_h.cycle and r.text.startswith("S ")}
        assert all(t.startswith("A ") and t.split("*")[0].split()[1] in stops for t in between[1:]) and len(between) <= 2, between
    else:
        assert between == [], between
    # nothing on the servo pins from the reset until the second session's first P
    for pin in SERVO_PINS:
        assert not [c for c, v in log.edges[pin] if v == 1 and reset < c < after[0][1]], pin
    check_pulses(log)  # both sessions: every frame as commanded
    _assert_frame_rate(log, after[0][1], log.end)
