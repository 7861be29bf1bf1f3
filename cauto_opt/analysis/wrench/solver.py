"""cvxpy problems solved by Clarabel: parametrised (DPP), compiled once per batch size, batched.

Two problems, each over a batch of ``K`` poses stacked in one solve (the poses are independent, so
the batch is block separable and one interior-point solve handles them all):

tension distribution (QP)
    minimise ``sum_k ||F_k - F_ref||^2`` s.t. ``A_k F_k = m_k``, ``lo <= F_k <= hi`` and the
    tendon-length rows ``low_k <= R_k F_k <= high_k`` (:class:`LengthRows`).
tension margin (LP)
    maximise ``sum_k t_k`` s.t. ``A_k F_kv = m_kv`` for every vertex v of the required set,
    ``F_min + t_k <= F_kv <= F_max - t_k`` and ``low_k + t_k <= R_k F_kv <= high_k - t_k``: the
    same margin on the tensions [N] and on the lengths (in newtons of backbone compression), so the
    LP is always feasible when ``A_k`` has rank 2 (``t_k`` -> -inf relaxes everything), bounded by
    ``(F_max - F_min)/2``, and ``t_k >= 0`` iff every required wrench can be held within both kinds
    of limit. Without length rows ``t_k`` is the tension margin of :mod:`.certificate`.

Problems are cached by shape; a batch smaller than the compiled size is padded with copies of its
first pose. Bad solver status raises :class:`~cauto_opt.errors.CautoOptError`.

The tension-margin LP is also built for Clarabel directly (:func:`solve_tension_margin`, the
default), in the null space of the equilibrium rows: per pose and vertex the tensions that hold
the vertex are ``F_p + N z`` (:func:`~.exact_lp._reduce`), so the LP has ``d + 1`` unknowns per
vertex (``d = n - 2``) and inequality rows only. Its sparsity pattern -- one block per pose, ``v``
vertices sharing the pose's margin ``t`` -- depends only on ``(K, v, d)`` and the number of limit
rows, so it is built once per shape (row indices, column pointers, the permutation into
compressed-column order, and a Clarabel solver whose data are then replaced by ``update``); per
call only the numbers are written into it. The same optimum as the cvxpy form
(:func:`solve_tension_margin_cvxpy`, kept as the reference), without cvxpy's per-solve
canonicalisation.
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import clarabel
import numpy as np
import scipy.sparse as sps

from cauto_opt.errors import CautoOptError

if TYPE_CHECKING:
    import cvxpy as cp

__all__ = ["LengthRows", "solve_tension_distribution", "solve_tension_margin", "solve_tension_margin_cvxpy"]

#: Compiled batch sizes (powers of two); larger batches are split into chunks of the largest
#: (padding e.g. 366 poses to 512 cost more interior-point work than a second solve of 256).
BATCH_SIZES = (8, 32, 128, 256)
#: Largest number of LP rows (poses x vertices) per compiled tension-margin problem.
LP_MAX_ROWS = 2048
_OK = ("optimal", "optimal_inaccurate")  # cvxpy's OPTIMAL, OPTIMAL_INACCURATE


def _cvxpy():  # noqa: ANN202 - the cvxpy module
    """cvxpy, imported on first use (about 0.7 s; the default exact path never needs it)."""
    return importlib.import_module("cvxpy")
#: Stand-in for "no length limit" in the (then unused) length-row parameters [N].
UNBOUNDED_N = 1.0e9


def _bucket(k: int, limit: int = BATCH_SIZES[-1]) -> int:
    for size in BATCH_SIZES:
        if size >= k and size <= limit:
            return size
    return min(limit, BATCH_SIZES[-1])


@dataclass(frozen=True)
class LengthRows:
    """Tendon-length limits as linear constraints on the tensions, in newtons.

    ``low <= rows F <= high`` per pose, with ``rows = s S_F`` (n, n) and the bounds scaled by the
    same ``s`` [N/m] (:attr:`PoseStructure.length_sensitivity`; ``s`` is the design's axial
    stiffness, so one unit is the compression of the backbone by one newton).

    Attributes
    ----------
    rows : ndarray, shape (k, n, n)
        [1].
    low, high : ndarray, shape (k, n)
        [N].
    """

    rows: np.ndarray
    low: np.ndarray
    high: np.ndarray

    def take(self, idx: np.ndarray | slice) -> LengthRows:
        """The rows of some poses."""
        return LengthRows(self.rows[idx], self.low[idx], self.high[idx])


@dataclass(frozen=True)
class _QP:
    problem: cp.Problem
    ax: cp.Parameter
    ay: cp.Parameter
    mx: cp.Parameter
    my: cp.Parameter
    ref: cp.Parameter
    lo: cp.Parameter
    hi: cp.Parameter
    rows: tuple[cp.Parameter, ...]
    llo: cp.Parameter
    lhi: cp.Parameter
    f: cp.Variable


@functools.lru_cache(maxsize=16)
def _tension_qp(n: int, k: int, with_lengths: bool = True) -> _QP:
    cp = _cvxpy()
    ax, ay = cp.Parameter((k, n)), cp.Parameter((k, n))
    mx, my = cp.Parameter(k), cp.Parameter(k)
    ref, lo, hi = cp.Parameter((k, n)), cp.Parameter((k, n)), cp.Parameter((k, n))
    rows = tuple(cp.Parameter((k, n)) for _ in range(n))
    llo, lhi = cp.Parameter((k, n)), cp.Parameter((k, n))
    f = cp.Variable((k, n))
    cons = [
        cp.sum(cp.multiply(ax, f), axis=1) == mx,
        cp.sum(cp.multiply(ay, f), axis=1) == my,
        f >= lo,
        f <= hi,
    ]
    for i, row in enumerate(rows if with_lengths else ()):
        li = cp.sum(cp.multiply(row, f), axis=1)
        cons += [li >= llo[:, i], li <= lhi[:, i]]
    prob = cp.Problem(cp.Minimize(cp.sum_squares(f - ref)), cons)
    return _QP(prob, ax, ay, mx, my, ref, lo, hi, rows, llo, lhi, f)


def _pad(x: np.ndarray, size: int) -> np.ndarray:
    if x.shape[0] == size:
        return x
    reps = np.repeat(x[:1], size - x.shape[0], axis=0)
    return np.concatenate([x, reps], axis=0)


def _check(prob: cp.Problem, what: str) -> None:
    if prob.status not in _OK:
        raise CautoOptError(f"Clarabel could not solve the {what} problem (status {prob.status})")


def _no_length_rows(k: int, n: int) -> LengthRows:
    return LengthRows(np.zeros((k, n, n)), np.full((k, n), -UNBOUNDED_N), np.full((k, n), UNBOUNDED_N))


def solve_tension_distribution(
    a: np.ndarray, m: np.ndarray, f_ref: float, lo: float, hi: float, lengths: LengthRows | None = None
) -> np.ndarray:
    """Optimal tension distribution at k poses (one Clarabel solve per chunk).

    Parameters
    ----------
    a : ndarray, shape (k, 2, n)
        Structure matrices [N m / N].
    m : ndarray, shape (k, 2)
        Required bending forces [N m]; each must be holdable (within the limits).
    f_ref, lo, hi : float
        Reference tension and limits [N].
    lengths : LengthRows, optional
        Tendon-length limits; none by default.

    Returns
    -------
    tensions : ndarray, shape (k, n)
        [N].
    """
    cp = _cvxpy()
    k, _, n = a.shape
    with_lengths = lengths is not None
    lengths = _no_length_rows(k, n) if lengths is None else lengths
    out = np.empty((k, n))
    size = _bucket(k)
    for start in range(0, k, size):
        sl = slice(start, min(k, start + size))
        chunk = sl.stop - sl.start
        kk = _bucket(chunk)
        qp = _tension_qp(n, kk, with_lengths)
        qp.ax.value = _pad(a[sl, 0, :], kk)
        qp.ay.value = _pad(a[sl, 1, :], kk)
        qp.mx.value = _pad(m[sl, 0], kk)
        qp.my.value = _pad(m[sl, 1], kk)
        qp.ref.value = np.full((kk, n), f_ref)
        qp.lo.value = np.full((kk, n), lo)
        qp.hi.value = np.full((kk, n), hi)
        rows = _pad(lengths.rows[sl], kk)
        for i, par in enumerate(qp.rows):
            par.value = rows[:, i, :]  # unused parameters when without lengths
        qp.llo.value, qp.lhi.value = _pad(lengths.low[sl], kk), _pad(lengths.high[sl], kk)
        qp.problem.solve(solver=cp.CLARABEL)
        _check(qp.problem, "tension-distribution")
        out[sl] = qp.f.value[:chunk]
    return out


@dataclass(frozen=True)
class _LP:
    problem: cp.Problem
    ax: cp.Parameter
    ay: cp.Parameter
    mx: cp.Parameter
    my: cp.Parameter
    rows: tuple[cp.Parameter, ...]
    llo: cp.Parameter
    lhi: cp.Parameter
    t: cp.Variable
    f: cp.Variable


@functools.lru_cache(maxsize=16)
def _tension_lp(n: int, k: int, v: int, f_min: float, f_max: float, with_lengths: bool = True) -> _LP:
    cp = _cvxpy()
    ax, ay = cp.Parameter((k, n)), cp.Parameter((k, n))
    mx, my = cp.Parameter((k, v)), cp.Parameter((k, v))
    rows = tuple(cp.Parameter((k, n)) for _ in range(n))
    llo, lhi = cp.Parameter((k, n)), cp.Parameter((k, n))
    f = cp.Variable((k, v * n))  # row: one pose; columns: the n tensions of vertex 0, 1, ...
    t = cp.Variable((k, 1))
    cons = [f >= f_min + t, f <= f_max - t]
    for j in range(v):
        fj = f[:, j * n : (j + 1) * n]
        cons += [cp.sum(cp.multiply(ax, fj), axis=1) == mx[:, j], cp.sum(cp.multiply(ay, fj), axis=1) == my[:, j]]
        for i, row in enumerate(rows if with_lengths else ()):
            li = cp.sum(cp.multiply(row, fj), axis=1)
            cons += [li >= llo[:, i] + t[:, 0], li <= lhi[:, i] - t[:, 0]]
    prob = cp.Problem(cp.Maximize(cp.sum(t)), cons)
    return _LP(prob, ax, ay, mx, my, rows, llo, lhi, t, f)


def solve_tension_margin_cvxpy(
    a: np.ndarray, m0: np.ndarray, dev: np.ndarray, f_min: float, f_max: float, lengths: LengthRows | None = None
) -> np.ndarray:
    """Tension margin at k poses by linear programming (cvxpy DPP problem solved by Clarabel, batched).

    The reference form of :func:`solve_tension_margin` (same arguments, same result).

    Parameters
    ----------
    a : ndarray, shape (k, 2, n)
        Structure matrices (rank 2) [N m / N].
    m0 : ndarray, shape (k, 2)
        Nominal required bending forces [N m].
    dev : ndarray, shape (k, 2, v)
        Deviations of the required-set vertices [N m].
    f_min, f_max : float
        Tension limits [N].
    lengths : LengthRows, optional
        Tendon-length limits, the same for every vertex; none by default.

    Returns
    -------
    t : ndarray, shape (k,)
        Tension margin [N]: the largest ``t`` such that every required wrench is held with the
        tensions in ``[F_min + t, F_max - t]`` and the length rows in ``[low + t, high - t]``;
        >= 0 iff every required wrench can be held within both kinds of limit.
    """
    cp = _cvxpy()
    k, _, n = a.shape
    with_lengths = lengths is not None
    lengths = _no_length_rows(k, n) if lengths is None else lengths
    v = dev.shape[2]
    limit = max(1, LP_MAX_ROWS // v)
    out = np.empty(k)
    size = _bucket(k, limit) if k > 1 else 1
    for start in range(0, k, size):
        sl = slice(start, min(k, start + size))
        chunk = sl.stop - sl.start
        kk = _bucket(chunk, limit) if chunk > 1 else 1
        lp = _tension_lp(n, kk, v, float(f_min), float(f_max), with_lengths)
        aa = _pad(a[sl], kk)
        mm = _pad(m0[sl][:, :, None] + dev[sl], kk)  # (kk, 2, v)
        lp.ax.value, lp.ay.value = aa[:, 0, :], aa[:, 1, :]
        lp.mx.value, lp.my.value = mm[:, 0, :], mm[:, 1, :]
        rows = _pad(lengths.rows[sl], kk)
        for i, par in enumerate(lp.rows):
            par.value = rows[:, i, :]
        lp.llo.value, lp.lhi.value = _pad(lengths.low[sl], kk), _pad(lengths.high[sl], kk)
        try:
            lp.problem.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            # A badly scaled pose can make Clarabel fail on the whole padded batch: re-solve the
            # chunk pose by pose; a pose it still cannot solve gets NaN (never counted feasible).
            if chunk == 1 and kk == 1:
                out[sl] = np.nan
                continue
            for i in range(sl.start, sl.stop):
                one = slice(i, i + 1)
                out[i] = solve_tension_margin_cvxpy(a[one], m0[one], dev[one], f_min, f_max, lengths.take(np.arange(i, i + 1)) if with_lengths else None)[0]
            continue
        _check(lp.problem, "tension-margin")
        out[sl] = lp.t.value[:chunk, 0]
    return out


#: Poses per direct Clarabel tension-margin problem; larger batches are chunked. One interior-point
#: solve runs until its slowest block has converged, so beyond a few dozen poses a bigger batch costs
#: more per pose, not less (16 was the cheapest per pose on the larmbot preset's LPs).
DIRECT_BATCH_SIZES = (1, 4, 16)
_DIRECT_OK = (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)


@dataclass(frozen=True, eq=False)
class _DirectLP:
    """The tension-margin LP of K poses x v vertices for Clarabel, in the equilibrium's null space.

    Per pose the tensions holding vertex j are ``F = F_p,j + N z_j`` (``N`` a basis of the null
    space of ``A``, ``d = n - 2`` columns; :func:`~.exact_lp._reduce`), so the LP is
    ``min -sum_k t_k`` s.t. ``g_r . z_j + t <= h_jr`` for every limit row r (tension max/min, length
    max/min): ``d + 1`` unknowns per vertex and no equality rows. ``x`` per pose: ``z`` of the v
    vertices, then ``t``.
    """

    k: int
    v: int
    d: int
    n_rows_per_vertex: int
    indices: np.ndarray  # CSC row indices
    indptr: np.ndarray
    position: np.ndarray  # COO entry -> CSC position
    shape: tuple[int, int]
    solver: list  # [clarabel.DefaultSolver | None], created on first solve, then updated


@functools.lru_cache(maxsize=16)
def _direct_lp(k: int, v: int, d: int, nr: int) -> _DirectLP:
    nx = v * d + 1
    pose = np.arange(k)[:, None, None]
    vert = np.arange(v)[None, :, None]
    lim = np.arange(nr)[None, None, :]
    row = (pose * v + vert) * nr + lim  # (k, v, nr)
    col_z = (pose * nx + vert * d)[..., None] + np.arange(d)  # (k, v, 1, d)
    rows = [np.broadcast_to(row[..., None], (k, v, nr, d)).ravel(), row.ravel()]
    cols = [np.broadcast_to(col_z, (k, v, nr, d)).ravel(), np.broadcast_to((np.arange(k) * nx + v * d)[:, None, None], (k, v, nr)).ravel()]
    r, c = np.concatenate(rows), np.concatenate(cols)
    order = np.lexsort((r, c))
    indptr = np.concatenate([[0], np.cumsum(np.bincount(c, minlength=k * nx))]).astype(np.int64)
    position = np.empty_like(order)
    position[order] = np.arange(order.size)
    return _DirectLP(k, v, d, nr, r[order].astype(np.int64), indptr, position, (k * v * nr, k * nx), [None])


def _direct_solve(lp: _DirectLP, g: np.ndarray, h: np.ndarray) -> tuple[bool, np.ndarray]:
    """Solve the batch: ``g`` (K, nr, d) limit rows in z, ``h`` (K, v, nr) their right-hand sides."""
    k, v, nr = lp.k, lp.v, lp.n_rows_per_vertex
    data = np.empty(lp.position.size)
    data[lp.position] = np.concatenate([np.broadcast_to(g[:, None], (k, v, nr, lp.d)).ravel(), np.ones(k * v * nr)])
    b = np.minimum(h.ravel(), UNBOUNDED_N)
    nx = v * lp.d + 1
    if lp.solver[0] is None:
        q = np.zeros(lp.shape[1])
        q[nx - 1 :: nx] = -1.0
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False  # keeps the pattern, so later calls only update the data
        # Batches skip the iterative refinement of the KKT solves (margins within ~1e-10 N of it
        # on the preset, a quarter of the time); a pose solved alone (the fallback) keeps it.
        settings.iterative_refinement_enable = k == 1
        a_mat = sps.csc_matrix((data, lp.indices, lp.indptr), shape=lp.shape)
        lp.solver[0] = clarabel.DefaultSolver(sps.csc_matrix((lp.shape[1], lp.shape[1])), q, a_mat, b,
                                              [clarabel.NonnegativeConeT(lp.shape[0])], settings)  # fmt: skip
    else:
        lp.solver[0].update(A=data, b=b)
    sol = lp.solver[0].solve()
    return sol.status in _DIRECT_OK, np.asarray(sol.x)[nx - 1 :: nx]


def _direct_bucket(k: int) -> int:
    for size in DIRECT_BATCH_SIZES:
        if size >= k:
            return size
    return DIRECT_BATCH_SIZES[-1]


def solve_tension_margin(
    a: np.ndarray, m0: np.ndarray, dev: np.ndarray, f_min: float, f_max: float, lengths: LengthRows | None = None
) -> np.ndarray:
    """Tension margin at k poses by linear programming (Clarabel called directly, batched).

    Parameters
    ----------
    a : ndarray, shape (k, 2, n)
        Structure matrices (rank 2) [N m / N].
    m0 : ndarray, shape (k, 2)
        Nominal required bending forces [N m].
    dev : ndarray, shape (k, 2, v)
        Deviations of the required-set vertices [N m].
    f_min, f_max : float
        Tension limits [N].
    lengths : LengthRows, optional
        Tendon-length limits, the same for every vertex; none by default.

    Returns
    -------
    t : ndarray, shape (k,)
        Tension margin [N]: the largest ``t`` such that every required wrench is held with the
        tensions in ``[F_min + t, F_max - t]`` and the length rows in ``[low + t, high - t]``;
        >= 0 iff every required wrench can be held within both kinds of limit. NaN where Clarabel
        cannot solve a pose on its own (never counted feasible).
    """
    from cauto_opt.analysis.wrench.exact_lp import _reduce  # the null-space reduction of the enumeration LP

    k, _, n = a.shape
    v = dev.shape[2]
    with_lengths = lengths is not None
    rep = np.repeat(np.arange(k), v)
    m_all = (m0[:, :, None] + dev).transpose(0, 2, 1).reshape(-1, 2)
    if with_lengths:
        low, high = np.maximum(lengths.low, -UNBOUNDED_N), np.minimum(lengths.high, UNBOUNDED_N)
        _, _, _, g_all, h_all, rank2 = _reduce(a[rep], m_all, f_min, f_max, lengths.rows[rep], low[rep], high[rep])
    else:
        _, _, _, g_all, h_all, rank2 = _reduce(a[rep], m_all, f_min, f_max, None, None, None)
    nr = g_all.shape[1]
    g_pose = g_all.reshape(k, v, nr, n - 2)[:, 0]  # the same null space for every vertex of a pose
    h_pose = h_all.reshape(k, v, nr)
    full_rank = np.all(rank2.reshape(k, v), axis=1)
    out = np.full(k, np.nan)
    size = _direct_bucket(k)
    for start in range(0, k, size):
        sl = slice(start, min(k, start + size))
        chunk = sl.stop - sl.start
        kk = _direct_bucket(chunk)
        lp = _direct_lp(kk, v, n - 2, nr)
        ok, t = _direct_solve(lp, _pad(g_pose[sl], kk), _pad(h_pose[sl], kk))
        if ok:
            out[sl] = np.where(full_rank[sl], t[:chunk], np.nan)
        elif chunk == 1 and kk == 1:
            out[sl] = np.nan
        else:  # a badly scaled pose can fail the whole batch: pose by pose
            for i in range(sl.start, sl.stop):
                one = np.arange(i, i + 1)
                out[i] = solve_tension_margin(a[one], m0[one], dev[one], f_min, f_max, lengths.take(one) if with_lengths else None)[0]
    return out
