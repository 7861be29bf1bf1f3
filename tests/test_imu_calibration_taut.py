"""The start-up offset calibration's moves keep every tendon taut (cauto_opt.control.imu_calibration's
quasi-static moves), in the seeded co-simulation (the Python emulator as board) on the report's
configuration: the stream's pretension for a stick at full speed and its shaper, the plant with all
three disturbances (1.2 kg carried instead of 0.8, k_b 20 % low, the base rolled 5 deg). At the
stream's own speed the routine's 10 deg bends emptied a tendon there (0.00 N, open loop as closed)."""

from __future__ import annotations

import pytest

RATE = 100.0
STILL_S = 1.0


@pytest.fixture(scope="module")
def report_space():
    from cauto_opt.analysis.trajectory.shaping import shaper_for
    from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension
    from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST as D
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")

    def shaper_in(space):
        return shaper_for(space, D.shaping, (0.0, 0.0), D.mode_hz, D.mode_damping, RATE)

    space = stream_pretension(d, RATE, 1.0, shaper_for=shaper_in).space
    return d, space, shaper_in(space)


@pytest.fixture(scope="module")
def routine_run(report_space):
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.control.imu_calibration import OffsetCalibrationSettings
    from cauto_opt.control.tilt import tuning_rule
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case

    d, space, shaper = report_space
    m = first_bending_mode(d)
    settings = tuning_rule(m.frequency_Hz, m.damping_ratio, RATE, still_s=STILL_S)
    plant = d.replace(bending_stiffness_Nm_per_rad=0.8 * d.bending_stiffness_Nm_per_rad, carried_mass_kg=1.2)
    return run_case(d, DisturbedPlant(plant, base_roll_deg=5.0), [(0.0, 0.0, 0.0)], 1.5, False, settings, space=space,
                    shaper=shaper, seed=0, bias_scale=1.0, calibration=OffsetCalibrationSettings())  # fmt: skip


def test_the_routine_keeps_every_tendon_taut(routine_run):
    r = routine_run
    off = r.extra["schedule_offset_s"]
    window = r.window(STILL_S, STILL_S + off)
    low = float(r.tensions()[window].min())
    cal = r.extra["calibration"]
    print(f"routine {off:.2f} s at speed fraction {cal['speed_fraction']}: smallest tension {low:.3f} N "
          f"(tension_min_N {r.design.tension_min_N})")
    assert off > 10.0 and window.sum() > 1000  # the routine ran: five poses
    assert cal["error"] is None
    assert low > 0.0
    assert low > r.design.tension_min_N


def test_the_speed_fraction_is_the_fastest_the_forecast_allows(routine_run):
    """The rule of OffsetCalibration.speed_fraction, on the forecasts it made: the chosen fraction's
    dynamic swing is within DYNAMIC_SHARE of the static margin, the next faster one's (twice the
    speed) is not."""
    from cauto_opt.control.imu_calibration import DYNAMIC_SHARE

    r = routine_run
    fc = r.extra["calibration"]["speed_forecasts"]
    tmin = r.design.tension_min_N
    chosen = fc[-1]
    assert chosen["speed_fraction"] == r.extra["calibration"]["speed_fraction"]
    assert chosen["swing_N"] <= DYNAMIC_SHARE * (chosen["static_min_N"] - tmin)
    if len(fc) > 1:
        faster = fc[-2]
        assert faster["speed_fraction"] == pytest.approx(2.0 * chosen["speed_fraction"])
        assert faster["swing_N"] > DYNAMIC_SHARE * (faster["static_min_N"] - tmin)
    assert fc[0]["speed_fraction"] == 1.0
