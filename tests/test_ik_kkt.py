"""Newton on the KKT conditions in C (Method.COMPILED, constant-curvature model) against the SQP.

The reference is the in-process CasADi SQP of the same NLP (a different algorithm: sqpmethod with
qrqp on the full problem); the Newton path must give the same status, binding and active
constraints on every target, and the same tensions and tendon lengths within 1e-9 wherever the
target is reached. Every seeded case prints its inputs when it fails.
"""

import logging
import math

import numpy as np
import pytest

from cauto_opt.analysis.ik import (
    BendingTarget,
    ImuTiltTarget,
    Method,
    Objective,
    OrientationTarget,
    PositionTarget,
    TargetKind,
    ik_solver,
)
from cauto_opt.analysis.ik.codegen import c_compiler
from cauto_opt.analysis.ik.kkt_c import REASONS
from cauto_opt.analysis.ik.method import default_method
from cauto_opt.model.backbone import backbone_model_for
from cauto_opt.model.kinematics import transform_from_bending_coordinates
from cauto_opt.model.statics import Load

needs_compiler = pytest.mark.skipif(c_compiler() is None, reason="no C compiler on this machine")

SEED = 20261216
#: Two runs of the same NLP to its tolerances (the bench's agreement tolerance) [N, m].
SAME_TOL = 1e-9


def _case(design, rng, theta_max_deg):
    theta = math.radians(rng.uniform(0.0, theta_max_deg))
    phi = rng.uniform(0.0, 2.0 * math.pi)
    payload = rng.uniform(0.0, 1.5)
    tilt = tuple(float(v) for v in rng.uniform(-0.15, 0.15, 2))
    wrench = np.concatenate([rng.uniform(-1.0, 1.0, 3), rng.uniform(-0.02, 0.02, 3)])
    load = Load.from_design(design, payload_kg=payload, base_roll_pitch_rad=tilt, wrench=wrench)
    return BendingTarget(theta, phi), load, dict(theta_deg=math.degrees(theta), phi_rad=phi, payload_kg=payload, tilt_rad=tilt, wrench=wrench.tolist())


def _compare(a, b):
    """'' when the compiled result ``a`` and the SQP result ``b`` agree, else what differs."""
    if a.status is not b.status or a.binding != b.binding or a.active != b.active:
        return f"status/binding/active {a.status} {a.binding} {a.active} vs {b.status} {b.binding} {b.active}"
    if a.ok or b.nearest:
        df = float(np.max(np.abs(a.tensions_N - b.tensions_N)))
        dl = float(np.max(np.abs(a.tendon_lengths_m - b.tendon_lengths_m)))
        if not (df <= SAME_TOL and dl <= SAME_TOL):
            return f"tensions differ by {df:.3g} N, lengths by {dl:.3g} m"
        if not np.array_equal(a.servo_angles_rad >= 0.0, b.servo_angles_rad >= 0.0):
            return "servo range check differs"
    return ""


def _run(design, objective, count, theta_max_deg, seed, pretension=None):
    rng = np.random.default_rng(seed)
    fast = ik_solver(design, TargetKind.BENDING, objective, Method.COMPILED)
    ref = ik_solver(design, TargetKind.BENDING, objective, Method.SQP)
    assert fast._compiled.newton
    failures, reasons, statuses = [], {}, {}
    for k in range(count):
        target, load, inputs = _case(design, rng, theta_max_deg)
        a = fast.solve(target, load, pretension_N=pretension)
        reason = fast._compiled.last_reason
        b = ref.solve(target, load, pretension_N=pretension)
        why = _compare(a, b)
        if why:
            failures.append(f"seed {seed} case {k}: {inputs}: {why}")
        reasons[reason] = reasons.get(reason, 0) + 1
        key = (b.status.value, "tension_max" in "".join(b.active + b.binding))
        statuses[key] = statuses.get(key, 0) + 1
        if a.ok:
            assert a.method is Method.COMPILED and (reason == 0 or reason in REASONS), (inputs, reason)
    return failures, reasons, statuses


@needs_compiler
@pytest.mark.parametrize("which", ["design", "preset"])
def test_newton_equals_the_sqp_on_1200_seeded_targets(request, which):
    """1,200 seeded bending targets under random payloads, base tilts and wrenches, a fifth beyond
    the workspace (bending or tendon-length limit): same status, binding, active set and solution;
    for the idealised design and the preset as shipped (vertebra weights, elastic tendons)."""
    design = request.getfixturevalue(which)
    failures, reasons, statuses = _run(design, Objective.MIN_SUM_SQUARES, 1200, 16.5, SEED)
    assert not failures, f"{len(failures)} disagreements, first: " + "\n".join(failures[:5])
    ok = statuses.get(("ok", False), 0) + statuses.get(("ok", True), 0)
    assert ok >= 800 and statuses.get(("infeasible", False), 0) >= 100, statuses  # both kinds covered
    # the Newton path itself answers the reachable targets (the SQP is the rare exception)
    assert reasons.get(0, 0) >= 0.98 * ok, (reasons, statuses)


@needs_compiler
def test_newton_at_the_upper_tension_bound_and_beyond(design):
    """A low tension limit (F_max 6 N): random loaded targets, and targets on the tension border
    itself (bisected to 1e-12 rad: the last reachable one holds a tendon at F_max, active
    ``tension_max``; the next is infeasible with ``tension_max`` binding): same answers as the SQP."""
    low = design.replace(tension_max_N=6.0)
    failures, _, statuses = _run(low, Objective.MIN_SUM_SQUARES, 300, 14.0, SEED + 1)
    assert not failures, f"{len(failures)} disagreements, first: " + "\n".join(failures[:5])
    assert statuses.get(("infeasible", True), 0) >= 20, statuses  # targets that need more than F_max
    fast = ik_solver(low, method=Method.COMPILED)
    ref = ik_solver(low, method=Method.SQP)
    load = Load.from_design(low)
    rng = np.random.default_rng(SEED + 5)
    at_bound = 0
    for phi in rng.uniform(0.0, 2.0 * math.pi, 6):
        lo, hi = 0.0, math.radians(14.0)
        assert ref.solve(BendingTarget(lo, phi), load).ok and not ref.solve(BendingTarget(hi, phi), load).ok, phi
        while hi - lo > 1e-12:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if fast.solve(BendingTarget(mid, phi), load).ok else (lo, mid)  # checked below
        for theta in (lo, hi):
            a, b = fast.solve(BendingTarget(theta, phi), load), ref.solve(BendingTarget(theta, phi), load)
            why = _compare(a, b)
            assert not why, (f"seed {SEED + 5}", theta, phi, why)
        inside = fast.solve(BendingTarget(lo, phi), load)
        outside = fast.solve(BendingTarget(hi, phi), load)
        assert not outside.ok and any(s.startswith("tension_max") for s in outside.binding), (phi, outside.binding)
        at_bound += any(s.startswith("tension_max") for s in inside.active)
    assert at_bound >= 4, at_bound  # the border cases really reach the bound


@needs_compiler
def test_newton_pretension_objective_equals_the_sqp(design):
    """Objective.PRETENSION (every tendon taut, or the slack side at F_min: Newton with the Hessian
    or the square system) on 400 seeded loaded targets: the result equals the SQP's."""
    failures, reasons, statuses = _run(design, Objective.PRETENSION, 400, 15.5, SEED + 2, pretension=3.0)
    assert not failures, f"{len(failures)} disagreements, first: " + "\n".join(failures[:5])
    ok = statuses.get(("ok", False), 0) + statuses.get(("ok", True), 0)
    assert ok >= 250 and reasons.get(0, 0) >= 0.98 * ok, (reasons, statuses)


@needs_compiler
@pytest.mark.parametrize("kind, newton_min", [(TargetKind.IMU_TILT, 30), (TargetKind.ORIENTATION, 0), (TargetKind.POSITION, 0)])
def test_newton_other_target_kinds_equal_the_sqp(design, kind, newton_min):
    """IMU tilt targets take the Newton path; orientation and position targets near reachable poses
    the generated SQP alone (kkt_c.NEWTON_KINDS): the same answers as the in-process SQP."""
    rng = np.random.default_rng(SEED + 3)
    fast = ik_solver(design, kind, Objective.MIN_SUM_SQUARES, Method.COMPILED)
    ref = ik_solver(design, kind, Objective.MIN_SUM_SQUARES, Method.SQP)
    bending = ik_solver(design, method=Method.SQP)
    assert fast._compiled.newton is (newton_min > 0)
    newton = 0
    for k in range(60):
        theta, phi = math.radians(rng.uniform(0.5, 12.0)), rng.uniform(0.0, 2.0 * math.pi)
        load = Load.from_design(design, payload_kg=rng.uniform(0.0, 1.0))
        pose = transform_from_bending_coordinates(design, bending.solve(BendingTarget(theta, phi), load).bending_coordinates)
        if kind is TargetKind.ORIENTATION:  # the pose's own twist, or a slightly different one
            twist = rng.choice([0.0, rng.uniform(-1e-3, 1e-3)])
            rz = np.array([[math.cos(twist), -math.sin(twist), 0.0], [math.sin(twist), math.cos(twist), 0.0], [0.0, 0.0, 1.0]])
            target = OrientationTarget(pose[:3, :3] @ rz)
        elif kind is TargetKind.IMU_TILT:
            target = ImuTiltTarget(rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15))
        else:
            target = PositionTarget(pose[:3, 3] + rng.uniform(-2e-4, 2e-4, 3))
        a = fast.solve(target, load)
        newton += fast._compiled.last_reason == 0
        b = ref.solve(target, load)
        why = _compare(a, b)
        assert not why, (f"seed {SEED + 3} case {k}", kind, theta, phi, why)
    assert newton >= newton_min, newton


@needs_compiler
def test_newton_degenerate_targets(design):
    """Straight pose (every tendon at F_min) and directions exactly at a tendon (one tendon pulls,
    its neighbours stay at F_min): Newton answers them, with the SQP's answer."""
    fast = ik_solver(design, method=Method.COMPILED)
    ref = ik_solver(design, method=Method.SQP)
    targets = [BendingTarget(0.0, 0.0), BendingTarget(0.0, 1.0)] + [
        BendingTarget(math.radians(th), float(a)) for th in (0.5, 6.0, 13.0) for a in design.tendon_angles_rad
    ]
    for load in (Load.from_design(design), Load.from_design(design, payload_kg=0.0)):
        for t in targets:
            a = fast.solve(t, load)
            assert fast._compiled.last_reason == 0, (t, REASONS.get(fast._compiled.last_reason))
            b = ref.solve(t, load)
            assert not _compare(a, b), (t, _compare(a, b))
    straight = fast.solve(targets[0], Load.from_design(design))
    # closed form: no moment to hold, every tendon at F_min (to round-off of the equilibrium rows)
    assert np.max(np.abs(straight.tensions_N - design.tension_min_N)) < 1e-12, straight.tensions_N


@needs_compiler
def test_warm_start_keeps_the_newton_path(design):
    """A servo loop: each target starts from the previous solution (its active set); same answers."""
    fast = ik_solver(design, method=Method.COMPILED)
    ref = ik_solver(design, method=Method.SQP)
    load = Load.from_design(design)
    prev = None
    for k in range(50):
        t = BendingTarget(math.radians(8.0 + 2.0 * math.sin(0.2 * k)), 0.15 * k)
        a = fast.solve(t, load, warm_start=prev)
        assert fast._compiled.last_reason == 0, (k, REASONS.get(fast._compiled.last_reason))
        assert not _compare(a, ref.solve(t, load)), k
        prev = a


@needs_compiler
@pytest.mark.parametrize("objective", [Objective.MIN_SUM_SQUARES, Objective.PRETENSION])
def test_wrong_warm_start_active_sets_are_corrected(design, objective):
    """Warm starts from the solution of another, random target: its active set is usually wrong
    for this one, so the bound multipliers change sign and the active-set steps must correct it
    (or hand the target to the SQP); the answer equals the SQP's cold solve."""
    seed = SEED + 6
    rng = np.random.default_rng(seed)
    fast = ik_solver(design, TargetKind.BENDING, objective, Method.COMPILED)
    ref = ik_solver(design, TargetKind.BENDING, objective, Method.SQP)
    pre = 3.0 if objective is Objective.PRETENSION else None
    corrected = 0
    for k in range(300):
        start, _, _ = _case(design, rng, 14.0)
        target, load, inputs = _case(design, rng, 14.0)
        warm = fast.solve(start, load, pretension_N=pre)
        if not warm.ok:
            continue
        a = fast.solve(target, load, pretension_N=pre, warm_start=warm)
        b = ref.solve(target, load, pretension_N=pre)
        why = _compare(a, b)
        assert not why, (f"seed {seed} case {k}: start {start}, target {inputs}", why)
        corrected += a.ok and fast._compiled.last_reason == 0 and a.active != warm.active
    assert corrected >= 50, corrected  # Newton itself corrected that many active sets


@needs_compiler
def test_batch_equals_single_solves(design):
    rng = np.random.default_rng(SEED + 4)
    fast = ik_solver(design, method=Method.COMPILED)
    targets = [BendingTarget(math.radians(rng.uniform(0.0, 16.0)), rng.uniform(0.0, 6.3)) for _ in range(100)]
    load = Load.from_design(design)
    batch = fast.solve_batch(targets, load)
    for i, t in enumerate(targets):
        r = fast.solve(t, load)
        assert batch.ok[i] == r.ok, (SEED + 4, i, t)
        if r.ok:
            assert np.array_equal(batch.tensions_N[i], r.tensions_N), (SEED + 4, i, t)


def test_default_method_is_compiled_where_a_compiler_exists(design, monkeypatch, caplog):
    """Default: COMPILED with a compiler (constant-curvature model), SQP without one, SQP with a
    warning when the build fails (an explicit COMPILED raises, tests/test_compile_cache.py)."""
    import cauto_opt.model.compile_cache as cc

    model = backbone_model_for(design)
    assert default_method(model) is (Method.COMPILED if c_compiler() is not None else Method.SQP)
    chain = backbone_model_for(design.replace(backbone_model="vertebrae", vertebra_count=4))
    assert default_method(chain) is Method.SQP  # its compiled statics take minutes to build
    monkeypatch.setattr(cc, "find_compiler", lambda: None)
    assert default_method(model) is Method.SQP
    ik_solver.cache_clear()
    assert ik_solver(design).method is Method.SQP
    monkeypatch.undo()
    if c_compiler() is None:
        return
    ik_solver.cache_clear()
    solver = ik_solver(design)
    assert solver.method is Method.COMPILED and solver.solve(BendingTarget(0.1, 0.2)).method is Method.COMPILED


@needs_compiler
def test_default_falls_back_to_sqp_when_the_build_fails(design, monkeypatch, tmp_path, caplog):
    import cauto_opt.model.compile_cache as cc

    monkeypatch.setenv(cc.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setenv("CC", "false")
    cc.clear_memo()
    ik_solver.cache_clear()
    try:
        with caplog.at_level(logging.WARNING):
            solver = ik_solver(design)
        assert solver.method is Method.SQP and "using Method.SQP" in caplog.text
        assert solver.solve(BendingTarget(0.1, 0.2)).ok
    finally:
        ik_solver.cache_clear()
        cc.clear_memo()
