"""Benchmark of the study runner: 200 designs x >= 2,000 poses each (geometric + wrench metrics).

Ours: :func:`cauto_opt.study.runner.run_study` on local processes (every design stored in SQLite as
it finishes). Baseline: what a user would write without the suite's batching -- a Python loop of the
single-pose :func:`~cauto_opt.analysis.wrench.feasibility.wrench_feasibility` over the same poses,
walking out along each ray, timed on a few designs (``--quick``: a few directions, scaled).
``agree``: per direction, our wrench-feasible bending limit lies between the loop's last feasible
grid angle and the next one (ours interpolates the crossing).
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

_STUDY = """
[study]
name = "bench_study"
method = "pareto"

[base]
preset = "larmbot"
bending_angle_max_deg = 30.0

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


def _baseline_rays(study, values, directions: int | None) -> tuple[list[float], list[float], float, int, float]:
    """Per-pose loop: walk out along each ray until the first infeasible pose.

    Returns the per-direction limits (last feasible grid angle, or the boundary), our stored
    per-direction limits, the theta step, the number of poses analysed and the time [s].
    """
    from cauto_opt.analysis.wrench.feasibility import wrench_feasibility
    from cauto_opt.study.evaluate import evaluate_design
    from cauto_opt.study.wrench_metrics import wrench_load_case, wrench_workspace

    d = study.base.replace(**values)
    ours = evaluate_design(study, values).profiles["wrench_theta_rad"]
    grid = wrench_workspace(d, study.load_cases, study.evaluation.n_theta, study.evaluation.n_phi).map
    lcs = [wrench_load_case(lc) for lc in study.load_cases]
    cols = range(grid.phi_rad.size) if directions is None else range(min(directions, grid.phi_rad.size))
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
    return limits, [ours[j] for j in cols], step, n_poses, secs


def bench_study_200_designs(quick: bool) -> BenchResult:
    from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
    from cauto_opt.study.schema import load_study

    radii, lengths = (_QUICK_RADII, _QUICK_LENGTHS) if quick else (_N_RADII, _N_LENGTHS)
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "bench_study.toml"
        f.write_text(textwrap.dedent(_STUDY.format(radii=radii, lengths=lengths, n_theta=_N_THETA, n_phi=_N_PHI)))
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
        limits, ours, step, n, secs = _baseline_rays(study, v, _QUICK_DIRECTIONS if quick else None)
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


BENCHMARKS = {"study_200_designs_x_2016_poses": bench_study_200_designs}
