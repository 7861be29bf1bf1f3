"""Margins of the closed tilt loop in the co-simulation (cauto_opt.cosim.closed_loop, the Python
emulator as board, seeded): 20 ms of extra latency, the IMU's noise and its bias, and the residual
sway after a full-speed move. The plant: 1.2 kg carried instead of 0.8 kg, k_b 20 % below the host's
design, the base rolled 5 deg; the references shaped as the stream shapes them."""

from __future__ import annotations

import math

import numpy as np
import pytest

RATE = 100.0
MOVE = [(0.0, 0.0, 0.0), (1.5, 0.08, 0.0)]


@pytest.fixture(scope="module")
def host():
    from cauto_opt.analysis.trajectory import planning_space
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    return d, planning_space(d)


@pytest.fixture(scope="module")
def plant_design(host):
    d, _ = host
    return d.replace(bending_stiffness_Nm_per_rad=0.8 * d.bending_stiffness_Nm_per_rad, carried_mass_kg=1.2)


@pytest.fixture(scope="module")
def settings(host):
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.control.tilt import tuning_rule

    m = first_bending_mode(host[0])
    return tuning_rule(m.frequency_Hz, m.damping_ratio, RATE)


def _shaper(space):
    from cauto_opt.analysis.trajectory.shaping import shaper_for

    return shaper_for(space, "auto", (0.0, 0.0), None, None, RATE)


def _case(host, space, plant_design, settings, closed=True, speed_fraction=0.5, **kw):
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case

    d, _ = host
    return run_case(d, DisturbedPlant(plant_design, base_roll_deg=5.0), MOVE, 6.0, closed, settings, space=space, seed=3,
                    shaper=_shaper(space), speed_fraction=speed_fraction, **kw)  # fmt: skip


def _steady(r) -> np.ndarray:
    return r.tilt_error_deg()[r.window(5.5, 6.0)]


@pytest.fixture(scope="module")
def cases(host, plant_design, settings):
    _, space = host
    kws = {"nominal": {}, "latency +20 ms": {"latency_cycles": 2}, "noise x3": {"noise_scale": 3.0},
           "bias": {"bias_scale": 1.0}}  # fmt: skip
    return {k: _case(host, space, plant_design, settings, **kw) for k, kw in kws.items()}


def test_the_linear_loop_keeps_its_margins_with_20_ms_more_latency(settings, plant_design):
    """The tuning rule's linear loop (loop_margins) at the tuned latency plus 20 ms: a gain margin above
    1.5, phase margin above 60 deg and delay margin above 0.3 s, on the host's mode and on the plant's
    own (lower, less damped) first mode."""
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.control.tilt import loop_margins

    mp = first_bending_mode(plant_design)
    for f, z in ((settings.mode_hz, settings.damping_ratio), (mp.frequency_Hz, mp.damping_ratio)):
        m = loop_margins(settings.ki_per_s, f, z, settings.latency_s + 0.02)
        print("margins at +20 ms, mode", f, m)
        assert m["gain_margin"] > 1.5 and m["phase_margin_deg"] > 60.0 and m["delay_margin_s"] > 0.3


@pytest.mark.slow
def test_extra_latency_of_20_ms_keeps_the_goal(cases):
    """Two cycles (20 ms) more between a sample and the command it acts on: the held tilt within
    0.2 deg and not oscillating, no limit violated."""
    for key in ("nominal", "latency +20 ms"):
        e = _steady(cases[key])
        print(key, "steady tilt error [deg] max", float(e.max()), "ptp", float(np.ptp(e)))
        assert float(e.max()) <= 0.2 and float(np.ptp(e)) < 0.05, key
        assert cases[key].limit_violations() == [], key


@pytest.mark.slow
def test_imu_noise_three_times_the_datasheet_keeps_the_goal(cases):
    e = _steady(cases["noise x3"])
    print("noise x3: steady tilt error [deg] max", float(e.max()))
    assert float(e.max()) <= 0.2


@pytest.mark.slow
def test_accelerometer_bias_is_held_as_tilt(cases, host, plant_design, settings):
    """The loop holds the accelerometer's tilt: an offset b on its x/y axes is a steady error of
    atan(|b_xy| / g) that no loop on this sensor can see (the closed form, with the bias the seeded
    sensor drew: cauto_opt.drive.sensors with the same seed). The goal of 0.2 deg needs |b_xy| <=
    g tan(0.2 deg) = 0.034 m/s^2 (3.5 mg), well inside the MPU-6050's +-50 mg zero-g tolerance: the
    offset must be calibrated (ControllerSettings.acc_offset_m_s2)."""
    from cauto_opt.drive.sensors import SensorSuite

    b = SensorSuite(seed=3, imu=True, ina=True, noise_scale=1.0, bias_scale=1.0).mpu.acc_bias_m_s2
    expected = math.degrees(math.atan2(math.hypot(b[0], b[1]), 9.80665))
    e = _steady(cases["bias"])
    print("bias tilt [deg]", expected, "steady error [deg] mean", float(e.mean()))
    assert float(e.mean()) == pytest.approx(expected, abs=0.05)
    assert expected > 0.2  # this seed's datasheet-like offset breaks the goal uncalibrated
    # calibrated away (the drawn x/y offset given to the controller), the goal holds again
    from dataclasses import replace

    cal = replace(settings, acc_offset_m_s2=(float(b[0]), float(b[1]), 0.0))
    e = _steady(_case(host, host[1], plant_design, cal, bias_scale=1.0))
    print("offset calibrated: steady error [deg] max", float(e.max()))
    assert float(e.max()) <= 0.2


@pytest.mark.slow
def test_residual_sway_after_a_full_speed_move(host, plant_design, settings):
    """The same move at full speed, shaped, at the stream's pretension for full speed: the top's sway
    about its moving average (over one period of the plant's first mode) in the second after the
    reference stops, closed and open loop; the goal is 1 mm."""
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension

    d, _ = host
    space = stream_pretension(d, RATE, 1.0, shaper_for=_shaper).space
    mode = first_bending_mode(plant_design).frequency_Hz
    sway = {}
    for closed in (False, True):
        r = _case(host, space, plant_design, settings, closed=closed, speed_fraction=1.0)
        moving = np.nonzero(np.linalg.norm(np.diff(r.u_ref, axis=0), axis=1) > 0)[0]
        t_end = float(r.time_s[moving[-1] + 1])
        sway[closed] = r.sway_after_m(t_end, mode, 1.0)
        assert r.limit_violations() == [], r.limit_violations()
    print("residual sway [mm] open, closed:", sway[False] * 1e3, sway[True] * 1e3)
    assert sway[True] <= 1e-3
    assert sway[True] <= 1.2 * sway[False]  # closing the loop does not bring the sway back
