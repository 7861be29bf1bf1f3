"""Closed against open loop in the co-simulation: the tilt controller (:mod:`cauto_opt.control.tilt`) on
the host, the board (the firmware under simavr, or the Python emulator) and a disturbed twin as plant.

The plant (:class:`DisturbedPlant`) is the twin of a plant design (its own payload and stiffness),
optionally on a **tilted base** (gravity turned in the base frame by a roll about x and a pitch about
y: the twin's ``gravity_m_s2``, so the twin's statics, its start at rest and the IMU's specific force
all see the tilted base) and with a **payload step** (mass added to the carried body at a given time,
its inertia scaled with it). Every plant step records the truth the goals are measured on: the top's
tilt relative to gravity (the IMU site's z axis against the up direction), its bending relative to
the base, the top's position, the tendon tensions and the servo set points.

:func:`run_case` streams a schedule of bending-vector targets through the streaming planner (shaped
and jerk-limited, as ``stream`` does) with the controller closed or open (the same reference, the
same feed-forward), optionally delaying the samples the controller sees by whole cycles (extra
latency) and dropping or corrupting them over a time window (sensor loss). :class:`CaseResult` holds
the per-cycle series and the figures: tilt error, slack, limits, residual sway.
"""

from __future__ import annotations

import contextlib
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cauto_opt.control.imu_calibration import OffsetCalibration, OffsetCalibrationSettings
from cauto_opt.control.tilt import ControllerSettings, TiltController
from cauto_opt.cosim.plant import TwinPlant
from cauto_opt.cosim.session import start_cosimulation
from cauto_opt.model.design import Design
from cauto_opt.twin.engine import Twin
from cauto_opt.twin.mjcf import STANDARD_GRAVITY_M_S2, twin_spec

__all__ = ["CaseResult", "DisturbedPlant", "base_gravity", "residual_sway_m", "run_case"]


def base_gravity(roll_deg: float = 0.0, pitch_deg: float = 0.0) -> np.ndarray:
    """Gravity in the base frame of a base rolled about its x axis then pitched about y [m/s^2]
    (``g_base = R^T (0, 0, -g)``, ``R = Ry(pitch) Rx(roll)``)."""
    r, p = math.radians(roll_deg), math.radians(pitch_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    return (ry @ rx).T @ np.array([0.0, 0.0, -STANDARD_GRAVITY_M_S2])


class DisturbedPlant(TwinPlant):
    """The twin of ``design`` on a tilted base, with an optional payload step (module docstring)."""

    def __init__(self, design: Design, base_roll_deg: float = 0.0, base_pitch_deg: float = 0.0,
                 payload_kg: float | None = None, step_time_s: float | None = None, step_kg: float = 0.0) -> None:  # fmt: skip
        gravity = base_gravity(base_roll_deg, base_pitch_deg)
        twin = Twin(design, twin_spec(design, payload_kg=payload_kg, gravity_m_s2=gravity))
        super().__init__(design, twin=twin)
        self.up = -gravity / np.linalg.norm(gravity)
        self.step_time_s, self.step_kg = step_time_s, float(step_kg)
        self._stepped = False
        self._site = self.model.site("imu").id
        self._carried = self.model.body("carried").id if step_kg else None
        self.truth: list[tuple[float, ...]] = []

    def _record(self) -> None:
        r = np.asarray(self.data.site_xmat[self._site]).reshape(3, 3)
        z = r[:, 2]
        # tilt relative to gravity as a bending vector: theta (cos phi, sin phi) of the up direction in {S}
        v = r.T @ self.up
        h = math.hypot(v[0], v[1])
        th = math.atan2(h, v[2])
        ug = (-th * v[0] / h, -th * v[1] / h) if h > 0 else (0.0, 0.0)
        hb = math.hypot(z[0], z[1])
        tb = math.atan2(hb, z[2])
        ub = (tb * z[0] / hb, tb * z[1] / hb) if hb > 0 else (0.0, 0.0)
        pos = np.asarray(self.data.site_xpos[self._site])
        self.truth.append((self.time_s, *ug, *ub, *pos, *self._tensions(), *self.setpoint_rad))

    def prepare(self, pulses_us: Any) -> None:
        super().prepare(pulses_us)
        self._record()

    def __call__(self, t_s: float, pulses_us: Any):
        if self._carried is not None and not self._stepped and t_s >= self.step_time_s:
            m = self.model
            old = float(m.body_mass[self._carried])
            m.body_mass[self._carried] = old + self.step_kg
            if old > 0:
                m.body_inertia[self._carried] *= (old + self.step_kg) / old
            self._stepped = True
        before = self.steps
        out = super().__call__(t_s, pulses_us)
        if self.steps != before:
            self._record()
        return out


def residual_sway_m(t: np.ndarray, pos: np.ndarray, mode_hz: float, t_from: float, window_s: float = 1.0) -> float:
    """Residual sway of the top after ``t_from`` [m]: the largest distance of its position from its
    moving average over one period of the mode (the oscillation about the slowly moving pose), over
    ``window_s``.

    The plant's steps need not be evenly spaced (the board's servos switch at their own pulse ends
    within a PWM frame): the positions are first interpolated onto a uniform grid at the finest
    step, so the average spans one period of time, not a number of samples."""
    period = 1.0 / mode_hz
    sel = (t >= t_from - period) & (t <= t_from + window_s + period)
    ts, ps = t[sel], pos[sel]
    if ts.size < 3:
        return math.nan
    steps = np.diff(ts)
    dt = float(np.min(steps[steps > 0]))
    grid = ts[0] + dt * np.arange(int(math.floor((ts[-1] - ts[0]) / dt + 1e-9)) + 1)
    ps = np.stack([np.interp(grid, ts, ps[:, i]) for i in range(3)], axis=1)
    ts = grid
    k = max(1, int(round(period / dt)))
    kern = np.ones(k) / k
    avg = np.stack([np.convolve(ps[:, i], kern, mode="same") for i in range(3)], axis=1)
    inner = (ts >= t_from) & (ts <= t_from + window_s)
    # away from the convolution's edges
    inner &= (ts >= ts[0] + period) & (ts <= ts[-1] - period)
    return float(np.max(np.linalg.norm(ps[inner] - avg[inner], axis=1))) if inner.any() else math.nan


@dataclass
class CaseResult:
    """Per-cycle series of one co-simulated case and its summary.

    Attributes
    ----------
    time_s : ndarray (K,)
        Host cycle times (simulated) [s].
    u_ref, u_cmd, u_meas, integrator : ndarray (K, 2)
        Reference, command, the controller's estimate and correction [rad].
    status : list of str
        The loop status per cycle.
    saturated : ndarray of bool (K,)
    truth : ndarray (M, 5 + 3 + 2n)
        The plant's steps (:class:`DisturbedPlant`): time, tilt vs gravity (2), bending vs base (2),
        top position (3), tensions (n), servo set points (n).
    link : str
        The link's outcome.
    """

    time_s: np.ndarray
    u_ref: np.ndarray
    u_cmd: np.ndarray
    u_meas: np.ndarray
    integrator: np.ndarray
    status: list[str]
    saturated: np.ndarray
    truth: np.ndarray
    link: str
    message: str
    backend: str
    controller: dict[str, Any]
    n: int
    design: Design
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def truth_time(self) -> np.ndarray:
        return self.truth[:, 0]

    def tilt_error_deg(self) -> np.ndarray:
        """At each plant step: the angle between the top's tilt relative to gravity and the reference
        in force (the last cycle's ``u_ref``) [deg]."""
        t = self.truth_time
        k = np.clip(np.searchsorted(self.time_s, t, side="right") - 1, 0, len(self.time_s) - 1)
        return np.degrees(np.linalg.norm(self.truth[:, 1:3] - self.u_ref[k], axis=1))

    def window(self, t0: float, t1: float) -> np.ndarray:
        t = self.truth_time
        return (t >= t0) & (t <= t1)

    def tensions(self) -> np.ndarray:
        return self.truth[:, 8:8 + self.n]

    def min_tension_N(self) -> float:
        return float(np.min(self.tensions()))

    def max_tension_N(self) -> float:
        return float(np.max(self.tensions()))

    def max_bending_deg(self) -> float:
        return float(np.degrees(np.max(np.linalg.norm(self.truth[:, 3:5], axis=1))))

    def limit_violations(self) -> list[str]:
        """Tension range, bending limit relative to the base, servo range and speed: what was violated."""
        d = self.design
        out = []
        if self.min_tension_N() <= 0.0:
            out.append(f"slack tendon (min tension {self.min_tension_N():.3f} N)")
        if self.max_tension_N() > d.tension_max_N:
            out.append(f"tension {self.max_tension_N():.2f} N above {d.tension_max_N} N")
        if self.max_bending_deg() > d.bending_angle_max_deg + 0.05:
            out.append(f"bending {self.max_bending_deg():.3f} deg above {d.bending_angle_max_deg} deg")
        sp = self.truth[:, 8 + self.n:8 + 2 * self.n]
        if np.any(sp < -1e-9) or np.any(sp > math.radians(d.servo_range_deg) + 1e-9):
            out.append("servo set point outside its range")
        if self.link != "completed":
            out.append(f"link {self.link}: {self.message}")
        return out

    def sway_after_m(self, t_from: float, mode_hz: float, window_s: float = 1.0) -> float:
        return residual_sway_m(self.truth_time, self.truth[:, 5:8], mode_hz, t_from, window_s)


def run_case(host_design: Design, plant: DisturbedPlant, targets: Sequence[tuple[float, float, float]], duration_s: float,
             closed: bool, settings: ControllerSettings, space: Any = None, shaper: Any = None, backend: str = "python",
             seed: int = 0, noise_scale: float = 1.0, bias_scale: float = 0.0, latency_cycles: int = 0,
             sensor_fault: tuple[float, float, str] | None = None, speed_fraction: float = 1.0,
             calibration: OffsetCalibrationSettings | None = None) -> CaseResult:  # fmt: skip
    """Stream ``targets`` (rows ``(time_s, u_x, u_y)``: from that time on the planner's target) for
    ``duration_s`` through the co-simulation with the controller ``closed`` or open (module docstring).

    ``sensor_fault``: ``(t0, t1, kind)``, the samples the controller sees between t0 and t1 are dropped
    (``"stop"``) or replaced by garbage (``"bad"``: NaN, as a board that cannot read its IMU sends).

    ``calibration``: the accelerometer offset calibration's start-up routine
    (:class:`cauto_opt.control.imu_calibration.OffsetCalibration`) runs after the controller's still
    phase, open and closed loop alike (the same commands), and the estimate becomes the controller's
    offset; the schedule (and ``duration_s``, ``sensor_fault``) resume after it: their times are the
    schedule's, the result's times the co-simulation's, later by ``extra["schedule_offset_s"]``
    (the routine's length, :attr:`OffsetCalibration.length_s`: its quasi-static moves run on its own
    planner, the schedule's planner waits at rest; 0 without it). ``extra["calibration"]`` is the
    routine's summary (its speed fraction and the forecasts that chose it included).
    """
    from cauto_opt.analysis.trajectory import StreamingPlanner, planning_space
    from cauto_opt.drive.serial_link import CommandLimits, LinkSettings, ServoLink, stream_commands

    rate = settings.rate_hz
    period = 1.0 / rate
    space = space or planning_space(host_design)
    ctl = TiltController(space, settings, closed=closed)
    planner = StreamingPlanner(space, rate, speed_fraction, shaper=shaper)
    schedule = sorted((float(t), float(x), float(y)) for t, x, y in targets)
    pending: deque = deque()
    series: dict[str, list] = {k: [] for k in ("t", "ref", "cmd", "meas", "int", "status", "sat")}
    k_cycles = int(round(duration_s * rate))

    samples: list[tuple[float, ...]] = []

    def on_sample(sample, host_time, pulses) -> None:
        pending.append((sample, len(series["t"])))
        samples.append((sample.board_time_us / 1e6, *sample.acc_m_s2, *sample.gyro_rad_s))

    routine = OffsetCalibration(calibration, rate) if calibration is not None else None
    still_cycles = int(round(settings.still_s * rate)) if routine is not None else k_cycles

    def cycle(t: float, target: Sequence[float] | None, position: Sequence[float] | None = None):
        """One cycle: the samples the controller sees by now, then its command toward ``target`` (the
        planner stepped toward it) or at ``position`` (the planner not stepped)."""
        n = len(series["t"])
        while pending and pending[0][1] <= n - latency_cycles:
            s, _ = pending.popleft()
            if sensor_fault is not None and sensor_fault[0] <= t < sensor_fault[1]:
                if sensor_fault[2] == "stop":
                    continue
                ctl.on_sample((math.nan,) * 3, (math.nan,) * 3, s.board_time_us)
                continue
            ctl.on_sample(s.acc_m_s2, s.gyro_rad_s, s.board_time_us)
            if routine is not None and not routine.done:
                routine.on_sample(s.acc_m_s2, s.gyro_rad_s, s.board_time_us)
        if target is not None:
            planner.step(*target)
        pulses = ctl.pulse_widths(planner.position if position is None else position)
        st = ctl.state
        series["t"].append(plant.time_s)  # the board time the command acts from (lockstep)
        series["ref"].append(st.u_ref)
        series["cmd"].append(st.u_cmd)
        series["meas"].append(st.u_meas)
        series["int"].append(st.integrator)
        series["status"].append(st.status.value)
        series["sat"].append(st.saturated)
        return pulses

    def commands():
        target = (0.0, 0.0)
        j = 0
        for k in range(k_cycles):
            t = k * period
            if k == still_cycles and routine is not None:  # the start-up routine, the schedule's clock held
                ctl.begin_calibration()
                for cal_position in routine.positions(planner):  # its own quasi-static planner; ours stays at rest
                    yield cycle(math.nan, None, cal_position)
                est = routine.finish()
                ctl.end_calibration(est.offset_m_s2 if est is not None else None, routine.last_acc_m_s2)
            while j < len(schedule) and schedule[j][0] <= t + 1e-9:
                target = schedule[j][1:]
                j += 1
            yield cycle(t, target)

    with contextlib.ExitStack() as stack:
        cosim = start_cosimulation(host_design, plant.design, rate, stack, seed=seed, sensors="imu+ina", backend=backend,
                                   noise_scale=noise_scale, bias_scale=bias_scale, plant=plant)  # fmt: skip
        import serial

        port = serial.Serial(cosim.device, baudrate=115200, timeout=2.0, write_timeout=2.0)
        stack.callback(port.close)
        link = ServoLink(port, CommandLimits.from_space(space, period), LinkSettings(ack_timeout_s=2.0), on_sample=on_sample)
        cosim.prepare(planner.pulse_widths())  # the first command, no correction yet: the plant at rest under it
        report = stream_commands(link, commands(), period, realtime=False)
        backend_used = cosim.description["sim"]["backend"]
    return CaseResult(time_s=np.array(series["t"]), u_ref=np.array(series["ref"]), u_cmd=np.array(series["cmd"]),
                      u_meas=np.array(series["meas"]), integrator=np.array(series["int"]), status=series["status"],
                      saturated=np.array(series["sat"], bool), truth=np.array(plant.truth), link=report.status.value,
                      message=report.message, backend=backend_used, controller=ctl.summary(), n=host_design.n_tendons,
                      design=host_design, extra={"samples": np.array(samples),
                                                 "schedule_offset_s": (routine.length_s or 0.0) if routine is not None else 0.0,
                                                 "calibration": routine.summary() if routine is not None else None})  # fmt: skip

