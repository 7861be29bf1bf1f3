"""What binds when a target is infeasible, and the nearest feasible solution (slow path, IPOPT).

Elastic problem
    Every inequality (tension, tendon length and bending-angle limits) gets a nonnegative slack
    measured in units of its range; equilibrium and target stay exact; the sum of slacks is
    minimised. Constraints whose slack is positive at the optimum are the ones that *must* be
    violated to reach the target: they are reported as binding. If even the elastic problem has no
    solution the target is outside the set reachable by any tensions: ``"reachable_set"``.
Nearest problem
    The original constraints, exact; the squared target residual is minimised (the original
    objective is added with a tiny weight so the tensions are unique).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cauto_opt.analysis.ik.method import IPOPT_OPTIONS
from cauto_opt.analysis.ik.problem import (
    BENDING_LIMIT_TOL_RAD,
    NlpLayout,
    Objective,
    TargetKind,
    constraint_names,
    ik_nlp,
)
from cauto_opt.model.backbone import BackboneModel
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.design import Design

__all__ = ["Diagnosis", "REACHABLE_SET", "diagnose", "nearest_feasible"]

#: Name reported when no tensions at all (even violating every limit) reach the target.
REACHABLE_SET = "reachable_set"
#: Scaled slack above which a constraint is reported as binding.
SLACK_TOL = 1e-7
#: Slacks within this fraction of the largest count as marginal binding constraints.
MARGINAL_FRACTION = 1e-2
#: Weight of the original objective (normalised by F_max^2) in the elastic and nearest problems.
TIE_BREAK_WEIGHT = 1e-9
_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class Diagnosis:
    """Outcome of the elastic problem.

    Attributes
    ----------
    feasible : bool
        All slacks are zero: the target is feasible.
    binding : tuple of str
        Names of the constraints that must be violated (empty when feasible).
    slacks : dict
        Name -> scaled slack of every inequality.
    """

    feasible: bool
    binding: tuple[str, ...]
    slacks: dict[str, float]

    def marginal(self) -> tuple[str, ...]:
        """Names of the largest slacks even below :data:`SLACK_TOL` (for targets on the boundary)."""
        top = max(self.slacks.values(), default=0.0)
        if top <= 0.0:
            return ()
        return tuple(k for k, v in self.slacks.items() if v >= MARGINAL_FRACTION * top)


def _names_in_order(n: int) -> tuple[str, ...]:
    groups = constraint_names(n)
    return tuple(name for key in ("tension_min", "tension_max", "tendon_length_min", "tendon_length_max", "bending_angle_max") for name in groups[key])


@functools.lru_cache(maxsize=16)
def _elastic_solver(kind: TargetKind, model: BackboneModel) -> tuple[ca.Function, NlpLayout]:
    nlp, lay = ik_nlp(kind, Objective.MIN_SUM_SQUARES, model)
    n = model.n_tendons
    x, p, g = nlp["x"], nlp["p"], nlp["g"]
    m = 4 * n + 1
    s = ca.SX.sym("s", m)
    scales = ca.SX.sym("scales", 3)  # tension range, tendon-length range, theta_max^2
    f_t = x[lay.tension_slice]
    lengths = g[lay.length_slice]
    bend = g[lay.bending_row]
    rows = [
        g[0 : lay.equality_rows],
        f_t + scales[0] * s[0:n],
        f_t - scales[0] * s[n : 2 * n],
        lengths + scales[1] * s[2 * n : 3 * n],
        lengths - scales[1] * s[3 * n : 4 * n],
        bend - scales[2] * s[4 * n],
    ]
    f = ca.sum1(s) + TIE_BREAK_WEIGHT * nlp["f"] / (scales[0] * scales[0])
    solver = ca.nlpsol(
        "ik_elastic", "ipopt", {"x": ca.vertcat(x, s), "p": ca.vertcat(p, scales), "f": f, "g": ca.vertcat(*rows)}, IPOPT_OPTIONS
    )
    return solver, lay


def diagnose(design: Design | BoundModel, kind: TargetKind, p: np.ndarray, x0: np.ndarray) -> Diagnosis:
    """Solve the elastic problem for NLP parameters ``p`` (see :func:`problem.parameter_vector`).

    Parameters
    ----------
    p : ndarray, shape (np,)
    x0 : ndarray, shape (>= nq + n,)
        Initial guess of ``[q, F]``.
    """
    bm = bind_model(design)
    design = bm.design
    n = design.n_tendons
    solver, lay = _elastic_solver(kind, bm.model)
    m = 4 * n + 1
    inf = np.inf
    eq = lay.equality_rows
    fmin, fmax = design.tension_min_N, design.tension_max_N
    lmin, lmax = design.tendon_length_min_m, design.tendon_length_max_m
    th2 = (design.bending_angle_max_rad + BENDING_LIMIT_TOL_RAD) ** 2  # the solve's own bound
    lbg = np.concatenate([np.zeros(eq), np.full(n, fmin), np.full(n, -inf), np.full(n, lmin), np.full(n, -inf), [-inf]])
    ubg = np.concatenate([np.zeros(eq), np.full(n, inf), np.full(n, fmax), np.full(n, inf), np.full(n, lmax), [th2]])
    nx = lay.nq + n
    lbx = np.concatenate([np.full(nx, -inf), np.zeros(m)])
    ubx = np.full(nx + m, inf)
    scales = np.array([fmax - fmin, lmax - lmin, th2])
    start = np.concatenate([x0[:nx], np.ones(m) * SLACK_TOL])
    sol = solver(x0=start, p=np.concatenate([p, scales]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    if solver.stats()["return_status"] not in _SUCCESS:
        return Diagnosis(feasible=False, binding=(REACHABLE_SET,), slacks={})  # no tensions reach it
    slack = np.asarray(sol["x"]).ravel()[nx:]
    names = _names_in_order(n)
    slacks = {name: float(v) for name, v in zip(names, slack, strict=True)}
    binding = tuple(k for k, v in slacks.items() if v > SLACK_TOL)
    return Diagnosis(feasible=not binding, binding=binding, slacks=slacks)


@functools.lru_cache(maxsize=16)
def _nearest_solver(kind: TargetKind, objective: Objective, model: BackboneModel) -> tuple[ca.Function, NlpLayout]:
    nlp, lay = ik_nlp(kind, objective, model)
    g = nlp["g"]
    keep = list(range(lay.nq)) + list(range(lay.equality_rows, lay.ng))
    f_scale = ca.SX.sym("f_scale")
    f = 0.5 * ca.sumsqr(nlp["target"]) + TIE_BREAK_WEIGHT * nlp["f"] / (f_scale * f_scale)
    solver = ca.nlpsol(
        "ik_nearest", "ipopt", {"x": nlp["x"], "p": ca.vertcat(nlp["p"], f_scale), "f": f, "g": g[keep]}, IPOPT_OPTIONS
    )
    return solver, lay


def nearest_feasible(
    design: Design | BoundModel,
    kind: TargetKind,
    objective: Objective,
    p: np.ndarray,
    x0: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> tuple[np.ndarray, bool]:
    """The admissible solution closest to the target.

    Returns
    -------
    x : ndarray, shape (nx,)
        Decision vector of the original NLP.
    ok : bool
        Whether IPOPT converged.
    """
    bm = bind_model(design)
    design = bm.design
    solver, lay = _nearest_solver(kind, objective, bm.model)
    lbx, ubx, lbg, ubg = bounds
    keep = list(range(lay.nq)) + list(range(lay.equality_rows, lay.ng))
    sol = solver(x0=x0, p=np.concatenate([p, [design.tension_max_N]]), lbx=lbx, ubx=ubx, lbg=lbg[keep], ubg=ubg[keep])
    return np.asarray(sol["x"]).ravel(), solver.stats()["return_status"] in _SUCCESS
