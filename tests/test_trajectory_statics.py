"""Servo commands from the inverse statics, and the closed loop through the forward statics.

The closed-loop check runs :func:`cauto_opt.analysis.ik.forward_statics_from_servo_angles` (a
semismooth Newton solver of the complementarity problem, an independent method from the IK's SQP)
on the commanded servo angles: every tendon must be taut, the equilibrium stable and the pose the
planned one. Before the fix the commands were the kinematic map at ``dl = 0`` with no load, and
about two of four tendons went slack (reproduced in ``test_old_kinematic_commands_fail``).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from scipy.optimize import linprog

from cauto_opt.analysis.ik import Method, Objective, forward_statics_from_servo_angles, inverse_statics
from cauto_opt.analysis.ik.problem import BendingTarget
from cauto_opt.analysis.trajectory import (
    JoystickMapping,
    PlannerSettings,
    WaypointPath,
    experiment_path,
    plan_waypoints,
    planning_space,
    stream_targets,
)
from cauto_opt.analysis.trajectory.closed_loop import (
    POSE_TOL_DEG,
    ClosedLoopStatus,
    closed_loop_check,
    max_min_tension,
)
from cauto_opt.analysis.trajectory.commands import FIT_TOL_RAD, StaticsSettings
from cauto_opt.analysis.trajectory.joystick import experiment_stick_script
from cauto_opt.analysis.trajectory.space import border_points
from cauto_opt.model.design import PRESETS
from cauto_opt.model.kinematics import tendon_lengths_from_configuration
from cauto_opt.model.servo import servo_angles_from_tendon_lengths
from cauto_opt.model.statics import Load

DESIGN = PRESETS["larmbot"]


@functools.cache
def lazy_space():
    """The design's planning space, built on first use (not while the test modules are collected: it compiles)."""
    return planning_space(DESIGN)
RATE = 100.0


def _random_points(rng: np.random.Generator, k: int) -> np.ndarray:
    phi = rng.uniform(0.0, 2.0 * np.pi, k)
    th = lazy_space().radial_limit(phi) * np.sqrt(rng.uniform(0.0, 1.0, k))
    th[rng.uniform(size=k) < 0.15] = 0.0
    on = rng.uniform(size=k) < 0.15
    th[on] = lazy_space().radial_limit(phi[on])
    return np.stack([th * np.cos(phi), th * np.sin(phi)], -1)


@pytest.fixture(scope="module")
def experiment():
    return plan_waypoints(lazy_space(), experiment_path(lazy_space()), PlannerSettings(rate_hz=RATE))


# ------------------------------------------------------------------------------------ closed loop
def test_closed_loop_holds_for_the_experiment(experiment):
    c = experiment.checks
    loop = c.closed_loop
    assert c.ok, c.violations
    assert loop.status is ClosedLoopStatus.OK, loop.violations
    assert loop.samples_checked == experiment.trajectory.time_s.size  # every sample
    assert loop.min_tension_N >= DESIGN.tension_min_N
    assert loop.max_pose_error_deg <= POSE_TOL_DEG
    assert loop.max_bending_angle_deg <= DESIGN.bending_angle_max_deg
    lo, hi = loop.tendon_length_range_m
    assert DESIGN.tendon_length_min_m <= lo and hi <= DESIGN.tendon_length_max_m
    # independently of the check: forward statics of the commands, no tendon slack at any sample
    fs = forward_statics_from_servo_angles(DESIGN, experiment.trajectory.servo_angles_rad[::7], lazy_space().commands.load)
    bad = np.flatnonzero(~(fs.converged & fs.stable))
    assert bad.size == 0, f"unstable/non-converged at samples {(7 * bad).tolist()[:5]}"
    planned = experiment.trajectory.theta_rad[::7]
    k = int(np.argmax(np.abs(fs.configuration[:, 0] - planned)))
    assert abs(fs.configuration[k, 0] - planned[k]) < 1e-9, f"sample {7 * k}: theta {fs.configuration[k, 0]} vs {planned[k]}"


def test_closed_loop_holds_for_random_paths():
    rng = np.random.default_rng(20261212)
    for i in range(6):
        pts = _random_points(rng, int(rng.integers(3, 6)))
        res = plan_waypoints(lazy_space(), WaypointPath(pts), PlannerSettings(rate_hz=RATE))
        ctx = f"failing input #{i}: waypoints={pts.tolist()}"
        assert res.checks.ok, (ctx, res.checks.violations)
        assert res.checks.closed_loop.status is ClosedLoopStatus.OK, (ctx, res.checks.closed_loop.violations)


def test_old_kinematic_commands_fail(experiment):
    """The commands of the old planner (kinematic map at dl = 0, no load) fail the closed loop."""
    tr = experiment.trajectory
    q = np.stack([tr.theta_rad, tr.phi_rad, np.zeros(tr.time_s.size), np.zeros(tr.time_s.size)], -1)
    old = servo_angles_from_tendon_lengths(DESIGN, tendon_lengths_from_configuration(DESIGN, q))
    assert np.max(np.abs(old - tr.servo_angles_rad)) > 0.01  # the fix changed the commands by ~0.03 rad
    loop = closed_loop_check(dataclasses.replace(tr, commanded_servo_angles_rad=old))
    assert loop.status is ClosedLoopStatus.VIOLATED
    text = " ".join(loop.violations)
    assert "slack" in text and "orientation error" in text, text


def test_commands_hold_only_the_payload_they_were_computed_for(experiment):
    """Servo-held lengths fix the pose; a heavier payload unloads the tendons (the backbone force
    k_c dl = -(sum F + m g) is fixed) until they go slack: 2 kg instead of 0.8 kg is caught."""
    heavy_cmds = dataclasses.replace(lazy_space().commands, load=Load.from_design(DESIGN, 2.0))
    tr = dataclasses.replace(experiment.trajectory, space=dataclasses.replace(lazy_space(), commands=heavy_cmds))
    loop = closed_loop_check(tr)
    assert loop.status is ClosedLoopStatus.VIOLATED
    text = " ".join(loop.violations)
    # rigid tendons go slack; elastic (shipped) ones lose tension and the torso leaves the planned pose
    assert any(w in text for w in ("tension below", "slack", "orientation error")), loop.violations
    # planned for 2 kg, the same path closes the loop under 2 kg
    space2 = planning_space(DESIGN, StaticsSettings(payload_kg=2.0))
    res = plan_waypoints(space2, experiment_path(space2, repetitions=1), PlannerSettings(rate_hz=RATE))
    assert res.checks.ok, res.checks.violations


def test_streamed_experiment_closed_loop():
    sticks = experiment_stick_script(RATE, repetitions=1)
    res, _ = stream_targets(lazy_space(), JoystickMapping(lazy_space()).targets(sticks), RATE)
    assert res.checks.ok, res.checks.violations
    assert res.checks.closed_loop.status is ClosedLoopStatus.OK, res.checks.closed_loop.violations
    assert res.checks.closed_loop.min_tension_N >= DESIGN.tension_min_N


# ------------------------------------------------------------------------------------ servo map
def test_fitted_map_matches_exact_ik_and_its_derivatives():
    rng = np.random.default_rng(5)
    u = _random_points(rng, 200)
    cm = lazy_space().commands
    exact = cm.exact(u)
    assert np.all(exact.ok), u[~exact.ok].tolist()[:3]
    err = np.abs(cm.servo_angles(u) - exact.servo_angles_rad)
    k = int(np.argmax(np.max(err, axis=1)))
    assert err.max() <= FIT_TOL_RAD, f"u={u[k].tolist()}: {err[k].tolist()}"
    assert np.min(exact.tensions_N) > DESIGN.tension_min_N  # all taut, no tension bound active
    fast = cm.fast()
    np.testing.assert_allclose([fast.servo_angles(float(x), float(y)) for x, y in u], cm.servo_angles(u), atol=1e-14)
    # derivatives against central differences of the exact IK (h = 1e-4 rad)
    h = 1e-4
    inner = u[np.hypot(u[:, 0], u[:, 1]) < 0.9 * lazy_space().radial_limit(np.arctan2(u[:, 1], u[:, 0]))][:20]
    jac = cm.jacobian(inner)
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (cm.exact(inner + e).servo_angles_rad - cm.exact(inner - e).servo_angles_rad) / (2 * h)
        np.testing.assert_allclose(jac[..., j], fd, atol=1e-6)
    # second differences with h2 = 1e-3 rad: the commands include the stretch c F of the held tendons,
    # and the IK tensions' round-off (~1e-9 N, c/rho ~ 6e-3 rad/N) over h^2 = 1e-8 would swamp them
    du = rng.normal(size=inner.shape)
    h2 = 1e-3
    fd2 = (cm.exact(inner + h2 * du).servo_angles_rad - 2 * cm.exact(inner).servo_angles_rad + cm.exact(inner - h2 * du).servo_angles_rad) / h2**2
    np.testing.assert_allclose(cm.hessian_contraction(inner, du), fd2, atol=1e-4)


def test_border_is_statically_achievable_and_tight():
    """Every border point is solved by one IK call (SQP) with every tension above tension_min; 2 %
    beyond it toward a tendon no tensions at all reach the pose. (Between the two the IK can still
    lower the inner tensions to tension_min to ease the compression: the commanded distribution keeps
    a margin above tension_min instead, which costs ~0.14 deg of border toward the tendons.)"""
    border = border_points(lazy_space(), 72)
    cm = lazy_space().commands
    for k, (x, y) in enumerate(border):
        th, ph = math.hypot(x, y), math.atan2(y, x)
        r = inverse_statics(DESIGN, BendingTarget(th, ph), cm.load, Objective.PRETENSION, Method.SQP, cm.pretension_N)
        ctx = f"border point #{k}: theta={math.degrees(th):.5f} deg phi={math.degrees(ph):.2f} deg {r.binding}"
        assert r.ok and np.min(r.tensions_N) > DESIGN.tension_min_N, ctx
    edge = _stroke_edge_toward_a_tendon(cm.load)
    assert float(np.max(lazy_space().radial_limit(np.radians(DESIGN.tendon_angles_deg)))) <= edge
    for ph in np.radians(DESIGN.tendon_angles_deg):
        r = inverse_statics(DESIGN, BendingTarget(1.002 * edge, float(ph)), cm.load, Objective.PRETENSION, Method.SQP, cm.pretension_N)
        assert not r.ok and any(b.startswith("tendon_length_min") for b in r.binding), (math.degrees(ph), r.binding)
        r = inverse_statics(DESIGN, BendingTarget(0.998 * edge, float(ph)), cm.load)
        assert r.ok, (math.degrees(ph), r.binding)


def _stroke_edge_toward_a_tendon(load):
    """Largest bend toward a tendon that any tensions reach (constant curvature, by hand): the least
    compression has the three other tendons at F_min and tendon i at F_min + M / r, with the bending
    moment M = k_b theta + m g dz_c/dtheta + m_v g sum_k dz_k/dtheta (test_ik.py, test_ik_cli.py);
    k_c dl = -(4 F_min + M / r) - m g sin(theta)/theta - m_v g sum_k s_k sin(s_k theta)/(s_k theta);
    the edge is l_i = ell + dl - theta r = l_min (root in theta)."""
    from scipy.optimize import brentq

    d, g = DESIGN, 9.80665
    m, h, mv, n = load.mass_kg, d.carried_com_m[2], d.vertebra_mass_kg, d.vertebra_count
    s = np.arange(1, n + 1) / n

    def gap(theta):
        dl = 0.0
        for _ in range(50):  # fixed point in dl (the moment arm depends on the length)
            length = d.backbone_length_m + dl
            dz = length * (theta * math.cos(theta) - math.sin(theta)) / theta**2 - h * math.sin(theta)
            t = s * theta
            dz_disks = float(np.sum(s * s * length * (t * np.cos(t) - np.sin(t)) / t**2))
            moment = d.bending_stiffness_Nm_per_rad * theta + m * g * dz + mv * g * dz_disks
            axial = m * g * math.sin(theta) / theta + mv * g * float(np.sum(s * np.sin(t) / t))
            dl = -(4 * d.tension_min_N + moment / d.tendon_radius_m + axial) / d.axial_stiffness_N_per_m
        return d.backbone_length_m + dl - theta * d.tendon_radius_m - d.tendon_length_min_m

    return brentq(gap, 0.01, d.bending_angle_max_rad, xtol=1e-14)


def test_max_min_tension_against_linear_programming():
    rng = np.random.default_rng(11)
    f = rng.uniform(-1.0, 5.0, (300, 4))
    z = rng.normal(size=(300, 4, 1))
    z[:100, :, 0] = np.array([1.0, -1.0, 1.0, -1.0]) / 2.0
    got = max_min_tension(f, z)
    for s in range(300):
        res = linprog([0.0, -1.0], A_ub=np.c_[-z[s], np.ones(4)], b_ub=f[s], bounds=[(None, None)] * 2)
        if res.status == 3:  # unbounded: every entry of z has the same sign; ours is a lower bound
            assert got[s] >= np.min(f[s]) - 1e-12
            continue
        assert got[s] == pytest.approx(-res.fun, abs=1e-9), f"sample {s}: F={f[s].tolist()} z={z[s, :, 0].tolist()}"
    np.testing.assert_allclose(max_min_tension(f, np.zeros((300, 4, 0))), f.min(axis=1))


def test_statics_settings_validation():
    from cauto_opt.errors import InputError

    with pytest.raises(InputError):
        StaticsSettings(payload_kg=-1.0)
    with pytest.raises(InputError):
        StaticsSettings(pretension_N=float("nan"))
    with pytest.raises(InputError):
        planning_space(DESIGN, StaticsSettings(pretension_N=100.0))  # above tension_max_N
