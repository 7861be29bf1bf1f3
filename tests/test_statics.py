"""Statics: virtual work reproduces paper Eq. 6 (in the project convention); forward statics agrees
with an independent minimisation of the total potential energy; loads and wrench through J_pose."""

import numpy as np
import pytest
from scipy.optimize import minimize

from cauto_opt.errors import InputError
from cauto_opt.model.kinematics import tendon_lengths_from_bending_coordinates, transform_from_bending_coordinates
from cauto_opt.model.statics import Load, equilibrium_residual, forward_statics


def test_virtual_work_reproduces_eq6_at_straight_pose(design):
    # tendon generalised force -J_l^T F at b = 0: r (F1 - F3) about the u_x direction, r (F2 - F4) about u_y,
    # and -sum F on dl (compression). Paper Eq. 6 has M_y = (F3 - F1) r, M_x = (F2 - F4) r: its M_y is the
    # backbone's reaction (opposite sign), and M_x maps onto the u_y row (rotation vector (-u_y, u_x)).
    F = np.array([3.0, 1.0, 0.5, 2.0])
    r = design.tendon_radius_m
    res = equilibrium_residual(design, np.zeros(4), F)  # = K*0 + J_l^T F = -(tendon generalised force)
    np.testing.assert_allclose(-res, [r * (F[0] - F[2]), r * (F[1] - F[3]), -F.sum(), 0.0], atol=1e-15)


def test_single_tendon_closed_form(design):
    # F1 alone: k_b theta = r F1 (exact here: J_l rows are constant in u at dphi = 0), dl = -F1/k_c
    F = np.array([4.0, 0, 0, 0])
    s = forward_statics(design, F)
    th, ph, dl, dp = s.configuration
    assert th == pytest.approx(design.tendon_radius_m * 4.0 / design.bending_stiffness_Nm_per_rad, rel=1e-12)
    assert ph == pytest.approx(0.0, abs=1e-12)
    assert dl == pytest.approx(-4.0 / design.axial_stiffness_N_per_m, rel=1e-12)
    assert dp == pytest.approx(0.0, abs=1e-14)


def _energy(design, b, F, P, mass=0.0, com=(0, 0, 0), g=(0, 0, -9.80665)):
    """Total potential written independently from the model's statics code."""
    k = design.stiffness_diagonal
    T = transform_from_bending_coordinates(design, b)
    l = tendon_lengths_from_bending_coordinates(design, b)
    weight = mass * np.asarray(g)
    return 0.5 * np.sum(k * b * b) + F @ l - (np.asarray(P) + weight) @ T[:3, 3] - weight @ (T[:3, :3] @ np.asarray(com))


@pytest.mark.parametrize("seed", range(8))
def test_forward_statics_matches_energy_minimum(design, seed):
    rng = np.random.default_rng(seed)
    F = rng.uniform(0.5, 8.0, 4)
    P = rng.uniform(-2, 2, 3)
    # small mass keeps the equilibrium a minimum (stable) so that minimisation finds it
    mass, com = 0.05, (0.0, 0.0, 0.05)
    load = Load(mass_kg=mass, com_m=com, wrench=(*P, 0.0, 0.0, 0.0))
    s = forward_statics(design, F, load)
    assert s.converged
    scale = np.array([1.0, 1.0, 1e-4, 1.0])  # dl is ~1e-4 m: rescale for the optimiser
    res = minimize(lambda z: _energy(design, z * scale, F, P, mass, com), np.zeros(4), method="BFGS", options={"gtol": 1e-12})
    # BFGS with finite-difference gradients resolves the minimiser to ~1e-7; the energy test is sharper:
    # the Newton equilibrium must be at least as low as the optimiser's minimum.
    err = np.abs(res.x * scale - s.bending_coordinates)
    assert np.all(err < [1e-6, 1e-6, 1e-8, 1e-6]), f"seed={seed} F={F} P={P} err={err}"  # dl ~ 4e-4 m
    assert _energy(design, s.bending_coordinates, F, P, mass, com) <= res.fun + 1e-14


def test_external_moment_twists_backbone(design):
    # a pure moment W_z at the straight pose: k_t dphi = W_z (Eq. 5), tendons balanced
    s = forward_statics(design, np.full(4, 1.0), Load(wrench=(0, 0, 0, 0, 0, 0.1)))
    assert s.configuration[3] == pytest.approx(0.1 / design.torsional_stiffness_Nm_per_rad, rel=1e-9)
    assert s.configuration[0] == pytest.approx(0.0, abs=1e-12)


def test_batch_matches_scalar(design, rng):
    F = rng.uniform(0.5, 5, (6, 4))
    batch = forward_statics(design, F, Load.from_design(design, payload_kg=0.1))
    for i in range(6):
        single = forward_statics(design, F[i], Load.from_design(design, payload_kg=0.1))
        np.testing.assert_allclose(batch.bending_coordinates[i], single.bending_coordinates, atol=1e-14)


def test_bad_tensions(design):
    with pytest.raises(InputError, match="tensions"):
        forward_statics(design, [1.0, 2.0])
    with pytest.raises(InputError, match="finite"):
        forward_statics(design, [1.0, np.nan, 1.0, 1.0])
    with pytest.raises(InputError, match="payload_kg"):
        Load(mass_kg=-1.0)


def test_base_rotation_matches_zyx_euler():
    # independent: scipy's intrinsic Z-Y-X Euler angles (yaw, pitch, roll) with yaw = 0
    from scipy.spatial.transform import Rotation

    from cauto_opt.model.statics import base_rotation_from_roll_pitch

    for roll, pitch in [(0.1, 0.0), (0.0, 0.2), (0.17, 0.17), (-0.3, 0.25)]:
        ref = Rotation.from_euler("ZYX", [0.0, pitch, roll]).as_matrix()
        np.testing.assert_allclose(base_rotation_from_roll_pitch(roll, pitch), ref, atol=1e-15)


def test_relative_stiffness_closed_form(design):
    # straight pose, equal tensions: the carried mass m at height h above {S} lowers the bending
    # stiffness by m g (h + ell/3) (small-angle expansion of the potential of Eq. 1-2 by hand), so
    # relative stiffness = 1 - m g (h + ell/3) / k_b. The revised preset (k_b = 2.5 N m/rad, 0.8 kg
    # at 80 mm) stands up with margin (>= 0.5); a mass above k_b / (g (h + ell/3)) does not.
    g, ell, kb = 9.80665, design.backbone_length_m, design.bending_stiffness_Nm_per_rad
    h = design.carried_com_m[2]
    falls_over = kb / (g * (h + ell / 3.0))  # [kg], ~2.07 kg for the preset
    for mass in (0.0, 0.1, 0.8, 0.9 * falls_over, 1.1 * falls_over, 3.0):
        s = forward_statics(design, np.full(4, 1.0), Load.from_design(design, payload_kg=mass))
        dl = s.configuration[2]
        expected = 1.0 - mass * g * (h + (ell + dl) / 3.0) / kb
        assert s.relative_stiffness == pytest.approx(expected, rel=1e-6, abs=1e-9), mass
        assert bool(s.stable) == (expected > 0), mass
    shipped = forward_statics(design, np.full(4, 1.0), Load.from_design(design))
    assert shipped.stable and shipped.relative_stiffness >= 0.5


def test_paper_equation_mappings_stated_in_readme(design, rng):
    """README "Conventions": Eq. 4 with phi_p = pi - phi equals our tendon lengths; Eq. 6's M_theta,
    with the paper's moments read as the backbone's reaction, equals our bending moment only for
    phi_p = -phi - pi/2 (so Eqs. 4 and 6 need different mappings)."""
    from cauto_opt.model.kinematics import tendon_lengths_from_configuration

    r, ell = design.tendon_radius_m, design.backbone_length_m
    for _ in range(50):
        th, ph, dl, dp = rng.uniform(0, 0.3), rng.uniform(0, 2 * np.pi), rng.uniform(-1e-3, 1e-3), rng.uniform(-0.1, 0.1)
        ph_p = np.pi - ph
        paper_eq4 = [ell + dl + th * r * np.cos(ph_p + dp + i * np.pi / 2) for i in range(4)]
        np.testing.assert_allclose(tendon_lengths_from_configuration(design, [th, ph, dl, dp]), paper_eq4, atol=1e-15)

        F = rng.uniform(0, 10, 4)
        # our bending moment: tendon generalised force along (cos phi, sin phi) in (u_x, u_y) at b = 0
        ours = -equilibrium_residual(design, np.zeros(4), F)[:2] @ [np.cos(ph), np.sin(ph)]
        mx_p, my_p = (F[1] - F[3]) * r, (F[2] - F[0]) * r  # paper Eq. 6 (backbone reaction)
        for ph_p, expect_equal in ((-ph - np.pi / 2, True), (np.pi - ph, False)):
            m_theta_p = my_p * np.sin(ph_p) - mx_p * np.cos(ph_p)
            assert np.isclose(m_theta_p, ours, atol=1e-12) == expect_equal or abs(ours) < 1e-9


def _chain_cases(seed):
    """A short vertebra chain with disk weights, seeded tensions and a load with a moment (printed)."""
    from cauto_opt.model.design import PRESETS

    chain = PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=3)
    rng = np.random.default_rng(seed)
    tensions = rng.uniform(chain.tension_min_N, 8.0, (6, 4))
    load = Load.from_design(chain, payload_kg=0.4, base_roll_pitch_rad=(0.05, -0.08), wrench=[0.3, -0.2, 0.1, 0.01, -0.02, 0.015])
    print(f"seed = {seed}, tensions = {tensions.tolist()}")
    return chain, tensions, load


def test_chain_statics_jacobian_is_the_residuals_derivative():
    """d residual / d q of casadi_statics (the Hessian identity of statics_jacobian) against central
    differences of the residual alone, with an external moment (the non-conservative term)."""
    from cauto_opt.model.backbone import backbone_model_for
    from cauto_opt.model.statics import casadi_statics

    chain, tensions, load = _chain_cases(9301)
    model = backbone_model_for(chain)
    fun = casadi_statics(model)
    p, lv = model.parameter_vector(chain), load.vector()
    q = np.random.default_rng(9302).normal(0.0, 0.05, model.nq)
    _, jac, _ = fun(q, p, tensions[0], lv)
    h = 1e-6
    fd = np.stack([(np.asarray(fun(q + h * e, p, tensions[0], lv)[0]) - np.asarray(fun(q - h * e, p, tensions[0], lv)[0])).ravel() / (2 * h)
                   for e in np.eye(model.nq)], axis=1)  # fmt: skip
    np.testing.assert_allclose(np.asarray(jac), fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(fd)))


def test_chain_forward_statics_start_and_compiled_evaluator():
    """The same equilibrium from the straight pose, from a start near it (fewer Newton steps) and
    with the compiled residual and Jacobian."""
    from cauto_opt.model.compile_cache import find_compiler
    from cauto_opt.model.kinematics import Evaluator

    chain, tensions, load = _chain_cases(9303)
    ref = forward_statics(chain, tensions, load)
    assert np.all(ref.converged)
    near = forward_statics(chain, tensions, load, initial=ref.coordinates + 1e-7)
    assert near.iterations < ref.iterations
    np.testing.assert_allclose(near.coordinates, ref.coordinates, rtol=0.0, atol=1e-12)
    with pytest.raises(InputError, match="initial"):
        forward_statics(chain, tensions, load, initial=np.full(ref.coordinates.shape, np.nan))
    if find_compiler() is None:
        pytest.skip("no C compiler on this machine")
    comp = forward_statics(chain, tensions, load, Evaluator.COMPILED)
    assert comp.iterations == ref.iterations
    np.testing.assert_allclose(comp.coordinates, ref.coordinates, rtol=0.0, atol=1e-13)
    np.testing.assert_allclose(comp.relative_stiffness, ref.relative_stiffness, rtol=1e-12)
