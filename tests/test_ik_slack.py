"""Forward statics with slack tendons, and the IK -> forward statics round trip (issue 3)."""

import math

import numpy as np
import pytest

from cauto_opt.analysis.ik import BendingTarget, ik_solver
from cauto_opt.analysis.ik.slack_statics import forward_statics_from_servo_angles, forward_statics_slack
from cauto_opt.errors import InputError
from cauto_opt.model.kinematics import tendon_length_jacobian, tendon_lengths_from_bending_coordinates
from cauto_opt.model.servo import servo_angles_from_tendon_lengths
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


def test_loose_tendons_under_gravity_settle_in_a_stable_pose(design):
    """Every command longer than the loaded straight pose: upright is an unstable equilibrium."""
    fs = forward_statics_slack(design, np.full(4, design.backbone_length_m + 1e-3), Load.from_design(design))
    assert fs.converged and fs.stable
    assert fs.configuration[0] > 0.0  # it leans until tendons catch it
    assert 1 <= np.count_nonzero(~fs.slack) <= 3
    upright = forward_statics_slack(
        design, np.full(4, design.backbone_length_m + 1e-3), Load.from_design(design), initial_configuration=np.zeros(4)
    )
    assert upright.converged and not upright.stable and np.all(upright.slack)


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
