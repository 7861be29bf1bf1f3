"""``stream``'s live status line (on a terminal): rate, acknowledged and refused lines, theta from the
IMU and the power, on stderr, one carriage-return-refreshed line."""

from __future__ import annotations

import math
from types import SimpleNamespace

from cauto_opt.cli.cmd_stream import _Cycles
from cauto_opt.drive.serial_link import SampleStats


def test_status_line_shows_rate_acks_refusals_theta_and_power(capsys):
    stats = SampleStats(received=12, garbled=3)
    g = 9.80665
    sample = SimpleNamespace(acc_m_s2=(0.0, g * math.sin(math.radians(10)), g * math.cos(math.radians(10))), power_W=2.5)
    link = SimpleNamespace(sample_stats=stats, last_sample=sample, sensors=None)
    cycles = _Cycles([[1500] * 4] * 5, still=0, recorder=None, link=link, status=True, rate_hz=100.0)
    assert list(cycles) == [[1500] * 4] * 5
    err = capsys.readouterr().err
    line = err.split("\r")[-1]
    assert err.startswith("\r") and err.endswith("\n")
    assert "refused   3" in line and "samples     12" in line
    assert "theta  10.00 deg" in line and "power   2.50 W" in line and "Hz" in line and "ack" in line


def test_no_status_line_off_a_terminal(capsys):
    link = SimpleNamespace(sample_stats=SampleStats(), last_sample=None, sensors=None)
    assert len(list(_Cycles([[1500] * 4] * 3, still=2, recorder=None, link=link, status=False, rate_hz=100.0))) == 5
    assert capsys.readouterr().err == ""
