"""Kinematics of the torso for the design's backbone model, batched: the public design-level functions.

Coordinates
-----------
Configuration ``q = (theta, phi, dl, dphi)`` [rad, rad, m, rad], as in the paper: bending angle,
bending direction, total elongation of the neutral backbone, total torsion. ``phi`` is undefined at
``theta = 0``, so the models are written in the *bending coordinates*

    b = (u_x, u_y, dl, dphi),   (u_x, u_y) = theta (cos phi, sin phi),

in which they are analytic everywhere. The convention (tendon angles, the direction phi, the sign
of the torsion) is that of :mod:`cauto_opt.model.arc` and the README's "Conventions".

Backbone models
---------------
Every function here takes a design or its bound model (:func:`cauto_opt.model.bound.bind_model`)
and answers for the design's backbone model (``backbone_model``), without knowing which one: a
model that declares :attr:`~cauto_opt.model.backbone.Capability.ARC_KINEMATICS` evaluates its own
closed forms (its ``closed_form_*`` methods: the constant-curvature arc), any other model its
generic functions at its *uniform shape*
(:meth:`~cauto_opt.model.backbone.BackboneModel.coordinates_from_bending_coordinates`: every
vertebra joint or rod element takes its share of each bending coordinate), the shape the CLI's
``fk``, the workspace and the trajectory planner use for a configuration. A configuration fixes the
four bending coordinates only; the shape coordinates are set by the equilibrium, and the uniform
shape is an equilibrium when the tendons are the only load. The Jacobians are those of this
uniform-shape map, i.e. the model's Jacobian columns of the bending coordinates. For the model's
coordinates in any shape use :meth:`cauto_opt.model.bound.BoundModel.forward_kinematics`; for
equilibria under load :func:`cauto_opt.model.statics.forward_statics`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from cauto_opt.model.backbone import Capability
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.configuration import (
    Evaluator,
    bending_coordinates_from_configuration,
    check_last,
    configuration_from_bending_coordinates,
)

if TYPE_CHECKING:
    from cauto_opt.model.design import Design

__all__ = [
    "Evaluator",
    "TendonInverse",
    "bending_coordinates_from_configuration",
    "configuration_from_bending_coordinates",
    "configuration_from_tendon_lengths",
    "forward_kinematics_from_configuration",
    "pose_jacobian",
    "position_from_configuration",
    "rotation_from_configuration",
    "tendon_length_jacobian",
    "tendon_lengths_from_bending_coordinates",
    "tendon_lengths_from_configuration",
    "transform_from_bending_coordinates",
    "transform_from_configuration",
]


# --------------------------------------------------------------------------------------------------
# numpy batch API
# --------------------------------------------------------------------------------------------------
def transform_from_bending_coordinates(design: Design | BoundModel, b: Any) -> np.ndarray:
    """Homogeneous transform of {S} in {S0} (paper Eq. 3).

    Parameters
    ----------
    design : Design or BoundModel
    b : array_like, shape (..., 4)
        Bending coordinates [rad, rad, m, rad].

    Returns
    -------
    T : ndarray, shape (..., 4, 4)
        Translation in m. For a model without closed forms, at its uniform shape (module docstring).
    """
    bm = bind_model(design)
    b = np.asarray(b, dtype=float)
    check_last(b, 4, "bending coordinates")
    if not bm.has(Capability.ARC_KINEMATICS):
        return _model_forward(bm, b)[0]
    rot, trans = bm.model.closed_form_pose(b[..., 0], b[..., 1], b[..., 2], b[..., 3], bm.params)
    out = np.zeros(b.shape[:-1] + (4, 4))
    for k in range(9):
        out[..., k // 3, k % 3] = rot[k]
    for k in range(3):
        out[..., k, 3] = trans[k]
    out[..., 3, 3] = 1.0
    return out


#: Configurations per block in batch evaluation: keeps the temporaries in the CPU cache.
_CHUNK = 8192


def _model_forward(bm: BoundModel, b: np.ndarray, evaluator: Evaluator = Evaluator.NUMPY) -> tuple[np.ndarray, np.ndarray]:
    """Pose (..., 4, 4) and tendon lengths (..., n) of the bound model at bending coordinates b (..., 4), uniform shape."""
    return bm.forward_kinematics(bm.coordinates_from_bending_coordinates(b), evaluator)


def forward_kinematics_from_configuration(
    design: Design | BoundModel,
    q: Any,
    out: tuple[np.ndarray, np.ndarray] | None = None,
    evaluator: Evaluator = Evaluator.AUTO,
) -> tuple[np.ndarray, np.ndarray]:
    """Transforms and tendon lengths together (shared work, cache-blocked): the batch hot path.

    Parameters
    ----------
    design : Design or BoundModel
        Its backbone model is evaluated: in closed form when it has them, otherwise at its uniform
        shape (module docstring; :meth:`cauto_opt.model.bound.BoundModel.forward_kinematics` takes
        the model's coordinates in any shape).
    q : array_like, shape (..., 4)
        Configurations (theta, phi, dl, dphi) [rad, rad, m, rad].
    out : (ndarray, ndarray), optional
        Preallocated C-contiguous ``T`` (..., 4, 4) and ``l`` (..., n) to write into (repeated
        evaluation without allocating).
    evaluator : Evaluator
        Compiled C code of the same CasADi expressions or numpy.

    Returns
    -------
    T : ndarray, shape (..., 4, 4)
        Pose of {S} in {S0} [m].
    l : ndarray, shape (..., n)
        Tendon lengths [m].
    """
    bm = bind_model(design)
    q = np.asarray(q, dtype=float)
    check_last(q, 4, "configuration")
    lead = q.shape[:-1]
    flat = q.reshape(-1, 4)
    m = flat.shape[0]
    n = bm.n_tendons
    if out is None:
        t_out, l_out = np.empty((m, 4, 4)), np.empty((m, n))
    else:
        if out[0].shape != lead + (4, 4) or out[1].shape != lead + (n,):
            raise ValueError(f"out must have shapes {lead + (4, 4)} and {lead + (n,)}")
        t_out, l_out = out[0].reshape(m, 4, 4), out[1].reshape(m, n)
    model = bm.model
    if not model.has(Capability.ARC_KINEMATICS):
        t_out[...], l_out[...] = _model_forward(bm, bending_coordinates_from_configuration(flat), evaluator)
        return t_out.reshape(lead + (4, 4)), l_out.reshape(lead + (n,))
    if evaluator is not Evaluator.NUMPY:
        fast = model.compiled_configuration_fk()
        if fast is None and evaluator is Evaluator.COMPILED:
            raise RuntimeError("no C compiler found for Evaluator.COMPILED (set $CC)")
        if fast is not None:
            fast(np.ascontiguousarray(flat), model.compiled_configuration_fk_parameters(bm.params), t_out, l_out)
            return t_out.reshape(lead + (4, 4)), l_out.reshape(lead + (n,))
    t_out[:, 3, :3] = 0.0
    t_out[:, 3, 3] = 1.0
    for start in range(0, m, _CHUNK):
        blk = flat[start : start + _CHUNK]
        th, ph = blk[:, 0], blk[:, 1]
        ux, uy, dl, dphi = th * np.cos(ph), th * np.sin(ph), blk[:, 2], blk[:, 3]
        rot, trans, lengths = model.closed_form_fk(ux, uy, dl, dphi, bm.params)
        tb = t_out[start : start + _CHUNK]
        for k in range(9):
            tb[:, k // 3, k % 3] = rot[k]
        for k in range(3):
            tb[:, k, 3] = trans[k]
        lb = l_out[start : start + _CHUNK]
        for i, li in enumerate(lengths):
            lb[:, i] = li
    return t_out.reshape(lead + (4, 4)), l_out.reshape(lead + (n,))


def transform_from_configuration(design: Design | BoundModel, q: Any) -> np.ndarray:
    """Homogeneous transform of {S} in {S0} from configurations q, shape (..., 4) -> (..., 4, 4)."""
    return transform_from_bending_coordinates(design, bending_coordinates_from_configuration(q))


def rotation_from_configuration(design: Design | BoundModel, q: Any) -> np.ndarray:
    """Rotation of {S} in {S0}, shape (..., 4) -> (..., 3, 3)."""
    return transform_from_configuration(design, q)[..., :3, :3]


def position_from_configuration(design: Design | BoundModel, q: Any) -> np.ndarray:
    """Origin of {S} (upper endpoint of the backbone centreline) in {S0} [m].

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Configuration [rad, rad, m, rad].

    Returns
    -------
    p : ndarray, shape (..., 3)
    """
    bm = bind_model(design)
    b = bending_coordinates_from_configuration(q)
    if not bm.has(Capability.ARC_KINEMATICS):
        return _model_forward(bm, b)[0][..., :3, 3]
    _, trans = bm.model.closed_form_pose(b[..., 0], b[..., 1], b[..., 2], b[..., 3], bm.params)
    return np.stack(trans, axis=-1)


def tendon_lengths_from_bending_coordinates(design: Design | BoundModel, b: Any) -> np.ndarray:
    """Tendon lengths [m] from bending coordinates, shape (..., 4) -> (..., n) (the design's model, module docstring)."""
    bm = bind_model(design)
    b = np.asarray(b, dtype=float)
    check_last(b, 4, "bending coordinates")
    if not bm.has(Capability.ARC_KINEMATICS):
        return _model_forward(bm, b)[1]
    return np.stack(bm.model.closed_form_tendon_lengths(b[..., 0], b[..., 1], b[..., 2], b[..., 3], bm.params), axis=-1)


def tendon_lengths_from_configuration(design: Design | BoundModel, q: Any) -> np.ndarray:
    """Tendon lengths (paper Eq. 4, project convention).

    Parameters
    ----------
    design : Design
    q : array_like, shape (..., 4)
        Configuration (theta, phi, dl, dphi) [rad, rad, m, rad].

    Returns
    -------
    l : ndarray, shape (..., n)
        Tendon lengths [m].
    """
    return tendon_lengths_from_bending_coordinates(design, bending_coordinates_from_configuration(q))


@dataclass(frozen=True)
class TendonInverse:
    """Configuration recovered from tendon lengths.

    Attributes
    ----------
    configuration : ndarray, shape (..., 4)
        Least-squares configuration (theta, phi, dl, dphi) [rad, rad, m, rad].
    residual_m : ndarray, shape (..., n)
        Measured minus modelled tendon lengths [m]; zero where the lengths are consistent.
    consistent : ndarray of bool, shape (...)
        Whether the largest residual is below the tolerance.
    """

    configuration: np.ndarray
    residual_m: np.ndarray
    consistent: np.ndarray


def configuration_from_tendon_lengths(
    design: Design | BoundModel, lengths: Any, dphi: Any = 0.0, tol_m: float = 1e-9
) -> TendonInverse:
    """Invert the tendon-length map of the design's model for (theta, phi, dl) at a given torsion.

    Torsion is not observable from tendon lengths (it rotates the pattern and the bending vector
    alike; it is set by the torsional stiffness and external moments), so it is an input. For a
    model with :attr:`~cauto_opt.model.backbone.Capability.AFFINE_TENDON_LENGTHS` (the arc) the
    lengths are affine in ``(dl, u_x, u_y)`` at fixed ``dphi``; the matrix is read off the model
    itself and the system is solved in the least-squares sense (exactly when the lengths are
    consistent, e.g. ``l1 + l3 = l2 + l4`` for the default 4-tendon pattern). For another model
    (the vertebra chain) the lengths of its uniform shape (module docstring: the shape without
    loads besides the tendons) are inverted by Gauss-Newton from the straight pose, again in the
    least-squares sense; under load, the equilibrium that commanded lengths reach is
    :func:`cauto_opt.analysis.ik.forward_statics_slack`.

    Parameters
    ----------
    lengths : array_like, shape (..., n)
        Tendon lengths [m].
    dphi : float or array_like, shape (...)
        Torsion [rad].
    tol_m : float
        Residual below which the lengths count as consistent [m].
    """
    design = bind_model(design)
    lengths = np.asarray(lengths, dtype=float)
    check_last(lengths, design.n_tendons, "tendon lengths")
    dphi = np.broadcast_to(np.asarray(dphi, dtype=float), lengths.shape[:-1])
    if not design.has(Capability.AFFINE_TENDON_LENGTHS):
        b = _gauss_newton_inverse(design, lengths, dphi)
        residual = lengths - tendon_lengths_from_bending_coordinates(design, b)
        return TendonInverse(
            configuration=configuration_from_bending_coordinates(b),
            residual_m=residual,
            consistent=np.max(np.abs(residual), axis=-1) <= tol_m,
        )
    zero = np.zeros_like(dphi)
    one = np.ones_like(dphi)
    base = tendon_lengths_from_bending_coordinates(design, np.stack([zero, zero, zero, dphi], -1))
    cols = [
        tendon_lengths_from_bending_coordinates(design, np.stack(v, -1)) - base
        for v in ((zero, zero, one, dphi), (one, zero, zero, dphi), (zero, one, zero, dphi))
    ]
    m = np.stack(cols, axis=-1)  # (..., n, 3): d l / d (dl, ux, uy)
    sol = np.einsum("...ij,...j->...i", np.linalg.pinv(m), lengths - base)
    b = np.stack([sol[..., 1], sol[..., 2], sol[..., 0], dphi], axis=-1)
    residual = lengths - tendon_lengths_from_bending_coordinates(design, b)
    return TendonInverse(
        configuration=configuration_from_bending_coordinates(b),
        residual_m=residual,
        consistent=np.max(np.abs(residual), axis=-1) <= tol_m,
    )


#: Gauss-Newton iterations of the tendon-length inverse of a model without affine tendon lengths,
#: and the largest step [rad or m] at which an entry stops iterating.
_INVERSE_MAX_ITER = 50
_INVERSE_STEP_TOL = 1e-14


def _gauss_newton_inverse(design: BoundModel, lengths: np.ndarray, dphi: np.ndarray) -> np.ndarray:
    """Bending coordinates (..., 4) whose uniform-shape tendon lengths fit ``lengths`` (..., n) best.

    Gauss-Newton on ``(u_x, u_y, dl)`` at the given torsion from the straight pose, each entry until
    its step falls below :data:`_INVERSE_STEP_TOL`: quadratic convergence on consistent lengths,
    linear (small-residual) convergence to the least-squares point otherwise.
    """
    lead = lengths.shape[:-1]
    target = lengths.reshape(-1, design.n_tendons)
    b = np.zeros((target.shape[0], 4))
    b[:, 3] = dphi.reshape(-1)
    active = np.arange(target.shape[0])
    for _ in range(_INVERSE_MAX_ITER):
        if active.size == 0:
            break
        ba = b[active]
        _, jl = _batched_jacobians(design, ba)
        residual = target[active] - tendon_lengths_from_bending_coordinates(design, ba)
        step = np.einsum("...ij,...j->...i", np.linalg.pinv(jl[..., :3]), residual)  # (u_x, u_y, dl)
        b[active, :3] += step
        active = active[np.max(np.abs(step), axis=-1) > _INVERSE_STEP_TOL]
    return b.reshape(lead + (4,))


def _batched_jacobians(design: Design | BoundModel, b: Any) -> tuple[np.ndarray, np.ndarray]:
    bm = bind_model(design)
    b = np.asarray(b, dtype=float)
    check_last(b, 4, "bending coordinates")
    n = bm.n_tendons
    lead = b.shape[:-1]
    flat = b.reshape(-1, 4)
    if bm.has(Capability.ARC_KINEMATICS):
        jp, jl = bm.model.closed_form_jacobians(flat, bm.params)
        return jp.reshape(lead + (6, 4)), jl.reshape(lead + (n, 4))
    # the model's Jacobians at its uniform shape, columns of the bending coordinates
    q = bm.coordinates_from_bending_coordinates(flat)
    nq, cols = bm.nq, bm.layout.bending_coordinates
    jp, jl = bm.functions.jacobians(q.T, bm.params)
    jp = np.asarray(jp).T.reshape(-1, nq, 6).transpose(0, 2, 1)[..., cols]
    jl = np.asarray(jl).T.reshape(-1, nq, n).transpose(0, 2, 1)[..., cols]
    return jp.reshape(lead + (6, 4)), jl.reshape(lead + (n, 4))


def pose_jacobian(design: Design | BoundModel, b: Any) -> np.ndarray:
    """Jacobian of the spatial twist of {S} with respect to the bending coordinates.

    Parameters
    ----------
    b : array_like, shape (..., 4)
        Bending coordinates [rad, rad, m, rad].

    Returns
    -------
    J : ndarray, shape (..., 6, 4)
        Rows: velocity of the origin of {S} [m], angular velocity [rad], components in {S0}, per
        unit change of (u_x, u_y, dl, dphi); for a model other than the arc, of its uniform shape
        (module docstring; the Jacobian in every coordinate is
        :attr:`cauto_opt.model.bound.BoundModel.functions`).
    """
    return _batched_jacobians(design, b)[0]


def tendon_length_jacobian(design: Design | BoundModel, b: Any) -> np.ndarray:
    """Jacobian d l / d b of the tendon lengths, shape (..., 4) -> (..., n, 4) [m per coordinate unit].

    Of the design's model, as :func:`pose_jacobian`.
    """
    return _batched_jacobians(design, b)[1]
