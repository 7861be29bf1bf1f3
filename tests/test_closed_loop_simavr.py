"""The closed tilt loop against open loop on the same commands with the firmware under simavr as the
board (cauto_opt.cosim.closed_loop.run_case, backend "simavr"): the main case (1.2 kg carried
instead of 0.8 kg, k_b 20 % below the host's design, the base rolled 5 deg), and its agreement with
the Python emulator as board. Skipped, with the reason, only where the firmware cannot be built and
simulated (simulator_problem: the toolchain or libsimavr missing; `make deps-system` installs them).
"""

from __future__ import annotations

import numpy as np
import pytest

RATE = 100.0
MOVE = [(0.0, 0.0, 0.0), (1.5, 0.08, 0.0)]  # held from 1.5 s at u = (0.08, 0) rad, reached at half speed
DURATION = 5.0
STEADY = (4.5, 5.0)  # of the schedule
TILT_TOL_DEG = 0.3


@pytest.fixture(scope="module")
def cases():
    from cauto_opt.drive.firmware import simulator

    why = simulator.simulator_problem()
    if why:
        pytest.skip(f"simavr closed-loop co-simulation SKIPPED: {why}")
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension
    from cauto_opt.control.tilt import tuning_rule
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    m = first_bending_mode(d)
    settings = tuning_rule(m.frequency_Hz, m.damping_ratio, RATE)
    plant = d.replace(bending_stiffness_Nm_per_rad=0.8 * d.bending_stiffness_Nm_per_rad, carried_mass_kg=1.2)
    space = stream_pretension(d, RATE, 0.5).space  # the stream's pretension for half speed
    return {(backend, closed): run_case(d, DisturbedPlant(plant, base_roll_deg=5.0), MOVE, DURATION, closed, settings,
                                        space=space, seed=3, speed_fraction=0.5, backend=backend)
            for backend in ("simavr", "python") for closed in (False, True)}  # fmt: skip


def _at(r, schedule_s: float) -> float:
    """The co-simulation's time of the cycle at ``schedule_s`` of the schedule: the firmware under
    simavr boots before its first acknowledged command, so its clock is ahead of the emulator's by
    a fraction of a second at the same cycle."""
    return float(r.time_s[int(round(schedule_s * RATE))])


def _steady(r) -> np.ndarray:
    return r.tilt_error_deg()[r.window(_at(r, STEADY[0]), _at(r, STEADY[0]) + STEADY[1] - STEADY[0])]


@pytest.mark.slow
def test_closed_loop_under_simavr_meets_the_goal(cases):
    """The firmware under simavr as the board: closed loop at most 0.2 deg of steady tilt error, open
    loop keeps the base's 5 deg (and the payload's and the stiffness's share); no slack tendon, no
    limit violated, the link completed, open and closed."""
    for closed in (False, True):
        r = cases["simavr", closed]
        assert r.backend == "simavr"
        e = _steady(r)
        print("simavr", "closed" if closed else "open", "steady tilt error [deg] max", float(e.max()), "mean", float(e.mean()),
              "min tension [N]", r.min_tension_N())  # fmt: skip
        assert r.limit_violations() == [], r.limit_violations()
        assert r.min_tension_N() > r.design.tension_min_N
        if closed:
            assert float(e.max()) <= 0.2
        else:
            assert float(e.mean()) > 4.5


@pytest.mark.slow
def test_simavr_agrees_with_the_python_emulator(cases):
    """The two boards run the same protocol on the same plant: open loop the same commands exactly
    (the host's planner alone decides them) and the same held tilt within 0.01 deg; closed loop the
    steady error within 0.05 deg of each other (the boards' IMU sample timing differs: the firmware's
    sampling under simavr against the emulator's, so the noise the loop sees differs), both within the
    goal, and the top's tilt relative to gravity cycle by cycle (each board's time of the cycle)
    within TILT_TOL_DEG of each other from the end of the move (2.5 s of the schedule) on. Both boards
    switch each servo at its own pulse's end within the PWM frame (tests/test_board_sample_timing.py);
    what is left between them is the samples' age (the emulator's is taken at the end of the period
    it acknowledges, the firmware's at its start), so the two integrators take slightly different
    paths to the same correction."""
    opn = {b: cases[b, False] for b in ("simavr", "python")}
    np.testing.assert_array_equal(opn["simavr"].u_cmd, opn["python"].u_cmd)
    d_open = abs(float(_steady(opn["simavr"]).mean() - _steady(opn["python"]).mean()))
    cl = {b: cases[b, True] for b in ("simavr", "python")}
    d_closed = abs(float(_steady(cl["simavr"]).mean() - _steady(cl["python"]).mean()))
    k = np.arange(int(2.5 * RATE), int(DURATION * RATE))
    tilt = {}
    for b, r in cl.items():
        tilt[b] = np.stack([np.interp(r.time_s[k], r.truth_time, r.truth[:, i]) for i in (1, 2)], axis=1)
    d_tilt = float(np.degrees(np.max(np.linalg.norm(tilt["simavr"] - tilt["python"], axis=1))))
    for b, r in cl.items():  # the fused estimate against the truth, the largest per second of the run
        kk = np.arange(len(r.time_s))
        tru = np.stack([np.interp(r.time_s, r.truth_time, r.truth[:, i]) for i in (1, 2)], axis=1)
        err = np.degrees(np.linalg.norm(r.u_meas - tru, axis=1))
        print(b, "estimate - truth [deg], max per second from 1 s:",
              [round(float(np.nanmax(err[(kk >= j) & (kk < j + 100)])), 3) for j in range(100, len(kk), 100)])
    print(f"simavr - python: open steady {d_open:.4f} deg, closed steady {d_closed:.4f} deg, closed tilt from 2.5 s {d_tilt:.4f} deg")
    assert d_open <= 0.01
    assert d_closed <= 0.05
    assert d_tilt <= TILT_TOL_DEG


@pytest.mark.slow
def test_calibrated_offset_under_simavr_meets_the_goal():
    """The seed's accelerometer bias (bias_scale 1) with the firmware under simavr: the start-up offset
    calibration (run_case's calibration, the stream's routine) estimates the offset the seeded sensor
    drew (cauto_opt.drive.sensors, same seed) within two stated standard deviations per axis, and the
    closed loop then holds the move within 0.2 deg (uncalibrated this seed holds about twice that:
    tests/test_closed_loop_margins.py); nothing violated."""
    from cauto_opt.drive.firmware import simulator

    why = simulator.simulator_problem()
    if why:
        pytest.skip(f"simavr closed-loop co-simulation SKIPPED: {why}")
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension
    from cauto_opt.control.imu_calibration import OffsetCalibrationSettings
    from cauto_opt.control.tilt import tuning_rule
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case
    from cauto_opt.drive.sensors import SensorSuite
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    m = first_bending_mode(d)
    settings = tuning_rule(m.frequency_Hz, m.damping_ratio, RATE)
    plant = d.replace(bending_stiffness_Nm_per_rad=0.8 * d.bending_stiffness_Nm_per_rad, carried_mass_kg=1.2)
    space = stream_pretension(d, RATE, 0.5).space
    r = run_case(d, DisturbedPlant(plant, base_roll_deg=5.0), MOVE, DURATION, True, settings, space=space, seed=3,
                 speed_fraction=0.5, backend="simavr", bias_scale=1.0, calibration=OffsetCalibrationSettings())  # fmt: skip
    assert r.backend == "simavr"
    b = SensorSuite(seed=3, imu=True, ina=True, noise_scale=1.0, bias_scale=1.0).mpu.acc_bias_m_s2
    cal = r.extra["calibration"]
    assert cal["error"] is None, cal["error"]
    est, sd = np.array(cal["estimate"]["offset_m_s2"]), np.array(cal["estimate"]["sd_m_s2"])
    off = r.extra["schedule_offset_s"]
    t0 = _at(r, STEADY[0] + off)  # the schedule resumes after the routine
    e = r.tilt_error_deg()[r.window(t0, t0 + STEADY[1] - STEADY[0])]
    print("simavr, calibrated: offset drawn", b, "estimated", est, "sd", sd, "steady tilt error [deg] max", float(e.max()))
    assert np.all(np.abs(est - b) <= 2.0 * sd)
    assert float(e.max()) <= 0.2
    assert r.limit_violations() == [], r.limit_violations()
