"""Backbone models behind one interface: the vertebra chain against closed forms and the arc.

Independent checks: the chain converges to the constant-curvature arc as 1/N^2 under tendon loads
(measured slope), a cantilever with a tip force converges to P L^3 / (3 E I) with k_b = E I / L
(Euler-Bernoulli closed form), the equilibrium residual is the gradient of the potential energy
(virtual work against finite differences of the energy) and the equilibrium is an energy minimum
(scipy L-BFGS on the energy alone), batch numpy evaluation against the scalar CasADi function.
"""

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import minimize

from cauto_opt.model.backbone import MODEL_REGISTRY, backbone_model_for, evaluate_numpy, model_functions
from cauto_opt.model.design import BACKBONE_MODEL_NAMES, PRESETS, design_from_dict, design_to_dict
from cauto_opt.model.statics import Load, equilibrium_residual, forward_statics, potential_energy

BARE = PRESETS["larmbot"].replace(vertebra_mass_kg=0.0, tendon_stiffness_N_per_m=math.inf, servo_stiffness_Nm_per_rad=math.inf)


def chain(n: int, **changes):
    return BARE.replace(backbone_model="vertebrae", vertebra_count=n, **changes)


def test_registry_matches_the_design_keys():
    assert tuple(MODEL_REGISTRY) == BACKBONE_MODEL_NAMES


def test_first_four_coordinates_are_the_bending_coordinates():
    """A uniform chain with the arc's bending coordinates has the arc's stiffness and total deflections."""
    for n in (1, 3, 8):
        m = backbone_model_for(chain(n))
        assert m.nq == 4 * n
        b = np.array([0.1, -0.05, -1e-4, 0.02])
        q = m.coordinates_from_bending_coordinates(b)
        np.testing.assert_allclose(m.bending_coordinates_from_coordinates(q), b)
        prof = m.joint_profile(q)
        np.testing.assert_allclose(prof.sum(axis=0), b, atol=1e-15)
        p = m.parameter_vector(chain(n))
        energy = m.elastic_energy(list(q), list(p))
        k = BARE.stiffness_diagonal
        assert energy == pytest.approx(0.5 * float(np.sum(k * b * b)), rel=1e-12)


@pytest.mark.parametrize("name", list(MODEL_REGISTRY))
def test_batch_numpy_matches_the_scalar_casadi_function(name, rng):
    design = chain(5) if name == "vertebrae" else BARE
    m = backbone_model_for(design)
    p = m.parameter_vector(design)
    q = 0.05 * rng.standard_normal((6, 3, m.nq))
    print("seed 20261212, q[0,0] =", q[0, 0])
    kin = evaluate_numpy(m, q, p)
    fk = model_functions(m).fk
    for idx in np.ndindex(q.shape[:-1]):
        r, t, lengths = (np.asarray(v) for v in fk(q[idx], p))
        np.testing.assert_allclose([kin.translation[j][idx] for j in range(3)], t.ravel(), atol=1e-15)
        np.testing.assert_allclose([kin.rotation[j][idx] for j in range(9)], r.ravel(), atol=1e-15)
        np.testing.assert_allclose([kin.tendon_lengths[j][idx] for j in range(4)], lengths.ravel(), atol=1e-15)


def test_pose_jacobian_matches_finite_differences(rng):
    design = chain(4)
    m = backbone_model_for(design)
    p = m.parameter_vector(design)
    fun = model_functions(m)
    q = 0.1 * rng.standard_normal(m.nq)
    jp, jl = (np.asarray(v).reshape(-1, m.nq, order="F") for v in fun.jacobians(q, p))
    h = 1e-7
    for k in range(m.nq):
        dq = np.zeros(m.nq)
        dq[k] = h
        r_p, t_p, l_p = (np.asarray(v) for v in fun.fk(q + dq, p))
        r_m, t_m, l_m = (np.asarray(v) for v in fun.fk(q - dq, p))
        np.testing.assert_allclose(jp[:3, k], (t_p - t_m).ravel() / (2 * h), atol=1e-8)
        np.testing.assert_allclose(jl[:, k], (l_p - l_m).ravel() / (2 * h), atol=1e-8)
        r0 = np.asarray(fun.fk(q, p)[0])
        w = ((r_p - r_m) / (2 * h)) @ r0.T
        np.testing.assert_allclose(jp[3:, k], [w[2, 1], w[0, 2], w[1, 0]], atol=1e-7)


def tip_difference(n: int, tensions, load: Load) -> float:
    arc = forward_statics(BARE, tensions, load)
    ch = forward_statics(chain(n), tensions, load)
    assert arc.converged and ch.converged
    return float(np.linalg.norm(ch.position - arc.position))


def test_chain_converges_to_the_arc_as_one_over_n_squared_under_tendon_loads():
    """Tendon moments only (no gravity): the tip difference falls as N^-2 (fitted log-log slope)."""
    load = Load(gravity_m_s2=(0.0, 0.0, 0.0))
    tensions = [5.0, 0.5, 0.5, 0.5]
    ns = np.array([4, 8, 16])
    errs = np.array([tip_difference(int(n), tensions, load) for n in ns])
    slope = np.polyfit(np.log(ns), np.log(errs), 1)[0]
    print("N", ns, "tip difference [m]", errs, "slope", slope)
    assert -2.3 < slope < -1.7
    assert errs[-1] < 2e-6


def cantilever_tip(n: int, force: float) -> float:
    """Horizontal tip deflection of the chain under a horizontal force at {S}, nothing else."""
    d = chain(n, axial_stiffness_N_per_m=1e9)
    load = Load(gravity_m_s2=(0.0, 0.0, 0.0), wrench=(force, 0.0, 0.0, 0.0, 0.0, 0.0))
    r = forward_statics(d, np.zeros(4), load)
    assert r.converged
    return float(r.position[0])


def test_cantilever_tip_deflection_converges_to_euler_bernoulli():
    """P L^3 / (3 E I) with E I = k_b L (Euler-Bernoulli, small deflection: P chosen so u/L ~ 1e-4)."""
    ell, kb = BARE.backbone_length_m, BARE.bending_stiffness_Nm_per_rad
    force = 1e-3
    exact = force * ell**3 / (3.0 * kb * ell)
    errs = []
    for n in (4, 8, 16, 32):
        errs.append(abs(cantilever_tip(n, force) / exact - 1.0))
    print("relative errors", errs)
    assert errs[-1] < 1e-3
    assert all(b < a / 3.0 for a, b in zip(errs, errs[1:], strict=False))  # ~1/N^2
    # the arc is not a cantilever: one uniform curvature, generalised force P dx/dtheta = P L / 2, so
    # theta = P L / (2 k_b) and x = L theta / 2 = P L^2 / (4 k_b) = 3/4 of the cantilever's
    arc = forward_statics(BARE.replace(axial_stiffness_N_per_m=1e9), np.zeros(4),
                          Load(gravity_m_s2=(0.0, 0.0, 0.0), wrench=(force, 0.0, 0.0, 0.0, 0.0, 0.0)))  # fmt: skip
    assert arc.position[0] / exact == pytest.approx(0.75, rel=1e-4)


def test_residual_is_the_gradient_of_the_energy_with_gravity_and_a_tip_force(preset, rng):
    """Virtual work against finite differences of the potential energy (disk weights, carried mass, force)."""
    d = preset.replace(backbone_model="vertebrae", vertebra_count=5)
    load = Load.from_design(d, wrench=(1.5, -0.7, 0.4, 0.0, 0.0, 0.0))
    m = backbone_model_for(d)
    q = 0.05 * rng.standard_normal(m.nq)
    q[2] *= 1e-2
    f = np.array([3.0, 0.5, 1.5, 0.8])
    res = equilibrium_residual(d, q, f, load)
    h = 1e-6
    grad = np.array([(potential_energy(d, q + h * e, f, load) - potential_energy(d, q - h * e, f, load)) / (2 * h)
                     for e in np.eye(m.nq)])  # fmt: skip
    np.testing.assert_allclose(res, grad, rtol=1e-5, atol=1e-7)


def test_equilibrium_is_an_energy_minimum_found_by_scipy(preset):
    """L-BFGS on the potential energy alone (its own finite-difference gradient) finds the Newton equilibrium."""
    d = preset.replace(backbone_model="vertebrae", vertebra_count=4)
    load = Load.from_design(d, wrench=(1.0, 0.5, 0.0, 0.0, 0.0, 0.0))
    f = np.array([2.0, 0.5, 1.0, 0.5])
    eq = forward_statics(d, f, load)
    assert eq.converged and eq.stable
    m = backbone_model_for(d)
    scale = np.where(np.array(m.layout.units) == "m", 1e-4, 1.0)
    sol = minimize(lambda x: potential_energy(d, x * scale, f, load), np.zeros(m.nq), method="L-BFGS-B",
                   options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 2000})  # fmt: skip
    np.testing.assert_allclose(sol.x * scale, eq.coordinates, atol=2e-6)


@pytest.mark.parametrize("model", list(MODEL_REGISTRY))
def test_preset_stands_up_with_slack_tendons(preset, model):
    """Revised assumption (docs/assumptions.md): upright, tendons slack, relative bending stiffness >= 0.5."""
    r = forward_statics(preset.replace(backbone_model=model), np.zeros(4), Load.from_design(preset))
    print(model, r.relative_stiffness)
    assert r.converged and r.stable
    assert r.relative_stiffness >= 0.5
    # torsion is stiffer than bending (paper: couplers stiffer in torsion than in bending)
    assert preset.torsional_stiffness_Nm_per_rad > preset.bending_stiffness_Nm_per_rad


def test_gravity_bends_the_chain_non_uniformly(preset):
    """Under the carried mass the base joints bend more than the top ones (a cantilever, not an arc)."""
    d = preset.replace(backbone_model="vertebrae", vertebra_count=8)
    r = forward_statics(d, [3.0, 0.5, 1.5, 0.5], Load.from_design(d))
    bend = np.hypot(r.joint_profile[:, 0], r.joint_profile[:, 1])
    assert np.all(np.diff(bend) < 0.0)


def test_design_file_round_trip_with_model_keys(tmp_path):
    d = PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=12, tendon_stiffness_N_per_m=math.inf)
    data = design_to_dict(d)
    assert data["tendon_stiffness_N_per_m"] == "inf"
    assert design_from_dict(data) == d
    old = {k: v for k, v in design_to_dict(PRESETS["larmbot"]).items() if k not in (
        "backbone_model", "vertebra_count", "vertebra_mass_kg", "tendon_stiffness_N_per_m", "servo_stiffness_Nm_per_rad",
        "structural_damping_ratio", "carried_inertia_kg_m2")}  # fmt: skip
    legacy = design_from_dict(old)  # files written before these keys existed: rigid tendons and servos, single arc
    assert legacy.backbone_model == "constant_curvature" and math.isinf(legacy.tendon_stiffness_N_per_m)
    assert math.isinf(legacy.servo_stiffness_Nm_per_rad) and legacy.vertebra_mass_kg == 0.0


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--model", "vertebrae:0"], "--model"),
        (["--model", "vertebrae:2.5"], "--model"),
        (["--model", "spline"], "--model"),
        (["--model", "vertebrae:201"], "--model"),
    ],
)
def test_bad_model_option_exits_2_naming_it(args, needle):
    cmd = [sys.executable, "-m", "cauto_opt.cli.main", "fk", "--theta", "5", "--phi", "0", *args]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    assert needle in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize(
    ("key", "value"),
    [("vertebra_count", 0), ("vertebra_count", 2.5), ("backbone_model", "spline"), ("tendon_stiffness_N_per_m", -1.0)],
)
def test_bad_model_keys_in_a_design_file_exit_2(tmp_path, key, value):
    import json

    f = tmp_path / "d.json"
    f.write_text(json.dumps({"preset": "larmbot", key: value}))
    cmd = [sys.executable, "-m", "cauto_opt.cli.main", "design", "--design", str(f)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    assert key in out.stderr and "Traceback" not in out.stderr


def test_compare_models_cli_reports_the_difference():
    cmd = [sys.executable, "-m", "cauto_opt.cli.main", "statics", "--tensions", "3,0.5,1.5,0.5", "--compare-models", "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    import json

    doc = json.loads(out.stdout)
    assert len(doc["differences"]) == len(MODEL_REGISTRY) - 1
    for key, diff in doc["differences"].items():
        pa, pb = (np.array(doc["models"][spec]["position_mm"]) for spec in key.split(" - "))
        assert diff["distance_mm"] == pytest.approx(float(np.linalg.norm(pa - pb)), rel=1e-9)
    assert len(doc["models"]["vertebrae:8"]["joint_bending_deg"]) == 8


def test_twin_takes_the_vertebra_count_from_model_and_refuses_the_arc(tmp_path):
    """The twin is a vertebra chain: ``--model vertebrae:N`` sets its disks, the arc is refused."""
    base = [sys.executable, "-m", "cauto_opt.cli.main", "twin", "export", "--out", str(tmp_path / "t.xml"), "--json"]
    out = subprocess.run([*base, "--model", "vertebrae:3"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    import json

    assert json.loads(out.stdout)["vertebrae"] == 3
    bad = subprocess.run([*base, "--model", "constant_curvature"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--model" in bad.stderr and "Traceback" not in bad.stderr
