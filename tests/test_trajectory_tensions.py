"""Tension forecast of plans (cauto_opt.analysis.trajectory.tensions, cauto_opt.analysis.modes.tendon_dynamics)
and the pretension chosen per plan. The twin comparison is in tests/test_shaping_twin.py (slow)."""

import math

import numpy as np
import pytest
import scipy.integrate

from cauto_opt.analysis.modes import tendon_dynamics
from cauto_opt.analysis.trajectory import plan_point_to_point, planning_space
from cauto_opt.analysis.trajectory.commands import StaticsSettings
from cauto_opt.analysis.trajectory.tensions import forecast_tensions, plan_taut
from cauto_opt.errors import InputError
from cauto_opt.model.design import PRESETS
from cauto_opt.model.servo import tendon_lengths_from_servo_angles

DESIGN = PRESETS["larmbot"]


@pytest.fixture(scope="module")
def space():
    return planning_space(DESIGN)


@pytest.fixture(scope="module")
def dyn(space):
    centre = space.commands.exact(np.zeros((1, 2))).servo_angles_rad[0]
    return tendon_dynamics(DESIGN, centre, space.commands.load)


def test_static_tensions_at_the_equilibrium_and_no_dynamics_at_rest(dyn):
    a0 = dyn.modes.servo_angles_rad
    np.testing.assert_allclose(dyn.static_tensions(a0[None, :])[0], dyn.modes.tensions_N, atol=1e-9)
    held = np.tile(a0 + np.array([0.01, -0.01, 0.0, 0.0]), (50, 1))  # at rest at another command
    np.testing.assert_allclose(dyn.dynamic_tensions(held, 0.01), 0.0, atol=1e-9)


def test_dynamic_tensions_match_an_independent_integration(dyn):
    """First-order-hold discretisation against scipy's adaptive integration of the same ODE
    M q'' + C q' + K q = k_h J^T dl(t), dF = k_h J (q - q_s) + beta k_h J q' (modes module docstring)."""
    mm, j, kh, beta = dyn.modes, dyn.length_jacobian, dyn.held_stiffness_N_per_m, dyn.beta_s
    a0 = mm.servo_angles_rad
    t = np.arange(31) * 0.01
    ang = a0 + np.outer(np.sin(np.pi * t / t[-1]) ** 2, [0.2, -0.2, 0.05, -0.05])  # rest to rest
    got = dyn.dynamic_tensions(ang, 0.01)
    dl = tendon_lengths_from_servo_angles(dyn.design, ang) - dyn.commanded_lengths_m
    nq = mm.stiffness.shape[0]
    minv = np.linalg.inv(mm.mass)

    def rhs(tt, x):
        u = np.array([np.interp(tt, t, dl[:, i]) for i in range(dl.shape[1])])
        return np.concatenate([x[nq:], minv @ (kh * j.T @ u - mm.stiffness @ x[:nq] - mm.damping @ x[nq:])])

    sol = scipy.integrate.solve_ivp(rhs, (0.0, t[-1]), np.zeros(2 * nq), t_eval=t, method="Radau", rtol=1e-9, atol=1e-12,
                                    max_step=1e-3)  # fmt: skip
    q, qd = sol.y[:nq].T, sol.y[nq:].T
    qs = dl @ np.linalg.solve(mm.stiffness, kh * j.T).T
    ref = kh * (q - qs) @ j.T + beta * kh * qd @ j.T
    assert np.max(np.abs(ref)) > 0.5  # the move does swing the tensions
    np.testing.assert_allclose(got, ref, atol=2e-3 * np.max(np.abs(ref)))


def test_slew_holds_each_command_and_moves_at_the_servo_speed(dyn):
    a0 = dyn.modes.servo_angles_rad
    ang = np.vstack([a0, a0 + [0.2, 0, 0, 0], a0 + [0.2, 0, 0, 0]])  # a step of 0.2 rad: 33 ms at 6 rad/s
    d = dyn.dynamic_tensions(ang, 0.01, substeps=10, slew=True)
    assert d.shape == (21, 4)
    # while the servo is behind the command the stretch differs from the held command's statics
    assert np.max(np.abs(d[1:11, 0])) > 1.0


def test_plan_taut_holds_the_floor_and_starts_at_the_default(space):
    u = math.radians(10.0) * np.array([1.0, 0.0])
    tp = plan_taut(DESIGN, lambda sp: plan_point_to_point(sp, np.zeros(2), u))  # unshaped: large swing
    fc = tp.forecast
    assert tp.history[0][0] == space.commands.pretension_N  # the default first
    assert fc.min_N >= fc.floor_N(DESIGN) and fc.max_N <= DESIGN.tension_max_N
    assert tp.pretension_N > tp.history[0][0]  # the default pretension was not enough for this move
    assert tp.result.checks.ok, tp.result.checks.violations
    again = forecast_tensions(tp.result.trajectory)
    assert again.min_N == pytest.approx(fc.min_N)


def test_forecast_refuses_bad_options(space):
    tr = plan_point_to_point(space, np.zeros(2), np.array([0.1, 0.0])).trajectory
    with pytest.raises(InputError, match="model_error"):
        forecast_tensions(tr, model_error=1.5)
    with pytest.raises(InputError, match="margin_fraction"):
        plan_taut(DESIGN, lambda sp: None, margin_fraction=-1.0)
    with pytest.raises(InputError, match="substeps"):
        tendon_dynamics(DESIGN, space.commands.exact(np.zeros((1, 2))).servo_angles_rad[0]).dynamic_tensions(
            tr.servo_angles_rad, 0.01, substeps=0)


def test_fixed_pretension_is_kept(space):
    st = StaticsSettings(pretension_N=16.0)
    tp = plan_taut(DESIGN, lambda sp: plan_point_to_point(sp, np.zeros(2), np.array([0.05, 0.0])), st)
    assert tp.history[0][0] == 16.0 and tp.pretension_N == 16.0  # already enough: not raised, not lowered


def test_plan_taut_says_when_the_needed_pretension_shrinks_the_workspace_below_the_path(space):
    """0 -> 12 deg at phi = 0 unshaped: the default plan is inside the workspace, but the pretension its
    swing needs moves the border near the tendon direction inside 12 deg."""
    from cauto_opt.analysis.trajectory import PlanningError

    u = math.radians(12.0) * np.array([1.0, 0.0])
    assert plan_point_to_point(space, np.zeros(2), u).checks.ok  # premise: plannable at the default
    with pytest.raises(PlanningError, match="moves the workspace border inside the path"):
        plan_taut(DESIGN, lambda sp: plan_point_to_point(sp, np.zeros(2), u))
