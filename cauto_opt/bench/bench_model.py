"""Benchmarks of the model: batch forward kinematics and batch forward statics."""

from __future__ import annotations

import numpy as np

from cauto_opt.bench import BenchResult, time_per_item
from cauto_opt.model.bound import bind_model
from cauto_opt.model.design import PRESETS
from cauto_opt.model.kinematics import (
    Evaluator,
    forward_kinematics_from_configuration,
    tendon_lengths_from_configuration,
    transform_from_configuration,
)
from cauto_opt.model.statics import Load, batch_forward_kinematics, forward_statics

_SEED = 7
_FK_N, _FK_N_QUICK = 200_000, 50_000
_LOOP_N, _LOOP_N_QUICK = 2_000, 300
_STATICS_N, _STATICS_N_QUICK = 2_000, 200
_AGREE_TOL = 1e-12


def _workspace_configurations(n: int, theta_max: float) -> np.ndarray:
    rng = np.random.default_rng(_SEED)
    return np.stack(
        [theta_max * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n), rng.uniform(-1e-3, 1e-3, n), rng.uniform(-0.05, 0.05, n)],
        axis=-1,
    )


def bench_fk_batch(quick: bool) -> BenchResult:
    """Batch FK + tendon lengths (one core) vs a per-pose Python loop over the same formulas."""
    design = PRESETS["larmbot"]
    q = _workspace_configurations(_FK_N_QUICK if quick else _FK_N, design.bending_angle_max_rad)
    loop_q = q[: _LOOP_N_QUICK if quick else _LOOP_N]
    out = (np.empty((len(q), 4, 4)), np.empty((len(q), design.n_tendons)))
    ours = time_per_item(lambda: forward_kinematics_from_configuration(design, q, out=out), len(q), repeat=5 if quick else 15)

    def loop() -> list:
        return [(transform_from_configuration(design, x), tendon_lengths_from_configuration(design, x)) for x in loop_q]

    base = time_per_item(loop, len(loop_q), repeat=3)
    t_b, l_b = forward_kinematics_from_configuration(design, loop_q)
    ref = loop()
    agree = all(
        np.allclose(t_b[i], ref[i][0], atol=_AGREE_TOL) and np.allclose(l_b[i], ref[i][1], atol=_AGREE_TOL) for i in range(len(loop_q))
    )
    return BenchResult(
        ours,
        base,
        bool(agree),
        len(q),
        "per-pose Python loop of transform_ + tendon_lengths_from_configuration; ours writes into preallocated arrays, 1 core",
    )


def bench_fk_compiled_vs_numpy(quick: bool) -> BenchResult:
    """Compiled CasADi C code vs the cache-blocked numpy evaluation of the same formulas."""
    design = PRESETS["larmbot"]
    q = _workspace_configurations(_FK_N_QUICK if quick else _FK_N, design.bending_angle_max_rad)
    out = (np.empty((len(q), 4, 4)), np.empty((len(q), design.n_tendons)))
    out_np = (np.empty((len(q), 4, 4)), np.empty((len(q), design.n_tendons)))
    repeat = 5 if quick else 15
    ours = time_per_item(lambda: forward_kinematics_from_configuration(design, q, out, Evaluator.COMPILED), len(q), repeat)
    base = time_per_item(lambda: forward_kinematics_from_configuration(design, q, out_np, Evaluator.NUMPY), len(q), repeat)
    agree = np.allclose(out[0], out_np[0], atol=_AGREE_TOL) and np.allclose(out[1], out_np[1], atol=_AGREE_TOL)
    return BenchResult(ours, base, bool(agree), len(q), "numpy batch evaluation (cache-blocked) of the same formulas, 1 core")


def bench_statics_batch(quick: bool) -> BenchResult:
    """Batched Newton forward statics vs a per-pose loop of the same solver."""
    design = PRESETS["larmbot"]
    n = _STATICS_N_QUICK if quick else _STATICS_N
    rng = np.random.default_rng(_SEED)
    tensions = rng.uniform(design.tension_min_N, 10.0, (n, design.n_tendons))
    load = Load.from_design(design, payload_kg=0.2)
    loop_f = tensions[: max(20, n // 20)]
    ours = time_per_item(lambda: forward_statics(design, tensions, load), n, repeat=3)
    base = time_per_item(lambda: [forward_statics(design, f, load) for f in loop_f], len(loop_f), repeat=3)
    batch = forward_statics(design, loop_f, load).bending_coordinates
    single = np.array([forward_statics(design, f, load).bending_coordinates for f in loop_f])
    return BenchResult(ours, base, bool(np.allclose(batch, single, atol=1e-12)), n, "per-pose loop of forward_statics")


def _vertebrae_design():
    return PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=8)


def bench_vertebrae_fk_compiled_vs_numpy(quick: bool) -> BenchResult:
    """Vertebra chain (N = 8, 32 coordinates): compiled batch FK vs numpy evaluation of the same formulas."""
    design = _vertebrae_design()
    model = bind_model(design).model
    n = _FK_N_QUICK if quick else _FK_N
    rng = np.random.default_rng(_SEED)
    q = model.coordinates_from_bending_coordinates(_workspace_configurations(n, design.bending_angle_max_rad)[:, :4] * [1, 0, 1, 1])
    q[:, :2] = _workspace_configurations(n, design.bending_angle_max_rad)[:, :1] * np.stack([np.cos(q[:, 1]), np.sin(q[:, 1])], -1)
    q[:, 4:] = rng.normal(0.0, 1e-3, (n, model.nq - 4))
    repeat = 3 if quick else 7
    ours = time_per_item(lambda: batch_forward_kinematics(design, q, Evaluator.COMPILED), n, repeat)
    base = time_per_item(lambda: batch_forward_kinematics(design, q, Evaluator.NUMPY), n, repeat)
    t_c, l_c = batch_forward_kinematics(design, q, Evaluator.COMPILED)
    t_n, l_n = batch_forward_kinematics(design, q, Evaluator.NUMPY)
    agree = np.allclose(t_c, t_n, atol=_AGREE_TOL) and np.allclose(l_c, l_n, atol=_AGREE_TOL)
    return BenchResult(ours, base, bool(agree), n, "numpy batch evaluation of the chain's formulas, 1 core")


def bench_vertebrae_statics(quick: bool) -> BenchResult:
    """Forward statics of the vertebra chain (N = 8), batched Newton vs a per-pose loop of the same solver."""
    design = _vertebrae_design()
    n = 100 if quick else 400
    rng = np.random.default_rng(_SEED)
    tensions = rng.uniform(design.tension_min_N, 10.0, (n, design.n_tendons))
    load = Load.from_design(design)
    loop_f = tensions[:20]
    forward_statics(design, tensions[:1], load)  # build the CasADi functions outside the timing
    ours = time_per_item(lambda: forward_statics(design, tensions, load), n, repeat=3)
    base = time_per_item(lambda: [forward_statics(design, f, load) for f in loop_f], len(loop_f), repeat=3)
    batch = forward_statics(design, loop_f, load).coordinates
    single = np.array([forward_statics(design, f, load).coordinates for f in loop_f])
    return BenchResult(ours, base, bool(np.allclose(batch, single, atol=1e-12)), n, "per-pose loop of forward_statics (vertebrae:8)")


def bench_vertebrae_statics_compiled(quick: bool) -> BenchResult:
    """Forward statics of the vertebra chain (N = 8): the default (``Evaluator.AUTO``: the compiled
    Newton loop in the joint values, built once outside the timing) vs the same Newton iteration
    with the residual and Jacobian evaluated in CasADi's virtual machine (``Evaluator.NUMPY``,
    nothing to compile), on fewer poses (it is slow)."""
    design = _vertebrae_design()
    n = 100 if quick else 400
    rng = np.random.default_rng(_SEED)
    tensions = rng.uniform(design.tension_min_N, 10.0, (n, design.n_tendons))
    load = Load.from_design(design)
    base_f = tensions[: max(10, n // 20)]
    forward_statics(design, tensions[:1], load)
    holder = {}

    def ours_run() -> None:
        holder["c"] = forward_statics(design, tensions, load)

    def base_run() -> None:
        holder["v"] = forward_statics(design, base_f, load, Evaluator.NUMPY)

    ours = time_per_item(ours_run, n, repeat=3)
    base = time_per_item(base_run, len(base_f), repeat=3)
    c, v = holder["c"], holder["v"]
    k = len(base_f)
    agree = bool(np.all(c.converged) and np.allclose(c.coordinates[:k], v.coordinates, atol=1e-12, rtol=0.0))
    return BenchResult(ours, base, agree, n, f"the same Newton iteration in CasADi's virtual machine (Evaluator.NUMPY, {k} "
                       "poses), vertebrae:8; ours: forward_statics default (compiled Newton loop in the joint values); "
                       "agree: converged and the same coordinates within 1e-12")  # fmt: skip


def bench_vertebrae_statics_vs_cc(quick: bool) -> BenchResult:
    """Default forward statics per pose, side by side: the vertebra chain (N = 8, ours) and the
    constant-curvature arc (baseline) on the same tensions and load (libraries built outside the timing)."""
    cc = PRESETS["larmbot"]
    chain = _vertebrae_design()
    n = 200 if quick else 2_000
    rng = np.random.default_rng(_SEED)
    tensions = rng.uniform(cc.tension_min_N, 10.0, (n, cc.n_tendons))
    load = Load.from_design(cc, payload_kg=0.2)
    forward_statics(chain, tensions[:1], load)
    forward_statics(cc, tensions[:1], load)
    holder = {}

    def ours_run() -> None:
        holder["v"] = forward_statics(chain, tensions, load)

    ours = time_per_item(ours_run, n, repeat=3 if quick else 5)
    base = time_per_item(lambda: forward_statics(cc, tensions, load), n, repeat=3 if quick else 5)
    ref = forward_statics(chain, tensions[:50], load, Evaluator.NUMPY)
    agree = bool(np.all(holder["v"].converged) and np.allclose(holder["v"].coordinates[:50], ref.coordinates, rtol=0.0, atol=1e-12))
    return BenchResult(ours, base, agree, n, "forward_statics default of the constant-curvature arc, same tensions and load; "
                       "ours: the vertebra chain (N = 8) default (compiled Newton in the joint values); agree: converged "
                       "and equal to CasADi's virtual machine within 1e-12")  # fmt: skip


_COLD_SCRIPT = """
import resource, sys, time
import numpy as np
from cauto_opt.analysis.wrench import wrench_feasibility
from cauto_opt.analysis.ik import BendingTarget, Objective, TargetKind, ik_solver
from cauto_opt.model.design import PRESETS
from cauto_opt.model.statics import Load, forward_statics
design = PRESETS["larmbot"] if sys.argv[1] == "cc" else PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=8)
design = design.replace(bending_angle_max_deg=30.0)
t0 = time.perf_counter()
forward_statics(design, np.full((1, design.n_tendons), 3.0), Load.from_design(design))
wrench_feasibility(design, 0.1, 0.0)
ik_solver(design, TargetKind.BENDING, Objective.MIN_SUM_SQUARES).solve(BendingTarget(0.1, 0.3), Load.from_design(design))
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
print(time.perf_counter() - t0, ru.ru_utime + ru.ru_stime)
"""


def _cold_first_use(model: str) -> tuple[float, float]:
    """Wall time and compiler CPU time [s] of a fresh process's first forward statics, wrench verdict
    and IK solve on an empty compile cache."""
    import os
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "CAUTO_OPT_CACHE": tmp, "CAUTO_OPT_PROGRESS": "0"}
        out = subprocess.run([sys.executable, "-c", _COLD_SCRIPT, model], capture_output=True, text=True, env=env, check=True)
    wall, cpu = (float(x) for x in out.stdout.split()[-2:])
    return wall, cpu


def bench_vertebrae_cold_compile(quick: bool) -> BenchResult:
    """First use on an empty compile cache, side by side: a fresh process's first forward statics,
    wrench verdict and IK solve with the vertebra chain (N = 8, ours) and with the arc (baseline);
    ``ours_us``/``baseline_us`` are the compiler's CPU time [us] (the wall time is in the label)."""
    v_wall, v_cpu = _cold_first_use("vertebrae")
    c_wall, c_cpu = _cold_first_use("cc")
    return BenchResult(v_cpu * 1e6, c_cpu * 1e6, True, 1,
                       f"the constant-curvature arc's first use ({c_cpu:.1f} s of compiling, {c_wall:.1f} s wall); ours: the "
                       f"vertebra chain (N = 8) {v_cpu:.1f} s of compiling, {v_wall:.1f} s wall (target: <= 30 s of compiling); "
                       "figures are the C compiler's CPU time")  # fmt: skip


BENCHMARKS = {
    "model_vertebrae_statics_vs_cc": bench_vertebrae_statics_vs_cc,
    "model_vertebrae_cold_compile_vs_cc": bench_vertebrae_cold_compile,
    "model_vertebrae_statics_compiled": bench_vertebrae_statics_compiled,
    "model_vertebrae_fk_compiled_vs_numpy": bench_vertebrae_fk_compiled_vs_numpy,
    "model_vertebrae_statics": bench_vertebrae_statics,
    "model_fk_batch": bench_fk_batch,
    "model_fk_compiled_vs_numpy": bench_fk_compiled_vs_numpy,
    "model_statics_batch": bench_statics_batch,
}
