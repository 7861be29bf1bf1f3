"""Smooth multi-waypoint paths: geometric path (C^3 Bezier) + 1-D Ruckig time scaling.

References: the border loop of the experiment is a circle of radius R in the bending-vector space,
so on its cruise the acceleration is the centripetal one, |u''| = |u'|^2 / R (closed form), and the
loop takes at least 2 pi R / v_u (velocity limit of u, closed form from the 90-degree servo map).
Limits are verified from the sampled stream through the model's own kinematics and servo
functions (test_trajectory._independent_limit_check), not through the planner's checks.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from cauto_opt.analysis.trajectory import (
    PlannerSettings,
    WaypointPath,
    experiment_path,
    plan_waypoints,
    planning_space,
)
from cauto_opt.analysis.trajectory.geometry import NodeMotion, build_path
from cauto_opt.analysis.trajectory.planning import EXPERIMENT_BORDER_FRACTION, inscribed_radius
from cauto_opt.analysis.trajectory.timescale import path_limits
from cauto_opt.model.design import PRESETS
from tests.test_trajectory import _independent_limit_check

DESIGN = PRESETS["larmbot"]


@functools.cache
def lazy_space():
    """The design's planning space, built on first use (not while the test modules are collected: it compiles)."""
    return planning_space(DESIGN)
NO_TENSION = PlannerSettings(check_tensions=False)
#: Jerk values below this fraction of the limit count as zero when counting sign reversals.
DEADBAND_FRACTION = 0.01
#: Bound on servo-jerk sign reversals per second along the border loop. The former chain of
#: time-optimal point-to-point segments gave ~54 per second; a sinusoid at the loop frequency
#: (~1.1 Hz) plus the few switches of one jerk-limited ramp at each end gives ~4.
MAX_REVERSALS_PER_S = 8.0


def _jerk_reversals_per_s(acc: np.ndarray, rate_hz: float) -> np.ndarray:
    """Sign reversals per second of each servo's jerk (difference quotient of the acceleration)."""
    jerk = np.diff(acc, axis=0) * rate_hz
    dead = DEADBAND_FRACTION * DESIGN.servo_max_jerk_rad_s3
    out = []
    for i in range(jerk.shape[1]):
        sg = np.sign(jerk[:, i][np.abs(jerk[:, i]) > dead])
        out.append(np.sum(sg[1:] != sg[:-1]) * rate_hz / acc.shape[0])
    return np.array(out)


def _loops(tr, radius: float) -> list[slice]:
    """Sample ranges near the border circle (theta above 99 % of its radius)."""
    on = tr.theta_rad > 0.99 * radius
    idx = np.nonzero(on)[0]
    cuts = np.nonzero(np.diff(idx) > 1)[0]
    starts = np.concatenate([[idx[0]], idx[cuts + 1]])
    ends = np.concatenate([idx[cuts], [idx[-1]]])
    return [slice(int(a), int(b) + 1) for a, b in zip(starts, ends, strict=True)]


@pytest.fixture(scope="module")
def experiment():
    return plan_waypoints(lazy_space(), experiment_path(lazy_space()), PlannerSettings(rate_hz=200.0, check_tensions=False))


def test_experiment_loop_is_smooth_and_on_the_circle(experiment):
    tr = experiment.trajectory
    # the loop is a circle inside the statically achievable border (below 15 deg toward the tendons)
    radius = EXPERIMENT_BORDER_FRACTION * inscribed_radius(lazy_space())
    assert radius == pytest.approx(EXPERIMENT_BORDER_FRACTION * float(lazy_space().radial_limit(0.0)), rel=1e-9)
    loops = _loops(tr, radius)
    assert len(loops) == 4
    v_u = DESIGN.servo_max_velocity_rad_s * DESIGN.spool_radius_m / DESIGN.tendon_radius_m
    for sl in loops:
        acc = tr.servo_accelerations_rad_s2[sl]
        rate = _jerk_reversals_per_s(acc, tr.rate_hz)
        assert np.all(rate < MAX_REVERSALS_PER_S), rate
        # closed-form lower bound of the loop time: full circle at the velocity limit of u
        duration = (sl.stop - sl.start - 1) / tr.rate_hz
        assert duration >= 2.0 * math.pi * radius / v_u - 2.0 / tr.rate_hz
        assert duration <= 1.3 * 2.0 * math.pi * radius / v_u
        # on the circle (within 1e-4 rad = 0.006 deg), and on the cruise the normal acceleration
        # is the centripetal one, |u'|^2 / R (within 0.5 %: the quintic spline through the 37
        # border points rings slightly after its natural end conditions)
        vel, acc_u = tr.velocity[sl], tr.acceleration[sl]
        speed = np.linalg.norm(vel, axis=1)
        cruise = speed > 0.99 * speed.max()
        assert np.sum(cruise) > 0.5 * cruise.size
        np.testing.assert_allclose(tr.theta_rad[sl][cruise], radius, atol=1e-4)
        tangent = vel[cruise] / speed[cruise, None]
        normal = np.abs(acc_u[cruise, 0] * tangent[:, 1] - acc_u[cruise, 1] * tangent[:, 0])
        np.testing.assert_allclose(normal, speed[cruise] ** 2 / radius, rtol=5e-3)
    assert _independent_limit_check(tr) == []


def test_experiment_loop_does_not_stop_and_rests_only_at_centre_and_border(experiment):
    pv = np.linalg.norm(experiment.pass_velocities, axis=1)
    pts = experiment.waypoints
    theta = np.hypot(pts[:, 0], pts[:, 1])
    # per loop: centre, first border point (stop: 95 degree turn), 35 pass-through, last border point
    per_loop = experiment_path(lazy_space(), repetitions=1).points.shape[0] - 1
    for r in range(4):
        loop = slice(r * per_loop, (r + 1) * per_loop)
        moving = pv[loop] > 0.0
        assert int(np.sum(~moving)) == 3, np.nonzero(~moving)
        assert theta[loop][~moving].min() == 0.0
    np.testing.assert_allclose(experiment.trajectory.position[-1], [0.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(experiment.trajectory.velocity[-1], [0.0, 0.0], atol=1e-8)


def test_experiment_table3_angular_acceleration_below_paper(experiment):
    """Paper Table 3 measures alpha_theta = 35.75 rad/s^2; the plan stays below it (the radial moves,
    time-optimal at the servo acceleration limit, set the maximum)."""
    alpha = experiment.checks.max_bending_angular_acceleration_rad_s2
    assert 0.0 < alpha < 35.75


def _random_curve_points(rng: np.random.Generator) -> np.ndarray:
    """Points along a random ellipse arc (or full ellipse) inside the workspace."""
    k = int(rng.integers(6, 30))
    centre = rng.uniform(-0.08, 0.08, 2)
    # inside the inscribed circle of the planning space (the border toward the tendons is below
    # theta_max: the inner tendon reaches l_min first under the compression)
    room = float(np.min(lazy_space().radial_limit(np.linspace(0.0, 2.0 * np.pi, 3600)))) - float(np.hypot(*centre))
    a, b = rng.uniform(0.2, 1.0, 2) * room
    rot = rng.uniform(0, np.pi)
    span = rng.uniform(0.5, 2.0) * np.pi
    t = rng.uniform(0, 2 * np.pi) + np.linspace(0.0, span, k)
    xy = np.stack([a * np.cos(t), b * np.sin(t)], -1)
    c, s = math.cos(rot), math.sin(rot)
    return centre + xy @ np.array([[c, s], [-s, c]])


def test_random_curved_paths_limits_smoothness_and_waypoints():
    rng = np.random.default_rng(20261212)
    for i in range(40):
        pts = _random_curve_points(rng)
        res = plan_waypoints(lazy_space(), WaypointPath(pts), NO_TENSION)
        tr = res.trajectory
        ctx = f"failing input #{i}: waypoints={pts.tolist()}"
        assert res.checks.ok, (ctx, res.checks.violations)
        assert _independent_limit_check(tr) == [], ctx
        # a smooth curve (turns well below 90 degrees) is one run: no stop in between
        assert np.all(np.linalg.norm(res.pass_velocities[1:-1], axis=1) > 0.0), ctx
        assert np.all(np.linalg.norm(tr.velocity[1:-1], axis=1) > 0.0), ctx
        # servo acceleration is continuous: one-sample jumps bounded by the jerk limit is implied
        # by the checks; smoothness: few jerk reversals per second
        rate = _jerk_reversals_per_s(tr.servo_accelerations_rad_s2, tr.rate_hz)
        assert np.all(rate < 3.0 * MAX_REVERSALS_PER_S), (ctx, rate)
        step = float(np.max(np.linalg.norm(np.diff(tr.position, axis=0), axis=1)))
        for p in pts:
            assert np.min(np.linalg.norm(tr.position - p, axis=1)) <= step + 1e-9, ctx


def test_path_is_c2_at_pass_through_waypoints_and_interpolates():
    rng = np.random.default_rng(5)
    for _ in range(20):
        pts = _random_curve_points(rng)
        geom = build_path(lazy_space(), pts, pass_through=True)
        m = geom.n_pieces
        ones, zeros = np.ones(m), np.zeros(m)
        u0, d0, dd0 = geom.evaluate(np.arange(m), zeros)
        u1, d1, dd1 = geom.evaluate(np.arange(m), ones)
        np.testing.assert_allclose(u0, geom.node_points[:-1], atol=1e-15)
        np.testing.assert_allclose(u1, geom.node_points[1:], atol=1e-15)
        for k in range(1, m):
            if geom.node_motion[k] is NodeMotion.PASS:
                np.testing.assert_allclose(d1[k - 1], d0[k], atol=1e-9)
                np.testing.assert_allclose(dd1[k - 1], dd0[k], atol=1e-6)
        # convex-hull admissibility: every control point inside the workspace
        assert np.all(lazy_space().violation(geom.control_points.reshape(-1, 2)) <= 1e-8)


def test_derivative_bounds_are_rigorous_and_tight():
    """Hodograph bounds >= sampled derivatives (rigour) and within 10 % of them (8 subdivisions)."""
    rng = np.random.default_rng(6)
    pts = _random_curve_points(rng)
    geom = build_path(lazy_space(), pts, pass_through=True)
    bounds = geom.derivative_bounds(lazy_space().servo_matrix)  # (3, m, n)
    sigma = np.linspace(0.0, 1.0, 401)
    for p in range(geom.n_pieces):
        piece = np.full(sigma.size, p)
        _, du, ddu = geom.evaluate(piece, sigma)
        # third derivative by differences of the (exact) second derivative
        h = sigma[1] * geom.lengths[p]
        dddu = np.diff(ddu, axis=0) / h
        for k, d in ((0, du), (1, ddu), (2, dddu)):
            sampled = np.max(np.abs(d @ lazy_space().servo_matrix.T), axis=0)
            assert np.all(sampled <= bounds[k, p] * (1 + 1e-9) + 1e-12), (p, k)
            assert np.all(bounds[k, p] <= 1.1 * sampled + 1e-6 * max(1.0, float(bounds[k, p].max()))), (p, k)


def test_path_limits_satisfy_the_chain_rule_inequalities():
    rng = np.random.default_rng(7)
    v, a, j = DESIGN.servo_max_velocity_rad_s, DESIGN.servo_max_acceleration_rad_s2, DESIGN.servo_max_jerk_rad_s3
    for i in range(500):
        d = rng.uniform(0.0, 1.0, (3, 4)) * np.array([[5.0], [50.0], [500.0]]) ** rng.uniform(0, 2)
        d[:, rng.uniform(size=4) < 0.2] = 0.0
        if not np.any(d[0] > 0):
            continue
        lim = path_limits(d, v, a, j)
        V, A, J = lim.velocity, lim.acceleration, lim.jerk
        assert V > 0 and A > 0 and J > 0, i
        d1, d2, d3 = d
        assert np.all(d1 * V <= v * (1 + 1e-12)), i
        assert np.all(d2 * V**2 + d1 * A <= a * (1 + 1e-12)), i
        assert np.all(d3 * V**3 + 3 * d2 * V * A + d1 * J <= j * (1 + 1e-12)), i


def test_three_tendon_design_curved_path_limits_hold():
    d3 = DESIGN.replace(tendon_angles_deg=(0.0, 120.0, 240.0), servo_zero_offsets_deg=(90.0,) * 3, servo_directions=(1, 1, 1))
    sp3 = planning_space(d3)
    phi = np.linspace(0.0, 2.0 * np.pi, 25)
    rad = 0.9 * sp3.radial_limit(phi)
    pts = np.concatenate([[[0.0, 0.0]], np.stack([rad * np.cos(phi), rad * np.sin(phi)], -1), [[0.0, 0.0]]])
    res = plan_waypoints(sp3, WaypointPath(pts), NO_TENSION)
    assert res.checks.ok, res.checks.violations
    h = 1.0 / res.trajectory.rate_hz
    ang = res.trajectory.servo_angles_rad
    for k, lim in ((1, d3.servo_max_velocity_rad_s), (2, d3.servo_max_acceleration_rad_s2), (3, d3.servo_max_jerk_rad_s3)):
        assert np.max(np.abs(np.diff(ang, k, axis=0))) / h**k <= lim * (1 + 1e-6)


def test_jerk_reversal_figure_of_the_checks_on_a_sinusoid():
    """u_x = A sin(2 pi f t): the jerk is -A (2 pi f)^3 cos(2 pi f t), which changes sign 2 f times
    per second (closed form); servos on the y axis do not move (zero)."""
    from cauto_opt.analysis.trajectory import check_trajectory
    from cauto_opt.analysis.trajectory.results import SampledTrajectory

    rate, freq, amp, dur = 1000.0, 5.0, 0.01, 2.0
    t = np.arange(int(dur * rate) + 1) / rate
    w = 2 * np.pi * freq
    pos = np.stack([amp * np.sin(w * t), 0 * t], -1)
    vel = np.stack([amp * w * np.cos(w * t), 0 * t], -1)
    acc = np.stack([-amp * w * w * np.sin(w * t), 0 * t], -1)
    tr = SampledTrajectory(lazy_space(), t, pos, vel, acc, rate)
    got = check_trajectory(tr, check_tensions=False).jerk_sign_reversals_per_s
    expected = 2 * freq  # zeros of cos at odd multiples of 1/(4 f): 2 f dur of them in dur seconds
    np.testing.assert_allclose(got[[0, 2]], expected, rtol=1e-12)
    np.testing.assert_array_equal(got[[1, 3]], 0.0)


def test_experiment_reports_smoothness_and_is_far_smoother_than_a_segment_chain(experiment):
    """The reported figure agrees with the test's own count, and stays far below the ~54 per second
    (measured at 100 Hz) of the former chain of point-to-point segments."""
    got = experiment.checks.jerk_sign_reversals_per_s
    tr = experiment.trajectory
    mine = _jerk_reversals_per_s(tr.servo_accelerations_rad_s2, tr.rate_hz)
    np.testing.assert_allclose(got, mine, rtol=0.02)
    assert np.all(got < 54.0 / 4.0), got
    assert "jerk_sign_reversals_per_s" in experiment.summary()
