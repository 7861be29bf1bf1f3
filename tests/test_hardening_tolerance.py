"""One bending-limit tolerance for the planner and the inverse statics.

Waypoints up to 1e-8 rad beyond the bending limit were accepted by the planner and then rejected
by the inverse statics ("commands undefined", 206 of 300 when it was found, 297 of 300 here before
the fix). Both now use :data:`cauto_opt.analysis.ik.problem.BENDING_LIMIT_TOL_RAD`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cauto_opt.analysis.ik.problem import BENDING_LIMIT_TOL_RAD
from cauto_opt.analysis.trajectory import checks, planning, space, streaming
from cauto_opt.analysis.trajectory.commands import StaticsSettings, exact_commands
from cauto_opt.analysis.trajectory.planning import PlannerSettings, WaypointPath, plan_waypoints
from cauto_opt.analysis.trajectory.space import planning_space
from cauto_opt.errors import InputError
from cauto_opt.model.design import PRESETS


@pytest.fixture(scope="module")
def preset_space():
    d = PRESETS["larmbot"]
    return d, planning_space(d)


def _bending_bound_directions(sp) -> np.ndarray:
    """Directions in which the border is the bending limit (not a tendon length)."""
    phi = np.linspace(0.0, 2.0 * np.pi, 3600, endpoint=False)
    return phi[sp.radial_limit(phi) >= sp.theta_max_rad - 1e-12]


def test_one_named_constant() -> None:
    assert space.DEFAULT_TOL_RAD == BENDING_LIMIT_TOL_RAD
    assert planning._TOL_RAD == BENDING_LIMIT_TOL_RAD
    assert streaming._TOL_RAD == BENDING_LIMIT_TOL_RAD
    assert checks._ABS_TOL_RAD == BENDING_LIMIT_TOL_RAD


def test_waypoints_just_beyond_the_bending_limit_are_solved(preset_space) -> None:
    """The case that found it: 300 points up to 1e-8 rad beyond the limit, admitted by the planner."""
    d, sp = preset_space
    rng = np.random.default_rng(15)
    phi = rng.choice(_bending_bound_directions(sp), 300)
    theta = sp.theta_max_rad + rng.uniform(0.0, BENDING_LIMIT_TOL_RAD, 300)
    u = np.stack([theta * np.cos(phi), theta * np.sin(phi)], axis=-1)
    assert np.all(sp.contains(u))  # the planner admits every one
    ex = exact_commands(d, StaticsSettings(), u)
    assert int(np.sum(~ex.ok)) == 0, f"inverse statics rejected {int(np.sum(~ex.ok))} of 300 admitted points"
    assert np.all(np.isfinite(ex.servo_angles_rad))
    # the statics' answer keeps the bending angle within the same tolerance
    assert np.all(ex.configuration[:, 0] <= d.bending_angle_max_rad + BENDING_LIMIT_TOL_RAD * (1 + 1e-6))


def test_beyond_the_tolerance_both_refuse(preset_space) -> None:
    d, sp = preset_space
    phi = float(_bending_bound_directions(sp)[0])
    theta = sp.theta_max_rad + 3.0 * BENDING_LIMIT_TOL_RAD
    u = np.array([[theta * math.cos(phi), theta * math.sin(phi)]])
    assert not sp.contains(u)[0]
    assert not exact_commands(d, StaticsSettings(), u).ok[0]
    path = WaypointPath.from_configurations_deg([0.0, math.degrees(theta)], [0.0, math.degrees(phi)])
    with pytest.raises(InputError, match=r"waypoint\[1\]"):
        path.check_inside(sp)


def test_plan_to_a_waypoint_at_the_limit_has_commands_everywhere(preset_space) -> None:
    d, sp = preset_space
    phi = float(_bending_bound_directions(sp)[len(_bending_bound_directions(sp)) // 2])
    theta = sp.theta_max_rad + 0.9 * BENDING_LIMIT_TOL_RAD
    path = WaypointPath.from_configurations_deg([0.0, math.degrees(theta), 0.0], [0.0, math.degrees(phi), 0.0])
    res = plan_waypoints(sp, path, PlannerSettings(check_tensions=False))
    assert not any("inverse statics failed" in n for n in res.notes), res.notes
    cmd = res.trajectory.commanded_servo_angles_rad
    assert cmd is not None and np.all(np.isfinite(cmd))
    assert not any("undefined" in v for v in res.checks.violations), res.checks.violations
