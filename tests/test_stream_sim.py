"""``cauto-opt stream --port sim``: the Python emulator (always), the firmware under simavr (where
installed; skipped loudly otherwise), the fallback between them, and the port checked before
planning."""

from __future__ import annotations

import json
import time
import warnings

import pytest

from cauto_opt.cli.main import main
from cauto_opt.drive.emulator import EMULATOR_NAME
from cauto_opt.drive.firmware import simulator

STICK = "time_s,x,y\n0,0,0\n0.1,1,0\n0.5,0,1\n0.8,0,0\n1.0,0,0\n"


@pytest.fixture()
def stick(tmp_path):
    p = tmp_path / "stick.csv"
    p.write_text(STICK)
    return str(p)


def _run(capsys, *argv: str) -> tuple[int, dict]:
    rc = main(["stream", *argv, "--report-json"])
    return rc, json.loads(capsys.readouterr().out)


def test_sim_python_emulator_named_as_such(stick, capsys):
    rc, out = _run(capsys, "--port", "sim", "--sim", "python", "--joystick", stick, "--no-realtime")
    assert rc == 0, out
    assert out["port"] == EMULATOR_NAME == "sim (python emulator)"
    assert out["sim"]["backend"] == "python"
    assert out["link_status"] == "completed" and out["trajectory_status"] == "ok"
    assert out["frames_acknowledged"] > 100


def test_sim_auto_falls_back_to_the_emulator_without_simavr(stick, capsys, monkeypatch):
    monkeypatch.setattr(simulator, "simulator_problem", lambda: "missing libsimavr-dev (test)")
    rc, out = _run(capsys, "--port", "sim", "--joystick", stick, "--no-realtime")
    assert rc == 0, out
    assert out["port"] == EMULATOR_NAME and out["sim"]["why_not_simavr"] == "missing libsimavr-dev (test)"
    # asking for simavr explicitly where it is missing is a usage error, not a silent fallback
    assert main(["stream", "--port", "sim", "--sim", "simavr", "--joystick", stick]) == 2
    assert "--sim" in capsys.readouterr().err


@pytest.fixture()
def no_planning(monkeypatch):
    import cauto_opt.analysis.trajectory as traj

    def refuse(*a, **k):
        raise AssertionError("planned before the port was checked")

    monkeypatch.setattr(traj, "planning_space", refuse)


def test_port_is_opened_before_planning(tmp_path, capsys, no_planning):
    not_a_tty = tmp_path / "plain-file"
    not_a_tty.write_text("")
    t0 = time.monotonic()
    assert main(["stream", "--port", str(not_a_tty), "--joystick", "experiment"]) == 2
    err = capsys.readouterr().err
    assert "--port" in err and "opened" in err
    assert time.monotonic() - t0 < 5.0


def test_joystick_device_is_opened_before_planning(tmp_path, capsys, no_planning):
    assert main(["stream", "--port", "sim", "--sim", "python", "--joystick", str(tmp_path / "event7")]) == 2
    assert "--joystick" in capsys.readouterr().err


def test_sim_simavr_runs_the_firmware(stick, tmp_path, capsys, monkeypatch):
    why = simulator.simulator_problem()
    if why:
        msg = f"stream --port sim (simavr) SKIPPED: {why}"
        warnings.warn(msg, stacklevel=1)
        pytest.skip(msg)
    monkeypatch.setenv("CAUTO_OPT_CACHE", str(tmp_path / "cache"))
    rc, out = _run(capsys, "--port", "sim", "--joystick", stick)
    assert rc == 0, out
    assert out["port"].startswith("sim (simavr") and out["sim"]["backend"] == "simavr"
    assert out["sim"]["cached_build"] is False
    assert out["sim"]["hex"].startswith(str(tmp_path / "cache" / "firmware-sim"))
    assert out["link_status"] == "completed" and out["frames_acknowledged"] > 100
    # the second run reuses the build
    rc, again = _run(capsys, "--port", "sim", "--sim", "simavr", "--joystick", stick, "--no-realtime")
    assert rc == 0 and again["sim"]["cached_build"] is True and again["sim"]["hex"] == out["sim"]["hex"]
    assert again["frames_acknowledged"] == out["frames_acknowledged"]
