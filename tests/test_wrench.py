"""Wrench closure / feasibility per pose: hand-solvable poses, payload limit, independent methods.

References: closed forms derived by hand from the paper's Eq. 1-2 (endpoint position and rotation)
and the statics by virtual work (paper-notes.md), an independent vertex enumeration of the
available-wrench zonotope (scipy ConvexHull), scipy's HiGHS linear program, finite differences of
the model's numpy ``equilibrium_residual`` solved with scipy ``fsolve`` (structure), and the
inverse statics of :mod:`cauto_opt.analysis.ik` (tension distribution and status).
"""

import dataclasses
import itertools
import math
import warnings

import numpy as np
import pytest
from scipy.optimize import fsolve, linprog
from scipy.spatial import ConvexHull

from cauto_opt.analysis.wrench import (
    FeasibilityMethod,
    FeasibilitySettings,
    FeasibilityStatus,
    LoadCase,
    TensionSource,
    VertexModel,
    wrench_feasibility,
    wrench_feasibility_batch,
)
from cauto_opt.analysis.wrench.certificate import box_qp_tensions, closed_form_tensions, zonotope_certificate
from cauto_opt.analysis.wrench.solver import _tension_qp, solve_tension_distribution
from cauto_opt.analysis.wrench.structure import PoseStructure, pose_structure, wrench_closure
from cauto_opt.errors import InputError
from cauto_opt.model.design import STANDARD_GRAVITY_M_S2
from cauto_opt.model.kinematics import tendon_lengths_from_bending_coordinates
from cauto_opt.model.statics import Load, equilibrium_residual

NO_LOAD = LoadCase(payload_kg=0.0)
REL = 1e-9


#: The approximation, named where a test checks the linearised formulation itself.
LINEARISED = FeasibilitySettings(vertex_model=VertexModel.LINEARISED)

def limits(design):
    return design.tension_min_N, design.tension_max_N


# --------------------------------------------------------------------------------------------------
# Hand-solvable poses
# --------------------------------------------------------------------------------------------------
def test_straight_pose_no_load(design):
    """Straight, unloaded: Z = [-r dF, r dF]^2 around 0, so rho = r (F_max - F_min), t = dF / 2
    (the lengths, ell - 4 F / k_c, stay far inside their limits); the least-squares tensions are F_min."""
    lo, hi = limits(design)
    r = wrench_feasibility(design, 0.0, 0.0, NO_LOAD)
    assert r.feasible and r.wrench_closure and r.status is FeasibilityStatus.FEASIBLE
    assert r.capacity_margin == pytest.approx(design.tendon_radius_m * (hi - lo), rel=REL)
    assert r.tension_margin_N == pytest.approx(0.5 * (hi - lo), rel=REL)
    assert r.tensions_N == pytest.approx([lo] * 4, rel=REL)
    assert r.active == tuple(f"tension_min[{i}]" for i in range(1, 5))
    # Axial row by hand: k_c dl + sum F = 0 (no external force); no torsion.
    assert r.configuration[2] == pytest.approx(-4 * lo / design.axial_stiffness_N_per_m, rel=1e-9)
    assert r.configuration[3] == pytest.approx(0.0, abs=1e-15)
    assert r.tendon_lengths_m == pytest.approx([design.backbone_length_m + r.configuration[2]] * 4, rel=1e-12)


def test_straight_pose_wrench_box(design):
    """At the straight pose d t/d u_x = (ell + dl)/2 e_x and d omega/d u_x = e_y (paper Eq. 1-2 at theta -> 0),
    so the box adds |W_y| + (ell+dl)/2 |P_x| to the u_x demand and |W_x| + (ell+dl)/2 |P_y| to u_y."""
    lo, hi = limits(design)
    box = (3.0, 1.0, 7.0, 0.05, 0.2, 0.3)  # P_z, W_z do not load the bending directions here
    r = wrench_feasibility(design, 0.0, 0.0, LoadCase(payload_kg=0.0, wrench_box=box), LINEARISED)
    lever = 0.5 * (design.backbone_length_m + r.configuration[2])
    demand = max(box[4] + lever * box[0], box[3] + lever * box[1])
    assert r.capacity_margin == pytest.approx(design.tendon_radius_m * (hi - lo) - demand, rel=REL)


@pytest.mark.parametrize("tendon", [0, 1, 2, 3])
@pytest.mark.parametrize("theta_deg", [5.0, 10.0])
def test_pure_bending_toward_a_tendon(design, tendon, theta_deg):
    """Bending toward tendon i without load, mid-range reference: r (F_i - F_opp) = k_b theta, the
    others stay at F_ref; rho = r dF - k_b theta (the demand is normal to one facet pair of the square Z)."""
    lo, hi = limits(design)
    th = math.radians(theta_deg)
    mid = 0.5 * (lo + hi)
    r = wrench_feasibility(design, th, design.tendon_angles_rad[tendon], NO_LOAD, FeasibilitySettings(reference_tension_N=mid))
    kb, rad = design.bending_stiffness_Nm_per_rad, design.tendon_radius_m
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
    assert r.limiting_facet == ("tension_max[1]", "tension_min[3]") and r.active == ()
    assert not r.stroke_limited


def _payload_limit(design, theta, f24):
    """Carried mass at which bending toward tendon 1 needs F_1 = F_min, F_3 = F_max, with F_2 = F_4 = f24.

    Gravity's generalised force along theta, by hand from V = m g z_com with
    z_com = (ell + dl) sin(theta)/theta + h cos(theta) (paper Eq. 1-2):
    Q = m g [h sin(theta) + (ell + dl)(sin(theta) - theta cos(theta)) / theta^2]; the limit is
    Q - k_b theta = r (F_max - F_min). The axial row gives dl = -(sum F + m g sin(theta)/theta) / k_c:
    the side tendons 2 and 4 compress the backbone and so shorten the lever, which is how they help.
    By symmetry the torsion stays zero, and along F_2 = F_4 the bending row is affine in the tensions.
    """
    lo, hi = limits(design)
    g, h = STANDARD_GRAVITY_M_S2, design.carried_com_m[2]
    kb, rad, ell, kc = design.bending_stiffness_Nm_per_rad, design.tendon_radius_m, design.backbone_length_m, design.axial_stiffness_N_per_m
    mass = 1.0
    for _ in range(50):
        dl = -(lo + hi + 2 * f24 + mass * g * math.sin(theta) / theta) / kc
        lever = h * math.sin(theta) + (ell + dl) * (math.sin(theta) - theta * math.cos(theta)) / theta**2
        mass = (kb * theta + rad * (hi - lo)) / (g * lever)
    # dQ/dm, including the compression of the backbone by the weight (dl depends on m)
    d_lever_dm = (math.sin(theta) - theta * math.cos(theta)) / theta**2 * (-g * math.sin(theta) / theta / kc)
    return mass, g * lever + mass * g * d_lever_dm


def test_payload_just_below_and_above_the_limit(design):
    """With a long stroke (l_min = 110 mm, so the length limits cannot bind: every tension in the box
    keeps the lengths inside) the limit is the hand formula with the side tendons at F_max (they raise it)."""
    design = design.replace(tendon_length_min_m=0.110, spool_radius_m=0.020)
    th = math.radians(8.0)
    lo, hi = limits(design)
    m_star, dq_dm = _payload_limit(design, th, hi)
    assert m_star > _payload_limit(design, th, lo)[0]  # compressing helps
    assert 3.0 < m_star < 20.0  # sanity: a few kg for the assumed preset
    eps = 1e-3
    below = wrench_feasibility(design, th, 0.0, LoadCase(payload_kg=m_star * (1 - eps)))
    above = wrench_feasibility(design, th, 0.0, LoadCase(payload_kg=m_star * (1 + eps)))
    assert below.feasible and not above.feasible, (m_star, below.capacity_margin, above.capacity_margin)
    assert not above.stroke_limited
    # near the limit rho = (m* - m) dQ/dm to first order
    assert below.capacity_margin == pytest.approx(eps * m_star * dq_dm, rel=1e-3)
    assert above.capacity_margin == pytest.approx(-eps * m_star * dq_dm, rel=1e-3)
    # the facet through F_1 = F_min, F_3 = F_max and one side tendon at F_max (the two are symmetric: a tie)
    assert below.limiting_facet in (("tension_min[1]", "tension_max[2]", "tension_max[3]"), ("tension_min[1]", "tension_max[3]", "tension_max[4]"))


def _stroke_limit_angle(design):
    """Bending angle toward tendon 1 (no load) at which the least-compressing tensions put l_1 at l_min.

    By hand: r (F_1 - F_3) = k_b theta with F_3 = F_2 = F_4 = F_min (least sum of tensions, so the
    least compression dl = -sum F / k_c), l_1 = ell + dl - theta r (project convention, phi = alpha_1,
    no torsion by symmetry) = l_min, linear in theta.
    """
    lo = design.tension_min_N
    kb, r, ell, kc = design.bending_stiffness_Nm_per_rad, design.tendon_radius_m, design.backbone_length_m, design.axial_stiffness_N_per_m
    return (ell - design.tendon_length_min_m - 4 * lo / kc) / (r + kb / (r * kc))


def test_stroke_limit_by_hand(design):
    """Review finding: the tendon stroke must be checked at the equilibrium elongation."""
    th = _stroke_limit_angle(design)
    inside = wrench_feasibility(design, th * (1 - 1e-4), 0.0, NO_LOAD)
    outside = wrench_feasibility(design, th * (1 + 1e-4), 0.0, NO_LOAD)
    info = (math.degrees(th), inside, outside)
    assert inside.feasible and not outside.feasible, info
    assert outside.stroke_limited and outside.status is FeasibilityStatus.INFEASIBLE, info
    assert outside.capacity_margin > 0  # the tension limits alone would hold it
    assert inside.tendon_lengths_m[0] == pytest.approx(design.tendon_length_min_m, abs=2e-6), info
    # the default load (0.8 kg) at 15 deg toward tendon 1 (the finding's example) is stroke limited
    r = wrench_feasibility(design, math.radians(15.0), 0.0)
    assert not r.feasible and r.stroke_limited, r


def test_outside_the_bending_limit_is_an_answer(design):
    beyond = wrench_feasibility(design, math.radians(100.0), 0.0)
    assert beyond.status is FeasibilityStatus.OUTSIDE_WORKSPACE and not beyond.feasible, beyond
    r = wrench_feasibility_batch(design, np.array([design.bending_angle_max_rad, design.bending_angle_max_rad * 1.001]), 0.0, NO_LOAD)
    assert list(r.in_workspace) == [True, False] and not r.feasible[1]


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


def highs_margin(a, m_req, lo, hi, rows=None, low=None, high=None):
    """Combined tension margin by scipy HiGHS: max t s.t. A F_v = m_v, lo + t <= F_v <= hi - t and,
    with length rows R (n, n), low + t <= R F_v <= high - t for every vertex v."""
    n, v = a.shape[1], m_req.shape[1]
    nv = n * v
    c = np.zeros(nv + 1)
    c[-1] = -1.0
    a_eq = np.zeros((2 * v, nv + 1))
    for j in range(v):
        a_eq[2 * j : 2 * j + 2, j * n : (j + 1) * n] = a
    b_eq = m_req.T.reshape(-1)
    eye = np.eye(nv)
    a_ub = [np.hstack([-eye, np.ones((nv, 1))]), np.hstack([eye, np.ones((nv, 1))])]
    b_ub = [np.full(nv, -lo), np.full(nv, hi)]
    if rows is not None:
        big = np.kron(np.eye(v), rows)
        a_ub += [np.hstack([-big, np.ones((nv, 1))]), np.hstack([big, np.ones((nv, 1))])]
        b_ub += [-np.tile(low, v), np.tile(high, v)]
    res = linprog(c, A_ub=np.vstack(a_ub), b_ub=np.concatenate(b_ub), A_eq=a_eq, b_eq=b_eq, bounds=[(None, None)] * (nv + 1), method="highs")
    assert res.status == 0, res.message
    return float(res.x[-1])


def test_verdicts_and_margins_agree_with_independent_methods(design, rng):
    """Second methods on the *same* linearised statics: the structure matrix A, the required forces
    m_req and the length rows are taken from the code under test (their own independent check is
    :func:`test_structure_matches_finite_differences_of_the_model`); what is checked independently
    here is the geometry of the certificate (hull vertex enumeration) and the LPs (HiGHS)."""
    n_poses = 12
    checked = 0
    verdicts, stroke = set(), 0
    for load, settings in random_cases(design, rng, 6):
        th = design.bending_angle_max_rad * np.sqrt(rng.uniform(0, 1, n_poses))
        ph = rng.uniform(0, 2 * np.pi, n_poses)
        settings = dataclasses.replace(settings, vertex_model=VertexModel.LINEARISED)
        r = wrench_feasibility_batch(design, th, ph, load, settings)
        rc = wrench_feasibility_batch(design, th, ph, load, dataclasses.replace(settings, method=FeasibilityMethod.CLARABEL))
        lo, hi = r.tension_limits_N
        s, lr = r.structure, r.length_rows
        for k in range(n_poses):
            a = s.structure_matrix[k]
            m_req = s.required_nominal[k][:, None] + r.deviations[k]
            rho_ref = hull_margin(a, m_req, lo, hi)
            t_ref = highs_margin(a, m_req, lo, hi, lr.rows[k], lr.low[k], lr.high[k])
            info = (load, settings, th[k], ph[k], r.capacity_margin[k], rho_ref, r.tension_margin_N[k], t_ref, rc.tension_margin_N[k])
            assert r.capacity_margin[k] == pytest.approx(rho_ref, abs=1e-9), info
            if r.tension_margin_exact[k]:
                assert r.tension_margin_N[k] == pytest.approx(t_ref, abs=1e-6), info
            elif r.feasible[k]:
                assert -1e-9 <= r.tension_margin_N[k] <= t_ref + 1e-6, info  # certified lower bound
            else:
                assert r.tension_margin_N[k] < 0, info
            assert rc.tension_margin_N[k] == pytest.approx(t_ref, abs=1e-5), info
            if abs(t_ref) > 1e-6:  # boundary ties within solver tolerance are not verdicts
                assert r.feasible[k] == (t_ref >= 0) == rc.feasible[k], info
                verdicts.add(bool(r.feasible[k]))
                stroke += bool(r.stroke_limited[k])
                checked += 1
    assert checked >= 60
    assert verdicts == {True, False}, "the random cases must exercise both verdicts"
    assert stroke >= 3, "the random cases must exercise the stroke limits"


def _deflections(design, bending, tensions, load):
    """(dl, dphi) from rows 3-4 of the model's numpy residual by scipy fsolve (independent of the Newton)."""
    def rows(q):
        return equilibrium_residual(design, np.concatenate([bending, q]), tensions, load)[2:] / design.stiffness_diagonal[2:]

    with warnings.catch_warnings():  # "not making good progress" once the residual is at round-off
        warnings.simplefilter("ignore", RuntimeWarning)
        q = fsolve(rows, np.zeros(2), xtol=1e-12)
    assert np.max(np.abs(rows(q))) < 1e-13, (bending, tensions, rows(q))
    return q


def test_structure_matches_finite_differences_of_the_model(design, rng):
    """A, m_0, B, S_F from central differences of ``equilibrium_residual`` (numpy) with the
    deflections re-solved by fsolve, at zero tension as the linearisation point (so m_0 is the
    bending residual at zero tension itself) and at random tensions."""
    h_f, h_w = 1e-3, 1e-4
    for trial in range(4):
        th, ph = design.bending_angle_max_rad * rng.uniform(0.1, 1.0), rng.uniform(0, 2 * np.pi)
        bending = np.array([th * math.cos(ph), th * math.sin(ph)])
        load = LoadCase(payload_kg=float(rng.uniform(0, 4))).nominal_load(design)
        f0 = np.zeros(4) if trial == 0 else rng.uniform(0.5, 40.0, 4)
        q0 = _deflections(design, bending, f0, load)
        s = pose_structure(design, np.concatenate([bending, q0])[None], f0[None], load)

        def bend_rows(f, ld=load, bend=bending):
            q = _deflections(design, bend, f, ld)
            return equilibrium_residual(design, np.concatenate([bend, q]), f, ld)[:2], q

        a_fd = np.zeros((2, 4))
        s_fd = np.zeros((4, 4))
        for j in range(4):
            e = np.zeros(4)
            e[j] = h_f
            (rp, qp), (rm, qm) = bend_rows(f0 + e), bend_rows(f0 - e)
            a_fd[:, j] = -(rp - rm) / (2 * h_f)  # residual = m - A F
            lp = tendon_lengths_from_bending_coordinates(design, np.concatenate([bending, qp]))
            lm = tendon_lengths_from_bending_coordinates(design, np.concatenate([bending, qm]))
            s_fd[:, j] = (lp - lm) / (2 * h_f)
        r0, _ = bend_rows(f0)
        m_fd = r0 + a_fd @ f0
        b_fd = np.zeros((2, 6))
        for j in range(6):
            w = np.zeros(6)
            w[j] = h_w
            lp_ = Load(load.mass_kg, load.com_m, load.gravity_m_s2, tuple(w))
            lm_ = Load(load.mass_kg, load.com_m, load.gravity_m_s2, tuple(-w))
            b_fd[:, j] = (bend_rows(f0, lp_)[0] - bend_rows(f0, lm_)[0]) / (2 * h_w)
        info = (trial, th, ph, f0)
        scale_a = np.max(np.abs(a_fd))
        assert np.allclose(s.structure_matrix[0], a_fd, atol=1e-7 * scale_a), (info, s.structure_matrix[0], a_fd)
        assert np.allclose(s.required_nominal[0], m_fd, atol=1e-8), (info, s.required_nominal[0], m_fd)
        assert np.allclose(s.load_map[0], b_fd, atol=1e-7), (info, s.load_map[0], b_fd)
        assert np.allclose(s.length_sensitivity[0], s_fd, atol=1e-11), (info, s.length_sensitivity[0], s_fd)
        # and the margin computed from the independent A, m_req agrees with ours at this structure
        ours = zonotope_certificate(s.structure_matrix, s.required_nominal, np.zeros((1, 2, 1)), 0.5, 50.0).capacity_margin[0]
        assert ours == pytest.approx(hull_margin(a_fd, m_fd[:, None], 0.5, 50.0), abs=1e-6), info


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
    held = np.flatnonzero(np.all(np.isfinite(r.tensions_N), axis=1))
    assert held.size >= 7, r.tensions_N
    for k in held:
        res = equilibrium_residual(design, r.bending_coordinates[k], r.tensions_N[k], load.nominal_load(design))
        assert np.max(np.abs(res) / scale) < 1e-9, (th[k], ph[k], res)
        assert r.bending_coordinates[k, 0] == pytest.approx(th[k] * math.cos(ph[k]), abs=1e-15)
        lengths = tendon_lengths_from_bending_coordinates(design, r.bending_coordinates[k])
        assert np.allclose(r.tendon_lengths_m[k], lengths, atol=1e-12), (th[k], ph[k])


def test_tension_distribution_matches_an_independent_qp(design, rng):
    """Semismooth Newton / Clarabel vs exact active-set enumeration (tension and length rows)."""
    load = LoadCase(payload_kg=5.5)
    th = design.bending_angle_max_rad * rng.uniform(0.5, 1, 24)
    ph = rng.uniform(0, 2 * np.pi, 24)
    mid = 0.5 * (design.tension_min_N + design.tension_max_N)
    settings = FeasibilitySettings(reference_tension_N=mid)  # high reference: the length rows become active
    r = wrench_feasibility_batch(design, th, ph, load, settings)
    sources = set(r.tension_source)
    assert TensionSource.EXACT_QP in sources and TensionSource.CLOSED_FORM in sources, sources
    assert np.any(r.length_active != 0) and np.any(r.tension_active != 0)
    lo, hi = r.tension_limits_N
    lr = r.length_rows  # no wrench box: the nominal rows
    for k in np.flatnonzero(r.tension_source != TensionSource.NONE):
        a, m = r.structure.structure_matrix[k], r.structure.required_nominal[k]
        ref = active_set_qp(a, m, mid, lo, hi, lr.rows[k], lr.low[k], lr.high[k])
        assert np.allclose(r.tensions_N[k], ref, atol=1e-6), (th[k], ph[k], r.tensions_N[k], ref)


def active_set_qp(a, m, f_ref, lo, hi, rows=None, low=None, high=None):
    """min ||F - f_ref||^2 s.t. A F = m, lo <= F <= hi, low <= rows F <= high, by enumerating every
    set of at most n - 2 active inequalities (the optimum of this strictly convex QP has one)."""
    n = a.shape[1]
    g = [np.eye(n), -np.eye(n)]
    h = [np.full(n, hi), np.full(n, -lo)]
    if rows is not None:
        g += [rows, -rows]
        h += [high, -low]
    g, h = np.vstack(g), np.concatenate(h)
    best, best_f = np.inf, None
    for size in range(n - 1):
        for act in itertools.combinations(range(g.shape[0]), size):
            eq = np.vstack([a] + [g[list(act)]]) if act else a
            rhs = np.concatenate([m, h[list(act)]])
            kkt = np.block([[np.eye(n), eq.T], [eq, np.zeros((eq.shape[0], eq.shape[0]))]])
            try:
                sol = np.linalg.solve(kkt, np.concatenate([np.full(n, f_ref), rhs]))
            except np.linalg.LinAlgError:
                continue
            f = sol[:n]
            if np.max(np.abs(eq @ f - rhs)) > 1e-9 or np.any(g @ f > h + 1e-9):
                continue
            obj = float(np.sum((f - f_ref) ** 2))
            if obj < best:
                best, best_f = obj, f
    assert best_f is not None
    return best_f


@pytest.mark.parametrize("payload_kg", [0.0, 0.8, 3.0])
def test_tensions_and_status_equal_the_inverse_statics(design, payload_kg):
    """Default objective (minimum sum of squares), no wrench box: the tensions are the IK's
    (cauto_opt.analysis.ik, an NLP in b and F solved by SQP) and so is the verdict."""
    from cauto_opt.analysis.ik import BendingTarget, IKStatus, inverse_statics

    load = LoadCase(payload_kg=payload_kg)
    poses = [(0.0, 0.0), (5.0, 0.3), (10.0, 1.0), (12.0, 2.5), (13.0, 4.0), (14.9, 0.0), (14.0, math.pi / 4), (15.0, 0.0)]
    statuses = set()
    for th_deg, ph in poses:
        ours = wrench_feasibility(design, math.radians(th_deg), ph, load)
        ik = inverse_statics(design, BendingTarget(math.radians(th_deg), ph), load.nominal_load(design))
        info = (payload_kg, th_deg, ph, ours, ik.status, ik.tensions_N, ik.binding)
        assert ours.feasible == (ik.status is IKStatus.OK), info
        statuses.add(ours.feasible)
        if ours.feasible:
            assert np.allclose(ours.tensions_N, ik.tensions_N, atol=1e-6), info
            assert np.allclose(ours.bending_coordinates, ik.bending_coordinates, atol=1e-9), info
            assert set(ours.active) == set(ik.active), info
    assert statuses == {True, False}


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
    # the semismooth Newton solver is exact everywhere the load is holdable, bounds active or not
    for ref in (0.0, 25.25):
        f_ssn, conv = box_qp_tensions(a, m, ref, 0.5, 50.0)
        assert conv.all()
        for k in range(0, 40, 4):
            assert np.allclose(f_ssn[k], active_set_qp(a[k], m[k], ref, 0.5, 50.0), atol=1e-9), (ref, k, m[k])


def test_stroke_limited_fixed_point_converges_to_solver_accuracy(design):
    """Where a length limit binds the tensions come from Clarabel, accurate to ~1e-9..1e-7 N, so the
    old 1e-10 N stopping rule never fired there: those poses ran all FIXED_POINT_MAX_ITER passes and
    were reported not converged. They now stop at the solver's accuracy, and the tensions still
    equal the exact active-set QP (independent method) at their linearisation."""
    from cauto_opt.analysis.workspace import theta_max_per_direction

    # The bench study's design with the shortest tendon stroke (cauto_opt/bench/bench_study.py).
    # Its geometric border (dl = 0) is set by tendon_length_max on the outer tendon; beyond it the
    # backbone's compression under the tensions can bring that tendon back inside, and where the
    # minimum-norm tensions do not compress it enough the length row binds (Clarabel). With the stiff
    # preset backbone the holding tensions already compress by ~0.5 mm, so that band lies up to
    # ~14 % beyond the border (the inner tendon's l_min caps it): scan it finely.
    d = design.replace(bending_angle_max_deg=30.0, tendon_radius_m=0.0247, tendon_length_max_m=0.136)
    phi = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    geo = np.asarray(theta_max_per_direction(d, phi))
    factors = np.linspace(1.0, 1.15, 16)
    th, ph = np.outer(factors, geo).ravel(), np.tile(phi, factors.size)
    r = wrench_feasibility_batch(d, th, ph)
    clarabel = np.flatnonzero(r.tension_source == TensionSource.EXACT_QP)
    assert clarabel.size >= 20, clarabel.size
    bad = clarabel[~r.fixed_point_converged[clarabel]]
    assert bad.size == 0, [(math.degrees(th[k]), math.degrees(ph[k])) for k in bad]
    lo, hi, f_ref = FeasibilitySettings().limits(d)
    lr = r.length_rows  # no wrench set: the nominal rows
    for k in clarabel[::7]:
        a, m = r.structure.structure_matrix[k], r.structure.required_nominal[k]
        ref = active_set_qp(a, m, f_ref, lo, hi, lr.rows[k], lr.low[k], lr.high[k])
        assert np.allclose(r.tensions_N[k], ref, atol=1e-6), (th[k], ph[k], r.tensions_N[k], ref)


def test_box_qp_with_unholdable_poses_in_the_batch(design, rng):
    """Poses whose load is outside the available set make the line search backtrack many times
    (all halvings are tried at once); they must stay within the bounds and be reported not
    converged, and the holdable poses of the same batch still equal the active-set QP."""
    k = 30
    a = np.zeros((k, 2, 4))
    ang = design.tendon_angles_rad[None, :] + rng.uniform(-0.05, 0.05, (k, 1))
    a[:, 0, :], a[:, 1, :] = design.tendon_radius_m * np.cos(ang), design.tendon_radius_m * np.sin(ang)
    m = rng.uniform(-0.5, 0.5, (k, 2))
    m[::3] *= 40.0  # far outside the zonotope of [0.5, 50] N
    lo, hi = 0.5, 50.0
    holdable = zonotope_certificate(a, m, np.zeros((k, 2, 1)), lo, hi).capacity_margin >= 0.0
    assert 0 < holdable.sum() < k, holdable
    f, conv = box_qp_tensions(a, m, 0.0, lo, hi)
    assert np.all((f >= lo) & (f <= hi)), f
    assert not np.any(conv[~holdable]), np.flatnonzero(conv & ~holdable)
    assert np.all(conv[holdable]), np.flatnonzero(~conv & holdable)
    for i in np.flatnonzero(holdable):
        assert np.allclose(f[i], active_set_qp(a[i], m[i], 0.0, lo, hi), atol=1e-9), (i, m[i])


def test_dpp_problem_is_compiled_once(design):
    # At 14 deg toward tendon 1 the minimum-norm tensions (~12 N on tendon 1) leave it at
    # ell - r theta - (F + m g) / k_c = 129 - 8.31 - 0.39 = 120.3 mm (l_min 120 mm); mid-range
    # tensions (~100 N in all, 2 mm of compression) would overshorten it, so the length row binds.
    mid = FeasibilitySettings(reference_tension_N=25.0)
    r1 = wrench_feasibility(design, math.radians(14.0), 0.0, settings=mid)
    assert r1.tension_source is TensionSource.EXACT_QP and "tendon_length_min[1]" in r1.active, r1
    # the conic reference path (more than exact_lp.MAX_TENDONS tendons, or as a fallback) compiles once
    from cauto_opt.analysis.wrench.solver import solve_tension_distribution

    a = np.array([[[0.0, 0.03, 0.0, -0.03], [0.03, 0.0, -0.03, 0.0]]])
    solve_tension_distribution(a, np.array([[0.1, 0.2]]), 25.0, 0.5, 50.0)
    before = _tension_qp.cache_info()
    solve_tension_distribution(a, np.array([[0.2, 0.1]]), 25.0, 0.5, 50.0)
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
        n = a.shape[2]
        return PoseStructure(coordinates=np.zeros((1, 4)), bending_coordinates=np.zeros((1, 4)), structure_matrix=a,
                             required_nominal=np.zeros((1, 2)), load_map=np.zeros((1, 2, 6)), full_structure=np.zeros((1, 4, n)),
                             linearisation_tensions=np.zeros((1, n)), tendon_lengths=np.zeros((1, n)),
                             length_sensitivity=np.zeros((1, n, n)), length_load_map=np.zeros((1, n, 6)),
                             passive_stiffness=np.eye(2)[None])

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
        lambda d: wrench_feasibility(d, math.pi, 0.0),
        lambda d: wrench_feasibility(d, 0.1, 0.0, settings=FeasibilitySettings(reference_tension_N=-1.0)),
    ],
    ids=["fmin>fmax_design", "fmin>fmax", "fmin<0", "fmax_nan", "negative_box", "nan_box", "short_box",
         "nan_payload", "negative_payload", "nan_theta", "inf_phi", "negative_theta", "theta_pi", "negative_reference"],  # fmt: skip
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
    lin = wrench_feasibility(design, th, ph, load, LINEARISED)
    singles = [
        wrench_feasibility(design, th, ph, LoadCase(payload_kg=3.0, wrench_vertices=(tuple(w),))).capacity_margin
        for w in load.deviations
    ]
    assert exact.capacity_margin == pytest.approx(min(singles), abs=1e-12)
    lp = wrench_feasibility(design, th, ph, load, FeasibilitySettings(vertex_model=VertexModel.EXACT, method=FeasibilityMethod.CLARABEL))
    assert lp.feasible == exact.feasible and exact.tension_margin_exact
    assert lp.tension_margin_N == pytest.approx(exact.tension_margin_N, abs=1e-5)
    assert abs(exact.capacity_margin - lin.capacity_margin) > 1e-6  # and it is really a different model
    del lin


def test_linearised_vertex_model_capacity_margin_error(design):
    """README (Approximation): the linearised capacity margin is off by at most 0.006 N m on the map
    grid; here, for 0.8 kg and the box (2, 2, 2 N, 0.2, 0.2, 0.1 N m), within 3 % of the
    straight-pose margin r (F_max - F_min) of the EXACT vertex model over 40 seeded poses."""
    from cauto_opt.analysis.wrench import VertexModel

    rng = np.random.default_rng(3)
    th = design.bending_angle_max_rad * np.sqrt(rng.uniform(0, 1, 40))
    ph = rng.uniform(0, 2 * np.pi, 40)
    load = LoadCase(payload_kg=0.8, wrench_box=(2.0, 2.0, 2.0, 0.2, 0.2, 0.1))
    lin = wrench_feasibility_batch(design, th, ph, load, LINEARISED)
    exact = wrench_feasibility_batch(design, th, ph, load, FeasibilitySettings(vertex_model=VertexModel.EXACT))
    straight = design.tendon_radius_m * (design.tension_max_N - design.tension_min_N)
    err = np.abs(lin.capacity_margin - exact.capacity_margin) / straight
    assert np.max(err) < 0.03, (np.max(err), th[np.argmax(err)], ph[np.argmax(err)])


def test_approximate_tension_margin_error_as_documented(design):
    """README (Approximation): on the map grid the linearised tension margin is within
    [-1.6, +0.05] N of the exact one (measured over 5,580 poses x 3 load cases: -1.522 to +0.035 N),
    so a verdict it flips is always "infeasible where exact is feasible". Checked here on 400 seeded
    poses of the outer band (where the errors are) for the largest measured case."""
    from cauto_opt.analysis.wrench import VertexModel

    rng = np.random.default_rng(23)
    th = rng.uniform(0.5, 1.0, 400) * design.bending_angle_max_rad
    ph = rng.uniform(0.0, 2.0 * np.pi, 400)
    load = LoadCase(payload_kg=0.0, wrench_box=(5.0, 5.0, 5.0, 0.3, 0.3, 0.1))
    lin = wrench_feasibility_batch(design, th, ph, load, LINEARISED)
    exact = wrench_feasibility_batch(design, th, ph, load, FeasibilitySettings(vertex_model=VertexModel.EXACT))
    dt = lin.tension_margin_N - exact.tension_margin_N
    fin = np.isfinite(dt)
    worst = int(np.argmax(np.where(fin, np.abs(dt), -1.0)))
    print(f"seed 23, 400 poses: error {np.min(dt[fin]):.4f} .. {np.max(dt[fin]):.4f} N, worst at theta {th[worst]:.6f} rad, phi {ph[worst]:.6f} rad")
    assert np.all(dt[fin] >= -1.6) and np.all(dt[fin] <= 0.05)
    assert not np.any(lin.feasible & ~exact.feasible)  # never optimistic in verdict


# --------------------------------------------------------------------------------------------------
# Either backbone model
# --------------------------------------------------------------------------------------------------
VERTEBRAE = {"backbone_model": "vertebrae", "vertebra_count": 8}


def test_vertebra_verdicts_hold_at_an_independent_equilibrium(preset):
    """Vertebra chain (N = 8, the preset's disks with weight, 0.8 kg carried): the reported tensions,
    fed to the generic forward statics (Newton on all 32 coordinates from the straight pose, an
    independent solver), give back the pose asked for, the reported shape and tendon lengths;
    and a feasible verdict's tensions are within the limits with the lengths in the stroke."""
    from cauto_opt.model.statics import forward_statics

    d = preset.replace(**VERTEBRAE)
    th = np.radians([3.0, 8.0, 12.0, 14.0, 14.0])
    ph = np.radians([20.0, 100.0, 225.0, 0.0, 45.0])
    r = wrench_feasibility_batch(d, th, ph)
    assert r.coordinates.shape == (5, 32) and np.all(r.fixed_point_converged)
    for k in np.flatnonzero(r.feasible):
        fs = forward_statics(d, r.tensions_N[k], LoadCase().nominal_load(d))
        assert fs.converged and fs.stable
        assert np.allclose(fs.bending_coordinates[:2], [th[k] * math.cos(ph[k]), th[k] * math.sin(ph[k])], atol=1e-9), k
        assert np.allclose(fs.coordinates, r.coordinates[k], atol=1e-9), k
        assert np.allclose(fs.tendon_lengths, r.tendon_lengths_m[k], atol=1e-10), k
        assert np.all(r.tensions_N[k] >= d.tension_min_N - 1e-9) and np.all(r.tensions_N[k] <= d.tension_max_N + 1e-9)
        assert np.all(fs.tendon_lengths >= d.tendon_length_min_m - 1e-12)
    assert r.feasible[:3].all()  # well inside the stroke


@pytest.mark.parametrize("model", ["constant_curvature", "vertebrae"])
def test_either_model_matches_the_inverse_statics(preset, model):
    """Wrench feasibility's minimum-norm tensions equal the IK's inverse statics for either model."""
    from cauto_opt.analysis.ik import BendingTarget, inverse_statics

    d = preset.replace(backbone_model=model, vertebra_count=8)
    r = wrench_feasibility(d, math.radians(10.0), math.radians(30.0))
    ik = inverse_statics(d, BendingTarget(math.radians(10.0), math.radians(30.0)), LoadCase().nominal_load(d))
    assert np.allclose(r.tensions_N, ik.tensions_N, atol=1e-6), (r.tensions_N, ik.tensions_N)


def test_models_agree_under_tendon_dominated_loads(design):
    """No carried mass and a small wrench box: the load is (nearly) pure tendon moments, under which
    the chain bends uniformly like the arc (O(1/N^2) under tendon loads alone, 0.09 mm at N = 8), so the verdicts
    agree and the capacity margins (A's columns, r-scaled) agree within 2.5 % up to 16 deg (the
    chain's chords and levers differ from the arc's at O(theta^2); 1.5 % at 13 deg)."""
    load = LoadCase(payload_kg=0.0, wrench_box=(0.2, 0.2, 0.2, 0.01, 0.01, 0.005))
    th = np.radians([0.0, 4.0, 8.0, 11.0, 13.0, 16.0])
    ph = np.radians([0.0, 30.0, 75.0, 190.0, 300.0, 45.0])
    cc = wrench_feasibility_batch(design, th, ph, load)
    vt = wrench_feasibility_batch(design.replace(**VERTEBRAE), th, ph, load)
    assert np.array_equal(cc.status, vt.status), (cc.status, vt.status)
    assert np.allclose(vt.capacity_margin, cc.capacity_margin, rtol=0.025), (cc.capacity_margin, vt.capacity_margin)
    assert np.allclose(vt.tensions_N[:-1], cc.tensions_N[:-1], rtol=0.05, atol=0.05)
