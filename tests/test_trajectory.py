"""Trajectory planning: invariants over seeded random cases, waypoints, experiment, errors.

Limits are verified in the tests themselves from the sampled stream, through the model's own
servo and kinematics functions (not through cauto_opt.analysis.trajectory.checks), by divided
differences: each is the derivative at an intermediate instant, so it can only be below the limit
if the trajectory is.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from cauto_opt.analysis.ik import Method, Objective, inverse_statics
from cauto_opt.analysis.ik.problem import BendingTarget
from cauto_opt.analysis.trajectory import (
    PassThrough,
    PlannerSettings,
    TrajectoryStatus,
    WaypointPath,
    check_trajectory,
    experiment_path,
    plan_point_to_point,
    plan_waypoints,
    planning_space,
)
from cauto_opt.analysis.trajectory.planning import inscribed_radius
from cauto_opt.analysis.trajectory.results import SampledTrajectory
from cauto_opt.analysis.trajectory.space import KINEMATIC_MARGIN
from cauto_opt.errors import CautoOptError, InputError
from cauto_opt.model.design import PRESETS
from cauto_opt.model.kinematics import tendon_lengths_from_configuration
from cauto_opt.model.servo import held_tendon_compliance_m_per_N, tendon_lengths_from_servo_angles

DESIGN = PRESETS["larmbot"]


@functools.cache
def lazy_space():
    """The design's planning space, built on first use (not while the test modules are collected: it compiles)."""
    return planning_space(DESIGN)
NO_TENSION = PlannerSettings(check_tensions=False)
REL = 1e-6
N_RANDOM_PAIRS = 2000


def _random_points(rng: np.random.Generator, k: int) -> np.ndarray:
    phi = rng.uniform(0.0, 2.0 * np.pi, k)
    th = lazy_space().radial_limit(phi) * np.sqrt(rng.uniform(0.0, 1.0, k))
    # a few points exactly on the border and at the centre
    th[rng.uniform(size=k) < 0.1] = 0.0
    on = rng.uniform(size=k) < 0.1
    th[on] = lazy_space().radial_limit(phi[on])
    return np.stack([th * np.cos(phi), th * np.sin(phi)], -1)


def _independent_limit_check(tr: SampledTrajectory) -> list[str]:
    """Commanded servo angles (inverse statics), their tendon lengths via the model, then differences."""
    ang = tr.servo_angles_rad
    d = tr.space.design
    if held_tendon_compliance_m_per_N(d) == 0.0:
        lengths = tendon_lengths_from_servo_angles(d, ang)
    else:  # elastic: the servos command l - c F; geometric lengths of the planned arc (paper Eq. 4)
        q = np.stack([tr.theta_rad, tr.phi_rad, np.full(tr.time_s.size, tr.space.dl_m), np.zeros(tr.time_s.size)], -1)
        lengths = tendon_lengths_from_configuration(d, q)
    h = np.diff(tr.time_s)
    out = []
    assert np.allclose(h, 1.0 / tr.rate_hz, rtol=0, atol=1e-12), "non-uniform grid"
    dt = 1.0 / tr.rate_hz
    for k, lim in ((1, DESIGN.servo_max_velocity_rad_s), (2, DESIGN.servo_max_acceleration_rad_s2), (3, DESIGN.servo_max_jerk_rad_s3)):
        worst = np.max(np.abs(np.diff(ang, k, axis=0))) / dt**k if ang.shape[0] > k else 0.0
        if worst > lim * (1 + REL):
            out.append(f"order {k}: {worst} > {lim}")
    if lengths.min() < DESIGN.tendon_length_min_m - 1e-9 or lengths.max() > DESIGN.tendon_length_max_m + 1e-9:
        out.append(f"tendon lengths {lengths.min()}..{lengths.max()}")
    if tr.theta_rad.max() > DESIGN.bending_angle_max_rad + 1e-8:
        out.append(f"theta {tr.theta_rad.max()}")
    return out


# ------------------------------------------------------------------------------------------ space
def test_space_maps_agree_with_inverse_statics_batch_and_scalar():
    """Commanded angles = one inverse_statics call per point (SQP, a second method and code path)."""
    rng = np.random.default_rng(1)
    u = _random_points(rng, 40)
    cm = lazy_space().commands
    got = lazy_space().servo_angles(u)
    for k in range(u.shape[0]):
        th, ph = float(np.hypot(*u[k])), float(np.arctan2(u[k, 1], u[k, 0]))
        ref = inverse_statics(DESIGN, BendingTarget(th, ph), cm.load, Objective.PRETENSION, Method.SQP, cm.pretension_N)
        assert ref.ok, f"failing input #{k}: u={u[k].tolist()}"
        np.testing.assert_allclose(got[k], ref.servo_angles_rad, atol=1e-9, err_msg=f"u={u[k].tolist()}")
        np.testing.assert_allclose(lazy_space().servo_angles(u[k]), got[k], atol=1e-15)
    q = np.stack([np.hypot(u[:, 0], u[:, 1]), np.arctan2(u[:, 1], u[:, 0]), np.full(40, lazy_space().dl_m), np.zeros(40)], -1)
    np.testing.assert_allclose(lazy_space().tendon_lengths(u), tendon_lengths_from_configuration(DESIGN, q), atol=1e-15)


def test_servo_limits_map_exactly_for_the_90_degree_pattern():
    """Closed form: servo i commands l_i - c F_i (c: tendon, spool and servo loop in series) with
    l_i = ell + dl - r (u . e_i) and, for the pretension objective, F_i = F_pre + k_eff (u . e_i) / (2 r)
    (test_ik.py: the moment k_eff theta split evenly between tendon i and the opposite one), where
    k_eff = k_b - m g (h + L/3) - m_v g L sum_k (k/N)^3 / 3 is the bending stiffness left under the
    carried mass and the disks' weight (L = ell + dl). Hence |d angle / d u_x| = (r + c k_eff / (2 r)) / rho,
    one axis per servo; with rigid tendons r / rho."""
    g, r, rho = 9.80665, DESIGN.tendon_radius_m, DESIGN.spool_radius_m
    length, n = DESIGN.backbone_length_m + lazy_space().dl_m, DESIGN.vertebra_count
    k_eff = (
        DESIGN.bending_stiffness_Nm_per_rad
        - DESIGN.carried_mass_kg * g * (DESIGN.carried_com_m[2] + length / 3)
        - DESIGN.vertebra_mass_kg * g * length * sum((k / n) ** 3 for k in range(1, n + 1)) / 3
    )
    slope = (r + held_tendon_compliance_m_per_N(DESIGN) * k_eff / (2 * r)) / rho
    np.testing.assert_allclose(np.abs(lazy_space().servo_matrix[[0, 2], 0]), slope, rtol=1e-4)
    np.testing.assert_allclose(np.abs(lazy_space().servo_matrix[[1, 3], 1]), slope, rtol=1e-4)
    assert np.all(lazy_space().servo_matrix[[0, 2], 1] == 0.0) and np.all(lazy_space().servo_matrix[[1, 3], 0] == 0.0)
    # the planner uses KINEMATIC_MARGIN less the measured drift of the slope over the workspace
    assert 1.0 - KINEMATIC_MARGIN - 0.01 < lazy_space().limit_fraction <= 1.0 - KINEMATIC_MARGIN
    expected = lazy_space().limit_fraction * DESIGN.servo_max_velocity_rad_s / slope
    np.testing.assert_allclose(lazy_space().max_velocity, [expected] * 2, rtol=1e-4)


def _closed_form_radial_limit(phi: np.ndarray) -> np.ndarray:
    """90-degree pattern: l_i = ell + dl - theta r cos(phi - alpha_i) (paper Eq. 4), shortest and
    longest tendon at the planning space's border elongations, and the bending limit."""
    lo, hi = lazy_space().dl_border_m
    ell, r = DESIGN.backbone_length_m, DESIGN.tendon_radius_m
    out = np.full(phi.shape, DESIGN.bending_angle_max_rad)
    for a in np.radians(DESIGN.tendon_angles_deg):
        c = np.cos(phi - a)
        with np.errstate(divide="ignore"):
            out = np.minimum(out, np.where(c > 0, (ell + lo - DESIGN.tendon_length_min_m) / (r * c), np.inf))
            out = np.minimum(out, np.where(c < 0, (ell + hi - DESIGN.tendon_length_max_m) / (r * c), np.inf))
    return out


def test_radial_limit_matches_closed_form_and_fast_checker():
    phi = np.linspace(0.0, 2.0 * np.pi, 721)
    np.testing.assert_allclose(lazy_space().radial_limit(phi), _closed_form_radial_limit(phi), atol=1e-12)
    chk = lazy_space().fast_checker(tol=0.0)
    fast = np.array([chk.radial_limit(math.cos(p), math.sin(p)) for p in phi])
    np.testing.assert_allclose(fast, lazy_space().radial_limit(phi), atol=1e-12)
    # compression under load: the inner tendon binds before 15 deg toward a tendon
    assert math.degrees(lazy_space().radial_limit(0.0)) < 14.8


def test_fast_checker_matches_vectorised_violation():
    rng = np.random.default_rng(2)
    u = rng.uniform(-0.3, 0.3, (5000, 2))
    chk = lazy_space().fast_checker(tol=0.0)
    fast = np.array([chk.inside(float(x), float(y)) for x, y in u])
    np.testing.assert_array_equal(fast, lazy_space().violation(u) <= 0.0)


# ------------------------------------------------------------------------------ point to point
def test_random_point_to_point_invariants():
    rng = np.random.default_rng(20260512)
    starts, targets = _random_points(rng, N_RANDOM_PAIRS), _random_points(rng, N_RANDOM_PAIRS)
    for i in range(N_RANDOM_PAIRS):
        s, t = starts[i], targets[i]
        res = plan_point_to_point(lazy_space(), s, t, NO_TENSION)
        tr = res.trajectory
        ctx = f"failing input #{i}: start={s.tolist()} target={t.tolist()}"
        assert np.all(np.isfinite(tr.position)) and np.all(np.isfinite(tr.velocity)), ctx
        assert res.checks.status is TrajectoryStatus.OK, (ctx, res.checks.violations)
        assert _independent_limit_check(tr) == [], ctx
        np.testing.assert_allclose(tr.position[0], s, atol=1e-12, err_msg=ctx)
        np.testing.assert_allclose(tr.position[-1], t, atol=1e-8, err_msg=ctx)
        np.testing.assert_allclose(tr.velocity[-1], 0.0, atol=1e-8, err_msg=ctx)
        # phase synchronisation: a straight line (this is what makes convexity enough)
        d = t - s
        if np.linalg.norm(d) > 1e-9:
            rel = tr.position - s
            cross = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]) / np.linalg.norm(d)
            assert cross.max() < 1e-9, ctx


def test_point_to_point_duration_is_time_optimal_for_an_axis_move():
    """Rest-to-rest over a distance D on one axis with v, a, j limits: reference duration from the
    closed-form 7-phase profile (Biagiotti & Melchiorri 2008, Sec. 3.4) when all limits are reached."""
    dist = 0.5  # beyond the span of the workspace only in u-space terms; fine for the profile
    # rigid tendons and servos: this test is about the time profile; over 30 deg the stretch of
    # elastic tendons makes the degree-4 servo map miss FIT_TOL_RAD (1.02e-6 rad), a refused plan
    wide = planning_space(
        DESIGN.replace(
            bending_angle_max_deg=30.0, tendon_length_min_m=0.1, tendon_length_max_m=0.158, spool_radius_m=0.02,
            tendon_stiffness_N_per_m=math.inf, servo_stiffness_Nm_per_rad=math.inf,
        )
    )
    v, a, j = wide.max_velocity[0], wide.max_acceleration[0], wide.max_jerk[0]
    res = plan_point_to_point(wide, [-dist / 2, 0.0], [dist / 2, 0.0], PlannerSettings(rate_hz=1000, check_tensions=False))
    t_ref = dist / v + v / a + a / j  # valid when v*j >= a^2 and dist >= v (v/a + a/j)
    assert v * j >= a * a and dist >= v * (v / a + a / j)
    assert abs(res.trajectory.duration_s - t_ref) <= 1.0 / 1000 + 1e-9


# ------------------------------------------------------------------------------------ waypoints
@pytest.mark.parametrize("mode", [PassThrough.BLEND, PassThrough.STOP])
def test_random_waypoint_paths(mode):
    rng = np.random.default_rng(7 if mode is PassThrough.BLEND else 8)
    settings = PlannerSettings(pass_through=mode, check_tensions=False)
    for i in range(150):
        pts = _random_points(rng, int(rng.integers(3, 7)))
        res = plan_waypoints(lazy_space(), WaypointPath(pts), settings)
        tr = res.trajectory
        ctx = f"failing input #{i}: waypoints={pts.tolist()}"
        assert res.checks.ok, (ctx, res.checks.violations)
        assert _independent_limit_check(tr) == [], ctx
        np.testing.assert_allclose(tr.position[-1], pts[-1], atol=1e-8, err_msg=ctx)
        # every waypoint is visited: within one sample step of the sampled stream
        step = float(np.max(np.linalg.norm(np.diff(tr.position, axis=0), axis=1))) if tr.time_s.size > 1 else 0.0
        for p in pts:
            assert np.min(np.linalg.norm(tr.position - p, axis=1)) <= step + 1e-9, ctx


def test_blend_does_not_stop_on_a_straight_path_and_is_faster():
    pts = np.array([[0.0, 0.0], [0.05, 0.0], [0.10, 0.0], [0.15, 0.0]])
    blend = plan_waypoints(lazy_space(), WaypointPath(pts), NO_TENSION)
    stop = plan_waypoints(lazy_space(), WaypointPath(pts), PlannerSettings(pass_through=PassThrough.STOP, check_tensions=False))
    assert np.all(np.linalg.norm(blend.pass_velocities[1:-1], axis=1) > 0.0)
    speed = np.linalg.norm(blend.trajectory.velocity, axis=1)
    assert speed[1:-1].min() > 0.0  # never at rest in between
    assert blend.trajectory.duration_s < stop.trajectory.duration_s
    # a reversal must stop
    rev = plan_waypoints(lazy_space(), WaypointPath(np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.0]])), NO_TENSION)
    np.testing.assert_array_equal(rev.pass_velocities[1], [0.0, 0.0])


def test_experiment_path_returns_to_start_and_reaches_the_border():
    path = experiment_path(lazy_space())
    res = plan_waypoints(lazy_space(), path, NO_TENSION)
    tr = res.trajectory
    assert res.checks.ok, res.checks.violations
    assert _independent_limit_check(tr) == []
    np.testing.assert_allclose(tr.position[0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(tr.position[-1], [0.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(tr.velocity[-1], [0.0, 0.0], atol=1e-8)
    # four loops: the path leaves and comes back to the centre four times
    # (near the centre: within the distance covered in one sample period at the acceleration limit)
    near = math.sqrt(2.0) * lazy_space().max_acceleration[0] / tr.rate_hz**2
    returns, out = 0, False
    for th in tr.theta_rad:
        if th > 0.5 * DESIGN.bending_angle_max_rad:
            out = True
        elif th < near and out:
            returns, out = returns + 1, False
    assert returns == 4
    # each loop goes once around: the unwrapped direction far from the centre spans 2 pi per loop
    # the loop circle sits at 0.98 of the largest circle inside the statically achievable border
    border = inscribed_radius(lazy_space())
    assert border == pytest.approx(float(lazy_space().radial_limit(0.0)), rel=1e-9)  # binds toward tendon 1
    far = tr.theta_rad > 0.9 * border
    assert tr.theta_rad.max() >= 0.97 * border
    turn = np.sum(np.abs(np.diff(np.unwrap(tr.phi_rad[far]))) * (np.diff(np.nonzero(far)[0]) == 1))
    assert turn == pytest.approx(4 * 2 * np.pi, rel=0.05)
    # Table 3 figure is reported
    assert math.isfinite(res.checks.max_bending_angular_acceleration_rad_s2)


# ------------------------------------------------------------------------------------ checks
def test_checks_detect_violations():
    """A hand-made stream with a velocity jump and a bending angle beyond the limit must fail."""
    n = 50
    t = np.arange(n) / 100.0
    pos = np.zeros((n, 2))
    pos[25:, 0] = 0.3  # a jump of 0.3 rad in one step, beyond theta_max = 0.2618 rad
    tr = SampledTrajectory(lazy_space(), t, pos, np.zeros_like(pos), np.zeros_like(pos), 100.0)
    c = check_trajectory(tr, check_tensions=False)
    assert c.status is TrajectoryStatus.LIMITS_VIOLATED
    text = " ".join(c.violations)
    assert "velocity" in text and "bending angle" in text and "tendon length" in text
    nan = SampledTrajectory(lazy_space(), t, np.full_like(pos, np.nan), pos, pos, 100.0)
    assert not check_trajectory(nan, check_tensions=False).ok


# ------------------------------------------------------------------------------------ errors
def test_waypoint_outside_workspace_is_a_clear_error():
    path = WaypointPath.from_configurations_deg([0.0, 16.0], [0.0, 45.0])
    with pytest.raises(InputError, match=r"waypoint\[1\].*theta <= 15"):
        plan_waypoints(lazy_space(), path, NO_TENSION)
    # 14.9 deg toward tendon 1 is within the bending limit but not statically achievable: tendon 1
    # reaches l_min first, at theta = (ell + dl - l_min) / r with the straight pose compressed by the
    # pretension and the weights, k_c dl = -(n F_pre + g (m + m_v sum_k k/N)) (a few um of margin less)
    g, n = 9.80665, DESIGN.vertebra_count
    weight = g * (DESIGN.carried_mass_kg + DESIGN.vertebra_mass_kg * sum(k / n for k in range(1, n + 1)))
    dl = -(4 * lazy_space().commands.pretension_N + weight) / DESIGN.axial_stiffness_N_per_m
    border_deg = math.degrees((DESIGN.backbone_length_m + dl - DESIGN.tendon_length_min_m) / DESIGN.tendon_radius_m)
    assert border_deg < 14.9
    path = WaypointPath.from_configurations_deg([0.0, 14.9], [0.0, 0.0])
    with pytest.raises(InputError, match=r"waypoint\[1\].*theta <= ") as err:
        plan_waypoints(lazy_space(), path, NO_TENSION)
    stated = float(str(err.value).split("theta <= ")[1].split(" deg")[0])
    assert border_deg - 0.02 <= stated <= border_deg + 0.005, (stated, border_deg)


@pytest.mark.parametrize(
    "kwargs",
    [{"rate_hz": 0.0}, {"rate_hz": float("nan")}, {"speed_fraction": 0.0}, {"speed_fraction": 1.5}],
)
def test_impossible_settings(kwargs):
    with pytest.raises(InputError):
        PlannerSettings(**kwargs)


def test_impossible_limits_of_the_design():
    # The loaded straight pose (compressed by ~0.32 mm) is below a 128.9 mm minimum tendon length.
    with pytest.raises(InputError, match="statically achievable"):
        planning_space(DESIGN.replace(tendon_length_min_m=0.1289))
    with pytest.raises(InputError):
        WaypointPath(np.zeros((1, 2)))
    with pytest.raises(InputError):
        WaypointPath(np.array([[0.0, 0.0], [np.nan, 0.0]]))


def test_tension_feasibility_check():
    from cauto_opt.analysis.trajectory import TensionCheck

    path = WaypointPath.from_configurations_deg([0.0, 12.0, 0.0], [0.0, 30.0, 0.0])
    ok = plan_waypoints(lazy_space(), path)
    assert ok.checks.tension is TensionCheck.FEASIBLE, ok.checks.tension_note
    assert ok.checks.ok, ok.checks.violations
    # A design whose tendons may carry at most 0.6 N cannot hold 0.8 kg at 80 mm away from upright:
    # no planning space exists (its border is not statically achievable) ...
    weak = DESIGN.replace(tension_max_N=0.6)
    with pytest.raises(CautoOptError):
        planning_space(weak)
    # ... and the check flags the trajectory when the same commands are checked against it.
    weak_space = dataclasses.replace(lazy_space(), design=weak)
    tr = dataclasses.replace(ok.trajectory, space=weak_space)
    bad = dataclasses.replace(ok, checks=check_trajectory(tr))
    assert bad.checks.tension is TensionCheck.INFEASIBLE
    assert bad.checks.status is TrajectoryStatus.LIMITS_VIOLATED
    assert any("tension" in v for v in bad.checks.violations)


def test_three_tendon_design_limits_hold_with_the_conservative_bound():
    """For a 120-degree pattern each servo sees both axes; the per-axis bound is conservative but
    the servo limits must still hold (checked independently of the planner)."""
    d3 = DESIGN.replace(tendon_angles_deg=(0.0, 120.0, 240.0), servo_zero_offsets_deg=(90.0,) * 3, servo_directions=(1, 1, 1))
    sp3 = planning_space(d3)
    rng = np.random.default_rng(3)
    for i in range(100):
        phi = rng.uniform(0, 2 * np.pi, 2)
        th = sp3.radial_limit(phi) * rng.uniform(0, 1, 2)
        s, t = th[0] * np.array([np.cos(phi[0]), np.sin(phi[0])]), th[1] * np.array([np.cos(phi[1]), np.sin(phi[1])])
        res = plan_point_to_point(sp3, s, t, NO_TENSION)
        assert res.checks.ok, (f"failing input #{i}: start={s.tolist()} target={t.tolist()}", res.checks.violations)
        ang = res.trajectory.servo_angles_rad
        assert np.max(np.abs(np.diff(ang, axis=0))) * 100.0 <= d3.servo_max_velocity_rad_s * (1 + REL)


@pytest.mark.parametrize(
    ("theta", "phi"),
    [([0, 0, 5], [0, 0, 0]), ([3, 3], [10, 10]), ([15, 15], [45, 225]), ([0, 10, 10, 0], [0, 0, 0, 0])],
)
def test_degenerate_paths(theta, phi):
    """Repeated waypoints, a path that does not move, and a diameter of the border."""
    path = WaypointPath.from_configurations_deg(theta, phi)
    res = plan_waypoints(lazy_space(), path, NO_TENSION)
    assert res.checks.ok, res.checks.violations
    np.testing.assert_allclose(res.trajectory.position[-1], path.points[-1], atol=1e-8)
    assert np.all(np.isfinite(res.trajectory.position))
