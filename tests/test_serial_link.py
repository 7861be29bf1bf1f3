"""End-to-end tests of the serial transport against the board emulator on a pseudo-terminal.

The peer is :class:`cauto_opt.drive.emulator.BoardEmulator`: a port of the firmware's parser
written independently of the host side (its own parser and checksum, nothing from
cauto_opt.drive.protocol), so an encoder bug cannot be hidden by a matching decoder bug. It
replays the golden transcript exactly as the firmware under simavr does (test below and
tests/test_firmware_hil.py), so "the emulator refused nothing" means "the board would refuse
nothing". Faults (an error reply, silence, a closed port) are injected by the subclass below.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

from cauto_opt.analysis.ik import Method, Objective, inverse_statics
from cauto_opt.analysis.ik.problem import BendingTarget
from cauto_opt.analysis.trajectory import planning_space
from cauto_opt.analysis.trajectory.planning import PlannerSettings, WaypointPath, plan_waypoints
from cauto_opt.drive import protocol
from cauto_opt.drive.emulator import BoardEmulator, BoardLogic, seal
from cauto_opt.drive.formats import servo_pulse_widths_us
from cauto_opt.drive.serial_link import (
    CommandLimits,
    LinkSettings,
    LinkStatus,
    ReplyRefused,
    ServoLink,
    VersionMismatch,
    stream_commands,
)
from cauto_opt.model.design import PRESETS
from cauto_opt.model.servo import pulse_widths_from_servo_angles
from tests.firmware_harness.transcript import read_transcript

RATE_HZ = 100.0


class Peer(BoardEmulator):
    """The board emulator with injected faults, counted from the k-th P line received (1-based):
    ``error_at`` answers it with an E, ``silent_after`` answers nothing after it, ``close_after``
    closes the port after it, ``garble_at`` answers it with ``garble(reply)`` instead of its
    reply (a damaged or malformed line); ``handshake_reply`` replaces the reply to ``H``."""

    def __init__(self, channels: int, error_at: int | None = None, silent_after: int | None = None,
                 close_after: int | None = None, garble_at: int | None = None, garble=None,
                 handshake_reply: str | None = None, boot_s: float = 0.0, first_handshake_reply: str | None = None,
                 never_answer_handshake: bool = False) -> None:  # fmt: skip
        super().__init__(link_timeout_ms=None, channels=channels)
        self.error_at, self.silent_after, self.close_after = error_at, silent_after, close_after
        self.garble_at, self.garble, self.handshake_reply = garble_at, garble, handshake_reply
        # ``boot_s``: like an Arduino's bootloader after the port opens, every line in the first
        # boot_s seconds goes unanswered; ``first_handshake_reply`` replaces the reply to the first
        # H answered (a refused fragment); ``never_answer_handshake``: H is never answered.
        self.boot_s, self.first_handshake_reply, self.never_answer_handshake = boot_s, first_handshake_reply, never_answer_handshake
        self.booted_at = math.inf
        self.injected: list[str] = []
        self.closed = False

    def start(self) -> None:
        self.booted_at = time.monotonic() + self.boot_s
        super().start()

    @property
    def received_pulses(self) -> list[bytes]:
        return [line for line in self.lines if line.startswith(b"P")]

    @property
    def problems(self) -> list[str]:
        """Error replies of the board itself (not injected): what a real board would have refused."""
        return [r for r in self.replies if r.startswith("E") and r not in self.injected]

    def override_reply(self, line: bytes, reply: str, accepted: bool) -> str | None:
        if time.monotonic() < self.booted_at or (line.startswith(b"H") and self.never_answer_handshake):
            return ""
        if line.startswith(b"H") and self.first_handshake_reply is not None:
            text, self.first_handshake_reply = self.first_handshake_reply, None
            self.injected.append(text)
            return text
        if line.startswith(b"H") and self.handshake_reply is not None:
            self.injected.append(self.handshake_reply)
            return self.handshake_reply
        if not line.startswith(b"P"):
            return None
        k = len(self.received_pulses)
        if self.close_after is not None and k > self.close_after:
            os.close(self._master)
            self._master = -1
            self.closed = True
            return ""
        if self.silent_after is not None and k > self.silent_after:
            return ""
        if self.error_at is not None and k == self.error_at:
            text = seal(f"E {line.split()[1].decode()} RANGE refused by test")
            self.injected.append(text)
            return text
        if self.garble_at is not None and k == self.garble_at:
            text = self.garble(reply)
            self.injected.append(text)
            return text
        return None


@pytest.fixture()
def peer_factory():
    made: list[Peer] = []

    def make(channels: int, **kw) -> Peer:
        p = Peer(channels, **kw)
        p.start()
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()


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


def _finish(peer: Peer) -> None:
    time.sleep(0.05)  # the last reply's effects (S) are recorded
    peer.close()


def test_stream_completes_and_peer_sees_every_frame(space, commands, peer_factory):
    peer = peer_factory(space.design.n_tendons)
    rep = stream_commands(_link(space, peer.device), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    _finish(peer)
    assert rep.status is LinkStatus.COMPLETED, rep
    assert rep.frames_acknowledged == commands.shape[0]
    assert peer.problems == []
    np.testing.assert_array_equal(np.array(peer.outputs), np.rint(commands).astype(int))
    assert peer.lines[0].startswith(b"H 0 ") and peer.lines[-1].startswith(b"S ")
    assert peer.board.state == "stopped"


def test_limits_sent_match_design(space):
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


def test_peer_error_stops_cleanly(space, commands, peer_factory):
    peer = peer_factory(space.design.n_tendons, error_at=10)
    rep = stream_commands(_link(space, peer.device), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    _finish(peer)
    assert rep.status is LinkStatus.PEER_ERROR, rep
    assert rep.frames_acknowledged == 9
    assert len(peer.received_pulses) == 10  # nothing after the refused frame
    assert peer.lines[-1].startswith(b"S ")  # best-effort stop
    assert peer.problems == []


def test_silent_peer_is_detected_as_lost(space, commands, peer_factory):
    peer = peer_factory(space.design.n_tendons, silent_after=5)
    t0 = time.monotonic()
    rep = stream_commands(_link(space, peer.device, ack=0.1), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    elapsed = time.monotonic() - t0
    _finish(peer)
    assert rep.status is LinkStatus.LOST, rep
    assert rep.frames_acknowledged == 5
    assert len(peer.received_pulses) == 6  # one unacknowledged frame, then nothing
    assert elapsed < 5.0  # it gave up instead of hanging (generous; not a timing benchmark)


def test_closed_peer_is_detected_as_lost(space, commands, peer_factory):
    peer = peer_factory(space.design.n_tendons, close_after=3)
    rep = stream_commands(_link(space, peer.device, ack=0.2), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    _finish(peer)
    assert peer.closed
    assert rep.status is LinkStatus.LOST, rep
    assert rep.frames_acknowledged == 3


@pytest.mark.parametrize("bad", ["range", "step", "nan"])
def test_out_of_limit_command_is_never_sent(space, commands, peer_factory, bad):
    peer = peer_factory(space.design.n_tendons)
    cmds = commands[:20].tolist()
    if bad == "range":
        cmds[12] = [2500.0, 1500.0, 1500.0, 1500.0]
        cmds[11] = cmds[12]  # a jump-free approach to the bad value is still out of range
    elif bad == "step":
        cmds[12] = [c + 200.0 for c in cmds[11]]
    else:
        cmds[12] = [float("nan")] * 4
    rep = stream_commands(_link(space, peer.device), cmds, 1.0 / RATE_HZ, realtime=False)
    _finish(peer)
    assert rep.status is LinkStatus.REJECTED, rep
    assert peer.problems == []  # the peer never saw an out-of-range pulse
    assert len(peer.received_pulses) == len(peer.outputs) == rep.frames_acknowledged
    assert peer.lines[-1].startswith(b"S ")


def test_open_missing_device_is_input_error(space):
    from cauto_opt.errors import InputError

    with pytest.raises(InputError, match="--port"):
        _link(space, "/dev/does-not-exist-cauto")


def test_cli_stream_over_pty(space, peer_factory, tmp_path, capsys):
    import json

    from cauto_opt.cli.main import main

    peer = peer_factory(space.design.n_tendons)
    dev = peer.device
    stick = tmp_path / "stick.csv"
    stick.write_text("time_s,x,y\n0,0,0\n0.1,1,0\n0.6,0,1\n1.0,0,0\n1.2,0,0\n")
    # a generous acknowledgement timeout: this tests the CLI's plumbing, not the 0.2 s real-time
    # default, which a loaded test machine (two workers, load average 6-7) occasionally missed
    rc = main(["stream", "--port", dev, "--joystick", str(stick), "--no-realtime", "--report-json", "--ack-timeout", "2"])
    out = json.loads(capsys.readouterr().out)
    _finish(peer)
    assert rc == 0, (out["message"], out)
    assert out["link_status"] == "completed" and out["trajectory_status"] == "ok"
    assert peer.problems == []
    assert len(peer.outputs) == out["frames_acknowledged"] > 100
    # released stick: back to the centre, held against the load (backbone compressed by the
    # tensions: ~20 us above the unloaded 1500 us), pulses from one inverse_statics call
    cm = space.commands
    ref = inverse_statics(space.design, BendingTarget(0.0, 0.0), cm.load, Objective.PRETENSION, Method.SQP, cm.pretension_N)
    assert list(peer.outputs[-1]) == pulse_widths_from_servo_angles(space.design, ref.servo_angles_rad).astype(int).tolist()
    assert list(peer.outputs[-1]) != [1500] * 4


def _check_reply(line: bytes, reply: str, expect: str) -> None:
    assert len(reply) + 1 <= protocol.MAX_LINE_BYTES
    r = protocol.parse_reply((reply + "\n").encode())  # the host's strict parser, checksum included
    assert reply == expect, f"{line!r}: {reply!r}, expected {expect!r}"
    assert (r.kind == "E") == (r.error_code is not None)


def test_emulator_replays_the_golden_transcript(peer_factory):
    """The golden transcript (the firmware's replies under simavr, written by
    tests/firmware_harness/regenerate.py and replayed by tests/test_firmware_hil.py), over the pty
    byte by byte: every reply exactly as written there, checksum included; refused pulses are never
    output."""
    import serial

    steps = read_transcript()
    peer = peer_factory(4)
    port = serial.Serial(peer.device, 115200, timeout=2.0)
    try:
        for line, expect in steps:
            port.write(line)
            raw = port.readline()
            assert raw.endswith(b"\n"), f"no reply to {line!r}"
            _check_reply(line, raw.decode("ascii").rstrip("\n"), expect)
    finally:
        port.close()
    accepted = [line for line, e in steps if line.startswith(b"P") and e.startswith("A")]
    assert [tuple(int(x) for x in line.split(b"*")[0].split()[2:]) for line in accepted] == peer.outputs


def test_emulator_logic_is_not_lenient():
    """The transcript check can fail: a board that acknowledged everything would not match it."""
    steps = read_transcript()
    board = BoardLogic()
    replies = [board.line(line.rstrip(b"\n"))[0] for line, _ in steps]
    assert sum(r.startswith("E") for r in replies) == sum(e.startswith("E") for _, e in steps) > 20
    with pytest.raises(AssertionError):
        _check_reply(b"P 3 1500 1500 1500 1500*43", seal("A 3"), seal("E 3 STATE no handshake"))
    # and a reply without its checksum fails the host's parser before any comparison
    with pytest.raises(protocol.ProtocolError, match="no checksum"):
        _check_reply(b"S 4*47", "A 4", "A 4")


def test_emulator_link_watchdog_holds_and_refuses():
    """No accepted line for the link timeout: the session is stopped (last pulses held), P
    refused with STATE until a new handshake, as the firmware does."""
    import serial

    with BoardEmulator(link_timeout_ms=100) as emu:
        port = serial.Serial(emu.device, 115200, timeout=2.0)
        seq = 0

        def send(line: bytes) -> str:
            port.write(line)
            return port.readline().decode().rstrip("\n")

        assert send(protocol.encode_handshake(0, 4, 50)) == "A 0 3 4 none*7C"  # checksum: protocol.md
        for ch in range(1, 5):
            assert send(protocol.encode_limits(ch, ch, 900, 2100)) == seal(f"A {ch}")
        seq = 5
        for k in range(5):
            assert send(protocol.encode_pulses(seq, [1500 + k] * 4)) == seal(f"A {seq}")
            seq += 1
            time.sleep(0.02)  # well inside the timeout
        assert emu.watchdog_fired == 0
        time.sleep(0.3)
        assert emu.watchdog_fired == 1
        refused = send(protocol.encode_pulses(seq, [1600] * 4))
        assert refused.startswith(f"E {seq} STATE") and "link lost" in refused
        assert protocol.parse_reply((refused + "\n").encode()).error_code is protocol.ErrorCode.STATE
        assert emu.board.pulses == (1504,) * 4  # held
        assert send(protocol.encode_handshake(0, 4, 50)) == "A 0 3 4 none*7C"
        port.close()


def test_emulator_seals_replies_with_the_nmea_checksum():
    """Reference values computed by hand in docs/protocol.md (0x41 ^ 0x20 ^ 0x35 = 0x54)."""
    assert seal("A 5") == "A 5*54"
    assert seal("A 0 2 4") == "A 0 2 4*57"
    assert BoardLogic().too_long()[0] == "E -1 PARSE line too long or bytes lost*1C"


def _bad_checksum(reply: str) -> str:
    body, _, cs = reply.rpartition("*")
    return f"{body}*{int(cs, 16) ^ 0x01:02X}"


@pytest.mark.parametrize(
    ("garble", "why"),
    [
        (lambda r: r.rpartition("*")[0], "no checksum"),
        (_bad_checksum, "wrong checksum"),
        (lambda r: r[:-2] + "zz", "malformed checksum"),
        (lambda r: seal(r.rpartition("*")[0] + " "), "malformed"),  # checksum right, grammar off
        (lambda r: seal(r.rpartition("*")[0].replace("A ", "A 0")), "malformed"),  # leading zero
        (lambda r: seal(r.rpartition("*")[0] + " 7"), "carries no payload"),
    ],
    ids=["missing", "wrong", "not-hex", "trailing-space", "leading-zero", "payload"],
)
def test_damaged_or_malformed_reply_from_the_board_is_refused(space, commands, peer_factory, garble, why):
    """The emulator answers the 7th P line with a damaged or malformed version of its reply: the
    host refuses it (ProtocolError naming the reply and the line it answered), writes its
    best-effort S and ends the stream as lost, after the 6 frames acknowledged before."""
    peer = peer_factory(space.design.n_tendons, garble_at=7, garble=garble)
    link = _link(space, peer.device)
    link.handshake()
    for cmd in commands[:6].tolist():
        link.send_pulses(cmd)
    with pytest.raises(ReplyRefused, match=why) as info:
        link.send_pulses(commands[6].tolist())
    _finish(peer)
    assert isinstance(info.value, protocol.ProtocolError)
    (bad,) = peer.injected
    assert repr(bad.encode())[2:-1] in str(info.value)  # names the reply ...
    assert peer.lines[-2].decode() in str(info.value)  # ... and the P line it answered
    assert peer.lines[-1].startswith(b"S ")
    assert link.closed and len(peer.outputs) == 7


def test_damaged_reply_ends_the_stream_as_lost(space, commands, peer_factory):
    peer = peer_factory(space.design.n_tendons, garble_at=10, garble=_bad_checksum)
    rep = stream_commands(_link(space, peer.device), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    _finish(peer)
    assert rep.status is LinkStatus.LOST and rep.frames_acknowledged == 9
    assert "wrong checksum" in rep.message and "protocol violation" in rep.message


@pytest.mark.parametrize(
    ("reply", "version"),
    [("E 0 VERSION board speaks version 1", 1),  # a version-1 board: no checksum
     (seal("E 0 VERSION board speaks version 4"), 4),
     (seal("A 0 2 4"), 2)],  # fmt: skip  # a version-2 board acknowledges without sensors
    ids=["v1-refusal", "v4-refusal", "v2-ack"],
)
def test_version_mismatch_is_a_clear_error(space, commands, peer_factory, reply, version):
    peer = peer_factory(space.design.n_tendons, handshake_reply=reply)
    link = _link(space, peer.device)
    with pytest.raises(VersionMismatch) as info:
        link.handshake()
    _finish(peer)
    msg = str(info.value)
    assert info.value.board_version == version
    assert f"board speaks version {version}, this host version {protocol.PROTOCOL_VERSION}" in msg
    assert reply in msg and "cauto-opt firmware flash" in msg
    assert link.closed and peer.lines[-1].startswith(b"S ")
    rep = stream_commands(_link(space, peer_factory(4, handshake_reply=reply).device), commands.tolist(), 0.01, realtime=False)
    assert rep.status is LinkStatus.PEER_ERROR and "protocol version mismatch" in rep.message



def _boot_link(space, device, timeout_s: float = 3.0):
    limits = CommandLimits.from_space(space, 1.0 / RATE_HZ)
    return ServoLink.open(device, limits, LinkSettings(ack_timeout_s=0.5, handshake_timeout_s=timeout_s, handshake_retry_s=0.25))


def test_handshake_waits_for_a_booting_board(space, commands, peer_factory):
    """An Arduino resets when its port opens; its bootloader swallows the first second of lines.
    The host repeats H (seq 0 every time) until the firmware answers, then streams as usual."""
    peer = peer_factory(space.design.n_tendons, boot_s=1.0)
    t0 = time.monotonic()
    rep = stream_commands(_boot_link(space, peer.device), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    elapsed = time.monotonic() - t0
    _finish(peer)
    handshakes = [ln for ln in peer.lines if ln.startswith(b"H")]
    assert rep.status is LinkStatus.COMPLETED, rep.message
    assert len(handshakes) >= 4 and all(ln.split()[1] == b"0" for ln in handshakes)
    assert elapsed >= 1.0 and peer.problems == []


def test_refused_fragment_during_boot_is_retried(space, commands, peer_factory):
    """The firmware refusing a line the bootloader cut (CHECKSUM) is boot noise: H is sent again."""
    peer = peer_factory(space.design.n_tendons, first_handshake_reply=seal("E 0 CHECKSUM bad checksum"))
    rep = stream_commands(_boot_link(space, peer.device), commands.tolist(), 1.0 / RATE_HZ, realtime=False)
    _finish(peer)
    assert rep.status is LinkStatus.COMPLETED, rep.message
    assert sum(ln.startswith(b"H") for ln in peer.lines) == 2


def test_silent_board_fails_the_handshake_after_the_timeout(space, peer_factory):
    from cauto_opt.drive.serial_link import AckTimeout

    peer = peer_factory(space.design.n_tendons, never_answer_handshake=True)
    link = _boot_link(space, peer.device, timeout_s=1.0)
    t0 = time.monotonic()
    with pytest.raises(AckTimeout, match=r"within 1 s \(4 attempts, one every 0.25 s\)"):
        link.handshake()
    elapsed = time.monotonic() - t0
    _finish(peer)
    assert 0.9 <= elapsed <= 2.0 and link.closed


def test_well_formed_wrong_handshake_reply_fails_at_once(space, peer_factory):
    """A checksummed acknowledgement with the wrong fields comes from the firmware, not from a
    booting board: refused at once, not retried for the handshake timeout."""
    peer = peer_factory(space.design.n_tendons, handshake_reply=seal("A 0 3 4"))
    link = _boot_link(space, peer.device, timeout_s=3.0)
    t0 = time.monotonic()
    with pytest.raises(ReplyRefused, match="3 fields"):
        link.handshake()
    _finish(peer)
    assert time.monotonic() - t0 < 1.0
    assert sum(ln.startswith(b"H") for ln in peer.lines) == 1


def test_emulator_link_watchdog_counts_board_time_in_lockstep():
    """In lockstep board time advances only with the host's P lines, as the firmware's does under the
    simavr harness: a host silent for longer than the link timeout on the wall clock (a loaded
    machine) keeps its session; the watchdog is a board-time timeout, like the firmware's frame count."""
    import serial

    with BoardEmulator(link_timeout_ms=100, lockstep_period_s=0.01) as emu:
        port = serial.Serial(emu.device, 115200, timeout=2.0)

        def send(line: bytes) -> str:
            port.write(line)
            return port.readline().decode().rstrip("\n")

        assert send(protocol.encode_handshake(0, 4, 50)) == "A 0 3 4 none*7C"
        for ch in range(1, 5):
            assert send(protocol.encode_limits(ch, ch, 900, 2100)) == seal(f"A {ch}")
        assert send(protocol.encode_pulses(5, [1500] * 4)) == seal("A 5")
        time.sleep(0.3)  # three link timeouts of wall time, no board time
        assert emu.watchdog_fired == 0
        assert send(protocol.encode_pulses(6, [1510] * 4)) == seal("A 6")
        assert emu.clock_us == 20_000  # two lockstep periods
        port.close()
