"""How the calibration problem is solved: robust nonlinear least squares (IPOPT over the full space),
covariance from the Jacobian at the optimum, and the identifiability test.

Fit: one NLP in CasADi with the scaled parameters and every hold's equilibrium as unknowns and the
equilibrium equations as constraints (:class:`~cauto_opt.calibration.problem.CalibrationProblem`),
minimising ``sum rho(z / s)`` over the whitened residuals z, with the soft-L1 loss
``rho(r) = 2 c^2 (sqrt(1 + (r/c)^2) - 1)`` (``c`` = :data:`SOFT_L1_C`; quadratic for small r, linear
for outliers) and ``s`` a robust (MAD) scale of each residual kind from the previous pass, plus
optionally a Gaussian prior on the parameters.

Covariance: with the equilibria eliminated (implicit function theorem), ``J = dz/dd``; the IRLS
weights of the loss at the optimum ``w = 1/sqrt(1 + (r/c)^2)``; ``Cov = phi (J^T W J)^-1`` with the
variance factor ``phi = max(1, sum w z^2 / (N - p))`` (so a model error or residual sway beyond the
stated noise widens the standard errors instead of being ignored).

Identifiability: the columns of ``sqrt(W) J`` scaled by each parameter's prior spread; while the
smallest singular value is below :data:`RANK_RTOL` of the largest, or some parameter's standard
error exceeds :data:`DETERMINED_FRACTION` of its prior spread, the worst parameter is fixed at its
prior value (the one with the largest share of the weakest singular vector, or the largest
relative error) and named, with the parameters it is confounded with. Then, with the consider
covariance of the parameters fixed so far (their prior spread propagated through the fit), any
parameter whose error exceeds :data:`CONSIDER_FRACTION` of its prior spread is fixed too: it is
known only through the prior of a parameter the data do not determine. The reported standard
errors include that consider covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from cauto_opt.calibration.problem import CalibrationProblem

__all__ = ["FitResult", "Identifiability", "covariance", "fit", "identifiability", "robust_scale"]

#: Corner of the soft-L1 loss, in robust-scale units.
SOFT_L1_C = 2.0
#: Singular values below this fraction of the largest count as zero.
RANK_RTOL = 1e-7
#: A parameter is determined when its standard error from the data alone is below this fraction of its prior spread.
DETERMINED_FRACTION = 0.2
#: A determined parameter whose error, with the prior spread of the fixed ones propagated, exceeds
#: this fraction of its own prior spread is not determined either (it is known only through a prior).
CONSIDER_FRACTION = 0.5
#: Singular-vector share above which a parameter is named as part of a confounded direction.
_SHARE = 0.25


@dataclass
class FitResult:
    """Solution of one fit: scaled parameters (all, fixed ones at their value), equilibria, status."""

    d: np.ndarray
    y: np.ndarray
    status: str
    success: bool
    iterations: int
    objective: float


def robust_scale(z: np.ndarray, kinds: np.ndarray) -> np.ndarray:
    """MAD scale (>= 1) of the whitened residuals z (ne, H) per residual kind, broadcast to (ne, 1)."""
    out = np.ones((z.shape[0], 1))
    for k in np.unique(kinds):
        rows = kinds == k
        v = z[rows].ravel()
        out[rows] = max(1.0, 1.4826 * float(np.median(np.abs(v - np.median(v)))))
    return out


def fit(
    problem: CalibrationProblem,
    free: np.ndarray,
    d0: np.ndarray,
    y0: np.ndarray,
    scale: np.ndarray | None = None,
    prior_weight: float = 0.0,
    robust: bool = True,
    max_iter: int = 1000,
) -> FitResult:
    """Solve the NLP for the parameters in ``free`` (others held at ``d0``), from equilibria ``y0`` (ny, H)."""
    ps = problem.pset
    H, ny, ne = problem.n_holds, problem.ny, problem.ne
    free = np.asarray(free, bool)
    nf = int(free.sum())
    x = ca.MX.sym("x", nf + ny * H)
    dfree = x[:nf]
    sel = np.zeros((len(ps), nf))
    sel[np.flatnonzero(free), np.arange(nf)] = 1.0
    dfix = np.where(free, 0.0, d0)
    dfull = ca.DM(dfix) + ca.DM(sel) @ dfree
    ymat = ca.reshape(x[nf:], ny, H)
    dm = ca.repmat(dfull, 1, H)
    g = problem.g_expr.map(H)(ymat, dm, ca.DM(problem.commands), ca.DM(problem.wrenches))
    e = problem.e_expr.map(H)(ymat, dm, ca.DM(problem.r_meas), ca.DM(problem.f_meas))[:ne, :]
    s = np.ones((ne, 1)) if scale is None else scale
    r = e / ca.DM(problem.sigma * s)
    if robust:
        c = SOFT_L1_C
        obj = ca.sum1(ca.sum2(2 * c**2 * (ca.sqrt(1 + (r / c) ** 2) - 1)))
    else:
        obj = ca.sum1(ca.sum2(r**2))
    if prior_weight > 0 and nf:
        psd = ps.prior_sd[free]
        obj = obj + prior_weight * ca.sumsqr(dfree / ca.DM(psd))
    nlp = {"x": x, "f": 0.5 * obj, "g": ca.vec(g)}
    opts = {"expand": True, "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10, "ipopt.max_iter": max_iter,
            "ipopt.acceptable_tol": 1e-7}  # fmt: skip
    solver = ca.nlpsol("calibration", "ipopt", nlp, opts)
    lbx = np.concatenate([ps.lower[free], np.full(ny * H, -np.inf)])
    ubx = np.concatenate([ps.upper[free], np.full(ny * H, np.inf)])
    x0 = np.concatenate([np.asarray(d0, float)[free], np.asarray(y0, float).T.ravel()])
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
    st = solver.stats()
    xs = np.asarray(sol["x"]).ravel()
    d = np.array(d0, float)
    d[free] = xs[:nf]
    y = xs[nf:].reshape(H, ny).T
    return FitResult(d=d, y=y, status=str(st.get("return_status")), success=bool(st.get("success")),
                     iterations=int(st.get("iter_count", -1)), objective=float(sol["f"]))  # fmt: skip


def irls_weights(z: np.ndarray, scale: np.ndarray, robust: bool = True) -> np.ndarray:
    """Weights ``1/sqrt(1 + (z/(s c))^2)`` of the soft-L1 loss (ones without ``robust``), same shape as z."""
    if not robust:
        return np.ones_like(z)
    return 1.0 / np.sqrt(1.0 + (z / (scale * SOFT_L1_C)) ** 2)


def covariance(jac: np.ndarray, z: np.ndarray, w: np.ndarray, cols: np.ndarray, consider: np.ndarray | None = None,
               consider_sd: np.ndarray | None = None) -> tuple[np.ndarray, float]:  # fmt: skip
    """``(Cov (p, p), phi)`` of the parameters ``cols`` from Jacobian rows (N, P), residuals (N,), weights (N,).

    With ``consider`` (mask of parameters held at their prior value) and their prior spreads
    ``consider_sd`` (P,), the covariance adds what those spreads do to the estimate (consider
    covariance): ``A J_c diag(sd_c^2) J_c^T A^T`` with ``A = (J^T W J)^-1 J^T W``, so a parameter that
    only seems determined because a confounded one was fixed gets the error it really has.
    """
    cols = np.asarray(cols, bool)
    sw = np.sqrt(w)[:, None]
    j = jac[:, cols] * sw
    p = int(np.count_nonzero(cols))
    dof = max(z.size - p, 1)
    phi = max(1.0, float(np.sum(w * z**2)) / dof)
    inv = np.linalg.pinv(j.T @ j, rcond=1e-14)
    cov = phi * inv
    if consider is not None and np.any(consider):
        jc = jac[:, consider] * sw * np.asarray(consider_sd)[consider][None, :]
        s = inv @ (j.T @ jc)
        cov = cov + s @ s.T
    return cov, phi


@dataclass
class Identifiability:
    """Outcome of the identifiability test.

    Attributes
    ----------
    determined : ndarray of bool, shape (P,)
    dropped : list of dict
        In dropping order: ``name``, ``reason`` (``"rank"`` or ``"weak"``), ``relative_error`` (data-only SE / prior spread),
        ``confounded_with`` (names).
    singular_values : ndarray
        Of the prior-scaled weighted Jacobian with every candidate.
    rank : int
    condition_number : float
    """

    determined: np.ndarray
    dropped: list[dict] = field(default_factory=list)
    singular_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rank: int = 0
    condition_number: float = math.inf


def identifiability(jac: np.ndarray, z: np.ndarray, w: np.ndarray, names: tuple[str, ...], prior_sd: np.ndarray,
                    candidates: np.ndarray) -> Identifiability:  # fmt: skip
    """Subset selection (see the module docstring) over the ``candidates`` columns of ``jac``."""
    js = jac * np.sqrt(w)[:, None] * prior_sd[None, :]
    active = np.asarray(candidates, bool).copy()
    sv_all = np.linalg.svd(js[:, active], compute_uv=False) if active.any() else np.zeros(0)
    rank = int(np.sum(sv_all > RANK_RTOL * sv_all[0])) if sv_all.size else 0
    cond = float(sv_all[0] / sv_all[-1]) if sv_all.size and sv_all[-1] > 0 else math.inf
    out = Identifiability(determined=active.copy(), singular_values=sv_all, rank=rank, condition_number=cond)
    while active.any():
        idx = np.flatnonzero(active)
        _, sv, vt = np.linalg.svd(js[:, idx], full_matrices=False)
        weakest = vt[-1]
        if sv[-1] <= RANK_RTOL * sv[0]:
            k = int(np.argmax(np.abs(weakest)))
            partners = [names[idx[j]] for j in np.flatnonzero(np.abs(weakest) > _SHARE) if j != k]
            out.dropped.append({"name": names[idx[k]], "reason": "rank", "relative_error": math.inf, "confounded_with": partners})
            active[idx[k]] = False
            continue
        cov, _ = covariance(js, z, w, active)
        rel = np.sqrt(np.diag(cov))
        k = int(np.argmax(rel))
        if rel[k] <= DETERMINED_FRACTION:
            break
        sd = np.sqrt(np.diag(cov))
        corr = cov[k] / (sd[k] * sd)
        partners = [names[idx[j]] for j in np.argsort(-np.abs(corr)) if j != k and abs(corr[j]) > 0.9][:4]
        out.dropped.append({"name": names[idx[k]], "reason": "weak", "relative_error": float(rel[k]), "confounded_with": partners})
        active[idx[k]] = False
    # second stage: the error including the prior spread of what was fixed (consider covariance)
    while active.any():
        idx = np.flatnonzero(active)
        cov, _ = covariance(js, z, w, active, ~active & np.asarray(candidates, bool), np.ones(js.shape[1]))
        rel = np.sqrt(np.diag(cov))
        k = int(np.argmax(rel))
        if rel[k] <= CONSIDER_FRACTION:
            break
        fixed = [names[j] for j in np.flatnonzero(~active & np.asarray(candidates, bool))]
        jc = js[:, ~active & np.asarray(candidates, bool)]
        jk = js[:, idx[k]]
        share = np.abs(jc.T @ jk) / (np.linalg.norm(jc, axis=0) * np.linalg.norm(jk) + 1e-300)
        partners = [fixed[j] for j in np.argsort(-share)[:3] if share[j] > 0.1]
        out.dropped.append({"name": names[idx[k]], "reason": "consider", "relative_error": float(rel[k]), "confounded_with": partners})
        active[idx[k]] = False
    out.determined = active
    return out
