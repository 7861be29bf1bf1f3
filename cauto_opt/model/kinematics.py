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
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.model.backend import CASADI, NUMPY, Ops
from cauto_opt.model.design import Design

__all__ = [
    "CasadiModel",
    "TendonInverse",
    "bending_coordinates_from_configuration",
    "bending_functions",
    "casadi_model",
    "configuration_from_bending_coordinates",
    "configuration_from_tendon_lengths",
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

#: theta^2 [rad^2] below which A(s) uses its Taylor series (theta < 0.1 rad). With terms up to s^4
#: the truncation error is below s^5/11! < 3e-18 there, and the exact branch is free of cancellation
#: (relative error of its derivative below ~1e-13) above it.
_SERIES_THETA_SQ = 1.0e-2
#: Taylor coefficients of sin(sqrt(s))/sqrt(s) = sum_k (-1)^k s^k / (2k+1)!
_SINC_COEFFS = (1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0)


# --------------------------------------------------------------------------------------------------
# The single definition of the model (backend-generic, component level)
# --------------------------------------------------------------------------------------------------
def _sinc_of_square(s: Any, ops: Ops) -> Any:
    """sin(sqrt(s)) / sqrt(s), analytic in s >= 0."""
    small = s < _SERIES_THETA_SQ
    safe = ops.where(small, 1.0, s)
    root = ops.sqrt(safe)
    exact = ops.sin(root) / root
    series = _SINC_COEFFS[-1]
    for c in reversed(_SINC_COEFFS[:-1]):
        series = series * s + c
    return ops.where(small, series, exact)


def bending_functions(s: Any, ops: Ops = NUMPY) -> tuple[Any, Any]:
    """``A = sin(theta)/theta`` and ``B = (1 - cos theta)/theta^2`` as functions of ``s = theta^2``.

    Parameters
    ----------
    s : array_like or casadi expression, shape (...)
        Squared bending angle [rad^2], >= 0.
    ops : Ops
        Backend.
    """
    a = _sinc_of_square(s, ops)
    half = _sinc_of_square(0.25 * s, ops)
    return a, 0.5 * half * half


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
    s = ux * ux + uy * uy
    a, b = bending_functions(s, ops)
    # Rodrigues' formula for the bending rotation Rb = Rz(phi) Ry(theta) Rz(-phi).
    rb = (
        1.0 - b * ux * ux, -b * ux * uy, a * ux,
        -b * ux * uy, 1.0 - b * uy * uy, a * uy,
        -a * ux, -a * uy, 1.0 - b * s,
    )  # fmt: skip
    c, sn = ops.cos(dphi), ops.sin(dphi)
    rot = []
    for row in range(3):
        r0, r1, r2 = rb[3 * row : 3 * row + 3]
        rot.extend((c * r0 + sn * r1, -sn * r0 + c * r1, r2))
    length = ell + dl
    trans = (length * b * ux, length * b * uy, length * a)
    return tuple(rot), trans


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
    length = ell + dl
    return tuple(
        length - radius * (ux * ops.cos(alpha + dphi) + uy * ops.sin(alpha + dphi)) for alpha in angles
    )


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
        Translation in m.
    """
    b = np.asarray(b, dtype=float)
    _check_last(b, 4, "bending coordinates")
    rot, trans = pose_components(b[..., 0], b[..., 1], b[..., 2], b[..., 3], design.backbone_length_m)
    out = np.zeros(b.shape[:-1] + (4, 4))
    for k in range(9):
        out[..., k // 3, k % 3] = rot[k]
    for k in range(3):
        out[..., k, 3] = trans[k]
    out[..., 3, 3] = 1.0
    return out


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
    _, trans = pose_components(b[..., 0], b[..., 1], b[..., 2], b[..., 3], design.backbone_length_m)
    return np.stack(trans, axis=-1)


def tendon_lengths_from_bending_coordinates(design: Design, b: Any) -> np.ndarray:
    """Tendon lengths [m] from bending coordinates, shape (..., 4) -> (..., n)."""
    b = np.asarray(b, dtype=float)
    _check_last(b, 4, "bending coordinates")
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
    """Invert the tendon-length map for (theta, phi, dl) at a given torsion.

    Torsion is not observable from tendon lengths (it rotates the pattern and the bending vector
    alike; it is set by the torsional stiffness and external moments), so it is an input. For fixed
    ``dphi`` the model is affine in ``(dl, u_x, u_y)``; its matrix is read off the model itself and
    the system is solved in the least-squares sense (exactly when the lengths are consistent,
    e.g. ``l1 + l3 = l2 + l4`` for the default 4-tendon pattern).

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


# --------------------------------------------------------------------------------------------------
# CasADi: symbolic model, Jacobians by AD (built once per tendon count)
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CasadiModel:
    """CasADi functions of the model for designs with ``n`` tendons.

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
    """The CasADi functions of the model for ``n`` tendons (built once, cached)."""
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
        unit change of (u_x, u_y, dl, dphi).
    """
    return _batched_jacobians(design, b)[0]


def tendon_length_jacobian(design: Design, b: Any) -> np.ndarray:
    """Jacobian d l / d b of the tendon lengths, shape (..., 4) -> (..., n, 4) [m per coordinate unit]."""
    return _batched_jacobians(design, b)[1]
