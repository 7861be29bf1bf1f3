"""Benchmarks of the MuJoCo twin's replay (target: >= 20x real time for N = 8 on one core).

The stream: the project's planner, 0 -> 10 deg -> 0 toward tendon 1 at the full servo limits, 100 Hz
commands (pulse-quantised as the servos get them), then ``settle`` seconds unchanged; N = 8, 1 ms
steps, servo slew on, exactly as :func:`cauto_opt.twin.replay.replay` plays it.

* ``twin_replay_steps``: per simulated 1 ms step, the replay's batched stepping
  (``mujoco.rollout`` over the whole step stream, sensors recorded) against the plain per-step
  Python loop a user would write (``d.ctrl[:] = u; mj_step(m, d); log sensordata``), from the same
  initial state with the same set points. ``agree``: both give the same log (every sensor of every
  step within 1e-9 in its unit; the log's tip position and tensions are sensors).
* ``twin_replay_realtime``: the whole :func:`~cauto_opt.twin.replay.replay` (initial equilibrium,
  stepping, log, summary with its quasi-static plan and twin equilibria) per simulated 1 ms step,
  against the real-time budget of 1000 us per simulated ms; the speedup is the real-time factor.
  ``agree``: the replay's logged tip position and tensions equal the Python loop's (1e-9 mm, 1e-9 N).
* ``twin_replay_experiment``: the whole replay (stepping, log, summary) of the experiment path
  (``cauto-opt trajectory --path experiment``, the README's command, 2 s settle) per simulated
  1 ms step against the real-time budget, and in the note the same with the plan solved at
  ``--plan-samples 40``; times are process CPU time of this (single-threaded) process, i.e. one
  core, so that the load of a shared machine does not count. ``agree``: every figure of the
  summary is finite and the last sample rests within 0.1 mm of the twin's own equilibrium.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from cauto_opt.bench import BenchResult, time_per_item
from cauto_opt.model.design import PRESETS

__all__ = ["BENCHMARKS"]

VERTEBRAE = 8
#: Real-time budget: one simulated millisecond per wall millisecond [us per 1 ms step].
REALTIME_BUDGET_US = 1000.0
_SETTLE_S, _SETTLE_S_QUICK = 2.0, 0.5
_AGREE = 1e-9


@functools.lru_cache(maxsize=1)
def _commands() -> Any:
    from cauto_opt.analysis.trajectory import PlannerSettings, planning_space
    from cauto_opt.analysis.trajectory.planning import PassThrough, WaypointPath, plan_waypoints
    from cauto_opt.model.servo import pulse_widths_from_servo_angles, servo_angles_from_pulse_widths
    from cauto_opt.twin.replay import ServoCommands

    design = PRESETS["larmbot"]
    path = WaypointPath(np.radians([[0.0, 0.0], [10.0, 0.0], [0.0, 0.0]]))
    settings = PlannerSettings(rate_hz=100.0, pass_through=PassThrough.STOP, speed_fraction=1.0, check_tensions=False)
    tr = plan_waypoints(planning_space(design), path, settings).trajectory
    t = np.asarray(tr.time_s, float)
    angles = servo_angles_from_pulse_widths(design, pulse_widths_from_servo_angles(design, np.asarray(tr.servo_angles_rad, float), quantise=True))
    return ServoCommands(time_s=t - t[0], angles_rad=np.clip(angles, 0.0, math.radians(design.servo_range_deg)), source="bench")


def _setup(settle_s: float) -> dict[str, Any]:
    """Twin, initial state and per-step set points exactly as :func:`replay` builds them."""
    import mujoco

    from cauto_opt.twin.engine import Twin
    from cauto_opt.twin.replay import _TIME_TOL_S, slew_limited, start_at_rest

    design = PRESETS["larmbot"].replace(vertebra_count=VERTEBRAE)
    cmd = _commands()
    twin = Twin(design)
    m, d = twin.model, twin.data
    ctrl_all, _ = start_at_rest(design, twin, cmd.angles_rad)
    dt = float(m.opt.timestep)
    n_steps = int(math.floor((float(cmd.time_s[-1]) + settle_s) / dt + 1e-9))
    step_cmd = np.searchsorted(cmd.time_s, np.arange(n_steps + 1) * dt + _TIME_TOL_S, side="right") - 1
    step_ctrl = slew_limited(ctrl_all[step_cmd[:-1]], ctrl_all[0], design.servo_max_velocity_rad_s * design.spool_radius_m * dt)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state0, spec)
    return {"design": design, "commands": cmd, "twin": twin, "state0": state0, "ctrl": step_ctrl, "spec": spec, "settle_s": settle_s}


def _rollout(s: dict[str, Any]) -> np.ndarray:
    from mujoco import rollout

    m, d = s["twin"].model, s["twin"].data
    _, sens = rollout.rollout(m, d, s["state0"][None, :], s["ctrl"][None, :, :])
    return sens[0]


def _python_loop(s: dict[str, Any]) -> np.ndarray:
    """What a user would write: set the control, step, copy the sensors, once per 1 ms step."""
    import mujoco

    m, d = s["twin"].model, s["twin"].data
    mujoco.mj_setState(m, d, s["state0"], s["spec"])
    ctrl = s["ctrl"]
    out = np.empty((ctrl.shape[0], m.nsensordata))
    for k in range(ctrl.shape[0]):
        d.ctrl[:] = ctrl[k]
        mujoco.mj_step(m, d)
        out[k] = d.sensordata
    return out


def bench_replay_steps(quick: bool) -> BenchResult:
    """Batched stepping of the replay vs a per-step Python ``mj_step`` loop (N = 8, 1 ms steps)."""
    s = _setup(_SETTLE_S_QUICK if quick else _SETTLE_S)
    n = int(s["ctrl"].shape[0])
    repeat = 3 if quick else 5
    ours = time_per_item(lambda: _rollout(s), n, repeat)
    base = time_per_item(lambda: _python_loop(s), n, repeat)
    a, b = _rollout(s), _python_loop(s)
    agree = bool(a.shape == b.shape and np.all(np.isfinite(a)) and np.max(np.abs(a - b)) <= _AGREE)
    return BenchResult(
        ours, base, agree, n,
        f"per-step Python loop of mj_step with sensordata copied (N = {VERTEBRAE}, 1 ms steps, 1 core); "
        f"real-time budget {REALTIME_BUDGET_US:g} us/step: ours {REALTIME_BUDGET_US / ours:.0f}x, loop {REALTIME_BUDGET_US / base:.0f}x real time",
    )  # fmt: skip


def bench_replay_realtime(quick: bool) -> BenchResult:
    """The whole twin replay (summary included) per simulated ms vs the real-time budget."""
    from cauto_opt.twin.replay import log_header, replay

    s = _setup(_SETTLE_S_QUICK if quick else _SETTLE_S)
    design, cmd, twin, settle = s["design"], s["commands"], s["twin"], s["settle_s"]
    n = int(s["ctrl"].shape[0])
    ours = time_per_item(lambda: replay(design, cmd, settle_s=settle, twin=twin), n, 3 if quick else 5)
    res = replay(design, cmd, settle_s=settle, twin=twin)
    loop = _python_loop(s)
    adr = {k: twin._sensor[k][0] for k in ("top_pos", "servo1_force")}
    nt = design.n_tendons
    hdr = log_header(nt)
    # mj_step evaluates the sensors before it integrates: the loop's row k is the state at t_k, the
    # replay log's row k (its last row, the state after the last step, has no loop row)
    tip_log = res.log[:-1, [hdr.index(c) for c in ("tip_x_mm", "tip_y_mm", "tip_z_mm")]]
    ten_log = res.log[:-1, [hdr.index(f"tension{i + 1}_N") for i in range(nt)]]
    tip_loop = 1e3 * loop[:, adr["top_pos"] : adr["top_pos"] + 3]
    ten_loop = np.maximum(-loop[:, adr["servo1_force"] : adr["servo1_force"] + nt], 0.0)
    agree = bool(
        tip_log.shape == tip_loop.shape
        and np.max(np.abs(tip_log - tip_loop)) <= _AGREE
        and np.max(np.abs(ten_log - ten_loop)) <= _AGREE
    )
    return BenchResult(
        ours, REALTIME_BUDGET_US, agree, n,
        f"real-time budget ({REALTIME_BUDGET_US:g} us of wall per simulated 1 ms step): speedup = real-time factor of the "
        f"whole replay incl. summary (N = {VERTEBRAE}, {n / 1000:g} s simulated); agree = its log's tip and tensions equal the Python mj_step loop's",
    )  # fmt: skip


@functools.lru_cache(maxsize=1)
def _experiment_commands() -> Any:
    """The experiment path's servo CSV exactly as ``cauto-opt trajectory --path experiment --csv`` writes
    it (the default request, the library call the command makes), read back as the replay reads it."""
    import tempfile
    from pathlib import Path

    from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST, plan_request
    from cauto_opt.drive.formats import write_servo_csv
    from cauto_opt.twin.replay import read_servo_csv

    plan = plan_request(PRESETS["larmbot"], DEFAULT_REQUEST)
    with tempfile.TemporaryDirectory() as tmp:
        csv_path = write_servo_csv(Path(tmp) / "exp.csv", plan.result.trajectory)
        return read_servo_csv(PRESETS["larmbot"], csv_path)


def _cpu_per_step(fn: Any, steps: int, repeat: int) -> tuple[float, Any]:
    import time

    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t0)
    return 1e6 * best / steps, out


def bench_replay_experiment(quick: bool) -> BenchResult:
    """The whole replay of the experiment path (log and summary) per simulated ms vs the real-time budget."""
    from cauto_opt.twin.engine import Twin
    from cauto_opt.twin.replay import SETTLE_S, replay

    design = PRESETS["larmbot"]
    cmd = _experiment_commands()
    twin = Twin(design)
    steps = int(math.floor((float(cmd.time_s[-1]) + SETTLE_S) / 1e-3 + 1e-9))
    repeat = 1 if quick else 3
    ours, res = _cpu_per_step(lambda: replay(design, cmd, twin=twin), steps, repeat)
    fast, res40 = _cpu_per_step(lambda: replay(design, cmd, twin=twin, plan_max_samples=40), steps, repeat)
    s = res.summary
    stop = s["stops"][-1] if s["stops"] else {}
    figures = [s["tracking_error_mm"]["max"], s["tracking_error_mm"]["rms"], s["dynamic_error_mm"]["max"], s["servo_power_peak_W"]]
    agree = bool(np.all(np.isfinite(figures)) and stop.get("amplitude_after_0p5s_mm") is not None and stop["amplitude_after_0p5s_mm"] < 0.1)
    tr, tr40 = s["tracking_error_mm"], res40.summary["tracking_error_mm"]
    return BenchResult(
        ours, REALTIME_BUDGET_US, agree, steps,
        f"real-time budget ({REALTIME_BUDGET_US:g} us of one core per simulated 1 ms step): speedup = real-time factor of the whole "
        f"replay (stepping, log, summary) of the experiment path, {steps / 1000:g} s simulated, N = {design.vertebra_count}, CPU time; "
        f"plan at every command ({tr['samples']}): tracking {tr['max']:.3f} mm max / {tr['rms']:.3f} mm RMS; with --plan-samples 40 "
        f"({tr40['samples']}): {fast:.1f} us/step = {REALTIME_BUDGET_US / fast:.1f}x real time, tracking {tr40['max']:.3f} / {tr40['rms']:.3f} mm",
    )  # fmt: skip


BENCHMARKS = {
    "twin_replay_steps": bench_replay_steps,
    "twin_replay_realtime": bench_replay_realtime,
    "twin_replay_experiment": bench_replay_experiment,
}
