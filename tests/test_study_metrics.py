"""Metrics of one design, cross-checked against independent computations."""

import math

import numpy as np
import pytest

from cauto_opt.analysis.wrench.feasibility import wrench_feasibility, wrench_feasibility_batch
from cauto_opt.analysis.wrench.solver import solve_tension_margin
from cauto_opt.model.design import PRESETS
from cauto_opt.study.evaluate import Status, evaluate_design
from cauto_opt.study.schema import LoadCase, study_from_dict
from cauto_opt.study.wrench_metrics import PEAK_TENSION_REL_TOL, wrench_load_case, wrench_metrics, wrench_workspace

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
    """The poses the peak tension is taken over: the analysis' map grid inside the workspace and its boundary."""
    m = wrench_workspace(design, study.load_cases, N_THETA, N_PHI).map
    tt, pp = np.meshgrid(m.theta_rad, m.phi_rad, indexing="ij")
    theta = np.concatenate([tt[m.in_workspace], m.geometric_theta_max_rad])
    phi = np.concatenate([pp[m.in_workspace], m.phi_rad])
    assert theta.size >= N_THETA * N_PHI // 2
    return theta, phi


@pytest.mark.parametrize("radius", [0.012, 0.02, 0.034])
def test_peak_tension_is_the_smallest_sufficient_limit(radius):
    """Independent check by linear programming (the analysis' Clarabel LP, not the closed-form
    certificate the metric bisects on): at the same nominal equilibrium, every pose is holdable with
    F_max just above the peak, and some pose is not just below it."""
    study = _study()
    d = study.base.replace(tendon_radius_m=radius)
    m, _ = wrench_metrics(d, study.load_cases, N_THETA, N_PHI)
    peak = m["peak_tension_N"]
    assert math.isfinite(peak) and peak > d.tension_min_N
    theta, phi = _poses(d, study)
    eps = 3 * PEAK_TENSION_REL_TOL
    worst = {1 + eps: np.inf, 1 - eps: np.inf}
    for lc in study.load_cases:
        r = wrench_feasibility_batch(d, theta.ravel(), phi.ravel(), wrench_load_case(lc))
        s = r.structure
        for factor in worst:
            t = solve_tension_margin(s.structure_matrix, s.required_nominal, r.deviations, d.tension_min_N, peak * factor)
            worst[factor] = min(worst[factor], float(np.min(t)))
    assert worst[1 + eps] >= -1e-7, (radius, peak, worst)
    assert worst[1 - eps] < 0.0, (radius, peak, worst)
    assert m["peak_servo_torque_Nm"] == pytest.approx(peak * d.spool_radius_m)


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
