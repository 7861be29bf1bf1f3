"""Exact, vectorised solutions of the small per-wrench problems (no solver, no iteration).

For one required bending force ``m`` at one pose (one vertex of the wrench set at its own
equilibrium) the tensions that hold it form ``{F : A F = m}`` (``A`` the 2 x n structure matrix of
rank 2), a ``d = n - 2`` dimensional affine set ``F = F_p + N z`` (``F_p = A^+ m``, ``N`` an
orthonormal null-space basis). Every limit is a row ``c_j . F <= e_j``:

======================  ===========================  ============================
constraint ``j``         row                           label
======================  ===========================  ============================
``0 .. n-1``            ``F_i <= F_max``              ``tension_max[i+1]``
``n .. 2n-1``           ``-F_i <= -F_min``            ``tension_min[i+1]``
``2n .. 3n-1``          ``R_i F <= high_i``           ``tendon_length_max[i+1]``
``3n .. 4n-1``          ``-R_i F <= -low_i``          ``tendon_length_min[i+1]``
======================  ===========================  ============================

(``R``, ``low``, ``high``: the tendon-length rows of :class:`~.solver.LengthRows`, in newtons of
backbone compression). In ``z`` they read ``g_j . z <= h_j`` with ``g_j = N^T c_j``,
``h_j = e_j - c_j . F_p``.

Tension margin (LP)
    ``max t`` s.t. ``g_j . z + t <= h_j`` for all j. Its dual is ``min sum_j y_j h_j`` over
    ``y >= 0``, ``sum y_j = 1``, ``sum_j y_j g_j = 0``: the height at the origin of the lower convex
    hull of the lifted points ``(g_j, h_j)``. An optimal dual is a basic solution: ``d + 1`` points
    whose simplex contains the origin, so the optimum is the smallest barycentric interpolation of
    ``h`` at the origin over all ``(d+1)``-subsets whose simplex contains it (enumerated:
    ``C(4n, n-1)`` subsets, 560 for four tendons). Exact up to round-off (strong duality; the
    primal is feasible -- ``t -> -inf`` -- and bounded by ``(F_max - F_min)/2``). The constraints
    with positive weight are the ones that **bind** the margin (what limits the pose).
Tension distribution (QP)
    ``min ||F - F_ref 1||^2`` s.t. all rows (``t = 0``): the Euclidean projection of
    ``z_0 = N^T (F_ref 1 - F_p)`` onto the polytope ``{g_j . z <= h_j}`` (``N`` orthonormal).
    The optimum is the projection onto the affine hull of its active set (at most ``d`` linearly
    independent rows), so it is the closest *feasible* point among the projections onto every
    subset of at most ``d`` rows (enumerated: 137 subsets for four tendons).

Both are checked against scipy HiGHS and vertex enumeration in ``tests/test_wrench_exact.py``.
Where the enumeration would be large (``n > MAX_TENDONS``) the callers use the Clarabel problems of
:mod:`.solver`.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np

from cauto_opt.analysis.wrench.certificate import first_tied

__all__ = ["MAX_TENDONS", "constraint_names", "margin_lp", "min_norm_qp"]

#: Largest tendon count solved by enumeration (n = 5: C(20, 4) = 4,845 subsets per problem).
MAX_TENDONS = 5
#: Barycentric weights down to this (relative) count as non-negative (round-off).
WEIGHT_TOL = 1e-10
#: Simplices with |det| below this fraction of the largest |g| product are degenerate (skipped).
DET_RTOL = 1e-12
#: Feasibility tolerance of QP candidates [N] (relative to the tension scale).
QP_FEAS_TOL = 1e-9
#: Problems per chunk of the enumeration (bounds the memory of the (P, subsets) arrays).
CHUNK = 2048


def constraint_names(n: int) -> tuple[str, ...]:
    """Labels of the 4n rows (module docstring), tendons numbered from 1."""
    return tuple(f"{kind}[{i + 1}]" for kind in ("tension_max", "tension_min", "tendon_length_max", "tendon_length_min") for i in range(n))


@functools.lru_cache(maxsize=8)
def _subsets(m: int, size: int) -> np.ndarray:
    return np.array(list(itertools.combinations(range(m), size)), dtype=np.intp).reshape(-1, size)


@functools.lru_cache(maxsize=8)
def _incidence(m: int, size: int) -> np.ndarray:
    """(size, S, m) one-hot: slot j of subset s of :func:`_subsets` is row ``inc[j, s]``."""
    subs = _subsets(m, size)
    inc = np.zeros((size, subs.shape[0], m))
    for j in range(size):
        inc[j, np.arange(subs.shape[0]), subs[:, j]] = 1.0
    return inc


def _reduce(a: np.ndarray, m: np.ndarray, lo: float, hi: float, rows: np.ndarray | None, low: np.ndarray | None, high: np.ndarray | None):
    """Particular solution, null-space basis and the rows ``(g, h)`` of every problem."""
    k, _, n = a.shape
    u, s, vt = np.linalg.svd(a)  # a = u diag(s) vt[:2]
    null = vt[:, 2:, :].transpose(0, 2, 1)  # (k, n, d)
    s_safe = np.where(s > 0.0, s, 1.0)
    fp = np.einsum("kdi,kd->ki", vt[:, :2, :], np.einsum("ked,ke->kd", u, m) / s_safe)
    eye = np.broadcast_to(np.eye(n), (k, n, n))
    if rows is None:
        c = np.concatenate([eye, -eye], axis=1)
        e = np.concatenate([np.full((k, n), hi), np.full((k, n), -lo)], axis=1)
    else:
        c = np.concatenate([eye, -eye, rows, -rows], axis=1)
        e = np.concatenate([np.full((k, n), hi), np.full((k, n), -lo), high, -low], axis=1)
    g = np.einsum("kji,kid->kjd", c, null)
    h = e - np.einsum("kji,ki->kj", c, fp)
    rank2 = s[:, -1] > 1e-12 * np.maximum(s[:, 0], 1e-300)
    return fp, null, c, g, h, rank2


def _margin_basis(g: np.ndarray, h: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smallest barycentric value of ``h`` at the origin over the (d+1)-subsets of the rows ``g``.

    ``g`` (P, r, d), ``h`` (P, r) (+inf: row absent). Returns the value (P,) (+inf: no basis), the
    best subset's row indices (P, d+1) and its weights (P, d+1).
    """
    nr = g.shape[1]
    subs = _subsets(nr, d + 1)
    finite = np.isfinite(h)
    h_safe = np.where(finite, h, 0.0)
    ok = np.all(finite[:, subs], axis=2)
    scale = np.max(np.abs(g), axis=(1, 2))[:, None] ** d
    if d == 2:
        # origin in the triangle (a, b, c) of the g's: the barycentric weights are the pair cross
        # products X_bc, X_ca, X_ab over their sum (pair products computed once per problem)
        x = g[:, :, None, 0] * g[:, None, :, 1] - g[:, :, None, 1] * g[:, None, :, 0]  # (P, r, r)
        ia, ib, ic = subs[:, 0], subs[:, 1], subs[:, 2]
        y = np.stack([x[:, ib, ic], x[:, ic, ia], x[:, ia, ib]], axis=-1)  # (P, S, 3), unnormalised
        det = np.sum(y, axis=2)
        good = ok & (np.abs(det) > DET_RTOL * scale)
        y = y / np.where(good, det, 1.0)[..., None]
    elif d == 1:
        y0, y1 = g[:, subs[:, 1], 0], -g[:, subs[:, 0], 0]  # y0 g0 + y1 g1 = 0
        det = y0 + y1
        good = ok & (np.abs(det) > DET_RTOL * scale)
        y = np.stack([y0, y1], axis=-1) / np.where(good, det, 1.0)[..., None]
    else:
        gs = g[:, subs, :]  # (P, S, d+1, d)
        mat = np.concatenate([gs.transpose(0, 1, 3, 2), np.ones(gs.shape[:2] + (1, d + 1))], axis=2)
        det = np.linalg.det(mat)
        good = ok & (np.abs(det) > DET_RTOL * scale)
        mat = np.where(good[..., None, None], mat, np.eye(d + 1))
        rhs = np.zeros(mat.shape[:-1])
        rhs[..., -1] = 1.0
        y = np.linalg.solve(mat, rhs[..., None])[..., 0]
    good &= np.all(y >= -WEIGHT_TOL, axis=2)
    val = np.where(good, np.einsum("psj,psj->ps", np.clip(y, 0.0, None), h_safe[:, subs]), np.inf)
    best, tied = first_tied(val)
    p = np.arange(val.shape[0])
    # rows with positive weight in any tied optimal basis: a degenerate optimum (a symmetric pose)
    # is bound by all of them, whichever basis round-off would have picked
    weight = (y > WEIGHT_TOL) & (good & tied)[..., None]  # (P, S, d+1)
    union = np.einsum("psj,jsr->pr", weight.astype(float), _incidence(nr, d + 1)) > 0.0
    return np.min(val, axis=1), subs[best], y[p, best], union


def margin_lp(
    a: np.ndarray,
    m: np.ndarray,
    lo: float,
    hi: float,
    rows: np.ndarray | None = None,
    low: np.ndarray | None = None,
    high: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Tension margin of one required bending force per problem (module docstring), exact.

    Parameters
    ----------
    a : ndarray, shape (k, 2, n)
    m : ndarray, shape (k, 2)
    lo, hi : float
        Tension limits [N].
    rows, low, high : ndarray, shape (k, n, n), (k, n), (k, n), optional
        Tendon-length rows and limits [N]; infinite limits drop a row.
    upper : ndarray, shape (k,), optional
        An upper bound on the margin from the tension rows alone (the zonotope's ``t``). Where it
        is >= 0, a length row whose slack over the whole tension box ``[F_min, F_max]^n`` is at
        least ``upper`` cannot bind (at the optimum the tensions are inside the box, so the row
        holds with margin ``t``) and is dropped: fewer subsets to enumerate.

    Returns
    -------
    t : ndarray, shape (k,)
        ``max t`` [N]; ``-inf`` where ``A`` is rank deficient; NaN if the enumeration found no
        basis (round-off; the caller solves those another way).
    binding : ndarray of bool, shape (k, 4n)
        Rows with positive dual weight at the optimum (:func:`constraint_names`): the limits that
        set the margin (with a degenerate optimum, the union over its optimal bases, ties within
        :data:`~.certificate.TIE_RTOL`).
    """
    k, _, n = a.shape
    d = n - 2
    t_out = np.full(k, np.nan)
    bind_out = np.zeros((k, 4 * n), dtype=bool)
    for start in range(0, k, CHUNK):
        sl = slice(start, min(k, start + CHUNK))
        _, _, _, g, h, rank2 = _reduce(a[sl], m[sl], lo, hi, None if rows is None else rows[sl],
                                       None if low is None else low[sl], None if high is None else high[sl])  # fmt: skip
        pn, nr = h.shape
        if rows is not None and upper is not None:
            lo_t, hi_t = rows[sl] * lo, rows[sl] * hi
            r_min, r_max = np.sum(np.minimum(lo_t, hi_t), axis=2), np.sum(np.maximum(lo_t, hi_t), axis=2)
            slack = np.concatenate([high[sl] - r_max, r_min - low[sl]], axis=1)
            up = upper[sl][:, None]
            with np.errstate(invalid="ignore"):
                h[:, 2 * n :] = np.where((up >= 0.0) & (slack >= up), np.inf, h[:, 2 * n :])
        live = np.isfinite(h)
        counts = np.sum(live, axis=1)
        t = np.full(pn, np.inf)
        bind = np.zeros((pn, 4 * n), dtype=bool)
        for count in np.unique(counts):
            idx = np.flatnonzero(counts == count)
            order = np.argsort(~live[idx], axis=1, kind="stable")[:, :count]  # live rows first
            gi = np.take_along_axis(g[idx], order[:, :, None], axis=1)
            hi_ = np.take_along_axis(h[idx], order, axis=1)
            val, _, _, union = _margin_basis(gi, hi_, d)
            t[idx] = val
            b = np.zeros((idx.size, 4 * n), dtype=bool)
            b[np.arange(idx.size)[:, None], order] = union  # live-row order back to the rows
            bind[idx] = b
        found = np.isfinite(t) & rank2
        t_out[sl] = np.where(found, t, np.where(rank2, np.nan, -np.inf))
        bind_out[sl] = bind & found[:, None]
    return t_out, bind_out


def min_norm_qp(
    a: np.ndarray,
    m: np.ndarray,
    f_ref: float,
    lo: float,
    hi: float,
    rows: np.ndarray | None = None,
    low: np.ndarray | None = None,
    high: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Minimiser of ``||F - F_ref 1||^2`` subject to equilibrium and all limits (module docstring), exact.

    Returns
    -------
    tensions : ndarray, shape (k, n)
        [N] (NaN where no candidate is feasible: the problem is infeasible up to ``QP_FEAS_TOL``).
    found : ndarray of bool, shape (k,)
    """
    k, _, n = a.shape
    nr = 2 * n if rows is None else 4 * n
    d = n - 2
    out = np.full((k, n), np.nan)
    found_out = np.zeros(k, dtype=bool)
    tol = QP_FEAS_TOL * max(abs(hi), 1.0)
    for start in range(0, k, CHUNK):
        sl = slice(start, min(k, start + CHUNK))
        fp, null, _, g, h, rank2 = _reduce(a[sl], m[sl], lo, hi, None if rows is None else rows[sl],
                                           None if low is None else low[sl], None if high is None else high[sl])  # fmt: skip
        pn = g.shape[0]
        z0 = np.einsum("kid,ki->kd", null, f_ref - fp)
        finite = np.isfinite(h)
        h_safe = np.where(finite, h, 0.0)
        best_dist = np.full(pn, np.inf)
        best_z = np.zeros((pn, d))
        for size in range(0, d + 1):
            if size == 0:
                zc = z0[:, None, :]
                okc = np.ones((pn, 1), dtype=bool)
            else:
                subs = _subsets(nr, size)
                gs = g[:, subs, :]  # (P, S, size, d)
                resid = np.einsum("psjd,pd->psj", gs, z0) - h_safe[:, subs]
                gram = np.einsum("psjd,psid->psji", gs, gs)
                det = np.linalg.det(gram)
                tr = np.trace(gram, axis1=2, axis2=3)
                okc = np.all(finite[:, subs], axis=2) & (det > 1e-12 * np.maximum(tr, 1e-300) ** size)
                gram = np.where(okc[..., None, None], gram, np.eye(size))
                lam = np.linalg.solve(gram, resid[..., None])[..., 0]
                zc = z0[:, None, :] - np.einsum("psjd,psj->psd", gs, lam)
            viol = np.max(np.einsum("pjd,psd->psj", g, zc) - np.where(finite, h, np.inf)[:, None, :], axis=2)
            okc = okc & (viol <= tol)
            dist = np.where(okc, np.sum((zc - z0[:, None, :]) ** 2, axis=2), np.inf)
            j = np.argmin(dist, axis=1)
            dj = dist[np.arange(pn), j]
            better = dj < best_dist
            best_dist = np.where(better, dj, best_dist)
            best_z = np.where(better[:, None], zc[np.arange(pn), j], best_z)
        found = np.isfinite(best_dist) & rank2
        out[sl] = np.where(found[:, None], fp + np.einsum("kid,kd->ki", null, best_z), np.nan)
        found_out[sl] = found
    return out, found_out
