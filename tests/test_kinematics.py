"""Kinematics: paper figures, an independent vertebra-chord model, smoothness through theta = 0,
Jacobians vs finite differences, inverse round trips, batch vs scalar."""

import numpy as np
import pytest

from cauto_opt.model import arc
from cauto_opt.model import kinematics as km
from cauto_opt.model.backend import CASADI, NUMPY
from cauto_opt.model.kinematics import (
    bending_coordinates_from_configuration,
    configuration_from_tendon_lengths,
    pose_jacobian,
    position_from_configuration,
    tendon_length_jacobian,
    tendon_lengths_from_bending_coordinates,
    tendon_lengths_from_configuration,
    transform_from_bending_coordinates,
    transform_from_configuration,
)

DEG = np.pi / 180


def rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c.real]])


def paper_pose(ell, theta, phi, dl, dphi):
    """Paper Eq. 1-2 written directly (divides by theta; theta != 0): independent of the model code."""
    L = ell + dl
    t = L / theta * np.array([np.cos(phi) * (1 - np.cos(theta)), np.sin(phi) * (1 - np.cos(theta)), np.sin(theta)])
    return rz(phi) @ ry(theta) @ rz(dphi - phi), t


def test_reference_figures(design):
    # paper-notes.md "Reference figures": straight 129.00 mm, range [120.10, 137.90] mm, endpoint at 15 deg
    q = np.array([[0, 0, 0, 0], [15 * DEG, 0, 0, 0]])
    l = tendon_lengths_from_configuration(design, q) * 1e3
    np.testing.assert_allclose(l[0], 129.0, atol=1e-12)
    np.testing.assert_allclose([l[1].min(), l[1].max()], [120.10, 137.90], atol=5e-3)
    p = position_from_configuration(design, q[1]) * 1e3
    np.testing.assert_allclose([np.hypot(p[0], p[1]), p[2]], [16.79, 127.53], atol=5e-3)


def test_pose_matches_paper_eq1_eq2(design, rng):
    for _ in range(200):
        th, ph, dl, dp = rng.uniform(0.01, 1.5), rng.uniform(0, 2 * np.pi), rng.uniform(-0.01, 0.01), rng.uniform(-0.5, 0.5)
        r, t = paper_pose(design.backbone_length_m, th, ph, dl, dp)
        T = transform_from_configuration(design, [th, ph, dl, dp])
        np.testing.assert_allclose(T[:3, :3], r, atol=1e-13, err_msg=f"q={th, ph, dl, dp}")
        np.testing.assert_allclose(T[:3, 3], t, atol=1e-13, err_msg=f"q={th, ph, dl, dp}")


def test_convention_pulling_tendon_bends_toward_it(design):
    # pulling tendon i alone bends toward phi = alpha_i: tendon i is the shortest there
    for i, alpha in enumerate(design.tendon_angles_rad):
        l = tendon_lengths_from_configuration(design, [10 * DEG, alpha, 0, 0])
        assert np.argmin(l) == i


def vertebra_chord_lengths(design, q, n_disks):
    """Tendon holes on n_disks + 1 disks along the arc; tendon length = sum of straight chords.

    Disk k sits at arc fraction s = k / n with frame Rz(phi) Ry(s theta) Rz(-phi) Rz(s dphi) (torsion
    distributed uniformly) at the Eq. 1 position of bending angle s theta.
    """
    th, ph, dl, dp = q
    L = design.backbone_length_m + dl
    holes = []
    for k in range(n_disks + 1):
        s = k / n_disks
        a = s * th
        if a == 0:
            p = np.array([0.0, 0.0, 0.0])
        else:
            p = s * L / a * np.array([np.cos(ph) * (1 - np.cos(a)), np.sin(ph) * (1 - np.cos(a)), np.sin(a)])
        R = rz(ph) @ ry(a) @ rz(-ph) @ rz(s * dp)
        local = design.tendon_radius_m * np.stack(
            [np.cos(design.tendon_angles_rad), np.sin(design.tendon_angles_rad), 0 * design.tendon_angles_rad], -1
        )
        holes.append(p + local @ R.T)
    holes = np.array(holes)  # (n+1, n_tendons, 3)
    return np.sum(np.linalg.norm(np.diff(holes, axis=0), axis=-1), axis=0)


@pytest.mark.parametrize("q", [(15 * DEG, 0.3, 0.0, 0.0), (10 * DEG, 4.0, -0.002, 0.0), (40 * DEG, 2.0, 0.001, 0.0)])
def test_vertebra_chords_converge_to_model(design, q):
    model = tendon_lengths_from_configuration(design, q)
    errs = [np.max(np.abs(vertebra_chord_lengths(design, q, n) - model)) for n in (4, 8, 16, 64, 256)]
    print(q, errs)
    assert errs[-1] < 1e-7
    # chords of a circle: error ~ 1/n^2 (ratio ~4 per doubling)
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.05)
    assert all(a > b for a, b in zip(errs, errs[1:], strict=False))


def test_vertebra_chords_with_torsion_match_half_twist(design):
    # With torsion distributed uniformly over the vertebrae, tendon i crosses disk s at alpha_i + s dphi,
    # so its mean angular position is alpha_i + dphi/2; Eq. 4 (required convention) rotates the whole
    # pattern by dphi. The chord model therefore equals the model at dphi/2 up to the neglected helical
    # lengthening (r dphi)^2/(2 ell) and the averaging factor theta r dphi^2/24 (second order in dphi).
    th, ph, dphi = 10 * DEG, 1.0, 3 * DEG
    chords = vertebra_chord_lengths(design, (th, ph, 0.0, dphi), 512)
    half = tendon_lengths_from_configuration(design, (th, ph, 0.0, dphi / 2))
    full = tendon_lengths_from_configuration(design, (th, ph, 0.0, dphi))
    r = design.tendon_radius_m
    bound = (r * dphi) ** 2 / (2 * half) + th * r * dphi**2 / 24 + 1e-8  # helix over each tendon's length
    assert np.all(np.abs(chords - half) < bound), (chords - half, bound)
    # the full-twist convention differs at first order in dphi (documented in README, Conventions)
    assert np.max(np.abs(chords - full)) > 10 * np.max(bound)


def test_series_branch_matches_exact_at_threshold():
    s0 = arc._SERIES_THETA_SQ
    for s in (s0 * (1 - 1e-12), s0 * (1 + 1e-12)):
        a, b = arc.bending_functions(np.array(s))
        th = np.sqrt(s)
        assert a == pytest.approx(np.sin(th) / th, rel=1e-15, abs=1e-16)
        assert b == pytest.approx((1 - np.cos(th)) / th**2, rel=1e-12)


def test_smooth_through_zero(design):
    # values and Jacobians along a line crossing theta = 0: no NaN, continuous, and close to the limits
    u = np.linspace(-2e-3, 2e-3, 401)
    b = np.stack([u, 0.3 * u, np.zeros_like(u), np.zeros_like(u)], -1)
    T = transform_from_bending_coordinates(design, b)
    J = pose_jacobian(design, b)
    Jl = tendon_length_jacobian(design, b)
    for arr in (T, J, Jl):
        assert np.all(np.isfinite(arr))
        # smooth: second differences ~ f'' du^2 ~ 1e-10; a jump or kink of 1e-9 would exceed the bound
        assert np.max(np.abs(np.diff(arr, n=2, axis=0))) < 1e-9
    J0 = pose_jacobian(design, np.zeros(4))
    # closed form at the straight pose: dt/du = ell/2 (tip moves half the length per rad), domega = (-duy, dux)
    ell = design.backbone_length_m
    np.testing.assert_allclose(J0[:3, :2], [[ell / 2, 0], [0, ell / 2], [0, 0]], atol=1e-15)
    np.testing.assert_allclose(J0[3:, :2], [[0, -1], [1, 0], [0, 0]], atol=1e-15)


def test_second_derivative_continuous_through_zero():
    import casadi as ca

    s = ca.SX.sym("s")
    a, b = arc.bending_functions(s, CASADI)
    f = ca.Function("f", [s], [ca.jacobian(a, s), ca.hessian(a, s)[0], ca.jacobian(b, s)])
    s0 = arc._SERIES_THETA_SQ
    lo = np.array(f(s0 * (1 - 1e-9))).astype(float).ravel()
    hi = np.array(f(s0 * (1 + 1e-9))).astype(float).ravel()
    np.testing.assert_allclose(lo, hi, rtol=1e-8)
    at0 = np.array(f(0.0)).astype(float).ravel()
    np.testing.assert_allclose(at0, [-1 / 6, 2 / 120, -1 / 24], rtol=1e-14)


def _omega_fd(design, b, k, h):
    e = np.zeros(4)
    e[k] = h
    Rp = transform_from_bending_coordinates(design, b + e)[:3, :3]
    Rm = transform_from_bending_coordinates(design, b - e)[:3, :3]
    R = transform_from_bending_coordinates(design, b)[:3, :3]
    W = (Rp - Rm) / (2 * h) @ R.T
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def test_jacobians_match_finite_differences(design, rng):
    h = 1e-6
    for _ in range(50):
        b = np.concatenate([rng.uniform(-0.6, 0.6, 2), [rng.uniform(-0.01, 0.01), rng.uniform(-0.5, 0.5)]])
        J = pose_jacobian(design, b)
        Jl = tendon_length_jacobian(design, b)
        for k in range(4):
            e = np.zeros(4)
            e[k] = h
            dt = (transform_from_bending_coordinates(design, b + e)[:3, 3] - transform_from_bending_coordinates(design, b - e)[:3, 3]) / (2 * h)
            dl = (tendon_lengths_from_bending_coordinates(design, b + e) - tendon_lengths_from_bending_coordinates(design, b - e)) / (2 * h)
            np.testing.assert_allclose(J[:3, k], dt, atol=1e-8, err_msg=f"b={b.tolist()} k={k}")
            np.testing.assert_allclose(J[3:, k], _omega_fd(design, b, k, h), atol=1e-8, err_msg=f"b={b.tolist()} k={k}")
            np.testing.assert_allclose(Jl[:, k], dl, atol=1e-9, err_msg=f"b={b.tolist()} k={k}")


def test_batch_matches_scalar(design, rng):
    q = np.stack([rng.uniform(0, 0.5, (3, 5)), rng.uniform(0, 6.3, (3, 5)), rng.uniform(-1e-3, 1e-3, (3, 5)), rng.uniform(-0.1, 0.1, (3, 5))], -1)
    T = transform_from_configuration(design, q)
    L = tendon_lengths_from_configuration(design, q)
    b = bending_coordinates_from_configuration(q)
    J = pose_jacobian(design, b)
    for idx in np.ndindex(3, 5):
        np.testing.assert_array_equal(T[idx], transform_from_configuration(design, q[idx]))
        np.testing.assert_array_equal(L[idx], tendon_lengths_from_configuration(design, q[idx]))
        np.testing.assert_allclose(J[idx], pose_jacobian(design, b[idx]), atol=1e-15)


def test_numpy_and_casadi_backends_agree(design, rng):
    m = arc.casadi_model(4)
    for _ in range(20):
        b = np.concatenate([rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.01, 0.01, 1), rng.uniform(-0.3, 0.3, 1)])
        R, t, l = m.fk(b, design.geometry_vector())
        T = transform_from_bending_coordinates(design, b)
        np.testing.assert_allclose(np.array(R), T[:3, :3], atol=1e-15)
        np.testing.assert_allclose(np.array(t).ravel(), T[:3, 3], atol=1e-15)
        np.testing.assert_allclose(np.array(l).ravel(), tendon_lengths_from_bending_coordinates(design, b), atol=1e-15)
    assert NUMPY.name == "numpy"


def test_inverse_round_trip(design, rng):
    q = np.stack([rng.uniform(0, 15 * DEG, 1000), rng.uniform(0, 2 * np.pi, 1000), rng.uniform(-1e-3, 1e-3, 1000), rng.uniform(-0.05, 0.05, 1000)], -1)
    inv = configuration_from_tendon_lengths(design, tendon_lengths_from_configuration(design, q), dphi=q[:, 3])
    assert np.all(inv.consistent)
    b_in, b_out = bending_coordinates_from_configuration(q), bending_coordinates_from_configuration(inv.configuration)
    np.testing.assert_allclose(b_out, b_in, atol=1e-12)


def test_inverse_inconsistent_lengths_report_residual(design):
    l = tendon_lengths_from_configuration(design, [0.1, 0.5, 0.0, 0.0])
    l_bad = l + np.array([1e-4, 0, 0, 0])  # violates l1 + l3 = l2 + l4
    inv = configuration_from_tendon_lengths(design, l_bad)
    assert not inv.consistent
    # least squares: the residual is orthogonal to the model's range, (+,-,+,-) pattern of size 1e-4/4
    np.testing.assert_allclose(inv.residual_m, 0.25e-4 * np.array([1, -1, 1, -1]), atol=1e-15)


def test_inverse_at_straight_pose_gives_phi_zero(design):
    inv = configuration_from_tendon_lengths(design, np.full(4, design.backbone_length_m))
    np.testing.assert_allclose(inv.configuration, 0.0, atol=1e-15)


def test_bad_shape_raises(design):
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        tendon_lengths_from_configuration(design, [0.1, 0.2])


def test_forward_kinematics_matches_separate_functions(design, rng):
    q = np.stack([rng.uniform(0, 0.3, 20000), rng.uniform(0, 6.3, 20000), rng.uniform(-1e-3, 1e-3, 20000), rng.uniform(-0.1, 0.1, 20000)], -1)
    q[:5, 0] = 0.0  # include the straight pose and the series branch
    out = (np.empty((20000, 4, 4)), np.empty((20000, 4)))
    T, l = km.forward_kinematics_from_configuration(design, q, out=out)
    assert T is not None and np.shares_memory(T, out[0])
    np.testing.assert_allclose(T, transform_from_configuration(design, q), atol=1e-15)
    np.testing.assert_allclose(l, tendon_lengths_from_configuration(design, q), atol=1e-15)


def test_compiled_and_numpy_evaluators_agree(design, rng):
    from cauto_opt.model.compiled import compiler_available

    if compiler_available() is None:
        pytest.skip("no C compiler")
    q = np.stack([rng.uniform(0, 0.4, 5000), rng.uniform(0, 6.3, 5000), rng.uniform(-1e-3, 1e-3, 5000), rng.uniform(-0.2, 0.2, 5000)], -1)
    q[:10, 0] = rng.uniform(0, 1e-3, 10)  # series branch
    q[10, 0] = 0.0
    tc, lc = km.forward_kinematics_from_configuration(design, q, evaluator=km.Evaluator.COMPILED)
    tn, ln = km.forward_kinematics_from_configuration(design, q, evaluator=km.Evaluator.NUMPY)
    np.testing.assert_allclose(tc, tn, atol=1e-15)
    np.testing.assert_allclose(lc, ln, atol=1e-15)
    other = design.replace(tendon_radius_m=0.02, backbone_length_m=0.125)  # geometry is a runtime input
    tc2, _ = km.forward_kinematics_from_configuration(other, q[:100], evaluator=km.Evaluator.COMPILED)
    np.testing.assert_allclose(tc2, transform_from_configuration(other, q[:100]), atol=1e-15)
