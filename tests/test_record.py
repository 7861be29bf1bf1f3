"""Recordings (cauto_opt.drive.record, stream --record): the host's orientation fusion against closed
forms, the file read back by the calibration log reader, a full disk and a lost link that keep every
row written, garbled sample lines counted and named, an unwritable path refused before streaming,
and the co-simulated recording deterministic for a seed.

Samples are encoded by protocol.encode_sample_line (the board side's reference encoder), not by the
recorder's code."""

from __future__ import annotations

import errno
import io
import json
import math

import numpy as np
import pytest

from cauto_opt.calibration.log import read_log
from cauto_opt.cli.main import main
from cauto_opt.drive import protocol
from cauto_opt.drive.record import HOLD_SETTLE_S, MahonyFilter, Recorder, design_sha256, record_columns
from cauto_opt.model.design import PRESETS
from cauto_opt.model.servo import servo_angles_from_pulse_widths

DESIGN = PRESETS["larmbot"]
G = protocol.STANDARD_GRAVITY
SENSORS = protocol.SensorSet(imu=True, ina=True)


def _rot_zyx(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = map(float, (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def test_mahony_tilt_at_rest_and_yaw_rate_closed_form():
    """At rest the specific force R^T (0, 0, g) gives roll/pitch exactly (closed form); a constant
    gyro rate about the vertical integrates to yaw = w t while the tilt stays."""
    roll, pitch = 0.2, -0.1
    acc = _rot_zyx(roll, pitch, 0.0).T @ np.array([0, 0, G])
    f = MahonyFilter()
    f.reset_from_accelerometer(acc)
    assert f.euler_zyx() == pytest.approx((roll, pitch, 0.0), abs=1e-12)
    # a rotation about the base z at w: body rate R^T (0, 0, w); the accelerometer then reads R(t)^T g
    w, dt = 0.5, 0.01
    for k in range(1, 201):
        r = _rot_zyx(roll, pitch, w * k * dt)
        f.update(r.T @ np.array([0, 0, w]), r.T @ np.array([0, 0, G]), dt)
    assert f.euler_zyx() == pytest.approx((roll, pitch, w * 2.0), abs=1e-6)
    assert math.degrees(f.bending_angle()) == pytest.approx(math.degrees(math.acos(math.cos(roll) * math.cos(pitch))), abs=1e-6)


def test_mahony_corrects_a_wrong_start_toward_the_accelerometer():
    f = MahonyFilter()  # starts upright; the IMU is tilted 10 deg about x
    acc = _rot_zyx(math.radians(10), 0, 0).T @ np.array([0, 0, G])
    for _ in range(300):  # 3 s at 100 Hz: the proportional path (1/Kp = 1 s) has done most of it
        f.update((0, 0, 0), acc, 0.01)
    assert 8.0 < math.degrees(f.euler_zyx()[0]) < 11.0
    for _ in range(20000):  # the integral's slow pole (Ki/Kp = 0.05 /s) settles too
        f.update((0, 0, 0), acc, 0.01)
    assert math.degrees(f.euler_zyx()[0]) == pytest.approx(10.0, abs=0.01)


def _sample(counter, t_us, acc=(0.0, 0.0, G), gyro=(0.0, 0.0, 0.0), ina=(0x2EE0, 5000, 500)):
    imu = [round(a / G * protocol.ACCEL_LSB_PER_G) for a in acc] + [round(math.degrees(g) * protocol.GYRO_LSB_PER_DEG_S) for g in gyro]
    line = protocol.encode_sample_line(counter, t_us, imu, ina)
    return protocol.parse_board_line(line, sensors=SENSORS)


PULSES_A = (1582, 1582, 1582, 1582)
PULSES_B = (1600, 1582, 1564, 1582)


def _feed(rec, n=300, start_us=5_000_000, change_at=150):
    rec.begin(SENSORS)
    for k in range(n):
        rec.on_sample(_sample(k, start_us + 10_000 * k), 100.0 + 0.01 * k, PULSES_A if k < change_at else PULSES_B)
    rec.finish()


def test_recording_round_trip_through_the_calibration_log_reader(tmp_path):
    path = tmp_path / "rec.csv"
    rec = Recorder(path, DESIGN, {"firmware": "test", "port": "test"}, simulated_clock=True, still_s=0.5, start_utc="T0")
    _feed(rec)
    text = path.read_text()
    head = [ln for ln in text.splitlines() if ln.startswith("#")]
    assert head[:7] == ["# cauto-opt recording", f"# design_sha256: {design_sha256(DESIGN)}", "# firmware: test", "# protocol: 3",
                        "# port: test", "# start_utc: T0", head[6]]  # fmt: skip
    assert head[6].startswith("# orientation: fused on host (Mahony filter")
    header = next(ln for ln in text.splitlines() if not ln.startswith("#"))
    assert header.split(",") == record_columns(4, SENSORS)
    log = read_log(DESIGN, path)
    assert log.time_s.size == rec.rows_written == 300
    # simulated clock: time_s is the board's (5 s at the first sample), spaced by its 10 ms
    assert log.time_s[0] == pytest.approx(5.0) and np.allclose(np.diff(log.time_s), 0.01)
    expect_a = servo_angles_from_pulse_widths(DESIGN, np.array(PULSES_A, float))
    assert np.allclose(log.commands_rad[0], expect_a, atol=1e-8)  # 6 decimals of degrees
    assert np.allclose(log.imu_rad, 0.0, atol=1e-6) and np.allclose(log.gyro_rad_s, 0.0, atol=1e-6)
    # held: 1 from HOLD_SETTLE_S after each change on (gyro quiet), 0 at a change
    hold = log.hold
    assert hold is not None and not hold[0] and hold[int(HOLD_SETTLE_S / 0.01) + 1] and not hold[150] and hold[-1]
    cols = text.splitlines()[len(head)].split(",")
    last = text.splitlines()[-1].split(",")
    assert float(last[cols.index("bus_V")]) == pytest.approx(protocol.bus_voltage_V(0x2EE0))
    assert float(last[cols.index("power_W")]) == pytest.approx(protocol.power_W(500))
    assert last[cols.index("board_time_us")] == str(5_000_000 + 10_000 * 299) and last[cols.index("sample")] == "299"


def test_host_time_anchored_at_the_first_receipt(tmp_path):
    rec = Recorder(tmp_path / "r.csv", DESIGN, {}, simulated_clock=False, still_s=0.0, host_start=99.5)
    _feed(rec, n=20)
    log = read_log(DESIGN, tmp_path / "r.csv")
    assert log.time_s[0] == pytest.approx(0.5) and np.allclose(np.diff(log.time_s), 0.01)


def test_board_clock_wrap_is_unwrapped(tmp_path):
    rec = Recorder(tmp_path / "w.csv", DESIGN, {}, simulated_clock=True, still_s=0.0)
    rec.begin(SENSORS)
    for k in range(10):
        rec.on_sample(_sample(k, (2**32 - 50_000 + 10_000 * k) % 2**32), 0.0, PULSES_A)
    log = read_log(DESIGN, tmp_path / "w.csv")
    assert np.allclose(np.diff(log.time_s), 0.01)


class _FullDisk(io.StringIO):
    """A file that takes ``rows`` writes (the header counts as one) and then fails with ENOSPC."""

    def __init__(self, rows: int) -> None:
        super().__init__()
        self.left = rows

    def write(self, s: str) -> int:
        if self.left <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.left -= 1
        return super().write(s)


def test_full_disk_stops_cleanly_and_keeps_every_row():
    out = _FullDisk(1 + 40)
    rec = Recorder(out, DESIGN, {}, simulated_clock=True, still_s=0.0)
    _feed(rec, n=100)  # never raises
    assert rec.rows_written == 40 and "No space left on device" in rec.failure and "after 40 rows" in rec.failure
    rows = [ln for ln in out.getvalue().splitlines() if ln and not ln.startswith("#")]
    assert len(rows) == 1 + 40 and rows[-1].split(",")[-1] == "39"


def _plan_csv(tmp_path, seconds=1.5):
    """A short servo CSV: 0.5 s at the rest command, a smooth 2 deg move of servos 1 and 3, held."""
    t = np.arange(0.0, seconds, 0.01)
    base = 97.38
    s = np.clip((t - 0.5) / 0.5, 0, 1)
    sh = 10 * s**3 - 15 * s**4 + 6 * s**5
    ang = np.column_stack([base + 2 * sh, np.full_like(t, base), base - 2 * sh, np.full_like(t, base)])
    p = tmp_path / "plan.csv"
    lines = ["time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg"] + [f"{a:.6f}," + ",".join(f"{x:.6f}" for x in row) for a, row in zip(t, ang, strict=True)]
    p.write_text("\n".join(lines) + "\n")
    return str(p)


def _stream(capsys, *argv):
    rc = main(["stream", *argv, "--report-json"])
    captured = capsys.readouterr()
    return rc, (json.loads(captured.out) if captured.out.strip() else None), captured.err


def test_unwritable_record_path_is_refused_before_streaming(tmp_path, capsys, monkeypatch):
    import cauto_opt.analysis.trajectory as traj

    monkeypatch.setattr(traj, "planning_space", lambda *a, **k: pytest.fail("planned before the record path was checked"))
    bad = tmp_path / "no-such-dir" / "rec.csv"
    rc, _, err = _stream(capsys, "--port", "sim", "--sim", "python", "--record", str(bad))
    assert rc == 2 and "--record" in err and str(bad) in err and "Traceback" not in err
    assert not bad.parent.exists()


def test_cosim_recording_is_deterministic_for_a_seed(tmp_path, capsys):
    plan = _plan_csv(tmp_path)
    texts = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        rec = tmp_path / f"{name}.csv"
        rc, out, err = _stream(capsys, "--port", "sim", "--sim", "python", "--plan", plan, "--record", str(rec),
                               "--sensor-seed", str(seed), "--no-realtime", "--still-s", "0.5")  # fmt: skip
        assert rc == 0, (out, err)
        assert out["link_status"] == "completed" and out["record"]["rows"] == out["samples"]["received"] > 150
        texts.append([ln for ln in rec.read_text().splitlines() if not ln.startswith("# start_utc:")])
    assert texts[0] == texts[1]  # byte for byte but the start time
    assert texts[0] != texts[2]  # the seed matters
    log = read_log(DESIGN, tmp_path / "a.csv")
    assert log.time_s.size > 150
    # the plan moved servo 1 up and servo 3 down by 2 deg: the recorded commands show it
    assert np.degrees(log.commands_rad[-1, 0] - log.commands_rad[0, 0]) == pytest.approx(2.0, abs=0.1)


def test_garbled_sample_lines_are_counted_and_named(tmp_path, capsys, monkeypatch):
    from cauto_opt.drive import emulator

    def garble(self, counter, text):
        if counter % 10 == 5:
            return text[:-2] + ("00" if text[-2:] != "00" else "11")  # a wrong checksum
        if counter % 10 == 7:
            return emulator.seal("D 12 " + text.rpartition("*")[0][7:])  # checksum right, a 2-digit counter
        return None

    monkeypatch.setattr(emulator.BoardEmulator, "override_sample", garble)
    rec = tmp_path / "g.csv"
    rc, out, err = _stream(capsys, "--port", "sim", "--sim", "python", "--plan", _plan_csv(tmp_path, 1.0), "--record", str(rec),
                           "--no-realtime", "--still-s", "0.2")  # fmt: skip
    assert rc == 0, (out, err)
    s = out["samples"]
    assert out["link_status"] == "completed"
    total = s["received"] + s["garbled"]
    assert s["garbled"] == sum(1 for c in range(total) if c % 10 in (5, 7)) > 10
    assert s["gaps"] == s["garbled"]  # each garbled line is a sample the host missed
    assert len(s["garbled_lines"]) == 5 and "wrong checksum" in s["garbled_lines"][0] and "sample line" in s["garbled_lines"][0]
    assert any("field 1 (sample counter) '12'" in m for m in s["garbled_lines"])
    assert out["record"]["rows"] == s["received"]


def test_lost_link_keeps_every_row_written(tmp_path, capsys, monkeypatch):
    """The board falls silent after 60 pulse lines: the link is lost, every row received is in the file.

    The co-simulated board runs in lockstep, so the host notices the silence after the wall-clock
    stall limit (LinkSettings.lockstep_stall_s, 60 s by default); the test injects a short limit
    (a simulated control period takes milliseconds), the loss and the file are the same."""
    from cauto_opt.drive import emulator, serial_link

    monkeypatch.setattr(serial_link, "LOCKSTEP_STALL_S", 2.0)  # read by the stream command when it starts

    def silent_after(self, line, reply, accepted):
        return "" if line.startswith(b"P") and len(self.outputs) > 60 else None

    monkeypatch.setattr(emulator.BoardEmulator, "override_reply", silent_after)
    rec = tmp_path / "lost.csv"
    rc, out, err = _stream(capsys, "--port", "sim", "--sim", "python", "--plan", _plan_csv(tmp_path, 1.0), "--record", str(rec),
                           "--no-realtime", "--still-s", "0.2")  # fmt: skip
    assert rc == 1 and out["link_status"] == "lost"
    log = read_log(DESIGN, rec)
    assert log.time_s.size == out["record"]["rows"] == out["samples"]["received"] >= 60
