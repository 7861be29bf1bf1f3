"""Closed-form (vectorised numpy) feasibility certificate in the two actuated directions.

With the tensions in the box ``[F_min, F_max]^n`` the tendons can produce exactly the bending
forces in the *available set* (``A``: the linearised structure matrix of
:class:`~.structure.PoseStructure`), the zonotope ``Z = {A F}`` with centre ``c = A F_mid 1`` and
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

__all__ = [
    "TIE_RTOL",
    "ZonotopeCertificate",
    "box_qp_tensions",
    "closed_form_tensions",
    "first_tied",
    "length_range_over_box",
    "zonotope_certificate",
    "zonotope_vertices",
]

#: Relative singular-value threshold below which the structure matrix counts as rank deficient.
RANK_RTOL = 1e-10
#: Semismooth-Newton iterations of :func:`box_qp_tensions`, backtracking halvings per iteration,
#: Armijo constant, and the tolerance on the bending-force residual relative to ``|A| F_max``.
SSN_MAX_ITER = 30
SSN_MAX_HALVINGS = 30
SSN_ARMIJO = 1e-4
SSN_REL_TOL = 1e-13
#: A full Newton step is also accepted when it shrinks the residual by this factor (near the
#: solution, e.g. from a warm start, the Armijo test on the dual function is lost in round-off).
SSN_RESIDUAL_DECREASE = 0.5
#: Free-set Jacobian counts as singular below this fraction of trace(A A^T); it is then regularised
#: by this fraction of A A^T.
SSN_WEAK_RTOL = 1e-9
SSN_REGULARISATION = 1e-3
#: |n_j . a_i| below this fraction of |a_i| means tendon i is parallel to facet j (free on it).
PARALLEL_RTOL = 1e-9
#: Values within this much of the smallest (relative to max(1, |smallest|)) are tied: the first of
#: them is taken as *the* argmin (facet, LP basis, worst vertex), and binding limits are the union
#: over all of them (a symmetric pose is stopped by both mirror-image limits), so that the answer
#: does not depend on round-off (e.g. on which implementation computed it).
TIE_RTOL = 1e-9


def first_tied(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the first value tied with the smallest along the last axis, and the tied mask.

    ``values`` (..., m) (+inf allowed; NaN never ties). Returns (...,) indices and (..., m) bools.
    """
    with np.errstate(invalid="ignore"):
        low = np.min(np.where(np.isnan(values), np.inf, values), axis=-1, keepdims=True)
        tied = values <= low + TIE_RTOL * np.maximum(1.0, np.where(np.isfinite(low), np.abs(low), 1.0))
    tied &= np.isfinite(values) | (values == low)  # all +inf: every one ties (the first is taken)
    return np.argmax(tied, axis=-1), tied


def gram2(a: np.ndarray) -> np.ndarray:
    """``A A^T`` (k, 2, 2) of k matrices (k, 2, n), by explicit sums (faster than a batched einsum)."""
    g = np.empty(a.shape[:1] + (2, 2))
    a0, a1 = a[:, 0, :], a[:, 1, :]
    g[:, 0, 0] = np.sum(a0 * a0, axis=1)
    g[:, 1, 1] = np.sum(a1 * a1, axis=1)
    g[:, 0, 1] = g[:, 1, 0] = np.sum(a0 * a1, axis=1)
    return g


def singular_values2(a: np.ndarray) -> np.ndarray:
    """Singular values (k, 2), largest first, of k matrices (k, 2, n) in closed form.

    ``s_0^2`` is the larger eigenvalue of ``A A^T``; ``s_1^2 = det(A A^T) / s_0^2`` with the
    determinant as the sum of the squared 2 x 2 minors (Cauchy-Binet: no cancellation, exactly 0
    for rank-deficient input).
    """
    n = a.shape[2]
    g = gram2(a)
    det = np.zeros(a.shape[0])
    for i in range(n):
        for j in range(i + 1, n):
            det += (a[:, 0, i] * a[:, 1, j] - a[:, 1, i] * a[:, 0, j]) ** 2
    half = 0.5 * (g[:, 0, 0] - g[:, 1, 1])
    lam0 = 0.5 * (g[:, 0, 0] + g[:, 1, 1]) + np.sqrt(half * half + g[:, 0, 1] ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        lam1 = np.where(lam0 > 0.0, det / lam0, 0.0)
    return np.sqrt(np.stack([lam0, np.minimum(lam1, lam0)], axis=1))


def solve2(g: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Solutions of k 2 x 2 systems ``g x = r`` (Cramer's rule): g (k, 2, 2), r (k, 2) or (k, 2, m)."""
    det = g[:, 0, 0] * g[:, 1, 1] - g[:, 0, 1] * g[:, 1, 0]
    if r.ndim == 2:
        x0 = (g[:, 1, 1] * r[:, 0] - g[:, 0, 1] * r[:, 1]) / det
        x1 = (g[:, 0, 0] * r[:, 1] - g[:, 1, 0] * r[:, 0]) / det
        return np.stack([x0, x1], axis=1)
    d = det[:, None]
    x0 = (g[:, 1, 1, None] * r[:, 0] - g[:, 0, 1, None] * r[:, 1]) / d
    x1 = (g[:, 0, 0, None] * r[:, 1] - g[:, 1, 0, None] * r[:, 0]) / d
    return np.stack([x0, x1], axis=1)


def min_eigenvalue2(g: np.ndarray) -> np.ndarray:
    """Smaller eigenvalue (k,) of k symmetric 2 x 2 matrices (closed form)."""
    half = 0.5 * (g[:, 0, 0] - g[:, 1, 1])
    return 0.5 * (g[:, 0, 0] + g[:, 1, 1]) - np.sqrt(half * half + g[:, 0, 1] ** 2)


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
    limiting_facet : ndarray of int, shape (k, n)
        Tendon limits that define the facet of the available set nearest the required set (the
        facet that sets ``rho``): +1 at ``F_max``, -1 at ``F_min``, 0 free along the facet. These
        are the limits the tensions reach first when the required set grows, not necessarily
        active at any reported tension distribution.
    tension_facet : ndarray of int, shape (k, n), optional
        The same for the facet that sets the tension margin ``t`` (the argmin of ``slack_j / g_j``,
        which need not be the facet of ``rho``): the tension limits that bind the margin.
    tension_binding : ndarray of bool, shape (k, 2n), optional
        The tension rows (``F_i <= F_max`` then ``F_i >= F_min``, :mod:`.exact_lp` order) of every
        facet tied for the tension margin (:data:`TIE_RTOL`): what binds it.
    """

    capacity_margin: np.ndarray
    tension_margin: np.ndarray
    nominal_tension_margin: np.ndarray
    limiting_facet: np.ndarray
    tension_facet: np.ndarray | None = None
    tension_binding: np.ndarray | None = None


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
    sv = singular_values2(a)  # (k, 2)
    full_rank = sv[:, -1] > RANK_RTOL * np.maximum(sv[:, 0], GENERATOR_EPS)
    jstar, _ = first_tied(rho_j)
    rho = np.where(full_rank, np.min(rho_j, axis=1), -np.inf)
    t = np.where(full_rank, np.min(t_j, axis=1), -np.inf)
    t0 = np.where(full_rank, np.min(t0_j, axis=1), -np.inf)
    p = proj[np.arange(k), jstar, :]  # (k, n)
    tol = PARALLEL_RTOL * safe
    facet = np.where(p > tol, 1, np.where(p < -tol, -1, 0)).astype(int)
    facet[~full_rank] = 0
    jt, tied = first_tied(t_j)
    pt = proj[np.arange(k), jt, :]
    tfacet = np.where(pt > tol, 1, np.where(pt < -tol, -1, 0)).astype(int)
    tfacet[~full_rank] = 0
    tied &= full_rank[:, None]
    codes = np.where(proj > tol[:, None, :], 1, np.where(proj < -tol[:, None, :], -1, 0))  # (k, 2n, n)
    binding = np.concatenate([np.any(tied[:, :, None] & (codes > 0), axis=1), np.any(tied[:, :, None] & (codes < 0), axis=1)], axis=1)
    return ZonotopeCertificate(capacity_margin=rho, tension_margin=t, nominal_tension_margin=t0, limiting_facet=facet, tension_facet=tfacet,
                               tension_binding=binding)  # fmt: skip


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


def _dual_value(a: np.ndarray, m: np.ndarray, mu: np.ndarray, ref: float, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Dual function ``g(mu) = min_{lo <= F <= hi} 1/2 |F - ref|^2 - mu . (A F - m)`` and its minimiser."""
    f = np.clip(ref + np.einsum("kdi,kd->ki", a, mu), lo, hi)
    val = 0.5 * np.sum((f - ref) ** 2, axis=1) - np.einsum("kd,kd->k", mu, np.einsum("kdi,ki->kd", a, f) - m)
    return val, f


def _dual_value_steps(a: np.ndarray, m: np.ndarray, mu: np.ndarray, ref: float, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_dual_value` at h trial multipliers per pose, ``mu`` (k, h, 2) -> values (k, h), tensions (k, h, n)."""
    f = np.clip(ref + np.einsum("kdi,khd->khi", a, mu), lo, hi)
    val = 0.5 * np.sum((f - ref) ** 2, axis=2) - np.einsum("khd,khd->kh", mu, np.einsum("kdi,khi->khd", a, f) - m[:, None, :])
    return val, f


def box_qp_tensions(
    a: np.ndarray, m: np.ndarray, f_ref: float, f_min: float, f_max: float, mu_start: np.ndarray | None = None,
    return_multipliers: bool = False,
) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact minimiser of ``||F - F_ref 1||^2`` s.t. ``A F = m``, ``F_min <= F <= F_max`` (vectorised).

    Semismooth Newton on the dual: the KKT conditions are ``F = clip(F_ref + A^T mu, F_min, F_max)``
    with ``A F = m``, a piecewise-linear equation in ``mu`` (2,). Newton steps on the free set with
    Armijo backtracking on the concave dual function; once the active set is right one step solves
    the equation exactly (finite termination). ``F`` satisfies the bounds by construction, so a
    pose with a small residual ``|A F - m|`` is certified optimal (KKT); the others (nominal load
    not holdable, or no convergence) are reported as not converged.

    Parameters
    ----------
    a : ndarray, shape (k, 2, n)
        [N m / N].
    m : ndarray, shape (k, 2)
        [N m].
    f_ref, f_min, f_max : float
        [N].
    mu_start : ndarray, shape (k, 2), optional
        Initial multipliers (a warm start, e.g. those of a nearby problem; NaN rows take the
        default start, the multipliers of the problem without bounds). The solution is the same
        (the problem is strictly convex), only the iterations to reach it change.
    return_multipliers : bool
        Also return the multipliers ``mu`` (k, 2) at the solution (for a later warm start).

    Returns
    -------
    tensions : ndarray, shape (k, n)
        [N], within the limits.
    converged : ndarray of bool, shape (k,)
    mu : ndarray, shape (k, 2)
        Only with ``return_multipliers``.
    """
    k, _, n = a.shape
    gram = gram2(a)
    trace = gram[:, 0, 0] + gram[:, 1, 1]
    scale = np.maximum(np.sqrt(trace), GENERATOR_EPS)
    eye = np.eye(2)
    reg = (GENERATOR_EPS * scale) ** 2
    mu = solve2(gram + reg[:, None, None] * eye, m - f_ref * np.sum(a, axis=2))
    if mu_start is not None:
        warm = np.all(np.isfinite(mu_start), axis=1)
        mu[warm] = mu_start[warm]
    tol = SSN_REL_TOL * scale * max(abs(f_max), 1.0)
    val, f = _dual_value(a, m, mu, f_ref, f_min, f_max)
    converged = np.zeros(k, dtype=bool)
    for _ in range(SSN_MAX_ITER):
        resid = m - np.einsum("kdi,ki->kd", a, f)
        converged = np.max(np.abs(resid), axis=1) <= tol
        act = np.flatnonzero(~converged)
        if act.size == 0:
            break
        z = f_ref + np.einsum("kdi,kd->ki", a[act], mu[act])
        free = ((z > f_min) & (z < f_max)).astype(float)
        a_act = a[act]
        jac = gram2(a_act * np.sqrt(free)[:, None, :])
        # Too few free tendons for a Newton step (e.g. all at a bound): regularise with the full Gram
        # matrix so the step moves the multipliers toward freeing some.
        weak = min_eigenvalue2(jac) < SSN_WEAK_RTOL * trace[act]
        jac = jac + np.where(weak, SSN_REGULARISATION, 0.0)[:, None, None] * gram[act] + reg[act, None, None] * eye
        step = solve2(jac, resid[act])
        slope = np.einsum("kd,kd->k", resid[act], step)
        # Armijo backtracking s = 1, 1/2, 1/4, ...: the full step for all, then every remaining
        # halving at once for the poses it fails for (the first that passes is taken, as in a loop).
        m_act, mu_act, val_act = m[act], mu[act], val[act]
        new_mu, new_val, new_f = mu_act.copy(), val_act.copy(), f[act].copy()
        trial = mu_act + step
        tv, tf = _dual_value(a_act, m_act, trial, f_ref, f_min, f_max)
        # Armijo on the dual, or (close to the solution, where the dual's change is round-off) a
        # full step that halves the residual: the semismooth Newton's local, quadratic regime.
        r_old = np.max(np.abs(resid[act]), axis=1)
        r_new = np.max(np.abs(m_act - np.einsum("kdi,ki->kd", a_act, tf)), axis=1)
        ok = (tv >= val_act + SSN_ARMIJO * slope) | (r_new <= SSN_RESIDUAL_DECREASE * r_old)
        new_mu[ok], new_val[ok], new_f[ok] = trial[ok], tv[ok], tf[ok]
        idx = np.flatnonzero(~ok)
        if idx.size and SSN_MAX_HALVINGS > 1:
            s = 0.5 ** np.arange(1, SSN_MAX_HALVINGS)  # (h,)
            trials = mu_act[idx, None, :] + s[None, :, None] * step[idx, None, :]  # (p, h, 2)
            tvh, tfh = _dual_value_steps(a_act[idx], m_act[idx], trials, f_ref, f_min, f_max)
            okh = tvh >= val_act[idx, None] + SSN_ARMIJO * s[None, :] * slope[idx, None]
            found = np.any(okh, axis=1)
            first = np.argmax(okh, axis=1)
            sel, h = idx[found], first[found]
            rows = np.flatnonzero(found)
            new_mu[sel], new_val[sel], new_f[sel] = trials[rows, h], tvh[rows, h], tfh[rows, h]
        mu[act], val[act], f[act] = new_mu, new_val, new_f
    return (f, converged, mu) if return_multipliers else (f, converged)


def length_range_over_box(s_f: np.ndarray, f_min: float | np.ndarray, f_max: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Range of ``S_F F`` over the tension box ``[F_min, F_max]^n`` (exact, interval arithmetic).

    Parameters
    ----------
    s_f : ndarray, shape (k, n, n)
        Tendon-length sensitivities [m/N] (or length rows in any unit per newton).
    f_min, f_max : float or ndarray, shape (k,)
        Tension limits [N], one pair or one per pose.

    Returns
    -------
    low, high : ndarray, shape (k, n)
        [m].
    """
    lo_t = s_f * np.reshape(f_min, (-1, 1, 1))
    hi_t = s_f * np.reshape(f_max, (-1, 1, 1))
    return np.sum(np.minimum(lo_t, hi_t), axis=2), np.sum(np.maximum(lo_t, hi_t), axis=2)
