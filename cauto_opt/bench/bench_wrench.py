"""Benchmarks of wrench feasibility: the exact tension-feasibility map and the conic path vs per-pose cvxpy loops.

``feas_map_exact`` (the default, exact analysis): every vertex of the required wrench set at its own
equilibrium with its own optimal tensions. Baseline (what a user writes first, the same exact check):
for every pose and every vertex, the equilibrium by a fixed point -- the model's passive
equilibrium and linearised structure (:mod:`cauto_opt.analysis.wrench.structure`, one pose at a
time) and a new cvxpy QP for the minimum-norm tensions, repeated until the tensions settle -- then
a new cvxpy LP for that vertex's tension margin (tension and tendon-length limits); the pose's
margin is the smallest over its vertices, the verdict ``t >= 0``.

``feas_conic_direct``: the conic path alone (``FeasibilityMethod.CLARABEL``), Clarabel called
directly with the LP's structure built once and only its data updated, many poses per solve, vs a
cvxpy LP built anew per pose, on the same problems (the exact vertices' LPs).

``feas_map`` and ``feas_dpp_batched`` time the linearised approximation (labelled) and the cvxpy
DPP form of the LP, for comparison with earlier runs.

Margins are compared where ours are exact (``tension_margin_exact``); where ours is a certified
lower bound it must not exceed the baseline's.
"""

from __future__ import annotations

import math
import time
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
from cauto_opt.analysis.wrench.solver import LengthRows, solve_tension_margin, solve_tension_margin_cvxpy
from cauto_opt.analysis.wrench.structure import axial_torsional_equilibrium, pose_structure
from cauto_opt.bench import BenchResult, time_per_item
from cauto_opt.model.design import PRESETS, Design

__all__ = ["BENCHMARKS", "per_pose_cvxpy_exact_margin", "per_pose_cvxpy_margin"]

_SEED = 11
#: These two entries time the linearised approximation (the old default), whose LP the baseline
#: rebuilds from our structure; the exact default is not yet benchmarked side by side.
_APPROX = FeasibilitySettings(vertex_model=VertexModel.LINEARISED)
#: A heavy load case whose map mixes feasible and infeasible poses: 5 kg plus a box of wrenches.
_PAYLOAD_KG = 5.0
_BOX = (2.0, 2.0, 2.0, 0.2, 0.2, 0.1)
_BOX_SMALL = (0.0, 0.0, 0.0, 0.2, 0.2, 0.0)
_LOOP_N, _LOOP_N_QUICK = 120, 30
_EXACT_LOOP_N, _EXACT_LOOP_N_QUICK = 4, 2  # poses of the exact per-pose cvxpy loop (64 vertices each)
_CONIC_LOOP_N, _CONIC_LOOP_N_QUICK = 12, 4  # poses of the per-pose cvxpy LP (64 vertex blocks each)
_CONIC_N, _CONIC_N_QUICK = 256, 64  # poses of ours on the conic path
#: The baseline's fixed point: tensions settled to the QP solver's accuracy [N], at most this many passes.
_BASE_TOL_N, _BASE_MAX_ITER = 1e-6, 25
_BATCH_N, _BATCH_N_QUICK = 1024, 256
_MARGIN_TOL_N = 1e-5  # agreement of tension margins [N]
_CHAIN_CHECK_N, _CHAIN_CHECK_N_QUICK = 12, 4  # chain poses compared with the numpy path
_CHAIN_MARGIN_TOL_N = 1e-9  # the compiled loop and the numpy path: the same algorithm, round-off apart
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
    solve_tension_margin_cvxpy(s.structure_matrix, s.required_nominal, ref.deviations, lo, hi, rows)  # compile once
    ours = time_per_item(lambda: solve_tension_margin_cvxpy(s.structure_matrix, s.required_nominal, ref.deviations, lo, hi, rows), k, repeat=3)
    t_ours = wrench_feasibility_batch(design, th, ph, load, settings).tension_margin_N
    idx = np.arange(_LOOP_N_QUICK if quick else _LOOP_N)
    loop = _baseline(ref, idx)
    base = time_per_item(loop, idx.size, repeat=1)
    agree = _agree(t_ours[idx], loop()) and _agree(ref.tension_margin_N, t_ours, ref.tension_margin_exact)
    return BenchResult(
        ours, base, agree, k,
        "same LP (tension + stroke limits) built anew per pose (cvxpy + Clarabel); ours: the cvxpy DPP form of the conic path "
        "(compiled once, batches of poses per solve) on the APPROXIMATE (linearised) problems (also checked against the closed-form margins)",
    )  # fmt: skip


def _cvxpy_min_norm_tensions(a: np.ndarray, m: np.ndarray, lo: float, hi: float, rows: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray | None:
    n = a.shape[1]
    f = cp.Variable(n)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(f)), [a @ f == m, f >= lo, f <= hi, rows @ f >= low, rows @ f <= high])
    prob.solve(solver=cp.CLARABEL)
    return None if f.value is None else np.clip(np.asarray(f.value), lo, hi)


def per_pose_cvxpy_exact_margin(design: Design, theta: float, phi: float, load: LoadCase) -> tuple[float, bool]:
    """Exact tension margin at one pose the naive way (the ``feas_map_exact`` baseline, module docstring).

    Per vertex ``w_v`` of the required set: tensions ``F`` (start ``F_min``) -> passive equilibrium
    at ``F`` -> structure linearised there -> new cvxpy QP ``min |F|^2`` with the tension and length
    limits -> repeat until ``F`` settles; then a new cvxpy LP for the margin at that linearisation.
    Returns the smallest margin over the vertices [N] and whether every vertex could be held (where
    one cannot, its margin is that of the last linearisation, which depends on how the tensions
    were clipped: only the sign is comparable).
    """
    from cauto_opt.model.bound import bind_model
    from cauto_opt.model.kinematics import bending_coordinates_from_configuration
    from cauto_opt.model.statics import Load

    model = bind_model(design).model
    lo, hi, kc = design.tension_min_N, design.tension_max_N, design.axial_stiffness_N_per_m
    q0 = model.coordinates_from_bending_coordinates(bending_coordinates_from_configuration(np.array([[theta, phi, 0.0, 0.0]])))
    bend, passive = model.layout.bending, model.layout.passive
    worst, holdable = math.inf, True
    for w in load.deviations:
        lv = Load.from_design(design, load.payload_kg, tuple(load.base_roll_pitch_rad), load.centre_wrench + w)
        f = np.full((1, design.n_tendons), lo)
        q = q0.copy()
        for _ in range(_BASE_MAX_ITER):
            q[:, passive] = axial_torsional_equilibrium(design, q[:, bend], f, lv, start=q[:, passive])[0]
            s = pose_structure(design, q, f, lv)
            base = s.tendon_lengths[0] - s.length_sensitivity[0] @ f[0]
            rows, low, high = kc * s.length_sensitivity[0], kc * (design.tendon_length_min_m - base), kc * (design.tendon_length_max_m - base)
            new = _cvxpy_min_norm_tensions(s.structure_matrix[0], s.required_nominal[0], lo, hi, rows, low, high)
            if new is None:  # not holdable: its margin at the last linearisation is negative
                holdable = False
                break
            change = float(np.max(np.abs(new - f[0])))
            f = new[None]
            if change <= _BASE_TOL_N:
                break
        t = per_pose_cvxpy_margin(s.structure_matrix[0], s.required_nominal[0][:, None], lo, hi, rows, low, high)
        worst = min(worst, t)
    return worst, holdable


def _exact_load() -> tuple[Design, LoadCase, np.ndarray, np.ndarray]:
    design = PRESETS["larmbot"]
    th, ph = _grid_poses(design)
    return design, LoadCase(payload_kg=_PAYLOAD_KG, wrench_box=_BOX), th, ph


def bench_feas_map_exact(quick: bool) -> BenchResult:
    """Exact map (31 x 180 = 5,580 poses, 5 kg + 6-D wrench box, 64 vertices per pose, each at its own equilibrium)."""
    design, load, th, ph = _exact_load()
    wrench_feasibility_batch(design, th[:8], ph[:8], load)  # warm-up (compiled statics, caches)
    ours = time_per_item(lambda: wrench_feasibility_batch(design, th, ph, load), th.size, repeat=1 if quick else 3)
    r = wrench_feasibility_batch(design, th, ph, load)
    idx = _stratified(r.feasible, _EXACT_LOOP_N_QUICK if quick else _EXACT_LOOP_N)

    def loop() -> list[tuple[float, bool]]:
        return [per_pose_cvxpy_exact_margin(design, float(th[k]), float(ph[k]), load) for k in idx]

    t0 = time.perf_counter()
    res = loop()
    base = (time.perf_counter() - t0) / idx.size * 1e6
    t_base = np.array([t for t, _ in res])
    held = np.array([h for _, h in res])
    agree = _agree(r.tension_margin_N[idx], t_base, r.tension_margin_exact[idx] & held)
    return BenchResult(
        ours, base, agree, int(th.size),
        f"per pose and per vertex (64): fixed point of the model's passive equilibrium + a new cvxpy QP (min-norm tensions) "
        f"until the tensions settle, then a new cvxpy LP (tension + stroke limits), {idx.size} sampled poses "
        f"({int(np.sum(~r.feasible[idx]))} infeasible); verdicts, and margins within {_MARGIN_TOL_N} N where every vertex can be held; "
        f"ours: the EXACT default, "
        f"full map of {th.size} poses ({th.size / (ours * th.size * 1e-6):.0f} poses/s, {ours * th.size * 1e-6:.2f} s per load case) "
        f"incl. tensions, binding limits, closure",
    )  # fmt: skip


def _vertex_problems(r: WrenchFeasibilityBatch) -> tuple[np.ndarray, np.ndarray, LengthRows]:
    """The exact vertices' LP data of a batch: structure (k v, 2, n), required force (k v, 2), length rows."""
    k, v, _, n = r.vertex_structure_matrix.shape
    return r.vertex_structure_matrix.reshape(k * v, 2, n), r.vertex_required.reshape(k * v, 2), r.vertex_length_rows


def bench_feas_conic_direct(quick: bool) -> BenchResult:
    """The conic path alone on the exact vertices' LPs: Clarabel called directly (structure built once, data updated)."""
    design, load, th, ph = _exact_load()
    rng = np.random.default_rng(_SEED)
    k = _CONIC_N_QUICK if quick else _CONIC_N
    pick = rng.choice(th.size, k, replace=False)
    r = wrench_feasibility_batch(design, th[pick], ph[pick], load)
    lo, hi = r.tension_limits_N
    a, m, rows = _vertex_problems(r)
    v = r.vertex_structure_matrix.shape[1]
    zero = np.zeros((a.shape[0], 2, 1))

    def ours_fn() -> np.ndarray:
        return np.min(solve_tension_margin(a, m, zero, lo, hi, rows).reshape(k, v), axis=1)

    t_ours = ours_fn()
    ours = time_per_item(ours_fn, k, repeat=1 if quick else 3)
    idx = np.arange(_CONIC_LOOP_N_QUICK if quick else _CONIC_LOOP_N)

    def loop() -> np.ndarray:
        out = []
        for p in idx:
            f = cp.Variable((v, a.shape[2]))
            t = cp.Variable()
            cons = []
            for j in range(v):
                i = p * v + j
                lf = rows.rows[i] @ f[j]
                cons += [a[i] @ f[j] == m[i], f[j] >= lo + t, f[j] <= hi - t, lf >= rows.low[i] + t, lf <= rows.high[i] - t]
            prob = cp.Problem(cp.Maximize(t), cons)
            prob.solve(solver=cp.CLARABEL)
            out.append(float(t.value))
        return np.array(out)

    t0 = time.perf_counter()
    t_base = loop()
    base = (time.perf_counter() - t0) / idx.size * 1e6
    agree = _agree(t_ours[idx], t_base) and _agree(r.tension_margin_N, t_ours, r.tension_margin_exact)
    return BenchResult(
        ours, base, agree, k,
        f"per pose a new cvxpy LP over its {v} exact vertices (each its own structure and stroke rows, one common margin), "
        f"Clarabel, {idx.size} poses; ours: the same LPs through Clarabel directly (pattern built once, data updated, "
        f"16 problems per solve); margins within {_MARGIN_TOL_N} N of the baseline and of the closed-form exact margins",
    )  # fmt: skip


def bench_feas_map_exact_vertebrae_vs_cc(quick: bool) -> BenchResult:
    """The exact map per pose side by side: the vertebra chain (N = 8, ours) and the arc (baseline),
    the same poses and load case (5 kg + 6-D wrench box, 64 vertices each at its own equilibrium);
    libraries built outside the timing. Target: the chain within 3x the arc. ``agree``: on sampled
    poses the chain's compiled loop gives the numpy path's verdicts and margins (to 1e-9 N)."""
    design, load, th, ph = _exact_load()
    chain = design.replace(backbone_model="vertebrae", vertebra_count=8)
    step = 8 if quick else 2
    th, ph = th[::step], ph[::step]
    for d in (chain, design):
        wrench_feasibility_batch(d, th[:8], ph[:8], load)
    holder = {}

    def ours_run() -> None:
        holder["v"] = wrench_feasibility_batch(chain, th, ph, load)

    ours = time_per_item(ours_run, th.size, repeat=1)
    base = time_per_item(lambda: wrench_feasibility_batch(design, th, ph, load), th.size, repeat=1 if quick else 3)
    r = holder["v"]
    # the two models' answers differ (different backbones); what must agree is the chain's compiled
    # loop with the numpy path of the same algorithm, on sampled poses (verdicts, margins to round-off)
    idx = _stratified(r.feasible, _CHAIN_CHECK_N_QUICK if quick else _CHAIN_CHECK_N)
    ref = _numpy_path(chain, th[idx], ph[idx], load)
    diff = np.abs(ref.tension_margin_N - r.tension_margin_N[idx])
    agree = (bool(np.all(np.isfinite(r.tension_margin_N))) and np.array_equal(ref.feasible, r.feasible[idx])
             and bool(np.all(diff <= _CHAIN_MARGIN_TOL_N)))  # fmt: skip
    return BenchResult(ours, base, agree, int(th.size),
                       f"the constant-curvature arc's exact map, the same {th.size} poses and load case (compiled fixed point); "
                       f"ours: the vertebra chain (N = 8), exact verdicts ({int(np.sum(r.feasible))} feasible); agree: on {idx.size} "
                       f"sampled poses the chain's verdicts equal the numpy path's and its margins are within {_CHAIN_MARGIN_TOL_N} N")  # fmt: skip


def _numpy_path(design: Design, th: np.ndarray, ph: np.ndarray, load: LoadCase) -> WrenchFeasibilityBatch:
    """The same exact analysis by the numpy path (the compiled loop's reference)."""
    from cauto_opt.analysis.wrench import feasibility

    old = feasibility.USE_KERNEL
    try:
        feasibility.USE_KERNEL = False
        return wrench_feasibility_batch(design, th, ph, load)
    finally:
        feasibility.USE_KERNEL = old


BENCHMARKS = {
    "feas_map_exact_vertebrae_vs_cc": bench_feas_map_exact_vertebrae_vs_cc,
    "feas_map_exact": bench_feas_map_exact,
    "feas_conic_direct": bench_feas_conic_direct,
    "feas_map": bench_feas_map,
    "feas_dpp_batched": bench_feas_dpp_batched,
}
