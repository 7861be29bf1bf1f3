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
    off = r.extra.get("schedule_offset_s", 0.0)  # after the offset calibration's start-up routine
    return r.tilt_error_deg()[r.window(5.5 + off, 6.0 + off)]


#: The table's rows: extra latency (cycles at 100 Hz), IMU noise scale, the accelerometer bias (the
#: seed's, uncalibrated or calibrated by the start-up routine) or none.
TABLE = {
    "nominal": {},
    "latency +20 ms": {"latency_cycles": 2},
    "latency +40 ms": {"latency_cycles": 4},
    "noise x3": {"noise_scale": 3.0},
    "bias": {"bias_scale": 1.0},
    "bias calibrated": {"bias_scale": 1.0, "calibration": {}},
    "bias calibrated, +40 ms": {"bias_scale": 1.0, "latency_cycles": 4, "calibration": {}},
    "bias calibrated, noise x3": {"bias_scale": 1.0, "noise_scale": 3.0, "calibration": {}},
    "bias calibrated, noise x3, +40 ms": {"bias_scale": 1.0, "noise_scale": 3.0, "latency_cycles": 4, "calibration": {}},
    "bias cal. 3 s holds, noise x3, +40 ms": {"bias_scale": 1.0, "noise_scale": 3.0, "latency_cycles": 4,
                                              "calibration": {"hold_s": 3.0}},
}


@pytest.fixture(scope="module")
def cases(host, plant_design, settings):
    from cauto_opt.control.imu_calibration import OffsetCalibrationSettings

    _, space = host
    out = {}
    for k, kw in TABLE.items():
        kw = dict(kw)
        if "calibration" in kw:
            kw["calibration"] = OffsetCalibrationSettings(**kw["calibration"])
        out[k] = _case(host, space, plant_design, settings, **kw)
    return out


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


def _tilt_eq_deg(xy) -> float:
    return math.degrees(math.atan2(math.hypot(xy[0], xy[1]), 9.80665))


@pytest.mark.slow
def test_margins_table(cases, settings, plant_design):
    """The measured table (printed by -s): per row of TABLE the steady tilt error (max, mean, its
    peak-to-peak: an oscillating loop shows there) over the last 0.5 s of the held move; the linear
    loop's margins (loop_margins) at the tuned latency plus the row's extra latency, on the plant's
    own first mode; with the offset calibration the tilt equivalent of its stated x/y standard
    deviation and of its actual x/y error (against the offset the seeded sensor drew).

    Asserted: no row oscillates or violates a limit, the linear loop stays stable; every row without
    a bias, or with it calibrated at the datasheet noise, keeps the 0.2 deg goal; the uncalibrated
    bias is held as tilt (its own test). With three times the noise the calibration's error is of the
    order of the goal (the routine's holds average the noise down by the square root of their length
    only; 3 s holds instead of 1 s narrow it, not below the goal with 40 ms more latency): such a row
    is held to the goal plus twice the calibration's stated standard deviation, what it says it
    knows; the gap is the table's to show."""
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.control.tilt import loop_margins
    from cauto_opt.drive.sensors import SensorSuite

    b = SensorSuite(seed=3, imu=True, ina=True, noise_scale=1.0, bias_scale=1.0).mpu.acc_bias_m_s2
    mp = first_bending_mode(plant_design)
    rows = {}
    lines = [f"{'case':40s} {'max':>6s} {'mean':>6s} {'ptp':>6s}  {'GM':>5s} {'PM':>5s} {'DM':>6s}  {'cal sd':>6s} {'cal err':>7s}",
             f"{'':40s} {'[deg]':>6s} {'[deg]':>6s} {'[deg]':>6s}  {'[-]':>5s} {'[deg]':>5s} {'[s]':>6s}  {'[deg]':>6s} {'[deg]':>7s}"]  # fmt: skip
    for key, kw in TABLE.items():
        r = cases[key]
        e = _steady(r)
        m = loop_margins(settings.ki_per_s, mp.frequency_Hz, mp.damping_ratio, settings.latency_s + kw.get("latency_cycles", 0) / RATE)
        cal = (r.extra.get("calibration") or {}).get("estimate")
        sd = err = math.nan
        if cal is not None:
            sd = _tilt_eq_deg(cal["sd_m_s2"][:2])
            err = _tilt_eq_deg(np.array(cal["offset_m_s2"][:2]) - b[:2])
        lines.append(f"{key:40s} {e.max():6.3f} {e.mean():6.3f} {np.ptp(e):6.3f}  {m['gain_margin']:5.2f} "
                     f"{m['phase_margin_deg']:5.1f} {m['delay_margin_s']:6.3f}  {sd:6.3f} {err:7.3f}")  # fmt: skip
        rows[key] = (r, e, m, sd, kw)
    print("\nclosed tilt loop (1.2 kg, k_b -20 %, base rolled 5 deg), steady tilt error, linear margins on the plant's "
          "mode, offset calibration:\n" + "\n".join(lines))  # fmt: skip
    for key, (r, e, m, sd, kw) in rows.items():
        assert r.limit_violations() == [], (key, r.limit_violations())
        assert float(np.ptp(e)) < 0.1, key
        assert m["gain_margin"] > 1.0 and m["phase_margin_deg"] > 0, key  # the linear loop stays stable
        if key == "bias":
            continue
        noisy = "calibration" in kw and kw.get("noise_scale", 1.0) > 1.0
        assert float(e.max()) <= (0.2 + 2.0 * sd if noisy else 0.2), key
