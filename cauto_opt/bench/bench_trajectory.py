"""Benchmark of the online streaming cycle (joystick sample -> servo pulse widths).

Ours: :class:`~cauto_opt.analysis.trajectory.joystick.JoystickMapping` (plain floats) +
:class:`~cauto_opt.analysis.trajectory.streaming.StreamingPlanner` (one Ruckig calculation per
changed target in the 2-DoF bending space, plus the admissibility proof of the new trajectory) +
the commanded servo angles of the inverse statics through the fitted map + pulse widths
(:meth:`~cauto_opt.analysis.trajectory.streaming.StreamingPlanner.pulse_widths`, plain floats, checked
equal to the numpy conversion at the end). Baseline (what a user would write): per cycle, the numpy radial border for the mapping,
one inverse statics solve of the target (the compiled IK when a C compiler is available, the same
load and pretension) and ``Ruckig.update`` on the four servo angles, then pulse widths. Both are
fed the same scripted stick (the paper's experiment, one loop). The reported figure is the
*median per-cycle* wall time, mapping and statics included; ``agree`` means both end at the same
servo angles (within 1e-6 rad) after the stick is released. The description also gives median,
p99 and max per cycle, of the wall clock and of the thread's CPU time (the loop's own work: on a
shared machine the wall clock's tail is other processes preempting the loop), next to the
:data:`BUDGET_US` budget. Building and verifying the fitted map
(start-up, once) is not in the per-cycle figure.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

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
#: Budget of the streaming loop: per-cycle compute <= 100 us.
BUDGET_US = 100.0


def _median_us(times: list[float]) -> float:
    return float(np.median(times)) * 1e6


@dataclass(frozen=True)
class CycleTimes:
    """Per-cycle times of one streaming run [s]: wall clock and the thread's own CPU time.

    The wall clock includes whatever the operating system does meanwhile (other processes on a
    shared machine preempt the loop for milliseconds); the thread CPU time counts only the loop's
    own work, cache misses included. Both are reported; the budget is about the code.
    """

    wall_s: list[float]
    cpu_s: list[float]

    def figures_us(self, which: str) -> tuple[float, float, float]:
        """``(median, p99, max)`` [us] of ``"wall"`` or ``"cpu"``."""
        t = np.asarray(self.wall_s if which == "wall" else self.cpu_s) * 1e6
        return float(np.median(t)), float(np.percentile(t, 99)), float(np.max(t))

    def describe(self, label: str) -> str:
        """``label wall median/p99/max a/b/c us, CPU d/e/f us`` against :data:`BUDGET_US`."""
        w, c = self.figures_us("wall"), self.figures_us("cpu")
        over = sum(1 for t in self.cpu_s if t * 1e6 > BUDGET_US)
        return (f"{label} per cycle, median / p99 / max: wall {w[0]:.1f} / {w[1]:.1f} / {w[2]:.1f} us, "
                f"thread CPU {c[0]:.1f} / {c[1]:.1f} / {c[2]:.1f} us ({over} of {len(self.cpu_s)} cycles over), "
                f"budget {BUDGET_US:g} us")  # fmt: skip


def _ours(sticks: np.ndarray, shaper=None) -> tuple[CycleTimes, np.ndarray]:
    """The streaming loop as ``stream`` runs it: mapping, planner step, pulse widths (plain floats)."""
    design = PRESETS["larmbot"]
    space = planning_space(design)
    mapping = JoystickMapping(space)
    planner = StreamingPlanner(space, RATE_HZ, shaper=shaper)
    wall, cpu = [], []
    pulses = None
    clock, cpu_clock = time.perf_counter, time.thread_time
    for x, y in sticks.tolist():
        t0, c0 = clock(), cpu_clock()
        planner.step(*mapping.target(x, y))
        pulses = planner.pulse_widths()
        c1, t1 = cpu_clock(), clock()
        wall.append(t1 - t0)
        cpu.append(c1 - c0)
    assert pulses is not None
    if pulses != pulse_widths_from_servo_angles(design, planner.servo_angles()).tolist():
        raise AssertionError("plain-float pulse widths differ from pulse_widths_from_servo_angles")
    return CycleTimes(wall, cpu), np.asarray(planner.servo_angles())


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
    cm = planning_space(PRESETS["larmbot"]).commands
    return BenchResult(
        ours_us=_median_us(ours_t.wall_s),
        baseline_us=_median_us(base_t),
        agree=agree,
        n=len(ours_t.wall_s),
        baseline=(
            f"per cycle: numpy radial border + one inverse statics solve ({cm.method.value}) + Ruckig.update on "
            "4 servo angles (no workspace guarantee); median wall times; " + ours_t.describe("ours")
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
    return BenchResult(
        ours_us=_median_us(shaped_t.wall_s),
        baseline_us=_median_us(plain_t.wall_s),
        agree=agree,
        n=len(shaped_t.wall_s),
        baseline=(
            f"the same streaming loop without shaping; ours: ZVD FIR of {len(shaper.fir_taps(1.0 / RATE_HZ))} taps, "
            f"+{shaper.duration_s:.3g} s latency (mode {shaper.mode_Hz:.3g} Hz); median wall times; "
            + shaped_t.describe("shaped") + "; " + plain_t.describe("unshaped")
        ),
    )


BENCHMARKS = {"trajectory_stream_cycle": bench_stream_cycle, "trajectory_shaped_stream_cycle": bench_shaped_stream_cycle}
