"""Kinematics of the torso (paper Eq. 1-4), singularity-free, batched, written once.

Coordinates
-----------
Configuration ``q = (theta, phi, dl, dphi)`` [rad, rad, m, rad], as in the paper: bending angle,
bending direction, elongation of the neutral backbone, torsion. ``phi`` is undefined at
``theta = 0``, so every formula is written in the *bending coordinates*

    b = (u_x, u_y, dl, dphi),   (u_x, u_y) = theta (cos phi, sin phi),

in which the model is analytic everywhere (Della Santina, Bicchi, Rus, RA-L 2020). The only
transcendental pieces are the even functions ``A = sin(theta)/theta`` and
``B = (1 - cos(theta))/theta^2 = A(theta/2)^2 / 2`` of ``s = theta^2``; near ``s = 0`` they are
evaluated by their Taylor series, so nothing divides by theta and all derivatives are continuous.

Convention (project-wide; see ``README.md``, "Conventions")
-----------------------------------------------------------
Tendon i runs at angle alpha_i from x0 about z0 at radius r. ``phi`` is the direction, from x0
about z0, toward which the top bends. Pulling tendon i alone bends the torso toward ``phi =
alpha_i``. Torsion rotates the tendon pattern at {S} by ``dphi`` (as in paper Eq. 4), so::

    l_i = ell + dl - theta r cos(phi - alpha_i - dphi)
        = ell + dl - r (u_x cos(alpha_i + dphi) + u_y sin(alpha_i + dphi)).

The pose of {S} in {S0} is ``R = Rz(phi) Ry(theta) Rz(-phi) Rz(dphi)`` (paper Eq. 2) and
``t = (ell + dl)/theta (cos phi (1 - cos theta), sin phi (1 - cos theta), sin theta)`` (Eq. 1).
``Rz(phi) Ry(theta) Rz(-phi)`` is the rotation by theta about (-sin phi, cos phi, 0), i.e. by the
rotation vector (-u_y, u_x, 0), evaluated with Rodrigues' formula.

The formulas below take an :class:`~cauto_opt.model.backend.Ops` so the same code produces numpy
values (batch evaluation) and CasADi expressions (Jacobians by AD, IK, code generation).

Backbone models
---------------
The component-level functions (:func:`pose_components`, :func:`tendon_length_components`,
:func:`fk_components`, :class:`CasadiModel`) are the single-arc closed forms above. The functions
that take a design answer for the design's backbone model (``backbone_model``): in closed form
for a model that declares :attr:`~cauto_opt.model.backbone.Capability.ARC_KINEMATICS` (constant
curvature), otherwise through the model's own functions at its *uniform shape*
(:meth:`~cauto_opt.model.backbone.BackboneModel.coordinates_from_bending_coordinates`: every
vertebra joint takes 1/N of each bending coordinate), the shape the CLI's ``fk``, the workspace and
the trajectory planner use for a configuration. A configuration fixes the four bending coordinates
only; the chain's shape coordinates are set by its equilibrium, and the uniform shape is an
equilibrium when the tendons are the only load (identical joints, each tendon chord a function of
one joint). The Jacobians are those of this uniform-shape map, i.e. the model's Jacobian columns of
the bending coordinates (the uniform shape holds the shape coordinates at zero). For the model's
coordinates in any shape use :func:`cauto_opt.model.statics.batch_forward_kinematics` and
:func:`cauto_opt.model.backbone.model_functions`; for equilibria under load
:func:`cauto_opt.model.statics.forward_statics`.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.model.backbone import BackboneModel, Capability, backbone_model_for, model_class, model_functions
from cauto_opt.model.backend import CASADI, NUMPY, Ops
from cauto_opt.model.design import Design

__all__ = [
    "CasadiModel",
    "Evaluator",
    "TendonInverse",
    "bending_coordinates_from_configuration",
    "bending_functions",
    "casadi_model",
    "configuration_from_bending_coordinates",
    "configuration_from_tendon_lengths",
    "fk_components",
    "forward_kinematics_from_configuration",
    "pose_components",
    "pose_jacobian",
    "position_from_configuration",
    "rotation_from_configuration",
    "tendon_length_components",
    "tendon_length_jacobian",
    "tendon_lengths_from_bending_coordinates",
    "tendon_lengths_from_configuration",
    "transform_from_bending_coordinates",
    "transform_from_configuration",
]

#: theta^2 [rad^2] below which A and B use their Taylor series (theta < 0.1 rad). With terms up to s^4
#: the truncation error is below s^5/11! < 3e-18 there; above it the half-angle forms are free of
#: cancellation.
_SERIES_THETA_SQ = 1.0e-2
#: Taylor coefficients of A = sin(sqrt(s))/sqrt(s) = sum_k (-1)^k s^k / (2k+1)!
_SINC_COEFFS = (1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0)
#: Taylor coefficients of B = (1 - cos(sqrt(s)))/s = sum_k (-1)^k s^k / (2k+2)!
_VERSINE_COEFFS = (0.5, -1.0 / 24.0, 1.0 / 720.0, -1.0 / 40320.0, 1.0 / 3628800.0)


# --------------------------------------------------------------------------------------------------
# The single definition of the model (backend-generic, component level)
# --------------------------------------------------------------------------------------------------
def _series(s: Any, coeffs: tuple[float, ...]) -> Any:
    out = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        out = out * s + c
    return out


def bending_functions(s: Any, ops: Ops = NUMPY) -> tuple[Any, Any]:
    """``A = sin(theta)/theta`` and ``B = (1 - cos theta)/theta^2`` as functions of ``s = theta^2``.

    Both are even, analytic functions of theta, hence of s. Away from zero they are computed from the
    half angle ``h = theta/2`` without cancellation (``A = 2 sin(h) cos(h)/theta``,
    ``B = 2 sin(h)^2/theta^2``); below :data:`_SERIES_THETA_SQ` from their Taylor series in s, so
    nothing divides by zero and every derivative exists at s = 0.

    Parameters
    ----------
    s : array_like or casadi expression, shape (...)
        Squared bending angle [rad^2], >= 0.
    ops : Ops
        Backend.
    """
    small = s < _SERIES_THETA_SQ
    safe = ops.where(small, 1.0, s)
    root = ops.sqrt(safe)
    sh, ch = ops.sin(0.5 * root), ops.cos(0.5 * root)
    a = ops.piecewise(small, lambda x: _series(x, _SINC_COEFFS), s, 2.0 * sh * ch / root)
    b = ops.piecewise(small, lambda x: _series(x, _VERSINE_COEFFS), s, 2.0 * sh * sh / safe)
    return a, b


def pose_components(ux: Any, uy: Any, dl: Any, dphi: Any, ell: Any, ops: Ops = NUMPY) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    """Rotation (row-major 9-tuple) and translation (3-tuple) of {S} in {S0} (paper Eq. 1-3).

    Parameters
    ----------
    ux, uy : array_like, shape (...)
        Bending vector theta (cos phi, sin phi) [rad].
    dl : array_like, shape (...)
        Elongation of the neutral backbone [m].
    dphi : array_like, shape (...)
        Torsion [rad].
    ell : float or array_like
        Neutral backbone length [m].
    """
    return _pose(ux, uy, dl, ops.cos(dphi), ops.sin(dphi), ell, ops)


def _pose(ux: Any, uy: Any, dl: Any, c: Any, sn: Any, ell: Any, ops: Ops) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    s = ux * ux + uy * uy
    a, b = bending_functions(s, ops)
    # Rodrigues' formula for the bending rotation Rb = Rz(phi) Ry(theta) Rz(-phi), then Rz(dphi).
    bxy = b * ux * uy
    rb = (
        1.0 - b * ux * ux, -bxy, a * ux,
        -bxy, 1.0 - b * uy * uy, a * uy,
        -a * ux, -a * uy, 1.0 - b * s,
    )  # fmt: skip
    rot = []
    for row in range(3):
        r0, r1, r2 = rb[3 * row : 3 * row + 3]
        rot.extend((c * r0 + sn * r1, c * r1 - sn * r0, r2))
    length = ell + dl
    lb = length * b
    trans = (lb * ux, lb * uy, length * a)
    return tuple(rot), trans


def _tendons(ux: Any, uy: Any, dl: Any, c: Any, sn: Any, ell: Any, radius: Any, angles: Any, ops: Ops) -> tuple[Any, ...]:
    length = ell + dl
    # u . (cos(alpha + dphi), sin(alpha + dphi)), with the bending vector rotated by -dphi once
    vx, vy = radius * (ux * c + uy * sn), radius * (uy * c - ux * sn)
    return tuple(length - (vx * ops.cos(alpha) + vy * ops.sin(alpha)) for alpha in angles)


def tendon_length_components(
    ux: Any, uy: Any, dl: Any, dphi: Any, ell: Any, radius: Any, angles: Any, ops: Ops = NUMPY
) -> tuple[Any, ...]:
    """Tendon lengths l_i (paper Eq. 4 in the project convention), one entry per tendon.

    Parameters
    ----------
    ux, uy, dl, dphi : array_like, shape (...)
        Bending coordinates [rad, rad, m, rad].
    ell, radius : float or array_like
        Neutral backbone length and tendon radius [m].
    angles : sequence of float or casadi expressions, length n
        Tendon angles alpha_i [rad].
    """
    return _tendons(ux, uy, dl, ops.cos(dphi), ops.sin(dphi), ell, radius, angles, ops)


def fk_components(
    ux: Any, uy: Any, dl: Any, dphi: Any, ell: Any, radius: Any, angles: Any, ops: Ops = NUMPY
) -> tuple[tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]]:
    """:func:`pose_components` and :func:`tendon_length_components` together, sharing work."""
    c, sn = ops.cos(dphi), ops.sin(dphi)
    rot, trans = _pose(ux, uy, dl, c, sn, ell, ops)
    return rot, trans, _tendons(ux, uy, dl, c, sn, ell, radius, angles, ops)


# --------------------------------------------------------------------------------------------------
# Coordinate changes
# --------------------------------------------------------------------------------------------------
def bending_coordinates_from_configuration(q: Any) -> np.ndarray:
    """Configuration (theta, phi, dl, dphi) -> bending coordinates (u_x, u_y, dl, dphi).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Configuration [rad, rad, m, rad].

    Returns
    -------
    b : ndarray, shape (..., 4)
    """
    q = np.asarray(q, dtype=float)
    _check_last(q, 4, "configuration")
    th, ph = q[..., 0], q[..., 1]
    return np.stack([th * np.cos(ph), th * np.sin(ph), q[..., 2], q[..., 3]], axis=-1)


def configuration_from_bending_coordinates(b: Any) -> np.ndarray:
    """Bending coordinates -> configuration, with theta >= 0 and phi in [0, 2 pi) (phi = 0 at theta = 0).

    Parameters
    ----------
    b : array_like, shape (..., 4)

    Returns
    -------
    q : ndarray, shape (..., 4)
    """
    b = np.asarray(b, dtype=float)
    _check_last(b, 4, "bending coordinates")
    th = np.hypot(b[..., 0], b[..., 1])
    ph = np.mod(np.arctan2(b[..., 1], b[..., 0]), 2.0 * np.pi)
    return np.stack([th, ph, b[..., 2], b[..., 3]], axis=-1)


def _check_last(a: np.ndarray, k: int, what: str) -> None:
    if a.ndim == 0 or a.shape[-1] != k:
        raise ValueError(f"{what} must have shape (..., {k}), got {a.shape}")


# --------------------------------------------------------------------------------------------------
# numpy batch API
# --------------------------------------------------------------------------------------------------
def transform_from_bending_coordinates(design: Design, b: Any) -> np.ndarray:
    """Homogeneous transform of {S} in {S0} (paper Eq. 3).

    Parameters
    ----------
    design : Design
    b : array_like, shape (..., 4)
        Bending coordinates [rad, rad, m, rad].

    Returns
    -------
    T : ndarray, shape (..., 4, 4)
        Translation in m. For a model other than the arc, at its uniform shape (module docstring).
    """
    b = np.asarray(b, dtype=float)
    _check_last(b, 4, "bending coordinates")
    model = _general_model(design)
    if model is not None:
        return _model_forward(design, model, b)[0]
    rot, trans = pose_components(b[..., 0], b[..., 1], b[..., 2], b[..., 3], design.backbone_length_m)
    out = np.zeros(b.shape[:-1] + (4, 4))
    for k in range(9):
        out[..., k // 3, k % 3] = rot[k]
    for k in range(3):
        out[..., k, 3] = trans[k]
    out[..., 3, 3] = 1.0
    return out


#: Configurations per block in batch evaluation: keeps the temporaries in the CPU cache.
_CHUNK = 8192


class Evaluator(enum.Enum):
    """How :func:`forward_kinematics_from_configuration` evaluates the model."""

    #: Compiled CasADi C code of the model when a C compiler is available, else numpy.
    AUTO = "auto"
    #: Cache-blocked numpy evaluation of the backend-generic formulas.
    NUMPY = "numpy"
    #: Compiled CasADi C code (raises if no C compiler is available).
    COMPILED = "compiled"


@functools.cache
def _has_arc_kinematics(model_name: str) -> bool:
    """Whether the registered model declares the arc closed forms (a class attribute: no instance needed)."""
    return Capability.ARC_KINEMATICS in model_class(model_name).capabilities


def _general_model(design: Design) -> BackboneModel | None:
    """The design's backbone model, or None when its kinematics are this module's arc closed forms.

    Asked on every call of the design-level functions, so the arc's answer costs one attribute read
    and a cached capability lookup.
    """
    return None if _has_arc_kinematics(design.backbone_model) else backbone_model_for(design)


def _model_forward(
    design: Design, model: BackboneModel, b: np.ndarray, evaluator: Evaluator = Evaluator.NUMPY
) -> tuple[np.ndarray, np.ndarray]:
    """Pose (..., 4, 4) and tendon lengths (..., n) of ``model`` at bending coordinates b (..., 4), uniform shape."""
    from cauto_opt.model.statics import batch_forward_kinematics  # lazy: statics imports this module

    return batch_forward_kinematics(design, model.coordinates_from_bending_coordinates(b), evaluator)


def forward_kinematics_from_configuration(
    design: Design,
    q: Any,
    out: tuple[np.ndarray, np.ndarray] | None = None,
    evaluator: Evaluator = Evaluator.AUTO,
) -> tuple[np.ndarray, np.ndarray]:
    """Transforms and tendon lengths together (shared work, cache-blocked): the batch hot path.

    Parameters
    ----------
    design : Design
        Its backbone model is evaluated: the arc in closed form, another model at its uniform shape
        (module docstring; :func:`cauto_opt.model.statics.batch_forward_kinematics` takes the
        model's coordinates in any shape).
    q : array_like, shape (..., 4)
        Configurations (theta, phi, dl, dphi) [rad, rad, m, rad].

    Returns
    -------
    T : ndarray, shape (..., 4, 4)
        Pose of {S} in {S0} [m].
    l : ndarray, shape (..., n)
        Tendon lengths [m].
    out : (ndarray, ndarray), optional
        Preallocated C-contiguous ``T`` (..., 4, 4) and ``l`` (..., n) to write into (repeated
        evaluation without allocating).
    evaluator : Evaluator
        Compiled C code of the same CasADi expressions (:mod:`cauto_opt.model.compiled`, or the
        model's compiled batch FK) or numpy.
    """
    q = np.asarray(q, dtype=float)
    _check_last(q, 4, "configuration")
    lead = q.shape[:-1]
    flat = q.reshape(-1, 4)
    m = flat.shape[0]
    n = design.n_tendons
    ell, radius, angles = design.backbone_length_m, design.tendon_radius_m, design.tendon_angles_rad
    if out is None:
        t_out, l_out = np.empty((m, 4, 4)), np.empty((m, n))
    else:
        if out[0].shape != lead + (4, 4) or out[1].shape != lead + (n,):
            raise ValueError(f"out must have shapes {lead + (4, 4)} and {lead + (n,)}")
        t_out, l_out = out[0].reshape(m, 4, 4), out[1].reshape(m, n)
    model = _general_model(design)
    if model is not None:
        t_out[...], l_out[...] = _model_forward(design, model, bending_coordinates_from_configuration(flat), evaluator)
        return t_out.reshape(lead + (4, 4)), l_out.reshape(lead + (n,))
    if evaluator is not Evaluator.NUMPY:
        from cauto_opt.model.compiled import compiled_fk  # lazy: builds the library on first use

        fast = compiled_fk(n)
        if fast is None and evaluator is Evaluator.COMPILED:
            raise RuntimeError("no C compiler found for Evaluator.COMPILED (set $CC)")
        if fast is not None:
            fast(np.ascontiguousarray(flat), design.geometry_vector(), t_out, l_out)
            return t_out.reshape(lead + (4, 4)), l_out.reshape(lead + (n,))
    t_out[:, 3, :3] = 0.0
    t_out[:, 3, 3] = 1.0
    for start in range(0, m, _CHUNK):
        blk = flat[start : start + _CHUNK]
        th, ph = blk[:, 0], blk[:, 1]
        ux, uy, dl, dphi = th * np.cos(ph), th * np.sin(ph), blk[:, 2], blk[:, 3]
        rot, trans, lengths = fk_components(ux, uy, dl, dphi, ell, radius, angles)
        tb = t_out[start : start + _CHUNK]
        for k in range(9):
            tb[:, k // 3, k % 3] = rot[k]
        for k in range(3):
            tb[:, k, 3] = trans[k]
        lb = l_out[start : start + _CHUNK]
        for i, li in enumerate(lengths):
            lb[:, i] = li
    return t_out.reshape(lead + (4, 4)), l_out.reshape(lead + (n,))


def transform_from_configuration(design: Design, q: Any) -> np.ndarray:
    """Homogeneous transform of {S} in {S0} from configurations q, shape (..., 4) -> (..., 4, 4)."""
    return transform_from_bending_coordinates(design, bending_coordinates_from_configuration(q))


def rotation_from_configuration(design: Design, q: Any) -> np.ndarray:
    """Rotation of {S} in {S0}, shape (..., 4) -> (..., 3, 3)."""
    return transform_from_configuration(design, q)[..., :3, :3]


def position_from_configuration(design: Design, q: Any) -> np.ndarray:
    """Origin of {S} (upper endpoint of the backbone centreline) in {S0} [m].

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Configuration [rad, rad, m, rad].

    Returns
    -------
    p : ndarray, shape (..., 3)
    """
    b = bending_coordinates_from_configuration(q)
    model = _general_model(design)
    if model is not None:
        return _model_forward(design, model, b)[0][..., :3, 3]
    _, trans = pose_components(b[..., 0], b[..., 1], b[..., 2], b[..., 3], design.backbone_length_m)
    return np.stack(trans, axis=-1)


def tendon_lengths_from_bending_coordinates(design: Design, b: Any) -> np.ndarray:
    """Tendon lengths [m] from bending coordinates, shape (..., 4) -> (..., n) (the design's model, module docstring)."""
    b = np.asarray(b, dtype=float)
    _check_last(b, 4, "bending coordinates")
    model = _general_model(design)
    if model is not None:
        return _model_forward(design, model, b)[1]
    comps = tendon_length_components(
        b[..., 0], b[..., 1], b[..., 2], b[..., 3], design.backbone_length_m, design.tendon_radius_m, design.tendon_angles_rad
    )
    return np.stack(comps, axis=-1)


def tendon_lengths_from_configuration(design: Design, q: Any) -> np.ndarray:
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
    design: Design, lengths: Any, dphi: Any = 0.0, tol_m: float = 1e-9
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
    lengths = np.asarray(lengths, dtype=float)
    _check_last(lengths, design.n_tendons, "tendon lengths")
    dphi = np.broadcast_to(np.asarray(dphi, dtype=float), lengths.shape[:-1])
    model = backbone_model_for(design)
    if not model.has(Capability.AFFINE_TENDON_LENGTHS):
        b = _gauss_newton_inverse(design, model, lengths, dphi)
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


def _gauss_newton_inverse(design: Design, model: BackboneModel, lengths: np.ndarray, dphi: np.ndarray) -> np.ndarray:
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


# --------------------------------------------------------------------------------------------------
# CasADi: symbolic model, Jacobians by AD (built once per tendon count)
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CasadiModel:
    """CasADi functions of the constant-curvature model (the arc) for designs with ``n`` tendons.

    Every function takes ``b`` (4,) bending coordinates and ``geom`` (2 + n,) = ``[ell, r,
    alpha_1..alpha_n]`` (SI, see :meth:`Design.geometry_vector`), so one compiled function serves every
    design with ``n`` tendons, and geometry can itself be a decision variable.

    Attributes
    ----------
    fk : casadi.Function
        ``(b, geom) -> (R (3, 3), t (3,), l (n,))``.
    jacobians : casadi.Function
        ``(b, geom) -> (J_pose (6, 4), J_l (n, 4))``; ``J_pose`` maps db to the spatial twist
        ``(v, omega)`` of {S}: velocity of its origin and angular velocity, components in {S0}.
    """

    n: int
    fk: ca.Function
    jacobians: ca.Function

    @staticmethod
    def expressions(b: Any, geom: Any, n: int) -> dict[str, Any]:
        """Symbolic R, t, l, J_pose, J_l for CasADi symbols ``b`` (4,) and ``geom`` (2 + n,)."""
        rot, trans = pose_components(b[0], b[1], b[2], b[3], geom[0], CASADI)
        r_mat = ca.vertcat(*[ca.horzcat(*rot[3 * i : 3 * i + 3]) for i in range(3)])
        t = ca.vertcat(*trans)
        lengths = ca.vertcat(
            *tendon_length_components(b[0], b[1], b[2], b[3], geom[0], geom[1], [geom[2 + i] for i in range(n)], CASADI)
        )
        j_t = ca.jacobian(t, b)
        omega_cols = []
        for k in range(4):
            dr = ca.jacobian(r_mat, b[k])  # column-major vec of dR/db_k
            dr = ca.reshape(dr, 3, 3)
            w = dr @ r_mat.T
            omega_cols.append(ca.vertcat(w[2, 1], w[0, 2], w[1, 0]))
        j_pose = ca.vertcat(j_t, ca.horzcat(*omega_cols))
        return {"R": r_mat, "t": t, "l": lengths, "J_pose": j_pose, "J_l": ca.jacobian(lengths, b)}


@functools.lru_cache(maxsize=8)
def casadi_model(n: int = 4) -> CasadiModel:
    """The CasADi functions of the arc for ``n`` tendons (built once, cached)."""
    b = ca.SX.sym("b", 4)
    geom = ca.SX.sym("geom", 2 + n)
    e = CasadiModel.expressions(b, geom, n)
    fk = ca.Function("torso_fk", [b, geom], [e["R"], e["t"], e["l"]], ["b", "geom"], ["R", "t", "l"])
    jac = ca.Function(
        "torso_jacobians", [b, geom], [ca.vec(e["J_pose"]), ca.vec(e["J_l"])], ["b", "geom"], ["J_pose", "J_l"]
    )
    return CasadiModel(n=n, fk=fk, jacobians=jac)


def _batched_jacobians(design: Design, b: Any) -> tuple[np.ndarray, np.ndarray]:
    b = np.asarray(b, dtype=float)
    _check_last(b, 4, "bending coordinates")
    n = design.n_tendons
    lead = b.shape[:-1]
    flat = b.reshape(-1, 4)
    model = _general_model(design)
    if model is not None:
        # the model's Jacobians at its uniform shape, columns of the bending coordinates
        q = model.coordinates_from_bending_coordinates(flat)
        nq, cols = model.nq, model.layout.bending_coordinates
        jp, jl = model_functions(model).jacobians(q.T, model.parameter_vector(design))
        jp = np.asarray(jp).T.reshape(-1, nq, 6).transpose(0, 2, 1)[..., cols]
        jl = np.asarray(jl).T.reshape(-1, nq, n).transpose(0, 2, 1)[..., cols]
        return jp.reshape(lead + (6, 4)), jl.reshape(lead + (n, 4))
    jp, jl = casadi_model(n).jacobians(flat.T, design.geometry_vector())
    jp = np.asarray(jp).T.reshape(-1, 4, 6).transpose(0, 2, 1)
    jl = np.asarray(jl).T.reshape(-1, 4, n).transpose(0, 2, 1)
    return jp.reshape(lead + (6, 4)), jl.reshape(lead + (n, 4))


def pose_jacobian(design: Design, b: Any) -> np.ndarray:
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
        :func:`cauto_opt.model.backbone.model_functions`).
    """
    return _batched_jacobians(design, b)[0]


def tendon_length_jacobian(design: Design, b: Any) -> np.ndarray:
    """Jacobian d l / d b of the tendon lengths, shape (..., 4) -> (..., n, 4) [m per coordinate unit].

    Of the design's model, as :func:`pose_jacobian`.
    """
    return _batched_jacobians(design, b)[1]
