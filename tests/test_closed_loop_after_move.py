"""The closed tilt loop after a fast move (cauto_opt.control.tilt's motion hold), in the seeded
co-simulation (the Python emulator as board, a level nominal plant: the model is exact, so open loop
already holds the tilt and a closed loop has nothing to correct).

The reference is open loop's own error at the same instants: on the same commands the closed loop may
add no more than ADDED_MAX_DEG to it after the move. Without the motion hold's gyro-only estimate, the
accelerometer's reading of the top's acceleration during the move left the estimate about 2 deg off
at the stop and the integrator turned that into a wrong correction of 1.4 deg, for over a second."""

from __future__ import annotations

import math

import numpy as np
import pytest

RATE = 100.0
STILL_S = 1.0
#: The most the closed loop may add to open loop's tilt error after the move [deg]: the goal the held tilt
#: is held to (after a move the closed loop stays within the goal wherever open loop does).
ADDED_MAX_DEG = 0.2


@pytest.fixture(scope="module")
def runs():
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory import JoystickMapping, planning_space
    from cauto_opt.analysis.trajectory.joystick import experiment_stick_script
    from cauto_opt.analysis.trajectory.shaping import shaper_for
    from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST as D
    from cauto_opt.control.tilt import tuning_rule
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    space = planning_space(d)
    shaper = shaper_for(space, D.shaping, (0.0, 0.0), D.mode_hz, D.mode_damping, RATE)
    m = first_bending_mode(d)
    settings = tuning_rule(m.frequency_Hz, m.damping_ratio, RATE, still_s=STILL_S)
    # the experiment's stick (push to the rim, once around it at full speed, release), then the centre held
    uv = JoystickMapping(space, dead_zone=0.05).targets(experiment_stick_script(RATE, repetitions=1))
    targets = [(STILL_S + k / RATE, float(x), float(y)) for k, (x, y) in enumerate(uv)]
    path_end = STILL_S + len(uv) / RATE
    out = {c: run_case(d, DisturbedPlant(d), targets, path_end + 2.5, c, settings, space=space, shaper=shaper, seed=0)
           for c in (False, True)}  # fmt: skip
    return out, path_end, settings


def test_closed_loop_adds_no_tilt_error_after_a_fast_move(runs):
    res, path_end, _ = runs
    o, c = res[False], res[True]
    n = min(len(o.truth_time), len(c.truth_time))
    assert np.allclose(o.truth_time[:n], c.truth_time[:n])
    t = o.truth_time[:n]
    eo, ec = o.tilt_error_deg()[:n], c.tilt_error_deg()[:n]
    # from the reference's stop (the planner's reference at rest) to the end
    ref_speed = np.linalg.norm(np.diff(o.u_ref, axis=0), axis=1) * RATE
    stop = float(o.time_s[1:][ref_speed > 1e-9].max()) + 1.0 / RATE
    after = t >= stop
    added = float(np.max(ec[after] - eo[after]))
    print(f"reference at rest from {stop:.2f} s; open max {eo[after].max():.3f}, closed max {ec[after].max():.3f}, "
          f"closed - open at most {added:.3f} deg")
    assert math.degrees(float(np.max(np.linalg.norm(o.u_ref, axis=1)))) > 10.0  # it did move far and fast
    assert stop < path_end + 0.5
    assert added <= ADDED_MAX_DEG


def test_motion_hold_is_the_first_modes_decay_time(runs):
    """The tuning rule's settle time is 1 / (zeta omega_1) (closed form of the mode's envelope decay)."""
    _, _, s = runs
    assert s.settle_s == pytest.approx(1.0 / (s.damping_ratio * 2.0 * math.pi * s.mode_hz), rel=1e-12)


@pytest.fixture(scope="module")
def space_settings():
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory import planning_space
    from cauto_opt.control.tilt import tuning_rule
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    m = first_bending_mode(d)
    return planning_space(d), tuning_rule(m.frequency_Hz, m.damping_ratio, RATE, still_s=STILL_S)


def _started(space, settings, acc):
    from cauto_opt.control.tilt import TiltController

    ctl = TiltController(space, settings)
    us = 0
    for _ in range(int(settings.still_s * RATE) + 1):
        us += 10000
        ctl.on_sample(acc, (0.0, 0.0, 0.0), us)
        ctl.cycle((0.0, 0.0))
    return ctl, us


def test_motion_hold_holds_the_integrator_and_the_accelerometer_for_settle_s(space_settings):
    """Against the closed form of one cycle: the accelerometer reads 2 deg of tilt (the error clipped to
    1 deg, K_i dt 1 deg per integrating cycle). One fast reference step, then the reference at rest:
    for settle_s the integrator holds and the estimate keeps the gyro's (zero) turn although the
    accelerometer reads 2 deg more; after it both resume."""
    space, s = space_settings
    g, a = 9.80665, math.radians(2.0)
    ctl, us = _started(space, s, (0.0, 0.0, g))
    acc = (g * math.sin(a), 0.0, g * math.cos(a))
    ref = (0.0, 2.0 * s.integrate_max_rate_rad_s / RATE)  # one cycle at twice the moving speed
    ctl.cycle(ref)
    held, k = [], 0
    while k < int(s.settle_s * RATE) + 20:
        us += 10000
        ctl.on_sample(acc, (0.0, 0.0, 0.0), us)
        ctl.cycle(ref)
        held.append((ctl.time_s, math.hypot(*ctl.state.integrator), math.hypot(*ctl.state.u_meas)))
        k += 1
    t0 = held[0][0] - 1.0 / RATE  # the cycle after the step
    inside = [h for h in held if h[0] - t0 < s.settle_s - 1.5 / RATE]
    outside = [h for h in held if h[0] - t0 > s.settle_s + 1.5 / RATE]
    assert inside and outside
    assert max(h[1] for h in inside) == 0.0
    assert max(h[2] for h in inside) < 1e-12
    assert outside[-1][1] > 0.0 and outside[-1][2] > math.radians(0.01)


def test_a_sample_refused_for_its_accelerometer_still_turns_the_estimate(space_settings):
    """A steady turn of 0.1 rad/s about the IMU's y axis for 0.5 s while the accelerometer reads 40 deg
    off (every sample refused by the innovation test): the estimate's tilt is the gyro's turn,
    0.05 rad (closed form, exact for a constant rate), not what it was before the turn."""
    from dataclasses import replace

    space, s = space_settings
    ctl, us = _started(space, replace(s, sensor_timeout_s=10.0), (0.0, 0.0, 9.80665))
    b = math.radians(40.0)
    for _ in range(50):
        us += 10000
        ctl.on_sample((9.80665 * math.sin(b), 0.0, 9.80665 * math.cos(b)), (0.0, 0.1, 0.0), us)
        ctl.cycle((0.0, 0.0))
    assert ctl.state.samples_bad >= 50
    assert math.hypot(*ctl.state.u_meas) == pytest.approx(0.05, rel=1e-3)
