"""``stream --plan``: a servo CSV (the format both ``cauto-opt trajectory --csv`` and ``calibrate plan``
write, cauto_opt.drive.formats) held row by row at the control rate; its own rate by default."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cauto_opt.cli.cmd_stream import _read_plan
from cauto_opt.cli.main import main
from cauto_opt.drive.formats import csv_header
from cauto_opt.model.design import PRESETS
from cauto_opt.model.servo import pulse_widths_from_servo_angles

DESIGN = PRESETS["larmbot"]


def _write(path, t, deg):
    us = pulse_widths_from_servo_angles(DESIGN, np.radians(deg), quantise=True)
    rows = [",".join(csv_header(4))] + [",".join([f"{a:.6f}", *(f"{x:.6f}" for x in d), *(f"{x:.3f}" for x in u)])
                                         for a, d, u in zip(t, deg, us, strict=True)]  # fmt: skip
    path.write_text("\n".join(rows) + "\n")


def test_plan_at_50_hz_is_held_row_by_row_at_100_hz(tmp_path):
    t = np.arange(0.0, 1.0, 0.02)
    deg = np.full((t.size, 4), 97.38)
    deg[:, 0] += np.linspace(0.0, 2.0, t.size)
    p = tmp_path / "plan.csv"
    _write(p, t, deg)
    pulses, rate, info = _read_plan(str(p), DESIGN, None)
    assert rate == pytest.approx(50.0) and pulses.shape == (t.size, 4) and info["rows"] == t.size
    want = pulse_widths_from_servo_angles(DESIGN, np.radians(deg), quantise=True)
    assert np.array_equal(pulses, want)  # its own rate: the rows as written
    held, rate2, _ = _read_plan(str(p), DESIGN, 100.0)
    assert rate2 == 100.0 and held.shape[0] == 2 * (t.size - 1) + 1
    assert np.array_equal(held[0::2], want) and np.array_equal(held[1::2], want[:-1])  # zero-order hold


def test_plan_and_joystick_together_are_refused(tmp_path, capsys):
    p = tmp_path / "plan.csv"
    _write(p, np.arange(0.0, 0.1, 0.02), np.full((5, 4), 97.38))
    assert main(["stream", "--port", "sim", "--plan", str(p), "--joystick", "experiment"]) == 2
    assert "--plan" in capsys.readouterr().err


def test_plan_streams_to_the_board(tmp_path, capsys):
    p = tmp_path / "plan.csv"
    t = np.arange(0.0, 0.5, 0.02)
    _write(p, t, np.full((t.size, 4), 97.38))
    rc = main(["stream", "--port", "sim", "--sim", "python", "--plan", str(p), "--no-realtime", "--report-json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["plan"]["source"] == "plan" and out["frames_acknowledged"] == t.size
    assert out["sensors"] == "none"  # no plant asked for: the servo-only board as before


def test_recording_a_board_without_sensors_says_so(tmp_path, capsys):
    """A servo-only board (handshake 'none') records nothing: exit 1 and the summary says why."""
    from cauto_opt.drive.emulator import BoardEmulator

    p = tmp_path / "plan.csv"
    t = np.arange(0.0, 0.2, 0.02)
    _write(p, t, np.full((t.size, 4), 97.38))
    with BoardEmulator() as emu:
        rc = main(["stream", "--port", emu.device, "--plan", str(p), "--record", str(tmp_path / "r.csv"), "--no-realtime",
                   "--still-s", "0", "--report-json"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["link_status"] == "completed"
    assert out["record"]["rows"] == 0 and "found no sensors" in out["record"]["failure"]
