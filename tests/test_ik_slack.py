"""Forward statics with slack tendons, and the IK -> forward statics round trip."""

import math

import numpy as np
import pytest

from cauto_opt.analysis.ik import BendingTarget, ik_solver
from cauto_opt.analysis.ik.slack_statics import (
    ForwardStatus,
    commanded_length_limits_m,
    forward_statics_from_servo_angles,
    forward_statics_slack,
)
from cauto_opt.errors import InputError
from cauto_opt.model.kinematics import tendon_length_jacobian, tendon_lengths_from_bending_coordinates
from cauto_opt.model.servo import (
    servo_angle_limits_rad,
    servo_angles_from_tendon_lengths,
    tendon_lengths_from_servo_angles,
)
from cauto_opt.model.statics import Load, equilibrium_residual
from tests.test_ik import random_cases


def test_round_trip_returns_the_target(design, rng):
    """IK lengths + the same load -> forward statics -> the target within 1e-9 (seeded cases)."""
    solver = ik_solver(design)
    for target, load in random_cases(design, rng, 12):
        ik = solver.solve(target, load)
        assert ik.ok, (target, load, ik.binding)
        fs = forward_statics_slack(design, ik.tendon_lengths_m, load)
        assert fs.converged and fs.stable, (target, load)
        assert fs.status[()] is ForwardStatus.OK and fs.binding_at() == (), (target, load, fs.binding_at())
        assert abs(fs.configuration[0] - target.theta_rad) < 1e-9, (target, load, fs.configuration)
        if target.theta_rad > 1e-6:
            dphi = math.remainder(fs.configuration[1] - target.phi_rad, 2 * math.pi)
            assert abs(dphi) < 1e-9, (target, load, fs.configuration)
        assert np.max(np.abs(fs.bending_coordinates - ik.bending_coordinates)) < 1e-9, (target, load)
        # Tensions agree up to the co-contraction mode that inextensible tendons cannot observe:
        # the difference lies in the null space of J_l^T.
        jl = tendon_length_jacobian(design, ik.bending_coordinates)
        assert np.max(np.abs(jl.T @ (fs.tensions_N - ik.tensions_N))) < 1e-8, (target, load)
        via_servo = forward_statics_from_servo_angles(design, ik.servo_angles_rad, load)
        assert np.max(np.abs(via_servo.bending_coordinates - fs.bending_coordinates)) < 1e-12


def test_complementarity_with_random_commands(design, rng):
    """Random commanded lengths: equilibrium (model residual), F >= 0, l <= L, F (L - l) = 0."""
    base = ik_solver(design).solve(BendingTarget(math.radians(6.0), 0.7), Load.from_design(design))
    cmd = base.tendon_lengths_m + rng.uniform(-1e-3, 1e-3, size=(20, 4))
    load = Load.from_design(design, payload_kg=0.5)
    fs = forward_statics_slack(design, cmd, load)
    assert fs.configuration.shape == (20, 4) and fs.tensions_N.shape == (20, 4)
    for k in range(cmd.shape[0]):
        assert fs.converged[k], cmd[k]
        res = equilibrium_residual(design, fs.bending_coordinates[k], fs.tensions_N[k], load)
        assert np.max(np.abs(res / design.stiffness_diagonal)) < 1e-12, cmd[k]
        lengths = tendon_lengths_from_bending_coordinates(design, fs.bending_coordinates[k])
        gap = cmd[k] - lengths
        assert np.all(fs.tensions_N[k] >= -1e-12), cmd[k]
        assert np.all(gap >= -1e-13), cmd[k]
        assert np.max(np.abs(fs.tensions_N[k] * gap)) < 1e-12, cmd[k]
        assert np.any(fs.slack[k]) or np.ptp(gap) < 1e-12
    # the batch agrees with single solves
    single = forward_statics_slack(design, cmd[3], load)
    assert np.allclose(single.bending_coordinates, fs.bending_coordinates[3], atol=1e-12, rtol=0)


def test_uniform_shortening_compresses_the_straight_backbone(design):
    """No load, all tendons commanded to ell - d: closed form dl = -d, sum F = k_c d, straight."""
    d_short = 2e-4
    fs = forward_statics_slack(design, np.full(4, design.backbone_length_m - d_short), Load())
    assert fs.converged
    assert np.allclose(fs.bending_coordinates[[0, 1, 3]], 0.0, atol=1e-12)
    assert fs.configuration[2] == pytest.approx(-d_short, abs=1e-15)
    assert np.sum(fs.tensions_N) == pytest.approx(design.axial_stiffness_N_per_m * d_short, rel=1e-9)


def test_loose_tendons_leave_the_preset_upright(design):
    """Every command longer than the loaded straight pose: the revised preset (k_b > m g (h + ell/3))
    stands upright on its backbone alone, every tendon slack, compressed by its weight only:
    k_c dl = -m g (the weight's generalised force on dl at theta = 0)."""
    load = Load.from_design(design)
    fs = forward_statics_slack(design, np.full(4, design.backbone_length_m + 1e-3), load)
    assert fs.converged and fs.stable and np.all(fs.slack)
    assert fs.status[()] is ForwardStatus.OK
    assert fs.configuration[0] < 1e-12
    g = float(np.linalg.norm(load.gravity_m_s2))
    assert fs.configuration[2] == pytest.approx(-load.mass_kg * g / design.axial_stiffness_N_per_m, rel=1e-12)


def test_loose_tendons_under_a_heavy_load_settle_in_a_stable_pose(design):
    """2.5 kg exceeds k_b / (g (h + ell/3)) (~2.07 kg): upright is an unstable equilibrium, and the
    torso leans until tendons catch it."""
    load = Load.from_design(design, payload_kg=2.5)
    fs = forward_statics_slack(design, np.full(4, design.backbone_length_m + 1e-3), load)
    assert fs.converged and fs.stable
    assert fs.configuration[0] > 0.0  # it leans until tendons catch it
    assert 1 <= np.count_nonzero(~fs.slack) <= 3
    upright = forward_statics_slack(
        design, np.full(4, design.backbone_length_m + 1e-3), load, initial_configuration=np.zeros(4)
    )
    assert upright.converged and not upright.stable and np.all(upright.slack)
    assert upright.status[()] is ForwardStatus.UNSTABLE  # flagged, not reported as ok
    assert fs.status[()] is ForwardStatus.OK


def test_servo_angle_input_matches_length_input(design):
    lengths = np.array([0.1285, 0.1292, 0.1297, 0.1290])
    a = forward_statics_slack(design, lengths)
    b = forward_statics_from_servo_angles(design, servo_angles_from_tendon_lengths(design, lengths))
    assert np.allclose(a.bending_coordinates, b.bending_coordinates, atol=1e-12, rtol=0)


def test_bad_commands_are_input_errors(design):
    with pytest.raises(InputError):
        forward_statics_slack(design, [0.129, 0.129, 0.129])
    with pytest.raises(InputError):
        forward_statics_slack(design, [0.129, np.nan, 0.129, 0.129])
    with pytest.raises(InputError):
        forward_statics_from_servo_angles(design, [1.0, 1.0])


def expected_violations(design, fs, k):
    """Design limits broken by equilibrium k, computed here from the result's own fields (1-based)."""
    out = [f"tension_max[{i + 1}]" for i in range(4) if fs.tensions_N[k, i] > design.tension_max_N * (1 + 1e-9)]
    out += [f"tendon_length_min[{i + 1}]" for i in range(4) if fs.tendon_lengths_m[k, i] < design.tendon_length_min_m * (1 - 1e-9)]
    out += [f"tendon_length_max[{i + 1}]" for i in range(4) if fs.tendon_lengths_m[k, i] > design.tendon_length_max_m * (1 + 1e-9)]
    if fs.configuration[k, 0] > design.bending_angle_max_rad * (1 + 1e-9):
        out.append("bending_angle_max")
    return tuple(out)


def test_servo_commands_beyond_the_design_limits_are_flagged(design, rng):
    """Seeded servo commands over the whole servo range: the status says limits_violated exactly when
    a tension exceeds F_max, a tendon length leaves [l_min, l_max] or theta > theta_max (review:
    ``--forward-servo-deg 250,90,90,-60`` used to print status ok with 342 N)."""
    lo, hi = servo_angle_limits_rad(design)
    angles = rng.uniform(lo, hi, size=(24, 4))
    angles[0] = np.radians([180.0, 90.0, 90.0, 0.0])  # two tendons wound by 90 deg: 15.7 mm shorter
    fs = forward_statics_from_servo_angles(design, angles)
    assert fs.status.shape == (24,)
    n_violated = 0
    for k in range(angles.shape[0]):
        assert fs.converged[k], np.degrees(angles[k])
        names = expected_violations(design, fs, k)
        assert fs.binding_at((k,)) == names, (np.degrees(angles[k]), fs.binding_at((k,)), names)
        if names:
            n_violated += 1
            assert fs.status[k] is ForwardStatus.LIMITS_VIOLATED, (np.degrees(angles[k]), names)
        else:
            assert fs.status[k] in (ForwardStatus.OK, ForwardStatus.UNSTABLE), np.degrees(angles[k])
            assert (fs.status[k] is ForwardStatus.OK) == bool(fs.stable[k]), np.degrees(angles[k])
    # Command 0: servo 1 wound and servo 4 unwound by 90 deg (tendon 1 15.7 mm shorter than neutral,
    # tendon 4 15.7 mm longer, l_min is 9 mm below neutral). Tendons 2 and 4 go slack, 1 and 3
    # hold the arc in the plane phi = 0 (symmetry): l_1 = ell + dl - theta r = L_1,
    # l_3 = ell + dl + theta r = L_3, and the dl row gives k_c dl + F_1 + F_3 + m g sin(theta)/theta = 0.
    cmd = tendon_lengths_from_servo_angles(design, angles[0])
    r_t, ell = design.tendon_radius_m, design.backbone_length_m
    theta = (cmd[2] - cmd[0]) / (2 * r_t)
    dl = 0.5 * (cmd[0] + cmd[2]) - ell
    assert fs.configuration[0, 0] == pytest.approx(theta, abs=1e-12)
    assert math.remainder(fs.configuration[0, 1], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert fs.configuration[0, 2] == pytest.approx(dl, abs=1e-14)
    assert list(fs.slack[0]) == [False, True, False, True]
    weight = design.carried_mass_kg * 9.80665 * math.sin(theta) / theta
    assert fs.tensions_N[0, 0] + fs.tensions_N[0, 2] == pytest.approx(-design.axial_stiffness_N_per_m * dl - weight, rel=1e-9)
    assert fs.binding_at((0,))[:3] == ("tension_max[1]", "tension_max[3]", "tendon_length_min[1]")
    assert n_violated >= 1
    assert np.max(fs.tensions_N[0]) > design.tension_max_N  # the reviewer's kind of case


def test_commands_the_servos_cannot_give_are_input_errors(design):
    lo, hi = servo_angle_limits_rad(design)
    for bad in ([hi + 1e-6, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, lo - 1e-6], np.radians([250.0, 90.0, 90.0, -60.0])):
        with pytest.raises(InputError, match="servo range"):
            forward_statics_from_servo_angles(design, bad)
    forward_statics_from_servo_angles(design, [lo, hi, lo, hi])  # the ends of the range are commands
    l_lo, l_hi = commanded_length_limits_m(design)
    assert np.allclose(l_lo, tendon_lengths_from_servo_angles(design, np.full(4, hi)), atol=1e-15)
    assert np.allclose(l_hi, tendon_lengths_from_servo_angles(design, np.full(4, lo)), atol=1e-15)
    for bad in ([0.101, 0.129, 0.129, 0.129], [0.129, 0.129, 0.129, l_hi[3] + 1e-6]):
        with pytest.raises(InputError, match="servos can command"):
            forward_statics_slack(design, bad)
    with pytest.raises(InputError, match="positive"):
        forward_statics_slack(design, [0.129, -0.1, 0.129, 0.129])
    forward_statics_slack(design, np.concatenate([l_lo[:2], l_hi[2:]]))  # the ends are commands


def test_commands_at_round_off_stop_instead_of_halving(preset, rng):
    """A batch of commands stops once every residual is at round-off (no line search at 1e-14).

    Newton converges quadratically, so from the upright start a few iterations reach the
    convergence criterion and one more full step reaches round-off; before the stop rule, commands
    whose residual sat between 1e-14 and 1e-11 kept halving steps for tens of iterations
    (83 on the replay's experiment plan, 25 on this batch; 13 with the stop rule).
    """
    design = preset.replace(backbone_model="constant_curvature")  # elastic tendons, as the replay's plan
    base = ik_solver(design).solve(BendingTarget(math.radians(10.0), 2.0), Load.from_design(design))
    cmd = base.tendon_lengths_m + rng.uniform(-2e-3, 2e-3, size=(60, 4))
    fs = forward_statics_slack(design, cmd, Load.from_design(design, payload_kg=0.8))
    assert np.all(fs.converged) and np.max(fs.residual_norm) <= 1e-11, cmd[~fs.converged]
    assert fs.iterations <= 15, (fs.iterations, cmd)
