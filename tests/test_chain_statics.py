"""The vertebra chain's statics by sweeps along the chain and its compiled Newton loop.

Reference: the expanded statics (:func:`statics_expressions` residual, :func:`statics_jacobian`),
which differentiate the whole chain by automatic differentiation; the structured forms must give
the same numbers to round-off. Seeded random poses, tensions and loads; each case prints its input.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cauto_opt.model.backbone import backbone_model_for
from cauto_opt.model.compile_cache import find_compiler
from cauto_opt.model.design import PRESETS
from cauto_opt.model.kinematics import Evaluator
from cauto_opt.model.statics import (
    LOAD_SIZE,
    Load,
    chain_statics_expressions,
    forward_statics,
    statics_expressions,
    statics_jacobian,
)


def _expanded_and_structured(model):
    q = ca.SX.sym("q", model.nq)
    p = ca.SX.sym("p", model.n_params)
    f = ca.SX.sym("f", model.n_tendons)
    w = ca.SX.sym("w", LOAD_SIZE)
    e = statics_expressions(model, q, p, f, w)
    ref = ca.Function("ref", [q, p, f, w], [e["residual"], statics_jacobian(q, w, e, model, p, f)])
    r, j = chain_statics_expressions(model, q, p, f, w)
    return ref, ca.Function("chain", [q, p, f, w], [r, j])


@pytest.mark.parametrize(("count", "mass"), [(1, 0.01), (3, 0.0), (8, 0.02)])
def test_chain_sweeps_equal_the_expanded_statics(count: int, mass: float) -> None:
    design = PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=count, vertebra_mass_kg=mass)
    model = backbone_model_for(design)
    ref, chain = _expanded_and_structured(model)
    rng = np.random.default_rng(4100 + count)
    p = model.parameter_vector(design)
    for _ in range(4):
        q = rng.normal(0.0, 0.08, model.nq)
        f = rng.uniform(0.0, 12.0, model.n_tendons)
        w = np.concatenate([[rng.uniform(0, 2)], rng.normal(0, 0.03, 3), rng.normal(0, 6, 3), rng.normal(0, 2, 3), rng.normal(0, 0.3, 3)])
        print("q", q.tolist(), "f", f.tolist(), "load", w.tolist())
        r0, j0 = (np.asarray(x) for x in ref(q, p, f, w))
        r1, j1 = (np.asarray(x) for x in chain(q, p, f, w))
        np.testing.assert_allclose(r1, r0, rtol=0.0, atol=1e-12 * np.abs(r0).max())
        np.testing.assert_allclose(j1, j0, rtol=0.0, atol=1e-12 * np.abs(j0).max())


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_compiled_chain_newton_equals_the_virtual_machine() -> None:
    """Default forward statics of the chain (compiled Newton in the joint values) against the
    batched numpy Newton loop in CasADi's virtual machine: same iterations, coordinates, poses,
    tendon lengths and relative stiffness (its eigenvalue by tridiagonalisation and bisection
    against numpy's eigvalsh)."""
    design = PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=4)
    rng = np.random.default_rng(4207)
    tensions = rng.uniform(design.tension_min_N, 12.0, (70, design.n_tendons))
    wrench = rng.normal(0.0, 1.0, 6) * [2, 2, 2, 0.2, 0.2, 0.1]
    print("tensions", tensions[:3].tolist(), "wrench", wrench.tolist())
    load = Load.from_design(design, payload_kg=0.4, wrench=wrench)
    fast = forward_statics(design, tensions, load)
    ref = forward_statics(design, tensions, load, Evaluator.NUMPY)
    assert np.all(ref.converged) and np.all(fast.converged)
    assert fast.iterations == ref.iterations
    np.testing.assert_allclose(fast.coordinates, ref.coordinates, rtol=0.0, atol=1e-13)
    np.testing.assert_allclose(fast.transform, ref.transform, rtol=0.0, atol=1e-14)
    np.testing.assert_allclose(fast.tendon_lengths, ref.tendon_lengths, rtol=0.0, atol=1e-14)
    np.testing.assert_allclose(fast.relative_stiffness, ref.relative_stiffness, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(fast.residual_norm, ref.residual_norm, rtol=0.0, atol=1e-13)
    one = forward_statics(design, tensions[5], load)
    np.testing.assert_allclose(one.coordinates, fast.coordinates[5], rtol=0.0, atol=1e-15)
    assert forward_statics(design, tensions[:0], load).coordinates.shape == (0, design.vertebra_count * 4)


@pytest.mark.parametrize("count", [2, 5])
def test_chain_structure_equals_the_expanded_structure(count: int) -> None:
    """The wrench analysis's structure of the chain (A_full, J_pose, elastic and load forces, the
    Jacobian, the lengths) from the sweeps against the expanded expressions of statics_expressions."""
    from cauto_opt.model.backbone import moment_generalised_force
    from cauto_opt.model.statics import chain_structure_expressions

    design = PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=count, vertebra_mass_kg=0.03)
    model = backbone_model_for(design)
    q = ca.SX.sym("q", model.nq)
    p = ca.SX.sym("p", model.n_params)
    f = ca.SX.sym("f", model.n_tendons)
    w = ca.SX.sym("w", LOAD_SIZE)
    e = statics_expressions(model, q, p, f, w, jacobians=True)
    hess = ca.hessian(e["energy"], q)[0] - ca.jacobian(moment_generalised_force(e["R"], q, w[LOAD_SIZE - 3 :]), q)
    ref = ca.Function("ref", [q, p, f, w], [ca.jacobian(e["tendon_force"], f), e["J_pose"], e["elastic_force"], e["load_force"], hess, e["l"]])
    c = chain_structure_expressions(model, q, p, f, w)
    chain = ca.Function("chain", [q, p, f, w], [c[k] for k in ("A_full", "J_pose", "elastic", "load_force", "jacobian", "lengths")])
    rng = np.random.default_rng(4300 + count)
    pv = model.parameter_vector(design)
    for _ in range(3):
        qv = rng.normal(0.0, 0.08, model.nq)
        fv = rng.uniform(0.0, 12.0, model.n_tendons)
        wv = np.concatenate([[rng.uniform(0, 2)], rng.normal(0, 0.03, 3), rng.normal(0, 6, 3), rng.normal(0, 2, 3), rng.normal(0, 0.3, 3)])
        print("q", qv.tolist(), "f", fv.tolist(), "load", wv.tolist())
        for name, a, b in zip(("A_full", "J_pose", "elastic", "load_force", "jacobian", "lengths"), chain(qv, pv, fv, wv), ref(qv, pv, fv, wv), strict=True):
            a, b = np.asarray(a), np.asarray(b)
            np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-12 * max(np.abs(b).max(), 1e-300), err_msg=name)


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_compiled_wrench_loop_of_the_chain_equals_the_numpy_path() -> None:
    """The exact wrench analysis's compiled fixed point with the chain's many passive coordinates
    (LU solves, Cholesky closure test) against the numpy path on the same poses and load."""
    import sys

    from cauto_opt.analysis.wrench import LoadCase, wrench_feasibility_batch
    from cauto_opt.analysis.wrench import feasibility as feas
    from cauto_opt.analysis.wrench.kernel import kernel_for

    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    from test_wrench_kernel import _assert_same, _poses

    design = PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=3, bending_angle_max_deg=30.0)
    assert kernel_for(backbone_model_for(design)) is not None
    th, ph = _poses(design, seed=17, k=40)
    load = LoadCase(payload_kg=2.0, wrench_box=(2.0, 2.0, 2.0, 0.2, 0.2, 0.1))
    print("seed 17, 40 poses, vertebrae:3, 2 kg + box")
    old = feas.USE_KERNEL
    try:
        feas.USE_KERNEL = False
        ref = wrench_feasibility_batch(design, th, ph, load)
        feas.USE_KERNEL = True
        ours = wrench_feasibility_batch(design, th, ph, load)
    finally:
        feas.USE_KERNEL = old
    assert 0 < np.sum(ref.feasible) < th.size
    _assert_same(ref, ours, "vertebrae:3")


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_compiled_chain_statics_equal_the_expanded_statics() -> None:
    """compiled_statics of the chain (the inverse statics' residual, Jacobian, tendon-length
    Jacobian and lengths) against the expanded expressions on seeded inputs."""
    from cauto_opt.model.statics import compiled_statics

    design = PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=3, vertebra_mass_kg=0.02)
    model = backbone_model_for(design)
    ref, _ = _expanded_and_structured(model)
    q, p, f, w = (ca.SX.sym(k, s) for k, s in (("q", model.nq), ("p", model.n_params), ("f", model.n_tendons), ("w", LOAD_SIZE)))
    e = statics_expressions(model, q, p, f, w)
    lengths = ca.Function("l", [q, p], [ca.jacobian(e["l"], q), e["l"]])
    rng = np.random.default_rng(4411)
    k = 5
    x = np.concatenate([rng.normal(0, 0.08, (k, model.nq)), rng.uniform(0, 12, (k, model.n_tendons)),
                        np.tile(np.r_[[0.6], rng.normal(0, 0.03, 3), [0.0, 0.0, -9.81], rng.normal(0, 1, 6)], (k, 1))], axis=1)  # fmt: skip
    print("x", x.tolist())
    pv = model.parameter_vector(design)
    fast = compiled_statics(model)
    outs = [np.empty((k, s)) for s in fast.out_sizes]
    fast(np.ascontiguousarray(x), pv, *outs)
    nq, n = model.nq, model.n_tendons
    for i in range(k):
        r0, j0 = (np.asarray(a) for a in ref(x[i, :nq], pv, x[i, nq : nq + n], x[i, nq + n :]))
        jl0, l0 = (np.asarray(a) for a in lengths(x[i, :nq], pv))
        np.testing.assert_allclose(outs[0][i], r0.ravel(), rtol=0.0, atol=1e-12 * np.abs(r0).max())
        np.testing.assert_allclose(outs[1][i].reshape(nq, nq).T, j0, rtol=0.0, atol=1e-12 * np.abs(j0).max())
        np.testing.assert_allclose(outs[2][i].reshape(nq, n).T, jl0, rtol=0.0, atol=1e-14)
        np.testing.assert_allclose(outs[3][i], l0.ravel(), rtol=0.0, atol=1e-15)
