"""Closed-form (vectorised numpy) feasibility certificate in the two actuated directions.

With the tensions in the box ``[F_min, F_max]^n`` the tendons can produce exactly the bending
forces in the *available set*, the zonotope ``Z = {A F}`` with centre ``c = A F_mid 1`` and
generators ``a_i (F_max - F_min) / 2`` (``a_i``: column i of the 2 x n structure matrix). In the
plane its facets are parallel to the generators, so with unit normals ``n_j = +-rot90(a_i)/|a_i|``
(2n of them) it is ``Z = {m : n_j . m <= d_j}``, ``d_j = n_j . c + (F_max - F_min)/2 g_j``,
``g_j = sum_i |n_j . a_i|``. The required set ``R = m_0 + conv{B w_v}`` lies inside ``Z`` iff
``h_R(n_j) <= d_j`` for every j, ``h_R(n) = n . m_0 + max_v n . B w_v`` its support function
(exact: ``Z`` is the intersection of its facet half-planes; a polytope is inside iff its
vertices are). Two margins follow in closed form:

capacity margin (N m)
    ``rho = min_j (d_j - h_R(n_j))`` (Guay, Cardou, Cruz-Ruiz, Caro, "Measuring how well a
    structure supports varying external wrenches", 2014). If ``rho >= 0`` it is the radius of the
    largest disc of *additional* bending force, in every direction, that can be added to every
    required wrench and still be held: ``R (+) rho D`` is inside ``Z`` iff ``h_R(n_j) + rho <= d_j``.
    ``rho < 0`` iff some required wrench cannot be held; then ``-rho`` is the largest violation of
    a facet half-plane (a lower bound on the distance from ``R`` to ``Z``).
tension margin (N)
    ``t = min_j (d_j - h_R(n_j)) / g_j``: the largest ``t`` such that every required wrench is held
    with every tension in ``[F_min + t, F_max - t]`` (shrinking the range by ``t`` at both ends
    scales the generators by ``(F_max - F_min)/2 - t``, facet normals unchanged). It is the optimum
    of the linear program solved by :mod:`.solver` and has the sign of ``rho``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cauto_opt.analysis.wrench.structure import GENERATOR_EPS

__all__ = ["ZonotopeCertificate", "closed_form_tensions", "zonotope_certificate", "zonotope_vertices"]

#: Relative singular-value threshold below which the structure matrix counts as rank deficient.
RANK_RTOL = 1e-10
#: |n_j . a_i| below this fraction of |a_i| means tendon i is parallel to facet j (free on it).
PARALLEL_RTOL = 1e-9


@dataclass(frozen=True)
class ZonotopeCertificate:
    """Closed-form margins at k poses.

    Attributes
    ----------
    capacity_margin : ndarray, shape (k,)
        ``rho`` [N m] (``-inf`` where the available set is not two-dimensional).
    tension_margin : ndarray, shape (k,)
        ``t`` [N].
    nominal_tension_margin : ndarray, shape (k,)
        ``t`` for the nominal wrench alone (no external set) [N].
    binding : ndarray of int, shape (k, n)
        Tendon limits that define the facet nearest the required set: +1 at ``F_max``, -1 at
        ``F_min``, 0 free along the facet.
    """

    capacity_margin: np.ndarray
    tension_margin: np.ndarray
    nominal_tension_margin: np.ndarray
    binding: np.ndarray


def zonotope_certificate(
    a: np.ndarray, m0: np.ndarray, dev: np.ndarray, f_min: float, f_max: float
) -> ZonotopeCertificate:
    """Capacity and tension margins of the required set against the available zonotope.

    Parameters
    ----------
    a : ndarray, shape (k, 2, n)
        Structure matrices [N m / N].
    m0 : ndarray, shape (k, 2)
        Nominal required bending forces [N m].
    dev : ndarray, shape (k, 2, v)
        Required bending-force deviations ``B w_v`` of the external-set vertices [N m].
    f_min, f_max : float
        Tension limits [N].

    Returns
    -------
    ZonotopeCertificate
    """
    k, _, n = a.shape
    half = 0.5 * (f_max - f_min)
    mid = 0.5 * (f_max + f_min)
    norms = np.linalg.norm(a, axis=1)  # (k, n)
    ok = norms > GENERATOR_EPS
    safe = np.where(ok, norms, 1.0)
    rot = np.stack([-a[:, 1, :], a[:, 0, :]], axis=1) / safe[:, None, :]  # (k, 2, n)
    normals = np.concatenate([rot, -rot], axis=2)  # (k, 2, 2n)
    valid = np.concatenate([ok, ok], axis=1)
    proj = np.einsum("kdj,kdi->kji", normals, a)  # (k, 2n, n): n_j . a_i
    g = np.sum(np.abs(proj), axis=2)  # (k, 2n)
    centre = mid * np.sum(a, axis=2)  # (k, 2)
    nc = np.einsum("kdj,kd->kj", normals, centre)
    nm0 = np.einsum("kdj,kd->kj", normals, m0)
    hdev = np.max(np.einsum("kdj,kdv->kjv", normals, dev), axis=2)
    slack = nc + half * g - nm0 - hdev  # d_j - h_R(n_j)
    slack0 = nc + half * g - nm0
    big = np.inf
    rho_j = np.where(valid, slack, big)
    g_safe = np.where(valid & (g > 0.0), g, 1.0)
    t_j = np.where(valid, slack / g_safe, big)
    t0_j = np.where(valid, slack0 / g_safe, big)
    sv = np.linalg.svd(a, compute_uv=False)  # (k, 2)
    full_rank = sv[:, -1] > RANK_RTOL * np.maximum(sv[:, 0], GENERATOR_EPS)
    jstar = np.argmin(rho_j, axis=1)
    rho = np.where(full_rank, rho_j[np.arange(k), jstar], -np.inf)
    t = np.where(full_rank, np.min(t_j, axis=1), -np.inf)
    t0 = np.where(full_rank, np.min(t0_j, axis=1), -np.inf)
    p = proj[np.arange(k), jstar, :]  # (k, n)
    tol = PARALLEL_RTOL * safe
    binding = np.where(p > tol, 1, np.where(p < -tol, -1, 0)).astype(int)
    binding[~full_rank] = 0
    return ZonotopeCertificate(capacity_margin=rho, tension_margin=t, nominal_tension_margin=t0, binding=binding)


def closed_form_tensions(
    a: np.ndarray, m0: np.ndarray, f_ref: float, f_min: float, f_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """Minimiser of ``||F - F_ref 1||^2`` subject to ``A F = m_0``, and whether it is within the limits.

    ``F = F_ref 1 + A^T (A A^T)^-1 (m_0 - A F_ref 1)``. Where it lies in ``[F_min, F_max]^n`` it is
    also the minimiser *with* the limits (KKT conditions with all bound multipliers zero), so it
    certifies the optimal tension distribution without a solver.

    Parameters
    ----------
    a : ndarray, shape (k, 2, n)
        [N m / N].
    m0 : ndarray, shape (k, 2)
        [N m].
    f_ref, f_min, f_max : float
        [N].

    Returns
    -------
    tensions : ndarray, shape (k, n)
        [N] (may violate the limits where ``certified`` is False).
    certified : ndarray of bool, shape (k,)
    """
    k, _, n = a.shape
    ref = np.full((k, n), f_ref)
    resid = m0 - np.einsum("kdi,ki->kd", a, ref)
    gram = np.einsum("kdi,kei->kde", a, a)
    det = gram[:, 0, 0] * gram[:, 1, 1] - gram[:, 0, 1] * gram[:, 1, 0]
    ok = np.abs(det) > (GENERATOR_EPS * np.maximum(np.trace(gram, axis1=1, axis2=2), GENERATOR_EPS)) ** 2
    gram_safe = np.where(ok[:, None, None], gram, np.eye(2))
    y = np.linalg.solve(gram_safe, resid[..., None])[..., 0]
    f = ref + np.einsum("kdi,kd->ki", a, y)
    certified = ok & np.all((f >= f_min) & (f <= f_max), axis=1)
    return f, certified


def zonotope_vertices(generators: np.ndarray) -> np.ndarray:
    """Vertices of the centred planar zonotope ``{sum_i s_i g_i : |s_i| <= 1}``, counter-clockwise.

    Generators are turned into the upper half-plane and sorted by angle; from the lowest vertex
    ``-sum g_i`` the boundary adds ``2 g_(1), ..., 2 g_(p)`` and then subtracts them again.

    Parameters
    ----------
    generators : ndarray, shape (k, 2, p)

    Returns
    -------
    vertices : ndarray, shape (k, 2, 2p)
        (Repeated where generators are parallel or zero.)
    """
    g = generators.copy()
    flip = (g[:, 1, :] < 0.0) | ((g[:, 1, :] == 0.0) & (g[:, 0, :] < 0.0))
    g = np.where(flip[:, None, :], -g, g)
    order = np.argsort(np.arctan2(g[:, 1, :], g[:, 0, :]), axis=1)
    g = np.take_along_axis(g, order[:, None, :], axis=2)
    start = -np.sum(g, axis=2, keepdims=True)
    steps = np.concatenate([2.0 * g, -2.0 * g], axis=2)
    return start + np.concatenate([np.zeros_like(start), np.cumsum(steps, axis=2)[:, :, :-1]], axis=2)
