"""The geometry of one circular arc with elongation and torsion (paper Eq. 1-4), singularity-free.

An arc of neutral length ``ell + dl`` bent by the bending vector ``(u_x, u_y) = theta (cos phi,
sin phi)`` and twisted by ``dphi``: the pose of its end frame and the lengths of tendons that run
along it at radius r and angles alpha_i. This is the whole constant-curvature backbone model
(:mod:`cauto_opt.model.constant_curvature`) and the building block of the models made of arcs (the
vertebra chain's couplers, the Cosserat rod's elements). Written once against
:class:`~cauto_opt.model.backend.Ops`, so the same code gives numpy values and CasADi expressions.

In the bending coordinates the arc is analytic everywhere (Della Santina, Bicchi, Rus, RA-L 2020).
The only transcendental pieces are the even functions ``A = sin(theta)/theta`` and
``B = (1 - cos(theta))/theta^2 = A(theta/2)^2 / 2`` of ``s = theta^2``; near ``s = 0`` they are
evaluated by their Taylor series, so nothing divides by theta and all derivatives are continuous.

Convention (project-wide; see ``README.md``, "Conventions"): tendon i runs at angle alpha_i from x0
about z0 at radius r; ``phi`` is the direction toward which the top bends; torsion rotates the
tendon pattern at the end by ``dphi``::

    l_i = ell + dl - r (u_x cos(alpha_i + dphi) + u_y sin(alpha_i + dphi)),

the pose is ``R = Rz(phi) Ry(theta) Rz(-phi) Rz(dphi)`` and
``t = (ell + dl)/theta (cos phi (1 - cos theta), sin phi (1 - cos theta), sin theta)``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import casadi as ca

from cauto_opt.model.backend import CASADI, NUMPY, Ops

__all__ = [
    "CasadiModel",
    "bending_functions",
    "casadi_model",
    "fk_components",
    "pose_components",
    "tendon_length_components",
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
