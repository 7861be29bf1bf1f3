"""Tendon structure matrix, load map and wrench closure at given bending poses (batched).

Everything here is read off the model's single definition
(:func:`cauto_opt.model.statics.statics_expressions`); no formula is repeated. At bending
coordinates ``b = (u_x, u_y, dl, dphi)`` the equilibrium is::

    K b + J_l(b)^T F - J_pose(b)^T w(b) = 0.

Rows 1-2 (the bending directions ``u_x, u_y``) are the *actuated* directions: at fixed ``b`` they
read ``A_b F = (K b)[:2] - (J_pose^T w)[:2]`` with ``A_b = -(J_l^T)[:2]`` (2 x n, generalised
bending force per newton of tension, [N m / N]). Rows 3-4 (axial, torsion) are not controlled by
the tendons: the backbone closes them by deflecting (``dl``, ``dphi``), which is how ``dl`` and
``dphi`` follow from equilibrium (:func:`axial_torsional_equilibrium`). :func:`pose_structure`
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

from cauto_opt.model.backbone import BackboneModel, backbone_model_for
from cauto_opt.model.design import Design
from cauto_opt.model.statics import LOAD_SIZE, Load, casadi_statics, statics_expressions, stiffness_scale

__all__ = [
    "PoseStructure",
    "axial_torsional_equilibrium",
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


@functools.lru_cache(maxsize=16)
def structure_function(model: BackboneModel) -> ca.Function:
    """CasADi function ``(b, params, tensions, load) -> (A_full, J_pose, elastic, load_force, jacobian, lengths)``.

    ``A_full = d(-J_l^T F)/dF`` (4, n) is the generalised force of unit tensions in all four
    coordinates; ``J_pose`` (6, 4); ``elastic = K b``; ``load_force = J_pose^T w(b)`` for the load
    vector (:meth:`Load.vector`); ``jacobian = d residual / d b`` (4, 4) at the given tensions;
    ``lengths`` (n,) the tendon lengths. Built from :func:`statics_expressions`, cached per tendon count.
    """
    b = ca.SX.sym("q", model.nq)
    p = ca.SX.sym("params", model.n_params)
    f = ca.SX.sym("tensions", model.n_tendons)
    w = ca.SX.sym("load", LOAD_SIZE)
    e = statics_expressions(model, b, p, f, w, jacobians=True)
    a_full = ca.jacobian(e["tendon_force"], f)
    return ca.Function(
        "wrench_structure",
        [b, p, f, w],
        [ca.vec(a_full), ca.vec(e["J_pose"]), e["elastic_force"], e["load_force"], ca.vec(ca.jacobian(e["residual"], b)), e["l"]],
        ["b", "params", "tensions", "load"],
        ["A_full", "J_pose", "elastic", "load_force", "jacobian", "lengths"],
    )


@dataclass(frozen=True)
class PoseStructure:
    """Statics of the actuated (bending) directions at a batch of poses, linearised at given tensions.

    The axial and torsion rows of the equilibrium are eliminated: at the linearisation point
    ``(b_0, F_0)`` (an equilibrium of rows 3-4), the deflections respond to the tensions and to the
    external wrench as ``dq/dF = K_q^-1 A_q`` and ``dq/dw = K_q^-1 (J_pose^T)_q`` (implicit
    function theorem on rows 3-4, ``q = (dl, dphi)``, ``K_q = d r_q / d q``, ``A_q`` rows 3-4 of
    ``A_full``), so the bending rows read, to first order, ``A F = m_0 + B (w - w_0)`` with the
    *reduced* (Schur complement) matrices below, and the tendon lengths are
    ``l = l_0 + S_F (F - F_0) + S_w (w - w_0)``.

    Attributes
    ----------
    bending_coordinates : ndarray, shape (k, 4)
        Poses ``b_0`` at which everything is evaluated [rad, rad, m, rad].
    structure_matrix : ndarray, shape (k, 2, n)
        ``A = A_b - C K_q^-1 A_q``: generalised bending force per unit tension, with the
        deflections following the tensions [N m / N] (``A_b`` rows 1-2 of ``A_full``,
        ``C = d r_b / d q``).
    required_nominal : ndarray, shape (k, 2)
        ``m_0 = (K b - J_pose^T w)_b - C K_q^-1 A_q F_0``: the affine equation's right-hand side
        [N m]; ``A F_0 = m_0`` at an equilibrium.
    load_map : ndarray, shape (k, 2, 6)
        ``B = -(J_pose^T)_b + C K_q^-1 (J_pose^T)_q``: change of the required bending force per
        unit external wrench at {S}, components in {S0} [m per N for forces, 1 for moments].
    full_structure : ndarray, shape (k, 4, n)
        ``A_full``: generalised force of unit tensions in all coordinates at fixed ``b``
        (rows 3-4: axial [N/N], torsion [N m/N]).
    linearisation_tensions : ndarray, shape (k, n)
        ``F_0`` [N].
    tendon_lengths : ndarray, shape (k, n)
        ``l_0`` at ``(b_0, F_0)`` [m].
    length_sensitivity : ndarray, shape (k, n, n)
        ``S_F = dl/dF = J_l,q K_q^-1 A_q`` [m/N] (negative: tension compresses the backbone).
    length_load_map : ndarray, shape (k, n, 6)
        ``S_w = dl/dw = J_l,q K_q^-1 (J_pose^T)_q`` [m/N, m/(N m)].
    """

    bending_coordinates: np.ndarray
    structure_matrix: np.ndarray
    required_nominal: np.ndarray
    load_map: np.ndarray
    full_structure: np.ndarray
    linearisation_tensions: np.ndarray
    tendon_lengths: np.ndarray
    length_sensitivity: np.ndarray
    length_load_map: np.ndarray


def load_vectors(load: Load | np.ndarray, k: int) -> np.ndarray:
    """Model load parameter(s) as CasADi columns: one :meth:`Load.vector` (13,) or one per pose (k, 13) -> (13, 1 or k)."""
    if isinstance(load, Load):
        return load.vector()[:, None]
    lv = np.asarray(load, dtype=float)
    if lv.shape != (k, LOAD_SIZE):
        raise ValueError(f"per-pose load vectors must have shape ({k}, {LOAD_SIZE}), got {lv.shape}")
    return lv.T


def pose_structure(design: Design, b: np.ndarray, tensions: np.ndarray, load: Load | np.ndarray) -> PoseStructure:
    """Reduced structure matrix, required bending force, load map and tendon-length sensitivities.

    Parameters
    ----------
    design : Design
    b : array_like, shape (k, 4)
        Bending coordinates [rad, rad, m, rad]; ``(dl, dphi)`` should balance rows 3-4 at ``tensions``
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
    b = np.atleast_2d(np.asarray(b, dtype=float))
    n = design.n_tendons
    model = backbone_model_for(design)
    nq = model.nq
    k = b.shape[0]
    f0 = np.broadcast_to(np.asarray(tensions, dtype=float), (k, n))
    out = structure_function(model)(b.T, model.parameter_vector(design), f0.T, load_vectors(load, k))
    a_full = np.asarray(out[0]).T.reshape(k, n, nq).transpose(0, 2, 1)
    jt = np.asarray(out[1]).T.reshape(k, nq, 6)  # J_pose^T, (k, nq, 6)
    elastic = np.asarray(out[2]).T.reshape(k, nq)
    load_force = np.asarray(out[3]).T.reshape(k, nq)
    jac = np.asarray(out[4]).T.reshape(k, nq, nq).transpose(0, 2, 1)
    lengths = np.asarray(out[5]).T.reshape(k, n)
    c, kq = jac[:, :N_BENDING, N_BENDING:], jac[:, N_BENDING:, N_BENDING:]
    a_q = a_full[:, N_BENDING:, :]
    dq_df = np.linalg.solve(kq, a_q)  # (k, 2, n)
    dq_dw = np.linalg.solve(kq, jt[:, N_BENDING:, :])  # (k, 2, 6)
    j_lq = -a_q.transpose(0, 2, 1)  # d l / d q, (k, n, 2)
    a_red = a_full[:, :N_BENDING, :] - c @ dq_df
    m_red = (elastic - load_force)[:, :N_BENDING] - np.einsum("kdi,ki->kd", c @ dq_df, f0)
    return PoseStructure(
        bending_coordinates=b,
        structure_matrix=a_red,
        required_nominal=m_red,
        load_map=-jt[:, :N_BENDING, :] + c @ dq_dw,
        full_structure=a_full,
        linearisation_tensions=np.array(f0),
        tendon_lengths=lengths,
        length_sensitivity=j_lq @ dq_df,
        length_load_map=j_lq @ dq_dw,
    )


def axial_torsional_equilibrium(
    design: Design, bending: np.ndarray, tensions: np.ndarray, load: Load | np.ndarray, start: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve the axial and torsion rows of the equilibrium for ``(dl, dphi)`` at fixed bending.

    Newton's method on rows 3-4 of :func:`cauto_opt.model.statics.casadi_statics` with its
    Jacobian block (the backbone's tangent stiffness in ``dl, dphi``), batched.

    Parameters
    ----------
    bending : ndarray, shape (k, 2)
        Bending vector ``(u_x, u_y)`` [rad].
    tensions : ndarray, shape (k, n)
        Tendon tensions [N].
    load : Load or ndarray, shape (k, 13)
        One load, or one :meth:`Load.vector` per pose.
    start : ndarray, shape (k, 2), optional
        Initial ``(dl, dphi)`` [m, rad].

    Returns
    -------
    dl_dphi : ndarray, shape (k, 2)
        [m, rad].
    residual : ndarray, shape (k,)
        Largest stiffness-scaled residual of rows 3-4 at the solution.
    backbone_stiffness : ndarray, shape (k, 2, 2)
        ``d residual[2:4] / d (dl, dphi)`` at the solution [N/m, N, N m, N m/rad]: the backbone's
        tangent stiffness in the non-actuated directions.
    """
    model = backbone_model_for(design)
    nq = model.nq
    fun = casadi_statics(model)
    k = bending.shape[0]
    b = np.zeros((k, nq))
    b[:, :N_BENDING] = bending
    if start is not None:
        b[:, N_BENDING:] = start
    scale = stiffness_scale(design)[N_BENDING:]
    params, lv = model.parameter_vector(design), load_vectors(load, k)
    res = np.full(k, np.inf)
    jac = np.zeros((k, nq - N_BENDING, nq - N_BENDING))
    for _ in range(_NEWTON_MAX_ITER + 1):
        r, jac_full, _ = fun(b.T, params, tensions.T, lv)
        r = np.asarray(r).T.reshape(k, nq)[:, N_BENDING:]
        jac = np.asarray(jac_full).T.reshape(k, nq, nq).transpose(0, 2, 1)[:, N_BENDING:, N_BENDING:]
        res = np.max(np.abs(r) / scale, axis=1)
        active = res > _NEWTON_TOL
        if not np.any(active):
            break
        b[active, 2:] -= np.linalg.solve(jac[active], r[active][..., None])[..., 0]
    return b[:, N_BENDING:], res, jac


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
