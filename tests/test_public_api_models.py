"""Every public function that takes a design answers for the design's backbone model, or refuses it by name.

The models are those of ``MODEL_REGISTRY`` (the vertebra chain with N = 4 disks, a small chain);
the functions are the names of ``cauto_opt.__all__`` whose signature takes a design. Each has a
check in ``CHECKS`` (a new public function that takes a design and has none fails
``test_every_public_design_function_is_checked``) that compares its answer with the model's own
path: :meth:`BackboneModel.kinematics` evaluated by ``evaluate_numpy`` at the model's uniform shape
(what a configuration means for the chain, :mod:`cauto_opt.model.kinematics`), finite differences of
that map for the Jacobians, and the model's forward statics for the equilibria, at seeded random
poses that include theta = 30 deg. A function that cannot answer for a model must raise an
InputError naming the model and the function.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import cauto_opt
from cauto_opt.analysis.trajectory.model_maps import coordinates as uniform_coordinates
from cauto_opt.errors import InputError
from cauto_opt.model.backbone import MODEL_REGISTRY, backbone_model_for, evaluate_numpy, parse_model_spec
from cauto_opt.model.design import PRESETS, Design
from cauto_opt.model.kinematics import Evaluator, bending_coordinates_from_configuration

#: Vertebra disks of the chain under test (small: cheap to build and evaluate).
N_DISKS = 4
#: Seeded random configurations per model (plus the straight pose and theta = 30 deg).
N_POSES = 6
THETA_30 = math.radians(30.0)


def _design(name: str) -> Design:
    return PRESETS["larmbot"].replace(backbone_model=name, vertebra_count=N_DISKS)


MODEL_NAMES = tuple(MODEL_REGISTRY)
DESIGNS = {name: _design(name) for name in MODEL_NAMES}


def _poses(rng: np.random.Generator) -> np.ndarray:
    """Configurations (theta, phi, dl, dphi): the straight pose, theta = 30 deg, seeded random ones."""
    rand = np.stack(
        [rng.uniform(0.0, 0.55, N_POSES), rng.uniform(0.0, 2 * np.pi, N_POSES), rng.uniform(-1e-3, 1e-3, N_POSES), rng.uniform(-0.1, 0.1, N_POSES)],
        axis=-1,
    )
    q = np.vstack([[0.0, 0.0, 0.0, 0.0], [THETA_30, 0.4, 0.0, 0.0], rand])
    print("configurations (theta, phi, dl, dphi):", q.tolist())
    return q


# ------------------------------------------------------------------------------ the model's own path
def _model_fk(design: Design, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose (..., 4, 4) and tendon lengths (..., n) of the design's model at its coordinates (..., nq)."""
    model = backbone_model_for(design)
    coords = np.asarray(coords, float)
    kin = evaluate_numpy(model, coords, model.parameter_vector(design))
    lead = coords.shape[:-1]
    t = np.zeros(lead + (4, 4))
    for k in range(9):
        t[..., k // 3, k % 3] = kin.rotation[k]
    for k in range(3):
        t[..., k, 3] = kin.translation[k]
    t[..., 3, 3] = 1.0
    lengths = np.stack([np.broadcast_to(x, lead) for x in kin.tendon_lengths], axis=-1)
    return t, lengths


def _uniform(design: Design, b: np.ndarray) -> np.ndarray:
    return backbone_model_for(design).coordinates_from_bending_coordinates(np.asarray(b, float))


def _reference(design: Design, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The model's own pose and tendon lengths at configurations q, uniform shape."""
    return _model_fk(design, _uniform(design, bending_coordinates_from_configuration(q)))


def _fd_jacobians(design: Design, b: np.ndarray, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of the model's uniform-shape map at bending coordinates b (4,)."""
    t0, _ = _model_fk(design, _uniform(design, b))
    jp, jl = np.zeros((6, 4)), np.zeros((design.n_tendons, 4))
    for k in range(4):
        e = np.zeros(4)
        e[k] = h
        tp, lp = _model_fk(design, _uniform(design, b + e))
        tm, lm = _model_fk(design, _uniform(design, b - e))
        jp[:3, k] = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
        w = (tp[:3, :3] - tm[:3, :3]) / (2 * h) @ t0[:3, :3].T
        jp[3:, k] = (w[2, 1], w[0, 2], w[1, 0])
        jl[:, k] = (lp - lm) / (2 * h)
    return jp, jl


# ------------------------------------------------------------------------------ one check per function
def _check_fk(design: Design, q: np.ndarray) -> None:
    t_ref, l_ref = _reference(design, q)
    for evaluator in (Evaluator.NUMPY, Evaluator.AUTO):
        t, lengths = cauto_opt.forward_kinematics_from_configuration(design, q, evaluator=evaluator)
        np.testing.assert_allclose(t, t_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(lengths, l_ref, rtol=0, atol=1e-12)
    out = (np.empty(t_ref.shape), np.empty(l_ref.shape))
    t, lengths = cauto_opt.forward_kinematics_from_configuration(design, q, out=out)
    np.testing.assert_allclose(out[0], t_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out[1], l_ref, rtol=0, atol=1e-12)


def _check_transform(design: Design, q: np.ndarray) -> None:
    np.testing.assert_allclose(cauto_opt.transform_from_configuration(design, q), _reference(design, q)[0], rtol=0, atol=1e-12)


def _check_position(design: Design, q: np.ndarray) -> None:
    np.testing.assert_allclose(cauto_opt.position_from_configuration(design, q), _reference(design, q)[0][:, :3, 3], rtol=0, atol=1e-12)


def _check_tendon_lengths(design: Design, q: np.ndarray) -> None:
    np.testing.assert_allclose(cauto_opt.tendon_lengths_from_configuration(design, q), _reference(design, q)[1], rtol=0, atol=1e-12)


def _check_tendon_inverse(design: Design, q: np.ndarray) -> None:
    inv = cauto_opt.configuration_from_tendon_lengths(design, _reference(design, q)[1], dphi=q[:, 3])
    assert np.all(inv.consistent)
    np.testing.assert_allclose(bending_coordinates_from_configuration(inv.configuration), bending_coordinates_from_configuration(q), rtol=0, atol=1e-10)


def _check_jacobians(design: Design, q: np.ndarray) -> None:
    b = bending_coordinates_from_configuration(q)
    jp, jl = cauto_opt.pose_jacobian(design, b), cauto_opt.tendon_length_jacobian(design, b)
    for k in range(len(b)):
        ref_p, ref_l = _fd_jacobians(design, b[k])
        np.testing.assert_allclose(jp[k], ref_p, rtol=0, atol=1e-8)
        np.testing.assert_allclose(jl[k], ref_l, rtol=0, atol=1e-8)


def _check_servo(design: Design, q: np.ndarray) -> None:
    """The servo maps do not involve the backbone: they round-trip the model's tendon lengths."""
    lengths = _reference(design, q)[1]
    angles = cauto_opt.servo_angles_from_tendon_lengths(design, lengths)
    np.testing.assert_allclose(cauto_opt.tendon_lengths_from_servo_angles(design, angles), lengths, rtol=0, atol=1e-15)


def _check_design_io(design: Design, q: np.ndarray) -> None:
    cauto_opt.check_design(design)
    d = cauto_opt.design_to_dict(design)
    assert (d["backbone_model"], d["vertebra_count"]) == (design.backbone_model, design.vertebra_count)
    assert backbone_model_for(cauto_opt.load_design(design)) == backbone_model_for(design)


def _check_workspace(design: Design, q: np.ndarray) -> None:
    ws = cauto_opt.geometric_workspace(design, n_theta=3, n_phi=7)
    conf = np.stack(np.broadcast_arrays(ws.theta, ws.phi[None, :], ws.dl_m, 0.0), axis=-1)
    np.testing.assert_allclose(ws.positions, _reference(design, conf)[0][..., :3, 3], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ws.theta_max, cauto_opt.theta_max_per_direction(design, ws.phi))


def _check_theta_max(design: Design, q: np.ndarray) -> None:
    """At theta_max every tendon length is within its limits and one is at it (or theta_max is the bending limit)."""
    phi = np.linspace(0.0, 2 * np.pi, 9, endpoint=False)
    # a narrower stroke than the preset's, so that tendon limits bind in some directions
    tight = design.replace(tendon_length_min_m=design.backbone_length_m - 4e-3, tendon_length_max_m=design.backbone_length_m + 4e-3)
    for d in (design, tight):
        theta = cauto_opt.theta_max_per_direction(d, phi)
        lengths = _reference(d, np.stack([theta, phi, 0 * phi, 0 * phi], -1))[1]
        lo, hi = d.tendon_length_min_m, d.tendon_length_max_m
        assert np.all((lengths >= lo - 1e-12) & (lengths <= hi + 1e-12))
        at_limit = np.min(np.minimum(np.abs(lengths - lo), np.abs(lengths - hi)), axis=-1) < 1e-10
        assert np.all(at_limit | np.isclose(theta, d.bending_angle_max_rad, rtol=0, atol=1e-14))
    assert not np.all(np.isclose(theta, tight.bending_angle_max_rad)), "the tight stroke binds nowhere"


def _check_forward_statics(design: Design, q: np.ndarray) -> None:
    from cauto_opt.model.statics import equilibrium_residual

    tensions = np.array([6.0, 1.0, 1.5, 2.0])
    load = cauto_opt.Load.from_design(design)
    res = cauto_opt.forward_statics(design, tensions, load)
    assert res.model == backbone_model_for(design).spec and bool(res.converged)
    t, lengths = _model_fk(design, res.coordinates)
    np.testing.assert_allclose(res.transform, t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.tendon_lengths, lengths, rtol=0, atol=1e-12)
    assert np.max(np.abs(equilibrium_residual(design, res.coordinates, tensions, load))) < 1e-8


def _check_equilibrium(design: Design, coords: np.ndarray, tensions: np.ndarray, lengths: np.ndarray, load: Any) -> None:
    """An equilibrium reported by an analysis is the model's: its tendon lengths, and the model's
    forward statics under the reported tensions lands on it."""
    model = backbone_model_for(design)
    coords = np.asarray(coords, float)
    assert coords.shape[-1] == model.nq
    np.testing.assert_allclose(lengths, _model_fk(design, coords)[1], rtol=0, atol=1e-12)
    fs = cauto_opt.forward_statics(design, np.asarray(tensions, float), load, initial=coords)
    np.testing.assert_allclose(fs.coordinates, coords, rtol=0, atol=1e-7)


def _check_inverse_statics(design: Design, q: np.ndarray) -> None:
    load = cauto_opt.Load.from_design(design)
    target = cauto_opt.BendingTarget(0.1, 0.3)
    res = cauto_opt.inverse_statics(design, target, load, method=cauto_opt.Method.SQP)
    assert res.status is cauto_opt.IKStatus.OK
    np.testing.assert_allclose(res.bending_coordinates[:2], 0.1 * np.array([math.cos(0.3), math.sin(0.3)]), rtol=0, atol=1e-9)
    _check_equilibrium(design, res.coordinates, res.tensions_N, res.tendon_lengths_m, load)


def _check_ik_solver(design: Design, q: np.ndarray) -> None:
    load = cauto_opt.Load.from_design(design)
    solver = cauto_opt.ik_solver(design, method=cauto_opt.Method.SQP)
    assert solver.model == backbone_model_for(design)
    res = solver.solve(cauto_opt.BendingTarget(0.08, 2.0), load)
    assert res.status is cauto_opt.IKStatus.OK
    _check_equilibrium(design, res.coordinates, res.tensions_N, res.tendon_lengths_m, load)


def _check_slack_statics(design: Design, q: np.ndarray) -> None:
    load = cauto_opt.Load.from_design(design)
    ik = cauto_opt.inverse_statics(design, cauto_opt.BendingTarget(0.1, 0.3), load, method=cauto_opt.Method.SQP)
    cmd = np.asarray(ik.tendon_lengths_m) + np.array([0.0, 1e-3, 2e-3, 0.0])  # tendons 2, 3 eased off
    res = cauto_opt.forward_statics_slack(design, cmd, load)
    assert bool(res.converged)
    _check_equilibrium(design, res.coordinates, res.tensions_N, res.tendon_lengths_m, load)


def _check_wrench_feasibility(design: Design, q: np.ndarray) -> None:
    """The nominal equilibrium of the wrench analysis is the model's forward statics under its tensions."""
    res = cauto_opt.wrench_feasibility(design, 0.1, 0.3)
    assert res.feasible
    fs = cauto_opt.forward_statics(design, np.asarray(res.tensions_N), cauto_opt.Load.from_design(design))
    np.testing.assert_allclose(fs.bending_coordinates, res.bending_coordinates, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fs.tendon_lengths, res.tendon_lengths_m, rtol=0, atol=1e-10)


def _check_wrench_workspace(design: Design, q: np.ndarray) -> None:
    ws = cauto_opt.wrench_feasible_workspace(design, theta_step_rad=0.1, phi_step_rad=1.0)
    m = ws.map
    np.testing.assert_allclose(m.geometric_theta_max_rad, cauto_opt.theta_max_per_direction(design, m.phi_rad), rtol=0, atol=1e-12)
    i, j = 1, 2
    assert bool(m.feasible[i, j]) == cauto_opt.wrench_feasibility(design, float(m.theta_rad[i]), float(m.phi_rad[j])).feasible


_SLOW = pytest.mark.slow  # IK, statics and wrench analyses: compiled on first use, seconds each once cached
CHECKS: dict[str, tuple[Callable[[Design, np.ndarray], None], Any]] = {
    "forward_kinematics_from_configuration": (_check_fk, ()),
    "transform_from_configuration": (_check_transform, ()),
    "position_from_configuration": (_check_position, ()),
    "tendon_lengths_from_configuration": (_check_tendon_lengths, ()),
    "configuration_from_tendon_lengths": (_check_tendon_inverse, ()),
    "pose_jacobian": (_check_jacobians, ()),
    "tendon_length_jacobian": (_check_jacobians, ()),
    "servo_angles_from_tendon_lengths": (_check_servo, ()),
    "tendon_lengths_from_servo_angles": (_check_servo, ()),
    "check_design": (_check_design_io, ()),
    "design_to_dict": (_check_design_io, ()),
    "load_design": (_check_design_io, ()),
    "geometric_workspace": (_check_workspace, ()),
    "theta_max_per_direction": (_check_theta_max, ()),
    "forward_statics": (_check_forward_statics, ()),
    "inverse_statics": (_check_inverse_statics, _SLOW),
    "ik_solver": (_check_ik_solver, _SLOW),
    "forward_statics_slack": (_check_slack_statics, _SLOW),
    "wrench_feasibility": (_check_wrench_feasibility, _SLOW),
    "wrench_feasible_workspace": (_check_wrench_workspace, _SLOW),
}


def _takes_design(obj: Any) -> bool:
    if not inspect.isfunction(inspect.unwrap(obj)):
        return False
    params = inspect.signature(obj).parameters.values()
    return any(p.name == "design" or "Design" in str(p.annotation) for p in params)


def test_every_public_design_function_is_checked():
    takes = {name for name in cauto_opt.__all__ if _takes_design(getattr(cauto_opt, name))}
    assert "forward_kinematics_from_configuration" in takes  # the detection finds them
    assert takes == set(CHECKS)


def test_models_are_registered_and_distinct():
    """The registry names parse, and the checks below see two different models (the chain is not the arc)."""
    assert len(MODEL_NAMES) >= 2 and all(parse_model_spec(n)[0] == n for n in MODEL_NAMES)
    q = np.array([[THETA_30, 0.4, 0.0, 0.1]])  # twisted: untwisted, the rod's uniform shape is the arc
    tips = [_reference(DESIGNS[n], q)[0][0, :3, 3] for n in MODEL_NAMES]
    assert min(np.linalg.norm(a - b) for k, a in enumerate(tips) for b in tips[k + 1 :]) > 1e-5


@pytest.mark.parametrize("model_name", MODEL_NAMES)
@pytest.mark.parametrize("function", [pytest.param(name, marks=marks) for name, (_, marks) in CHECKS.items()])
def test_public_function_answers_for_the_design_model(function, model_name, rng):
    design = DESIGNS[model_name]
    check = CHECKS[function][0]
    try:
        check(design, _poses(rng))
    except InputError as exc:  # a refusal must say whom and what it refuses
        spec = backbone_model_for(design).spec
        assert spec in str(exc) and function in str(exc), f"{function} refused {spec} without naming both: {exc}"


# ------------------------------------------------------------------------------ regressions
def _planar_uniform_chain(design: Design, theta: float, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Tip (3,) and tendon lengths (n,) of N rigid disks bent uniformly in one plane (dl = dphi = 0), by hand.

    Disk spacing h = ell / N, each joint (midway between disks) turns by a = theta / N about the
    axis normal to the bending plane, so the k-th half-segments point at angles (k - 1) a and k a
    from the base axis. A tendon at signed distance e = r cos(phi - alpha) from that axis in the
    bending plane crosses each joint along a chord of length h cos(a/2) - 2 e sin(a/2) (the holes
    h/2 from the joint on the two disks, symmetric about the bisector); its offset along the axis
    does not change the chord.
    """
    n = design.vertebra_count
    h, a = design.backbone_length_m / n, theta / n
    k = np.arange(1, n + 1)
    radial = 0.5 * h * np.sum(np.sin((k - 1) * a) + np.sin(k * a))
    axial = 0.5 * h * np.sum(np.cos((k - 1) * a) + np.cos(k * a))
    tip = np.array([radial * math.cos(phi), radial * math.sin(phi), axial])
    e = design.tendon_radius_m * np.cos(phi - np.asarray(design.tendon_angles_rad))
    return tip, n * (h * math.cos(a / 2) - 2 * e * math.sin(a / 2))


@pytest.mark.parametrize("phi", [0.0, 0.4])
def test_chain_forward_kinematics_at_30_deg_matches_the_chain_by_hand(phi):
    """vertebrae:4 at theta = 30 deg: the public FK is the chain's, not the arc's (a fraction of a mm off)."""
    design = DESIGNS["vertebrae"]
    tip, lengths = _planar_uniform_chain(design, THETA_30, phi)
    q = np.array([THETA_30, phi, 0.0, 0.0])
    t, l_fk = cauto_opt.forward_kinematics_from_configuration(design, q)
    np.testing.assert_allclose(t[:3, 3], tip, rtol=0, atol=1e-12)
    np.testing.assert_allclose(l_fk, lengths, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cauto_opt.position_from_configuration(design, q), tip, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cauto_opt.tendon_lengths_from_configuration(design, q), lengths, rtol=0, atol=1e-12)


def test_chain_tendon_inverse_is_least_squares():
    """Inconsistent lengths: the chain's inverse is the least-squares fit (J^T r = 0 at its answer)."""
    design = DESIGNS["vertebrae"]
    lengths = _planar_uniform_chain(design, THETA_30, 0.4)[1] + np.array([1e-4, 0.0, 0.0, 0.0])
    inv = cauto_opt.configuration_from_tendon_lengths(design, lengths)
    assert not inv.consistent
    b = bending_coordinates_from_configuration(inv.configuration)
    jl = _fd_jacobians(design, b)[1][:, :3]
    np.testing.assert_allclose(inv.residual_m, lengths - _model_fk(design, _uniform(design, b))[1], rtol=0, atol=1e-15)
    assert np.max(np.abs(jl.T @ inv.residual_m)) < 1e-11


def test_twin_extra_plan_tip_is_the_design_model():
    """The twin report's distance from the plan measures against the design's model at the plan's shape."""
    from cauto_opt.study.twin_extra import _twin_section

    design = DESIGNS["vertebrae"]
    t = np.linspace(0.0, 1.0, 11)
    u = np.stack([0.25 * t, 0.1 * t], -1)  # planned bending vector, up to 15 deg
    coords = uniform_coordinates(design, u)
    tip = _model_fk(design, coords)[0][:, :3, 3]  # the twin exactly on the plan
    cols = {"time_s": t, "roll_deg": 0 * t, "pitch_deg": 0 * t, "yaw_deg": 0 * t}
    cols.update({f"tip_{c}_mm": 1e3 * tip[:, k] for k, c in enumerate("xyz")})
    cols.update({f"tension{i + 1}_N": 0 * t for i in range(design.n_tendons)})
    res = SimpleNamespace(column=cols.__getitem__, summary={}, n_tendons=design.n_tendons)
    space = SimpleNamespace(
        coordinates=lambda v: uniform_coordinates(design, v),
        bending_coordinates=lambda v: uniform_coordinates(design, v)[..., :4],
    )
    out = _twin_section(design, space, SimpleNamespace(time_s=t, position=u), SimpleNamespace(result=res, row=dict), tip[-1])
    assert max(out["samples"]["distance_from_plan_mm"]) < 1e-9
