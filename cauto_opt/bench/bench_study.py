"""Benchmarks of the study runner: 200 designs x >= 2,000 poses, 1,000 designs x 3,000 poses (geometric + wrench metrics).

Ours: :func:`cauto_opt.study.runner.run_study` on local processes (every design stored in SQLite as
it finishes), exact verdicts (the analysis' default: every wrench-set vertex at its own
equilibrium). Baseline: what a user would write without the suite's batching -- a Python loop of the
single-pose :func:`~cauto_opt.analysis.wrench.feasibility.wrench_feasibility` over the same poses,
walking out along each ray, timed on a few designs and directions and scaled per pose to a design's
grid. ``agree``: per direction, our wrench-feasible bending limit lies between the loop's last
feasible grid angle and the next one (ours interpolates the crossing), and the map is exact.

The 1,000-design entry has a target of <= 60 s on 2 cores; its description also gives one
design's cost split, measured in this process on a few designs: the wrench analysis
(:func:`~cauto_opt.study.wrench_metrics.wrench_metrics`), the geometric and servo metrics, and the
rest of the evaluation.
"""

from __future__ import annotations

import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from cauto_opt.bench import BenchResult

__all__ = ["BENCHMARKS"]

_N_RADII, _N_LENGTHS = 40, 5  # 200 designs
_QUICK_RADII, _QUICK_LENGTHS = 4, 5  # 20 designs
_N_THETA, _N_PHI = 28, 72  # 2,016 poses per design
_BASELINE_DESIGNS = 2
_QUICK_DIRECTIONS = 6
# The large study: 1,000 designs x 3,000 poses (target <= 60 s on 2 cores).
_BIG_RADII, _BIG_LENGTHS = 200, 5  # 1,000 designs
_BIG_QUICK_RADII = 8  # 40 designs
_BIG_N_THETA, _BIG_N_PHI = 30, 100  # 3,000 poses per design
_BIG_BASELINE_DIRECTIONS, _BIG_QUICK_BASELINE_DIRECTIONS = 10, 4  # spread over the turn
_BIG_TARGET_S = 60.0
_SPLIT_DESIGNS, _SPLIT_QUICK_DESIGNS = 6, 3  # designs timed in process for the cost split

_STUDY = """
[study]
name = "bench_study"
method = "pareto"

[base]
preset = "larmbot"
bending_angle_max_deg = 30.0
backbone_model = "{model}"
vertebra_count = 8

[[variables]]
field = "tendon_radius_m"
lower = 0.012
upper = 0.050
points = {radii}

[[variables]]
field = "tendon_length_max_m"
lower = 0.136
upper = 0.144
points = {lengths}

[[load_cases]]
name = "upright, carried mass"

[[objectives]]
metric = "wrench_theta_all_directions_rad"

[[objectives]]
metric = "wrench_feasible_fraction"

[[constraints]]
metric = "servo_range_excess_rad"
max = 0.0

[evaluation]
n_theta = {n_theta}
n_phi = {n_phi}
"""


def _baseline_rays(
    study, values, directions: int | None, spread: bool = False
) -> tuple[list[float], list[float], float, int, float, bool]:
    """Per-pose loop: walk out along each ray until the first infeasible pose.

    ``directions``: how many directions (None: all), the first ones, or with ``spread`` evenly
    spaced over the turn. Returns the per-direction limits (last feasible grid angle, or the
    boundary), our stored per-direction limits, the theta step, the number of poses analysed, the
    time [s] and whether the map is exact (not the linearised approximation).
    """
    from cauto_opt.analysis.wrench.feasibility import wrench_feasibility
    from cauto_opt.study.evaluate import evaluate_design
    from cauto_opt.study.wrench_metrics import wrench_load_case, wrench_workspace

    d = study.base.replace(**values)
    ours = evaluate_design(study, values).profiles["wrench_theta_rad"]
    grid = wrench_workspace(d, study.load_cases, study.evaluation.n_theta, study.evaluation.n_phi).map
    lcs = [wrench_load_case(lc) for lc in study.load_cases]
    n_dir = grid.phi_rad.size
    if directions is None:
        cols = list(range(n_dir))
    elif spread:
        cols = sorted({int(round(k * n_dir / min(directions, n_dir))) % n_dir for k in range(min(directions, n_dir))})
    else:
        cols = list(range(min(directions, n_dir)))
    limits, n_poses = [], 0
    t0 = time.perf_counter()
    for j in cols:
        geo = float(grid.geometric_theta_max_rad[j])
        angles = [float(t) for t in grid.theta_rad if t <= geo * (1 + 1e-12)] + [geo]
        lim = 0.0
        for th in angles:
            n_poses += 1
            if all(wrench_feasibility(d, th, float(grid.phi_rad[j]), lc).feasible for lc in lcs):
                lim = th
            else:
                break
        limits.append(lim)
    secs = time.perf_counter() - t0
    step = float(grid.theta_rad[1] - grid.theta_rad[0])
    return limits, [ours[j] for j in cols], step, n_poses, secs, not grid.approximate


def bench_study_200_designs(quick: bool) -> BenchResult:
    from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
    from cauto_opt.study.schema import load_study

    radii, lengths = (_QUICK_RADII, _QUICK_LENGTHS) if quick else (_N_RADII, _N_LENGTHS)
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "bench_study.toml"
        f.write_text(textwrap.dedent(_STUDY.format(radii=radii, lengths=lengths, n_theta=_N_THETA, n_phi=_N_PHI, model="constant_curvature")))
        study = load_study(f)
        t0 = time.perf_counter()
        summary = run_study(study, RunOptions(results_dir=Path(tmp) / "results", progress=ProgressMode.NEVER, report=False))
        wall = time.perf_counter() - t0
    n_designs = summary.n_computed
    n_poses = _N_THETA * _N_PHI
    # Baseline on a few designs (a full baseline run would take far longer than ours).
    base_us, agree = [], True
    values = [{"tendon_radius_m": r, "tendon_length_max_m": 0.140} for r in (0.014, 0.040)][:_BASELINE_DESIGNS]
    for v in values:
        limits, ours, step, n, secs, _ = _baseline_rays(study, v, _QUICK_DIRECTIONS if quick else None)
        base_us.append(secs / max(n, 1) * n_poses * 1e6)  # per design of n_poses poses
        # Ours interpolates the crossing between grid angles: it lies within one step above the loop's.
        agree &= all(lo - 1e-12 <= o <= lo + step + 1e-12 for lo, o in zip(limits, ours, strict=True))
    return BenchResult(
        ours_us=wall / n_designs * 1e6,
        baseline_us=float(np.mean(base_us)),
        agree=bool(agree),
        n=n_designs,
        baseline=(
            f"per-pose wrench_feasibility loop walking each ray ({len(base_us)} designs, time per pose scaled to "
            f"{n_poses} poses); ours: run_study of "
            f"{n_designs} designs x {n_poses} poses in {wall:.1f} s wall ({summary.executor}, SQLite storage, "
            "process start-up included)"
        ),
    )


def _cost_split(study, n_designs: int) -> tuple[float, float, float]:
    """One design's evaluation cost split, in this process, over ``n_designs`` designs spread over
    the study (each evaluated twice, the second timed): CPU time [s] of the wrench metrics, of the
    geometric + servo metrics and of the rest of :func:`~cauto_opt.study.evaluate.evaluate_design`
    (design build, checks, results), averaged over the designs."""
    from cauto_opt.study.evaluate import evaluate_design
    from cauto_opt.study.methods import tasks_for

    samples = tasks_for(study)[1:]
    picked = samples[:: max(1, len(samples) // n_designs)][:n_designs]
    wrench = geo = rest = 0.0
    for t in picked:
        evaluate_design(study, t.inputs)
        timings: dict[str, float] = {}
        evaluate_design(study, t.inputs, timings)
        wrench += timings.get("wrench", 0.0)
        geo += timings.get("geometric", 0.0)
        rest += timings["total"] - timings.get("wrench", 0.0) - timings.get("geometric", 0.0)
    n = max(len(picked), 1)
    return wrench / n, geo / n, rest / n


def bench_study_1000_designs(quick: bool) -> BenchResult:
    """The large study: 1,000 designs x 3,000 poses, exact verdicts, <= 60 s on 2 cores (``--quick``:
    40 designs). Baseline: the per-pose loop on a few spread directions of two designs, scaled."""
    from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
    from cauto_opt.study.schema import load_study

    radii = _BIG_QUICK_RADII if quick else _BIG_RADII
    n_poses = _BIG_N_THETA * _BIG_N_PHI
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "bench_study_1000.toml"
        f.write_text(textwrap.dedent(_STUDY.format(radii=radii, lengths=_BIG_LENGTHS, n_theta=_BIG_N_THETA, n_phi=_BIG_N_PHI,
                                                   model="constant_curvature")))  # fmt: skip
        study = load_study(f)
        t0 = time.perf_counter()
        summary = run_study(study, RunOptions(results_dir=Path(tmp) / "results", progress=ProgressMode.NEVER, report=False))
        wall = time.perf_counter() - t0
    n_designs = summary.n_computed
    directions = _BIG_QUICK_BASELINE_DIRECTIONS if quick else _BIG_BASELINE_DIRECTIONS
    base_us, agree = [], True
    values = [{"tendon_radius_m": r, "tendon_length_max_m": 0.140} for r in (0.014, 0.040)][:_BASELINE_DESIGNS]
    for v in values:
        limits, ours, step, n, secs, exact = _baseline_rays(study, v, directions, spread=True)
        base_us.append(secs / max(n, 1) * n_poses * 1e6)  # per design of n_poses poses
        agree &= exact and all(lo - 1e-12 <= o <= lo + step + 1e-12 for lo, o in zip(limits, ours, strict=True))
    wrench_s, geo_s, rest_s = _cost_split(study, _SPLIT_QUICK_DESIGNS if quick else _SPLIT_DESIGNS)
    return BenchResult(
        ours_us=wall / n_designs * 1e6,
        baseline_us=float(np.mean(base_us)),
        agree=bool(agree),
        n=n_designs,
        baseline=(
            f"per-pose wrench_feasibility loop walking {directions} spread directions of {len(base_us)} designs, time per pose "
            f"scaled to {n_poses} poses; ours: run_study of {n_designs} designs x {n_poses} poses (exact verdicts) in "
            f"{wall:.1f} s wall ({summary.executor}, SQLite storage, process start-up included; target: 1000 designs "
            f"<= {_BIG_TARGET_S:.0f} s on 2 cores); one design's CPU in process: wrench analysis {wrench_s * 1e3:.1f} ms, "
            f"geometric + servo metrics {geo_s * 1e3:.2f} ms, rest of the evaluation {rest_s * 1e3:.2f} ms"
        ),
    )


_MODEL_RADII, _MODEL_LENGTHS = 10, 5  # 50 designs
_QUICK_MODEL_RADII = 2  # 10 designs


def _run_models(quick: bool) -> dict[str, tuple[float, int]]:
    """The same 50-design study with each backbone model: wall time [s] and designs computed."""
    from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
    from cauto_opt.study.schema import load_study

    radii = _QUICK_MODEL_RADII if quick else _MODEL_RADII
    out = {}
    for model in ("constant_curvature", "vertebrae"):
        with tempfile.TemporaryDirectory() as tmp:
            f = Path(tmp) / "bench_models.toml"
            f.write_text(textwrap.dedent(_STUDY.format(radii=radii, lengths=_MODEL_LENGTHS, n_theta=_N_THETA, n_phi=_N_PHI, model=model)))
            study = load_study(f)
            # one pose first: the vertebra statics are compiled (and cached on disk) outside the timing
            from cauto_opt.analysis.wrench import wrench_feasibility

            wrench_feasibility(study.base, 0.1, 0.0)
            t0 = time.perf_counter()
            summary = run_study(study, RunOptions(results_dir=Path(tmp) / "results", progress=ProgressMode.NEVER, report=False))
            out[model] = (time.perf_counter() - t0, summary.n_computed)
    return out


def bench_study_50_designs_vertebrae(quick: bool) -> BenchResult:
    """50 designs x 2,016 poses with the vertebra chain (N = 8) side by side with constant curvature
    (the baseline column): the target is <= 60 s on 2 cores for the vertebra chain."""
    runs = _run_models(quick)
    (cc_wall, cc_n), (vt_wall, vt_n) = runs["constant_curvature"], runs["vertebrae"]
    return BenchResult(
        ours_us=vt_wall / vt_n * 1e6,
        baseline_us=cc_wall / cc_n * 1e6,
        agree=vt_n == cc_n,
        n=vt_n,
        baseline=(
            f"the same study with the constant-curvature model: {cc_n} designs x {_N_THETA * _N_PHI} poses in {cc_wall:.1f} s; "
            f"ours: vertebra chain (N = 8) {vt_n} designs in {vt_wall:.1f} s wall (run_study, local processes, "
            "compiled statics, compile excluded)"
        ),
    )


BENCHMARKS = {
    "study_200_designs_x_2016_poses": bench_study_200_designs,
    "study_1000_designs_x_3000_poses": bench_study_1000_designs,
    "study_50_designs_x_2016_poses_vertebrae_vs_cc": bench_study_50_designs_vertebrae,
}
