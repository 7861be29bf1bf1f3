"""Report extra ``closed_loop``: closed against open loop on the paper's experiment path, with disturbances.

The commands are the scripted experiment's as the ``experiment_recording`` extra streams them: the
stick of :func:`cauto_opt.analysis.trajectory.joystick.experiment_stick_script` (push to the rim,
once around it, release) mapped to bending-vector targets by the stream's
:class:`~cauto_opt.analysis.trajectory.JoystickMapping` (its dead zone), at the stream's rate,
streamed by the streaming planner with the stream's shaper (:mod:`cauto_opt.cosim.closed_loop`'s
:func:`~cauto_opt.cosim.closed_loop.run_case`). The planning space has the pretension
``stream --closed-loop`` chooses for a stick (the worst stick motion's,
:func:`cauto_opt.analysis.trajectory.stick_pretension.stream_pretension`). The first command is
held :data:`STILL_S` (the controller's still phase), the path follows, then the centre is held
:data:`HOLD_S` (where the steady tilt is measured, over its last :data:`STEADY_WINDOW_S`).

Each case runs twice on the co-simulated board (the Python emulator of the board, seeded; the
same commands), with the tilt controller (:mod:`cauto_opt.control.tilt`, the stream's tuning rule
at the host's first bending mode) closed and open. The plant is the twin of a disturbed design
(:class:`~cauto_opt.cosim.closed_loop.DisturbedPlant`): nominal; carrying :data:`PAYLOAD_KG`;
on a base rolled :data:`BASE_ROLL_DEG`; with the bending stiffness :data:`STIFFNESS_FACTOR` times
the host's; all three; all three with :data:`STEP_KG` added to the carried body
:data:`STEP_AFTER_S` into the final hold; all three with the IMU's samples lost for
:data:`SENSOR_LOSS_S` halfway round the rim (the loop falls back to open loop, holds its
correction and closes again); all three with the seeded accelerometer's zero-g offset
(:data:`BIAS_SCALE` times the drawn one), uncalibrated, and calibrated by the stream's start-up
routine (:class:`cauto_opt.control.imu_calibration.OffsetCalibration`, after the still phase, open
and closed loop alike). Open loop the sensor's loss and offset change nothing, so those cases' open
runs are the all-three case's (run once).

Written: ``<results directory>/closed_loop/series.npz`` (per case and loop, the plant's steps on
the run's clock, later than the schedule by the offset calibration's routine where it ran: the
time, and as float32 the tilt error against the reference in force and the tendon tensions) and
the typed :class:`~cauto_opt.study.artifacts.ClosedLoopComparison` with each case's figures.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.progress import NO_PHASES, Phases
from cauto_opt.study.artifacts import ClosedLoopCase, ClosedLoopComparison, ClosedLoopRun
from cauto_opt.study.experiment_extra import DEAD_ZONE, RATE_HZ, STILL_S

__all__ = ["CASES", "CLOSED_LOOP_DIR", "SERIES_NAME", "CaseSpec", "closed_loop_comparison"]

#: Subdirectory of the results directory with the per-case series.
CLOSED_LOOP_DIR = "closed_loop"
SERIES_NAME = "series.npz"
#: Loops of the scripted stick (the stream's experiment makes 4; one shows every move of the path).
REPETITIONS = 1
#: Held at the centre after the path [s]; the steady tilt is measured over its last STEADY_WINDOW_S.
HOLD_S = 5.0
STEADY_WINDOW_S = 0.5
#: The disturbances: carried mass [kg] (the preset assumes 0.8), base roll [deg], bending stiffness factor.
PAYLOAD_KG = 1.2
BASE_ROLL_DEG = 5.0
STIFFNESS_FACTOR = 0.8
#: Payload step [kg], this long after the path's end (into the final hold) [s].
STEP_KG = 0.3
STEP_AFTER_S = 3.0
#: The accelerometer offset of the offset cases: the seeded sensor's drawn zero-g offset times this.
BIAS_SCALE = 1.0
#: Sensor loss: samples dropped for this long [s], from this far into the rim loop [s].
SENSOR_LOSS_S = 0.5
SENSOR_LOSS_AFTER_S = 1.5
#: The goals: held tilt within [deg] of the reference; a step back within the goal in [s].
TILT_GOAL_DEG = 0.2
STEP_GOAL_S = 1.0
SEED = 0
#: Residual sway: over this long after the reference stops [s].
SWAY_WINDOW_S = 1.0


@dataclass(frozen=True)
class CaseSpec:
    """One case: the plant's disturbances and the faults of the run."""

    name: str
    label: str
    payload: bool = False
    base_roll: bool = False
    soft: bool = False
    step: bool = False
    sensor_loss: bool = False
    bias: bool = False
    calibrated: bool = False

    def plant_design(self, design: Design) -> Design:
        kw: dict[str, float] = {}
        if self.payload:
            kw["carried_mass_kg"] = PAYLOAD_KG
        if self.soft:
            kw["bending_stiffness_Nm_per_rad"] = STIFFNESS_FACTOR * design.bending_stiffness_Nm_per_rad
        return design.replace(**kw) if kw else design

    def plant_summary(self, design: Design) -> dict[str, Any]:
        d = self.plant_design(design)
        return {"carried_mass_kg": d.carried_mass_kg, "bending_stiffness_Nm_per_rad": d.bending_stiffness_Nm_per_rad,
                "bending_stiffness_factor": STIFFNESS_FACTOR if self.soft else 1.0,
                "base_roll_deg": BASE_ROLL_DEG if self.base_roll else 0.0}  # fmt: skip


#: The cases, in the report's order.
CASES = (
    CaseSpec("nominal", "nominal plant"),
    CaseSpec("payload", f"{PAYLOAD_KG:g} kg carried", payload=True),
    CaseSpec("base_roll", f"base rolled {BASE_ROLL_DEG:g} deg", base_roll=True),
    CaseSpec("soft", f"k_b {round(100 * (1 - STIFFNESS_FACTOR)):d} % low", soft=True),
    CaseSpec("combined", "all three", payload=True, base_roll=True, soft=True),
    CaseSpec("combined_step", f"all three, +{STEP_KG:g} kg step", payload=True, base_roll=True, soft=True, step=True),
    CaseSpec("sensor_loss", f"all three, IMU lost {SENSOR_LOSS_S:g} s", payload=True, base_roll=True, soft=True, sensor_loss=True),
    CaseSpec("bias", "all three, accelerometer offset", payload=True, base_roll=True, soft=True, bias=True),
    CaseSpec("bias_calibrated", "all three, offset calibrated at start-up", payload=True, base_roll=True, soft=True, bias=True,
             calibrated=True),
)
#: The names the study runs (a test may run fewer).
CASE_NAMES = tuple(c.name for c in CASES)
#: Pretension of the planning space [N]; None: the stream's choice for a stick (module docstring).
PRETENSION_N: float | None = None


def _shaper_for(rate_hz: float):
    from cauto_opt.analysis.trajectory.shaping import shaper_for
    from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST as D

    return lambda space: shaper_for(space, D.shaping, (0.0, 0.0), D.mode_hz, D.mode_damping, rate_hz)


def _space(design: Design, pretension_N: float | None, shaper_for: Any) -> tuple[Any, dict[str, Any]]:
    """The planning space and what chose its pretension."""
    from cauto_opt.analysis.trajectory import planning_space
    from cauto_opt.analysis.trajectory.commands import StaticsSettings

    if pretension_N is None:
        from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension

        taut = stream_pretension(design, RATE_HZ, 1.0, shaper_for=shaper_for)
        return taut.space, {**taut.summary(), "pretension_choice": "worst stick motion at speed fraction 1 (as stream --closed-loop)"}
    space = planning_space(design, StaticsSettings(pretension_N=float(pretension_N)))
    return space, {"pretension_N": float(pretension_N), "pretension_choice": "given"}


def _recovery_s(t: np.ndarray, err: np.ndarray, t_from: float, goal: float) -> float | None:
    """Time after ``t_from`` from which the error stays within ``goal`` to the end (0: never above
    it; None: not back within it)."""
    sel = t >= t_from
    above = np.nonzero(err[sel] > goal)[0]
    if above.size == 0:
        return 0.0
    last = int(above[-1])
    ts = t[sel]
    return None if last + 1 >= ts.size else float(ts[last + 1] - t_from)


def _run_summary(r: Any, steady: tuple[float, float], step_time: float | None, mode_hz: float, on_rim: Any,
                 off: float = 0.0) -> ClosedLoopRun:  # fmt: skip
    """The run's figures; ``off``: how much later than the schedule the run's times are after its
    still phase (the offset calibration's routine ran there)."""
    t = r.truth_time
    err = r.tilt_error_deg()
    steady = (steady[0] + off, steady[1] + off)
    step_time = None if step_time is None else step_time + off
    w = r.window(*steady)
    ref_moves = np.nonzero(np.any(np.abs(np.diff(r.u_ref, axis=0)) > 0.0, axis=1))[0]
    t_stop = float(r.time_s[ref_moves[-1] + 1]) if ref_moves.size else 0.0
    sway = r.sway_after_m(t_stop, mode_hz, SWAY_WINDOW_S)
    rim = on_rim(t - off)
    # after the path: from the reference's stop to the step (or the end)
    upto = t < step_time if step_time is not None else np.ones(t.shape, bool)
    settle = _recovery_s(t[upto], err[upto], t_stop, TILT_GOAL_DEG)
    after_path = err[upto & (t >= t_stop)]
    step_max = rec = before = None
    if step_time is not None:
        after = t >= step_time
        step_max = float(err[after].max())
        before = float(err[(t >= step_time - 0.5) & (t < step_time)].mean())
        rec = _recovery_s(t, err, step_time, TILT_GOAL_DEG)
    counts = r.controller.get("cycles_by_status", {})
    return ClosedLoopRun(
        steady_error_max_deg=float(err[w].max()),
        steady_error_mean_deg=float(err[w].mean()),
        max_error_after_step_deg=step_max,
        error_before_step_deg=before,
        recovery_s=rec,
        rim_error_mean_deg=float(err[rim].mean()) if rim.any() else None,
        rim_error_max_deg=float(err[rim].max()) if rim.any() else None,
        max_error_after_path_deg=float(after_path.max()) if after_path.size else None,
        settle_after_path_s=settle,
        min_tension_N=r.min_tension_N(),
        max_tension_N=r.max_tension_N(),
        limit_violations=tuple(r.limit_violations()),
        residual_sway_mm=None if not math.isfinite(sway) else 1e3 * sway,
        reference_stop_s=t_stop,
        cycles_by_status={k: int(v) for k, v in counts.items() if v},
        link=r.link,
    )


def _shared(spec: CaseSpec, before: Sequence[str]) -> str | None:
    """The case run before whose open run this case's is (same plant, same commands)."""
    if spec.step or spec.calibrated:
        return None
    by_name = {c.name: c for c in CASES}
    key = (spec.payload, spec.base_roll, spec.soft)
    return next((n for n in before if not by_name[n].step and not by_name[n].calibrated
                 and (by_name[n].payload, by_name[n].base_roll, by_name[n].soft) == key), None)  # fmt: skip


def _fallback(r: Any, window: tuple[float, float], recover_s: float) -> dict[str, Any]:
    """The loop's fallback over a sensor loss: cycles lost, whether it closed again, the largest
    change of its correction (command minus reference) per cycle from the loss to its re-closing."""
    t = r.time_s
    lost = np.array([s == "sensor_lost" for s in r.status])
    c = r.u_cmd - r.u_ref
    dc = np.degrees(np.linalg.norm(np.diff(c, axis=0), axis=1))
    sel = (t[1:] >= window[0]) & (t[1:] <= window[1] + recover_s + 0.1)
    closed_again = [s for s in r.status[int(np.searchsorted(t, window[1] + recover_s + 0.1)):]]
    return {"window_s": list(window), "cycles_lost": int(lost.sum()),
            "first_lost_s": float(t[lost][0]) if lost.any() else None, "last_lost_s": float(t[lost][-1]) if lost.any() else None,
            "closed_again": bool(closed_again) and closed_again[-1] in ("closed", "saturated"),
            "correction_step_max_deg": float(dc[sel].max()) if sel.any() else None}  # fmt: skip


def closed_loop_comparison(design: Design, directory: str | Path, seed: int | None = None, backend: str = "python",
                           cases: Sequence[str] | None = None, hold_s: float | None = None, step_after_s: float | None = None,
                           repetitions: int | None = None, pretension_N: float | None = None,
                           phases: Phases = NO_PHASES) -> dict[str, Any]:  # fmt: skip
    """Run the cases (module docstring) closed and open loop, write their series into
    ``directory/closed_loop/series.npz`` and return the stored
    :class:`~cauto_opt.study.artifacts.ClosedLoopComparison` as JSON.

    Defaults from the module's constants: ``cases`` :data:`CASE_NAMES`, ``hold_s`` :data:`HOLD_S`,
    ``step_after_s`` :data:`STEP_AFTER_S`, ``repetitions`` :data:`REPETITIONS`, ``seed``
    :data:`SEED`, ``pretension_N`` :data:`PRETENSION_N` (None: the stream's choice).
    Phases: ``closed_loop_space`` (the pretension and the planning space) and one per case.

    Raises
    ------
    InputError
        An unknown case name, a hold too short for the step and its goal, or a run whose link failed.
    """
    from cauto_opt.analysis.trajectory import JoystickMapping
    from cauto_opt.analysis.trajectory.joystick import experiment_stick_script
    from cauto_opt.control.stream import controller_settings
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case

    names = tuple(CASE_NAMES if cases is None else cases)
    by_name = {c.name: c for c in CASES}
    for n in names:
        if n not in by_name:
            raise InputError("closed_loop.cases", n, f"one of {', '.join(by_name)}")
    hold = HOLD_S if hold_s is None else float(hold_s)
    step_after = STEP_AFTER_S if step_after_s is None else float(step_after_s)
    if not (math.isfinite(hold) and hold > STEADY_WINDOW_S):
        raise InputError("closed_loop.hold_s", hold_s, f"a hold longer than the steady window ({STEADY_WINDOW_S} s)")
    if not (0.0 < step_after and step_after + STEP_GOAL_S <= hold - STEADY_WINDOW_S):
        raise InputError("closed_loop.step_after_s", step_after_s,
                         f"a step time > 0 s leaving the step goal ({STEP_GOAL_S} s) and the steady window inside the hold ({hold} s)")
    reps = REPETITIONS if repetitions is None else int(repetitions)
    seed = SEED if seed is None else int(seed)
    pretension = PRETENSION_N if pretension_N is None else pretension_N
    directory = Path(directory)
    out_dir = directory / CLOSED_LOOP_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    shaper_for = _shaper_for(RATE_HZ)
    t0 = time.perf_counter()
    with phases.phase("closed_loop_space", "closed loop: the stream's pretension and planning space"):
        space, pret = _space(design, pretension, shaper_for)
        shaper = shaper_for(space)
    timings["space_s"] = time.perf_counter() - t0
    settings = controller_settings(design, RATE_HZ, STILL_S)
    sticks = experiment_stick_script(RATE_HZ, repetitions=reps)
    targets_uv = JoystickMapping(space, dead_zone=DEAD_ZONE).targets(sticks)
    # the first command (the centre) is held the controller's still phase, then one target per cycle
    targets = [(STILL_S + k / RATE_HZ, float(x), float(y)) for k, (x, y) in enumerate(targets_uv)]
    path_end = STILL_S + len(targets_uv) / RATE_HZ
    duration = path_end + hold
    steady = (duration - STEADY_WINDOW_S, duration)
    step_time = path_end + step_after
    at_rim = np.hypot(sticks[:, 0], sticks[:, 1]) >= 1.0
    rim_start = STILL_S + int(np.argmax(at_rim)) / RATE_HZ

    def on_rim(t: np.ndarray) -> np.ndarray:
        """Whether the stick is on the rim (full deflection) at the times ``t``."""
        k = np.floor((np.asarray(t) - STILL_S) * RATE_HZ + 1e-9).astype(int)
        inside = (k >= 0) & (k < at_rim.size)
        return inside & at_rim[np.clip(k, 0, at_rim.size - 1)]

    loss = (rim_start + SENSOR_LOSS_AFTER_S, rim_start + SENSOR_LOSS_AFTER_S + SENSOR_LOSS_S)
    series: dict[str, np.ndarray] = {}
    results: list[ClosedLoopCase] = []
    open_runs: dict[tuple[bool, bool, bool], tuple[ClosedLoopRun, np.ndarray, np.ndarray, np.ndarray]] = {}
    backend_used = ""
    controller: dict[str, Any] = {}
    for name in names:
        spec = by_name[name]
        plant_d = spec.plant_design(design)
        roll = BASE_ROLL_DEG if spec.base_roll else 0.0
        st = step_time if spec.step else None
        fallback = None
        sensor: dict[str, Any] = {"bias_scale": BIAS_SCALE if spec.bias else 0.0}
        if spec.bias:  # the offset the seeded sensor draws (the same seed: the same device)
            from cauto_opt.drive.sensors import SensorSuite

            sensor["offset_m_s2"] = [float(v) for v in SensorSuite(seed=seed, imu=True, ina=True, bias_scale=BIAS_SCALE).mpu.acc_bias_m_s2]
        t0 = time.perf_counter()
        with phases.phase(f"closed_loop_{name}", f"closed loop: {spec.label}, closed and open"):
            runs: dict[str, ClosedLoopRun] = {}
            for closed in (True, False):
                key = (spec.payload, spec.base_roll, spec.soft)
                side = "closed" if closed else "open"
                if not closed and not spec.step and not spec.calibrated and key in open_runs:  # open loop the sensor's loss changes nothing
                    runs[side], tt, ee, tens = open_runs[key]
                else:
                    plant = DisturbedPlant(plant_d, base_roll_deg=roll, step_time_s=st, step_kg=STEP_KG if spec.step else 0.0)
                    extra_kw: dict[str, Any] = {}
                    if spec.calibrated:  # the stream's start-up routine (stream --closed-loop runs it by default)
                        from cauto_opt.control.imu_calibration import OffsetCalibrationSettings

                        extra_kw["calibration"] = OffsetCalibrationSettings()
                    r = run_case(host_design=design, plant=plant, targets=targets, duration_s=duration, closed=closed,
                                 settings=settings, space=space, shaper=shaper, backend=backend, seed=seed,
                                 bias_scale=BIAS_SCALE if spec.bias else 0.0,
                                 sensor_fault=(*loss, "stop") if spec.sensor_loss and closed else None, **extra_kw)  # fmt: skip
                    if r.link != "completed":
                        raise InputError("closed_loop", f"case {name} ({side} loop): link {r.link}", f"a run that completes ({r.message})")
                    backend_used = r.backend
                    if closed and not controller:
                        controller = {"settings": r.controller.get("settings"), "margins": r.controller.get("margins")}
                    off = float(r.extra.get("schedule_offset_s") or 0.0)
                    runs[side] = _run_summary(r, steady, st, settings.mode_hz, on_rim, off)
                    tt, ee, tens = r.truth_time, r.tilt_error_deg(), r.tensions()
                    if spec.calibrated:  # the routine runs after the still phase: its own tensions
                        inside = (tt >= STILL_S - 1e-9) & (tt < STILL_S + off - 1e-9)
                        sensor.setdefault("calibration_min_tension_N", {})[side] = float(tens[inside].min()) if inside.any() else None
                        sensor.setdefault("min_tension_after_calibration_N", {})[side] = float(tens[~inside].min())
                        sensor["calibration_s"] = off
                        if closed:
                            sensor["calibration"] = r.extra.get("calibration")
                    if not closed and not spec.step and not spec.calibrated:
                        open_runs[key] = (runs[side], tt, ee, tens)
                    if closed and spec.sensor_loss:
                        fallback = _fallback(r, loss, settings.recover_s)
                series[f"{name}__{side}__t"] = np.asarray(tt, float)
                series[f"{name}__{side}__tilt_error_deg"] = np.asarray(ee, np.float32)
                series[f"{name}__{side}__tension_N"] = np.asarray(tens, np.float32)
        timings[f"{name}_s"] = time.perf_counter() - t0
        results.append(ClosedLoopCase(name=name, label=spec.label, plant=spec.plant_summary(design),
                                      step_time_s=st, step_kg=STEP_KG if spec.step else 0.0,
                                      sensor_loss_s=loss if spec.sensor_loss else None,
                                      closed_loop=runs["closed"], open_loop=runs["open"],
                                      open_shared_with=_shared(spec, names[:names.index(name)]), sensor=sensor,
                                      fallback=fallback))  # fmt: skip
    path = out_dir / SERIES_NAME
    np.savez_compressed(path, **series)
    rel = path.resolve().relative_to(directory.resolve()).as_posix()
    board = ("the Python emulator of the board (cauto_opt.drive.emulator), deterministic for the seed"
             if backend_used == "python" else "the servo firmware on a simulated ATmega328P (simavr)")  # fmt: skip
    return ClosedLoopComparison(
        board=board,
        backend=backend_used,
        seed=seed,
        rate_hz=RATE_HZ,
        path=(f"the scripted experiment stick ({reps} loop{'s' if reps != 1 else ''}: push to the rim, once around it, release), "
              f"mapped by the stream's joystick mapping (dead zone {DEAD_ZONE:g}), shaped and jerk-limited by the streaming planner"),
        timeline={"still_s": STILL_S, "path_end_s": path_end, "rim_from_s": rim_start,
                  "rim_to_s": STILL_S + (int(np.nonzero(at_rim)[0][-1]) + 1) / RATE_HZ, "duration_s": duration, "steady_from_s": steady[0],
                  "steady_to_s": steady[1], "hold_s": hold},
        goals={"tilt_deg": TILT_GOAL_DEG, "step_s": STEP_GOAL_S, "tension_min_N": float(design.tension_min_N),
               "tension_max_N": float(design.tension_max_N)},
        pretension=pret,
        controller=controller,
        cases=tuple(results),
        series=rel,
        timings=timings,
    ).to_json()
