"""Proof in the MuJoCo twin: shaped (auto = ZVD at the model's mode) vs unshaped plans at the full
servo limits, replayed side by side (cauto_opt.twin.shaping). Reference: the twin, an independent
physics engine; the unshaped replay of the same plan in the same twin is the baseline.

Targets checked here: residual sway after the stop <= 10 % of the unshaped plan's and
<= 1 mm; duration <= unshaped + one mode period (damped period of the model's mode; on the
experiment path, the plan before shaping, which rests and slows down so that the shaped command
reaches every waypoint); no tendon below
tension_min_N while moving, on the experiment path and on the point-to-point set, with the
pretension chosen per plan from the tension forecast (cauto_opt.analysis.trajectory.tensions), also
with +-20 % error in the twin's stiffness and damping (the plan keeps the nominal design); with
those errors the sway stays <= 25 % of the unshaped plan's in the same twin. The forecast itself is
compared with the twin's tensions.
"""

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from cauto_opt.analysis.trajectory import experiment_path, plan_point_to_point, plan_waypoints  # noqa: E402
from cauto_opt.analysis.trajectory.shaping import shaper_for  # noqa: E402
from cauto_opt.analysis.trajectory.tensions import plan_taut  # noqa: E402
from cauto_opt.model.design import PRESETS  # noqa: E402
from cauto_opt.twin.shaping import commands_of, perturbed_twin_design, replay_plan  # noqa: E402

DESIGN = PRESETS["larmbot"]
RATE = 100.0
#: (stiffness scale, damping scale) of the twin: nominal and the four +-20 % corners.
ERRORS = ((1.0, 1.0), (0.8, 0.8), (1.2, 0.8), (0.8, 1.2), (1.2, 1.2))


def _u(theta_deg, phi_deg):
    return math.radians(theta_deg) * np.array([math.cos(math.radians(phi_deg)), math.sin(math.radians(phi_deg))])


#: Point-to-point moves at the full servo limits: out of the centre, into it, through it, along and
#: across the tendon directions.
MOVES = {
    "0->12@0": (_u(0, 0), _u(12, 0)),
    "12@0->12@180": (_u(12, 0), _u(12, 180)),
    "10@90->0": (_u(10, 90), _u(0, 0)),
    "0->12@45": (_u(0, 0), _u(12, 45)),
    "12@225->12@45": (_u(12, 225), _u(12, 45)),
    "12@300->12@120": (_u(12, 300), _u(12, 120)),
}


def _replay(design, res):
    tr = res.trajectory
    return replay_plan(design, commands_of(DESIGN, tr.time_s, tr.servo_angles_rad))


def _period(sh):
    return 1.0 / (sh.mode_Hz * math.sqrt(1 - sh.damping_ratio**2))


@pytest.mark.slow
@pytest.mark.parametrize("move", list(MOVES))
def test_point_to_point_shaped_in_twin(move):
    a, b = MOVES[move]
    taut = plan_taut(DESIGN, lambda sp: plan_point_to_point(sp, a, b, shaper=shaper_for(sp, "auto", b, rate_hz=RATE)))
    space, shaped = taut.space, taut.result
    sh = shaped.shaper
    plain = plan_point_to_point(space, a, b)
    assert plain.checks.ok and shaped.checks.ok, shaped.checks.violations
    r0, r1 = _replay(DESIGN, plain), _replay(DESIGN, shaped)
    ctx = (move, taut.summary())
    assert r0.sway_mm > 2.0, ctx  # the unshaped move does excite the mode
    assert r1.sway_mm <= 0.10 * r0.sway_mm and r1.sway_mm <= 1.0, ctx
    assert r1.stop_s <= r0.stop_s + _period(sh) + 1e-9, ctx
    for stiff, damp in ERRORS:
        r = r1 if (stiff, damp) == (1.0, 1.0) else _replay(perturbed_twin_design(DESIGN, stiff, damp), shaped)
        assert r.slack_fraction_moving == 0.0 and r.min_tension_moving_N >= DESIGN.tension_min_N, (ctx, stiff, damp, r.row())


@pytest.mark.slow
def test_experiment_shaped_in_twin_no_slack_and_robust():
    def make(sp):
        path = experiment_path(sp)
        return plan_waypoints(sp, path, shaper=shaper_for(sp, "auto", path.points[-1], rate_hz=RATE))

    taut = plan_taut(DESIGN, make)
    shaped = taut.result
    plain = plan_waypoints(taut.space, experiment_path(taut.space))
    assert plain.checks.ok and shaped.checks.ok, shaped.checks.violations
    period = _period(shaped.shaper)
    ctx = taut.summary()
    for stiff, damp in ERRORS:
        d = perturbed_twin_design(DESIGN, stiff, damp)
        r0, r1 = _replay(d, plain), _replay(d, shaped)
        nominal = (stiff, damp) == (1.0, 1.0)
        assert r1.sway_mm <= (0.10 if nominal else 0.25) * r0.sway_mm, (stiff, damp, r1.sway_mm, r0.sway_mm)
        assert r1.slack_fraction_moving == 0.0 and r1.min_tension_moving_N >= DESIGN.tension_min_N, (ctx, stiff, damp, r1.row())
        if nominal:
            assert r1.sway_mm <= 1.0
            # the shaper adds one period to the plan it shapes; that plan rests at the interior stops and
            # passes the border loop slower than the unshaped one so that the shaped command reaches
            # every waypoint (test_shaping_waypoints), so it is not compared with the unshaped duration
            assert r1.stop_s <= shaped.unshaped_duration_s + period + 1e-9
            assert shaped.summary()["max_waypoint_error_deg"] <= 0.05
            assert r0.slack_fraction_moving > 0.0  # unshaped at the same pretension: tendons go slack
            # the forecast of the assumed model against the twin's tensions, on the forecast's grid
            fc = taut.forecast
            t_fc = np.arange(fc.tensions_N.shape[0]) * fc.step_s
            res = r1.result
            tw = np.stack([np.interp(t_fc, res.column("time_s"), res.column(f"tension{i + 1}_N")) for i in range(DESIGN.n_tendons)], 1)
            err = fc.tensions_N - tw
            assert float(np.sqrt(np.mean(err**2))) <= 0.3, ctx  # measured 0.11 N
            assert abs(float(np.min(fc.tensions_N)) - float(np.min(tw))) <= 0.5, ctx


#: Largest distance of the settled twin from a waypoint [deg]: the plan's own tolerance (the issue's
#: 0.05 deg); the twin's equilibrium under the commands differs from the planning statics by about
#: 0.02 deg at 12 deg (vertebra chain vs the planning model, servo compliance).
TWIN_WAYPOINT_TOL_DEG = 0.05


def _twin_bending_vector(res):
    """Bending vector of {S} in the twin's log [rad], (N, 2): tilt theta and direction phi of its z axis."""
    hdr = res.column
    r, p, y = (np.radians(hdr(c)) for c in ("roll_deg", "pitch_deg", "yaw_deg"))
    z = np.stack([np.cos(y) * np.sin(p) * np.cos(r) + np.sin(y) * np.sin(r),
                  np.sin(y) * np.sin(p) * np.cos(r) - np.cos(y) * np.sin(r), np.cos(p) * np.cos(r)], 1)  # fmt: skip
    theta = np.arccos(np.clip(z[:, 2], -1.0, 1.0))
    phi = np.arctan2(z[:, 1], z[:, 0])
    return theta[:, None] * np.stack([np.cos(phi), np.sin(phi)], 1)


@pytest.mark.slow
@pytest.mark.parametrize("phi_deg", [0.0, 30.0])
def test_shaped_reversal_settles_at_the_waypoint_in_twin(phi_deg):
    """0 -> 12 deg -> 0 (the reversal a shaped plan used to cut to 9.66 deg at phi 0; at 30 deg the
    direction is checked too), with a 1 s hold at the waypoint: once settled (the last 0.2 s of the hold, and after the end) the twin is within the
    tolerance of each waypoint, and at the instant the shaped command reaches 12 deg already close."""
    from cauto_opt.analysis.trajectory import PlannerSettings, WaypointPath, planning_space

    space = planning_space(DESIGN)
    path = WaypointPath.from_configurations_deg([0, 12, 0], [0, phi_deg, 0])
    sh = shaper_for(space, "auto", path.points[-1], rate_hz=RATE)
    hold = 1.0
    res = plan_waypoints(space, path, PlannerSettings(rate_hz=RATE, dwell_s=hold), sh)
    assert res.checks.ok, res.checks.violations
    at = res.reach[1]
    assert at.stop and at.error_deg <= 1e-9
    rp = _replay(DESIGN, res)
    t = rp.result.column("time_s")
    u = _twin_bending_vector(rp.result)
    settled = (t >= at.time_s + hold - 0.2) & (t <= at.time_s + hold)
    err = np.degrees(np.hypot(*(u[settled] - path.points[1]).T))
    print(f"phi {phi_deg} deg: settled at the waypoint within {np.max(err):.4g} deg")
    assert np.max(err) <= TWIN_WAYPOINT_TOL_DEG, np.max(err)
    k = int(np.searchsorted(t, at.time_s))
    first = math.degrees(float(np.hypot(*(u[k] - path.points[1]))))
    end = t >= res.trajectory.duration_s + 1.0
    last = math.degrees(float(np.max(np.hypot(*u[end].T))))
    print(f"when the command arrives {first:.4g} deg; settled at the end {last:.4g} deg")
    assert first <= 2 * TWIN_WAYPOINT_TOL_DEG
    assert last <= TWIN_WAYPOINT_TOL_DEG
