"""Benchmarks of wrench feasibility: a full tension-feasibility map vs the per-pose cvxpy loop.

Baseline (what a user writes first): for every pose, build a new cvxpy problem -- the
tension-margin LP (one tension vector per vertex of the required wrench set, maximise the common
margin t on the tension and the tendon-length limits) -- and solve it with Clarabel; the verdict is
``t >= 0``. The baseline is given the structure matrices and length rows of our own analysis, so it
is timed for the optimisation only (conservative). Margins are compared where ours are exact
(``tension_margin_exact``); where ours is a certified lower bound it must not exceed the baseline's.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cvxpy as cp
import numpy as np

from cauto_opt.analysis.wrench import (
    FeasibilityMethod,
    FeasibilitySettings,
    LoadCase,
    VertexModel,
    WrenchFeasibilityBatch,
    wrench_feasibility_batch,
)
from cauto_opt.analysis.wrench.maps import DEFAULT_PHI_STEP_RAD, DEFAULT_THETA_STEP_RAD
from cauto_opt.analysis.wrench.solver import solve_tension_margin
from cauto_opt.bench import BenchResult, time_per_item
from cauto_opt.model.design import PRESETS, Design

__all__ = ["BENCHMARKS", "per_pose_cvxpy_margin"]

_SEED = 11
#: These two entries time the linearised approximation (the old default), whose LP the baseline
#: rebuilds from our structure; the exact default is not yet benchmarked side by side (issue 14).
_APPROX = FeasibilitySettings(vertex_model=VertexModel.LINEARISED)
#: A heavy load case whose map mixes feasible and infeasible poses: 5 kg plus a box of wrenches.
_PAYLOAD_KG = 5.0
_BOX = (2.0, 2.0, 2.0, 0.2, 0.2, 0.1)
_BOX_SMALL = (0.0, 0.0, 0.0, 0.2, 0.2, 0.0)
_LOOP_N, _LOOP_N_QUICK = 120, 30
_BATCH_N, _BATCH_N_QUICK = 1024, 256
_MARGIN_TOL_N = 1e-5  # agreement of tension margins [N]
_AMBIGUOUS_N = 1e-7  # verdicts closer than this to the boundary are not compared


def per_pose_cvxpy_margin(
    a: np.ndarray, m: np.ndarray, f_min: float, f_max: float, rows: np.ndarray, low: np.ndarray, high: np.ndarray
) -> float:
    """Tension margin at one pose by a freshly built cvxpy LP (the baseline).

    Parameters
    ----------
    a : ndarray, shape (2, n)
        Structure matrix [N m / N].
    m : ndarray, shape (2, v)
        Required bending forces, one column per vertex of the required set [N m].
    f_min, f_max : float
        Tension limits [N].
    rows : ndarray, shape (n, n)
        Tendon-length rows (:class:`~cauto_opt.analysis.wrench.solver.LengthRows`) [1].
    low, high : ndarray, shape (n,)
        Their limits [N].
    """
    n, v = a.shape[1], m.shape[1]
    f = cp.Variable((n, v))
    t = cp.Variable()
    lengths = rows @ f
    cons = [a @ f == m, f >= f_min + t, f <= f_max - t, lengths >= low[:, None] + t, lengths <= high[:, None] - t]
    prob = cp.Problem(cp.Maximize(t), cons)
    prob.solve(solver=cp.CLARABEL)
    return float(t.value)


def _grid_poses(design: Design) -> tuple[np.ndarray, np.ndarray]:
    # The grid of wrench_feasibility_map for this design: theta step 0.5 deg, phi step 2 deg.
    theta = np.linspace(0.0, design.bending_angle_max_rad, math.ceil(design.bending_angle_max_rad / DEFAULT_THETA_STEP_RAD) + 1)
    n_phi = math.ceil(2 * math.pi / DEFAULT_PHI_STEP_RAD)
    phi = np.arange(n_phi) * (2 * math.pi / n_phi)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    return tt.ravel(), pp.ravel()


def _baseline(r: WrenchFeasibilityBatch, idx: np.ndarray) -> Callable[[], np.ndarray]:
    s, lr = r.structure, r.length_rows
    lo, hi = r.tension_limits_N

    def loop() -> np.ndarray:
        return np.array([
            per_pose_cvxpy_margin(s.structure_matrix[k], s.required_nominal[k][:, None] + r.deviations[k], lo, hi,
                                  lr.rows[k], lr.low[k], lr.high[k])
            for k in idx
        ])  # fmt: skip

    return loop


def _stratified(feasible: np.ndarray, n: int) -> np.ndarray:
    """Seeded sample of n poses, half of them (or all there are) infeasible, so both verdicts are compared."""
    rng = np.random.default_rng(_SEED)
    bad, good = np.flatnonzero(~feasible), np.flatnonzero(feasible)
    n_bad = min(bad.size, n // 2)
    return np.concatenate([rng.choice(bad, n_bad, replace=False), rng.choice(good, n - n_bad, replace=False)])


def _agree(t_ours: np.ndarray, t_base: np.ndarray, exact: np.ndarray | None = None) -> bool:
    """Same verdicts away from ties; equal margins where ours are exact, ours <= baseline where a lower bound."""
    exact = np.ones(t_ours.shape, dtype=bool) if exact is None else exact
    clear = np.abs(t_base) > _AMBIGUOUS_N
    same_verdict = np.array_equal((t_ours >= 0)[clear], (t_base >= 0)[clear])
    equal = np.allclose(t_ours[exact], t_base[exact], atol=_MARGIN_TOL_N)
    feasible_bound = ~exact & (t_ours >= 0)
    bound = np.all(t_ours[feasible_bound] <= t_base[feasible_bound] + _MARGIN_TOL_N)
    return bool(same_verdict and equal and bound)


def bench_feas_map(quick: bool) -> BenchResult:
    """Full map (31 x 180 = 5,580 poses, 5 kg + 6-D wrench box): closed-form certificate + batched Clarabel."""
    design = PRESETS["larmbot"]
    load = LoadCase(payload_kg=_PAYLOAD_KG, wrench_box=_BOX)
    th, ph = _grid_poses(design)
    ours = time_per_item(lambda: wrench_feasibility_batch(design, th, ph, load, _APPROX), th.size, repeat=3 if quick else 5)
    r = wrench_feasibility_batch(design, th, ph, load, _APPROX)
    idx = _stratified(r.feasible, _LOOP_N_QUICK if quick else _LOOP_N)
    loop = _baseline(r, idx)
    base = time_per_item(loop, idx.size, repeat=1)
    agree = _agree(r.tension_margin_N[idx], loop(), r.tension_margin_exact[idx])
    return BenchResult(
        ours, base, agree, int(th.size),
        f"new cvxpy LP per pose (64 wrench vertices) solved by Clarabel, {idx.size} sampled poses "
        f"({int(np.sum(~r.feasible[idx]))} infeasible, {int(np.sum(r.stroke_limited[idx]))} by the stroke), verdicts + "
        f"exact tension margins within {_MARGIN_TOL_N} N; ours: APPROXIMATE (linearised) full map incl. equilibrium (dl, dphi), "
        f"stroke limits and tensions",
    )  # fmt: skip


def bench_feas_dpp_batched(quick: bool) -> BenchResult:
    """The Clarabel method alone: one DPP LP compiled once, many poses per solve, vs the per-pose loop."""
    design = PRESETS["larmbot"]
    load = LoadCase(payload_kg=_PAYLOAD_KG, wrench_box=_BOX_SMALL)
    rng = np.random.default_rng(_SEED)
    k = _BATCH_N_QUICK if quick else _BATCH_N
    th = design.bending_angle_max_rad * np.sqrt(rng.uniform(0.0, 1.0, k))
    ph = rng.uniform(0.0, 2 * np.pi, k)
    settings = FeasibilitySettings(method=FeasibilityMethod.CLARABEL, vertex_model=VertexModel.LINEARISED)
    ref = wrench_feasibility_batch(design, th, ph, load, _APPROX)  # structure for both
    s = ref.structure
    lo, hi = ref.tension_limits_N
    rows = ref.length_rows
    solve_tension_margin(s.structure_matrix, s.required_nominal, ref.deviations, lo, hi, rows)  # compile once
    ours = time_per_item(lambda: solve_tension_margin(s.structure_matrix, s.required_nominal, ref.deviations, lo, hi, rows), k, repeat=3)
    t_ours = wrench_feasibility_batch(design, th, ph, load, settings).tension_margin_N
    idx = np.arange(_LOOP_N_QUICK if quick else _LOOP_N)
    loop = _baseline(ref, idx)
    base = time_per_item(loop, idx.size, repeat=1)
    agree = _agree(t_ours[idx], loop()) and _agree(ref.tension_margin_N, t_ours, ref.tension_margin_exact)
    return BenchResult(
        ours, base, agree, k,
        "same LP (tension + stroke limits) built anew per pose (cvxpy + Clarabel); ours: DPP problem compiled once, "
        "batches of poses per solve (also checked against the closed-form margins)",
    )  # fmt: skip


BENCHMARKS = {"feas_map": bench_feas_map, "feas_dpp_batched": bench_feas_dpp_batched}
