"""Inverse statics: known answers, KKT, limits, objectives, targets, methods.

Reference values come from independent computations: the model's numpy statics with finite
differences (KKT), a 2x2 root solve of the model's equilibrium for the payload limit, the
closed-form tendon-length edge, and the IPOPT reference method.
"""

import math

import numpy as np
import pytest
from scipy.optimize import fsolve

from cauto_opt.analysis.ik import (
    BendingTarget,
    IKStatus,
    ImuTiltTarget,
    Method,
    Objective,
    OrientationTarget,
    PositionTarget,
    TargetKind,
    ik_solver,
    inverse_statics,
)
from cauto_opt.analysis.ik.problem import bounds, layout
from cauto_opt.errors import InputError
from cauto_opt.model.backbone import backbone_model_for
from cauto_opt.model.kinematics import tendon_lengths_from_bending_coordinates, transform_from_bending_coordinates
from cauto_opt.model.servo import servo_angles_from_tendon_lengths
from cauto_opt.model.statics import Load, equilibrium_residual

NO_LOAD = Load()


def random_cases(design, rng, count, theta_max_deg=12.0):
    """Seeded (target, load) pairs: bending within most of the workspace, payloads, tilts, wrenches."""
    cases = []
    for _ in range(count):
        target = BendingTarget(math.radians(rng.uniform(0.0, theta_max_deg)), rng.uniform(0.0, 2 * math.pi))
        load = Load.from_design(
            design,
            payload_kg=rng.uniform(0.0, 1.5),
            base_roll_pitch_rad=tuple(rng.uniform(-0.1, 0.1, 2)),
            wrench=np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-0.02, 0.02, 3)]),
        )
        cases.append((target, load))
    return cases


def numeric_constraints(design, kind, x, target_vec, load):
    """g(x) of the IK NLP from the model's numpy/public functions (independent of the CasADi NLP)."""
    n = design.n_tendons
    b, f = x[:4], x[4 : 4 + n]
    res = equilibrium_residual(design, b, f, load) / design.stiffness_diagonal
    assert kind is TargetKind.BENDING
    tgt = b[:2] - target_vec[:2]
    lengths = tendon_lengths_from_bending_coordinates(design, b)
    return np.concatenate([res, tgt, lengths, [b[0] ** 2 + b[1] ** 2]])


@pytest.mark.parametrize("objective", list(Objective))
def test_kkt_conditions_hold(design, rng, objective):
    """Stationarity (finite differences of the model), primal feasibility, dual signs, complementarity."""
    solver = ik_solver(design, TargetKind.BENDING, objective)
    lay = layout(TargetKind.BENDING, objective, backbone_model_for(design))
    lbx, ubx, lbg, ubg = bounds(design, lay)
    n = design.n_tendons
    pre = 3.0
    for target, load in random_cases(design, rng, 6):
        r = solver.solve(target, load, pretension_N=pre)
        assert r.ok, (target, load, r.binding)
        x, lam_x, lam_g = r.x, r.lam_x, r.lam_g
        tv = target.vector(design, load)
        f_t = x[4 : 4 + n]
        if objective is Objective.MIN_SUM_SQUARES:
            grad_f = np.concatenate([np.zeros(4), f_t])
        elif objective is Objective.PRETENSION:
            grad_f = np.concatenate([np.zeros(4), f_t - pre])
        else:
            grad_f = np.concatenate([np.zeros(4), 1e-4 * f_t, [1.0]])

        def g_of(xx, tv=tv, load=load):
            g = numeric_constraints(design, TargetKind.BENDING, xx, tv, load)
            if objective is Objective.MIN_MAX_TENSION:
                g = np.concatenate([g, xx[4 : 4 + n] - xx[4 + n]])
            return g

        g = g_of(x)
        jac = np.zeros((g.size, x.size))
        for j in range(x.size):
            h = 1e-7 * max(1.0, abs(x[j]))
            e = np.zeros(x.size)
            e[j] = h
            jac[:, j] = (g_of(x + e) - g_of(x - e)) / (2 * h)
        stationarity = grad_f + jac.T @ lam_g + lam_x
        assert np.max(np.abs(stationarity)) < 1e-5, (target, load, stationarity)
        assert np.all(g >= lbg - 1e-10) and np.all(g <= ubg + 1e-10)
        assert np.all(x >= lbx - 1e-12) and np.all(x <= ubx + 1e-12)
        # CasADi sign convention: lam > 0 only at an upper bound, lam < 0 only at a lower bound.
        for val, lam, lo, hi in ((g, lam_g, lbg, ubg), (x, lam_x, lbx, ubx)):
            at_hi = np.isclose(val, hi, rtol=0, atol=1e-9)
            at_lo = np.isclose(val, lo, rtol=0, atol=1e-9)
            assert np.all((lam <= 1e-9) | at_hi), (target, lam)
            assert np.all((lam >= -1e-9) | at_lo), (target, lam)


def test_every_tension_at_least_minimum(design, rng):
    for objective in Objective:
        solver = ik_solver(design, objective=objective)
        for target, load in random_cases(design, rng, 10):
            r = solver.solve(target, load, pretension_N=2.0)
            assert r.ok, (target, load)
            assert np.all(r.tensions_N >= design.tension_min_N - 1e-12), (target, load, r.tensions_N)
            assert np.all(r.tensions_N <= design.tension_max_N + 1e-12)


@pytest.mark.parametrize("objective", list(Objective))
def test_straight_unloaded_pose_has_four_equal_tensions(design, objective):
    r = inverse_statics(design, BendingTarget(0.0, 0.0), NO_LOAD, objective=objective, pretension_N=4.0)
    assert r.ok
    assert np.ptp(r.tensions_N) < 1e-9, r.tensions_N
    expected = 4.0 if objective is Objective.PRETENSION else design.tension_min_N  # smallest admissible
    assert r.tensions_N[0] == pytest.approx(expected, abs=1e-9)
    # compression of the backbone by the four tensions: dl = -sum F / k_c
    assert r.configuration[2] == pytest.approx(-4 * expected / design.axial_stiffness_N_per_m, rel=1e-9)
    assert np.allclose(r.tendon_lengths_m, design.backbone_length_m + r.configuration[2], atol=1e-15)


def test_bending_toward_each_tendon_loads_that_tendon(design):
    """Without a load (the claim is false under the default load: see the next two tests)."""
    for i, alpha in enumerate(design.tendon_angles_rad):
        r = inverse_statics(design, BendingTarget(math.radians(8.0), float(alpha)), NO_LOAD)
        assert r.ok
        assert int(np.argmax(r.tensions_N)) == i, r.tensions_N
        assert r.tensions_N[i] > design.tension_min_N + 1.0
        # the tendon pulled is the shortest one (inner side of the bend)
        assert int(np.argmin(r.tendon_lengths_m)) == i


def effective_bending_stiffness(design, load, h=1e-6):
    """d(residual_ux)/d(u_x) of the model's equilibrium at the upright pose, no tension (central FD)."""
    zero = np.zeros(design.n_tendons)
    plus = equilibrium_residual(design, [h, 0.0, 0.0, 0.0], zero, load)[0]
    minus = equilibrium_residual(design, [-h, 0.0, 0.0, 0.0], zero, load)[0]
    return (plus - minus) / (2 * h)


def test_gravity_makes_the_preset_softer_than_neutral(design):
    """Closed form for a constant-curvature backbone: the CoM at height h above the tip of a bent
    backbone of length ell sits at z = ell sin(theta)/theta + h cos(theta) = ell + h - (ell/3 + h)
    theta^2/2 + ..., so gravity adds -m g (h + ell/3) to the bending stiffness. With the revised
    k_b = 2.5 N m/rad and 0.8 kg at 80 mm above a 129 mm backbone it stays positive, with at least
    half of k_b left (docs/assumptions.md); 2.5 kg makes it negative."""
    g = float(np.linalg.norm(Load.from_design(design).gravity_m_s2))
    h, kb = design.carried_com_m[2], design.bending_stiffness_Nm_per_rad
    for mass in (design.carried_mass_kg, 2.5):
        load = Load.from_design(design, payload_kg=mass)
        closed = kb - mass * g * (h + design.backbone_length_m / 3)
        k_eff = effective_bending_stiffness(design, load)
        assert k_eff == pytest.approx(closed, rel=1e-6), (mass, k_eff, closed)
    assert 0.5 * kb <= effective_bending_stiffness(design, Load.from_design(design)) < kb
    assert effective_bending_stiffness(design, Load.from_design(design, payload_kg=2.5)) < 0.0
    assert effective_bending_stiffness(design, NO_LOAD) == pytest.approx(kb, rel=1e-9)


@pytest.mark.parametrize("payload_kg", [0.8, 2.5])
def test_bending_toward_a_tendon_loads_it_unless_gravity_wins(design, payload_kg):
    """Moment balance about the bending axis (virtual work on theta, CoM height
    z_c = (ell + dl) sin(theta)/theta + h cos(theta), dl_i/dtheta = -r, dl_opp/dtheta = +r):
    F_i - F_opp = (k_b theta + m g dz_c/dtheta) / r. Under the preset's 0.8 kg the backbone's
    restoring moment exceeds the load's (k_b - m g (h + ell/3) > 0, test above): the tendon bent
    toward pulls and the opposite one stays at F_min. Under 2.5 kg the effective stiffness is
    negative: the load's moment wins at every bend and the far tendon holds the torso back."""
    load = Load.from_design(design, payload_kg=payload_kg)
    gravity_wins = effective_bending_stiffness(design, load) < 0.0
    assert gravity_wins == (payload_kg > 2.0)
    g = float(np.linalg.norm(load.gravity_m_s2))
    h, r_t, theta = design.carried_com_m[2], design.tendon_radius_m, math.radians(8.0)
    for i, alpha in enumerate(design.tendon_angles_rad):
        opp = (i + 2) % 4
        r = inverse_statics(design, BendingTarget(theta, float(alpha)), load)
        assert r.ok, (i, r.binding)
        puller, idle = (opp, i) if gravity_wins else (i, opp)
        assert int(np.argmax(r.tensions_N)) == puller, (i, r.tensions_N)
        assert f"tension_min[{idle + 1}]" in r.active, (i, r.active)  # 1-based tendon number
        length = design.backbone_length_m + r.configuration[2]
        dz = length * (theta * math.cos(theta) - math.sin(theta)) / theta**2 - h * math.sin(theta)
        expected = (design.bending_stiffness_Nm_per_rad * theta + load.mass_kg * g * dz) / r_t
        assert r.tensions_N[i] - r.tensions_N[opp] == pytest.approx(expected, abs=1e-9), (i, r.tensions_N, expected)


def test_targets_just_inside_and_outside_tendon_stroke(design):
    """Edge of the tendon stroke in closed form (no load, phi = 0).

    Equilibrium rows: k_b theta = r (F_1 - F_3) and k_c dl = -sum F, with F_2 = F_3 = F_4 = F_min
    (least squares); the edge is l_1 = ell + dl - theta r = l_min, hence
    theta_edge = (ell - l_min - 4 F_min / k_c) / (r + k_b / (r k_c)).
    """
    d = design.replace(bending_angle_max_deg=25.0)  # let the stroke, not the angle limit, bind
    solver = ik_solver(d)
    kb, kc, r_t = d.bending_stiffness_Nm_per_rad, d.axial_stiffness_N_per_m, d.tendon_radius_m
    theta = (d.backbone_length_m - d.tendon_length_min_m - 4 * d.tension_min_N / kc) / (r_t + kb / (r_t * kc))
    inside = solver.solve(BendingTarget(theta - 1e-6, 0.0), NO_LOAD)
    outside = solver.solve(BendingTarget(theta + 1e-6, 0.0), NO_LOAD)
    assert inside.ok and inside.binding == ()
    assert inside.tendon_lengths_m[0] >= d.tendon_length_min_m
    assert outside.status is IKStatus.INFEASIBLE
    assert "tendon_length_min[1]" in outside.binding  # tendon 1 (1-based, like the paper)
    assert np.all(np.isnan(outside.tensions_N))  # no silent clamping: nothing returned unless asked
    nearest = solver.solve(BendingTarget(theta + 1e-3, 0.0), NO_LOAD, nearest=True)
    assert nearest.status is IKStatus.INFEASIBLE and nearest.nearest
    assert nearest.tendon_lengths_m[0] == pytest.approx(d.tendon_length_min_m, abs=1e-9)
    assert nearest.configuration[0] < theta + 1e-3
    assert "tendon_length_min[1]" in nearest.active


def test_constraint_labels_number_the_tendons_from_one(design):
    """Bending past the stroke toward tendon k (1..4) names ``tendon_length_min[k]``, as in the paper.

    The edge angle is the closed form of the previous test (the same for every tendon by symmetry).
    """
    from cauto_opt.analysis.ik.problem import constraint_names, tendon_label

    assert tendon_label("tension_min", 0) == "tension_min[1]"
    assert constraint_names(4)["tension_max"] == tuple(f"tension_max[{k}]" for k in (1, 2, 3, 4))
    d = design.replace(bending_angle_max_deg=25.0)
    kb, kc, r_t = d.bending_stiffness_Nm_per_rad, d.axial_stiffness_N_per_m, d.tendon_radius_m
    edge = (d.backbone_length_m - d.tendon_length_min_m - 4 * d.tension_min_N / kc) / (r_t + kb / (r_t * kc))
    solver = ik_solver(d)
    for k, alpha in enumerate(d.tendon_angles_rad, start=1):
        r = solver.solve(BendingTarget(edge + 1e-4, float(alpha)), NO_LOAD)
        assert r.status is IKStatus.INFEASIBLE, k
        assert r.binding == (f"tendon_length_min[{k}]",), (k, r.binding)
        near = solver.solve(BendingTarget(edge + 1e-4, float(alpha)), NO_LOAD, nearest=True)
        assert f"tendon_length_min[{k}]" in near.active, (k, near.active)


def test_payload_just_below_and_above_what_tension_max_can_hold(design):
    """Limit payload from the model's equilibrium (2x2 root solve), bending 10 deg toward tendon 1.

    Under gravity (k_b < m g h) the opposite tendon 3 holds the load: F_3 = F_max, F_1 = F_min.
    Tendons 2 and 4 add no moment, but their tension compresses the backbone and shortens the
    gravity lever, so near the limit the IK raises them until the inner tendon 1 reaches its
    minimum length (found while writing this test; the limit with F_2 = F_4 = F_min is about
    0.1 % lower). Hence at the limit dl = l_min - ell + theta r, and the ux and dl equilibrium rows
    give (m, F_2 = F_4). Just below the limit the active set is {F_1 = F_min, F_3 = F_max}; a second
    2x2 root solve of the model's equilibrium in (F_2 = F_4, dl) at that mass is the reference for
    the IK tensions and elongation, to the accuracy the solver reaches (1e-9 N, 1e-12 m).
    """
    theta = math.radians(10.0)
    fmin, fmax = design.tension_min_N, design.tension_max_N
    dl = design.tendon_length_min_m - design.backbone_length_m + theta * design.tendon_radius_m

    def rows(v):
        mass, f24 = v
        load = Load.from_design(design, payload_kg=mass)
        r = equilibrium_residual(design, [theta, 0.0, dl, 0.0], [fmin, f24, fmax, f24], load)
        return [r[0], r[2] * 1e-2]

    m_lim, f24 = fsolve(rows, [8.0, 5.0], xtol=1e-13)
    resid = equilibrium_residual(design, [theta, 0.0, dl, 0.0], [fmin, f24, fmax, f24], Load.from_design(design, payload_kg=m_lim))
    assert np.max(np.abs(resid)) < 1e-9  # by symmetry the other two rows vanish too
    assert fmin < f24 < fmax
    m_below = m_lim * (1 - 1e-6)
    load_below = Load.from_design(design, payload_kg=m_below)

    def rows_below(v):
        f, d = v
        r = equilibrium_residual(design, [theta, 0.0, d, 0.0], [fmin, f, fmax, f], load_below)
        return [r[0], r[2] * 1e-2]

    f24_below, dl_below = fsolve(rows_below, [f24, dl], xtol=1e-14)
    solver = ik_solver(design)
    target = BendingTarget(theta, 0.0)
    below = solver.solve(target, load_below)
    above = solver.solve(target, Load.from_design(design, payload_kg=m_lim * (1 + 1e-6)))
    assert below.ok
    assert {"tension_min[1]", "tension_max[3]"} <= set(below.active), below.active
    assert abs(below.tensions_N[2] - fmax) < 1e-9, below.tensions_N  # tendon 3 at F_max
    assert abs(below.tensions_N[0] - fmin) < 1e-9, below.tensions_N
    expected = np.array([fmin, f24_below, fmax, f24_below])
    assert np.max(np.abs(below.tensions_N - expected)) < 1e-9, (below.tensions_N, expected)
    assert abs(below.configuration[2] - dl_below) < 1e-12, (below.configuration, dl_below)
    assert above.status is IKStatus.INFEASIBLE
    assert "tension_max[3]" in above.binding, above.binding  # tendon 3 (1-based)


def test_beyond_bending_limit_is_reported(design):
    r = inverse_statics(design, BendingTarget(math.radians(20.0), 1.0), NO_LOAD, nearest=True)
    assert r.status is IKStatus.INFEASIBLE
    assert "bending_angle_max" in r.binding
    assert r.configuration[0] <= design.bending_angle_max_rad + 1e-9


@pytest.mark.parametrize("objective", list(Objective))
def test_methods_agree_with_ipopt_reference(design, rng, objective):
    """SQP (and compiled SQP) against IPOPT on seeded targets: tensions and lengths within 1e-6."""
    methods = [Method.SQP]
    from cauto_opt.analysis.ik.codegen import c_compiler

    if c_compiler() is not None and objective in (Objective.MIN_SUM_SQUARES, Objective.PRETENSION):
        methods.append(Method.COMPILED)
    ref = ik_solver(design, objective=objective, method=Method.IPOPT)
    for target, load in random_cases(design, rng, 5):
        r_ref = ref.solve(target, load, pretension_N=3.0)
        assert r_ref.ok and r_ref.method is Method.IPOPT
        for m in methods:
            r = ik_solver(design, objective=objective, method=m).solve(target, load, pretension_N=3.0)
            assert r.ok and r.method is m, (m, target, load)  # the fast path itself, no fallback
            assert np.max(np.abs(r.tensions_N - r_ref.tensions_N)) < 1e-6, (m, target, load)
            assert np.max(np.abs(r.tendon_lengths_m - r_ref.tendon_lengths_m)) < 1e-6 * 1e-3, (m, target, load)


def test_min_max_objective_lowers_the_largest_tension(design, rng):
    for target, load in random_cases(design, rng, 5):
        a = inverse_statics(design, target, load, objective=Objective.MIN_SUM_SQUARES)
        b = inverse_statics(design, target, load, objective=Objective.MIN_MAX_TENSION)
        assert a.ok and b.ok
        assert np.max(b.tensions_N) <= np.max(a.tensions_N) + 1e-9
        assert np.sum(a.tensions_N**2) <= np.sum(b.tensions_N**2) + 1e-9


def test_servo_angles_follow_the_servo_model(design, rng):
    for target, load in random_cases(design, rng, 3):
        r = inverse_statics(design, target, load)
        assert np.allclose(r.servo_angles_rad, servo_angles_from_tendon_lengths(design, r.tendon_lengths_m), atol=0)


def test_orientation_and_position_targets_reproduce_a_bending_solution(design, rng):
    """The pose of a bending solution (model FK) as an orientation or position target gives it back.

    The reference uses the pretension objective so that every tension is strictly inside its
    bounds. (With min sum F^2 the bending solution typically has two tensions at F_min; fixing in
    addition dphi (orientation) or dl (position) leaves a one-parameter family of tensions for four
    equilibrium rows, and that family can touch the bounds only at the reference point itself:
    a feasible set of one point, where the multipliers are unbounded and the solver reports the
    marginal bounds as binding. That happened for a seeded case once the base-tilt convention
    changed.)
    """
    pre = 10.0
    for target, load in random_cases(design, rng, 6):
        ref = inverse_statics(design, target, load, objective=Objective.PRETENSION, pretension_N=pre)
        assert ref.ok, (target, load, ref.binding)
        assert np.all(ref.tensions_N > design.tension_min_N + 0.1), (target, load, ref.tensions_N)  # interior
        assert np.all(ref.tensions_N < design.tension_max_N - 0.1), (target, load, ref.tensions_N)
        tf = transform_from_bending_coordinates(design, ref.bending_coordinates)
        for tgt in (OrientationTarget(tf[:3, :3]), PositionTarget(tf[:3, 3])):
            r = inverse_statics(design, tgt, load, objective=Objective.PRETENSION, pretension_N=pre)
            assert r.ok, (tgt, target, load, r.binding)
            assert np.max(np.abs(r.bending_coordinates - ref.bending_coordinates)) < 1e-9, (tgt, target, load)
            assert np.max(np.abs(r.tensions_N - ref.tensions_N)) < 1e-6, (tgt, target, load)


def test_imu_tilt_target_gives_the_measured_gravity_direction(design):
    """The IK pose, seen from the world, has the target roll and pitch in the Z-Y-X (IMU) convention.

    Independent reference: scipy's intrinsic Z-Y-X Euler angles (yaw, pitch, roll). The world
    orientation of {S} is R_base R_S0_S (R_base from the model's base tilt, itself tested against
    scipy in test_statics.py); its yaw is free, its pitch and roll are the target. Roll and pitch
    are both nonzero, where the Z-Y-X and X-Y orders differ at first order in roll * pitch.
    """
    from scipy.spatial.transform import Rotation

    base = (0.05, -0.03)
    load = Load.from_design(design, base_roll_pitch_rad=base)
    r_base = Rotation.from_euler("ZYX", [0.0, base[1], base[0]]).as_matrix()
    for roll_deg, pitch_deg in [(4.0, -6.0), (-7.0, 5.0), (0.0, 3.0), (8.0, 8.0)]:
        roll, pitch = math.radians(roll_deg), math.radians(pitch_deg)
        r = inverse_statics(design, ImuTiltTarget(roll, pitch), load)
        assert r.ok, (roll_deg, pitch_deg, r.binding)
        rot = transform_from_bending_coordinates(design, r.bending_coordinates)[:3, :3]
        world = r_base @ rot
        _yaw, pitch_got, roll_got = Rotation.from_matrix(world).as_euler("ZYX")
        assert roll_got == pytest.approx(roll, abs=1e-9), (roll_deg, pitch_deg, roll_got, pitch_got)
        assert pitch_got == pytest.approx(pitch, abs=1e-9), (roll_deg, pitch_deg, roll_got, pitch_got)
        # the same statement on the gravity direction seen in {S}
        g0 = np.asarray(load.gravity_m_s2) / np.linalg.norm(load.gravity_m_s2)
        expected = Rotation.from_euler("ZYX", [0.0, pitch, roll]).as_matrix().T @ np.array([0.0, 0.0, -1.0])
        assert np.max(np.abs(rot.T @ g0 - expected)) < 1e-9, (roll_deg, pitch_deg, rot.T @ g0, expected)


def test_batch_matches_scalar_solves(design, rng):
    solver = ik_solver(design)
    cases = random_cases(design, rng, 8)
    load = cases[0][1]
    targets = [t for t, _ in cases] + [BendingTarget(math.radians(30.0), 0.0)]
    batch = solver.solve_batch(targets, load)
    for i, t in enumerate(targets):
        r = solver.solve(t, load)
        assert batch.ok[i] == r.ok
        if r.ok:
            assert np.allclose(batch.tensions_N[i], r.tensions_N, atol=1e-9, rtol=0)
            assert np.allclose(batch.configuration[i], r.configuration, atol=1e-12, rtol=0)
    assert batch.failed == (len(targets) - 1,)


def test_warm_start_gives_the_same_solution(design):
    solver = ik_solver(design)
    a = solver.solve(BendingTarget(math.radians(9.0), 0.3))
    b = solver.solve(BendingTarget(math.radians(9.1), 0.31), warm_start=a)
    c = solver.solve(BendingTarget(math.radians(9.1), 0.31))
    assert b.ok and np.allclose(b.x, c.x, atol=1e-10, rtol=0)


def test_bad_input_is_an_input_error(design):
    with pytest.raises(InputError):
        BendingTarget(float("nan"), 0.0)
    with pytest.raises(InputError):
        OrientationTarget(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InputError):
        ik_solver(design, objective=Objective.PRETENSION).solve(BendingTarget(0.1, 0.0))  # no pretension
    with pytest.raises(InputError):
        ik_solver(design).solve(PositionTarget([0.0, 0.0, 0.129]))  # wrong kind for this solver


#: Pretension of the known-answer cases: F_pre - k_b theta / (2 r) stays above F_min at 7 deg
#: (6 - 4.49 N for the preset), so no tension bound is active and the closed form holds.
KNOWN_PRETENSION_N = 6.0


def known_bending_case(design, theta, i, objective, pretension=KNOWN_PRETENSION_N):
    """Problem factory with a closed-form answer: no load, bending theta toward tendon i.

    Equilibrium rows (model convention l_i = ell + dl - theta r cos(phi - alpha_i - dphi)):
    k_b theta = r (F_i - F_opp), F_left = F_right, k_c dl = -sum F, dphi = 0. The objectives then
    give F_i = F_opp + c with c = k_b theta / r and F_opp = F_left = F_right = F_min (least squares,
    min-max), or F_i = F_pre + c/2, F_opp = F_pre - c/2, F_left = F_right = F_pre (pretension).
    Returns (target, expected tensions, expected dl).
    """
    fmin = design.tension_min_N
    c = design.bending_stiffness_Nm_per_rad * theta / design.tendon_radius_m
    opp, left, right = (i + 2) % 4, (i + 1) % 4, (i + 3) % 4
    f = np.zeros(4)
    if objective is Objective.PRETENSION:
        f[i], f[opp], f[left], f[right] = pretension + c / 2, pretension - c / 2, pretension, pretension
        assert f[opp] > fmin, "no tension bound may be active for this closed form"
    else:
        f[i], f[opp], f[left], f[right] = fmin + c, fmin, fmin, fmin
    dl = -np.sum(f) / design.axial_stiffness_N_per_m
    return BendingTarget(theta, float(design.tendon_angles_rad[i])), f, dl


@pytest.mark.parametrize("method", [Method.SQP, Method.IPOPT, Method.COMPILED])
@pytest.mark.parametrize("objective", list(Objective))
def test_known_answers_for_every_method(design, method, objective):
    from cauto_opt.analysis.ik.codegen import c_compiler

    if method is Method.COMPILED and (c_compiler() is None or objective is Objective.MIN_MAX_TENSION):
        pytest.skip("compiled variant tested for the Newton path's objectives only (compile time)")
    solver = ik_solver(design, objective=objective, method=method)
    tol = 1e-7 if method is Method.IPOPT else 1e-9
    for i in range(4):
        target, f_expected, dl_expected = known_bending_case(design, math.radians(7.0), i, objective, KNOWN_PRETENSION_N)
        r = solver.solve(target, NO_LOAD, pretension_N=KNOWN_PRETENSION_N)
        assert r.ok, (method, objective, i)
        tol_f = tol
        assert np.max(np.abs(r.tensions_N - f_expected)) < tol_f, (method, objective, i, r.tensions_N, f_expected)
        assert abs(r.configuration[2] - dl_expected) < tol_f / design.axial_stiffness_N_per_m * 4
        assert abs(r.configuration[3]) < 1e-12
