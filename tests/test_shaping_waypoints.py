"""Shaped plans reach every waypoint (cauto_opt.analysis.trajectory.reach and planning).

References: the waypoints the user gave (theta, phi); the sampled command itself (its largest
bending angle; the distance of a waypoint from the polyline through the samples, point to
segment), computed here without the reach module, which refines the closest approach on the exact
command instead; the polyline can be farther only by a chord's sagitta (SAGITTA_DEG). The tolerance is the planner's default: 0.05 deg of the bending vector.
"""

import json
import math

import numpy as np
import pytest

from cauto_opt.analysis.trajectory import (
    PassThrough,
    PlannerSettings,
    PlanningError,
    WaypointPath,
    experiment_path,
    plan_waypoints,
    planning_space,
)
from cauto_opt.analysis.trajectory.files import read_waypoint_file
from cauto_opt.analysis.trajectory.planning import WaypointMiss
from cauto_opt.analysis.trajectory.shaping import shaper_for
from cauto_opt.model.design import PRESETS

DESIGN = PRESETS["larmbot"]
RATE = 100.0
TOL_DEG = 0.05
#: Bound of the polyline's excess over the exact closest approach: the sagitta chord^2 kappa / 8 of a
#: 100 Hz chord at up to 1.5 rad/s on a path of radius of curvature >= 0.17 rad (10 deg arcs) [deg].
SAGITTA_DEG = math.degrees(0.015**2 / 0.17 / 8)


@pytest.fixture(scope="module")
def space():
    return planning_space(DESIGN)


@pytest.fixture(scope="module")
def mode():
    """The preset's first bending mode at the straight pose (README, "Shaped trajectories": 5.11 Hz,
    damping 0.123), given rather than computed (tens of seconds): what is tested holds for any shaper."""
    return 5.11, 0.123


def _shaper(space, mode, kind):
    return shaper_for(space, kind, (0.0, 0.0), mode[0], mode[1], rate_hz=RATE)


def _settings(**kw):
    return PlannerSettings(rate_hz=RATE, check_tensions=False, **kw)


def _polyline_distance_deg(position, point):
    """Distance of ``point`` from the polyline through the samples ``position`` (N, 2) [deg]."""
    a, b = position[:-1], position[1:]
    ab = b - a
    den = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    s = np.clip(np.sum((point - a) * ab, axis=1) / den, 0.0, 1.0)
    return math.degrees(float(np.min(np.hypot(*(a + s[:, None] * ab - point).T))))


def _check_reached(res, path, tol_deg=TOL_DEG):
    """Every waypoint within tol of the sampled polyline, and the summary says the same."""
    rows = res.summary()["waypoints_reached"]
    assert len(rows) == path.points.shape[0]
    for i, p in enumerate(path.points):
        d = _polyline_distance_deg(res.trajectory.position, p)
        assert d <= tol_deg, (i, d, rows[i])
        assert rows[i]["error_deg"] <= tol_deg
        assert rows[i]["error_deg"] <= d + 1e-9 and d <= rows[i]["error_deg"] + SAGITTA_DEG, (i, d, rows[i])


@pytest.mark.parametrize("kind", ["auto", "zvd"])
def test_shaped_reversal_reaches_the_waypoint(tmp_path, space, mode, kind):
    """The case that showed the miss: 0 -> 12 deg -> 0 at phi 0 reached only 9.66 deg (auto) / 9.49 deg (zvd)."""
    f = tmp_path / "wp.csv"
    f.write_text("theta_deg,phi_deg\n0,0\n12,0\n0,0\n")
    path = read_waypoint_file(f)
    sh = _shaper(space, mode, kind)
    plans = {pt: plan_waypoints(space, path, _settings(pass_through=pt), sh) for pt in PassThrough}
    for pt, res in plans.items():
        assert res.checks.ok, (pt, res.checks.violations)
        tr = res.trajectory
        assert abs(math.degrees(float(np.max(tr.theta_rad))) - 12.0) <= TOL_DEG, pt
        # the rest lasts the shaper's span, so one sample is the waypoint itself
        assert float(np.min(np.hypot(*(tr.position - path.points[1]).T))) <= 1e-12, pt
        rows = res.summary()["waypoints_reached"]
        assert [r["theta_deg"] for r in rows] == pytest.approx([0.0, 12.0, 0.0], abs=1e-12)
        assert rows[1]["reached_theta_deg"] == pytest.approx(12.0, abs=1e-9) and rows[1]["stop"]
        assert res.summary()["max_waypoint_error_deg"] <= 1e-9
        assert any("rests at least" in n for n in res.notes)
        _check_reached(res, path)
    # a reversal is a stop with or without stop_at_waypoints: the same plan
    a, b = (plans[pt].trajectory.position for pt in PassThrough)
    assert a.shape == b.shape and np.array_equal(a, b)


@pytest.mark.parametrize("kind", ["none", "auto"])
def test_stop_at_waypoints_changes_the_plan_and_both_reach(space, mode, kind):
    """On an arc the plan passes through the waypoints unless told to stop: the two plans differ,
    shaped or not, and both reach every waypoint (a shaped stop used to be cut like a reversal)."""
    path = WaypointPath.from_configurations_deg([10, 10, 10, 10, 10], [0, 20, 40, 60, 80])
    sh = _shaper(space, mode, kind)
    blend = plan_waypoints(space, path, _settings(pass_through=PassThrough.BLEND), sh)
    stop = plan_waypoints(space, path, _settings(pass_through=PassThrough.STOP), sh)
    for res in (blend, stop):
        assert res.checks.ok, res.checks.violations
        _check_reached(res, path)
    assert np.all(stop.pass_velocities == 0.0)
    assert np.all(np.hypot(*blend.pass_velocities[1:-1].T) > 0.0)  # still passes through (slowed if shaped)
    assert blend.trajectory.time_s.size != stop.trajectory.time_s.size or not np.array_equal(
        blend.trajectory.position, stop.trajectory.position
    )


#: A corner of about 81 deg (a pass-through: below 90 deg) taken at the full servo limits.
CORNER = ([0, 8, 11, 0], [0, 0, 35, 0])


def test_cut_corner_is_refused_with_the_angle_reached(space, mode):
    path = WaypointPath.from_configurations_deg(*CORNER)
    sh = _shaper(space, mode, "auto")
    with pytest.raises(PlanningError, match=r"waypoint\[1\] \(theta=8 deg, phi=0 deg\)") as e:
        plan_waypoints(space, path, _settings(waypoint_miss=WaypointMiss.REFUSE), sh)
    msg = str(e.value)
    assert "tolerance 0.05 deg" in msg and "refuse" in msg
    # the angle the message reports is the one the same plan reaches (accepted at a 5 deg tolerance)
    loose = plan_waypoints(space, path, _settings(waypoint_miss=WaypointMiss.REFUSE, waypoint_tol_deg=5.0), sh)
    row = loose.summary()["waypoints_reached"][1]
    d = _polyline_distance_deg(loose.trajectory.position, path.points[1])
    assert TOL_DEG < row["error_deg"] <= d + 1e-9 and d <= row["error_deg"] + SAGITTA_DEG
    assert f"comes closest at theta={row['reached_theta_deg']:.4g} deg, phi={row['reached_phi_deg']:.4g} deg" in msg
    assert f"{row['error_deg']:.3g} deg away" in msg


def test_cut_corner_is_slowed_or_stopped_and_auto_takes_the_shorter(space, mode):
    path = WaypointPath.from_configurations_deg(*CORNER)
    sh = _shaper(space, mode, "auto")
    plans = {m: plan_waypoints(space, path, _settings(waypoint_miss=m), sh) for m in (WaypointMiss.SLOW, WaypointMiss.STOP, WaypointMiss.AUTO)}
    for m, res in plans.items():
        assert res.checks.ok, (m, res.checks.violations)
        _check_reached(res, path)
        assert any("would pass 1 waypoint(s)" in n for n in res.notes), (m, res.notes)
    assert np.hypot(*plans[WaypointMiss.SLOW].pass_velocities[1]) > 0.0
    assert np.all(plans[WaypointMiss.STOP].pass_velocities[1] == 0.0)
    durations = {m: r.trajectory.duration_s for m, r in plans.items()}
    assert durations[WaypointMiss.AUTO] == min(durations[WaypointMiss.SLOW], durations[WaypointMiss.STOP])


def test_unshaped_plan_reports_its_waypoints_unchanged(space):
    """Without a shaper nothing is slowed or rested: the plan is the plain one, and its waypoints
    are reached to the sampling's accuracy."""
    path = WaypointPath.from_configurations_deg(*CORNER)
    res = plan_waypoints(space, path, _settings())
    assert np.hypot(*res.pass_velocities[1]) > 0.0 and not any("rests" in n or "would pass" in n for n in res.notes)
    _check_reached(res, path, tol_deg=1e-2)


def test_shaped_experiment_reaches_the_border_loop(space, mode):
    """The experiment claims centre -> border circle -> centre: every one of its waypoints is reached."""
    path = experiment_path(space)
    sh = _shaper(space, mode, "auto")
    res = plan_waypoints(space, path, _settings(), sh)
    assert res.checks.ok, res.checks.violations
    _check_reached(res, path)
    radius = math.degrees(float(np.hypot(*path.points[1])))
    assert math.degrees(float(np.max(res.trajectory.theta_rad))) >= radius - TOL_DEG


def test_settings_are_checked():
    from cauto_opt.errors import InputError

    with pytest.raises(InputError, match="waypoint_tol_deg"):
        PlannerSettings(waypoint_tol_deg=0.0)
    with pytest.raises(InputError, match="dwell_s"):
        PlannerSettings(dwell_s=-1.0)
    with pytest.raises(InputError, match="waypoint_miss"):
        PlannerSettings(waypoint_miss="slow")


#: Shaper options of the CLI tests: the preset's mode given (see ``mode``), the pretension given
#: (no per-plan search): each run is one plan and its forecast.
CLI_FAST = ["--mode-hz", "5.11", "--mode-damping", "0.123", "--pretension-n", "8"]


def test_cli_lists_every_waypoint_reached(tmp_path, capsys):
    from cauto_opt.cli.main import main

    f = tmp_path / "wp.csv"
    f.write_text("theta_deg,phi_deg\n0,0\n12,0\n0,0\n")
    assert main(["trajectory", "--path", str(f), "--shaping", "zvd", *CLI_FAST, "--report-json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["max_bending_angle_deg"] - 12.0) <= TOL_DEG  # 9.49 deg before
    rows = out["waypoints_reached"]
    assert np.allclose([(r["theta_deg"], r["phi_deg"]) for r in rows], [(0, 0), (12, 0), (0, 0)], atol=1e-9)
    assert all(r["error_deg"] <= TOL_DEG for r in rows) and out["waypoint_tol_deg"] == TOL_DEG
    assert main(["trajectory", "--path", str(f), "--shaping", "zvd", *CLI_FAST]) == 0
    text = capsys.readouterr().out
    head = text.index("reached_theta_deg")
    lines = text[head:].splitlines()[1:4]
    assert [ln.split()[:5] for ln in lines] == [["0", "0.0000", "0.0000", "0.0000", "0.0000"],
                                               ["1", "12.0000", "0.0000", "12.0000", "0.0000"],
                                               ["2", "0.0000", "0.0000", "0.0000", "0.0000"]]  # fmt: skip


@pytest.mark.parametrize("shaping", ["none", "auto"])
def test_cli_stop_at_waypoints_changes_the_commands(tmp_path, shaping):
    from cauto_opt.cli.main import main

    f = tmp_path / "arc.csv"
    f.write_text("theta_deg,phi_deg\n" + "".join(f"10,{p}\n" for p in (0, 20, 40, 60, 80)))
    a, b = tmp_path / "blend.csv", tmp_path / "stop.csv"
    assert main(["trajectory", "--path", str(f), "--shaping", shaping, *CLI_FAST, "--csv", str(a)]) == 0
    assert main(["trajectory", "--path", str(f), "--shaping", shaping, *CLI_FAST, "--stop-at-waypoints", "--csv", str(b)]) == 0
    assert a.read_bytes() != b.read_bytes()


def test_cli_refusal_names_the_waypoint(tmp_path, capsys):
    from cauto_opt.cli.main import main

    f = tmp_path / "corner.csv"
    f.write_text("theta_deg,phi_deg\n0,0\n8,0\n11,35\n0,0\n")
    assert main(["trajectory", "--path", str(f), "--shaping", "auto", *CLI_FAST, "--waypoint-miss", "refuse"]) == 1
    err = capsys.readouterr().err
    assert "waypoint[1] (theta=8 deg, phi=0 deg)" in err and "comes closest at theta=" in err and "Traceback" not in err
    assert main(["trajectory", "--path", str(f), "--waypoint-tol-deg", "-1"]) == 2
    assert "waypoint-tol-deg" in capsys.readouterr().err
