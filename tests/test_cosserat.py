"""The Cosserat-rod backbone model (``cosserat``) against closed forms, an independent continuum
solution, the constant-curvature arc and the vertebra chain; and every analysis run with it.

References: the SE(3) exponential (``scipy.linalg.expm`` of the element's twist) for an element's
pose, the arc length of the tendon's helix by quadrature, the constant-curvature closed form under
tendon loads only, Euler-Bernoulli ``P L^3 / (3 E I)`` and the linear torsion spring, a planar
Kirchhoff rod solved independently (moment balance of the part above each section, integrated on a
fine grid by fixed-point iteration) and the vertebra chain ``vertebrae:N`` as N grows.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.linalg import expm

from cauto_opt.model.backbone import backbone_model_for, evaluate_numpy
from cauto_opt.model.backend import CASADI, NUMPY
from cauto_opt.model.cosserat import element_pose
from cauto_opt.model.design import PRESETS, STANDARD_GRAVITY_M_S2
from cauto_opt.model.statics import Load, forward_statics

BARE = PRESETS["larmbot"].replace(vertebra_mass_kg=0.0, tendon_stiffness_N_per_m=math.inf, servo_stiffness_Nm_per_rad=math.inf)
NO_GRAVITY = Load(gravity_m_s2=(0.0, 0.0, 0.0))
CLI = [sys.executable, "-m", "cauto_opt.cli.main"]

#: Element strains (v_x, v_y, s, tau): zero, the series ranges of A, B and C, beyond them, pure twist.
STRAINS = [
    (0.0, 0.0, 0.0, 0.0),
    (1e-7, -3e-8, 1e-9, 2e-8),
    (0.05, 0.02, -1e-4, 0.03),
    (0.4, -0.3, 2e-4, 0.5),
    (1.9, 0.7, -1e-3, -1.1),
    (0.0, 0.0, 0.0, 0.8),
]


def rod(n: int, base=BARE, **changes):
    return base.replace(backbone_model="cosserat", vertebra_count=n, **changes)


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _exp_pose(vx, vy, s, tau, h):
    """SE(3) exponential of the element's twist: angular (-v_y, v_x, tau), linear (0, 0, h + s)."""
    xi = np.zeros((4, 4))
    xi[:3, :3] = _hat((-vy, vx, tau))
    xi[2, 3] = h + s
    return expm(xi)


@pytest.mark.parametrize("strain", STRAINS)
def test_element_pose_is_the_se3_exponential(strain):
    """numpy and CasADi: the element's end frame equals expm of its twist (a helix; an arc without twist)."""
    h = 0.03
    ref = _exp_pose(*strain, h)
    rot, trans = element_pose(*strain, h, NUMPY)
    np.testing.assert_allclose(np.reshape(rot, (3, 3)), ref[:3, :3], atol=1e-15)
    np.testing.assert_allclose(trans, ref[:3, 3], atol=2e-17)
    x = ca.SX.sym("x", 4)
    r_sx, t_sx = element_pose(x[0], x[1], x[2], x[3], h, CASADI)
    out = ca.Function("el", [x], [ca.vertcat(*r_sx), ca.vertcat(*t_sx), ca.jacobian(ca.vertcat(*t_sx), x)])(strain)
    np.testing.assert_allclose(np.asarray(out[0]).reshape(3, 3), ref[:3, :3], atol=1e-15)
    np.testing.assert_allclose(np.asarray(out[1]).ravel(), ref[:3, 3], atol=2e-17)
    assert np.all(np.isfinite(np.asarray(out[2])))  # derivatives exist everywhere, also at zero strain


def test_tendon_length_is_the_arc_length_of_its_helix():
    """One element: each tendon's length is the length of the curve its channel traces (polyline of
    20001 points at radius r and angle alpha_i, the poses powers of the expm of 1/20000 of the
    element's twist; chord error ~ 1e-11 relative)."""
    d = rod(1)
    m = backbone_model_for(d)
    p = m.parameter_vector(d)
    ell, r = d.backbone_length_m, d.tendon_radius_m
    angles = p[2 : 2 + d.n_tendons]
    strain = (0.5, -0.35, -2e-3, 0.6)
    kin = evaluate_numpy(m, np.array(strain), p)
    step = _exp_pose(*(np.array(strain) / 20000), ell / 20000)  # the pose advances by one step's exponential
    poses = [np.eye(4)]
    for _ in range(20000):
        poses.append(poses[-1] @ step)
    poses = np.array(poses)
    for i, a in enumerate(angles):
        pts = poses[:, :3, 3] + poses[:, :3, :3] @ np.array([r * math.cos(a), r * math.sin(a), 0.0])
        length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
        assert float(kin.tendon_lengths[i]) == pytest.approx(length, rel=1e-9)


def test_uniform_rod_is_one_exponential_and_stores_the_whole_backbone_energy():
    """A uniform rod of M elements is the single helix expm of the total twist, its disks lie on it
    at k ell / N, and its energy is 1/2 (k_b |u|^2 + k_c dl^2 + k_t dphi^2) (the design's keys are
    whole-backbone stiffnesses, as for the arc and the chain)."""
    b = np.array([0.3, -0.2, -5e-4, 0.25])
    for n in (1, 3, 8):
        d = rod(n)
        m = backbone_model_for(d)
        p = m.parameter_vector(d)
        q = m.coordinates_from_bending_coordinates(b)
        assert m.nq == 4 * n and np.allclose(m.bending_coordinates_from_coordinates(q), b)
        kin = evaluate_numpy(m, q, p)
        ref = _exp_pose(*b, d.backbone_length_m)
        np.testing.assert_allclose(np.reshape(kin.rotation, (3, 3)), ref[:3, :3], atol=1e-14)
        np.testing.assert_allclose(kin.translation, ref[:3, 3], atol=1e-16)
        for k, disk in enumerate(kin.disk_positions, start=1):
            np.testing.assert_allclose(disk, _exp_pose(*(b * k / n), d.backbone_length_m * k / n)[:3, 3], atol=1e-16)
        np.testing.assert_allclose(m.joint_profile(q), np.tile(b / n, (n, 1)), atol=1e-16)
        energy = m.elastic_energy(list(q), list(p))
        assert energy == pytest.approx(0.5 * float(np.sum(d.stiffness_diagonal * b * b)), rel=1e-12)


@pytest.mark.parametrize("tensions", [[5.0, 0.5, 0.5, 0.5], [3.0, 1.0, 0.5, 2.0], [0.2, 4.0, 1.0, 0.7]])
def test_tendon_loads_alone_give_the_constant_curvature_arc(tensions):
    """No gravity, no external load: a uniform rod under tendon moments is a circular arc (closed
    form), so the rod's equilibrium is the constant-curvature model's to round-off, its shape
    coordinates zero; also with weighing disks when gravity is off."""
    for base in (BARE, BARE.replace(vertebra_mass_kg=0.02)):
        arc = forward_statics(base, tensions, NO_GRAVITY)
        for n in (1, 4, 8):
            r = forward_statics(rod(n, base), tensions, NO_GRAVITY)
            assert r.converged and arc.converged and r.model == f"cosserat:{n}"
            np.testing.assert_allclose(r.transform, arc.transform, atol=5e-16)
            np.testing.assert_allclose(r.tendon_lengths, arc.tendon_lengths, atol=5e-16)
            np.testing.assert_allclose(r.bending_coordinates, arc.bending_coordinates, atol=1e-16)
            assert np.max(np.abs(r.coordinates[4:]), initial=0.0) < 1e-18


def test_cantilever_tip_force_converges_to_euler_bernoulli_and_torsion_is_a_linear_spring():
    """Tip force P: x -> P L^3 / (3 E I), E I = k_b L, as O(1/M^2); tip moment W_z: dphi = W_z / k_t
    and the rod stays straight (Rz(dphi)); axial force P_z: dl = P_z / k_c."""
    ell, kb = BARE.backbone_length_m, BARE.bending_stiffness_Nm_per_rad
    force = 1e-3
    exact = force * ell**3 / (3.0 * kb * ell)
    errs = []
    for n in (4, 8, 16):
        d = rod(n, axial_stiffness_N_per_m=1e9)
        r = forward_statics(d, np.zeros(4), Load(gravity_m_s2=(0.0, 0.0, 0.0), wrench=(force, 0, 0, 0, 0, 0)))
        assert r.converged
        errs.append(abs(r.position[0] / exact - 1.0))
    print("relative errors", errs)
    assert errs[-1] < 2e-3
    assert all(3.0 < a / b < 5.0 for a, b in zip(errs, errs[1:], strict=False))
    wz, pz = 0.05, -2.0
    r = forward_statics(rod(4), np.zeros(4), Load(gravity_m_s2=(0.0, 0.0, 0.0), wrench=(0, 0, pz, 0, 0, wz)))
    dphi = wz / BARE.torsional_stiffness_Nm_per_rad
    assert r.bending_coordinates[3] == pytest.approx(dphi, rel=1e-12)
    assert r.bending_coordinates[2] == pytest.approx(pz / BARE.axial_stiffness_N_per_m, rel=1e-12)
    c, s = math.cos(dphi), math.sin(dphi)
    np.testing.assert_allclose(r.transform[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)


def continuum_tip(design, tensions) -> tuple[float, float, float]:
    """Planar Kirchhoff rod with extension, solved independently of the model: tip x, z [m] and tilt [rad].

    Tendons at 0/90/180/270 deg (parallel to the centre line in the bending plane, so their pull is a
    constant moment r (F_1 - F_3) and a compression sum F); the carried mass's weight W at com c
    along the tip axis. Moment balance of the part above s: ``E I psi' = r (F_1 - F_3) + W (x_c - x(s))``,
    axial strain ``(-W cos psi - sum F) / E A``; iterated to a fixed point on 2e5 intervals.
    """
    f = np.asarray(tensions, float)
    ell = design.backbone_length_m
    ei, ea = design.bending_stiffness_Nm_per_rad * ell, design.axial_stiffness_N_per_m * ell
    r, w, c = design.tendon_radius_m, design.carried_mass_kg * STANDARD_GRAVITY_M_S2, design.carried_com_m[2]
    s = np.linspace(0.0, ell, 200001)
    psi, x = np.zeros_like(s), np.zeros_like(s)
    for _ in range(60):
        eps = (-w * np.cos(psi) - f.sum()) / ea
        kappa = (r * (f[0] - f[2]) + w * (x[-1] + c * np.sin(psi[-1]) - x)) / ei
        psi = cumulative_trapezoid(kappa, s, initial=0.0)
        x = cumulative_trapezoid((1.0 + eps) * np.sin(psi), s, initial=0.0)
    z = cumulative_trapezoid((1.0 + eps) * np.cos(psi), s, initial=0.0)
    return float(x[-1]), float(z[-1]), float(psi[-1])


GRAVITY_TENSIONS = [3.0, 0.5, 1.5, 0.5]


def test_rod_converges_to_the_continuum_as_one_over_m_squared():
    """Gravity on the carried mass plus tendon pulls (a cantilever-like, non-uniform bend): the rod's
    tip approaches the independent continuum solution with a fitted log-log slope of -2."""
    d = BARE
    assert tuple(np.degrees(d.geometry_vector()[2:6])) == pytest.approx((0.0, 90.0, 180.0, 270.0))
    x, z, psi = continuum_tip(d, GRAVITY_TENSIONS)
    ms = np.array([2, 4, 8, 16])
    errs = []
    for m in ms:
        r = forward_statics(rod(int(m)), GRAVITY_TENSIONS, Load.from_design(d))
        assert r.converged
        tilt = math.acos(min(1.0, r.transform[2, 2]))
        errs.append(math.hypot(r.position[0] - x, r.position[2] - z))
        assert tilt == pytest.approx(psi, rel=5e-3)
    errs = np.array(errs)
    slope = np.polyfit(np.log(ms), np.log(errs), 1)[0]
    print("M", ms, "tip error vs continuum [m]", errs, "slope", slope)
    assert np.all(np.diff(errs) < 0.0) and -2.1 < slope < -1.9
    assert errs[-1] < 5e-7


@pytest.mark.slow
def test_chain_converges_to_the_fine_rod_as_one_over_n_squared():
    """``vertebrae:N`` for N = 4, 8, 16, 32 against the rod with M = 64 elements under gravity on the
    carried mass and tendon pulls, axially stiff backbone (see below): the tip difference falls
    monotonically with a fitted slope of -2 (the chain's joints are the midpoint rule of the rod's
    strain integral, O(1/N^2)). Axially stiff so that the chain's axial slide (above each joint, not
    along the segment) stays out of the comparison: with the design's axial stiffness a small term of
    lower order shows in the chain's tip from N ~ 64 on."""
    d = BARE.replace(axial_stiffness_N_per_m=1000.0 * BARE.axial_stiffness_N_per_m)
    load = Load.from_design(d)
    fine = forward_statics(rod(64, d), GRAVITY_TENSIONS, load)
    assert fine.converged
    ns = np.array([4, 8, 16, 32])
    dist, angle = [], []
    for n in ns:
        ch = forward_statics(d.replace(backbone_model="vertebrae", vertebra_count=int(n)), GRAVITY_TENSIONS, load)
        assert ch.converged
        dist.append(float(np.linalg.norm(ch.position - fine.position)))
        rel = ch.transform[:3, :3].T @ fine.transform[:3, :3]
        angle.append(math.acos(min(1.0, 0.5 * (np.trace(rel) - 1.0))))
    dist, angle = np.array(dist), np.array(angle)
    slope = np.polyfit(np.log(ns), np.log(dist), 1)[0]
    slope_angle = np.polyfit(np.log(ns), np.log(angle), 1)[0]
    print("N", ns, "tip distance [m]", dist, "slope", slope, "orientation [rad]", angle, "slope", slope_angle)
    assert np.all(np.diff(dist) < 0.0) and np.all(np.diff(angle) < 0.0)
    assert -2.25 < slope < -1.75 and -2.25 < slope_angle < -1.75


# ---------------------------------------------------------------------------------- the analyses
def cli(*args: str, cwd: Path | None = None, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd)


def test_cli_fk_and_statics_take_the_rod():
    """fk of a configuration is the uniform helix (expm of the total twist); statics with --no-gravity is the arc's."""
    out = cli("fk", "--theta", "12", "--phi", "40", "--dphi", "5", "--model", "cosserat:4", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["model"] == "cosserat:4" and len(doc["joint_profile"]) == 4
    th, ph, dphi = math.radians(12), math.radians(40), math.radians(5)
    ref = _exp_pose(th * math.cos(ph), th * math.sin(ph), 0.0, dphi, BARE.backbone_length_m)
    np.testing.assert_allclose(doc["position_mm"], 1e3 * ref[:3, 3], atol=1e-9)
    outs = [cli("statics", "--tensions", "4,0.5,1,0.5", "--no-gravity", "--model", m, "--json") for m in ("cosserat:3", "constant_curvature")]
    assert all(o.returncode == 0 for o in outs), [o.stderr for o in outs]
    a, b = (json.loads(o.stdout) for o in outs)
    np.testing.assert_allclose(a["position_mm"], b["position_mm"], atol=1e-12)


def test_cli_ik_holds_the_target_with_the_rod():
    """The inverse statics' tensions, fed to the rod's forward statics, give back the target pose."""
    out = cli("ik", "--theta", "8", "--phi", "30", "--model", "cosserat:3", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["status"] == "ok"
    r = forward_statics(rod(3, PRESETS["larmbot"]), doc["tensions_N"], Load.from_design(PRESETS["larmbot"]))
    assert math.degrees(r.configuration[0]) == pytest.approx(8.0, abs=1e-5)
    assert math.degrees(r.configuration[1]) == pytest.approx(30.0, abs=1e-4)


def test_cli_workspace_of_the_rod_is_the_arcs_without_twist():
    """At dl = 0 the rod's uniform shape is the arc, so its workspace is the constant-curvature one."""
    outs = [cli("workspace", "--model", m, "--n-theta", "5", "--n-phi", "8", "--json") for m in ("cosserat:3", "constant_curvature")]
    assert all(o.returncode == 0 for o in outs), [o.stderr for o in outs]
    a, b = (json.loads(o.stdout) for o in outs)
    assert a["theta_max_deg"] == pytest.approx(b["theta_max_deg"], rel=1e-9)
    assert a["reach_radius_mm"] == pytest.approx(b["reach_radius_mm"], rel=1e-9)


def test_twin_refuses_the_rod_by_name():
    """The twin is a MuJoCo vertebra chain (cauto_opt/twin/mjcf.py builds disks and joints only): --model cosserat is refused."""
    out = cli("twin", "export", "--out", "t.xml", "--model", "cosserat:4")
    assert out.returncode == 2 and "--model" in out.stderr and "cosserat" in out.stderr and "Traceback" not in out.stderr


def test_model_option_names_the_rod():
    out = cli("fk", "--theta", "5", "--phi", "0", "--model", "cosserat:0")
    assert out.returncode == 2 and "cosserat" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.slow
def test_cli_trajectory_plans_and_checks_with_the_rod(tmp_path):
    """The planner's closed loop (forward statics of its commands with the rod) lands on every waypoint."""
    wp = tmp_path / "wp.csv"
    wp.write_text("theta_deg,phi_deg\n0,0\n8,0\n8,90\n0,0\n")
    out = cli("trajectory", "--model", "cosserat:3", "--path", str(wp), "--rate", "50", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["status"] == "ok" and doc["closed_loop"]["status"] == "ok"
    assert doc["max_waypoint_error_deg"] < 1e-6


def test_study_with_the_rod_matches_direct_calls_and_the_arcs_geometry():
    """A study's choice of backbone_model = "cosserat" evaluates like a direct call; its geometric
    metrics are the arc's (the rod's uniform shape without twist is the arc)."""
    from cauto_opt.model.design import load_design
    from cauto_opt.study.evaluate import Status, evaluate_design, geometric_metrics
    from cauto_opt.study.schema import study_from_dict

    st = study_from_dict({
        "study": {"name": "rod", "method": "grid"},
        "base": {"preset": "larmbot", "vertebra_count": 3, "backbone_model": "cosserat"},
        "variables": [{"field": "backbone_model", "values": ["cosserat", "constant_curvature"]}],
        "objectives": [{"metric": "theta_all_directions_rad", "sense": "maximize"},
                       {"metric": "tendon_stroke_m", "sense": "minimize"}],
        "evaluation": {"n_theta": 5, "n_phi": 8},
    })  # fmt: skip
    rod_res = evaluate_design(st, {"backbone_model": "cosserat"})
    arc_res = evaluate_design(st, {"backbone_model": "constant_curvature"})
    assert rod_res.status is Status.OK, rod_res.message
    direct, _ = geometric_metrics(load_design("larmbot").replace(vertebra_count=3, backbone_model="cosserat"), 5, 8)
    assert rod_res.metrics == pytest.approx(direct, rel=1e-12)
    for key in ("theta_all_directions_rad", "tendon_stroke_m"):
        assert rod_res.metrics[key] == pytest.approx(arc_res.metrics[key], rel=1e-9)


def test_cli_study_run_with_the_rod(tmp_path):
    """``cauto-opt study run --model cosserat:3``: every design evaluated, the store names the model."""
    f = tmp_path / "rod.toml"
    f.write_text(
        '[study]\nname = "rod"\nmethod = "grid"\n\n[base]\npreset = "larmbot"\n\n'
        '[[variables]]\nfield = "tendon_radius_m"\nlower = 0.03\nupper = 0.036\npoints = 2\n\n'
        '[[objectives]]\nmetric = "theta_all_directions_rad"\nsense = "maximize"\n\n'
        '[evaluation]\nn_theta = 5\nn_phi = 8\n'
    )
    out = cli("study", "run", str(f), "--results", str(tmp_path / "res"), "--workers", "1", "--no-report",
              "--progress", "never", "--model", "cosserat:3", "--json")  # fmt: skip
    assert out.returncode == 0, out.stderr
    stores = list((tmp_path / "res").glob("*/study.sqlite"))
    assert len(stores) == 1 and "cosserat-3" in stores[0].parent.name
    print(out.stdout[-2000:])


@pytest.mark.slow
def test_cli_feasible_and_map_with_the_rod(tmp_path):
    """feasible: the tensions it reports hold the pose in the rod's forward statics (an independent
    path); map: every pose of a coarse grid is answered and the straight pose holds (compiles the
    rod's wrench functions on first use)."""
    out = cli("feasible", "--theta", "8", "--phi", "30", "--model", "cosserat:3", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["feasible"] is True
    design = rod(3, PRESETS["larmbot"])
    r = forward_statics(design, doc["tensions_N"], Load.from_design(design))
    assert math.degrees(r.configuration[0]) == pytest.approx(8.0, abs=1e-6)
    assert math.degrees(r.configuration[1]) == pytest.approx(30.0, abs=1e-5)
    out = cli("map", "--model", "cosserat:3", "--theta-step", "5", "--phi-step", "90", "--no-plots", "--out", str(tmp_path / "m"), "--json")
    assert out.returncode == 0, out.stderr
    rows = (tmp_path / "m" / "wrench_map.csv").read_text().splitlines()
    assert len(rows) > 5
    assert (tmp_path / "m" / "wrench_summary.json").exists()


def test_twin_statics_compares_with_the_rod():
    """``twin statics`` reports every registered model's error against the MuJoCo chain; the rod's
    entry is the rod's own forward statics at the same load (reference: forward_statics)."""
    pytest.importorskip("mujoco")
    out = cli("twin", "statics", "--tensions", "3,0.5,1.5,0.5", "--vertebrae", "4", "--json")
    assert out.returncode == 0, out.stderr
    entry = json.loads(out.stdout)["models"]["cosserat"]
    assert entry["converged"] and entry["stable"]
    design = rod(4, PRESETS["larmbot"])
    r = forward_statics(design, [3.0, 0.5, 1.5, 0.5], Load.from_design(design))
    np.testing.assert_allclose(entry["position_mm"], 1e3 * r.position, atol=1e-9)
