"""Tendon structure matrix, load map and wrench closure at given bending poses (batched).

Everything here is read off the model's single definition
(:func:`cauto_opt.model.statics.statics_expressions`); no formula is repeated, and nothing depends
on which backbone model the design selects. At the model's coordinates ``q`` (for the
constant-curvature model the bending coordinates ``b = (u_x, u_y, dl, dphi)``; the vertebra chain
appends its shape coordinates) the equilibrium is::

    dU/dq + J_l(q)^T F - J_pose(q)^T w(q) = 0.

The rows of the bending vector (``layout.bending``: ``u_x, u_y``) are the *actuated* directions: at
fixed ``q`` they read ``A_b F = (dU/dq)_b - (J_pose^T w)_b`` with ``A_b = -(J_l^T)_b`` (2 x n,
generalised bending force per newton of tension, [N m / N]). The other rows (``layout.passive``:
axial, torsion and any shape coordinates) are not controlled by the tendons: the backbone closes
them by deflecting, which is how ``dl``, ``dphi`` and the shape follow from equilibrium
(:func:`axial_torsional_equilibrium`). :func:`pose_structure`
eliminates them to first order at a linearisation point (an equilibrium with tensions ``F_0``):
the reduced structure matrix ``A``, right-hand side ``m_0`` and load map ``B`` of
:class:`PoseStructure` describe how the bending rows respond to the tensions and the external
wrench *with the deflections following*, and ``S_F``, ``S_w`` how the tendon lengths do.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cauto_opt.errors import CompileError
from cauto_opt.model.backbone import BackboneModel, moment_generalised_force
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.compile_cache import compiled_batch
from cauto_opt.model.design import Design
from cauto_opt.model.statics import (
    LOAD_SIZE,
    Load,
    _has_chain_structure,
    backbone_stiffness_matrix,
    casadi_statics,
    chain_structure_expressions,
    statics_expressions,
)

__all__ = [
    "PoseStructure",
    "axial_torsional_equilibrium",
    "elastic_passive_stiffness",
    "load_vectors",
    "pose_structure",
    "structure_function",
    "wrench_closure",
]

#: Number of bending (actuated) directions (u_x, u_y).
N_BENDING = 2
#: Generators shorter than this [N m / N] count as zero (tendon without bending leverage).
GENERATOR_EPS = 1e-12
#: Largest angular gap [rad] between generator directions that still counts as positive spanning
#: is pi minus this tolerance.
SPAN_GAP_TOL_RAD = 1e-9
#: Newton iterations / tolerance for the axial-torsional equilibrium (residual scaled by stiffness).
_NEWTON_MAX_ITER = 30
_NEWTON_TOL = 1e-13
#: Residual-only (chord) iterations with a stiffness guess before Newton's method takes over.
_CHORD_MAX_ITER = 12


@functools.lru_cache(maxsize=16)
def structure_function(model: BackboneModel) -> ca.Function:
    """CasADi function ``(q, params, tensions, load) -> (A_full, J_pose, elastic, load_force, jacobian, lengths)``.

    ``A_full = d(-J_l^T F)/dF`` (nq, n) is the generalised force of unit tensions in all
    coordinates; ``J_pose`` (6, nq); ``elastic = dU/dq``; ``load_force = J_pose^T w(q)`` (plus the
    disks' weights) for the load vector (:meth:`Load.vector`); ``jacobian = d residual / d q``
    (nq, nq) at the given tensions; ``lengths`` (n,) the tendon lengths. Built from
    :func:`statics_expressions`, cached per model.
    """
    b = ca.SX.sym("q", model.nq)
    p = ca.SX.sym("params", model.n_params)
    f = ca.SX.sym("tensions", model.n_tendons)
    w = ca.SX.sym("load", LOAD_SIZE)
    if _has_chain_structure(model):  # the chain's sweeps: the same quantities, far fewer instructions
        c = chain_structure_expressions(model, b, p, f, w)
        outs = [ca.vec(c["A_full"]), ca.vec(c["J_pose"]), c["elastic"], c["load_force"], ca.vec(c["jacobian"]), c["lengths"]]
        return ca.Function("wrench_structure", [b, p, f, w], outs, ["b", "params", "tensions", "load"],
                           ["A_full", "J_pose", "elastic", "load_force", "jacobian", "lengths"])  # fmt: skip
    e = statics_expressions(model, b, p, f, w, jacobians=True)
    a_full = ca.jacobian(e["tendon_force"], f)
    # d residual / dq as the Hessian of the potential energy (exact for every conservative load:
    # tensions, forces, the carried mass's and the disks' weights) minus the derivative of the
    # external moment's generalised force, the one non-conservative term: the same matrix as
    # ca.jacobian(residual, q), at 60 % of its instructions (symmetry is exploited).
    hess = ca.hessian(e["energy"], b)[0] - ca.jacobian(moment_generalised_force(e["R"], b, w[LOAD_SIZE - 3 :]), b)
    return ca.Function(
        "wrench_structure",
        [b, p, f, w],
        [ca.vec(a_full), ca.vec(e["J_pose"]), e["elastic_force"], e["load_force"], ca.vec(hess), e["l"]],
        ["b", "params", "tensions", "load"],
        ["A_full", "J_pose", "elastic", "load_force", "jacobian", "lengths"],
    )


def _packed(function: ca.Function, model: BackboneModel, name: str) -> ca.Function:
    """``function(q, params, tensions, load)`` as ``f(x = [q, tensions, load], params)`` with dense
    outputs: the two-input form that :func:`~cauto_opt.model.compile_cache.compiled_batch` loops over."""
    x = ca.SX.sym("x", model.nq + model.n_tendons + LOAD_SIZE)
    p = ca.SX.sym("params", model.n_params)
    q, f, w = x[: model.nq], x[model.nq : model.nq + model.n_tendons], x[model.nq + model.n_tendons :]
    outs = function(q, p, f, w)
    outs = outs if isinstance(outs, (list, tuple)) else [outs]
    return ca.Function(f"{name}_{model.key}", [x, p], [ca.densify(ca.vec(o)) for o in outs])


class _BatchEvaluator:
    """One CasADi function of a model evaluated on k rows: compiled C loop when a compiler works
    (:func:`~cauto_opt.model.compile_cache.compiled_batch`, the project's one compile-and-cache
    helper), else CasADi's own evaluation. Outputs are returned as (k, size) arrays."""

    def __init__(self, function: ca.Function, model: BackboneModel, name: str, compile_it: bool) -> None:
        self.function = function
        self.model = model
        self.sizes = [function.sparsity_out(j).numel() for j in range(function.n_out())]
        self.compiled = None
        if compile_it:
            try:
                self.compiled = compiled_batch(_packed(function, model, name))
            except CompileError:  # logged by the cache; CasADi evaluation is the fallback
                self.compiled = None

    def __call__(self, q: np.ndarray, params: np.ndarray, tensions: np.ndarray, load: np.ndarray, n_out: int | None = None) -> list[np.ndarray]:
        """``q`` (k, nq), ``tensions`` (k, n), ``load`` (13,) or (k, 13) -> list of (k, size_j)."""
        k = q.shape[0]
        lv = np.broadcast_to(np.asarray(load, dtype=float), (k, LOAD_SIZE))
        if self.compiled is not None:
            x = np.ascontiguousarray(np.concatenate([q, tensions, lv], axis=1))
            outs = [np.empty((k, s)) for s in self.sizes]
            self.compiled(x, params, *outs)
            return outs
        lv_cols = lv[:1].T if np.all(lv == lv[:1]) else lv.T
        res = self.function(q.T, params, tensions.T, lv_cols)
        res = res if isinstance(res, (list, tuple)) else [res]
        return [np.asarray(r).T.reshape(k, s) for r, s in zip(res, self.sizes, strict=True)]


#: Compile the statics of models with at least this many coordinates (the vertebra chain: its
#: residual and Jacobian cost ~300k instructions per pose in CasADi's virtual machine); the
#: constant-curvature model's few thousand instructions are cheaper than a compile.
COMPILE_MIN_COORDINATES = 1


@functools.lru_cache(maxsize=16)
def _evaluators(model: BackboneModel) -> tuple[_BatchEvaluator, _BatchEvaluator, _BatchEvaluator]:
    """(statics: residual, jacobian; structure; residual only) evaluators of a model, built once."""
    compile_it = model.nq >= COMPILE_MIN_COORDINATES
    statics = casadi_statics(model)
    args = statics.sx_in()
    names = ["q", "params", "tensions", "load"]
    residual_jacobian = ca.Function("wrench_statics", args, statics.call(args)[:2], names, ["residual", "jacobian"])
    residual = ca.Function("wrench_residual", args, statics.call(args)[:1], names, ["residual"])
    return (
        _BatchEvaluator(residual_jacobian, model, "wrench_statics", compile_it),
        _BatchEvaluator(structure_function(model), model, "wrench_structure", compile_it),
        _BatchEvaluator(residual, model, "wrench_residual", compile_it),
    )


@dataclass(frozen=True)
class PoseStructure:
    """Statics of the actuated (bending) directions at a batch of poses, linearised at given tensions.

    The passive rows of the equilibrium (axial, torsion and any shape coordinates of the model;
    ``layout.passive``, size ``p = nq - 2``) are eliminated: at the linearisation point ``(q_0, F_0)``
    (an equilibrium of the passive rows), the passive coordinates respond to the tensions and to the
    external wrench as ``dq/dF = K_q^-1 A_q`` and ``dq/dw = K_q^-1 (J_pose^T)_q`` (implicit
    function theorem on the passive rows, ``K_q = d r_q / d q``, ``A_q`` the passive rows of
    ``A_full``), so the bending rows read, to first order, ``A F = m_0 + B (w - w_0)`` with the
    *reduced* (Schur complement) matrices below, and the tendon lengths are
    ``l = l_0 + S_F (F - F_0) + S_w (w - w_0)``.

    Attributes
    ----------
    coordinates : ndarray, shape (k, nq)
        Model coordinates ``q_0`` at which everything is evaluated.
    bending_coordinates : ndarray, shape (k, 4)
        Their bending coordinates ``(u_x, u_y, dl, dphi)`` [rad, rad, m, rad].
    structure_matrix : ndarray, shape (k, 2, n)
        ``A = A_b - C K_q^-1 A_q``: generalised bending force per unit tension, with the
        deflections following the tensions [N m / N] (``A_b`` the bending rows of ``A_full``,
        ``C = d r_b / d q``).
    required_nominal : ndarray, shape (k, 2)
        ``m_0 = (dU/dq - J_pose^T w)_b - C K_q^-1 A_q F_0``: the affine equation's right-hand side
        [N m]; ``A F_0 = m_0`` at an equilibrium.
    load_map : ndarray, shape (k, 2, 6)
        ``B = -(J_pose^T)_b + C K_q^-1 (J_pose^T)_q``: change of the required bending force per
        unit external wrench at {S}, components in {S0} [m per N for forces, 1 for moments].
    full_structure : ndarray, shape (k, nq, n)
        ``A_full``: generalised force of unit tensions in all coordinates at fixed ``q``
        (rows 3-4: axial [N/N], torsion [N m/N]).
    linearisation_tensions : ndarray, shape (k, n)
        ``F_0`` [N].
    tendon_lengths : ndarray, shape (k, n)
        ``l_0`` at ``(q_0, F_0)`` [m].
    length_sensitivity : ndarray, shape (k, n, n)
        ``S_F = dl/dF = J_l,q K_q^-1 A_q`` [m/N] (negative: tension compresses the backbone).
    length_load_map : ndarray, shape (k, n, 6)
        ``S_w = dl/dw = J_l,q K_q^-1 (J_pose^T)_q`` [m/N, m/(N m)].
    passive_stiffness : ndarray, shape (k, p, p)
        ``K_q = d r_q / d q`` on the passive rows at ``(q_0, F_0)``: the backbone's tangent
        stiffness in the non-actuated directions (wrench closure needs it positive definite).
    passive_tension_sensitivity : ndarray, shape (k, p, n), optional
        ``dq/dF = K_q^-1 A_q``: response of the passive coordinates to the tensions [m/N, rad/N].
    passive_load_sensitivity : ndarray, shape (k, p, 6), optional
        ``dq/dw = K_q^-1 (J_pose^T)_q``: their response to the external wrench (predictors of
        nearby equilibria; None where not computed).
    """

    coordinates: np.ndarray
    bending_coordinates: np.ndarray
    structure_matrix: np.ndarray
    required_nominal: np.ndarray
    load_map: np.ndarray
    full_structure: np.ndarray
    linearisation_tensions: np.ndarray
    tendon_lengths: np.ndarray
    length_sensitivity: np.ndarray
    length_load_map: np.ndarray
    passive_stiffness: np.ndarray
    passive_tension_sensitivity: np.ndarray | None = None
    passive_load_sensitivity: np.ndarray | None = None


def load_vectors(load: Load | np.ndarray, k: int) -> np.ndarray:
    """Model load parameter(s) as CasADi columns: one :meth:`Load.vector` (13,) or one per pose (k, 13) -> (13, 1 or k)."""
    if isinstance(load, Load):
        return load.vector()[:, None]
    lv = np.asarray(load, dtype=float)
    if lv.shape != (k, LOAD_SIZE):
        raise ValueError(f"per-pose load vectors must have shape ({k}, {LOAD_SIZE}), got {lv.shape}")
    return lv.T


def _solve_small(k: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``k^-1 r`` for k (m, p, p), r (m, p, c): Cramer's rule for p = 2 (the constant-curvature
    model's axial and torsion rows; a batched LAPACK solve costs several times more), else LAPACK."""
    if k.shape[1] != 2:
        return np.linalg.solve(k, r)
    det = (k[:, 0, 0] * k[:, 1, 1] - k[:, 0, 1] * k[:, 1, 0])[:, None]
    out = np.empty(r.shape)
    out[:, 0] = (k[:, 1, 1, None] * r[:, 0] - k[:, 0, 1, None] * r[:, 1]) / det
    out[:, 1] = (k[:, 0, 0, None] * r[:, 1] - k[:, 1, 0, None] * r[:, 0]) / det
    return out


def pose_structure(design: Design | BoundModel, q: np.ndarray, tensions: np.ndarray, load: Load | np.ndarray) -> PoseStructure:
    """Reduced structure matrix, required bending force, load map and tendon-length sensitivities.

    Parameters
    ----------
    design : Design
    q : array_like, shape (k, nq)
        Coordinates of the design's backbone model (for the constant-curvature model the bending
        coordinates); the passive ones should balance the passive rows at ``tensions``
        (:func:`axial_torsional_equilibrium`).
    tensions : array_like, shape (k, n)
        Tensions ``F_0`` of the linearisation [N].
    load : Load or ndarray, shape (k, 13)
        Nominal load (gravity of the carried mass plus the centre of the external wrench set), or
        one :meth:`Load.vector` per pose.

    Returns
    -------
    PoseStructure
    """
    bm = bind_model(design)
    model = bm.model
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n, nq = bm.n_tendons, model.nq
    if q.shape[1] != nq:
        raise ValueError(f"coordinates must have shape (k, {nq}) for the {model.spec} model, got {q.shape}")
    bend, passive = model.layout.bending, model.layout.passive
    k = q.shape[0]
    f0 = np.ascontiguousarray(np.broadcast_to(np.asarray(tensions, dtype=float), (k, n)))
    out = _evaluators(model)[1](q, bm.params, f0, load_vectors(load, k).T)
    a_full = out[0].reshape(k, n, nq).transpose(0, 2, 1)
    jt = out[1].reshape(k, nq, 6)  # J_pose^T, (k, nq, 6)
    elastic, load_force = out[2], out[3]
    jac = out[4].reshape(k, nq, nq).transpose(0, 2, 1)
    lengths = out[5]
    c, kq = jac[:, bend, passive], jac[:, passive, passive]
    a_q = a_full[:, passive, :]
    dq_df = _solve_small(kq, a_q)  # (k, p, n)
    dq_dw = _solve_small(kq, jt[:, passive, :])  # (k, p, 6)
    j_lq = -a_q.transpose(0, 2, 1)  # d l / d q, (k, n, p)
    a_red = a_full[:, bend, :] - c @ dq_df
    m_red = (elastic - load_force)[:, bend] - np.einsum("kdi,ki->kd", c @ dq_df, f0)
    return PoseStructure(
        coordinates=q,
        bending_coordinates=model.bending_coordinates_from_coordinates(q),
        structure_matrix=a_red,
        required_nominal=m_red,
        load_map=-jt[:, bend, :] + c @ dq_dw,
        full_structure=a_full,
        linearisation_tensions=np.array(f0),
        tendon_lengths=lengths,
        length_sensitivity=j_lq @ dq_df,
        length_load_map=j_lq @ dq_dw,
        passive_stiffness=kq,
        passive_tension_sensitivity=dq_df,
        passive_load_sensitivity=dq_dw,
    )


def elastic_passive_stiffness(design: Design | BoundModel) -> np.ndarray:
    """The bare backbone's stiffness on the passive coordinates at the straight pose, shape (p, p)."""
    bm = bind_model(design)
    passive = bm.layout.passive
    return backbone_stiffness_matrix(bm)[passive, passive]


def axial_torsional_equilibrium(
    design: Design | BoundModel,
    bending: np.ndarray,
    tensions: np.ndarray,
    load: Load | np.ndarray,
    start: np.ndarray | None = None,
    stiffness_guess: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Solve the passive rows of the equilibrium for the passive coordinates at fixed bending.

    The passive coordinates (``layout.passive``) are ``(dl, dphi)`` for the constant-curvature
    model and ``(dl, dphi, shape...)`` for the vertebra chain. Newton's method on the passive rows
    of :func:`cauto_opt.model.statics.casadi_statics` with its Jacobian block (the backbone's
    tangent stiffness in those coordinates), batched.

    Parameters
    ----------
    bending : ndarray, shape (k, 2)
        Bending vector ``(u_x, u_y)`` [rad].
    tensions : ndarray, shape (k, n)
        Tendon tensions [N].
    load : Load or ndarray, shape (k, 13)
        One load, or one :meth:`Load.vector` per pose.
    start : ndarray, shape (k, p), optional
        Initial passive coordinates (default: those of the uniform straight shape, zeros).
    stiffness_guess : ndarray, shape (k, p, p) or (p, p), optional
        An approximation of the passive tangent stiffness (e.g. that of the previous linearisation,
        or :func:`elastic_passive_stiffness`): the iteration then evaluates the residual only
        (chord method, linear convergence at the rate of the guess's relative error) and falls
        back to Newton's method for poses it does not bring within the tolerance in
        ``_CHORD_MAX_ITER`` steps. The converged point is the same (same residual tolerance).

    Returns
    -------
    passive : ndarray, shape (k, p)
        The passive coordinates [m, rad], ``p = nq - 2``.
    residual : ndarray, shape (k,)
        Largest stiffness-scaled residual of the passive rows at the solution.
    backbone_stiffness : ndarray, shape (k, p, p) or None
        ``d residual_q / d q`` on the passive rows at the solution [N/m, N, N m, N m/rad]: the
        backbone's tangent stiffness in the non-actuated directions; None with a
        ``stiffness_guess`` (the residual-only iteration does not form it;
        :attr:`PoseStructure.passive_stiffness` at the solution has it).
    """
    bm = bind_model(design)
    model = bm.model
    nq = model.nq
    bend, passive = bm.layout.bending, bm.layout.passive
    statics = _evaluators(model)[0]
    k = bending.shape[0]
    q = np.zeros((k, nq))
    q[:, bend] = bending
    if start is not None:
        q[:, passive] = start
    scale = bm.stiffness_scale[passive]
    params, lv = bm.params, load_vectors(load, k).T
    f = np.ascontiguousarray(np.broadcast_to(np.asarray(tensions, dtype=float), (k, bm.n_tendons)))
    per_pose = lv.shape[0] == k and k > 1
    res = np.full(k, np.inf)
    n_p = nq - passive.start
    rows = np.arange(k)
    if stiffness_guess is not None:
        guess = np.broadcast_to(stiffness_guess, (k, n_p, n_p))
        residual = _evaluators(model)[2]
        for _ in range(_CHORD_MAX_ITER):
            ld = lv[rows] if per_pose else lv
            (r,) = residual(np.ascontiguousarray(q[rows]), params, f[rows], ld)
            r = r[:, passive]
            res[rows] = np.max(np.abs(r) / scale, axis=1)
            active = res[rows] > _NEWTON_TOL
            if not np.any(active):
                return q[:, passive], res, None
            rows, r = rows[active], r[active]
            q[rows, passive] -= _solve_small(guess[rows], r[..., None])[..., 0]
        # the rest by Newton's method from where the chord left them
        sub_q, sub_res, _ = axial_torsional_equilibrium(bm, bending[rows], f[rows], lv[rows] if per_pose else load, q[rows, passive])
        q[rows, passive], res[rows] = sub_q, sub_res
        return q[:, passive], res, None
    jac = np.zeros((k, n_p, n_p))
    for _ in range(_NEWTON_MAX_ITER + 1):
        ld = lv[rows] if per_pose else lv
        r, jac_full = statics(np.ascontiguousarray(q[rows]), params, f[rows], ld)
        r = r[:, passive]
        j = jac_full.reshape(rows.size, nq, nq).transpose(0, 2, 1)[:, passive, passive]
        jac[rows] = j
        res[rows] = np.max(np.abs(r) / scale, axis=1)
        active = res[rows] > _NEWTON_TOL
        if not np.any(active):
            break
        q[rows[active], passive] -= _solve_small(j[active], r[active][..., None])[..., 0]
        rows = rows[active]
    return q[:, passive], res, jac


def wrench_closure(structure: PoseStructure, backbone_stiffness: np.ndarray) -> np.ndarray:
    """Wrench closure at each pose.

    True iff (i) the n generators ``a_i`` (columns of the 2 x n structure matrix ``A``: the bending
    force of tendon i per newton) *positively span* R^2 -- every angular gap between consecutive
    non-zero generator directions is below 180 deg -- so non-negative tensions produce any bending
    force, and (ii) the backbone closes the two non-actuated directions: the 2 x 2 block
    ``d residual / d (dl, dphi)`` of the equilibrium (the axial and torsional tangent stiffness at
    the pose, with the applied tensions and load) has a positive-definite symmetric part, so the
    backbone deflects stably to balance any axial force and torsion moment (the tendons cannot
    produce a torsion moment at the straight pose; the backbone balances it).

    Parameters
    ----------
    structure : PoseStructure
        For k poses.
    backbone_stiffness : ndarray, shape (k, 2, 2)
        From :func:`axial_torsional_equilibrium`.

    Returns
    -------
    closure : ndarray of bool, shape (k,)
    """
    a = structure.structure_matrix
    norms = np.linalg.norm(a, axis=1)  # (k, n)
    ang = np.arctan2(a[:, 1, :], a[:, 0, :])
    ang = np.where(norms > GENERATOR_EPS, ang, np.nan)
    ang = np.sort(ang, axis=1)  # NaN last
    valid = np.sum(norms > GENERATOR_EPS, axis=1)
    k, n = ang.shape
    gaps = np.full(k, np.inf)
    for m in range(N_BENDING + 1, n + 1):  # positive spanning of R^2 needs >= 3 generators
        sel = valid == m
        if not np.any(sel):
            continue
        s = ang[sel, :m]
        wrap = s[:, :1] + 2.0 * np.pi
        gaps[sel] = np.max(np.diff(np.concatenate([s, wrap], axis=1), axis=1), axis=1)
    spans = gaps < np.pi - SPAN_GAP_TOL_RAD
    sym = 0.5 * (backbone_stiffness + backbone_stiffness.transpose(0, 2, 1))
    backbone = np.all(np.linalg.eigvalsh(sym) > 0.0, axis=1)
    return spans & backbone
