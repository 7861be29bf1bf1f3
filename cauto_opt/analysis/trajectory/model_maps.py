"""What the trajectory layer needs from the design's backbone model, for any model.

The planner works in the bending vector ``u = (u_x, u_y)`` (the first two coordinates of every
model, :class:`~cauto_opt.model.backbone.CoordinateLayout`), at zero torsion and the elongation of
the loaded straight pose. This module maps such a plan to the model's coordinates (uniform shape,
:meth:`~cauto_opt.model.backbone.BackboneModel.coordinates_from_bending_coordinates`) and gives the
model's tendon lengths, rotations and Jacobians there. No concrete model is imported and the
coordinate vector is indexed only through the model's layout.

The *affine tendon model* ``l(u) ~ l0 + L u`` is the linearisation of the tendon lengths at the
loaded straight pose. It is exact for a model with
:attr:`~cauto_opt.model.backbone.Capability.AFFINE_TENDON_LENGTHS` (constant curvature); for the
others (vertebra chain: ``l_i = N (h cos(|u|/2N) - 2 r sin(|u|/2N) e_i.u/|u|)`` for a uniform
planar chain, i.e. affine up to ``-ell |u|^2 / (8 N^2)``) the trajectory layer moves the limits
inward by the measured deviation of the inverse statics' lengths from it and checks every limit
after sampling.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cauto_opt.model.backbone import Capability
from cauto_opt.model.bound import BoundModel, bind_model, design_of
from cauto_opt.model.design import Design
from cauto_opt.model.statics import batch_forward_kinematics

__all__ = [
    "affine_tendon_model",
    "bending_vector",
    "coordinates",
    "is_affine",
    "jacobians",
    "radial_limit_affine",
    "rotations",
]


def is_affine(design: Design | BoundModel) -> bool:
    """Whether the design's model has tendon lengths affine in the bending vector (closed forms hold)."""
    return bind_model(design).has(Capability.AFFINE_TENDON_LENGTHS)


def bending_vector(theta: Any, phi: Any) -> np.ndarray:
    """``theta (cos phi, sin phi)`` [rad], shapes (...) -> (..., 2)."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    return np.stack([theta * np.cos(phi), theta * np.sin(phi)], axis=-1)


def coordinates(design: Design | BoundModel, u: Any, dl: Any = 0.0, twist: Any = 0.0) -> np.ndarray:
    """Model coordinates of bending vectors at elongation ``dl`` and torsion ``twist``, uniform shape.

    Parameters
    ----------
    u : array_like, shape (..., 2)
    dl, twist : float or array_like, shape (...)

    Returns
    -------
    ndarray, shape (..., nq)
    """
    bm = bind_model(design)
    u = np.asarray(u, float)
    lead = u.shape[:-1]
    lay = bm.layout
    b = np.zeros(lead + (4,))
    b[..., lay.bending] = u
    b[..., lay.elongation] = np.broadcast_to(np.asarray(dl, float), lead)
    b[..., lay.twist] = np.broadcast_to(np.asarray(twist, float), lead)
    return bm.coordinates_from_bending_coordinates(b)


def jacobians(design: Design | BoundModel, q: Any) -> tuple[np.ndarray, np.ndarray]:
    """Pose and tendon-length Jacobians of the design's model at coordinates ``q``.

    Parameters
    ----------
    q : array_like, shape (N, nq)

    Returns
    -------
    J_pose : ndarray, shape (N, 6, nq)
        Spatial twist of {S} (origin velocity, angular velocity) per coordinate rate.
    J_l : ndarray, shape (N, n, nq)
    """
    bm = bind_model(design)
    q = np.atleast_2d(np.asarray(q, float))
    m, nq, n = q.shape[0], bm.nq, bm.n_tendons
    jp, jl = bm.functions.jacobians(q.T, bm.params)
    jp = np.asarray(jp).T.reshape(m, nq, 6).transpose(0, 2, 1)
    jl = np.asarray(jl).T.reshape(m, nq, n).transpose(0, 2, 1)
    return jp, jl


def rotations(design: Design | BoundModel, q: Any) -> np.ndarray:
    """Rotation of {S} in {S0} at coordinates ``q`` (..., nq) -> (..., 3, 3)."""
    t, _ = batch_forward_kinematics(design, q)
    return t[..., :3, :3]


def affine_tendon_model(design: Design | BoundModel, dl: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linearised tendon lengths at the straight pose with elongation ``dl``.

    Returns
    -------
    l0 : ndarray, shape (n,)
        Tendon lengths at ``u = 0`` [m].
    l_u : ndarray, shape (n, 2)
        ``d l / d u`` [m/rad].
    l_dl : ndarray, shape (n,)
        ``d l / d dl`` (1 for both shipped models) [m/m].
    """
    bm = bind_model(design)
    q0 = coordinates(bm, np.zeros((1, 2)), dl)
    _, lengths = batch_forward_kinematics(bm, q0)
    _, jl = jacobians(bm, q0)
    lay = bm.layout
    return lengths[0], jl[0][:, lay.bending], jl[0][:, lay.elongation]


def radial_limit_affine(
    design: Design | BoundModel, l0: np.ndarray, l_u: np.ndarray, phi: Any, shift_lo_m: Any = 0.0, shift_hi_m: Any = 0.0
) -> np.ndarray:
    """Largest bending angle in each direction that keeps the affine tendon lengths in range.

    The shortest-tendon limit is taken with every length shifted by ``shift_lo_m``, the longest
    with ``shift_hi_m`` (a change of elongation shifts every length equally), both capped by the
    design's bending-angle limit; for constant curvature this is
    :func:`cauto_opt.analysis.workspace.theta_max_per_direction` at the shifted elongations.

    Returns
    -------
    ndarray, shape (...)
        [rad]; 0 where the straight pose already violates a limit.
    """
    design = design_of(design)
    phi = np.asarray(phi, float)
    slope = np.stack([np.cos(phi), np.sin(phi)], axis=-1) @ np.asarray(l_u, float).T  # (..., n)
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(slope > 0, (design.tendon_length_max_m - (l0 + shift_hi_m)) / slope, np.inf)
        down = np.where(slope < 0, (design.tendon_length_min_m - (l0 + shift_lo_m)) / slope, np.inf)
    theta = np.minimum(np.minimum(np.min(up, axis=-1), np.min(down, axis=-1)), design.bending_angle_max_rad)
    return np.maximum(theta, 0.0)
