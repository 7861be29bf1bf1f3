"""Benchmark of the online streaming cycle (joystick sample -> servo pulse widths).

Ours: :class:`~cauto_opt.analysis.trajectory.joystick.JoystickMapping` (plain floats) +
:class:`~cauto_opt.analysis.trajectory.streaming.StreamingPlanner` (one Ruckig calculation per
changed target in the 2-DoF bending space, plus the admissibility proof of the new trajectory) +
the commanded servo angles of the inverse statics through the fitted map (plain floats) + pulse
widths. Baseline (what a user would write): per cycle, the numpy radial border for the mapping,
one inverse statics solve of the target (the compiled IK when a C compiler is available, the same
load and pretension) and ``Ruckig.update`` on the four servo angles, then pulse widths. Both are
fed the same scripted stick (the paper's experiment, one loop). The reported figure is the
*median per-cycle* wall time, mapping and statics included; ``agree`` means both end at the same
servo angles (within 1e-6 rad) after the stick is released. Building and verifying the fitted map
(start-up, once) is not in the per-cycle figure.
"""

from __future__ import annotations

import math
import time

import numpy as np
import ruckig

from cauto_opt.analysis.ik import Objective, ik_solver
from cauto_opt.analysis.ik.problem import BendingTarget, TargetKind
from cauto_opt.analysis.trajectory.joystick import JoystickMapping, experiment_stick_script
from cauto_opt.analysis.trajectory.space import planning_space
from cauto_opt.analysis.trajectory.streaming import StreamingPlanner
from cauto_opt.bench import BenchResult
from cauto_opt.model.design import PRESETS
from cauto_opt.model.servo import pulse_widths_from_servo_angles

__all__ = ["BENCHMARKS"]

RATE_HZ = 100.0
_AGREE_RAD = 1e-6
_SETTLE_CYCLES = 200
#: Budget of the issue: per-cycle compute <= 100 us (median).
BUDGET_US = 100.0


def _median_us(times: list[float]) -> float:
    return float(np.median(times)) * 1e6


def _ours(sticks: np.ndarray, shaper=None) -> tuple[list[float], np.ndarray]:
    design = PRESETS["larmbot"]
    space = planning_space(design)
    mapping = JoystickMapping(space)
    planner = StreamingPlanner(space, RATE_HZ, shaper=shaper)
    times = []
    pulses = None
    clock = time.perf_counter
    for x, y in sticks.tolist():
        t0 = clock()
        planner.step(*mapping.target(x, y))
        pulses = pulse_widths_from_servo_angles(design, planner.servo_angles())
        times.append(clock() - t0)
    assert pulses is not None
    return times, np.asarray(planner.servo_angles())


def _baseline(sticks: np.ndarray) -> tuple[list[float], np.ndarray]:
    design = PRESETS["larmbot"]
    space = planning_space(design)
    cm = space.commands
    solver = ik_solver(design, TargetKind.BENDING, Objective.PRETENSION, cm.method)
    n = design.n_tendons
    otg = ruckig.Ruckig(n, 1.0 / RATE_HZ)
    inp = ruckig.InputParameter(n)
    out = ruckig.OutputParameter(n)
    start = solver.solve(BendingTarget(0.0, 0.0), cm.load, cm.pretension_N).servo_angles_rad.tolist()
    inp.current_position = start
    inp.current_velocity = [0.0] * n
    inp.current_acceleration = [0.0] * n
    inp.max_velocity = [design.servo_max_velocity_rad_s] * n
    inp.max_acceleration = [design.servo_max_acceleration_rad_s2] * n
    inp.max_jerk = [design.servo_max_jerk_rad_s3] * n
    times = []
    clock = time.perf_counter
    dead = 0.05
    for x, y in sticks.tolist():
        t0 = clock()
        m = math.hypot(x, y)
        phi = math.atan2(y, x)
        theta = 0.0 if m <= dead else (min(m, 1.0) - dead) / (1.0 - dead) * float(space.radial_limit(phi))
        res = solver.solve(BendingTarget(theta, phi % (2.0 * math.pi)), cm.load, cm.pretension_N)
        inp.target_position = res.servo_angles_rad.tolist()
        otg.update(inp, out)
        out.pass_to_input(inp)
        pulse_widths_from_servo_angles(design, np.asarray(out.new_position))
        times.append(clock() - t0)
    return times, np.asarray(out.new_position)


def bench_stream_cycle(quick: bool) -> BenchResult:
    """Median per-cycle time of the 100 Hz streaming loop, ours vs the baseline."""
    sticks = experiment_stick_script(RATE_HZ, repetitions=1)
    if quick:
        sticks = sticks[: sticks.shape[0] // 2]
        sticks = np.concatenate([sticks, np.zeros((1, 2))])
    sticks = np.concatenate([sticks, np.zeros((_SETTLE_CYCLES, 2))])
    ours_t, ours_end = _ours(sticks)
    base_t, base_end = _baseline(sticks)
    agree = bool(np.max(np.abs(ours_end - base_end)) < _AGREE_RAD)
    p99 = float(np.percentile(ours_t, 99)) * 1e6
    cm = planning_space(PRESETS["larmbot"]).commands
    return BenchResult(
        ours_us=_median_us(ours_t),
        baseline_us=_median_us(base_t),
        agree=agree,
        n=len(ours_t),
        baseline=(
            f"per cycle: numpy radial border + one inverse statics solve ({cm.method.value}) + Ruckig.update on "
            "4 servo angles (no workspace guarantee); "
            f"median per-cycle times; ours p99 {p99:.1f} us, budget {BUDGET_US:g} us"
        ),
    )


def bench_shaped_stream_cycle(quick: bool) -> BenchResult:
    """Median per-cycle time of the streaming loop with the ``auto`` input shaper (ZVD FIR at the
    model's first bending mode) vs the same loop unshaped, in the same run."""
    from cauto_opt.analysis.trajectory.shaping import shaper_for

    sticks = experiment_stick_script(RATE_HZ, repetitions=1)
    if quick:
        sticks = np.concatenate([sticks[: sticks.shape[0] // 2], np.zeros((1, 2))])
    sticks = np.concatenate([sticks, np.zeros((_SETTLE_CYCLES, 2))])
    space = planning_space(PRESETS["larmbot"])
    shaper = shaper_for(space, "auto", (0.0, 0.0), rate_hz=RATE_HZ)
    shaped_t, shaped_end = _ours(sticks, shaper)
    plain_t, plain_end = _ours(sticks)
    agree = bool(np.max(np.abs(shaped_end - plain_end)) < _AGREE_RAD)  # both at rest at the same end
    p99 = float(np.percentile(shaped_t, 99)) * 1e6
    return BenchResult(
        ours_us=_median_us(shaped_t),
        baseline_us=_median_us(plain_t),
        agree=agree,
        n=len(shaped_t),
        baseline=(
            f"the same streaming loop without shaping; ours: ZVD FIR of {len(shaper.fir_taps(1.0 / RATE_HZ))} taps, "
            f"+{shaper.duration_s:.3g} s latency (mode {shaper.mode_Hz:.3g} Hz); median per-cycle times; "
            f"shaped p99 {p99:.1f} us, budget {BUDGET_US:g} us"
        ),
    )


BENCHMARKS = {"trajectory_stream_cycle": bench_stream_cycle, "trajectory_shaped_stream_cycle": bench_shaped_stream_cycle}
