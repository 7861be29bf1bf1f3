"""End-to-end tests of the serial transport against a pseudo-terminal peer that checks every line.

The peer below is an independent implementation of the controller side of the protocol
documented in cauto_opt.drive.protocol (its own parser and checksum), so an encoder bug cannot be
hidden by a matching decoder bug.
"""

from __future__ import annotations

import os
import re
import select
import threading
import time

import numpy as np
import pytest

from cauto_opt.analysis.ik import Method, Objective, inverse_statics
from cauto_opt.analysis.ik.problem import BendingTarget
from cauto_opt.analysis.trajectory import planning_space
from cauto_opt.analysis.trajectory.planning import PlannerSettings, WaypointPath, plan_waypoints
from cauto_opt.drive.formats import servo_pulse_widths_us
from cauto_opt.drive.serial_link import CommandLimits, LinkSettings, LinkStatus, ServoLink, stream_commands
from cauto_opt.model.design import PRESETS
from cauto_opt.model.servo import pulse_widths_from_servo_angles

LINE = re.compile(r"^([HLPS]) (\d+)((?: -?\d+)*)\*([0-9A-F]{2})$")
RATE_HZ = 100.0


def _xor(body: str) -> str:
    x = 0
    for ch in body:
        x ^= ord(ch)
    return f"{x:02X}"


class Peer(threading.Thread):
    """Controller emulator on the master side of a pty; records every check failure."""

    def __init__(self, fd: int, channels: int, error_at: int | None = None, silent_after: int | None = None,
                 close_after: int | None = None) -> None:
        super().__init__(daemon=True)
        self.fd, self.channels = fd, channels
        self.error_at, self.silent_after, self.close_after = error_at, silent_after, close_after
        self.lines: list[str] = []
        self.problems: list[str] = []
        self.pulses: list[list[int]] = []
        self.limits: dict[int, tuple[int, int]] = {}
        self.state = "idle"
        self.expect_seq = 0
        self.stop_flag = threading.Event()
        self.closed = False

    def reply(self, text: str) -> None:
        os.write(self.fd, (text + "\n").encode())

    def handle(self, line: str) -> None:
        self.lines.append(line)
        m = LINE.match(line)
        if not m:
            self.problems.append(f"unparsable line {line!r}")
            self.reply("E -1 PARSE bad line")
            return
        kind, seq, rest, cs = m.group(1), int(m.group(2)), m.group(3), m.group(4)
        if _xor(line[: line.rindex("*")]) != cs:
            self.problems.append(f"bad checksum {line!r}")
            self.reply(f"E {seq} CHECKSUM bad")
            return
        if seq != self.expect_seq and kind != "H":
            self.problems.append(f"sequence {seq}, expected {self.expect_seq}: {line!r}")
        self.expect_seq = seq + 1
        fields = [int(x) for x in rest.split()]
        if kind == "H":
            if fields != [1, self.channels, 50]:
                self.problems.append(f"bad handshake {line!r}")
            self.state = "limits"
            self.reply(f"A {seq} 1 {self.channels}")
        elif kind == "L":
            ch, lo, hi = fields
            if self.state != "limits" or not 1 <= ch <= self.channels or not 500 <= lo < hi <= 2500:
                self.problems.append(f"bad limits {line!r}")
            self.limits[ch] = (lo, hi)
            if len(self.limits) == self.channels:
                self.state = "run"
            self.reply(f"A {seq}")
        elif kind == "P":
            if self.state != "run" or len(fields) != self.channels:
                self.problems.append(f"P in state {self.state} or wrong length: {line!r}")
            for ch, p in enumerate(fields, start=1):
                lo, hi = self.limits.get(ch, (500, 2500))
                if not lo <= p <= hi:
                    self.problems.append(f"pulse {p} outside [{lo}, {hi}] on channel {ch}")
            self.pulses.append(fields)
            k = len(self.pulses)
            if self.close_after is not None and k > self.close_after:
                os.close(self.fd)
                self.closed = True
                return
            if self.silent_after is not None and k > self.silent_after:
                return
            if self.error_at is not None and k == self.error_at:
                self.reply(f"E {seq} RANGE refused by test")
                return
            self.reply(f"A {seq}")
        elif kind == "S":
            self.state = "stopped"
            self.reply(f"A {seq}")

    def run(self) -> None:
        buf = b""
        while not self.stop_flag.is_set() and not self.closed:
            r, _, _ = select.select([self.fd], [], [], 0.05)
            if not r:
                continue
            try:
                chunk = os.read(self.fd, 4096)
            except OSError:
                return
            buf += chunk
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                self.handle(raw.decode("ascii", "replace"))
                if self.closed:
                    return


@pytest.fixture()
def pty_pair():
    master, slave = os.openpty()
    yield master, os.ttyname(slave)
    os.close(slave)
    try:
        os.close(master)
    except OSError:
        pass


@pytest.fixture(scope="module")
def space():
    return planning_space(PRESETS["larmbot"])


@pytest.fixture(scope="module")
def commands(space):
    path = WaypointPath.from_configurations_deg([0, 12, 12, 0], [0, 30, 200, 0])
    res = plan_waypoints(space, path, PlannerSettings(rate_hz=RATE_HZ, check_tensions=False))
    assert res.checks.ok, res.checks.violations
    return servo_pulse_widths_us(res.trajectory)


def _link(space, device, **kw):
    limits = CommandLimits.from_space(space, 1.0 / RATE_HZ)
    return ServoLink.open(device, limits, LinkSettings(ack_timeout_s=kw.pop("ack", 0.5), handshake_timeout_s=1.0))


def test_stream_completes_and_peer_sees_every_frame(space, commands, pty_pair):
    master, dev = pty_pair
    peer = Peer(master, space.design.n_tendons)
    peer.start()
    rep = stream_commands(_link(space, dev), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    time.sleep(0.05)
    peer.stop_flag.set()
    peer.join(1.0)
    assert rep.status is LinkStatus.COMPLETED, rep
    assert rep.frames_acknowledged == commands.shape[0]
    assert peer.problems == []
    np.testing.assert_array_equal(np.array(peer.pulses), np.rint(commands).astype(int))
    assert peer.lines[0].startswith("H 0 ") and peer.lines[-1].startswith("S ")
    assert peer.state == "stopped"


def test_limits_sent_match_design(space, pty_pair):
    """The L lines carry the pulse range of the commanded tendon-length range (servo model,
    independent closed form: 90 deg + (ell - l)/rho, 2000 us over 180 deg from 500 us). A held
    tendon stretches by c F (c = 1/k_s + rho^2/k_servo in series), so the servo winds down to
    l_min - c F_max at the short end; the long end is l_max (a slack tendon carries nothing)."""
    d = space.design
    limits = CommandLimits.from_space(space, 1.0 / RATE_HZ)
    us_per_deg = (d.servo_pulse_max_us - d.servo_pulse_min_us) / d.servo_range_deg
    c = 1.0 / d.tendon_stiffness_N_per_m + d.spool_radius_m**2 / d.servo_stiffness_Nm_per_rad
    wind_deg = np.degrees((d.backbone_length_m - (d.tendon_length_min_m - c * d.tension_max_N)) / d.spool_radius_m)
    unwind_deg = np.degrees((d.tendon_length_max_m - d.backbone_length_m) / d.spool_radius_m)
    centre = d.servo_pulse_min_us + 90.0 * us_per_deg
    # rounded to the nearest quantum (1 us): what quantising an admissible angle can produce
    assert limits.max_us[0] == int(np.round(centre + wind_deg * us_per_deg))
    assert limits.min_us[0] == int(np.round(centre - unwind_deg * us_per_deg))


def test_peer_error_stops_cleanly(space, commands, pty_pair):
    master, dev = pty_pair
    peer = Peer(master, space.design.n_tendons, error_at=10)
    peer.start()
    rep = stream_commands(_link(space, dev), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    time.sleep(0.05)
    peer.stop_flag.set()
    peer.join(1.0)
    assert rep.status is LinkStatus.PEER_ERROR, rep
    assert rep.frames_acknowledged == 9
    assert len(peer.pulses) == 10  # nothing after the refused frame
    assert peer.lines[-1].startswith("S ")  # best-effort stop
    assert peer.problems == []


def test_silent_peer_is_detected_as_lost(space, commands, pty_pair):
    master, dev = pty_pair
    peer = Peer(master, space.design.n_tendons, silent_after=5)
    peer.start()
    t0 = time.monotonic()
    rep = stream_commands(_link(space, dev, ack=0.1), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    elapsed = time.monotonic() - t0
    time.sleep(0.05)
    peer.stop_flag.set()
    peer.join(1.0)
    assert rep.status is LinkStatus.LOST, rep
    assert rep.frames_acknowledged == 5
    assert len(peer.pulses) == 6  # one unacknowledged frame, then nothing
    assert elapsed < 5.0  # it gave up instead of hanging (generous; not a timing benchmark)


def test_closed_peer_is_detected_as_lost(space, commands, pty_pair):
    master, dev = pty_pair
    peer = Peer(master, space.design.n_tendons, close_after=3)
    peer.start()
    rep = stream_commands(_link(space, dev, ack=0.2), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    peer.join(1.0)
    assert rep.status is LinkStatus.LOST, rep
    assert rep.frames_acknowledged == 3


@pytest.mark.parametrize("bad", ["range", "step", "nan"])
def test_out_of_limit_command_is_never_sent(space, commands, pty_pair, bad):
    master, dev = pty_pair
    peer = Peer(master, space.design.n_tendons)
    peer.start()
    cmds = commands[:20].tolist()
    if bad == "range":
        cmds[12] = [2500.0, 1500.0, 1500.0, 1500.0]
        cmds[11] = cmds[12]  # a jump-free approach to the bad value is still out of range
    elif bad == "step":
        cmds[12] = [c + 200.0 for c in cmds[11]]
    else:
        cmds[12] = [float("nan")] * 4
    rep = stream_commands(_link(space, dev), cmds, 1.0 / RATE_HZ, realtime=False)
    time.sleep(0.05)
    peer.stop_flag.set()
    peer.join(1.0)
    assert rep.status is LinkStatus.REJECTED, rep
    assert peer.problems == []  # the peer never saw an out-of-range pulse
    sent = np.array(peer.pulses)
    assert sent.shape[0] == rep.frames_acknowledged
    assert peer.lines[-1].startswith("S ")


def test_open_missing_device_is_input_error(space):
    from cauto_opt.errors import InputError

    with pytest.raises(InputError, match="--port"):
        _link(space, "/dev/does-not-exist-cauto")


def test_cli_stream_over_pty(space, pty_pair, tmp_path, capsys):
    import json

    from cauto_opt.cli.main import main

    master, dev = pty_pair
    peer = Peer(master, space.design.n_tendons)
    peer.start()
    stick = tmp_path / "stick.csv"
    stick.write_text("time_s,x,y\n0,0,0\n0.1,1,0\n0.6,0,1\n1.0,0,0\n1.2,0,0\n")
    rc = main(["stream", "--port", dev, "--joystick", str(stick), "--no-realtime", "--report-json"])
    out = json.loads(capsys.readouterr().out)
    time.sleep(0.05)
    peer.stop_flag.set()
    peer.join(1.0)
    assert rc == 0, out
    assert out["link_status"] == "completed" and out["trajectory_status"] == "ok"
    assert peer.problems == []
    assert len(peer.pulses) == out["frames_acknowledged"] > 100
    # released stick: back to the centre, held against the load (backbone compressed by the
    # tensions: ~20 us above the unloaded 1500 us), pulses from one inverse_statics call
    cm = space.commands
    ref = inverse_statics(space.design, BendingTarget(0.0, 0.0), cm.load, Objective.PRETENSION, Method.SQP, cm.pretension_N)
    assert peer.pulses[-1] == pulse_widths_from_servo_angles(space.design, ref.servo_angles_rad).astype(int).tolist()
    assert peer.pulses[-1] != [1500] * 4
