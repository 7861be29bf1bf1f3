"""Wrench closure / feasibility per pose: hand-solvable poses, payload limit, independent methods.

References: closed forms derived by hand from the paper's Eq. 1-2 (endpoint position and rotation)
and the statics by virtual work (paper-notes.md), an independent vertex enumeration of the
available-wrench zonotope (scipy ConvexHull), and scipy's HiGHS linear program.
"""

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from cauto_opt.analysis.wrench import (
    FeasibilityMethod,
    FeasibilitySettings,
    FeasibilityStatus,
    LoadCase,
    TensionSource,
    wrench_feasibility,
    wrench_feasibility_batch,
)
from cauto_opt.analysis.wrench.certificate import closed_form_tensions
from cauto_opt.analysis.wrench.solver import _tension_qp, solve_tension_distribution
from cauto_opt.analysis.wrench.structure import PoseStructure, wrench_closure
from cauto_opt.errors import InputError
from cauto_opt.model.design import STANDARD_GRAVITY_M_S2
from cauto_opt.model.statics import equilibrium_residual

NO_LOAD = LoadCase(payload_kg=0.0)
REL = 1e-9


def limits(design):
    return design.tension_min_N, design.tension_max_N


# --------------------------------------------------------------------------------------------------
# Hand-solvable poses
# --------------------------------------------------------------------------------------------------
def test_straight_pose_no_load(design):
    """Straight, unloaded: Z = [-r dF, r dF]^2 around 0, so rho = r (F_max - F_min), t = dF / 2."""
    lo, hi = limits(design)
    r = wrench_feasibility(design, 0.0, 0.0, NO_LOAD)
    assert r.feasible and r.wrench_closure and r.status is FeasibilityStatus.FEASIBLE
    assert r.capacity_margin == pytest.approx(design.tendon_radius_m * (hi - lo), rel=REL)
    assert r.tension_margin_N == pytest.approx(0.5 * (hi - lo), rel=REL)
    mid = 0.5 * (lo + hi)
    assert r.tensions_N == pytest.approx([mid] * 4, rel=REL)
    # Axial row by hand: k_c dl + sum F = 0 (no external force); no torsion.
    assert r.configuration[2] == pytest.approx(-4 * mid / design.axial_stiffness_N_per_m, rel=1e-9)
    assert r.configuration[3] == pytest.approx(0.0, abs=1e-15)


def test_straight_pose_wrench_box(design):
    """At the straight pose d t/d u_x = (ell + dl)/2 e_x and d omega/d u_x = e_y (paper Eq. 1-2 at theta -> 0),
    so the box adds |W_y| + (ell+dl)/2 |P_x| to the u_x demand and |W_x| + (ell+dl)/2 |P_y| to u_y."""
    lo, hi = limits(design)
    box = (3.0, 1.0, 7.0, 0.05, 0.2, 0.3)  # P_z, W_z do not load the bending directions here
    r = wrench_feasibility(design, 0.0, 0.0, LoadCase(payload_kg=0.0, wrench_box=box))
    lever = 0.5 * (design.backbone_length_m + r.configuration[2])
    demand = max(box[4] + lever * box[0], box[3] + lever * box[1])
    assert r.capacity_margin == pytest.approx(design.tendon_radius_m * (hi - lo) - demand, rel=REL)


@pytest.mark.parametrize("tendon", [0, 1, 2, 3])
@pytest.mark.parametrize("theta_deg", [5.0, 15.0])
def test_pure_bending_toward_a_tendon(design, tendon, theta_deg):
    """Bending toward tendon i without load: r (F_i - F_opp) = k_b theta, the others stay at F_ref;
    rho = r dF - k_b theta (the demand is normal to one facet pair of the square Z)."""
    lo, hi = limits(design)
    th = math.radians(theta_deg)
    r = wrench_feasibility(design, th, design.tendon_angles_rad[tendon], NO_LOAD)
    kb, rad = design.bending_stiffness_Nm_per_rad, design.tendon_radius_m
    mid = 0.5 * (lo + hi)
    expected = np.full(4, mid)
    expected[tendon] += kb * th / (2 * rad)
    expected[(tendon + 2) % 4] -= kb * th / (2 * rad)
    assert np.allclose(r.tensions_N, expected, rtol=1e-9), (tendon, theta_deg, r.tensions_N)
    assert r.capacity_margin == pytest.approx(rad * (hi - lo) - kb * th, rel=1e-9)
    assert r.configuration[3] == pytest.approx(0.0, abs=1e-12)
    assert r.feasible and r.tension_source is TensionSource.CLOSED_FORM


def test_stiff_backbone_is_infeasible_by_the_hand_margin(design):
    """k_b theta > r dF: the tendons cannot bend it; margin = r dF - k_b theta < 0 (facet violation)."""
    stiff = design.replace(bending_stiffness_Nm_per_rad=10.0)
    lo, hi = limits(design)
    th = math.radians(15.0)
    r = wrench_feasibility(stiff, th, 0.0, NO_LOAD)
    assert not r.feasible and r.status is FeasibilityStatus.INFEASIBLE and r.wrench_closure
    assert r.capacity_margin == pytest.approx(design.tendon_radius_m * (hi - lo) - 10.0 * th, rel=1e-9)
    assert r.tension_margin_N < 0
    assert all(math.isnan(f) for f in r.tensions_N) and r.tension_source is TensionSource.NONE
    assert r.binding == ("tendon 1 at F_max", "tendon 3 at F_min")


def _payload_limit(design, theta):
    """Carried mass at which bending toward tendon 1 needs F_1 = F_min, F_3 = F_max.

    Gravity's generalised force along theta, by hand from V = m g z_com with
    z_com = (ell + dl) sin(theta)/theta + h cos(theta) (paper Eq. 1-2):
    Q = m g [h sin(theta) + (ell + dl)(sin(theta) - theta cos(theta)) / theta^2]; the limit is
    Q - k_b theta = r (F_max - F_min). At the limit F_2 = F_4 = F_ref = F_mid and F_1 + F_3 = 2 F_mid,
    so the axial row gives dl = -(4 F_mid + m g sin(theta)/theta) / k_c.
    """
    lo, hi = limits(design)
    g, h = STANDARD_GRAVITY_M_S2, design.carried_com_m[2]
    kb, rad, ell, kc = design.bending_stiffness_Nm_per_rad, design.tendon_radius_m, design.backbone_length_m, design.axial_stiffness_N_per_m
    mass = 1.0
    for _ in range(50):
        dl = -(2 * (lo + hi) + mass * g * math.sin(theta) / theta) / kc
        lever = h * math.sin(theta) + (ell + dl) * (math.sin(theta) - theta * math.cos(theta)) / theta**2
        mass = (kb * theta + rad * (hi - lo)) / (g * lever)
    # dQ/dm, including the compression of the backbone by the weight (dl depends on m)
    d_lever_dm = (math.sin(theta) - theta * math.cos(theta)) / theta**2 * (-g * math.sin(theta) / theta / kc)
    return mass, g * lever + mass * g * d_lever_dm


def test_payload_just_below_and_above_the_limit(design):
    th = math.radians(15.0)
    m_star, dq_dm = _payload_limit(design, th)
    assert 3.0 < m_star < 10.0  # sanity: a few kg for the assumed preset
    eps = 1e-3
    below = wrench_feasibility(design, th, 0.0, LoadCase(payload_kg=m_star * (1 - eps)))
    above = wrench_feasibility(design, th, 0.0, LoadCase(payload_kg=m_star * (1 + eps)))
    assert below.feasible and not above.feasible, (m_star, below.capacity_margin, above.capacity_margin)
    # near the limit rho = (m* - m) dQ/dm to first order
    assert below.capacity_margin == pytest.approx(eps * m_star * dq_dm, rel=1e-4)
    assert above.capacity_margin == pytest.approx(-eps * m_star * dq_dm, rel=1e-4)
    assert below.binding == ("tendon 1 at F_min", "tendon 3 at F_max")


# --------------------------------------------------------------------------------------------------
# Independent methods on seeded random poses and load boxes
# --------------------------------------------------------------------------------------------------
def random_cases(design, rng, n_cases):
    cases = []
    for _ in range(n_cases):
        box = np.where(rng.uniform(size=6) < 0.3, 0.0, rng.uniform(0, 1, 6) * [3, 3, 3, 0.3, 0.3, 0.2])
        load = LoadCase(
            payload_kg=float(rng.uniform(0, 8)),
            wrench_box=tuple(box),
            base_roll_pitch_rad=tuple(rng.uniform(-0.3, 0.3, 2)),
        )
        lo = float(rng.uniform(0, 5))
        settings = FeasibilitySettings(tension_min_N=lo, tension_max_N=float(lo + rng.uniform(20, 60)))
        cases.append((load, settings))
    return cases


def hull_margin(a, m_req, lo, hi):
    """Capacity margin by vertex enumeration: hull of the 2^n vertices A F, F in {lo, hi}^n."""
    n = a.shape[1]
    verts = np.array([a @ np.array(f) for f in itertools.product((lo, hi), repeat=n)])
    hull = ConvexHull(verts)
    normals, offsets = hull.equations[:, :2], hull.equations[:, 2]  # n . x + c <= 0 inside, |n| = 1
    return float(np.min(-(m_req.T @ normals.T + offsets)))


def highs_margin(a, m_req, lo, hi):
    """Tension margin by scipy HiGHS: max t s.t. A F_v = m_v, lo + t <= F_v <= hi - t."""
    n, v = a.shape[1], m_req.shape[1]
    nv = n * v
    c = np.zeros(nv + 1)
    c[-1] = -1.0
    a_eq = np.zeros((2 * v, nv + 1))
    for j in range(v):
        a_eq[2 * j : 2 * j + 2, j * n : (j + 1) * n] = a
    b_eq = m_req.T.reshape(-1)
    eye = np.eye(nv)
    a_ub = np.vstack([np.hstack([-eye, np.ones((nv, 1))]), np.hstack([eye, np.ones((nv, 1))])])
    b_ub = np.concatenate([np.full(nv, -lo), np.full(nv, hi)])
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=[(None, None)] * (nv + 1), method="highs")
    assert res.status == 0, res.message
    return float(res.x[-1])


def test_verdicts_and_margins_agree_with_independent_methods(design, rng):
    n_poses = 12
    checked = 0
    verdicts = set()
    for load, settings in random_cases(design, rng, 6):
        th = design.bending_angle_max_rad * np.sqrt(rng.uniform(0, 1, n_poses))
        ph = rng.uniform(0, 2 * np.pi, n_poses)
        r = wrench_feasibility_batch(design, th, ph, load, settings)
        rc = wrench_feasibility_batch(design, th, ph, load, FeasibilitySettings(settings.tension_min_N, settings.tension_max_N, method=FeasibilityMethod.CLARABEL))
        lo, hi = r.tension_limits_N
        s = r.structure
        for k in range(n_poses):
            a = s.structure_matrix[k]
            m_req = s.required_nominal[k][:, None] + r.deviations[k]
            rho_ref = hull_margin(a, m_req, lo, hi)
            t_ref = highs_margin(a, m_req, lo, hi)
            info = (load, settings, th[k], ph[k], r.capacity_margin[k], rho_ref, r.tension_margin_N[k], t_ref, rc.tension_margin_N[k])
            assert r.capacity_margin[k] == pytest.approx(rho_ref, abs=1e-9), info
            assert r.tension_margin_N[k] == pytest.approx(t_ref, abs=1e-7), info
            assert rc.tension_margin_N[k] == pytest.approx(t_ref, abs=1e-5), info
            if abs(t_ref) > 1e-6:  # boundary ties within solver tolerance are not verdicts
                assert r.feasible[k] == (t_ref >= 0) == (rho_ref >= 0) == rc.feasible[k], info
                verdicts.add(bool(r.feasible[k]))
                checked += 1
    assert checked >= 60
    assert verdicts == {True, False}, "the random cases must exercise both verdicts"


# --------------------------------------------------------------------------------------------------
# Tension distribution and equilibrium
# --------------------------------------------------------------------------------------------------
def test_tensions_satisfy_the_model_equilibrium(design, rng):
    """The reported tensions at the reported (theta, phi, dl, dphi) zero the model's full residual."""
    load = LoadCase(payload_kg=2.0, base_roll_pitch_rad=(0.1, -0.2))
    th = design.bending_angle_max_rad * np.sqrt(rng.uniform(0, 1, 10))
    ph = rng.uniform(0, 2 * np.pi, 10)
    r = wrench_feasibility_batch(design, th, ph, load)
    scale = design.stiffness_diagonal
    for k in range(th.size):
        assert np.all(np.isfinite(r.tensions_N[k]))
        res = equilibrium_residual(design, r.bending_coordinates[k], r.tensions_N[k], load.nominal_load(design))
        assert np.max(np.abs(res) / scale) < 1e-9, (th[k], ph[k], res)
        assert r.bending_coordinates[k, 0] == pytest.approx(th[k] * math.cos(ph[k]), abs=1e-15)


def test_tension_distribution_matches_an_independent_qp(design, rng):
    """Hybrid closed form / Clarabel vs exact active-set enumeration, including bound-active poses."""
    load = LoadCase(payload_kg=5.5)
    th = design.bending_angle_max_rad * rng.uniform(0, 1, 20)
    ph = rng.uniform(0, 2 * np.pi, 20)
    settings = FeasibilitySettings(reference_tension_N=5.0)  # low reference: bounds become active
    r = wrench_feasibility_batch(design, th, ph, load, settings)
    sources = set(r.tension_source)
    assert TensionSource.CLARABEL in sources and TensionSource.CLOSED_FORM in sources, sources
    lo, hi = r.tension_limits_N
    for k in np.flatnonzero(r.tension_source != TensionSource.NONE):
        a, m = r.structure.structure_matrix[k], r.structure.required_nominal[k]
        ref = active_set_qp(a, m, 5.0, lo, hi)
        assert np.allclose(r.tensions_N[k], ref, atol=1e-6), (th[k], ph[k], r.tensions_N[k], ref)


def active_set_qp(a, m, f_ref, lo, hi):
    """min ||F - f_ref||^2 s.t. A F = m, lo <= F <= hi by enumerating all 3^n active sets (exact)."""
    n = a.shape[1]
    best, best_f = np.inf, None
    for pattern in itertools.product((None, lo, hi), repeat=n):
        free = [i for i, p in enumerate(pattern) if p is None]
        f = np.array([f_ref if p is None else p for p in pattern], float)
        rhs = m - a @ f
        if free:
            af = a[:, free]
            f[free] += np.linalg.pinv(af) @ rhs
        if np.max(np.abs(a @ f - m)) > 1e-10 or np.any(f < lo - 1e-12) or np.any(f > hi + 1e-12):
            continue
        obj = float(np.sum((f - f_ref) ** 2))
        if obj < best:
            best, best_f = obj, f
    assert best_f is not None
    return best_f


def test_closed_form_certificate_equals_clarabel_where_certified(design, rng):
    k = 40
    a = np.zeros((k, 2, 4))
    ang = design.tendon_angles_rad[None, :] + rng.uniform(-0.05, 0.05, (k, 1))
    a[:, 0, :], a[:, 1, :] = design.tendon_radius_m * np.cos(ang), design.tendon_radius_m * np.sin(ang)
    m = rng.uniform(-0.5, 0.5, (k, 2))
    f, cert = closed_form_tensions(a, m, 25.25, 0.5, 50.0)
    assert cert.sum() > 10
    qp = solve_tension_distribution(a[cert], m[cert], 25.25, 0.5, 50.0)
    assert np.allclose(f[cert], qp, atol=1e-6)


def test_dpp_problem_is_compiled_once(design):
    r1 = wrench_feasibility(design, math.radians(15), 0.3, LoadCase(payload_kg=5.8), FeasibilitySettings(reference_tension_N=2.0))
    assert r1.tension_source is TensionSource.CLARABEL
    before = _tension_qp.cache_info()
    wrench_feasibility(design, math.radians(14), 0.5, LoadCase(payload_kg=5.8), FeasibilitySettings(reference_tension_N=2.0))
    after = _tension_qp.cache_info()
    assert after.misses == before.misses and after.hits > before.hits
    assert _tension_qp(4, 8).problem.is_dpp()


# --------------------------------------------------------------------------------------------------
# Batch vs scalar, closure, bad input
# --------------------------------------------------------------------------------------------------
def test_batch_matches_scalar(design, rng):
    load = LoadCase(payload_kg=3.0, wrench_box=(1, 1, 0, 0.1, 0.1, 0.05))
    th = design.bending_angle_max_rad * rng.uniform(0, 1, 5)
    ph = rng.uniform(0, 2 * np.pi, 5)
    batch = wrench_feasibility_batch(design, th, ph, load)
    for k in range(5):
        one = wrench_feasibility(design, th[k], ph[k], load)
        assert one.feasible == batch.feasible[k]
        assert one.capacity_margin == pytest.approx(batch.capacity_margin[k], abs=1e-12)
        assert np.allclose(one.tensions_N, batch.tensions_N[k], atol=1e-9)
        assert np.allclose(one.bending_coordinates, batch.bending_coordinates[k], atol=1e-14)


def test_wrench_closure_definition():
    """Positive spanning of the generators and a positive-definite backbone block, tested on
    synthetic structures with known answers."""
    def structure(cols):
        a = np.asarray(cols, float).T[None]
        return PoseStructure(np.zeros((1, 4)), a, np.zeros((1, 2)), np.zeros((1, 2, 6)), np.zeros((1, 4, a.shape[2])))

    stiff = np.eye(2)[None]
    assert wrench_closure(structure([[1, 0], [0, 1], [-1, 0], [0, -1]]), stiff)[0]
    assert wrench_closure(structure([[1, 0], [-0.5, 0.8], [-0.5, -0.8]]), stiff)[0]
    assert not wrench_closure(structure([[1, 0], [0, 1], [0.5, 0.5], [1, -0.1]]), stiff)[0]  # half-plane
    assert not wrench_closure(structure([[1, 0], [0, 1], [-1, 0], [0, 0]]), stiff)[0]  # gap of 180 deg
    assert not wrench_closure(structure([[1, 0], [0, 1], [-1, 0], [0, -1]]), -stiff)[0]  # unstable backbone


def test_three_tendon_design_has_closure(design):
    d3 = design.replace(tendon_angles_deg=(0.0, 120.0, 240.0), servo_zero_offsets_deg=(90.0,) * 3, servo_directions=(1,) * 3)
    r = wrench_feasibility(d3, math.radians(10), 1.0, LoadCase(payload_kg=0.5))
    assert r.wrench_closure and len(r.tensions_N) == 3
    res = equilibrium_residual(d3, r.bending_coordinates, r.tensions_N, LoadCase(payload_kg=0.5).nominal_load(d3))
    assert np.max(np.abs(res) / d3.stiffness_diagonal) < 1e-9


@pytest.mark.parametrize(
    "make",
    [
        lambda d: wrench_feasibility(d, 0.1, 0.0, settings=FeasibilitySettings(tension_min_N=60.0)),
        lambda d: wrench_feasibility(d, 0.1, 0.0, settings=FeasibilitySettings(tension_min_N=10.0, tension_max_N=5.0)),
        lambda d: wrench_feasibility(d, 0.1, 0.0, settings=FeasibilitySettings(tension_min_N=-1.0)),
        lambda d: wrench_feasibility(d, 0.1, 0.0, settings=FeasibilitySettings(tension_max_N=float("nan"))),
        lambda d: LoadCase(wrench_box=(1, 1, 1, -0.1, 0, 0)),
        lambda d: LoadCase(wrench_box=(1, 1, float("nan"), 0, 0, 0)),
        lambda d: LoadCase(wrench_box=(1, 1)),
        lambda d: LoadCase(payload_kg=float("nan")),
        lambda d: LoadCase(payload_kg=-1.0),
        lambda d: wrench_feasibility(d, float("nan"), 0.0),
        lambda d: wrench_feasibility(d, 0.1, float("inf")),
        lambda d: wrench_feasibility(d, -0.1, 0.0),
    ],
    ids=["fmin>fmax_design", "fmin>fmax", "fmin<0", "fmax_nan", "negative_box", "nan_box", "short_box",
         "nan_payload", "negative_payload", "nan_theta", "inf_phi", "negative_theta"],  # fmt: skip
)
def test_degenerate_input_raises_input_error(design, make):
    with pytest.raises(InputError) as e:
        make(design)
    assert "allowed" in str(e.value)


def test_zonotope_vertices_match_the_hull_of_all_sign_combinations(rng):
    from cauto_opt.analysis.wrench.certificate import zonotope_vertices

    g = rng.normal(size=(5, 2, 4))
    g[0, :, 1] = 2.0 * g[0, :, 0]  # parallel generators
    v = zonotope_vertices(g)
    for k in range(5):
        pts = np.array([g[k] @ np.array(s) for s in itertools.product((-1, 1), repeat=4)])
        hull = ConvexHull(pts)
        ref = {tuple(np.round(p, 9)) for p in pts[hull.vertices]}
        got = {tuple(np.round(p, 9)) for p in v[k].T}
        assert ref <= got, (k, ref - got)
        assert np.all(hull.equations[:, :2] @ v[k] + hull.equations[:, 2:] <= 1e-9)  # none outside


def test_exact_vertex_model_is_the_worst_single_wrench(design):
    """EXACT = min over vertices of the analysis with that single wrench as the nominal load
    (a second code path: each single wrench gets the full nominal fixed point)."""
    from cauto_opt.analysis.wrench import VertexModel

    box = (2.0, 0.0, 1.0, 0.0, 0.2, 0.1)
    load = LoadCase(payload_kg=3.0, wrench_box=box)
    th, ph = math.radians(12.0), 0.7
    exact = wrench_feasibility(design, th, ph, load, FeasibilitySettings(vertex_model=VertexModel.EXACT))
    lin = wrench_feasibility(design, th, ph, load)
    singles = [
        wrench_feasibility(design, th, ph, LoadCase(payload_kg=3.0, wrench_vertices=(tuple(w),))).capacity_margin
        for w in load.deviations
    ]
    assert exact.capacity_margin == pytest.approx(min(singles), abs=1e-12)
    lp = wrench_feasibility(design, th, ph, load, FeasibilitySettings(vertex_model=VertexModel.EXACT, method=FeasibilityMethod.CLARABEL))
    assert lp.tension_margin_N == pytest.approx(exact.tension_margin_N, abs=1e-5) and lp.feasible == exact.feasible
    # the linearisation error is small for this box (first order in |W_z| / k_t and |P| / k_c)
    assert abs(exact.capacity_margin - lin.capacity_margin) < 0.05 * design.tendon_radius_m * (design.tension_max_N - design.tension_min_N)
    assert abs(exact.capacity_margin - lin.capacity_margin) > 1e-6  # and it is really a different model
