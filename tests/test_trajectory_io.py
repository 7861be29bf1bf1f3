"""Waypoint/joystick files, servo CSV and JointTrajectory JSON, and the ``trajectory`` CLI."""

from __future__ import annotations

import csv
import functools
import json

import numpy as np
import pytest

from cauto_opt.analysis.trajectory import PlannerSettings, WaypointPath, plan_waypoints, planning_space
from cauto_opt.analysis.trajectory.files import read_joystick_file, read_waypoint_file
from cauto_opt.cli.main import main
from cauto_opt.drive.formats import joint_trajectory_dict, write_joint_trajectory_json, write_servo_csv
from cauto_opt.errors import InputError
from cauto_opt.model.design import PRESETS
from cauto_opt.model.servo import pulse_widths_from_servo_angles

DESIGN = PRESETS["larmbot"]


@functools.cache
def lazy_space():
    """The design's planning space, built on first use (not while the test modules are collected: it compiles)."""
    return planning_space(DESIGN)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_read_waypoint_csv_and_json(tmp_path):
    p = _write(tmp_path, "w.csv", "# a comment\nphi_deg,theta_deg\n0,0\n90,10\n0,0\n")
    path = read_waypoint_file(p)
    np.testing.assert_allclose(path.points[1], [0.0, np.radians(10.0)], atol=1e-15)
    j = _write(tmp_path, "w.json", json.dumps({"waypoints": [{"theta_deg": 0, "phi_deg": 0}, {"theta_deg": 5, "phi_deg": 180}]}))
    np.testing.assert_allclose(read_waypoint_file(j).points[1], [-np.radians(5.0), 0.0], atol=1e-15)


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("a.csv", "theta,phi\n0,0\n1,1\n", "header"),
        ("b.csv", "theta_deg,phi_deg\n0,0\nten,5\n", "row 3"),
        ("c.csv", "theta_deg,phi_deg\n0,0\nnan,5\n", "finite"),
        ("d.csv", "theta_deg,phi_deg\n0,0\n", "at least 2"),
        ("e.csv", "theta_deg,phi_deg\n0,0\n1,2,3\n", "row 3"),
        ("f.csv", "theta_deg,phi_deg\n0,0\n-3,0\n", "theta_deg"),
        ("g.json", "{not json", "well-formed"),
        ("h.json", json.dumps({"waypoints": [{"theta_deg": 1}]}), r"waypoints\[0\]"),
        ("i.txt", "theta_deg,phi_deg\n0,0\n", ".csv or .json"),
        ("", "", "existing file"),
    ],
)
def test_malformed_waypoint_files_give_clear_errors(tmp_path, name, text, match):
    p = _write(tmp_path, name, text) if name else tmp_path / "missing.csv"
    with pytest.raises(InputError, match=match):
        read_waypoint_file(p)


def test_joystick_file_sample_and_hold(tmp_path):
    p = _write(tmp_path, "j.csv", "time_s,x,y\n0,0,0\n0.05,1,0\n0.1,0,0\n")
    s = read_joystick_file(p, 100.0)
    assert s.shape == (11, 2)
    np.testing.assert_array_equal(s[:5, 0], 0.0)
    np.testing.assert_array_equal(s[5:10, 0], 1.0)
    assert s[10, 0] == 0.0
    bad = _write(tmp_path, "k.csv", "time_s,x,y\n0,0,0\n0,1,0\n")
    with pytest.raises(InputError, match="increasing"):
        read_joystick_file(bad, 100.0)
    big = _write(tmp_path, "l.csv", "time_s,x,y\n0,3,0\n")
    with pytest.raises(InputError, match="deflections"):
        read_joystick_file(big, 100.0)


@pytest.fixture(scope="module")
def result():
    path = WaypointPath.from_configurations_deg([0, 10, 13, 0], [0, 45, 270, 0])  # 13 deg: inside the loaded border
    res = plan_waypoints(lazy_space(), path, PlannerSettings(check_tensions=False))
    assert res.checks.ok
    return res


def test_servo_csv(tmp_path, result):
    p = write_servo_csv(tmp_path / "s.csv", result.trajectory)
    with p.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time_s", "servo1_deg", "servo2_deg", "servo3_deg", "servo4_deg",
                       "servo1_us", "servo2_us", "servo3_us", "servo4_us"]
    data = np.array(rows[1:], dtype=float)
    dt = np.diff(data[:, 0])
    np.testing.assert_allclose(dt, 0.01, atol=1e-6)  # uniform grid
    np.testing.assert_allclose(data[:, 1:5], np.degrees(result.trajectory.servo_angles_rad), atol=1e-6)
    # command units: quantised pulses of the planned angles (independent: linear map 500-2500 us over 180 deg)
    expect = np.round(500.0 + data[:, 1:5] / 180.0 * 2000.0)
    np.testing.assert_allclose(data[:, 5:], expect, atol=1.0 + 1e-9)
    np.testing.assert_array_equal(data[:, 5:], np.round(data[:, 5:]))
    np.testing.assert_allclose(data[:, 5:], pulse_widths_from_servo_angles(DESIGN, result.trajectory.servo_angles_rad), atol=1e-9)


def test_joint_trajectory_json(tmp_path, result):
    p = write_joint_trajectory_json(tmp_path / "s.json", result.trajectory)
    msg = json.loads(p.read_text())
    assert set(msg) == {"header", "joint_names", "points"}
    assert msg["joint_names"] == ["servo1", "servo2", "servo3", "servo4"]
    pts = msg["points"]
    assert len(pts) == result.trajectory.time_s.size
    for k, pt in enumerate(pts):
        assert set(pt) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
        t = pt["time_from_start"]["sec"] + 1e-9 * pt["time_from_start"]["nanosec"]
        assert t == pytest.approx(k / 100.0, abs=1e-9)
        assert 0 <= pt["time_from_start"]["nanosec"] < 1_000_000_000
    np.testing.assert_allclose([pt["positions"] for pt in pts], result.trajectory.servo_angles_rad)
    # velocities are consistent with positions (trapezoid rule over each step)
    pos = np.array([pt["positions"] for pt in pts])
    vel = np.array([pt["velocities"] for pt in pts])
    np.testing.assert_allclose(np.diff(pos, axis=0), 0.5 * (vel[1:] + vel[:-1]) * 0.01, atol=2e-3)
    assert joint_trajectory_dict(result.trajectory)["header"]["frame_id"] == ""


def test_cli_trajectory_experiment(tmp_path, capsys):
    csv_p, json_p, png = tmp_path / "e.csv", tmp_path / "e.json", tmp_path / "e.png"
    rc = main(["trajectory", "--path", "experiment", "--csv", str(csv_p), "--json", str(json_p), "--plot", str(png), "--report-json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["status"] == "ok"
    assert csv_p.stat().st_size > 0 and json_p.stat().st_size > 0 and png.stat().st_size > 0
    assert out["max_bending_angle_deg"] <= DESIGN.bending_angle_max_deg + 1e-6
    assert len(out["max_servo_velocity_rad_s"]) == 4
    # the pretension is chosen per plan: the forecast holds its floor, from the default on
    fc = out["tension_forecast"]
    assert fc["pretension_choice"].startswith("per plan") and fc["tried_pretensions_N"][0] == planning_space(DESIGN).commands.pretension_N
    assert fc["forecast_min_N"] >= fc["floor_N"] > DESIGN.tension_min_N and fc["forecast_max_N"] <= DESIGN.tension_max_N
    assert out["statics"]["pretension_N"] == pytest.approx(fc["pretension_N"])


def test_cli_trajectory_errors(tmp_path, capsys):
    bad = _write(tmp_path, "bad.csv", "theta_deg,phi_deg\n0,0\n40,0\n")
    assert main(["trajectory", "--path", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "waypoint[1]" in err and "Traceback" not in err
    assert main(["trajectory", "--path", "experiment", "--rate", "0"]) == 2
    assert main(["trajectory", "--path", "experiment", "--speed-fraction", "2"]) == 2


@pytest.mark.parametrize("name", ["w.csv", "w.json"])
def test_non_utf8_waypoint_and_joystick_files_are_input_errors(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(b"theta_deg,phi_deg\n0,0\n\xff\xfe,1\n" if name.endswith(".csv") else b'{"waypoints": [\xff]}')
    with pytest.raises(InputError, match="UTF-8"):
        read_waypoint_file(p)
    j = tmp_path / "stick.csv"
    j.write_bytes(b"time_s,x,y\n0,\xff,0\n")
    with pytest.raises(InputError, match="UTF-8"):
        read_joystick_file(j, 100.0)


@pytest.mark.parametrize(
    ("option", "value", "match"),
    [
        ("--csv", "/proc/x.csv", "writable"),
        ("--json", "/nonexistdir/a.json", "writable"),
        ("--plot", "/nonexistdir/x.png", "writable"),
        ("--plot", "PLOTDIR/x.txt", ".png or .svg"),
        ("--csv", "PLOTDIR", "not a directory"),
    ],
)
def test_cli_trajectory_bad_outputs_fail_up_front(tmp_path, capsys, monkeypatch, option, value, match):
    value = value.replace("PLOTDIR", str(tmp_path))
    import cauto_opt.analysis.trajectory as traj

    def must_not_plan(*args, **kwargs):  # checked before any computation
        raise AssertionError("planned before checking the outputs")

    monkeypatch.setattr(traj, "plan_waypoints", must_not_plan)
    ok_csv = tmp_path / "ok.csv"
    rc = main(["trajectory", "--path", "experiment", "--csv", str(ok_csv), option, value])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert option in err and match in err and "Traceback" not in err
    assert not ok_csv.exists() and not (tmp_path / "x.txt").exists()  # nothing left behind


def test_cli_trajectory_non_utf8_waypoints(tmp_path, capsys):
    p = tmp_path / "w.csv"
    p.write_bytes(b"theta_deg,phi_deg\n\xff,0\n")
    assert main(["trajectory", "--path", str(p)]) == 2
    err = capsys.readouterr().err
    assert "UTF-8" in err and "Traceback" not in err


def test_cli_trajectory_payload_and_closed_loop_report(tmp_path, capsys):
    path = _write(tmp_path, "w.csv", "theta_deg,phi_deg\n0,0\n10,30\n0,0\n")
    rc = main(["trajectory", "--path", str(path), "--payload-kg", "0.5", "--report-json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out["violations"]
    assert out["statics"]["payload_kg"] == 0.5 and out["closed_loop"]["status"] == "ok"
    assert out["closed_loop"]["min_tension_N"] >= DESIGN.tension_min_N
    assert main(["trajectory", "--path", str(path), "--payload-kg", "-1"]) == 2


def test_cli_trajectory_given_pretension_is_kept_and_warned_about(tmp_path, capsys):
    path = _write(tmp_path, "w.csv", "theta_deg,phi_deg\n0,0\n10,30\n0,0\n")
    rc = main(["trajectory", "--path", str(path), "--shaping", "none", "--pretension-n", "8", "--report-json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out["violations"]
    fc = out["tension_forecast"]
    assert fc["pretension_choice"].startswith("given") and fc["pretension_N"] == 8.0
    assert out["statics"]["pretension_N"] == 8.0
    # unshaped at the full limits the forecast swing takes the tendons below the floor at 8 N
    assert fc["forecast_min_N"] < fc["floor_N"] and "may go slack" in fc["warning"]
