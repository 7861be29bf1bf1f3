"""Benchmark of method optuna against the grid on the problem of ``studies/optimise_radius_lengths.toml``.

Both run in the same process, one after the other, on the same executor (local processes), the
problem as in the file (tendon radius and length range; loads, constraints, pose grid) without its
``[uncertainty]`` table (the box only adds evaluations of the same designs):

- Baseline: the grid of the file's points (``method = "grid"``, all designs: the grid's optimum is
  known only once every design is in), its best design's first objective (the bending angle held in
  every direction) is the target.
- Ours: ``method = "optuna"``, TPE on the first objective with the same constraints, seed 0, at
  most as many trials as the grid has designs; the count is the number of trials until the first
  feasible design within 0.1 deg of the grid's optimum, its time the wall time from the start of
  the run (its set-up included, as the grid's) to that design stored (the design's commit time in the store).
  The trials are capped at twice the grid's designs (:data:`TRIALS_PER_GRID_DESIGN`), so a count
  above the grid's says by how much Optuna needs more; they run in chunks of a quarter of the
  grid's designs (each run continuing the study to more trials), stopping after the chunk that
  reaches the target (its time includes each chunk's start-up).

``agree``: Optuna reached the target within the cap. ``--quick``: a coarser grid (fewer points per
variable) and a coarser pose grid, the cap twice that grid's size.
"""

from __future__ import annotations

import json
import math
import sqlite3
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

from cauto_opt.bench import BenchResult
from cauto_opt.errors import InputError

__all__ = ["BENCHMARKS"]

#: The study file whose problem is benchmarked (in the repository's studies/).
STUDY_FILE = Path(__file__).resolve().parents[2] / "studies" / "optimise_radius_lengths.toml"
#: How close to the grid's optimum of the first objective counts as reached [deg].
TOLERANCE_DEG = 0.1
SEED = 0
#: Cap of the Optuna trials per design of the grid.
TRIALS_PER_GRID_DESIGN = 2
#: Chunks per grid's designs: the Optuna study is continued by this fraction of the grid at a time.
_CHUNKS_PER_GRID = 4
#: --quick: grid points per variable (in file order) and pose grid.
_QUICK_POINTS = (7, 2, 3)
_QUICK_N_THETA, _QUICK_N_PHI = 11, 24


def _problem(quick: bool) -> dict[str, Any]:
    if not STUDY_FILE.is_file():
        raise InputError("bench study_optuna_vs_grid", str(STUDY_FILE), "the study file of the repository (run from a checkout)")
    data = tomllib.loads(STUDY_FILE.read_text(encoding="utf-8"))
    data.pop("uncertainty", None)
    if quick:
        for v, n in zip(data["variables"], _QUICK_POINTS, strict=True):
            v["points"] = n
        data["evaluation"] = {"n_theta": _QUICK_N_THETA, "n_phi": _QUICK_N_PHI}
    return data


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return json.dumps(v)  # strings (JSON escapes are TOML's), ints and floats (repr)


def _toml(data: dict[str, Any]) -> str:
    """TOML text of a study's tables (tables of scalars and arrays of them), so that its definition
    hash is that of the data, as for a file (the Optuna study is continued to more trials)."""
    lines = []
    for name, table in data.items():
        for t in table if isinstance(table, list) else [table]:
            lines.append(f"[[{name}]]" if isinstance(table, list) else f"[{name}]")
            lines += [f"{k} = {_value(v)}" for k, v in t.items()]
            lines.append("")
    return "\n".join(lines)


def _study(data: dict[str, Any]) -> Any:
    from cauto_opt.study.schema import study_from_dict

    text = _toml(data)
    assert tomllib.loads(text) == data, "the bench's study text must hold its data"
    return study_from_dict(data, source_text=text, src=str(STUDY_FILE))


def _first_reaching(directory: Path, study: Any, target: float, started: float | None = None) -> tuple[int | None, float | None, float]:
    """(trial count, seconds from ``started``) of the first feasible sample whose first objective
    is >= ``target``, or (None, None), and the first objective's best among the samples.
    ``started``: Unix time [s]; default the store's first run's start (after its set-up)."""
    from cauto_opt.study.evaluate import TaskKind
    from cauto_opt.study.methods import violation
    from cauto_opt.study.storage import DATABASE_NAME, StudyStore

    with StudyStore(directory / DATABASE_NAME) as s:
        evs = sorted((e for e in s.evaluations() if e.task.kind is TaskKind.SAMPLE), key=lambda e: e.task.index)
    metric = study.objectives[0].metric.value
    feasible = [e for e in evs if violation(study, e) == 0.0]
    best = max((float(e.result.metrics[metric]) for e in feasible), default=-math.inf)
    hit = next((e for e in feasible if float(e.result.metrics[metric]) >= target), None)
    if hit is None:
        return None, None, best
    con = sqlite3.connect(f"file:{directory / DATABASE_NAME}?mode=ro", uri=True)
    try:
        if started is None:
            started = con.execute("SELECT MIN(started_at) FROM runs").fetchone()[0]
        finished = con.execute("SELECT finished_at FROM evaluations WHERE key = ?", (hit.task.key,)).fetchone()[0]
    finally:
        con.close()
    return hit.task.index, float(finished - started), best


def bench_study_optuna_vs_grid(quick: bool) -> BenchResult:
    """Designs and wall time Optuna (TPE, seed 0) needs to come within 0.1 deg of the grid's optimum
    of the first objective, against the grid's designs and wall time, in the same run."""
    from cauto_opt.study.methods import analyse
    from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
    from cauto_opt.study.storage import DATABASE_NAME, StudyStore

    data = _problem(quick)
    with tempfile.TemporaryDirectory() as tmp:
        options = RunOptions(results_dir=Path(tmp) / "results", progress=ProgressMode.NEVER, report=False)
        grid_data = {**data, "study": {**data["study"], "name": "bench_grid", "method": "grid"}}
        grid_study = _study(grid_data)
        t0 = time.perf_counter()
        grid = run_study(grid_study, options)
        grid_wall = time.perf_counter() - t0
        with StudyStore(grid.directory / DATABASE_NAME) as s:
            best = analyse(grid_study, s.evaluations()).best
        metric = grid_study.objectives[0].metric.value
        if best is None:
            raise InputError("bench study_optuna_vs_grid", str(STUDY_FILE), "a problem whose grid has a feasible design")
        target = float(best.result.metrics[metric])
        n_grid = grid.n_computed - 1  # without the baseline
        cap, chunk = TRIALS_PER_GRID_DESIGN * n_grid, max(1, math.ceil(n_grid / _CHUNKS_PER_GRID))
        n_trials, opt_wall, n_opt = 0, 0.0, 0
        started = time.time()
        while n_trials < cap:
            n_trials = min(cap, n_trials + chunk)
            opt_data = {**data, "study": {**data["study"], "name": "bench_optuna", "method": "optuna"},
                        "objectives": data["objectives"][:1],
                        "optuna": {"n_trials": n_trials, "sampler": "tpe", "seed": SEED}}  # fmt: skip
            opt_study = _study(opt_data)
            t0 = time.perf_counter()
            opt = run_study(opt_study, options)
            opt_wall += time.perf_counter() - t0
            n_opt += opt.n_computed
            count, to_reach_s, opt_best = _first_reaching(opt.directory, opt_study, target - math.radians(TOLERANCE_DEG), started)
            if count is not None:
                break
    reached = count is not None
    what = (f"reaches it within {TOLERANCE_DEG} deg at trial {count} after {to_reach_s:.1f} s" if reached
            else f"does not reach it within {TOLERANCE_DEG} deg in {cap} trials (best {math.degrees(opt_best):.3f} deg)")  # fmt: skip
    return BenchResult(
        ours_us=(to_reach_s if reached else opt_wall) * 1e6,  # type: ignore[operator]
        baseline_us=grid_wall * 1e6,
        agree=reached,
        n=1,  # one item = one whole search (the designs it took are in the text)
        baseline=(
            f"grid of the file's problem ({'coarse --quick points, ' if quick else ''}no uncertainty box): {n_grid} designs in "
            f"{grid_wall:.1f} s ({grid.executor}), optimum {math.degrees(target):.3f} deg ({metric}); ours: Optuna TPE seed "
            f"{SEED}, first objective with the same constraints, {what} "
            f"({n_opt - 1} trials in {opt_wall:.1f} s in chunks of {chunk}, {opt.executor}, batches of the worker count; "
            "times per search, start-up included)"
        ),
    )


BENCHMARKS = {"study_optuna_vs_grid": bench_study_optuna_vs_grid}
