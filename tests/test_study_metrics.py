"""Metrics of one design, cross-checked against independent computations."""

import math

import numpy as np
import pytest

from cauto_opt.analysis.wrench.feasibility import wrench_feasibility, wrench_feasibility_batch
from cauto_opt.analysis.wrench.solver import solve_tension_margin
from cauto_opt.model.design import PRESETS
from cauto_opt.study.evaluate import Status, evaluate_design
from cauto_opt.study.schema import LoadCase, study_from_dict
from cauto_opt.study.wrench_metrics import TENSION_LIMIT_REL_TOL, wrench_load_case, wrench_metrics, wrench_workspace

N_THETA, N_PHI = 6, 16


def _study(loads=True, metric="wrench_theta_all_directions_rad", **base):
    data = {
        "study": {"name": "m", "method": "grid"},
        "base": {"preset": "larmbot", **base},
        "variables": [{"field": "tendon_radius_m", "lower": 0.01, "upper": 0.05, "points": 2}],
        "objectives": [{"metric": metric}],
        "evaluation": {"n_theta": N_THETA, "n_phi": N_PHI},
    }
    if loads:
        data["load_cases"] = [{"name": "up"}, {"name": "push", "wrench_box": [2.0, 2.0, 0.0, 0.25, 0.25, 0.0]}]
    return study_from_dict(data)


def _poses(design, study):
    """The poses the tension limit needed is taken over: the analysis' map grid inside the workspace and its boundary."""
    m = wrench_workspace(design, study.load_cases, N_THETA, N_PHI).map
    tt, pp = np.meshgrid(m.theta_rad, m.phi_rad, indexing="ij")
    theta = np.concatenate([tt[m.in_workspace], m.geometric_theta_max_rad])
    phi = np.concatenate([pp[m.in_workspace], m.phi_rad])
    assert theta.size >= N_THETA * N_PHI // 2
    return theta, phi


@pytest.mark.parametrize("radius", [0.012, 0.02, 0.034])
def test_tension_limit_needed_is_the_smallest_sufficient_limit(radius):
    """Independent check by linear programming (the analysis' Clarabel LP, not the closed-form
    certificate the metric bisects on): at the same nominal equilibrium, every pose is holdable with
    F_max just above the peak, and some pose is not just below it."""
    study = _study()
    d = study.base.replace(tendon_radius_m=radius)
    m, _ = wrench_metrics(d, study.load_cases, N_THETA, N_PHI)
    peak = m["tension_limit_needed_N"]
    assert math.isfinite(peak) and peak > d.tension_min_N
    theta, phi = _poses(d, study)
    eps = 3 * TENSION_LIMIT_REL_TOL
    worst = {1 + eps: np.inf, 1 - eps: np.inf}
    for lc in study.load_cases:
        r = wrench_feasibility_batch(d, theta.ravel(), phi.ravel(), wrench_load_case(lc))
        s = r.structure
        for factor in worst:
            t = solve_tension_margin(s.structure_matrix, s.required_nominal, r.deviations, d.tension_min_N, peak * factor)
            worst[factor] = min(worst[factor], float(np.min(t)))
    assert worst[1 + eps] >= -1e-7, (radius, peak, worst)
    assert worst[1 - eps] < 0.0, (radius, peak, worst)
    assert m["servo_torque_needed_Nm"] == pytest.approx(peak * d.spool_radius_m)


def test_wrench_theta_matches_a_per_pose_loop():
    """Per direction, the feasible limit (the analysis interpolates the crossing) lies between the last
    feasible and the first infeasible pose found by a scalar per-pose loop walking out along the ray;
    the metric is the smallest over the directions."""
    study = _study()
    for radius in (0.010, 0.016):
        d = study.base.replace(tendon_radius_m=radius)
        m, prof = wrench_metrics(d, study.load_cases, N_THETA, N_PHI, with_peak=False)
        grid = wrench_workspace(d, study.load_cases, N_THETA, N_PHI).map
        lcs = [wrench_load_case(lc) for lc in study.load_cases]
        assert grid.phi_rad.size == N_PHI
        for j, phi in enumerate(grid.phi_rad):
            geo = float(grid.geometric_theta_max_rad[j])
            angles = [float(t) for t in grid.theta_rad if t <= geo * (1 + 1e-12)] + [geo]
            last_ok, first_bad = None, None
            for th in angles:
                if all(wrench_feasibility(d, th, float(phi), lc).feasible for lc in lcs):
                    last_ok = th
                else:
                    first_bad = th
                    break
            got = prof["wrench_theta_rad"][j]
            if last_ok is None:
                assert got == 0.0, (radius, j)
            elif first_bad is None:
                assert got == pytest.approx(geo, abs=1e-12), (radius, j)
            else:
                assert last_ok - 1e-12 <= got <= first_bad + 1e-12, (radius, j, last_ok, got, first_bad)
        assert m["wrench_theta_all_directions_rad"] == pytest.approx(min(prof["wrench_theta_rad"]), abs=1e-15)
        assert 0.0 <= m["wrench_feasible_fraction"] <= 1.0


def test_servo_stroke_closed_form():
    """Servo angle = offset + (ell - l) / spool radius: stroke used = tendon stroke / (rho * range)."""
    study = _study(loads=False, metric="theta_all_directions_rad", bending_angle_max_deg=40.0)
    res = evaluate_design(study, {"tendon_radius_m": 0.02})
    assert res.status is Status.OK
    d = PRESETS["larmbot"]
    # Geometric limit at r = 20 mm: theta_max = 9 mm / 20 mm = 0.45 rad along the tendon axes (< 40 deg).
    assert res.metrics["theta_all_directions_rad"] == pytest.approx(0.009 / 0.02, rel=1e-12)
    stroke = 0.138 - 0.120
    assert res.metrics["tendon_stroke_m"] == pytest.approx(stroke, rel=1e-9)
    assert res.metrics["servo_stroke_use"] == pytest.approx(stroke / d.spool_radius_m / math.pi, rel=1e-9)
    assert res.metrics["servo_range_excess_rad"] == 0.0
    # A tendon range wider than the servo stroke (pi * 10 mm = 31.4 mm) exceeds the servo range.
    s2 = study.__class__(**{**study.__dict__, "base": study.base.replace(tendon_length_min_m=0.105, tendon_length_max_m=0.153)})
    wide = evaluate_design(s2, {"tendon_radius_m": 0.04})  # 40 deg x 40 mm = 27.9 mm > 24 mm: range-limited
    half_excess = (0.024 / d.spool_radius_m) - math.pi / 2  # 24 mm each way from ell at 90 deg offset
    assert wide.metrics["servo_range_excess_rad"] == pytest.approx(half_excess, rel=1e-9)


def test_invalid_design_is_reported():
    study = _study()
    res = evaluate_design(study, {"tendon_radius_m": 0.6})  # r > ell / theta_max: negative tendon length
    assert res.status is Status.INVALID and "tendon_radius_m" in res.message


def test_load_case_mapping():
    lc = wrench_load_case(LoadCase("x", payload_kg=1.0, wrench=(1.0, 0, 0, 0, 0, 0)))
    assert lc.wrench_vertices == ((1.0, 0.0, 0.0, 0.0, 0.0, 0.0),) and lc.payload_kg == 1.0
    lc = wrench_load_case(LoadCase("y", wrench_box=(1.0, 0, 0, 0, 0, 0.5)))
    assert lc.wrench_vertices is None and lc.wrench_box == (1.0, 0.0, 0.0, 0.0, 0.0, 0.5)


def test_feasible_area_of_a_fully_feasible_circular_workspace():
    """Prototype upright with a long stroke (l_min = 110 mm, so the tendon lengths at the equilibrium
    elongation never bind): every pose holdable, workspace = disc of 15 deg: area = pi theta^2 (closed form)."""
    study = _study()
    long_stroke = study.base.replace(tendon_length_min_m=0.110, spool_radius_m=0.020)
    study = study.__class__(**{**study.__dict__, "base": long_stroke, "load_cases": study.load_cases[:1]})
    m, _ = wrench_metrics(study.base, study.load_cases, 11, 36)
    assert m["wrench_feasible_fraction"] == pytest.approx(1.0, rel=1e-12)
    assert m["wrench_feasible_area_rad2"] == pytest.approx(math.pi * math.radians(15.0) ** 2, rel=1e-12)


def test_timings_split_the_evaluation_without_changing_it():
    """``evaluate_design(..., timings)`` reports the CPU time of each part it computed, parts within
    the total, and stores the same result as without it."""
    study = _study()
    values = {"tendon_radius_m": 0.02}
    timings: dict[str, float] = {}
    timed = evaluate_design(study, values, timings)
    plain = evaluate_design(study, values)
    assert timed == plain and timed.status is Status.OK
    assert set(timings) == {"geometric", "wrench", "total"}
    assert all(v >= 0.0 for v in timings.values())
    assert timings["geometric"] + timings["wrench"] <= timings["total"] + 1e-9, timings
    geo_only: dict[str, float] = {}
    evaluate_design(_study(loads=False, metric="theta_all_directions_rad"), values, geo_only)
    assert set(geo_only) == {"geometric", "total"}


def _min_max_tension_lp(a, m, f_min):
    """Per problem ``A F = m``: the smallest achievable largest tension, ``min s`` s.t. ``A F = m``,
    ``F_min <= F_i <= s`` (scipy HiGHS; independent of the certificate and bisection of the metric)."""
    from scipy.optimize import linprog

    n = a.shape[-1]
    c = np.r_[np.zeros(n), 1.0]
    a_ub = np.hstack([np.eye(n), -np.ones((n, 1))])
    out = np.empty(a.shape[0])
    for k in range(a.shape[0]):
        r = linprog(c, A_ub=a_ub, b_ub=np.zeros(n), A_eq=np.hstack([a[k], np.zeros((2, 1))]), b_eq=m[k],
                    bounds=[(f_min, None)] * n + [(None, None)], method="highs")  # fmt: skip
        out[k] = r.fun if r.status == 0 else np.inf
    return out


def _paper_study(masses, n_theta=4, n_phi=8):
    """The larmbot_paper study (its two load cases, upright and rolled 10 deg) on a small pose grid
    with the carried masses ``masses`` as the grid."""
    import tomllib
    from pathlib import Path

    data = tomllib.loads((Path(__file__).resolve().parents[1] / "studies" / "larmbot_paper.toml").read_text())
    data["variables"] = [{"field": "carried_mass_kg", "values": list(masses)}]
    data["evaluation"] = {"n_theta": n_theta, "n_phi": n_phi}
    data["report"] = {"extras": []}
    return study_from_dict(data)


@pytest.mark.parametrize(("radius", "mass"), [(0.012, 0.8), (0.034, 0.0), (0.034, 5.0)])
def test_tension_limit_needed_is_the_largest_per_pose_min_max_tension(radius, mass):
    """The metric against an independent computation on a small grid: per pose and wrench-set vertex
    (each at the analysis' own equilibrium) the smallest achievable largest tension by LP, the
    largest over the geometric workspace's poses and the load cases. The stored limiting pose is one
    that needs it, and the stored moment is the vertex problem's along the bend."""
    study = _study()
    d = study.base.replace(tendon_radius_m=radius, carried_mass_kg=mass)
    m, prof = wrench_metrics(d, study.load_cases, N_THETA, N_PHI)
    need = m["tension_limit_needed_N"]
    grid = wrench_workspace(d, study.load_cases, N_THETA, N_PHI).map
    tt, pp = np.meshgrid(grid.theta_rad, grid.phi_rad, indexing="ij")
    inside = tt <= grid.geometric_theta_max_rad[None, :] * (1 + 1e-12)
    theta = np.r_[tt[inside], grid.geometric_theta_max_rad]
    phi = np.r_[pp[inside], grid.phi_rad]
    per_case = []
    for lc in study.load_cases:
        r = wrench_feasibility_batch(d, theta, phi, wrench_load_case(lc))
        v = r.vertex_structure_matrix.shape[1]
        lp = _min_max_tension_lp(r.vertex_structure_matrix.reshape(-1, 2, d.n_tendons), r.vertex_required.reshape(-1, 2), d.tension_min_N)
        per_case.append((lp.reshape(-1, v).max(axis=1), r))
    expect = max(float(np.max(p)) for p, _ in per_case)
    # the bisection returns the upper end of its bracket, within TENSION_LIMIT_REL_TOL of the value
    assert expect * (1 - 1e-9) <= need <= expect * (1 + 2 * TENSION_LIMIT_REL_TOL), (radius, mass, need, expect)
    th, ph, lc, moment, limit = prof["tension_limit_needed_pose"]
    per_pose, r = per_case[int(lc)]
    k = int(np.flatnonzero((np.abs(theta - th) < 1e-12) & (np.abs(phi - ph) < 1e-12))[0])
    assert per_pose[k] >= expect * (1 - 2 * TENSION_LIMIT_REL_TOL), (radius, mass, th, ph, lc)
    along = r.vertex_required[k] @ np.array([math.cos(ph), math.sin(ph)])
    assert np.min(np.abs(along - moment)) < 1e-12 and limit == d.tension_max_N
    print(f"r = {radius} m, {mass} kg: need {need:.4f} N (LP {expect:.4f} N) at theta {math.degrees(th):.2f}, phi {math.degrees(ph):.1f} deg, "
          f"load case {int(lc)}, moment along the bend {moment:+.4f} N m")  # fmt: skip


def test_tension_limit_needed_sweep_flags_and_explains_the_turn():
    """The carried-mass sweep of the paper study: the need above the design's 50 N limit is flagged
    wherever it is shown, and its non-monotone course is explained from the limiting poses: with
    little mass the tendons pull the torso into the bend (and 0 kg needs more than 0.8 kg), with much
    mass they hold it back. Every figure here is recomputed, none is assumed."""
    from cauto_opt.report.html import _metric_cell
    from cauto_opt.report.tension_need import tension_limit_flag, tension_need_html, tension_need_rows
    from cauto_opt.study.evaluate import Evaluation, Task, TaskKind
    from cauto_opt.study.methods import analyse
    from cauto_opt.study.metrics import Metric

    masses = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    study = _paper_study(masses)
    evs = [Evaluation(Task("base", 0, TaskKind.BASELINE, {}), {"carried_mass_kg": 0.8}, evaluate_design(study, {"carried_mass_kg": 0.8}), 0.0, "t")]
    evs += [Evaluation(Task(f"k{i}", i + 1, TaskKind.SAMPLE, {"carried_mass_kg": x}), {"carried_mass_kg": x},
                       evaluate_design(study, {"carried_mass_kg": x}), 0.0, "t") for i, x in enumerate(masses)]  # fmt: skip
    need = {e.values["carried_mass_kg"]: e.result.metrics["tension_limit_needed_N"] for e in evs}
    moment = {e.values["carried_mass_kg"]: e.result.profiles["tension_limit_needed_pose"][3] for e in evs}
    print("need [N]:", {k: round(v, 3) for k, v in need.items()}, "moment along the bend [N m]:", {k: round(v, 3) for k, v in moment.items()})
    assert need[0.0] > need[0.8] and need[5.0] > study.base.tension_max_N  # the two facts the report must explain
    over = {x for x, v in need.items() if v > study.base.tension_max_N}
    assert over and 0.8 not in over
    for e in evs:
        x = e.values["carried_mass_kg"]
        flag = tension_limit_flag(e, Metric.TENSION_LIMIT_NEEDED)
        assert (flag == "exceeds the 50 N limit") == (x in over), (x, flag)
        cell = _metric_cell(e, Metric.TENSION_LIMIT_NEEDED)
        assert ("exceeds the 50 N limit" in str(cell)) == (x in over), (x, cell)
    res = analyse(study, evs)
    rows = {r[0]: r for r in tension_need_rows(study, res)}
    assert rows["baseline: carried mass 0.8 kg"][3] == "holds the whole workspace"
    assert rows["carried mass 5 kg"][3] == "exceeds the 50 N limit"
    for x in masses:  # what the tendons do at the limiting pose follows the sign of the moment
        assert rows[f"carried mass {x:g} kg"][6].startswith("pull into the bend" if moment[x] > 0 else "hold back"), x
    assert moment[0.0] > 0 > moment[5.0]
    html = tension_need_html(study, res)
    assert f"{len(over)} of {len(evs)} designs need more than their tension limit" in html
    assert "not monotone in the carried mass" in html and "more mass needs less" in html and "more mass needs more" in html
