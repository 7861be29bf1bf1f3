"""Newton's method on the KKT conditions of the IK NLP, in C, with the generated SQP as its fallback.

For a model without shape coordinates (the constant-curvature arc) and an objective that is a sum
of squares of the tensions (min sum F^2, or a pretension), the NLP of
:mod:`cauto_opt.analysis.ik.problem` has a structure that a general SQP does not use:

- the objective depends on the tensions only, with Hessian ``I`` on them;
- the equality rows (``nq`` equilibrium rows and ``k`` target rows) leave ``n - k`` degrees of
  freedom in the tensions; at a minimiser ``n - k`` tensions sit at a bound and ``k`` are free
  (one tendon of each antagonistic pair slack);
- with that active set fixed, the equality rows are a *square* system in the coordinates and the
  ``k`` free tensions, solved by Newton's method with only the constraints and their Jacobian (no
  Hessian of the Lagrangian, no QP), and the multipliers follow from the transposed Newton matrix.

The generated C function ``<name>_fast`` (same inputs and outputs as the SQP solve function of
:func:`cauto_opt.analysis.ik.method.solve_function`) does, all in C:

1. **Active set.** A warm start gives it (tensions at a bound with a multiplier of the bound's
   sign). Otherwise the least-norm tensions of the equality rows linearised at the start point
   (one KKT solve with all tensions free, the first step of the SQP) rank the tendons: the ``k``
   with the largest tensions are free, the others at the bound they are nearest to. When more than
   ``k`` of those tensions lie within their bounds (a pretension objective often keeps every tendon
   taut), the minimiser likely has more than ``k`` free tensions, the system is not square and the
   target goes to the SQP at once.
2. **Newton** on the square system from the start point, to a residual of :data:`NEWTON_TOL`.
3. **Multipliers** from the transposed Newton matrix, then those of the tension bounds.
4. **Check.** Free tensions within their bounds and bound multipliers of the right sign (dual
   feasibility); when one fails, the worst free tension and the worst bound swap roles and
   Newton runs again (at most :data:`MAX_SWAPS` times). The KKT measures returned (stationarity of
   the Lagrangian, largest bound violation) are computed from the constraints and Jacobian at the
   returned point, exactly as the SQP solve function defines them; the result is accepted only
   when they meet the solver's tolerances and every other inequality (tendon lengths, bending
   limit) holds.
5. **Fallback.** Whatever fails (another active set, a length or bending limit binding, no
   convergence, an infeasible target) runs the generated SQP of the same NLP on the same inputs,
   so the answer never depends on the active-set guess being right. The return value says which
   path answered (0: Newton; see :data:`REASONS`).
"""

from __future__ import annotations

import functools

import casadi as ca

from cauto_opt.analysis.ik.problem import Objective, TargetKind, ik_nlp, layout
from cauto_opt.model.backbone import BackboneModel

__all__ = ["MAX_SWAPS", "NEWTON_KINDS", "NEWTON_MAX_ITER", "NEWTON_TOL", "REASONS", "driver_code", "parts_function", "supports"]

#: Newton iterations per active set before the target is handed to the SQP.
NEWTON_MAX_ITER = 12
#: Largest equality residual accepted (rows scaled to rad and m; the SQP's tol_pr is 1e-12).
NEWTON_TOL = 1e-13
#: Active-set swaps after the first guess before the target is handed to the SQP.
MAX_SWAPS = 4
#: A free tension may lie this far outside its bound, and a bound multiplier this far on the wrong
#: side of zero, and still count as feasible (round-off of a tension exactly at its bound) [N].
BOUND_TOL_N = 1e-11
#: Distance to a bound below which a warm start's tension counts as at it [N].
WARM_ACTIVE_TOL_N = 1e-7

#: Return values of ``<name>_fast`` (bit 8 set in addition when the SQP itself returned nonzero).
REASONS = {
    0: "newton",
    1: "sqp: the least-norm step is singular",
    2: "sqp: Newton did not converge",
    3: "sqp: no active set passed the dual-feasibility check",
    4: "sqp: a tendon-length or bending limit binds, or the KKT measures miss the tolerances",
}


#: Target kinds with the Newton path: two target rows on the bending. An orientation target also
#: fixes the twist, which the tendons hold only through a nearly singular torsion row (Newton stalls
#: there), and a position target fixes the elongation, so every tendon is usually taut (more free
#: tensions than target rows): both go to the SQP directly.
NEWTON_KINDS = (TargetKind.BENDING, TargetKind.IMU_TILT)


def supports(kind: TargetKind, objective: Objective, model: BackboneModel) -> bool:
    """Whether ``<name>_fast`` handles this problem (a model without shape coordinates, a target of
    :data:`NEWTON_KINDS`, objective min sum F^2 or a pretension)."""
    has_shape = model.nq > model.layout.shape.start
    return not has_shape and kind in NEWTON_KINDS and objective in (Objective.MIN_SUM_SQUARES, Objective.PRETENSION)


@functools.lru_cache(maxsize=32)
def parts_function(kind: TargetKind, objective: Objective, model: BackboneModel) -> ca.Function:
    """``(x, p) -> (g (ng,), dg/dx (ng, nx) dense, column-major in C)``: what the Newton solve needs."""
    nlp, lay = ik_nlp(kind, objective, model)
    x, p, g = nlp["x"], nlp["p"], nlp["g"]
    jac = ca.densify(ca.jacobian(g, x))
    return ca.Function(f"{_base(kind, objective, model)}_parts", [x, p], [g, jac], ["x", "p"], ["g", "jac"], {"cse": True})


def _base(kind: TargetKind, objective: Objective, model: BackboneModel) -> str:
    from cauto_opt.analysis.ik.method import function_name

    return function_name(kind, objective, model)


def driver_code(kind: TargetKind, objective: Objective, model: BackboneModel, stationarity_tol: float, violation_tol: float) -> str:
    """C code of ``<name>_fast`` (append to the generated code of the SQP and :func:`parts_function`)."""
    lay = layout(kind, objective, model)
    parts = parts_function(kind, objective, model)
    name = _base(kind, objective, model)
    neq = lay.equality_rows
    return _TEMPLATE % {
        "name": name,
        "parts": parts.name(),
        "nq": lay.nq,
        "n": lay.n,
        "k": lay.target_rows,
        "nx": lay.nx,
        "ng": lay.ng,
        "np": lay.np,
        "neq": neq,
        "pre": "p[NP - 1]" if objective is Objective.PRETENSION else "0.0",
        "sz_arg": max(parts.sz_arg(), 2),
        "sz_res": max(parts.sz_res(), 2),
        "sz_iw": parts.sz_iw() + 1,
        "sz_w": parts.sz_w() + 1,
        "newton_tol": repr(NEWTON_TOL),
        "newton_max": NEWTON_MAX_ITER,
        "max_swaps": MAX_SWAPS,
        "bound_tol": repr(BOUND_TOL_N),
        "warm_tol": repr(WARM_ACTIVE_TOL_N),
        "stat_tol": repr(float(stationarity_tol)),
        "viol_tol": repr(float(violation_tol)),
    }


_TEMPLATE = r"""
/* ---- Newton on the KKT conditions with the active set of the tension bounds (see kkt_c.py) ---- */
#include <math.h>
#include <string.h>
#define NQ %(nq)d
#define NT %(n)d
#define NK %(k)d
#define NX %(nx)d
#define NG %(ng)d
#define NP %(np)d
#define NEQ %(neq)d
#define NLS (NX + NEQ)

/* Solve a x = b in place (a row-major m x m, partial pivoting); 1 if a pivot is zero or not finite. */
static int %(name)s_lin_solve(casadi_real* a, casadi_real* b, int m) {
  int i, j, k, piv;
  casadi_real t, mx;
  for (k = 0; k < m; ++k) {
    piv = k;
    mx = fabs(a[k * m + k]);
    for (i = k + 1; i < m; ++i) if (fabs(a[i * m + k]) > mx) { mx = fabs(a[i * m + k]); piv = i; }
    if (!(mx > 0.0) || !isfinite(mx)) return 1;
    if (piv != k) {
      for (j = 0; j < m; ++j) { t = a[k * m + j]; a[k * m + j] = a[piv * m + j]; a[piv * m + j] = t; }
      t = b[k]; b[k] = b[piv]; b[piv] = t;
    }
    for (i = k + 1; i < m; ++i) {
      t = a[i * m + k] / a[k * m + k];
      if (t != 0.0) {
        for (j = k + 1; j < m; ++j) a[i * m + j] -= t * a[k * m + j];
        b[i] -= t * b[k];
      }
    }
  }
  for (k = m - 1; k >= 0; --k) {
    t = b[k];
    for (j = k + 1; j < m; ++j) t -= a[k * m + j] * b[j];
    b[k] = t / a[k * m + k];
  }
  return 0;
}

/* g (NG) and dg/dx (NG x NX, column-major) at x. */
static int %(name)s_eval(const casadi_real* x, const casadi_real* p, casadi_real* g, casadi_real* jac) {
  const casadi_real* arg[%(sz_arg)d];
  casadi_real* res[%(sz_res)d];
  casadi_int iw[%(sz_iw)d];
  casadi_real w[%(sz_w)d];
  memset(arg, 0, sizeof(arg));
  memset(res, 0, sizeof(res));
  arg[0] = x; arg[1] = p; res[0] = g; res[1] = jac;
  return %(parts)s(arg, res, iw, w, 0);
}

#define JAC(r, c) jac[(r) + (c) * NG]

/* The Newton solve; 0 and the outputs written when it answered, else a reason code (outputs untouched). */
static int %(name)s_newton(const casadi_real** arg, casadi_real** res) {
  const casadi_real *x0 = arg[0], *p = arg[1], *lbx = arg[2], *ubx = arg[3], *lbg = arg[4], *ubg = arg[5], *lam_x0 = arg[6];
  const casadi_real pre = %(pre)s;
  casadi_real x[NX], g[NG], jac[NG * NX], a[NLS * NLS], b[NLS], lam[NEQ], lam_x[NX], grad[NX], rank[NT];
  int side[NT], var[NEQ];  /* side: -1 at the lower bound, +1 at the upper bound, 0 free; var: unknowns of the square system */
  int i, j, r, it, swap, nfree, warm = 0, converged;
  casadi_real t, rmax, stat, viol, worst_f, worst_l;
  int wf, wl;
  for (i = 0; i < NX; ++i) x[i] = x0[i] == x0[i] ? x0[i] : 0.0;
  if (!lam_x0) lam_x0 = lam_x;  /* (zeros set below) */
  for (i = 0; i < NX; ++i) lam_x[i] = 0.0;
  for (i = 0; i < NT; ++i) {
    side[i] = 0;
    t = lam_x0[NQ + i];
    if (t != 0.0) warm = 1;
    if (t < 0.0 && x[NQ + i] - lbx[NQ + i] <= %(warm_tol)s) side[i] = -1;
    else if (t > 0.0 && ubx[NQ + i] - x[NQ + i] <= %(warm_tol)s) side[i] = 1;
  }
  nfree = 0;
  for (i = 0; i < NT; ++i) nfree += side[i] == 0;
  if (%(name)s_eval(x, p, g, jac)) return 2;
  if (!warm || nfree != NK) {
    /* least-norm tensions of the linearised equality rows, all tensions free: unknowns dx (NX), lam (NEQ) */
    memset(a, 0, sizeof(a));
    for (i = 0; i < NX; ++i) {
      b[i] = i >= NQ ? -(x[i] - pre) : 0.0;
      if (i >= NQ) a[i * NLS + i] = 1.0;
      for (r = 0; r < NEQ; ++r) { a[i * NLS + NX + r] = JAC(r, i); a[(NX + r) * NLS + i] = JAC(r, i); }
    }
    for (r = 0; r < NEQ; ++r) b[NX + r] = -(g[r] - lbg[r]);
    if (%(name)s_lin_solve(a, b, NLS)) return 1;
    /* rank: the k largest tensions are free, the others at the bound nearest to them; more than k
       within their bounds (a pretension objective often keeps every tendon taut) is not a square system */
    nfree = 0;
    for (i = 0; i < NT; ++i) {
      rank[i] = x[NQ + i] + b[NQ + i];
      nfree += rank[i] > lbx[NQ + i] && rank[i] < ubx[NQ + i];
    }
    if (nfree > NK) return 3;
    for (i = 0; i < NT; ++i) {
      int above = 0;
      for (j = 0; j < NT; ++j) above += rank[j] > rank[i] || (rank[j] == rank[i] && j < i);
      if (above < NK) side[i] = 0;
      else side[i] = rank[i] - lbx[NQ + i] <= ubx[NQ + i] - rank[i] ? -1 : 1;
    }
  }
  for (swap = 0; swap <= %(max_swaps)d; ++swap) {
    nfree = 0;
    converged = 0;  /* here: whether a tension moved to its bound */
    for (i = 0; i < NQ; ++i) var[nfree++] = i;
    for (i = 0; i < NT; ++i) {
      if (side[i] == 0) { if (nfree < NEQ) var[nfree] = NQ + i; ++nfree; }
      else if (x[NQ + i] != (side[i] < 0 ? lbx[NQ + i] : ubx[NQ + i])) {
        x[NQ + i] = side[i] < 0 ? lbx[NQ + i] : ubx[NQ + i];
        converged = 1;
      }
    }
    if (nfree != NEQ) return 3;
    if (converged && %(name)s_eval(x, p, g, jac)) return 2;
    converged = 0;
    for (it = 0; it <= %(newton_max)d; ++it) {
      rmax = 0.0;
      for (r = 0; r < NEQ; ++r) { t = fabs(g[r] - lbg[r]); if (!(t <= rmax)) rmax = t; }
      if (rmax <= %(newton_tol)s) { converged = 1; break; }
      if (it == %(newton_max)d) break;
      for (r = 0; r < NEQ; ++r) {
        for (j = 0; j < NEQ; ++j) a[r * NEQ + j] = JAC(r, var[j]);
        b[r] = -(g[r] - lbg[r]);
      }
      if (%(name)s_lin_solve(a, b, NEQ)) return 2;
      for (j = 0; j < NEQ; ++j) x[var[j]] += b[j];
      if (%(name)s_eval(x, p, g, jac)) return 2;
    }
    if (!converged) return 2;
    /* multipliers of the equality rows: (dg_eq/dx_var)^T lam = -grad f_var */
    for (j = 0; j < NEQ; ++j) {
      for (r = 0; r < NEQ; ++r) a[j * NEQ + r] = JAC(r, var[j]);
      b[j] = var[j] >= NQ ? -(x[var[j]] - pre) : 0.0;
    }
    if (%(name)s_lin_solve(a, b, NEQ)) return 2;
    for (r = 0; r < NEQ; ++r) lam[r] = b[r];
    /* bound multipliers and the worst free tension / wrong-signed bound */
    wf = -1; wl = -1; worst_f = %(bound_tol)s; worst_l = %(bound_tol)s;
    for (i = 0; i < NT; ++i) {
      j = NQ + i;
      if (side[i] == 0) {
        lam_x[j] = 0.0;
        t = lbx[j] - x[j] > x[j] - ubx[j] ? lbx[j] - x[j] : x[j] - ubx[j];
        if (t > worst_f) { worst_f = t; wf = i; }
      } else {
        t = x[j] - pre;
        for (r = 0; r < NEQ; ++r) t += JAC(r, j) * lam[r];
        lam_x[j] = -t;
        t = side[i] < 0 ? lam_x[j] : -lam_x[j];  /* > 0: the bound pulls the wrong way */
        if (t > worst_l) { worst_l = t; wl = i; }
      }
    }
    if (wf < 0 && wl < 0) break;
    if (swap == %(max_swaps)d) return 3;
    if (wf >= 0 && wl >= 0) {
      side[wf] = x[NQ + wf] < lbx[NQ + wf] ? -1 : 1;
      side[wl] = 0;
    } else if (wf >= 0) {  /* a free tension leaves its range: it takes that bound, the least-held bound frees */
      side[wf] = x[NQ + wf] < lbx[NQ + wf] ? -1 : 1;
      wl = -1;
      for (i = 0; i < NT; ++i) {
        if (side[i] == 0 || i == wf) continue;
        t = side[i] < 0 ? lam_x[NQ + i] : -lam_x[NQ + i];
        if (wl < 0 || t > worst_l) { worst_l = t; wl = i; }
      }
      if (wl < 0) return 3;
      side[wl] = 0;
    } else {  /* a bound pulls the wrong way: it frees, the free tension nearest its bound takes it */
      side[wl] = 0;
      wf = -1;
      for (i = 0; i < NT; ++i) {
        if (side[i] != 0 || i == wl) continue;
        t = x[NQ + i] - lbx[NQ + i] < ubx[NQ + i] - x[NQ + i] ? x[NQ + i] - lbx[NQ + i] : ubx[NQ + i] - x[NQ + i];
        if (wf < 0 || t < worst_f) { worst_f = t; wf = i; }
      }
      if (wf < 0) return 3;
      side[wf] = x[NQ + wf] - lbx[NQ + wf] <= ubx[NQ + wf] - x[NQ + wf] ? -1 : 1;
    }
  }
  /* KKT measures at the returned point, as the SQP solve function defines them */
  stat = 0.0;
  for (j = 0; j < NX; ++j) {
    t = (j >= NQ ? x[j] - pre : 0.0) + lam_x[j];
    for (r = 0; r < NEQ; ++r) t += JAC(r, j) * lam[r];
    t = fabs(t);
    if (!(t <= stat)) stat = t;
  }
  viol = 0.0;
  for (j = 0; j < NX; ++j) {
    t = lbx[j] - x[j]; if (!(t <= viol)) viol = t;
    t = x[j] - ubx[j]; if (!(t <= viol)) viol = t;
  }
  for (r = 0; r < NG; ++r) {
    t = lbg[r] - g[r]; if (!(t <= viol)) viol = t;
    t = g[r] - ubg[r]; if (!(t <= viol)) viol = t;
  }
  if (!(stat <= %(stat_tol)s) || !(viol <= %(viol_tol)s)) return 4;
  if (res[0]) for (j = 0; j < NX; ++j) res[0][j] = x[j];
  if (res[1]) for (r = 0; r < NG; ++r) res[1][r] = g[r];
  if (res[2]) for (j = 0; j < NX; ++j) res[2][j] = lam_x[j];
  if (res[3]) for (r = 0; r < NG; ++r) res[3][r] = r < NEQ ? lam[r] : 0.0;
  if (res[4]) res[4][0] = stat;
  if (res[5]) res[5][0] = viol;
  return 0;
}
#undef JAC

/* Same calling convention, inputs and outputs as %(name)s: Newton first, the SQP when it declines.
   Returns 0 (Newton answered) or the reason code of the fallback, plus 256 if the SQP returned nonzero. */
CASADI_SYMBOL_EXPORT int %(name)s_fast(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  int reason = %(name)s_newton(arg, res);
  if (reason == 0) return 0;
  return reason | (%(name)s(arg, res, iw, w, mem) ? 256 : 0);
}
#undef NQ
#undef NT
#undef NK
#undef NX
#undef NG
#undef NP
#undef NEQ
#undef NLS
"""
