"""Benchmarks of the inverse statics: ours against what a user would write first.

All entries solve the same seeded bending targets under the design's carried mass (upright base),
objective min sum F^2. ``agree`` means the same tensions [N] and tendon lengths [m] within 1e-6 on
every target.

``ik_single_vs_fresh_ipopt``
    Ours: one :meth:`IKSolver.solve` per target with the default method (:attr:`Method.COMPILED`:
    Newton on the KKT conditions in C, the generated SQP its fallback; the in-process SQP when no
    C compiler exists), cold start each time; ``ours_us`` is the median per solve.
    Baseline: a fresh CasADi NLP + IPOPT built and solved per target.
``ik_single_vs_slsqp``
    Same ours; baseline: scipy SLSQP on the same NLP with the model's public numpy-facing functions
    and finite-difference derivatives.
``ik_batch_vs_ipopt``
    Ours: :meth:`IKSolver.solve_batch` (one C loop); baseline: a prebuilt IPOPT solver called per target.
``ik_compiled_vs_sqp``
    Per-solve cost of the methods themselves: ours :attr:`Method.COMPILED`, the default where a C
    compiler exists (Newton on the KKT conditions in C, :mod:`cauto_opt.analysis.ik.kkt_c`, the
    generated SQP its fallback; compiled once, outside the timing), baseline the in-process
    :attr:`Method.SQP` (CasADi sqpmethod + qrqp); both prebuilt, cold start per target, the whole
    :meth:`IKSolver.solve` timed. ``agree``: same solution within 1e-9; the label counts the
    targets the Newton path handed to the SQP.
``ik_sqp_vs_ipopt``
    Ours: the in-process :attr:`Method.SQP`; baseline: the prebuilt :attr:`Method.IPOPT` reference.
``ik_vertebrae_compiled_vs_sqp``
    The vertebra chain (N = 8): ours :attr:`Method.COMPILED` (Newton on the KKT conditions, the
    multipliers and the KKT measures in one C call on the forward statics' compiled joint-space
    function, started from the arc's compiled solution), baseline the default :attr:`Method.SQP`
    on the same model; the label counts the targets handed to the SQP and gives the arc's compiled
    solve of the same run (``ik_compiled_vs_sqp`` measures it against its SQP).
``ik_vertebrae_sqp_vs_ipopt``
    The vertebra chain: the default SQP against the IPOPT reference.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from cauto_opt.analysis.ik import BendingTarget, Method, Objective, TargetKind, ik_solver
from cauto_opt.analysis.ik.codegen import c_compiler
from cauto_opt.analysis.ik.method import IPOPT_OPTIONS
from cauto_opt.analysis.ik.problem import bounds, ik_nlp
from cauto_opt.bench import BenchResult, time_per_item
from cauto_opt.model.bound import bind_model
from cauto_opt.model.design import PRESETS, Design
from cauto_opt.model.kinematics import tendon_lengths_from_bending_coordinates
from cauto_opt.model.statics import Load, equilibrium_residual, stiffness_scale

__all__ = ["BENCHMARKS"]

_SEED = 20261212
_AGREE_TOL = 1e-6
_THETA_MAX_FRACTION = 0.8  # targets within 80 % of the bending limit
_N_QUICK, _N_FULL = 20, 200
_N_BATCH_QUICK, _N_BATCH_FULL = 200, 2000
_N_BASELINE_QUICK, _N_BASELINE_FULL = 5, 20
_SAME_SOLUTION_TOL = 1e-9  # two runs of the same SQP algorithm
_SLSQP_FTOL = 1e-14
_SLSQP_MAXITER = 200


def _design() -> Design:
    return PRESETS["larmbot"]


def _targets(design: Design, count: int) -> list[BendingTarget]:
    rng = np.random.default_rng(_SEED)
    th = rng.uniform(0.0, _THETA_MAX_FRACTION * design.bending_angle_max_rad, count)
    ph = rng.uniform(0.0, 2.0 * math.pi, count)
    return [BendingTarget(float(a), float(b)) for a, b in zip(th, ph, strict=True)]


def _fast_method() -> Method:
    return Method.COMPILED if c_compiler() is not None else Method.SQP


def _median_per_call(fn: Callable[[Any], Any], items: list[Any]) -> tuple[float, list[Any]]:
    times, outs = [], []
    for it in items:
        t0 = time.perf_counter()
        outs.append(fn(it))
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6, outs


def _agree(ours: list[tuple[np.ndarray, np.ndarray]], base: list[tuple[np.ndarray, np.ndarray]]) -> bool:
    return all(
        np.max(np.abs(a[0] - b[0])) <= _AGREE_TOL and np.max(np.abs(a[1] - b[1])) <= _AGREE_TOL
        for a, b in zip(ours, base, strict=True)
    )


def _ours_single(quick: bool) -> tuple[float, list[BendingTarget], Load, list[tuple[np.ndarray, np.ndarray]]]:
    design = _design()
    load = Load.from_design(design)
    targets = _targets(design, _N_QUICK if quick else _N_FULL)
    solver = ik_solver(design, TargetKind.BENDING, Objective.MIN_SUM_SQUARES, _fast_method())
    solver.solve(targets[0], load)  # build/load once, outside the timing
    us, res = _median_per_call(lambda t: solver.solve(t, load), targets)
    return us, targets, load, [(r.tensions_N, r.tendon_lengths_m) for r in res]


def _fresh_ipopt(design: Design, target: BendingTarget, load: Load) -> tuple[np.ndarray, np.ndarray]:
    """What a user writes first: build the NLP and an IPOPT solver for this target, solve."""
    nlp, lay = ik_nlp(TargetKind.BENDING, Objective.MIN_SUM_SQUARES, bind_model(design).model)
    solver = ca.nlpsol("fresh", "ipopt", {k: nlp[k] for k in ("x", "p", "f", "g")}, IPOPT_OPTIONS)
    lbx, ubx, lbg, ubg = bounds(design, lay)
    sv = ik_solver(design)
    p = sv.parameters(target, load)
    sol = solver(x0=sv.initial_guess(p), p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    x, g = np.asarray(sol["x"]).ravel(), np.asarray(sol["g"]).ravel()
    return x[lay.tension_slice], g[lay.length_slice]


def _slsqp(design: Design, target: BendingTarget, load: Load) -> tuple[np.ndarray, np.ndarray]:
    """scipy SLSQP on the same problem with the model's functions and finite differences."""
    n = design.n_tendons
    scale = stiffness_scale(design)
    tv = target.vector(design, load)
    lmin, lmax = design.tendon_length_min_m, design.tendon_length_max_m

    def eq(x: np.ndarray) -> np.ndarray:
        return np.concatenate([equilibrium_residual(design, x[:4], x[4:], load) / scale, x[:2] - tv[:2]])

    def ineq(x: np.ndarray) -> np.ndarray:
        lengths = tendon_lengths_from_bending_coordinates(design, x[:4])
        return np.concatenate([lengths - lmin, lmax - lengths, [design.bending_angle_max_rad**2 - x[0] ** 2 - x[1] ** 2]])

    x0 = np.concatenate([tv[:2], [0.0, 0.0], np.full(n, design.tension_min_N)])
    bnds = [(None, None)] * 4 + [(design.tension_min_N, design.tension_max_N)] * n
    res = minimize(
        lambda x: 0.5 * float(np.dot(x[4:], x[4:])), x0, jac=lambda x: np.concatenate([np.zeros(4), x[4:]]),
        method="SLSQP", bounds=bnds, constraints=[{"type": "eq", "fun": eq}, {"type": "ineq", "fun": ineq}],
        options={"ftol": _SLSQP_FTOL, "maxiter": _SLSQP_MAXITER},
    )  # fmt: skip
    return res.x[4:], tendon_lengths_from_bending_coordinates(design, res.x[:4])


def _vs_baseline(quick: bool, baseline: Callable[[Design, BendingTarget, Load], Any], label: str) -> BenchResult:
    ours_us, targets, load, ours = _ours_single(quick)
    design = _design()
    k = _N_BASELINE_QUICK if quick else _N_BASELINE_FULL
    base_us, base = _median_per_call(lambda t: baseline(design, t, load), targets[:k])
    return BenchResult(ours_us=ours_us, baseline_us=base_us, agree=_agree(ours[:k], base), n=len(targets), baseline=label)


def bench_single_vs_fresh_ipopt(quick: bool) -> BenchResult:
    return _vs_baseline(
        quick, _fresh_ipopt,
        f"fresh CasADi NLP + IPOPT per target (median per target); ours: Method.{_fast_method().name} (the default), cold start; "
        f"agree: tensions and lengths within {_AGREE_TOL:g}",
    )  # fmt: skip


def bench_single_vs_slsqp(quick: bool) -> BenchResult:
    return _vs_baseline(
        quick, _slsqp,
        f"scipy SLSQP with finite differences on the model (median per target); ours: Method.{_fast_method().name} (the default); "
        f"agree: tensions and lengths within {_AGREE_TOL:g}",
    )  # fmt: skip


def bench_batch_vs_ipopt(quick: bool) -> BenchResult:
    design = _design()
    load = Load.from_design(design)
    targets = _targets(design, _N_BATCH_QUICK if quick else _N_BATCH_FULL)
    solver = ik_solver(design, TargetKind.BENDING, Objective.MIN_SUM_SQUARES, _fast_method())
    solver.solve_batch(targets[:2], load)
    holder: dict[str, Any] = {}

    def run() -> None:
        holder["r"] = solver.solve_batch(targets, load)

    ours_us = time_per_item(run, len(targets), repeat=3)
    ref = ik_solver(design, method=Method.IPOPT)
    k = _N_BASELINE_QUICK * 4 if quick else _N_BASELINE_FULL * 5
    ref.solve(targets[0], load)
    base_us, base = _median_per_call(lambda t: ref.solve(t, load), targets[:k])
    r = holder["r"]
    ours = [(r.tensions_N[i], r.tendon_lengths_m[i]) for i in range(k)]
    agree = _agree(ours, [(b.tensions_N, b.tendon_lengths_m) for b in base]) and bool(np.all(r.ok))
    return BenchResult(
        ours_us=ours_us, baseline_us=base_us, agree=agree, n=len(targets),
        baseline=f"prebuilt IPOPT per target (median); ours: solve_batch ({_fast_method().value}), time per target",
    )  # fmt: skip


def _per_solve(method: Method, targets: list[BendingTarget], load: Load, design: Design | None = None) -> tuple[float, list[Any]]:
    solver = ik_solver(design or _design(), TargetKind.BENDING, Objective.MIN_SUM_SQUARES, method)
    solver.solve(targets[0], load)  # build (and for COMPILED compile or load) once, outside the timing
    us, res = _median_per_call(lambda t: solver.solve(t, load), targets)
    return us, res


def _methods(quick: bool, ours: Method, base: Method, tol: float, label: str) -> BenchResult:
    design = _design()
    load = Load.from_design(design)
    targets = _targets(design, _N_QUICK if quick else _N_FULL)
    ours_us, a = _per_solve(ours, targets, load)
    base_us, b = _per_solve(base, targets, load)
    agree = all(
        x.ok and y.ok and x.method is ours and y.method is base
        and np.max(np.abs(x.tensions_N - y.tensions_N)) <= tol
        and np.max(np.abs(x.tendon_lengths_m - y.tendon_lengths_m)) <= tol
        for x, y in zip(a, b, strict=True)
    )  # fmt: skip
    return BenchResult(ours_us=ours_us, baseline_us=base_us, agree=agree, n=len(targets), baseline=label)


def bench_compiled_vs_sqp(quick: bool) -> BenchResult:
    ours = _fast_method()
    result = _methods(quick, ours, Method.SQP, _SAME_SOLUTION_TOL, "")
    solver = ik_solver(_design(), TargetKind.BENDING, Objective.MIN_SUM_SQUARES, ours)
    compiled = solver._compiled
    if getattr(compiled, "newton", False):  # which targets the Newton path handed to the SQP (untimed re-run)
        design = _design()
        load = Load.from_design(design)
        handed = 0
        for t in _targets(design, result.n):
            solver.solve(t, load)
            handed += compiled.last_reason != 0
        how = f"Newton on the KKT conditions in C, {handed} of {result.n} handed to the generated SQP; compiled once outside the timing"
    else:
        how = "no C compiler found" if ours is Method.SQP else "generated SQP in C"
    label = (f"in-process Method.SQP per solve (median, cold start); ours: Method.{ours.name}, the default ({how}); "
             f"agree: tensions and lengths within {_SAME_SOLUTION_TOL:g}, no fallback to the slow path")  # fmt: skip
    return dataclasses.replace(result, baseline=label)


def bench_sqp_vs_ipopt(quick: bool) -> BenchResult:
    return _methods(
        quick, Method.SQP, Method.IPOPT, _AGREE_TOL,
        f"prebuilt Method.IPOPT reference per solve (median); ours: in-process Method.SQP; "
        f"agree: tensions and lengths within {_AGREE_TOL:g}, no fallback",
    )  # fmt: skip


def bench_vertebrae_sqp_vs_ipopt(quick: bool) -> BenchResult:
    """The vertebra chain (N = 8, 32 coordinates): default SQP against the prebuilt IPOPT reference."""
    design = _design().replace(backbone_model="vertebrae", vertebra_count=8)
    load = Load.from_design(design)
    targets = _targets(design, 5 if quick else 20)
    ours_us, a = _per_solve(Method.SQP, targets, load, design)
    base_us, b = _per_solve(Method.IPOPT, targets, load, design)
    agree = all(
        x.ok and y.ok and np.max(np.abs(x.tensions_N - y.tensions_N)) <= _AGREE_TOL
        and np.max(np.abs(x.tendon_lengths_m - y.tendon_lengths_m)) <= _AGREE_TOL
        for x, y in zip(a, b, strict=True)
    )  # fmt: skip
    label = (f"vertebrae:8 prebuilt Method.IPOPT per solve (median); ours: Method.SQP on the same model (ik_sqp_vs_ipopt "
             f"is the constant-curvature figure of the same run); agree: tensions and lengths within {_AGREE_TOL:g}")  # fmt: skip
    return BenchResult(ours_us=ours_us, baseline_us=base_us, agree=agree, n=len(targets), baseline=label)


def bench_vertebrae_compiled_vs_sqp(quick: bool) -> BenchResult:
    """The vertebra chain (N = 8): Method.COMPILED (Newton on the KKT conditions with compiled
    statics, the SQP as fallback) against the default in-process SQP, cold start per target."""
    design = _design().replace(backbone_model="vertebrae", vertebra_count=8)
    load = Load.from_design(design)
    targets = _targets(design, _N_QUICK if quick else _N_FULL)
    ours = _fast_method()
    solver = ik_solver(design, TargetKind.BENDING, Objective.MIN_SUM_SQUARES, ours)
    solver.solve(targets[0], load)  # compile or load the statics once, outside the timing
    before = getattr(solver._compiled, "fallbacks", 0)
    ours_us, a = _median_per_call(lambda t: solver.solve(t, load), targets)
    fallbacks = getattr(solver._compiled, "fallbacks", 0) - before
    k = _N_BASELINE_QUICK if quick else _N_BASELINE_FULL
    base_us, b = _per_solve(Method.SQP, targets[:k], load, design)
    agree = all(
        x.ok and y.ok and np.max(np.abs(x.tensions_N - y.tensions_N)) <= _AGREE_TOL
        and np.max(np.abs(x.tendon_lengths_m - y.tendon_lengths_m)) <= _AGREE_TOL
        for x, y in zip(a[:k], b, strict=True)
    )  # fmt: skip
    arc_us, _ = _per_solve(ours, targets, load)  # the arc's compiled solve, same targets, same run
    label = (f"vertebrae:8 default Method.SQP per solve (median over {k}, cold start); ours: Method.{ours.name} "
             f"(Newton on the KKT conditions in one C call on the compiled joint-space statics), median over "
             f"{len(targets)} targets, {fallbacks} handed to the SQP (the arc's Method.{ours.name}: {arc_us:.0f} us per "
             f"solve in this run); agree: tensions and lengths within {_AGREE_TOL:g}")  # fmt: skip
    return BenchResult(ours_us=ours_us, baseline_us=base_us, agree=agree, n=len(targets), baseline=label)


BENCHMARKS = {
    "ik_vertebrae_compiled_vs_sqp": bench_vertebrae_compiled_vs_sqp,
    "ik_vertebrae_sqp_vs_ipopt": bench_vertebrae_sqp_vs_ipopt,
    "ik_single_vs_fresh_ipopt": bench_single_vs_fresh_ipopt,
    "ik_single_vs_slsqp": bench_single_vs_slsqp,
    "ik_batch_vs_ipopt": bench_batch_vs_ipopt,
    "ik_compiled_vs_sqp": bench_compiled_vs_sqp,
    "ik_sqp_vs_ipopt": bench_sqp_vs_ipopt,
}
