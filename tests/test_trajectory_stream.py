"""Online streaming and the joystick mapping."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from cauto_opt.analysis.trajectory import JoystickMapping, StreamingPlanner, planning_space, stream_targets
from cauto_opt.analysis.trajectory.joystick import experiment_stick_script
from cauto_opt.errors import InputError
from cauto_opt.model.design import PRESETS
from tests.test_trajectory import _independent_limit_check

DESIGN = PRESETS["larmbot"]


@functools.cache
def lazy_space():
    """The design's planning space, built on first use (not while the test modules are collected: it compiles)."""
    return planning_space(DESIGN)
RATE = 100.0


def test_joystick_mapping_linear_dead_zone_and_border():
    jm = JoystickMapping(lazy_space(), dead_zone=0.1)
    assert jm.target(0.0, 0.0) == (0.0, 0.0)
    assert jm.target(0.05, -0.05) == (0.0, 0.0)  # inside the dead zone
    assert jm.target(float("nan"), 0.3) == (0.0, 0.0)
    for phi in np.linspace(0.0, 2 * np.pi, 13):
        border = float(lazy_space().radial_limit(phi))  # statically achievable border
        ux, uy = jm.target(math.cos(phi), math.sin(phi))
        assert math.hypot(ux, uy) == pytest.approx(border, rel=1e-12)
        assert ux * math.sin(phi) - uy * math.cos(phi) == pytest.approx(0.0, abs=1e-12)  # same direction
        assert ux * math.cos(phi) + uy * math.sin(phi) > 0.0
        # linear in the magnitude past the dead zone: half-way (0.55) gives half the border
        ux, uy = jm.target(0.55 * math.cos(phi), 0.55 * math.sin(phi))
        assert math.hypot(ux, uy) == pytest.approx(0.5 * border, rel=1e-12)
        ux, uy = jm.target(2.0 * math.cos(phi), 2.0 * math.sin(phi))  # saturates
        assert math.hypot(ux, uy) == pytest.approx(border, rel=1e-12)
    with pytest.raises(InputError):
        JoystickMapping(lazy_space(), dead_zone=0.95)


def _random_stick(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random walk with occasional jumps and releases, like a hand on a stick."""
    out = np.zeros((n, 2))
    p = np.zeros(2)
    for k in range(n):
        r = rng.uniform()
        if r < 0.02:
            p = rng.uniform(-1.2, 1.2, 2)
        elif r < 0.03:
            p = np.zeros(2)  # released: spring-centred
        else:
            p = p + rng.normal(0, 0.08, 2)
        out[k] = p
    return out


def test_streaming_random_sticks_hold_limits_and_settle():
    rng = np.random.default_rng(99)
    jm = JoystickMapping(lazy_space())
    for i in range(30):
        sticks = _random_stick(rng, 300)
        targets = jm.targets(sticks)
        res, stats = stream_targets(lazy_space(), targets, RATE, check_tensions=False)
        ctx = f"failing input: seed 99 case {i}, first sticks {sticks[:3].tolist()}"
        assert res.checks.ok, (ctx, res.checks.violations)
        assert _independent_limit_check(res.trajectory) == [], ctx
        np.testing.assert_allclose(res.trajectory.position[-1], targets[-1], atol=1e-8, err_msg=ctx)
        assert stats.cycles >= targets.shape[0]


def test_streaming_projects_outside_targets_and_rejects_unsafe_retargets():
    planner = StreamingPlanner(lazy_space(), RATE)
    far = (1.0, 1.0)  # far outside the workspace
    for _ in range(200):
        planner.step(*far)
    st = planner.stats()
    assert st.projected == 200
    th = math.hypot(*planner.position)
    assert th == pytest.approx(float(lazy_space().radial_limit(np.array(math.pi / 4))), rel=1e-6)


def test_release_returns_to_centre_smoothly():
    """Spring-centred stick: full deflection then release -> the torso comes back to the centre at rest."""
    jm = JoystickMapping(lazy_space())
    sticks = np.concatenate([np.tile([[0.0, 1.0]], (60, 1)), np.zeros((80, 2))])
    res, _ = stream_targets(lazy_space(), jm.targets(sticks), RATE, check_tensions=False)
    assert res.checks.ok
    np.testing.assert_allclose(res.trajectory.position[-1], [0.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(res.trajectory.velocity[-1], [0.0, 0.0], atol=1e-8)


def test_streamed_experiment_script_goes_around_the_border():
    jm = JoystickMapping(lazy_space())
    sticks = experiment_stick_script(RATE, repetitions=2)
    res, stats = stream_targets(lazy_space(), jm.targets(sticks), RATE, check_tensions=False)
    assert res.checks.ok, res.checks.violations
    assert res.checks.max_bending_angle_deg == pytest.approx(DESIGN.bending_angle_max_deg, abs=0.05)
    np.testing.assert_allclose(res.trajectory.position[-1], [0.0, 0.0], atol=1e-8)


def test_streaming_rejects_bad_setup():
    with pytest.raises(InputError):
        StreamingPlanner(lazy_space(), rate_hz=0.0)
    with pytest.raises(InputError):
        StreamingPlanner(lazy_space(), start=(0.5, 0.0))
    with pytest.raises(InputError):
        stream_targets(lazy_space(), np.zeros((3, 3)))


def test_plain_float_pulse_widths_equal_the_numpy_conversion():
    """StreamingPlanner.pulse_widths (the hot path) against cauto_opt.model.servo.pulse_widths_from_servo_angles
    (the reference conversion, numpy), bit for bit, along a random stick run."""
    from cauto_opt.model.servo import pulse_widths_from_servo_angles

    rng = np.random.default_rng(7)
    jm = JoystickMapping(lazy_space())
    planner = StreamingPlanner(lazy_space(), RATE)
    for k, (x, y) in enumerate(_random_stick(rng, 400).tolist()):
        planner.step(*jm.target(x, y))
        ref = pulse_widths_from_servo_angles(DESIGN, planner.servo_angles()).tolist()
        assert planner.pulse_widths() == ref, f"failing input: seed 7, cycle {k}, position {planner.position}"


def test_future_check_with_margin_skips_agrees_with_dense_sampling():
    """The admissibility test of a candidate (samples skipped by the distance to the border) against
    testing every cycle sample of the same Ruckig trajectory (independent, dense)."""
    import ruckig

    rng = np.random.default_rng(11)
    planner = StreamingPlanner(lazy_space(), RATE)
    check = lazy_space().fast_checker()
    otg, traj = ruckig.Ruckig(2), ruckig.Trajectory(2)
    inp = ruckig.InputParameter(2)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (lazy_space().max_velocity.tolist(), lazy_space().max_acceleration.tolist(),
                                                            lazy_space().max_jerk.tolist())  # fmt: skip
    lim = lazy_space().theta_max_rad
    outside = 0
    for i in range(400):
        p0 = rng.uniform(-lim, lim, 2)
        while not check.inside(*p0):
            p0 = rng.uniform(-lim, lim, 2)
        v0 = rng.uniform(-1, 1, 2) * lazy_space().max_velocity
        tgt = rng.uniform(-lim, lim, 2)
        inp.current_position, inp.current_velocity, inp.current_acceleration = p0.tolist(), v0.tolist(), [0.0, 0.0]
        inp.target_position = tgt.tolist()
        if otg.calculate(inp, traj) not in (ruckig.Result.Working, ruckig.Result.Finished):
            continue
        n = int(math.ceil(traj.duration * RATE))
        dense = all(check.inside(*traj.at_time(min(k / RATE, traj.duration))[0]) for k in range(1, n + 1))
        outside += not dense
        ctx = f"failing input: seed 11 case {i}, p0 {p0.tolist()}, v0 {v0.tolist()}, target {tgt.tolist()}"
        assert planner._future_inside(traj) == dense, ctx
    assert outside > 20  # both verdicts occur


def test_warm_up_leaves_the_planner_at_rest_where_it_started():
    start = (0.05, -0.03)
    planner = StreamingPlanner(lazy_space(), RATE, start=start)
    assert planner.position == list(start) and planner.velocity == [0.0, 0.0] and planner.finished
    assert planner.stats().summary() == {"cycles": 0, "replans": 0, "rejected": 0, "projected": 0}
    planner.step(*start)
    assert planner.position == list(start)


def test_future_check_does_not_trust_ruckig_position_extrema():
    """Regression (found by the test above, seed 11 case 149): the community Ruckig's position_extrema
    reports x max 0.2382 rad for this trajectory, whose samples reach 0.2438 rad, outside the workspace
    (pantor/ruckig#215); a box test on those extrema accepted it."""
    import ruckig

    otg, traj, inp = ruckig.Ruckig(2), ruckig.Trajectory(2), ruckig.InputParameter(2)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (lazy_space().max_velocity.tolist(), lazy_space().max_acceleration.tolist(),
                                                            lazy_space().max_jerk.tolist())  # fmt: skip
    inp.current_position, inp.current_velocity = [0.2096388983149436, -0.03374964530903676], [1.1199936520491705, -1.5995551958928307]
    inp.current_acceleration, inp.target_position = [0.0, 0.0], [-0.23116638466224065, 0.04265446286206198]
    assert otg.calculate(inp, traj) in (ruckig.Result.Working, ruckig.Result.Finished)
    check = lazy_space().fast_checker()
    samples = [traj.at_time(min(k / RATE, traj.duration))[0] for k in range(1, int(math.ceil(traj.duration * RATE)) + 1)]
    assert not all(check.inside(*p) for p in samples)  # premise: the trajectory does leave the workspace
    assert StreamingPlanner(lazy_space(), RATE)._future_inside(traj) is False
