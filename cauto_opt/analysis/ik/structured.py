"""Compiled inverse statics of a model with shape coordinates: Newton's method on the equilibrium.

The SQP of :mod:`cauto_opt.analysis.ik.method` needs the Hessian of the Lagrangian, and through
the equilibrium rows that is a third derivative of the backbone's energy: for the vertebra chain
(32 coordinates at N = 8) its generated C code is too large to compile. This module solves the same
NLP (a bending target, objective min sum F^2 or a pretension) from its KKT conditions instead,
with only the statics residual, its Jacobian and the tendon-length Jacobian, compiled once
(:func:`cauto_opt.model.statics.compiled_statics`):

1. **Active set.** With two bending rows and n tensions the equilibrium leaves ``n - 2`` degrees
   of freedom; at a minimiser of sum F^2 they are taken by tensions at a bound (one tendon of each
   antagonistic pair slack). The active set is guessed from the constant-curvature solution of the
   same target (the models agree to O(1/N^2) in the tensions' pattern) or from the multipliers of
   a warm start.
2. **Newton** on the square system ``residual(q, F) = 0``, ``(u_x, u_y) = target`` in the
   coordinates and the free tensions (the others at their bound), started from the
   constant-curvature pose with a uniform shape.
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

import numpy as np

from cauto_opt.analysis.ik.method import Method, solve_function
from cauto_opt.analysis.ik.problem import TARGET_SIZE, Objective, TargetKind, layout
from cauto_opt.errors import CompileError
from cauto_opt.model.backbone import BackboneModel
from cauto_opt.model.bound import bind_model
from cauto_opt.model.design import Design
from cauto_opt.model.statics import LOAD_SIZE, compiled_statics
from cauto_opt.model.tolerances import STATIONARITY_TOL, VIOLATION_TOL

__all__ = ["NEWTON_MAX_ITER", "NEWTON_TOL", "StructuredIK", "supports"]

#: Newton iterations before the target is handed to the SQP.
NEWTON_MAX_ITER = 12
#: Largest stiffness-scaled equilibrium residual accepted [rad or m] (the SQP's tol_pr is 1e-12).
NEWTON_TOL = 1e-13
#: Distance to a tension bound [N] below which the reference solution's tension counts as at it.
_ACTIVE_TOL_N = 1e-7


def supports(kind: TargetKind, objective: Objective, model: BackboneModel) -> bool:
    """Whether :class:`StructuredIK` handles this problem (bending targets, min sum F^2 or a
    pretension, a model with shape coordinates)."""
    has_shape = model.nq > model.layout.shape.start
    return has_shape and kind is TargetKind.BENDING and objective in (Objective.MIN_SUM_SQUARES, Objective.PRETENSION)


class StructuredIK:
    """Newton on the KKT conditions with compiled statics (see the module docstring).

    Parameters
    ----------
    design : Design
        Its bounds; the constant-curvature counterpart gives the active set and starting pose.
    kind, objective, model
        As :func:`~cauto_opt.analysis.ik.method.solve_function` (see :func:`supports`).

    Raises
    ------
    CompileError
        The statics library cannot be built.
    """

    def __init__(self, design: Design, kind: TargetKind, objective: Objective, model: BackboneModel) -> None:
        if not supports(kind, objective, model):
            raise ValueError(f"StructuredIK does not handle {kind.name} / {objective.name} for {model.spec}")
        from cauto_opt.analysis.ik.solver import ik_solver  # the arc's solver: the reference below

        self.design = design
        self.model = model
        self.objective = objective
        self.layout = lay = layout(kind, objective, model)
        try:
            self._statics = compiled_statics(model)
        except CompileError as exc:  # an explicit request for compiled code: no silent fallback
            raise CompileError(f"Method.COMPILED: {exc.reason}; use Method.SQP instead", exc.command) from exc
        self._sqp = solve_function(kind, objective, model, Method.SQP)
        # the reference for the active set and the starting pose; compiled when a compiler works
        # (it does: the statics above were compiled)
        self._arc = ik_solver(design.replace(backbone_model="constant_curvature"), kind, objective, Method.COMPILED)
        self._violation_tol = VIOLATION_TOL
        self._stationarity_tol = STATIONARITY_TOL
        self._bend = model.layout.bending  # (a model's layout is rebuilt on each access)
        self._design_params = np.array(bind_model(design).params)
        self._design_scale = self._row_scale(self._design_params)
        nq, n = lay.nq, lay.n
        self._npar = model.n_params
        self._x = np.zeros((1, nq + n + LOAD_SIZE))
        self._out = (np.empty((1, nq)), np.empty((1, nq, nq)), np.empty((1, nq, n)), np.empty((1, n)))
        self._bounds: tuple[np.ndarray, ...] = ()
        self.fallbacks = 0

    def _row_scale(self, params: np.ndarray) -> np.ndarray:
        return np.asarray(self.model.stiffness_scale([float(v) for v in params]), dtype=float)

    def set_bounds(self, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> None:
        """The NLP's bounds (:func:`~cauto_opt.analysis.ik.problem.bounds`)."""
        self._bounds = (np.asarray(lbx, float), np.asarray(ubx, float), np.asarray(lbg, float), np.asarray(ubg, float))

    # ------------------------------------------------------------------------------------------
    def _evaluate(self, q: np.ndarray, f: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, ...]:
        nq, n = self.layout.nq, self.layout.n
        x = self._x
        x[0, :nq] = q
        x[0, nq : nq + n] = f
        x[0, nq + n :] = p[self._npar : self._npar + LOAD_SIZE]
        r, jac, j_l, lengths = self._out
        self._statics(x, p[: self._npar], r, jac, j_l, lengths)
        # column-major vec -> matrices: jac (nq, nq), J_l (n, nq)
        return r[0].copy(), jac[0].T.copy(), j_l[0].T.copy(), lengths[0].copy()

    def _start(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Starting coordinates, tensions and the active-bound sign per tendon (-1 lower, +1 upper, 0 free)."""
        lay = self.layout
        lbx, ubx = self._bounds[0][lay.tension_slice], self._bounds[1][lay.tension_slice]
        lam_f = lam_x0[lay.tension_slice]
        if np.any(lam_f != 0.0):  # a warm start: its pose, tensions and active set
            q = x0[lay.coordinate_slice].copy()
            f = x0[lay.tension_slice].copy()
            side = np.where((lam_f < 0.0) & (f - lbx <= _ACTIVE_TOL_N), -1, np.where((lam_f > 0.0) & (ubx - f <= _ACTIVE_TOL_N), 1, 0))
        else:
            arc = self._arc  # its raw solve function: only the solution is needed here
            xa, _, _, _, stat, viol = arc._fn(arc.initial_guess(p), p, *arc.bounds, arc._zeros_x, arc._zeros_g)
            if not (float(stat[0]) <= self._stationarity_tol and float(viol[0]) <= self._violation_tol):
                return None
            q = self.model.coordinates_from_bending_coordinates(xa[arc.layout.coordinate_slice])
            f = xa[arc.layout.tension_slice].copy()
            side = np.where(f - lbx <= _ACTIVE_TOL_N, -1, np.where(ubx - f <= _ACTIVE_TOL_N, 1, 0))
        f = np.where(side < 0, lbx, np.where(side > 0, ubx, f))
        tp = p[self._npar + LOAD_SIZE : self._npar + LOAD_SIZE + TARGET_SIZE]
        q[self._bend] = tp[0:2]
        return q, f, side

    def solve_fixed_bounds(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> list[np.ndarray]:
        """Solve one target; outputs ``x, g, lam_x, lam_g, stationarity (1,), violation (1,)``."""
        out = self._newton(x0, p, lam_x0)
        if out is None:
            self.fallbacks += 1
            lbx, ubx, lbg, ubg = self._bounds
            return [np.asarray(v).ravel() for v in self._sqp(x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0)]
        return out

    def _newton(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray) -> list[np.ndarray] | None:
        lay = self.layout
        nq, k = lay.nq, lay.target_rows
        start = self._start(x0, p, lam_x0)
        if start is None:
            return None
        q, f, side = start
        free = np.flatnonzero(side == 0)
        if free.size != k:  # not a square system: another active set (the SQP decides)
            return None
        bend = self._bend
        tp = p[self._npar + LOAD_SIZE : self._npar + LOAD_SIZE + TARGET_SIZE][0:2]
        # the NLP's row scaling at this parameter vector (the design's unless raw parameters say otherwise)
        par = p[: self._npar]
        scale = self._design_scale if np.array_equal(par, self._design_params) else self._row_scale(par)
        newton = np.zeros((nq + k, nq + k))
        newton[nq + np.arange(k), np.arange(bend.start, bend.stop)] = 1.0
        rhs = np.empty(nq + k)
        converged = False
        for _ in range(NEWTON_MAX_ITER + 1):
            r, jac, j_l, lengths = self._evaluate(q, f, p)
            if not np.all(np.isfinite(r)):
                return None
            if np.max(np.abs(r) / scale) <= NEWTON_TOL:
                converged = True
                break
            newton[:nq, :nq] = jac
            newton[:nq, nq:] = j_l.T[:, free]  # d residual / d F = J_l^T
            rhs[:nq] = -r
            rhs[nq:] = tp - q[bend]
            try:
                step = np.linalg.solve(newton, rhs)
            except np.linalg.LinAlgError:
                return None
            q += step[:nq]
            f[free] += step[nq:]
        if not converged:
            return None
        # multipliers of the NLP's constraints (equilibrium rows scaled by 1/scale): stationarity in
        # q and the free tensions is the transposed Newton system with scaled rows
        d_eq_q = jac / scale[:, None]
        d_eq_f = j_l.T / scale[:, None]
        grad_f = f - (p[-1] if self.objective is Objective.PRETENSION else 0.0)
        newton[:nq, :nq] = d_eq_q
        newton[:nq, nq:] = d_eq_f[:, free]
        rhs[:nq] = 0.0
        rhs[nq:] = -grad_f[free]
        try:
            lam = np.linalg.solve(newton.T, rhs)
        except np.linalg.LinAlgError:
            return None
        lam_eq, lam_t = lam[:nq], lam[nq:]
        lam_f = -(grad_f + d_eq_f.T @ lam_eq)
        lam_f[free] = 0.0
        if np.any(lam_f[side < 0] > 0.0) or np.any(lam_f[side > 0] < 0.0):
            return None  # an active bound pulls the wrong way: another active set
        x = np.concatenate([q, f])
        g = np.concatenate([r / scale, q[bend] - tp, lengths, [float(q[bend] @ q[bend])]])
        lam_x = np.zeros(lay.nx)
        lam_x[lay.tension_slice] = lam_f
        lam_g = np.zeros(lay.ng)
        lam_g[:nq] = lam_eq
        lam_g[nq : nq + k] = lam_t
        # KKT measures exactly as solve_function defines them (inactive rows carry no multiplier)
        grad = np.zeros(lay.nx)
        grad[lay.tension_slice] = grad_f
        grad[lay.coordinate_slice] += d_eq_q.T @ lam_eq
        grad[lay.tension_slice] += d_eq_f.T @ lam_eq
        grad[bend] += lam_t
        grad += lam_x
        lbx, ubx, lbg, ubg = self._bounds
        violation = max(0.0, float(np.max(np.maximum(lbx - x, x - ubx))), float(np.max(np.maximum(lbg - g, g - ubg))))
        if violation > self._violation_tol:  # a length or bending limit would bind: another active set
            return None
        return [x, g, lam_x, lam_g, np.array([float(np.max(np.abs(grad)))]), np.array([violation])]

    def batch(self, x0: np.ndarray, ps: np.ndarray, *_bounds_and_multipliers: np.ndarray) -> list[np.ndarray]:
        """Solve m targets (rows of ``x0`` and ``ps``; the bounds of :meth:`set_bounds`, cold starts)."""
        lay = self.layout
        zx, zg = np.zeros(lay.nx), np.zeros(lay.ng)
        rows = [self.solve_fixed_bounds(x0[i], ps[i], zx, zg) for i in range(ps.shape[0])]
        return [np.stack([r[j] for r in rows]) for j in range(6)]
