"""Replay of a servo command stream in the twin: what the torso does when the servos play it.

Input: the servo CSV that ``cauto-opt trajectory --csv`` writes (:mod:`cauto_opt.drive.formats`):
header ``time_s, servo1_deg..servoN_deg[, servo1_us..servoN_us]``, one row per command, time
strictly increasing. The servos get what the controller sends: the pulse widths (``servoN_us``;
without them the angles quantised to ``servo_pulse_resolution_us``), held constant until the next
row (zero-order hold at the command rate); each servo moves toward its command at most at its
velocity limit ``servo_max_velocity_rad_s`` (``slew=False``: jumps). Each servo is a pull-only, force-limited position
actuator on its tendon length (:mod:`cauto_opt.twin.mjcf`); MuJoCo steps at 1 ms
(``implicitfast``). The run starts at the twin's static equilibrium under the first command and
continues ``settle_s`` after the last one.

Log CSV (one row every ``log_every`` steps; calibration reads this format)
--------------------------------------------------------------------------
=================================  =======================================================================
column                             meaning
=================================  =======================================================================
``time_s``                         simulated time [s] (0 = first command)
``cmd1_deg`` .. ``cmdN_deg``       servo angle the servo is commanded (after pulse quantisation) [deg]
``servo1_deg`` .. ``servoN_deg``   simulated shaft angle: the set point (the command, approached at
                                   most at ``servo_max_velocity_rad_s``) minus the position-loop
                                   deflection ``tension * spool_radius / servo_stiffness`` [deg]
``roll_deg, pitch_deg, yaw_deg``   IMU orientation of {S} in {S0}, Z-Y-X (``R = Rz(yaw) Ry(pitch) Rx(roll)``) [deg]
``gyro_x/y/z_rad_s``               IMU angular velocity, IMU (= {S}) axes [rad/s]
``acc_x/y/z_m_s2``                 IMU specific force (accelerometer, reads +g up at rest), IMU axes [m/s^2]
``tension1_N`` .. ``tensionN_N``   tendon tensions [N] (0 when slack)
``tip_x_mm, tip_y_mm, tip_z_mm``   origin of {S} in {S0} [mm]
=================================  =======================================================================

Summary (:class:`ReplayResult` ``.summary``): tracking error of {S} against the project's
quasi-static plan (the slack-tendon forward statics of the commands, constant-curvature model,
:func:`cauto_opt.analysis.ik.forward_statics_from_servo_angles`) at the command instants (max and
RMS), the twin's own static offset from that plan at the last command (model difference, not
dynamics); at up to :data:`TWIN_STATIC_SAMPLES` command instants the distance of {S} from the
twin's own static equilibrium under the command (``dynamic_error_mm``: what the motion adds) and
of that equilibrium from the plan (``model_offset_mm``: vertebra chain vs single arc, servo
compliance); residual sway after each stop (the commands unchanged for at least ``min_stop_s``):
largest distance of {S} from the twin's static equilibrium under the held command, the same from
0.5 s after the stop on, and the dominant frequency (zero crossings of the largest deviation
component); fraction of steps each tendon is slack (tension < ``tension_min_N``), for the move and
the settling apart: ``move_end_s`` is the instant the commands stop changing (the end of the
planned motion; intermediate stops belong to the move), ``slack_fraction_moving`` counts the steps
from the start to it, ``slack_fraction_settling`` the steps after it (the held final command and
``settle_s``; None when there are none) and ``slack_fraction_whole_run`` all of them, so a longer
settle dilutes only the last; tension peaks; estimated mechanical servo power (``sum_i F_i`` times
the winding speed at the spool).
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.bound import bind_model
from cauto_opt.model.design import Design
from cauto_opt.model.orientation import euler_zyx_from_rotation
from cauto_opt.model.servo import (
    pulse_widths_from_servo_angles,
    servo_angles_from_pulse_widths,
    servo_angles_from_tendon_lengths,
    tendon_lengths_from_servo_angles,
)
from cauto_opt.twin.engine import SimulationError, Twin
from cauto_opt.twin.mjcf import servo_linear_stiffness_N_per_m, twin_spec
from cauto_opt.twin.statics import servo_held_equilibria, twin_statics

__all__ = ["ReplayResult", "ServoCommands", "log_header", "move_end_s", "read_servo_csv", "replay", "replay_figures",
           "slew_limited", "start_at_rest", "write_log_csv"]

#: Time after the last command that the run continues [s].
SETTLE_S = 2.0
#: Shortest unchanged-command interval that counts as a stop [s].
MIN_STOP_S = 0.2
#: Sway amplitudes are also reported from this time after a stop on [s].
LATE_SWAY_S = 0.5
#: Largest number of command samples the quasi-static plan is evaluated at (uniform stride above).
PLAN_MAX_SAMPLES = 2000
#: Number of command samples at which the twin's own static equilibrium is computed.
TWIN_STATIC_SAMPLES = 40
_TIME_TOL_S = 1e-9


def _rotations_from_quaternions(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions (w, x, y, z), shape (..., 4) -> (..., 3, 3)."""
    q = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)  # fmt: skip


@dataclass(frozen=True)
class ServoCommands:
    """A servo command stream as the servos receive it.

    Attributes
    ----------
    time_s : ndarray, shape (K,)
    angles_rad : ndarray, shape (K, n)
        Servo angles after pulse quantisation [rad].
    source : str
    """

    time_s: np.ndarray
    angles_rad: np.ndarray
    source: str = ""


def read_servo_csv(design: Design, path: str | Path) -> ServoCommands:
    """Read a servo CSV (see the module docstring); errors name the file, the line and the problem."""
    p = Path(path)
    src = str(p)
    n = design.n_tendons
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError("SERVO_CSV", src, f"a readable UTF-8 CSV file ({e.__class__.__name__})") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise InputError("SERVO_CSV", src, "a CSV with a header line")
    header = [h.strip() for h in rows[0]]
    deg_cols = [f"servo{i + 1}_deg" for i in range(n)]
    us_cols = [f"servo{i + 1}_us" for i in range(n)]
    if header[:1] != ["time_s"] or not set(deg_cols) <= set(header):
        raise InputError(f"{src}: line 1 (header)", ",".join(header), f"time_s, {', '.join(deg_cols)}[, {', '.join(us_cols)}]")
    use_us = set(us_cols) <= set(header)
    cols = [header.index(c) for c in (["time_s"] + (us_cols if use_us else deg_cols))]
    values = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise InputError(f"{src}: line {lineno}", ",".join(row), f"{len(header)} values as the header")
        try:
            vals = [float(row[c]) for c in cols]
        except ValueError:
            raise InputError(f"{src}: line {lineno}", ",".join(row), "numbers") from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"{src}: line {lineno}", ",".join(row), "finite numbers")
        if values and vals[0] <= values[-1][0] + _TIME_TOL_S:
            raise InputError(f"{src}: line {lineno}", row[cols[0]], f"a time_s > {values[-1][0]} (strictly increasing)")
        if use_us:
            lo, hi = design.servo_pulse_min_us, design.servo_pulse_max_us
            bad = [v for v in vals[1:] if not lo - 1e-9 <= v <= hi + 1e-9]
            if bad:
                raise InputError(f"{src}: line {lineno}", bad[0], f"a pulse width in [{lo:g}, {hi:g}] us")
        else:
            bad = [v for v in vals[1:] if not -1e-9 <= v <= design.servo_range_deg + 1e-9]
            if bad:
                raise InputError(f"{src}: line {lineno}", bad[0], f"a servo angle in [0, {design.servo_range_deg:g}] deg")
        values.append(vals)
    if not values:
        raise InputError("SERVO_CSV", src, "at least one command row")
    arr = np.array(values)
    if use_us:
        angles = servo_angles_from_pulse_widths(design, arr[:, 1:])
    else:
        angles = servo_angles_from_pulse_widths(design, pulse_widths_from_servo_angles(design, np.radians(arr[:, 1:]), quantise=True))
    angles = np.clip(angles, 0.0, math.radians(design.servo_range_deg))
    return ServoCommands(time_s=arr[:, 0] - arr[0, 0], angles_rad=angles, source=src)


def log_header(n: int) -> list[str]:
    """Columns of the replay log CSV."""
    cols = ["time_s", *[f"cmd{i + 1}_deg" for i in range(n)], *[f"servo{i + 1}_deg" for i in range(n)]]
    cols += ["roll_deg", "pitch_deg", "yaw_deg", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s"]
    cols += ["acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2", *[f"tension{i + 1}_N" for i in range(n)]]
    return cols + ["tip_x_mm", "tip_y_mm", "tip_z_mm"]


@dataclass(frozen=True)
class ReplayResult:
    """Simulated samples (every ``log_every`` steps) and the summary.

    Attributes
    ----------
    log : ndarray, shape (S, len(log_header(n)))
        Rows of the log CSV (units as its columns).
    summary : dict
        JSON-ready figures (see the module docstring).
    """

    log: np.ndarray
    summary: dict[str, Any]
    n_tendons: int

    def column(self, name: str) -> np.ndarray:
        """One column of the log by name."""
        return self.log[:, log_header(self.n_tendons).index(name)]


def write_log_csv(path: str | Path, result: ReplayResult) -> Path:
    """Write the log (header + rows, fixed decimals) to ``path``."""
    p = Path(path)
    # one %-format per row (as csv.writer would write it: no quoting needed, CRLF line ends)
    fmt = "%.6f" + ",%.9g" * (result.log.shape[1] - 1)
    with p.open("w", newline="", encoding="utf-8") as f:
        f.write(",".join(log_header(result.n_tendons)) + "\r\n")
        f.write("".join(fmt % tuple(row) + "\r\n" for row in result.log.tolist()))
    return p


def _stops(t: np.ndarray, angles: np.ndarray, t_end: float, min_stop_s: float) -> list[tuple[int, float, float]]:
    """(command index, start, end) of every interval in which the commands do not change for >= min_stop_s."""
    change = np.concatenate([[True], np.any(angles[1:] != angles[:-1], axis=1)])
    starts = np.flatnonzero(change)
    out = []
    for j, k in enumerate(starts):
        end = t[starts[j + 1]] if j + 1 < starts.size else t_end
        if k == 0:
            continue  # the initial rest starts at equilibrium
        if end - t[k] >= min_stop_s - _TIME_TOL_S:
            out.append((int(k), float(t[k]), float(end)))
    return out


def slew_limited(target: np.ndarray, start: np.ndarray, max_step: float) -> np.ndarray:
    """Per-step commands that follow ``target`` (steps, n) from ``start`` by at most ``max_step`` per step.

    Step k moves by ``clip(target_k - current, -max_step, max_step)``. The target is piecewise
    constant (held commands), so each run of equal rows is done at once: ``j`` steps into a run the
    command has moved ``min(j max_step, |target - start of run|)`` toward it.
    """
    target = np.asarray(target, float)
    out = np.empty_like(target)
    cur = np.array(start, float)
    if target.shape[0] == 0:
        return out
    change = np.flatnonzero(np.any(target[1:] != target[:-1], axis=1)) + 1
    bounds = np.concatenate([[0], change, [target.shape[0]]])
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        goal = target[a]
        gap = goal - cur
        moved = np.minimum(np.arange(1, b - a + 1)[:, None] * max_step, np.abs(gap)[None, :])
        seg = cur + np.sign(gap) * moved
        seg = np.where(moved >= np.abs(gap), goal, seg)  # arrived: exactly on the command
        out[a:b] = seg
        cur = seg[-1]
    return out


def _frequency(t: np.ndarray, dev: np.ndarray) -> float | None:
    comp = dev[:, int(np.argmax(np.var(dev, axis=0)))]
    x = comp - np.mean(comp)
    s = np.signbit(x)
    idx = np.flatnonzero(s[1:] != s[:-1])
    if idx.size < 3:
        return None
    # linear interpolation of the crossing instants
    tc = t[idx] - x[idx] * (t[idx + 1] - t[idx]) / (x[idx + 1] - x[idx])
    return float((idx.size - 1) / (2.0 * (tc[-1] - tc[0])))


def start_at_rest(design: Design, twin: Any, angles_rad: np.ndarray) -> tuple[np.ndarray, Any]:
    """Put the twin at its static equilibrium under the first servo command, servos on.

    Parameters
    ----------
    angles_rad : ndarray, shape (k, n)
        The servo commands [rad]; the first row holds the start.

    Returns
    -------
    ctrl : ndarray, shape (k, n)
        The commanded tendon lengths of every row [m] (the actuators' ``ctrl``).
    equilibrium
        The twin's statics result at the start (:func:`~cauto_opt.twin.statics.twin_statics`).
    """
    import mujoco

    m, d = twin.model, twin.data
    ctrl_all = tendon_lengths_from_servo_angles(design, angles_rad)
    st0 = twin_statics(design, servo_angles_rad=angles_rad[0], twin=twin)
    mujoco.mj_resetData(m, d)
    twin.set_actuation(True)
    d.qpos[:] = st0.q
    d.ctrl[:] = ctrl_all[0]
    mujoco.mj_forward(m, d)
    return ctrl_all, st0


def replay(
    design: Design,
    commands: ServoCommands,
    payload_kg: float | None = None,
    settle_s: float = SETTLE_S,
    min_stop_s: float = MIN_STOP_S,
    log_every: int = 1,
    twin: Twin | None = None,
    slew: bool = True,
    plan_max_samples: int = PLAN_MAX_SAMPLES,
) -> ReplayResult:
    """Play ``commands`` in the twin (see the module docstring).

    With ``slew`` (default) each servo moves toward its held command at most at
    ``servo_max_velocity_rad_s`` (a position servo slews to a new set point, it does not jump);
    without it the commanded tendon length jumps at every command (pure zero-order hold), which at
    100 Hz and full servo speed kicks the tendons with steps of about 10 N.

    ``plan_max_samples`` caps the command instants at which the quasi-static plan is solved (a
    uniform stride above it; ``tracking_error_mm.samples`` reports the count). The plan's slack
    statics cost a few ms per distinct command and dominate the replay of a long stream; a small cap
    trades the tracking error's sampling for speed (the rest of the summary does not depend on it).

    Raises
    ------
    SimulationError
        MuJoCo reported a numerical problem.
    """
    import mujoco
    from mujoco import rollout

    if not (math.isfinite(settle_s) and settle_s >= 0.0):
        raise InputError("--settle-s", settle_s, "a time >= 0 s")
    if int(log_every) != log_every or log_every < 1:
        raise InputError("--log-every", log_every, "an integer >= 1")
    if int(plan_max_samples) != plan_max_samples or plan_max_samples < 2:
        raise InputError("--plan-samples", plan_max_samples, "an integer >= 2")
    twin = twin or Twin(design, twin_spec(design, payload_kg=payload_kg))
    m, d = twin.model, twin.data
    n = design.n_tendons
    t_cmd, ang = commands.time_s, commands.angles_rad
    k_lin = servo_linear_stiffness_N_per_m(design)
    ctrl_all, st0 = start_at_rest(design, twin, ang)

    dt = float(m.opt.timestep)
    t_end = float(t_cmd[-1]) + float(settle_s)
    n_steps = int(math.floor(t_end / dt + 1e-9))
    adr = {k: twin._sensor[k][0] for k in ("imu_quat", "imu_gyro", "imu_acc", "top_pos", "servo1_force")}
    # the command in force at t_r = r dt (and during the step from t_r to t_(r+1)) is the last one
    # with time <= t_r
    step_cmd = np.searchsorted(t_cmd, np.arange(n_steps + 1) * dt + _TIME_TOL_S, side="right") - 1
    step_ctrl = ctrl_all[step_cmd[:-1]]
    if slew and n_steps:
        step_ctrl = slew_limited(step_ctrl, ctrl_all[0], design.servo_max_velocity_rad_s * design.spool_radius_m * dt)
    warn_ids = [int(getattr(mujoco.mjtWarning, w)) for w in ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state0, spec)
    sens0 = np.array(d.sensordata)
    messages: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(messages.append)  # MuJoCo would write MUJOCO_LOG.TXT into the cwd
    wall0 = time.perf_counter()
    try:
        if n_steps:
            states, sens_run = rollout.rollout(m, d, state0[None, :], step_ctrl[None, :, :])
            states, sens_run = states[0], sens_run[0]
        else:
            states, sens_run = np.empty((0, state0.size)), np.empty((0, sens0.size))
    finally:
        mujoco.set_mju_user_warning(previous)
    wall = time.perf_counter() - wall0
    # MuJoCo resets the state on a blow-up and only warns: the warnings, non-finite values and the
    # clock (which restarts at 0 after a reset) all reveal it
    times = states[:, 0] if n_steps else np.empty(0)
    expected = np.arange(1, n_steps + 1) * dt
    if any(d.warning[w].number for w in warn_ids) or not np.all(np.isfinite(sens_run)) or not np.allclose(times, expected, atol=1e-9):
        bad = np.flatnonzero(~np.isclose(times, expected, atol=1e-9) | ~np.all(np.isfinite(sens_run), axis=1))
        at = f"t = {expected[bad[0]]:.4f} s" if bad.size else "some step"
        why = f" ({messages[0].strip()})" if messages else ""
        raise SimulationError(f"MuJoCo blew up at {at} of the replay{why}; it resets the state, so nothing after it is valid")
    # rollout's sensor values of a step are those of the state it starts from (t_r, with the step's
    # control); the state after the last step is evaluated here, so row r of every sensor is the
    # state at t_r = r dt under the set point held from t_r on
    if n_steps:
        mujoco.mj_setState(m, d, states[-1], spec)
        d.ctrl[:] = step_ctrl[-1]
        mujoco.mj_forward(m, d)
        sens = np.vstack([sens_run, np.array(d.sensordata)[None, :]])
    else:
        sens = sens0[None, :]
    force = sens[:, adr["servo1_force"] : adr["servo1_force"] + n]

    tension_steps = np.maximum(-force, 0.0) + 0.0
    rows = np.arange(0, n_steps + 1, log_every)
    quat = sens[rows, adr["imu_quat"] : adr["imu_quat"] + 4]
    rot = _rotations_from_quaternions(quat)
    # tendon length the servo holds from each instant on (the last instant keeps the last one)
    setpoint = np.vstack([step_ctrl, step_ctrl[-1:]]) if n_steps else ctrl_all[:1]
    shaft = servo_angles_from_tendon_lengths(design, setpoint[rows] + tension_steps[rows] / k_lin)
    log = np.column_stack([
        rows * dt, np.degrees(ang[step_cmd[rows]]), np.degrees(shaft), np.degrees(euler_zyx_from_rotation(rot)),
        sens[rows, adr["imu_gyro"] : adr["imu_gyro"] + 3], sens[rows, adr["imu_acc"] : adr["imu_acc"] + 3],
        tension_steps[rows], 1e3 * sens[rows, adr["top_pos"] : adr["top_pos"] + 3],
    ])  # fmt: skip

    summary = _summary(design, twin, commands, log, tension_steps, setpoint, dt, log_every, t_end, min_stop_s, payload_kg, st0, int(plan_max_samples))
    summary["servo_slew"] = bool(slew)
    summary["wall_s"] = wall
    summary["realtime_factor"] = t_end / wall if wall > 0 else None
    return ReplayResult(log=log, summary=summary, n_tendons=n)


def move_end_s(commands: ServoCommands) -> float:
    """End of the planned motion: the instant the commands stop changing (0 if they never change) [s].

    It is the time of the first row of the final run of equal commands; earlier stops (the
    commands held for a while, then changing again) are part of the move.
    """
    ang = commands.angles_rad
    change = np.flatnonzero(np.any(ang[1:] != ang[:-1], axis=1))
    return float(commands.time_s[change[-1] + 1]) if change.size else 0.0


def _plan_positions(design: Design, angles: np.ndarray, payload_kg: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Quasi-static plan (project model) at the given commands: positions of {S} [m] and convergence."""
    from cauto_opt.analysis.ik import forward_statics_from_servo_angles
    from cauto_opt.model.kinematics import transform_from_bending_coordinates
    from cauto_opt.model.statics import Load

    cc = bind_model(design.replace(backbone_model="constant_curvature"))
    # each distinct command once (a held command repeats its row): the same equilibria, fewer solves
    distinct, inverse = np.unique(np.asarray(angles, float), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    res = forward_statics_from_servo_angles(cc, distinct, Load.from_design(cc.design, payload_kg=payload_kg))
    return transform_from_bending_coordinates(cc, res.bending_coordinates)[..., :3, 3][inverse], np.asarray(res.converged)[inverse]


def _summary(design, twin, commands, log, tension_steps, setpoint, dt, log_every, t_end, min_stop_s, payload_kg, st0,
             plan_max_samples: int = PLAN_MAX_SAMPLES) -> dict[str, Any]:  # fmt: skip
    n = design.n_tendons
    hdr = log_header(n)
    t_log = log[:, 0]
    tip = log[:, [hdr.index(c) for c in ("tip_x_mm", "tip_y_mm", "tip_z_mm")]] * 1e-3
    t_cmd, ang = commands.time_s, commands.angles_rad

    # tracking against the quasi-static plan at the command instants
    stride = max(1, int(math.ceil(t_cmd.size / plan_max_samples)))
    sel = np.unique(np.concatenate([np.arange(0, t_cmd.size, stride), [t_cmd.size - 1]]))
    plan, plan_ok = _plan_positions(design, ang[sel], payload_kg)
    rows = np.clip(np.round(t_cmd[sel] / (dt * log_every)).astype(int), 0, t_log.size - 1)
    err = np.linalg.norm(tip[rows] - plan, axis=1)
    # the twin's own quasi-static response at a subset: separates dynamics from model differences.
    # All the twin equilibria the summary needs (the subset, every stop, the last command) are one
    # path in time order, each solve started from the previous equilibrium with the stiffness carried
    # along (servo_held_equilibria); stability (stops, last command) is added where it is reported.
    sub = np.unique(np.linspace(0, sel.size - 1, min(sel.size, TWIN_STATIC_SAMPLES)).round().astype(int))
    stop_list = _stops(t_cmd, ang, t_end, min_stop_s)
    need = np.unique(np.concatenate([sel[sub], [k for k, _, _ in stop_list], [t_cmd.size - 1]]).astype(int))
    path = servo_held_equilibria(design, ang[need], twin, q0=st0.q)
    at = {int(k): i for i, k in enumerate(need)}
    eq_pos = {int(k): path.positions[i] for i, k in enumerate(need)}

    def stable_equilibrium(k: int) -> Any:
        return twin_statics(design, servo_angles_rad=ang[k], twin=twin, q0=path.q[at[k]])

    final_static = stable_equilibrium(t_cmd.size - 1)
    dyn_arr = np.array([np.linalg.norm(tip[rows[j]] - eq_pos[int(sel[j])]) for j in sub])
    off_arr = np.array([np.linalg.norm(eq_pos[int(sel[j])] - plan[j]) for j in sub])

    stops = []
    for k, t0, t1 in stop_list:
        eq = final_static if k == t_cmd.size - 1 else stable_equilibrium(k)
        w = (t_log >= t0 - 1e-12) & (t_log < t1 - 1e-12)
        dev = tip[w] - eq.position
        dist = np.linalg.norm(dev, axis=1)
        late = t_log[w] >= t0 + LATE_SWAY_S
        stops.append({
            "command_index": k, "start_s": t0, "duration_s": t1 - t0,
            "amplitude_mm": float(1e3 * np.max(dist)) if dist.size else None,
            "amplitude_after_0p5s_mm": float(1e3 * np.max(dist[late])) if np.any(late) else None,
            "frequency_Hz": _frequency(t_log[w], dev) if dist.size else None,
            "equilibrium_stable": bool(eq.stable),
        })  # fmt: skip

    slack = tension_steps < design.tension_min_N
    move_end = move_end_s(commands)
    moving = np.arange(tension_steps.shape[0]) * dt <= move_end + _TIME_TOL_S
    peak_step = np.argmax(tension_steps, axis=0)
    # mechanical power at the spools: F times the winding speed of the paid-out length l_cmd + F/k
    k_lin = servo_linear_stiffness_N_per_m(design)
    spool = setpoint + tension_steps / k_lin
    power = np.sum(tension_steps[1:] * -(np.diff(spool, axis=0) / dt), axis=1)
    intervals = np.diff(t_cmd)
    return {
        "design": design.name,
        "vertebrae": design.vertebra_count,
        "source": commands.source,
        "timestep_s": dt,
        "commands": int(t_cmd.size),
        "command_rate_Hz": float(1.0 / np.median(intervals)) if intervals.size else None,
        "command_duration_s": float(t_cmd[-1]),
        "simulated_s": t_end,
        "payload_kg": twin.spec.payload_kg,
        "initial_equilibrium_stable": bool(st0.stable),
        "tracking_error_mm": {"max": float(1e3 * np.max(err)), "rms": float(1e3 * np.sqrt(np.mean(err**2))),
                              "samples": int(sel.size), "plan_converged": bool(np.all(plan_ok))},  # fmt: skip
        "static_offset_mm": float(1e3 * np.linalg.norm(final_static.position - plan[-1])),
        "dynamic_error_mm": {"max": float(1e3 * np.max(dyn_arr)), "rms": float(1e3 * np.sqrt(np.mean(dyn_arr**2))),
                             "samples": int(sub.size)},  # fmt: skip
        "model_offset_mm": {"max": float(1e3 * np.max(off_arr)), "rms": float(1e3 * np.sqrt(np.mean(off_arr**2)))},
        "stops": stops,
        "move_end_s": move_end,
        "slack_fraction_moving": np.mean(slack[moving], axis=0).tolist(),
        "slack_fraction_settling": np.mean(slack[~moving], axis=0).tolist() if np.any(~moving) else None,
        "slack_fraction_whole_run": np.mean(slack, axis=0).tolist(),
        "tension_peak_N": np.max(tension_steps, axis=0).tolist(),
        "tension_peak_time_s": (peak_step * dt).tolist(),
        "tension_limit_N": design.tension_max_N,
        "at_tension_limit_fraction": np.mean(tension_steps >= design.tension_max_N * (1 - 1e-9), axis=0).tolist(),
        "servo_power_peak_W": float(np.max(np.abs(power))) if power.size else 0.0,
        "servo_power_mean_W": float(np.mean(np.maximum(power, 0.0))) if power.size else 0.0,
        "log_every_steps": int(log_every),
    }


def plot_replay(result: ReplayResult, design: Design, out_dir: str | Path) -> list[Path]:
    """``sway.png`` (tip position and IMU tilt over time) and ``tensions.png``, the figures of
    :func:`replay_figures`; returns the paths."""
    out = Path(out_dir)
    paths = []
    for stem, fig in replay_figures(result, design).items():
        paths.append(out / f"{stem}.png")
        fig.savefig(paths[-1], dpi=110)
    return paths


def replay_figures(result: ReplayResult, design: Design) -> dict[str, Any]:
    """The replay's figures, nothing written: ``{"sway": Figure, "tensions": Figure}`` (tip
    position, IMU tilt and gyro over time with the stops dashed; tendon tensions with their
    limits). The figures are not registered with pyplot (display them, or ``fig.savefig``)."""
    from matplotlib.figure import Figure

    n = result.n_tendons
    t = result.column("time_s")
    fig = Figure(figsize=(8, 7))
    axes = fig.subplots(3, 1, sharex=True)
    for c in ("tip_x_mm", "tip_y_mm"):
        axes[0].plot(t, result.column(c), label=c.removesuffix("_mm"))
    axes[0].set_ylabel("tip [mm]")
    axes[0].legend(loc="upper right")
    for c in ("roll_deg", "pitch_deg"):
        axes[1].plot(t, result.column(c), label=c.removesuffix("_deg"))
    axes[1].set_ylabel("IMU [deg]")
    axes[1].legend(loc="upper right")
    for c in ("gyro_x_rad_s", "gyro_y_rad_s"):
        axes[2].plot(t, result.column(c), label=c.removesuffix("_rad_s"))
    axes[2].set_ylabel("gyro [rad/s]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="upper right")
    for s in result.summary["stops"]:
        for ax in axes:
            ax.axvline(s["start_s"], color="0.6", lw=0.8, ls="--")
    fig.suptitle(f"Twin replay: sway of {{S}} (N = {design.vertebra_count}); dashed: stops")
    fig.tight_layout()
    sway = fig

    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    for i in range(n):
        ax.plot(t, result.column(f"tension{i + 1}_N"), label=f"tendon {i + 1}")
    ax.axhline(design.tension_min_N, color="k", lw=0.8, ls=":", label="tension_min")
    ax.axhline(design.tension_max_N, color="r", lw=0.8, ls=":", label="tension_max")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tension [N]")
    ax.legend(loc="upper right", ncol=3)
    ax.set_title("Twin replay: tendon tensions")
    fig.tight_layout()
    return {"sway": sway, "tensions": fig}

