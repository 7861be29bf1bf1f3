"""The accelerometer's zero-g offset from poses related by the gyro-integrated rotation
(cauto_opt.control.imu_calibration): exact synthetic poses (round-off), poses that do not make the
offset identifiable (refused, naming why), and the co-simulation with the seeded sensor's own offset
on a base rolled 5 deg (the offset the sensor model drew: cauto_opt.drive.sensors with the same seed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cauto_opt.errors import InputError


def _rot(axis, deg):
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _poses(rotations, g0, b, sem=1e-3):
    from cauto_opt.control.imu_calibration import PoseReading

    return [PoseReading(r, r.T @ g0 + b, np.full(3, sem)) for r in rotations]


G0 = 9.80665 * np.array([0.02, -math.sin(math.radians(5.0)), math.cos(math.radians(5.0))])  # a base rolled 5 deg
B = np.array([0.15, -0.12, 0.3])


def test_exact_poses_recover_the_offset_to_round_off():
    """Readings a_i = R_i^T g_0 + b built with exact rotations about x and y (and a turn about z that
    adds nothing to the tilt): b and g_0 come back to round-off, the reduced chi-square is 0, and the
    weakest turn is the closed form for these poses."""
    from cauto_opt.control.imu_calibration import estimate_acc_offset

    rots = [np.eye(3), _rot("x", 10), _rot("x", -10), _rot("y", 10), _rot("y", -10) @ _rot("z", 3), np.eye(3)]
    est = estimate_acc_offset(_poses(rots, G0, B))
    np.testing.assert_allclose(est.offset_m_s2, B, atol=1e-12)
    np.testing.assert_allclose(est.gravity_first_pose_m_s2, G0, atol=1e-12)
    assert est.reduced_chi2 < 1e-20


def test_stated_uncertainty_is_the_scatter_of_noisy_estimates():
    """The covariance of the fit against Monte Carlo (the independent check): readings with white noise
    of the stated standard error, 400 draws; the scatter of the estimated offset per axis within 15 %
    of the stated standard deviation (the stated one, not inflated: chi-square per dof about 1)."""
    from cauto_opt.control.imu_calibration import PoseReading, estimate_acc_offset

    rots = [np.eye(3), _rot("x", 10), _rot("x", -10), _rot("y", 10), _rot("y", -10), np.eye(3)]
    sem = 2e-3
    stated = estimate_acc_offset(_poses(rots, G0, B, sem)).sd_m_s2
    rng = np.random.default_rng(0)
    draws = []
    for _ in range(400):
        poses = [PoseReading(r, r.T @ G0 + B + rng.normal(0.0, sem, 3), np.full(3, sem)) for r in rots]
        draws.append(estimate_acc_offset(poses).offset_m_s2)
    np.testing.assert_allclose(np.std(draws, axis=0, ddof=1), stated, rtol=0.15)
    assert np.all(stated > sem)  # the offset is known less well than one reading: g_0's direction comes from the turns


def test_weakest_turn_is_the_closed_form():
    """Three poses: none, x by a, y by a. For small a, R_i^T - I ~ -[t_i]x with t = 0, a x, a y, so
    sum (R^T - mean)^T (R^T - mean) = sum (|d_i|^2 I - d_i d_i^T) (d_i = t_i - mean t) has the x/y block
    a^2 [[2/3, 1/3], [1/3, 2/3]] and a^2 4/3 on z: the smallest eigenvalue a^2 / 3, the weakest turn
    a / sqrt(3) (within 1 % at 4 deg)."""
    from cauto_opt.control.imu_calibration import estimate_acc_offset

    a = 4.0
    est = estimate_acc_offset(_poses([np.eye(3), _rot("x", a), _rot("y", a)], G0, B), min_turn_deg=0.1)
    assert est.weakest_turn_deg == pytest.approx(a / math.sqrt(3.0), rel=0.01)
    np.testing.assert_allclose(est.offset_m_s2, B, atol=1e-10)


def test_poses_about_one_axis_only_are_refused():
    """Turned about x only, g_0 + t x and b - t x read the same: not identifiable, refused naming the
    field and the weakest turn; likewise too few poses, a matrix that is no rotation, a bad reading."""
    from cauto_opt.control.imu_calibration import PoseReading, estimate_acc_offset

    one_axis = [np.eye(3), _rot("x", 10), _rot("x", -10), _rot("x", 5)]
    with pytest.raises(InputError, match=r"poses = 'weakest turn .* two different axes"):
        estimate_acc_offset(_poses(one_axis, G0, B))
    with pytest.raises(InputError, match="at least 3 held poses"):
        estimate_acc_offset(_poses([np.eye(3), _rot("x", 10)], G0, B))
    bad = _poses([np.eye(3), _rot("x", 10), _rot("y", 10)], G0, B)
    with pytest.raises(InputError, match=r"poses\[1\]\.rotation"):
        estimate_acc_offset([bad[0], PoseReading(2 * _rot("x", 10), bad[1].acc_mean_m_s2, bad[1].acc_sem_m_s2), bad[2]])
    with pytest.raises(InputError, match=r"poses\[2\]\.acc_mean_m_s2"):
        estimate_acc_offset([bad[0], bad[1], PoseReading(bad[2].rotation, np.array([0, math.nan, 9.8]), bad[2].acc_sem_m_s2)])
    with pytest.raises(InputError, match=r"poses\[0\]\.acc_sem_m_s2"):
        estimate_acc_offset([PoseReading(np.eye(3), bad[0].acc_mean_m_s2, np.zeros(3)), bad[1], bad[2]])


def test_settings_refuse_bad_values_naming_the_field():
    from cauto_opt.control.imu_calibration import OffsetCalibrationSettings

    for field, value in (("tilt_deg", 0.0), ("hold_s", math.nan), ("settle_s", -1.0), ("min_samples", 1), ("scale_sd", 0.7)):
        with pytest.raises(InputError, match=field):
            OffsetCalibrationSettings(**{field: value})


def test_routine_integrates_the_gyro_between_poses():
    """The routine (OffsetCalibration) fed exact samples of a scripted motion: held at the start,
    then turned at a constant rate about x, held, about y, held, ... as its own targets ask, with a
    constant gyro bias the start pose's mean takes out. The exact rotation (constant rates) gives the
    readings; the offset comes back to within the integration's error."""
    from cauto_opt.control.imu_calibration import OffsetCalibration, OffsetCalibrationSettings

    rate = 100.0
    cal = OffsetCalibrationSettings(tilt_deg=8.0, settle_s=0.2, hold_s=0.5, move_s=0.5, min_samples=20)
    routine = OffsetCalibration(cal, rate)
    bias = np.array([0.05, -0.03, 0.02])
    r = np.eye(3)
    us = 0
    dt = 1.0 / rate

    def sample(w):
        nonlocal r, us
        from cauto_opt.control.imu_calibration import _rodrigues

        r = r @ _rodrigues(np.asarray(w) * dt)
        us += 10000
        routine.on_sample(r.T @ G0 + B, np.asarray(w) + bias, us)

    for _ in range(100):  # the still phase: pose 0
        sample((0.0, 0.0, 0.0))
    prev = (0.0, 0.0)
    n_move = int(round(cal.move_s * rate))
    for k, target in enumerate(routine.targets((0.0, 0.0))):
        step = k % (n_move + int(round((cal.settle_s + cal.hold_s) * rate)))
        if step == 0:
            d = (target[0] - prev[0], target[1] - prev[1])
            prev = target
        # the top turns about the horizontal axis (-sin phi, cos phi) of a bending vector change: u_x about +y, u_y about -x
        w = (-d[1] / cal.move_s, d[0] / cal.move_s, 0.0) if step < n_move else (0.0, 0.0, 0.0)
        sample(w)
    est = routine.finish()
    assert routine.error is None, routine.error
    np.testing.assert_allclose(est.offset_m_s2, B, atol=1e-9)
    assert est.weakest_turn_deg > 8.0


# ---------------------------------------------------------------------------------------- co-simulation
@pytest.fixture(scope="module")
def calibrated_case():
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory import planning_space
    from cauto_opt.analysis.trajectory.shaping import shaper_for
    from cauto_opt.control.imu_calibration import OffsetCalibrationSettings
    from cauto_opt.control.tilt import tuning_rule
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    m = first_bending_mode(d)
    settings = tuning_rule(m.frequency_Hz, m.damping_ratio, 100.0)
    plant = d.replace(bending_stiffness_Nm_per_rad=0.8 * d.bending_stiffness_Nm_per_rad, carried_mass_kg=1.2)
    space = planning_space(d)
    shaper = shaper_for(space, "auto", (0.0, 0.0), None, None, 100.0)
    return run_case(d, DisturbedPlant(plant, base_roll_deg=5.0), [(0.0, 0.0, 0.0), (1.5, 0.08, 0.0)], 6.0, True, settings,
                    space=space, seed=3, shaper=shaper, bias_scale=1.0, speed_fraction=0.5,
                    calibration=OffsetCalibrationSettings())  # fmt: skip


def test_cosimulated_offset_matches_the_sensor_models_within_its_uncertainty(calibrated_case):
    """The seeded sensor's drawn offset (bias_scale 1, the base rolled 5 deg, the plant heavier and
    softer than the host's design): the estimate within two of its stated standard deviations on
    every axis (a 95 % interval each), the x/y part, which the base's 5 deg of roll would fake in a
    single static reading, within 0.034 m/s^2 (the 0.2 deg goal's budget)."""
    from cauto_opt.drive.sensors import SensorSuite

    b = SensorSuite(seed=3, imu=True, ina=True, noise_scale=1.0, bias_scale=1.0).mpu.acc_bias_m_s2
    cal = calibrated_case.extra["calibration"]
    assert cal["error"] is None
    est = np.array(cal["estimate"]["offset_m_s2"])
    sd = np.array(cal["estimate"]["sd_m_s2"])
    print("offset drawn", b, "estimated", est, "sd", sd, "error/sd", (est - b) / sd)
    assert np.all(np.abs(est - b) <= 2.0 * sd)
    assert float(np.hypot(*(est - b)[:2])) <= 0.034
    assert math.hypot(b[0], b[1]) > 0.034  # uncalibrated, this seed's offset breaks the goal
    # the controller took it
    np.testing.assert_allclose(calibrated_case.controller["settings"]["acc_offset_m_s2"], est)


def test_calibrated_closed_loop_reaches_the_goal(calibrated_case):
    """After the routine the held move's steady tilt error is within 0.2 deg (uncalibrated this seed
    holds 0.42 deg: tests/test_closed_loop_margins.py), nothing violated; the routine ran open loop."""
    r = calibrated_case
    off = r.extra["schedule_offset_s"]
    e = r.tilt_error_deg()[r.window(5.5 + off, 6.0 + off)]
    print("calibrated: steady tilt error [deg] max", float(e.max()), "routine", off, "s")
    assert float(e.max()) <= 0.2
    assert r.limit_violations() == [], r.limit_violations()
    assert r.controller["cycles_by_status"]["calibrating"] == round(off * 100)
