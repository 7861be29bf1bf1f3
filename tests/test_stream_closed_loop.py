"""``cauto-opt stream --closed-loop``: the tilt loop (cauto_opt.control) closed on the host at the stream
rate, in the co-simulation on the Python emulator (short, seeded runs): its state in the summary, the
recording's loop columns, the status line, and the refusal where the board announces no IMU."""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import pytest

from cauto_opt.cli.main import main

STICK = "time_s,x,y\n0,0,0\n0.1,0.6,0\n0.9,0.6,0\n1.0,0,0\n1.3,0,0\n"
LOOP_COLUMNS = ["loop_status", "loop_saturated", "loop_error_x_deg", "loop_error_y_deg", "loop_integral_x_deg",
                "loop_integral_y_deg"]  # fmt: skip


@pytest.fixture()
def stick(tmp_path):
    p = tmp_path / "stick.csv"
    p.write_text(STICK)
    return str(p)


def _rows(path):
    with open(path, encoding="utf-8") as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def test_closed_loop_stream_records_the_loop_state(stick, tmp_path, capsys):
    rec = tmp_path / "rec.csv"
    rc = main(["stream", "--port", "sim", "--sim", "python", "--joystick", stick, "--closed-loop", "--no-realtime",
               "--still-s", "0.5", "--speed-fraction", "0.5", "--record", str(rec), "--report-json", "--no-acc-calibration"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out
    assert out["loop"]["acc_calibration"] is None and out["loop"]["cycles_by_status"]["calibrating"] == 0
    assert not any(line.startswith("# acc_offset_calibration") for line in rec.read_text().splitlines())
    # the pretension of the worst stick motion at this speed (the tension forecast holds its floor)
    pre = out["pretension"]
    assert pre["pretension_choice"].startswith("worst stick motion at speed fraction 0.5")
    assert pre["forecast_min_N"] >= pre["floor_N"] and pre["forecast_max_N"] <= pre["tension_max_N"]
    assert out["statics"]["pretension_N"] == pytest.approx(pre["pretension_N"])
    assert out["link_status"] == "completed" and out["sensors"] == "imu+ina"
    loop = out["loop"]
    assert loop["closed"] and loop["settings"]["still_s"] == 0.5 and loop["settings"]["rate_hz"] == 100.0
    counts = loop["cycles_by_status"]
    assert counts["starting"] == 50  # 0.5 s held at 100 Hz, the loop open
    assert counts["closed"] + counts["saturated"] > 100 and counts["sensor_lost"] == 0
    assert out["record"]["loop_columns"] == LOOP_COLUMNS and out["record"]["file"] == str(rec)
    rows = _rows(rec)
    assert len(rows) == out["record"]["rows"] > 150
    assert list(rows[0])[-6:] == LOOP_COLUMNS
    t = [float(r["time_s"]) for r in rows]
    status = [r["loop_status"] for r in rows]
    # the still phase: open, no error yet, no correction
    assert all(s == "starting" and r["loop_error_x_deg"] == "nan" and float(r["loop_integral_x_deg"]) == 0.0
               for s, r, ti in zip(status, rows, t, strict=True) if ti < 0.49)  # fmt: skip
    assert {s for s, ti in zip(status, t, strict=True) if ti > 0.52} <= {"closed", "saturated"}
    assert all((r["loop_saturated"] == "1") == (r["loop_status"] == "saturated") for r in rows)
    # the correction acts: it is not zero once the loop is closed during the move
    assert max(abs(float(r["loop_integral_x_deg"])) + abs(float(r["loop_integral_y_deg"])) for r in rows) > 0.01


def test_closed_loop_refused_on_a_board_without_an_imu(stick, tmp_path, capsys):
    """A simulated board without an IMU (the plain emulator, --plant none; or --sim-sensors ina) is
    refused before anything starts; a real board whose handshake announces none, before its first
    command: exit 2, the message naming the option and the board's sensors; no recording left behind."""
    rc = main(["stream", "--port", "sim", "--sim", "python", "--plant", "none", "--joystick", stick, "--closed-loop",
               "--no-realtime"])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2
    assert "--closed-loop" in err and "IMU" in err and "none" in err and "Traceback" not in err
    rc = main(["stream", "--port", "sim", "--sim", "python", "--sim-sensors", "ina", "--joystick", stick, "--closed-loop",
               "--no-realtime", "--record", str(tmp_path / "r.csv")])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and "board sensors: ina" in err and "Traceback" not in err
    assert not (tmp_path / "r.csv").exists()


def test_closed_loop_commands_refuse_a_handshake_without_an_imu():
    from cauto_opt.control.stream import ClosedLoopCommands, NoImu
    from cauto_opt.drive.protocol import SensorSet

    ctl = SimpleNamespace(settings=SimpleNamespace(still_s=1.0, rate_hz=100.0))
    for sensors in (SensorSet(ina=True), None):
        cmds = ClosedLoopCommands(SimpleNamespace(planner=None), ctl, link=SimpleNamespace(sensors=sensors))
        with pytest.raises(NoImu, match="--closed-loop"):
            next(iter(cmds))


def test_closed_loop_options_refused_before_anything_starts(stick, tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    plan.write_text("time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg\n0,90,90,90,90\n")
    assert main(["stream", "--port", "sim", "--plan", str(plan), "--closed-loop"]) == 2
    assert "--plan" in capsys.readouterr().err
    assert main(["stream", "--port", "sim", "--joystick", stick, "--closed-loop", "--still-s", "0"]) == 2
    assert "--still-s" in capsys.readouterr().err


def test_status_line_shows_the_loop_state(capsys):
    from cauto_opt.cli.cmd_stream import _Cycles
    from cauto_opt.control.tilt import LoopState, LoopStatus
    from cauto_opt.drive.serial_link import SampleStats

    for status, saturated, shown in ((LoopStatus.CLOSED, False, "loop closed"), (LoopStatus.SATURATED, True, "SATURATED"),
                                     (LoopStatus.SENSOR_LOST, False, "loop sensor_lost")):  # fmt: skip
        st = LoopState(status=status, error=(0.01, 0.0), saturated=saturated, limit="workspace border" if saturated else "")
        from cauto_opt.control.tilt import TiltController

        ctl = SimpleNamespace(state=st)
        ctl.status_text = TiltController.status_text.__get__(ctl)
        link = SimpleNamespace(sample_stats=SampleStats(), last_sample=None, sensors=None)
        list(_Cycles([[1500] * 4] * 3, still=0, recorder=None, link=link, status=True, rate_hz=100.0, loop=ctl))
        line = capsys.readouterr().err.split("\r")[-1]
        assert shown in line and "err  0.57 deg" in line, line


def test_closed_loop_stream_calibrates_the_accelerometer_offset_first(stick, tmp_path, capsys):
    """By default --closed-loop starts with the offset calibration's poses (open loop, status
    'calibrating'), on a base-level twin with the seed's sensor offset (--sensor-seed 3): the summary
    and the record header state the estimate with its standard deviations, the controller holds the
    estimated offset, and it matches the offset the seeded sensor model drew (cauto_opt.drive.sensors,
    same seed) within two of its stated standard deviations per axis."""
    import numpy as np

    from cauto_opt.drive.sensors import SensorSuite

    rec = tmp_path / "rec.csv"
    rc = main(["stream", "--port", "sim", "--sim", "python", "--joystick", stick, "--closed-loop", "--no-realtime",
               "--still-s", "1", "--speed-fraction", "0.5", "--record", str(rec), "--report-json", "--sensor-seed", "3"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out
    cal = out["loop"]["acc_calibration"]
    assert cal["done"] and cal["error"] is None, cal
    est, sd = np.array(cal["estimate"]["offset_m_s2"]), np.array(cal["estimate"]["sd_m_s2"])
    b = SensorSuite(seed=3, imu=True, ina=True, noise_scale=1.0, bias_scale=1.0).mpu.acc_bias_m_s2
    print("offset drawn", b, "estimated", est, "sd", sd)
    assert np.all(np.abs(est - b) <= 2.0 * sd)
    assert out["loop"]["settings"]["acc_offset_m_s2"] == pytest.approx(est.tolist())
    counts = out["loop"]["cycles_by_status"]
    assert counts["calibrating"] == round(cal["length_s"] * 100)  # the routine's quasi-static moves at its own speed
    header = [line for line in rec.read_text().splitlines() if line.startswith("#")]
    line = [h for h in header if h.startswith("# acc_offset_calibration: acc offset x ")]
    assert len(line) == 1 and "+-" in line[0] and "m/s^2" in line[0], header
    assert header[-1] == line[0]  # the last header line, before the columns
    rows = _rows(rec)
    assert {r["loop_status"] for r in rows} >= {"starting", "calibrating", "closed"}


def test_no_acc_calibration_needs_closed_loop(stick, capsys):
    assert main(["stream", "--port", "sim", "--joystick", stick, "--no-acc-calibration"]) == 2
    err = capsys.readouterr().err
    assert "--no-acc-calibration" in err and "--closed-loop" in err and "Traceback" not in err


def test_status_line_shows_the_calibration_result():
    from cauto_opt.control.tilt import LoopState, LoopStatus, TiltController

    for status in (LoopStatus.CALIBRATING, LoopStatus.CLOSED):
        note = "acc offset x +0.0678+-0.0201 y +0.0094+-0.0200 z +0.0924+-0.1368 m/s^2 (6 poses, weakest turn 14.6 deg)"
        ctl = SimpleNamespace(state=LoopState(status=status, error=(0.0, 0.0)), note=note if status is LoopStatus.CLOSED else "")
        text = TiltController.status_text(ctl)
        assert f"loop {status.value}" in text and ((note in text) == (status is LoopStatus.CLOSED)), text
