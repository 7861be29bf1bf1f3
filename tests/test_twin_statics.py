"""MuJoCo twin: MJCF export and statics (known answers, and against the project's models)."""

import json
import math

import numpy as np
import pytest

from cauto_opt.cli.main import main
from cauto_opt.model.orientation import euler_zyx_from_rotation
from cauto_opt.model.statics import Load, forward_statics
from cauto_opt.twin.engine import Twin
from cauto_opt.twin.mjcf import build_mjcf, compile_model, tendon_servo_stiffness_N_per_m, twin_spec
from cauto_opt.twin.statics import servo_held_angles, twin_statics

NO_G = (0.0, 0.0, 0.0)


@pytest.fixture
def design():
    """The preset as shipped (disk weights, elastic tendons): the twin models both."""
    from cauto_opt.model.design import PRESETS

    return PRESETS["larmbot"]


def _names(model, obj, count):
    import mujoco

    return [mujoco.mj_id2name(model, obj, i) for i in range(count)]


def test_export_counts_and_names(design, tmp_path):
    import mujoco

    out = tmp_path / "torso.xml"
    assert main(["twin", "export", "--out", str(out), "--vertebrae", "5"]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nbody == 1 + 6 + 1  # world, disks 0..5, carried
    assert m.njnt == 4 * 5 and m.nq == 20
    assert _names(m, mujoco.mjtObj.mjOBJ_TENDON, m.ntendon) == ["tendon1", "tendon2", "tendon3", "tendon4"]
    assert _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu) == [f"servo{i}_angle_from_neutral_rad" for i in range(1, 5)]
    assert _names(m, mujoco.mjtObj.mjOBJ_SENSOR, m.nsensor) == ["imu_quat", "imu_gyro", "imu_acc", "top_pos", *(f"servo{i}_force" for i in range(1, 5))]
    assert _names(m, mujoco.mjtObj.mjOBJ_JOINT, 4)[:4] == ["j1_bx", "j1_by", "j1_tw", "j1_ax"]
    # stiffness N k per joint, carried mass and inertia as in the design, disk masses
    np.testing.assert_allclose(m.jnt_stiffness[:4], 5 * np.array([design.bending_stiffness_Nm_per_rad] * 2
                               + [design.torsional_stiffness_Nm_per_rad, design.axial_stiffness_N_per_m]))  # fmt: skip
    carried = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "carried")
    assert m.body_mass[carried] == pytest.approx(design.carried_mass_kg)
    np.testing.assert_allclose(m.body_inertia[carried], design.carried_inertia_kg_m2)
    np.testing.assert_allclose(m.body_pos[carried], design.carried_com_m)
    assert m.body_mass[2] == pytest.approx(design.vertebra_mass_kg)
    # servos: kp in series with the tendon (on the tendon length, -kp s rho per radian of servo angle),
    # pull only, force-limited
    kp = 1.0 / (design.spool_radius_m**2 / design.servo_stiffness_Nm_per_rad + 1.0 / design.tendon_stiffness_N_per_m)
    assert m.actuator_biasprm[0, 1] == pytest.approx(-kp)
    assert m.actuator_gainprm[0, 0] == pytest.approx(-kp * design.servo_directions[0] * design.spool_radius_m)
    np.testing.assert_allclose(m.actuator_forcerange[0], [-design.tension_max_N, 0.0])
    # straight unloaded tendons (qpos = 0) have the neutral length
    d = mujoco.MjData(m)
    d.qpos[:] = 0.0
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.ten_length, design.backbone_length_m, rtol=1e-12)


def test_export_bad_output_is_input_error(tmp_path, capsys):
    assert main(["twin", "export", "--out", str(tmp_path / "torso.txt")]) == 2
    assert "--out" in capsys.readouterr().err


def test_rigid_tendon_servo_stiffness(design):
    rigid = design.replace(tendon_stiffness_N_per_m=math.inf)
    assert tendon_servo_stiffness_N_per_m(rigid) == pytest.approx(design.servo_stiffness_Nm_per_rad / design.spool_radius_m**2)


@pytest.mark.parametrize("n", [1, 4, 16])
def test_cantilever_tip_force_known_answer(design, n):
    """Small tip force P_x: the chain's exact tip deflection P L^2/k_b (1/3 - 1/(12 N^2)) -> P L^3 / (3 E I)."""
    d = design.replace(vertebra_count=n)
    p = 0.01
    st = twin_statics(d, tensions=np.zeros(4), payload_kg=0.0, gravity_m_s2=NO_G, wrench=[p, 0, 0, 0, 0, 0])
    ell, kb = d.backbone_length_m, d.bending_stiffness_Nm_per_rad
    discrete = p * ell**2 / kb * (1.0 / 3.0 - 1.0 / (12.0 * n**2))
    assert st.converged
    assert st.position[0] == pytest.approx(discrete, rel=1e-5)
    continuum = p * ell**3 / (3.0 * kb * ell)  # E I = k_b L
    assert abs(st.position[0] / continuum - 1.0) == pytest.approx(1.0 / (4 * n**2), rel=1e-3)


def test_axial_and_torsion_known_answers(design):
    d = design.replace(vertebra_count=6)
    pz, wz = -10.0, 0.05
    st = twin_statics(d, tensions=np.zeros(4), payload_kg=0.0, gravity_m_s2=NO_G, wrench=[0, 0, pz, 0, 0, wz])
    assert st.position[2] == pytest.approx(d.backbone_length_m + pz / d.axial_stiffness_N_per_m, abs=1e-12)
    assert st.configuration[3] == pytest.approx(wz / d.torsional_stiffness_Nm_per_rad, rel=1e-6)


@pytest.mark.parametrize("i", range(4))
def test_pulling_tendon_bends_toward_its_angle(design, i):
    f = np.full(4, 0.5)
    f[i] = 5.0
    st = twin_statics(design, tensions=f, payload_kg=0.0, gravity_m_s2=NO_G)
    assert math.degrees(st.configuration[1]) % 360 == pytest.approx(design.tendon_angles_deg[i], abs=1e-6)
    assert st.configuration[0] > 0.01


def test_tendon_loads_approach_constant_curvature_as_one_over_n_squared(design):
    """Under tendon loads alone the chain tends to the arc as 1/N^2: the tip gap shrinks ~4x per doubling
    of N (0.0047 mm at N = 8 with the preset's k_b of 2.5 N m/rad, the figure asserted below)."""
    f = [5.0, 0.5, 0.5, 0.5]
    err = {}
    for n in (4, 8, 16):
        d = design.replace(vertebra_count=n)
        st = twin_statics(d, tensions=f, payload_kg=0.0, gravity_m_s2=NO_G)
        cc = forward_statics(d.replace(backbone_model="constant_curvature"), f, Load(gravity_m_s2=NO_G))
        err[n] = float(np.linalg.norm(st.position - cc.position))
    assert 3.5 < err[4] / err[8] < 4.6 and 3.5 < err[8] / err[16] < 4.6
    assert err[8] == pytest.approx(4.69e-6, rel=0.05)


@pytest.mark.parametrize(
    ("tensions", "payload", "gravity", "tol_mm"),
    [
        ([5.0, 0.5, 0.5, 0.5], 0.0, NO_G, 1e-9),  # planar: the same mechanics exactly
        ([3.0, 0.5, 1.5, 0.5], None, None, 1e-6),  # with the carried mass and disk weights
        ([5.0, 3.0, 0.5, 0.5], None, None, 0.01),  # out of plane: hinge pairs vs the bending vector (mjcf docstring)
    ],
)
def test_twin_equals_vertebrae_model(design, tensions, payload, gravity, tol_mm):
    pytest.importorskip("cauto_opt.model.vertebrae")
    st = twin_statics(design, tensions=tensions, payload_kg=payload, gravity_m_s2=gravity)
    load = Load.from_design(design, payload_kg=payload) if gravity is None else Load(mass_kg=0.0, gravity_m_s2=gravity)
    vt = forward_statics(design.replace(backbone_model="vertebrae"), tensions, load)
    assert st.converged and bool(vt.converged)
    assert 1e3 * np.linalg.norm(st.position - vt.position) < tol_mm
    assert st.relative_stiffness == pytest.approx(float(vt.relative_stiffness), abs=1e-3)


def test_twin_equals_vertebrae_model_over_the_bending_grid(design):
    """The twin equals the ``vertebrae`` model (same mechanics) to <= 0.01 mm.

    Grid: theta 2.5..15 deg every 2.5 deg, phi every 15 deg (off the tendon planes too), payload 0
    and 0.8 kg with gravity; at each pose the project's inverse statics gives the tensions, the twin
    (MuJoCo, fixed tensions) and the vertebra model (``forward_statics``, an independent solver of the
    chain) are solved with them (:func:`cauto_opt.twin.error_maps.error_map`). Before the hinge
    order alternated the worst case was 0.017 mm (0.8 kg, 15 deg, off the tendon planes).
    """
    pytest.importorskip("cauto_opt.model.vertebrae")
    from cauto_opt.twin.error_maps import error_map

    emap = error_map(design, payloads_kg=[0.0, 0.8], theta_step_deg=2.5, phi_step_deg=15.0, models=("vertebrae",))
    assert emap.theta_deg[-1] == pytest.approx(15.0) and emap.phi_deg.size == 24
    held = emap.held
    assert np.sum(held) >= 0.9 * held.size
    assert np.all(emap.twin_converged[held]) and np.all(emap.model_converged["vertebrae"][held])
    tip = np.where(held, emap.tip_error_mm["vertebrae"], -np.inf)
    p, t, f = np.unravel_index(int(np.argmax(tip)), tip.shape)
    ori = float(np.nanmax(emap.orientation_error_deg["vertebrae"]))
    print(f"worst twin vs vertebrae: {tip[p, t, f]:.3g} mm at payload {emap.payloads_kg[p]:g} kg, theta {emap.theta_deg[t]:g} deg, "
          f"phi {emap.phi_deg[f]:g} deg (tensions {emap.tensions_N[p, t, f].round(3).tolist()} N); orientation {ori:.3g} deg at most")
    assert tip[p, t, f] <= 0.01


@pytest.mark.parametrize("phi_deg", [30.0, 45.0, 60.0, 135.0])
def test_servo_held_twin_equals_vertebrae_model_off_the_tendon_planes(design, phi_deg):
    """Servo-held equilibria at 15 deg (the servos hold the fixed-tension pose, 0.8 kg): vertebrae model within 0.01 mm."""
    pytest.importorskip("cauto_opt.model.vertebrae")
    from cauto_opt.analysis.ik import BendingTarget, ik_solver
    from cauto_opt.twin.compare import compare_with_models, project_load

    load = Load.from_design(design, payload_kg=0.8)
    sol = ik_solver(design).solve(BendingTarget(math.radians(15.0), math.radians(phi_deg)), load)
    assert sol.ok
    twin = Twin(design, twin_spec(design, payload_kg=0.8))
    angles, _ = servo_held_angles(design, np.asarray(sol.tensions_N, float), twin)
    held = twin_statics(design, servo_angles_rad=angles, twin=twin)
    assert held.converged and held.stable
    err = compare_with_models(design, held, project_load(design, 0.8, None, None), models=("vertebrae",))["vertebrae"]
    print(f"servo-held phi {phi_deg:g} deg: tensions {held.tensions.round(3).tolist()} N, twin vs vertebrae {err['tip_error_mm']:.3g} mm")
    assert err["converged"] and err["tip_error_mm"] <= 0.01


def test_unstable_upright_is_found_and_flagged(design):
    """k_b below m g (h + ell/3): the straight pose is an equilibrium, but unstable (settling would miss it)."""
    weak = design.replace(bending_stiffness_Nm_per_rad=0.6, vertebra_mass_kg=0.0)
    st = twin_statics(weak, tensions=np.zeros(4))
    assert st.converged and st.relative_stiffness < 0.0 and not st.stable
    cc = forward_statics(weak, np.zeros(4), Load.from_design(weak))
    assert not bool(cc.stable)
    ok = twin_statics(design, tensions=np.zeros(4))
    assert ok.stable


def test_servo_held_reproduces_fixed_tension_equilibrium(design):
    twin = Twin(design)
    f = [3.0, 1.0, 1.5, 1.0]
    angles, fixed = servo_held_angles(design, f, twin)
    held = twin_statics(design, servo_angles_rad=angles, twin=twin, q0=np.zeros(twin.nq))
    assert held.converged and held.stable
    np.testing.assert_allclose(held.tensions, f, atol=1e-6)
    assert np.linalg.norm(held.position - fixed.position) < 1e-9
    # servo stiffness makes the held pose stiffer than the fixed-tension one
    assert held.relative_stiffness > fixed.relative_stiffness


def test_imu_euler_matches_scipy(rng):
    from scipy.spatial.transform import Rotation

    for _ in range(20):
        rpy = rng.uniform([-1, -1.2, -3], [1, 1.2, 3])
        mat = Rotation.from_euler("ZYX", rpy[::-1]).as_matrix()
        np.testing.assert_allclose(euler_zyx_from_rotation(mat), rpy, atol=1e-12)


def test_cli_statics_json(capsys):
    assert main(["twin", "statics", "--tensions", "5,0.5,0.5,0.5", "--payload-kg", "0", "--no-gravity", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["converged"] and data["stable"]
    assert data["models"]["constant_curvature"]["tip_error_mm"] < 0.01
    assert main(["twin", "statics", "--tensions", "5,0.5,0.5", "--json"]) == 2
    assert main(["twin", "statics", "--servo-deg", "95,90,85,200"]) == 2


def test_mjcf_of_massless_disks_compiles(design):
    d = design.replace(vertebra_mass_kg=0.0, carried_mass_kg=0.0)
    m = compile_model(build_mjcf(d, twin_spec(d)))
    assert m.nbody == 1 + d.vertebra_count + 1
