"""Compiled inverse statics of a model with shape coordinates: Newton's method on the equilibrium.

The SQP of :mod:`cauto_opt.analysis.ik.method` needs the Hessian of the Lagrangian, and through
the equilibrium rows that is a third derivative of the backbone's energy: for the vertebra chain
(32 coordinates at N = 8) its generated C code is too large to compile. This module solves the same
NLP (a bending target, objective min sum F^2 or a pretension) from its KKT conditions instead,
with only the statics residual, its Jacobian and the tendon-length Jacobian in the chain's joint
values: the forward statics' compiled library (:func:`cauto_opt.model.statics.compiled_joint_statics`,
:func:`~cauto_opt.model.statics.joint_statics_function`), called from a small C driver
(:data:`_CHAIN_IK_C`) that runs steps 2 to 4 without returning to Python:

1. **Active set.** With two bending rows and n tensions the equilibrium leaves ``n - 2`` degrees
   of freedom; at a minimiser of sum F^2 they are taken by tensions at a bound (one tendon of each
   antagonistic pair slack). The active set is guessed from the constant-curvature solution of the
   same target (the models agree to O(1/N^2) in the tensions' pattern) or from the multipliers of
   a warm start.
2. **Newton** on the square system ``residual(q, F) = 0``, ``(u_x, u_y) = target`` in the
   coordinates and the free tensions (the others at their bound), started from the
   constant-curvature pose with a uniform shape; each step is solved in the joint values
   ``theta = T q`` (the same iterates: T is invertible).
3. **Multipliers** from the transposed Newton matrix (stationarity in q and the free tensions),
   then those of the active tension bounds.
4. **Check**: every bound holds, the multipliers of the active bounds have the right sign, and the
   KKT measures (stationarity of the Lagrangian, largest violation) are computed from the same
   derivatives: this is a KKT point of the NLP, as an SQP solution is. Any failure (another
   active set, a length or bending limit binding, no convergence) hands the target to the SQP of
   the same NLP, so the answer never depends on the guess being right.

Outputs have the layout of :func:`cauto_opt.analysis.ik.method.solve_function`.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from cauto_opt.analysis.ik.method import Method, solve_function
from cauto_opt.analysis.ik.problem import TARGET_SIZE, Objective, TargetKind, layout
from cauto_opt.errors import CompileError
from cauto_opt.model.backbone import BackboneModel
from cauto_opt.model.bound import bind_model
from cauto_opt.model.c_linalg import DENSE_LINALG_C
from cauto_opt.model.compile_cache import compile_source
from cauto_opt.model.design import Design
from cauto_opt.model.statics import (
    LOAD_SIZE,
    compiled_joint_statics,
    has_chain_structure,
    joint_map_columns,
    joint_statics_function,
)
from cauto_opt.model.tolerances import STATIONARITY_TOL, VIOLATION_TOL

__all__ = ["NEWTON_MAX_ITER", "NEWTON_TOL", "StructuredIK", "supports"]

#: Newton iterations before the target is handed to the SQP.
NEWTON_MAX_ITER = 12
#: Largest stiffness-scaled equilibrium residual accepted [rad or m] (the SQP's tol_pr is 1e-12).
NEWTON_TOL = 1e-13
#: Distance to a tension bound [N] below which the reference solution's tension counts as at it.
_ACTIVE_TOL_N = 1e-7

#: Return values of the C driver (0: a KKT point; the others hand the target to the SQP).
REASONS = {
    0: "newton",
    1: "sqp: a residual is not finite",
    2: "sqp: a Newton matrix is singular",
    3: "sqp: Newton did not converge",
    4: "sqp: an active tension bound pulls the wrong way",
    5: "sqp: a tendon-length or bending limit binds",
    6: "sqp: no memory",
}

#: The C driver: Newton on the KKT conditions with the active set fixed, the multipliers and the
#: KKT measures, calling the joint-space statics of the forward statics' library through a
#: function pointer (so nothing of the chain is compiled twice; this file compiles in a second).
_CHAIN_IK_C = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>
#ifndef CASADI_SYMBOL_EXPORT
#define CASADI_SYMBOL_EXPORT
#endif

/* CasADi's calling convention of the chain's joint-space statics (casadi_int is long long). */
typedef int (*cik_eval)(const double **arg, double **res, long long *iw, double *w, int mem);

""" + DENSE_LINALG_C + r"""
/* Newton on the KKT conditions of the inverse statics with the active set fixed (see
   cauto_opt.analysis.ik.structured): unknowns the coordinates q (nq) and the k free tensions,
   rows the equilibrium r_q = T^T r_theta = 0 and the bending rows q[bend] = target, solved in the
   joint values theta = T q (the same iterates: T is invertible). Then the multipliers from the
   transposed system, those of the active tension bounds, and the KKT measures of the NLP.

   fn, sz_*: the joint-space statics (x = [q, tensions, load], params) -> (r_theta, J_theta
   column-major, G = d r_theta / d tensions (nq x n column-major), l (n)). xs: [q, f, load],
   updated in place. t_* and u_*: T and T^-T as compressed columns; sb: the bending rows of T^-1
   (k x nq row-major, q[bend] = sb theta); bend: index of the first bending coordinate in q
   (k consecutive). side: -1 / +1 at the lower / upper bound, 0 free (k of them). pre: the
   objective's pretension (gradient f - pre). Outputs x (nq + n), g (nq + k + n + 1), lam_x,
   lam_g, stat, viol. Returns 0 when a KKT point within viol_tol was found, else why not:
   1 not finite, 2 singular, 3 not converged, 4 an active bound pulls the wrong way, 5 a bound is
   violated, 6 no memory. */
CASADI_SYMBOL_EXPORT int chain_ik_newton(cik_eval fn, int sz_arg, int sz_res, int sz_iw, int sz_w,
    int nq, int n, int k, const double *par, double *xs,
    const int *t_ptr, const int *t_idx, const double *t_val, const int *u_ptr, const int *u_idx, const double *u_val,
    const double *sb, int bend, const double *scale, const double *target, const int *side, double pre,
    const double *lbx, const double *ubx, const double *lbg, const double *ubg, int max_iter, double tol, double viol_tol,
    double *x, double *g, double *lam_x, double *lam_g, double *stat, double *viol) {
  const int nm = nq + k, nx = nq + n, ng = nq + k + n + 1;
  int free_idx[8];
  int i, j, c, it, status = 0, converged = 0, nf = 0;
  double *mem, *r, *rq, *jac, *gm, *len, *mat, *rhs, *w, *dq, *grad;
  const double **arg;
  double **res;
  long long *iw;
  double *q = xs, *f = xs + nq;
  if (k > 8) return 6;
  for (i = 0; i < n; ++i) if (side[i] == 0) { if (nf == k) return 2; free_idx[nf++] = i; }
  if (nf != k) return 2;
  mem = (double *)malloc(sizeof(double) * ((size_t)4 * nq + (size_t)nq * nq + (size_t)nq * n + n + (size_t)nm * nm + nm + nx + sz_w + 1)
                         + sizeof(void *) * ((size_t)sz_arg + sz_res + 2) + sizeof(long long) * ((size_t)sz_iw + 1));
  if (!mem) return 6;
  r = mem; rq = r + nq; dq = rq + nq; grad = dq + nq; jac = grad + nx; gm = jac + (size_t)nq * nq; len = gm + (size_t)nq * n;
  mat = len + n; rhs = mat + (size_t)nm * nm; w = rhs + nm;
  arg = (const double **)(void *)(w + sz_w + 1);
  res = (double **)(void *)(arg + sz_arg + 1);
  iw = (long long *)(void *)(res + sz_res + 1);
  for (i = 0; i < sz_arg; ++i) arg[i] = 0;
  for (i = 0; i < sz_res; ++i) res[i] = 0;
  for (it = 0; it <= max_iter; ++it) {
    double norm = 0.0;
    arg[0] = xs; arg[1] = par; res[0] = r; res[1] = jac; res[2] = gm; res[3] = len;
    if (fn(arg, res, iw, w, 0)) { status = 1; goto done; }
    for (i = 0; i < nq; ++i) if (!isfinite(r[i])) { status = 1; goto done; }
    cl_vecmat(t_ptr, t_idx, t_val, r, rq, nq);
    for (j = 0; j < nq; ++j) { double v = fabs(rq[j]) / scale[j]; if (v > norm) norm = v; }
    if (norm <= tol) { converged = 1; break; }
    if (it == max_iter) break;
    /* [J_theta, G[:, free]; S, 0] [dtheta; df] = [-r_theta; target - q[bend]] */
    for (j = 0; j < nq; ++j) {
      memcpy(mat + (size_t)j * nm, jac + (size_t)j * nq, sizeof(double) * nq);
      for (c = 0; c < k; ++c) mat[(size_t)j * nm + nq + c] = sb[c * nq + j];
    }
    for (c = 0; c < k; ++c) {
      memcpy(mat + (size_t)(nq + c) * nm, gm + (size_t)free_idx[c] * nq, sizeof(double) * nq);
      for (i = 0; i < k; ++i) mat[(size_t)(nq + c) * nm + nq + i] = 0.0;
    }
    for (i = 0; i < nq; ++i) rhs[i] = -r[i];
    for (c = 0; c < k; ++c) rhs[nq + c] = target[c] - q[bend + c];
    if (cl_lu_solve(mat, rhs, nm)) { status = 2; goto done; }
    cl_vecmat(u_ptr, u_idx, u_val, rhs, dq, nq);
    for (j = 0; j < nq; ++j) q[j] += dq[j];
    for (c = 0; c < k; ++c) f[free_idx[c]] += rhs[nq + c];
  }
  if (!converged) { status = 3; goto done; }
  {
    /* multipliers: the transposed system [J_theta^T, S^T; G[:, free]^T, 0] [nu; lam_t] = [0; -grad_f[free]]
       (nu = T mu, mu = lam_eq / scale: the equilibrium rows of the NLP are r_q / scale) */
    double *nu = rhs, *mu = dq;
    for (j = 0; j < nq; ++j) {  /* column j of the transpose: row j of [J_theta, G[:, free]] */
      for (i = 0; i < nq; ++i) mat[(size_t)j * nm + i] = jac[(size_t)i * nq + j];
      for (c = 0; c < k; ++c) mat[(size_t)j * nm + nq + c] = gm[(size_t)free_idx[c] * nq + j];
    }
    for (c = 0; c < k; ++c) {  /* column nq + c: row c of [S, 0] */
      for (i = 0; i < nq; ++i) mat[(size_t)(nq + c) * nm + i] = sb[c * nq + i];
      for (i = 0; i < k; ++i) mat[(size_t)(nq + c) * nm + nq + i] = 0.0;
    }
    for (i = 0; i < nq; ++i) rhs[i] = 0.0;
    for (c = 0; c < k; ++c) rhs[nq + c] = -(f[free_idx[c]] - pre);
    if (cl_lu_solve(mat, rhs, nm)) { status = 2; goto done; }
    cl_vecmat(u_ptr, u_idx, u_val, nu, mu, nq);
    for (i = 0; i < nx; ++i) lam_x[i] = 0.0;
    for (i = 0; i < ng; ++i) lam_g[i] = 0.0;
    for (i = 0; i < nq; ++i) lam_g[i] = scale[i] * mu[i];
    for (c = 0; c < k; ++c) lam_g[nq + c] = nu[nq + c];
    for (i = 0; i < n; ++i) {  /* lam_f = -(grad_f + G^T nu), zero where free */
      double s = 0.0;
      for (j = 0; j < nq; ++j) s += gm[(size_t)i * nq + j] * nu[j];
      grad[nq + i] = (f[i] - pre) + s;  /* the tension part of the Lagrangian's gradient without lam_x */
      lam_x[nq + i] = side[i] == 0 ? 0.0 : -grad[nq + i];
      if ((side[i] < 0 && lam_x[nq + i] > 0.0) || (side[i] > 0 && lam_x[nq + i] < 0.0)) { status = 4; goto done; }
    }
    /* the coordinate part: J_q^T mu = T^T (J_theta^T nu), and the bending rows' multipliers */
    for (j = 0; j < nq; ++j) {
      double s = 0.0;
      for (i = 0; i < nq; ++i) s += jac[(size_t)j * nq + i] * nu[i];
      r[j] = s;
    }
    cl_vecmat(t_ptr, t_idx, t_val, r, grad, nq);
    for (c = 0; c < k; ++c) grad[bend + c] += nu[nq + c];
    *stat = 0.0;
    for (i = 0; i < nx; ++i) { double v = fabs(grad[i] + lam_x[i]); if (!(v <= *stat)) *stat = v; }
    /* the solution and the constraints */
    for (i = 0; i < nq; ++i) x[i] = q[i];
    for (i = 0; i < n; ++i) x[nq + i] = f[i];
    for (i = 0; i < nq; ++i) g[i] = rq[i] / scale[i];
    {
      double bb = 0.0;
      for (c = 0; c < k; ++c) { g[nq + c] = q[bend + c] - target[c]; bb += q[bend + c] * q[bend + c]; }
      for (i = 0; i < n; ++i) g[nq + k + i] = len[i];
      g[nq + k + n] = bb;
    }
    *viol = 0.0;
    for (i = 0; i < nx; ++i) { if (lbx[i] - x[i] > *viol) *viol = lbx[i] - x[i]; if (x[i] - ubx[i] > *viol) *viol = x[i] - ubx[i]; }
    for (i = 0; i < ng; ++i) { if (lbg[i] - g[i] > *viol) *viol = lbg[i] - g[i]; if (g[i] - ubg[i] > *viol) *viol = g[i] - ubg[i]; }
    if (!(*viol <= viol_tol)) status = 5;
  }
done:
  free(mem);
  return status;
}
"""


def supports(kind: TargetKind, objective: Objective, model: BackboneModel) -> bool:
    """Whether :class:`StructuredIK` handles this problem (bending targets, min sum F^2 or a
    pretension, a model with shape coordinates whose statics run in its joint values: the
    vertebra chain, :func:`~cauto_opt.model.statics.has_chain_structure`)."""
    has_shape = model.nq > model.layout.shape.start
    return (
        has_shape and has_chain_structure(model) and kind is TargetKind.BENDING
        and objective in (Objective.MIN_SUM_SQUARES, Objective.PRETENSION)
    )  # fmt: skip


class StructuredIK:
    """Newton on the KKT conditions with compiled statics (see the module docstring).

    Parameters
    ----------
    design : Design
        Its bounds.
    kind, objective, model
        As :func:`~cauto_opt.analysis.ik.method.solve_function` (see :func:`supports`).
    reference : IKSolver
        The compiled solver of the design's constant-curvature counterpart, same kind and
        objective: its solution gives the active set and the starting pose.

    Raises
    ------
    CompileError
        The statics library cannot be built.
    """

    def __init__(self, design: Design, kind: TargetKind, objective: Objective, model: BackboneModel, reference: Any) -> None:
        if not supports(kind, objective, model):
            raise ValueError(f"StructuredIK does not handle {kind.name} / {objective.name} for {model.spec}")
        self.design = design
        self.model = model
        self.objective = objective
        self.layout = lay = layout(kind, objective, model)
        try:
            chain = compiled_joint_statics(model)
            driver = compile_source(_CHAIN_IK_C, "chain_ik_newton")
        except CompileError as exc:  # an explicit request for compiled code: no silent fallback
            raise CompileError(f"Method.COMPILED: {exc.reason}; use Method.SQP instead", exc.command) from exc
        fn = joint_statics_function(model)
        self._driver = driver.symbol("chain_ik_newton")
        self._driver.restype = ctypes.c_int
        self._statics_library = chain.library  # keeps the library of the function pointer loaded
        self._eval_ptr = ctypes.cast(chain.library.symbol(fn.name()), ctypes.c_void_p)
        self._work = [ctypes.c_int(v) for v in (fn.sz_arg(), fn.sz_res(), fn.sz_iw(), fn.sz_w())]
        self._sqp = solve_function(kind, objective, model, Method.SQP)
        self._arc = reference
        self._violation_tol = VIOLATION_TOL
        self._stationarity_tol = STATIONARITY_TOL
        self._bend = model.layout.bending  # (a model's layout is rebuilt on each access)
        self._design_params = np.array(bind_model(design).params)
        self._design_scale = self._row_scale(self._design_params)
        nq, n = lay.nq, lay.n
        self._npar = npar = model.n_params
        self._sl_target = slice(npar + LOAD_SIZE, npar + LOAD_SIZE + TARGET_SIZE)
        self._sl_load = slice(npar, npar + LOAD_SIZE)
        self._arc_coordinates = model.layout.bending_coordinates
        self._arc_coordinate_slice, self._arc_tension_slice = reference.layout.coordinate_slice, reference.layout.tension_slice
        # the driver's arrays, allocated once: their addresses are bound into its argument list
        t_cols, u_cols = joint_map_columns(model)
        t_inv = np.linalg.inv(model.joint_matrix())
        self._consts = (*t_cols, *u_cols, np.ascontiguousarray(t_inv[self._bend, :]))  # q[bend] = T^-1[bend] theta
        self._xs = np.zeros(nq + n + LOAD_SIZE)  # [q, tensions, load]
        self._q, self._f, self._load = self._xs[:nq], self._xs[nq : nq + n], self._xs[nq + n :]
        self._par, self._scale, self._target = self._design_params.copy(), self._design_scale.copy(), np.zeros(2)
        self._par_list = self._par.tolist()  # the parameters the scale in self._scale belongs to
        self._side = np.zeros(n, dtype=np.intc)
        self._outs = (np.empty(lay.nx), np.empty(lay.ng), np.empty(lay.nx), np.empty(lay.ng), np.empty(1), np.empty(1))
        self._bounds: tuple[np.ndarray, ...] = ()
        self.fallbacks = 0
        self.last_reason = 0

    def _row_scale(self, params: np.ndarray) -> np.ndarray:
        return np.asarray(self.model.stiffness_scale([float(v) for v in params]), dtype=float)

    def set_bounds(self, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> None:
        """The NLP's bounds (:func:`~cauto_opt.analysis.ik.problem.bounds`)."""
        self._bounds = tuple(np.ascontiguousarray(b, dtype=float) for b in (lbx, ubx, lbg, ubg))
        lay = self.layout
        self._f_lists = (self._bounds[0][lay.tension_slice].tolist(), self._bounds[1][lay.tension_slice].tolist())
        vp = ctypes.c_void_p

        def ptr(a: np.ndarray) -> ctypes.c_void_p:
            return vp(a.ctypes.data)

        c_int = ctypes.c_int
        self._args_before = (
            self._eval_ptr, *self._work, c_int(lay.nq), c_int(lay.n), c_int(lay.target_rows), ptr(self._par), ptr(self._xs),
            *(ptr(a) for a in self._consts), c_int(self._bend.start), ptr(self._scale), ptr(self._target), ptr(self._side),
        )  # fmt: skip
        self._args_after = (
            *(ptr(b) for b in self._bounds), c_int(NEWTON_MAX_ITER), ctypes.c_double(NEWTON_TOL),
            ctypes.c_double(self._violation_tol), *(ptr(o) for o in self._outs),
        )  # fmt: skip

    # ------------------------------------------------------------------------------------------
    def _start(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray) -> bool:
        """Starting coordinates and tensions into the driver's input row, and the active-bound sign
        per tendon (-1 lower, +1 upper, 0 free) into its side array; False without a start.
        (Plain floats over the n tendons: each small numpy call costs more than this work.)"""
        lay = self.layout
        lo, hi = self._f_lists
        lam_f = lam_x0[lay.tension_slice].tolist()
        q = self._q
        if any(v != 0.0 for v in lam_f):  # a warm start: its pose, tensions and active set
            q[:] = x0[lay.coordinate_slice]
            f = x0[lay.tension_slice].tolist()
            side = [-1 if (lf < 0.0 and fi - a <= _ACTIVE_TOL_N) else 1 if (lf > 0.0 and b - fi <= _ACTIVE_TOL_N) else 0
                    for lf, fi, a, b in zip(lam_f, f, lo, hi, strict=True)]  # fmt: skip
        else:
            arc = self._arc  # its raw solve function: only the solution is needed here
            xa, _, _, _, stat, viol = arc._fn(arc.initial_guess(p), p, *arc.bounds, arc._zeros_x, arc._zeros_g)
            if not (float(stat[0]) <= self._stationarity_tol and float(viol[0]) <= self._violation_tol):
                return False
            q[:] = 0.0  # the uniform shape of the arc's bending coordinates
            q[self._arc_coordinates] = xa[self._arc_coordinate_slice]
            f = xa[self._arc_tension_slice].tolist()
            side = [-1 if fi - a <= _ACTIVE_TOL_N else 1 if b - fi <= _ACTIVE_TOL_N else 0 for fi, a, b in zip(f, lo, hi, strict=True)]
        self._f[:] = [a if sd < 0 else b if sd > 0 else fi for sd, fi, a, b in zip(side, f, lo, hi, strict=True)]
        self._side[:] = side
        q[self._bend] = p[self._sl_target][0:2]
        return True

    def solve_fixed_bounds(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> list[np.ndarray]:
        """Solve one target; outputs ``x, g, lam_x, lam_g, stationarity (1,), violation (1,)``."""
        out = self._newton(x0, p, lam_x0)
        if out is None:
            self.fallbacks += 1
            lbx, ubx, lbg, ubg = self._bounds
            return [np.asarray(v).ravel() for v in self._sqp(x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0)]
        return out

    def _newton(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray) -> list[np.ndarray] | None:
        if not self._start(x0, p, lam_x0):
            self.last_reason = 3
            return None
        if self._side.tolist().count(0) != self.layout.target_rows:  # not a square system: another active set (the SQP decides)
            self.last_reason = 2
            return None
        self._target[:] = p[self._sl_target][0:2]
        self._load[:] = p[self._sl_load]
        par = p[: self._npar]
        if par.tolist() != self._par_list:  # the NLP's row scaling at this parameter vector
            self._par[:] = par
            self._par_list = par.tolist()
            self._scale[:] = self._row_scale(par)
        pre = ctypes.c_double(float(p[-1]) if self.objective is Objective.PRETENSION else 0.0)
        status = self._driver(*self._args_before, pre, *self._args_after)
        self.last_reason = int(status)
        if status:
            return None
        return [o.copy() for o in self._outs]

    def batch(self, x0: np.ndarray, ps: np.ndarray, *_bounds_and_multipliers: np.ndarray) -> list[np.ndarray]:
        """Solve m targets (rows of ``x0`` and ``ps``; the bounds of :meth:`set_bounds`, cold starts)."""
        lay = self.layout
        zx, zg = np.zeros(lay.nx), np.zeros(lay.ng)
        rows = [self.solve_fixed_bounds(x0[i], ps[i], zx, zg) for i in range(ps.shape[0])]
        return [np.stack([r[j] for r in rows]) for j in range(6)]
