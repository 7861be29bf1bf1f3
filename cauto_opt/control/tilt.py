"""Closed-loop tilt control on the IMU of the last vertebra: the inverse statics as feed-forward, an
integral outer loop on the bending-vector error, anti-windup at the workspace border.

What is controlled
------------------
The IMU sits on the last vertebra (its frame is {S}). With zero torsion a bending vector
``u = theta (cos phi, sin phi)`` turns {S} about the horizontal axis ``(-sin phi, cos phi, 0)``, so the
*up* direction seen in the IMU frame is ``v = (-sin theta cos phi, -sin theta sin phi, cos theta)``:
theta and phi are read off ``v`` alone, without the heading (yaw, which an IMU without magnetometer
cannot observe, never enters). :class:`TiltEstimator` tracks ``v`` with the gyro (``dv/dt = v x omega``,
bias-corrected) and pulls it toward the accelerometer's direction with gain :attr:`ControllerSettings.
fusion_gain_per_s` (a complementary filter, the tilt half of a Mahony filter): the gyro carries the
motion, the accelerometer the held poses. The measured bending vector is therefore the top's tilt
**relative to gravity**. On a level base that is the bending vector of the model; on a tilted base
the loop holds the commanded tilt relative to gravity (the top stays where it was asked to be in the
room; the backbone bends by the base's tilt more or less), which is what a top IMU can hold: the
base's own tilt is not observable from the top alone.

Control law (per control cycle, at the stream rate)
---------------------------------------------------
``u_ref`` is the shaped, jerk-limited reference of the streaming planner
(:class:`cauto_opt.analysis.trajectory.StreamingPlanner`, the same commands as open loop).

* error ``e = u_ref - u_meas`` (the last fused estimate),
* integral ``c <- c + K_i dt sat(e, e_max)`` (the error clipped to :attr:`ControllerSettings.
  error_clip_rad` bounds the correction's rate at ``K_i e_max``: a large error never becomes a
  velocity step that would ring the first mode), plus an optional proportional term ``K_p e``;
  **motion hold** (conditional integration): while the reference moves faster than
  :attr:`ControllerSettings.integrate_max_rate_rad_s` and for :attr:`ControllerSettings.settle_s`
  after (the first mode's decay time ``1 / (zeta omega_1)``) the integrator holds **and the tilt
  estimate runs on the gyro alone** (no pull toward the accelerometer). During a fast move the
  measured tilt carries the mode's lag and sway, not the model's error the correction is for
  (integrated, it added an unshaped correction that pushed a full-speed stick's bending past the
  border); and the accelerometer reads the top's acceleration with gravity: on the experiment path
  its direction is several degrees off the true tilt for the whole move, and a filter pulled toward
  it ended the move with an estimate ~2 deg off, which decays only at the fusion gain (about
  ``K_i / 2``, slower than the integrator). Resumed at once, the integrator turned that estimation
  error into a wrong correction of more than a degree that the tilt then followed for over a second
  (the open loop stayed within a quarter degree). The gyro alone, bias-corrected, follows the move
  to a few hundredths of a degree; the accelerometer's pull resumes once the sway has decayed,
  where its reading is gravity again, and the integrator with it,
* command ``u_cmd = u_ref + c + K_p e``; its servo angles are the **inverse statics** of the host's
  design at its pretension (the planning space's fitted map of
  :func:`cauto_opt.analysis.ik`'s solutions): the feed-forward is exact for the model and the loop
  only corrects the model's error (payload, stiffness, base tilt),
* limits, each of which marks the cycle **saturated** (:attr:`LoopStatus.SATURATED`): ``|c|`` at most
  :attr:`ControllerSettings.correction_max_rad`; ``u_cmd`` inside the planning space (bending limit,
  tendon-length range: where the commanded tension distribution keeps every tendon between
  ``tension_min_N`` and ``tension_max_N``), else projected radially onto its border; ``u_cmd``'s
  change per cycle within the servo velocity limits. **Anti-windup** by back-calculation: after any
  limit ``c`` is set to what was actually commanded (``c = u_cmd - u_ref - K_p e``), so the integrator
  never winds beyond the border and leaves it as soon as the error turns.

Start, sensor loss
------------------
The first :attr:`ControllerSettings.still_s` of samples (the torso held still at the first command)
give the gyro bias (their mean) and the initial up direction (the mean accelerometer); the loop is
open meanwhile (:attr:`LoopStatus.STARTING`). A sample is bad when a value is missing (NaN), the
accelerometer's norm is off ``g`` by more than :attr:`ControllerSettings.acc_norm_tolerance`, a channel
is at its full scale, or the accelerometer disagrees with the fused ``v`` by more than
:attr:`ControllerSettings.innovation_max_deg` (such a sample's gyro still turns the estimate: the
servos' frame-rate steps shake the top's accelerometer by several m/s^2 during a fast move, and a
dropped sample's turn would be lost for good while the estimate runs on the gyro alone). Without a good sample for
:attr:`ControllerSettings.sensor_timeout_s` the loop falls back to open loop
(:attr:`LoopStatus.SENSOR_LOST`): the correction ``c`` is held (the pose holds, nothing jumps; the
reference still moves in open loop) and the integrator stops. After
:attr:`ControllerSettings.recover_s` of good samples the estimate restarts from their mean
accelerometer and the loop closes again from the held correction.

Between the still phase and closing, a start-up routine may hold the loop open
(:meth:`TiltController.begin_calibration`, :attr:`LoopStatus.CALIBRATING`): the accelerometer offset
calibration's poses (:mod:`cauto_opt.control.imu_calibration`) are commanded as they are, and
:meth:`TiltController.end_calibration` takes the estimate as :attr:`ControllerSettings.acc_offset_m_s2`
and restarts the tilt estimate from the held pose's corrected reading.

Tuning rule (:func:`tuning_rule`)
---------------------------------
The plant from ``u_cmd`` to ``u_meas`` has unit static gain (the feed-forward is the inverse statics)
and, below the servo frames, the dynamics of the first bending mode ``omega_1, zeta`` (the twin's, with
the servos holding: :func:`cauto_opt.twin.modes.twin_modes` or the model's
:func:`cauto_opt.analysis.modes.first_bending_mode`) behind the loop's latency ``tau`` (the servo loop
as it is driven: the host cycle, the 50 Hz PWM frame a command waits for and holds, the IMU's sample
and filter delays; :func:`default_latency_s`)::

    L(s) = (K_p + K_i / s) omega_1^2 / (s^2 + 2 zeta omega_1 s + omega_1^2) exp(-s tau)

An integral controller on a unit-gain plant: ``K_p = 0`` (a proportional term puts ``K_p / 2 zeta`` of
loop gain on the resonance) and ``K_i`` the largest value for which :func:`loop_margins` keeps a gain
margin of :data:`GAIN_MARGIN_TARGET` and a phase margin of :data:`PHASE_MARGIN_TARGET_DEG`. The gain
margin binds (the resonance's peak ``1 / 2 zeta`` times ``K_i / omega_1``), so ``K_i ~ 2 zeta omega_1 /
GM``: a crossover far below the mode, a closed-loop time constant of ``1 / K_i``. The margins are
reported with the settings (:meth:`TiltController.summary`), and the co-simulation measures them
again (:mod:`cauto_opt.cosim.closed_loop`).

The controller is plain Python floats (one cycle costs microseconds).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cauto_opt.errors import InputError

__all__ = [
    "GAIN_MARGIN_TARGET",
    "PHASE_MARGIN_TARGET_DEG",
    "ControllerSettings",
    "LoopState",
    "LoopStatus",
    "MOVING_LAG_DEG",
    "TiltController",
    "TiltEstimator",
    "default_latency_s",
    "loop_margins",
    "tuning_rule",
]

STANDARD_GRAVITY = 9.80665
#: Gain margin the tuning rule keeps on the linear loop (a factor, 8 dB).
GAIN_MARGIN_TARGET = 2.5
#: Phase margin the tuning rule keeps [deg].
PHASE_MARGIN_TARGET_DEG = 60.0
#: Full scales of the board's MPU-6050 (protocol 3: +-2 g, +-250 deg/s); a channel at 98 % of it is saturated.
ACC_FULL_SCALE_M_S2 = 2.0 * STANDARD_GRAVITY
GYRO_FULL_SCALE_RAD_S = math.radians(250.0)
_FULL_SCALE_FRACTION = 0.98
#: Lag of the first mode behind a moving reference above which the integrator holds [deg] (tuning rule).
MOVING_LAG_DEG = 0.1
#: The board's PWM frame rate [Hz] (a command acts from the next frame and holds for one).
PWM_HZ = 50.0
#: The IMU's digital low-pass (DLPF setting 3, 44 Hz): its delay ~ 1 / (2 pi f) [s].
IMU_FILTER_HZ = 44.0


class LoopStatus(enum.Enum):
    """What the loop is doing this cycle."""

    OPEN = "open"  #: closed loop not requested: feed-forward only (the open-loop baseline)
    STARTING = "starting"  #: the still phase: gyro bias and initial tilt, open loop meanwhile
    CALIBRATING = "calibrating"  #: the start-up poses of the accelerometer offset calibration, open loop
    CLOSED = "closed"  #: tracking, no limit active
    SATURATED = "saturated"  #: a limit clipped the command (border, correction bound, servo speed)
    SENSOR_LOST = "sensor_lost"  #: no good IMU sample for the timeout: open loop, correction held


def _positive(name: str, value: float, allowed: str = "a finite number > 0") -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise InputError(name, value, allowed)


@dataclass(frozen=True)
class ControllerSettings:
    """Settings of :class:`TiltController` (module docstring); :func:`tuning_rule` chooses the gains.

    Attributes
    ----------
    rate_hz : float
        Control rate (the stream rate) [Hz].
    ki_per_s : float
        Integral gain [1/s].
    kp : float
        Proportional gain [-] (0 by the tuning rule).
    fusion_gain_per_s : float
        Complementary filter's pull toward the accelerometer [1/s].
    error_clip_rad : float
        The integrated error is clipped to this [rad] (bounds the correction's rate).
    correction_max_rad : float
        Largest correction ``|c|`` [rad].
    still_s : float
        Still phase at the start [s] (gyro bias, initial tilt).
    sensor_timeout_s : float
        No good sample this long: sensor lost [s].
    recover_s : float
        Good samples this long after a loss before the loop closes again [s].
    acc_norm_tolerance : float
        A sample whose accelerometer norm is off g by more than this fraction is bad.
    innovation_max_deg : float
        A sample whose accelerometer direction is this far from the fused up direction is bad [deg].
    acc_offset_m_s2 : tuple of float
        Calibrated accelerometer offset subtracted from every sample [m/s^2] (an offset ``b`` reads
        as a tilt of ``b / g`` rad that no loop on this sensor can see).
    integrate_max_rate_rad_s : float
        The reference *moves* while it is faster than this [rad/s] (inf: never); :func:`tuning_rule`:
        the speed at which the first mode's lag behind a ramp, ``2 zeta / omega_1`` times the speed, is
        :data:`MOVING_LAG_DEG`. While it moves and :attr:`settle_s` after, the integrator holds and the
        tilt estimate runs on the gyro alone (module docstring, *motion hold*).
    settle_s : float
        The motion hold's length after the reference stops moving [s] (0: none); :func:`tuning_rule`:
        the first mode's decay time ``1 / (zeta omega_1)``.
    latency_s : float
        Latency the gains were chosen for [s] (informative).
    mode_hz, damping_ratio : float
        The first bending mode the gains were chosen for (informative).
    """

    rate_hz: float = 100.0
    ki_per_s: float = 2.0
    kp: float = 0.0
    fusion_gain_per_s: float = 1.0
    error_clip_rad: float = math.radians(1.0)
    correction_max_rad: float = math.radians(10.0)
    still_s: float = 1.0
    sensor_timeout_s: float = 0.05
    recover_s: float = 0.2
    acc_norm_tolerance: float = 0.5
    innovation_max_deg: float = 20.0
    acc_offset_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    integrate_max_rate_rad_s: float = math.inf
    settle_s: float = 0.0
    latency_s: float = float("nan")
    mode_hz: float = float("nan")
    damping_ratio: float = float("nan")

    def __post_init__(self) -> None:
        for name in ("rate_hz", "ki_per_s", "fusion_gain_per_s", "error_clip_rad", "correction_max_rad", "sensor_timeout_s",
                     "recover_s", "acc_norm_tolerance", "innovation_max_deg"):  # fmt: skip
            _positive(name, getattr(self, name))
        if not (isinstance(self.integrate_max_rate_rad_s, int | float) and self.integrate_max_rate_rad_s > 0):
            raise InputError("integrate_max_rate_rad_s", self.integrate_max_rate_rad_s, "a speed > 0 rad/s (inf: always integrate)")
        if not (isinstance(self.settle_s, int | float) and math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise InputError("settle_s", self.settle_s, "a finite hold >= 0 s after the reference stops moving")
        if not (math.isfinite(self.kp) and self.kp >= 0):
            raise InputError("kp", self.kp, "a finite gain >= 0")
        if not (math.isfinite(self.still_s) and self.still_s > 0):
            raise InputError("still_s", self.still_s, "a still phase > 0 s (the gyro bias and the initial tilt come from it)")
        off = tuple(float(v) for v in self.acc_offset_m_s2)
        if len(off) != 3 or not all(math.isfinite(v) for v in off):
            raise InputError("acc_offset_m_s2", self.acc_offset_m_s2, "3 finite numbers [m/s^2]")
        object.__setattr__(self, "acc_offset_m_s2", off)

    def summary(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def default_latency_s(rate_hz: float) -> float:
    """Latency of the loop as the board drives the servos [s]: one host cycle (the sample is read, the
    command sent), on average half a PWM frame of waiting for the next frame plus half a frame of its
    zero-order hold, and the IMU's filter delay ``1 / (2 pi 44 Hz)``."""
    return 1.0 / rate_hz + 1.0 / PWM_HZ + 1.0 / (2.0 * math.pi * IMU_FILTER_HZ)


def _loop_response(w: np.ndarray, ki: float, kp: float, mode_hz: float, zeta: float, latency_s: float) -> np.ndarray:
    s = 1j * w
    w1 = 2.0 * math.pi * mode_hz
    return (kp + ki / s) * w1 * w1 / (s * s + 2.0 * zeta * w1 * s + w1 * w1) * np.exp(-s * latency_s)


def loop_margins(ki_per_s: float, mode_hz: float, damping_ratio: float, latency_s: float, kp: float = 0.0) -> dict[str, float]:
    """Gain margin (factor), phase margin [deg], crossover [Hz] and delay margin [s] of the linear
    loop of the module docstring, on a fine logarithmic frequency grid (0.001 .. 100 x the mode)."""
    w1 = 2.0 * math.pi * mode_hz
    w = w1 * np.logspace(-3, 2, 20001)
    loop = _loop_response(w, ki_per_s, kp, mode_hz, damping_ratio, latency_s)
    mag = np.abs(loop)
    phase = np.unwrap(np.angle(loop))
    # gain margin: the smallest 1/|L| where the phase crosses -180 deg (mod 360)
    k = (phase + math.pi) / (2 * math.pi)
    crossings = np.nonzero(np.floor(k[:-1]) != np.floor(k[1:]))[0]
    gm = float(np.min(1.0 / mag[crossings])) if crossings.size else math.inf
    down = np.nonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))[0]
    if down.size:
        i = int(down[0])
        wc = float(w[i])
        pm = math.degrees(float(phase[i]) + math.pi)
        pm = (pm + 180.0) % 360.0 - 180.0
        dm = math.radians(pm) / wc if pm > 0 else 0.0
    else:
        wc, pm, dm = math.nan, math.inf, math.inf
    return {"gain_margin": gm, "phase_margin_deg": pm, "crossover_Hz": wc / (2 * math.pi), "delay_margin_s": dm}


def tuning_rule(mode_hz: float, damping_ratio: float, rate_hz: float = 100.0, latency_s: float | None = None,
                **overrides: Any) -> ControllerSettings:  # fmt: skip
    """Settings by the tuning rule of the module docstring: ``K_p = 0``, ``K_i`` the largest value (by
    bisection) with gain margin >= :data:`GAIN_MARGIN_TARGET` and phase margin >=
    :data:`PHASE_MARGIN_TARGET_DEG` at ``latency_s`` (default :func:`default_latency_s`); the fusion
    gain half the crossover's angular frequency ``K_i``: the fused estimate has unit gain at every
    frequency (gyro above, accelerometer below the fusion gain), and the accelerometer's pull must be
    fast enough to take out, within the loop's settling, what the gyro path accumulates over a move
    (the co-simulation measures a few tenths of a degree after a 9 degree move; a fusion gain of
    0.37/s left it for seconds). ``overrides`` replace fields."""
    _positive("mode_hz", mode_hz)
    if not (math.isfinite(damping_ratio) and 0 < damping_ratio < 1):
        raise InputError("damping_ratio", damping_ratio, "an under-damped mode's ratio in (0, 1)")
    tau = default_latency_s(rate_hz) if latency_s is None else float(latency_s)
    if not (math.isfinite(tau) and tau >= 0):
        raise InputError("latency_s", latency_s, "a latency >= 0 s")

    def ok(ki: float) -> bool:
        m = loop_margins(ki, mode_hz, damping_ratio, tau)
        return m["gain_margin"] >= GAIN_MARGIN_TARGET and m["phase_margin_deg"] >= PHASE_MARGIN_TARGET_DEG

    lo, hi = 1e-3, 2.0 * math.pi * mode_hz
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    w1 = 2.0 * math.pi * mode_hz
    settings = ControllerSettings(rate_hz=float(rate_hz), ki_per_s=lo, kp=0.0, fusion_gain_per_s=0.5 * lo,
                                  integrate_max_rate_rad_s=math.radians(MOVING_LAG_DEG) * w1 / (2.0 * damping_ratio),
                                  settle_s=1.0 / (damping_ratio * w1),
                                  latency_s=tau, mode_hz=float(mode_hz), damping_ratio=float(damping_ratio))  # fmt: skip
    return replace(settings, **overrides) if overrides else settings


def _sample_problem(acc: Sequence[float], gyro: Sequence[float], tol: float) -> str | None:
    """Why a sample cannot be used (None if it can)."""
    vals = (*acc, *gyro)
    if len(acc) != 3 or len(gyro) != 3 or not all(math.isfinite(v) for v in vals):
        return "missing value"
    if any(abs(a) >= _FULL_SCALE_FRACTION * ACC_FULL_SCALE_M_S2 for a in acc) or \
            any(abs(g) >= _FULL_SCALE_FRACTION * GYRO_FULL_SCALE_RAD_S for g in gyro):  # fmt: skip
        return "at full scale"
    norm = math.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
    if abs(norm - STANDARD_GRAVITY) > tol * STANDARD_GRAVITY:
        return "accelerometer norm far from g"
    return None


class TiltEstimator:
    """Up direction in the IMU frame from gyro and accelerometer (module docstring), plain floats."""

    def __init__(self, fusion_gain_per_s: float) -> None:
        self.k = float(fusion_gain_per_s)
        self.v = (0.0, 0.0, 1.0)
        self.bias = (0.0, 0.0, 0.0)

    def reset(self, acc: Sequence[float], gyro_bias: Sequence[float] | None = None) -> None:
        n = math.sqrt(sum(a * a for a in acc))
        self.v = tuple(a / n for a in acc)  # type: ignore[assignment]
        if gyro_bias is not None:
            self.bias = tuple(float(b) for b in gyro_bias)  # type: ignore[assignment]

    def innovation_rad(self, acc: Sequence[float]) -> float:
        """Angle between the accelerometer's direction and the fused up direction [rad]."""
        n = math.sqrt(sum(a * a for a in acc))
        c = (acc[0] * self.v[0] + acc[1] * self.v[1] + acc[2] * self.v[2]) / n
        return math.acos(max(-1.0, min(1.0, c)))

    def update(self, gyro: Sequence[float], acc: Sequence[float], dt: float, fuse: bool = True) -> None:
        """One sample: the gyro's turn, then (``fuse``) the pull toward the accelerometer's direction."""
        wx, wy, wz = gyro[0] - self.bias[0], gyro[1] - self.bias[1], gyro[2] - self.bias[2]
        vx, vy, vz = self.v
        # a vector fixed in the world, seen in the rotating body frame: dv/dt = v x omega
        vx, vy, vz = vx + dt * (vy * wz - vz * wy), vy + dt * (vz * wx - vx * wz), vz + dt * (vx * wy - vy * wx)
        n = math.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
        g = min(1.0, self.k * dt) if fuse else 0.0
        vx, vy, vz = vx + g * (acc[0] / n - vx), vy + g * (acc[1] / n - vy), vz + g * (acc[2] / n - vz)
        m = math.sqrt(vx * vx + vy * vy + vz * vz)
        self.v = (vx / m, vy / m, vz / m)

    def bending_vector(self) -> tuple[float, float]:
        """``theta (cos phi, sin phi)`` of the top relative to gravity [rad]."""
        vx, vy, vz = self.v
        h = math.hypot(vx, vy)
        if h < 1e-15:
            return (0.0, 0.0)
        theta = math.atan2(h, vz)
        return (-theta * vx / h, -theta * vy / h)


@dataclass
class LoopState:
    """The loop's state after a cycle (what the status line and the record show)."""

    status: LoopStatus = LoopStatus.STARTING
    u_ref: tuple[float, float] = (0.0, 0.0)
    u_meas: tuple[float, float] = (math.nan, math.nan)
    error: tuple[float, float] = (math.nan, math.nan)
    integrator: tuple[float, float] = (0.0, 0.0)
    u_cmd: tuple[float, float] = (0.0, 0.0)
    saturated: bool = False
    limit: str = ""
    samples_bad: int = 0
    last_problem: str = ""
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def error_deg(self) -> float:
        return math.degrees(math.hypot(*self.error)) if all(math.isfinite(e) for e in self.error) else math.nan


class TiltController:
    """The closed loop of the module docstring.

    Parameters
    ----------
    space : PlanningSpace
        The host's planning space (its inverse statics map, border and servo limits).
    settings : ControllerSettings
    closed : bool
        False: the open-loop baseline (the same feed-forward, no correction; the estimate is still
        kept, for comparison).
    """

    def __init__(self, space: Any, settings: ControllerSettings, closed: bool = True) -> None:
        self.space = space
        self.settings = settings
        self.closed = bool(closed)
        self.dt = 1.0 / settings.rate_hz
        self.estimator = TiltEstimator(settings.fusion_gain_per_s)
        self._map = space.commands.fast()
        self._check = space.fast_checker()
        d = space.design
        self._pulse = (float(d.servo_pulse_min_us), _us_per_rad(d), float(d.servo_pulse_resolution_us))
        vmax = np.asarray(space.max_velocity, float) / float(space.limit_fraction)
        self._dmax = (float(vmax[0]) * self.dt, float(vmax[1]) * self.dt)
        self.time_s = 0.0
        self.state = LoopState(status=LoopStatus.STARTING if closed else LoopStatus.OPEN)
        self.state.counts = {s.value: 0 for s in LoopStatus}
        self._still: list[tuple[tuple[float, ...], tuple[float, ...]]] = []
        self._started = False
        self._last_good = 0.0
        self._good_since: float | None = None
        self._recover: list[tuple[float, ...]] = []
        self._lost = False
        self._prev_board_us: int | None = None
        self._prev_cmd: tuple[float, float] | None = None
        self._prev_ref: tuple[float, float] | None = None
        self._c = (0.0, 0.0)
        #: the time the reference last moved (the motion hold runs until settle_s after it)
        self._moved_s = -math.inf
        self._calibrating = False
        #: a note the status line shows (the offset calibration's result)
        self.note = ""

    # ------------------------------------------------------------------ offset calibration
    def begin_calibration(self) -> None:
        """From the next cycle on the loop stays open (:attr:`LoopStatus.CALIBRATING`): the start-up
        poses of :class:`cauto_opt.control.imu_calibration.OffsetCalibration` are commanded as they are."""
        self._calibrating = True

    def end_calibration(self, offset_m_s2: Sequence[float] | None = None, acc_now_m_s2: Sequence[float] | None = None) -> None:
        """Close the loop again; with ``offset_m_s2`` it becomes the settings' accelerometer offset, and
        the tilt estimate restarts from ``acc_now_m_s2`` (the held pose's mean reading) less it."""
        self._calibrating = False
        if offset_m_s2 is not None:
            off = tuple(float(v) for v in offset_m_s2)
            self.settings = replace(self.settings, acc_offset_m_s2=off)  # type: ignore[arg-type]
            if acc_now_m_s2 is not None:
                self.estimator.reset([float(a) - o for a, o in zip(acc_now_m_s2, off, strict=True)])

    # ------------------------------------------------------------------ samples
    def on_sample(self, acc: Sequence[float], gyro: Sequence[float], board_time_us: int | None = None) -> None:
        """One IMU sample (specific force [m/s^2], angular rate [rad/s], IMU axes), as it arrives."""
        s = self.settings
        off = s.acc_offset_m_s2
        acc = (acc[0] - off[0], acc[1] - off[1], acc[2] - off[2])
        gyro = tuple(float(g) for g in gyro)
        dt = 1.0 / 100.0
        if board_time_us is not None:
            if self._prev_board_us is not None:
                dt = ((int(board_time_us) - self._prev_board_us) % (1 << 32)) / 1e6
            self._prev_board_us = int(board_time_us)
        why = _sample_problem(acc, gyro, s.acc_norm_tolerance)
        if not self._started:
            if why is None and self.time_s < s.still_s:
                self._still.append((acc, gyro))
            return
        if why is None and not self._lost and self.estimator.innovation_rad(acc) > math.radians(s.innovation_max_deg):
            why = "accelerometer far from the fused tilt"
            if 0.0 < dt < 0.5:  # the gyro is good: its turn still counts (the estimate must not lose it)
                self.estimator.update(gyro, acc, dt, fuse=False)
        if why is not None:
            self.state.samples_bad += 1
            self.state.last_problem = why
            self._good_since = None
            self._recover = []
            return
        if self._lost:
            if self._good_since is None:
                self._good_since = self.time_s
            self._recover.append(acc)
            self._last_good = self.time_s
            return
        if 0.0 < dt < 0.5:
            self.estimator.update(gyro, acc, dt, fuse=not self._motion_hold(self.time_s - self.dt))
        self._last_good = self.time_s

    # ------------------------------------------------------------------ the cycle
    def cycle(self, u_ref: Sequence[float]) -> list[float]:
        """One control cycle at the reference ``u_ref`` [rad]: the servo angles to command [rad]."""
        s = self.settings
        st = self.state
        rx, ry = float(u_ref[0]), float(u_ref[1])
        st.u_ref = (rx, ry)
        if not self._started and self.time_s + 1e-9 >= s.still_s:
            self._start()
        status = LoopStatus.OPEN if not self.closed else (LoopStatus.STARTING if not self._started else LoopStatus.CLOSED)
        if self._started:
            self._watch_sensor()
            mx, my = self.estimator.bending_vector()
            st.u_meas = (mx, my)
            st.error = (rx - mx, ry - my) if not self._lost else (math.nan, math.nan)
            if self._lost and self.closed:
                status = LoopStatus.SENSOR_LOST
            elif self._calibrating and self.closed:
                status = LoopStatus.CALIBRATING
        cx, cy = self._c
        px = py = 0.0
        limit = ""
        pr = self._prev_ref
        if pr is not None and math.hypot(rx - pr[0], ry - pr[1]) > s.integrate_max_rate_rad_s * self.dt:
            self._moved_s = self.time_s
        if status is LoopStatus.CLOSED:
            ex, ey = st.error
            e = math.hypot(ex, ey)
            k = 0.0 if self._motion_hold(self.time_s) else s.ki_per_s * self.dt * (min(1.0, s.error_clip_rad / e) if e > 0 else 0.0)
            cx, cy = cx + k * ex, cy + k * ey
            px, py = s.kp * ex, s.kp * ey
            cn = math.hypot(cx, cy)
            if cn > s.correction_max_rad:
                cx, cy = cx * s.correction_max_rad / cn, cy * s.correction_max_rad / cn
                limit = "correction bound"
        ux, uy = rx + cx + px, ry + cy + py
        if not self._check.inside(ux, uy):
            m = math.hypot(ux, uy)
            lim = self._check.radial_limit(ux / m, uy / m) * (1.0 - 1e-9)
            ux, uy = lim * ux / m, lim * uy / m
            limit = limit or "workspace border"
        if self._prev_cmd is not None:
            dx, dy = ux - self._prev_cmd[0], uy - self._prev_cmd[1]
            if abs(dx) > self._dmax[0] or abs(dy) > self._dmax[1]:
                dx = max(-self._dmax[0], min(self._dmax[0], dx))
                dy = max(-self._dmax[1], min(self._dmax[1], dy))
                ux, uy = self._prev_cmd[0] + dx, self._prev_cmd[1] + dy
                limit = limit or "servo velocity"
        if status is LoopStatus.CLOSED:
            # anti-windup by back-calculation: the integrator is what was commanded
            self._c = (ux - rx - px, uy - ry - py)
            if limit:
                status = LoopStatus.SATURATED
        st.saturated = bool(limit)
        st.limit = limit
        st.integrator = self._c
        st.u_cmd = (ux, uy)
        st.status = status
        st.counts[status.value] += 1
        self._prev_cmd = (ux, uy)
        self._prev_ref = (rx, ry)
        self.time_s += self.dt
        return self._map.servo_angles(ux, uy)

    def _motion_hold(self, at_s: float) -> bool:
        """Whether the cycle at ``at_s`` is within the motion hold: the reference moved in it or within
        :attr:`ControllerSettings.settle_s` before it (a sample arriving after a cycle belongs to it)."""
        return at_s - self._moved_s <= self.settings.settle_s + 1e-9

    def pulse_widths(self, u_ref: Sequence[float]) -> list[float]:
        """:meth:`cycle` as quantised pulse widths [us] (the planner's rounding)."""
        lo, slope, q = self._pulse
        angles = self.cycle(u_ref)
        if q > 0.0:
            return [round((lo + a * slope) / q) * q for a in angles]
        return [lo + a * slope for a in angles]

    def _start(self) -> None:
        self._started = True
        self._last_good = self.time_s
        if self._still:
            accs = np.array([a for a, _ in self._still])
            gyros = np.array([g for _, g in self._still])
            self.estimator.reset(accs.mean(axis=0).tolist(), gyros.mean(axis=0).tolist())
        else:  # no good sample in the still phase: start lost
            self._lost = True
        self._still = []

    def _watch_sensor(self) -> None:
        s = self.settings
        if not self._lost and self.time_s - self._last_good > s.sensor_timeout_s + 1e-9:
            self._lost = True
            self._good_since = None
            self._recover = []
        elif self._lost and self._good_since is not None and self.time_s - self._good_since >= s.recover_s - 1e-9 and self._recover:
            self.estimator.reset(np.mean(np.array(self._recover), axis=0).tolist())
            self._lost = False
            self._recover = []

    def summary(self) -> dict[str, Any]:
        """Settings, margins of the linear loop and the counts of each status."""
        s = self.settings
        out: dict[str, Any] = {"closed": self.closed, "settings": s.summary(), "status": self.state.status.value,
                               "cycles_by_status": dict(self.state.counts), "samples_bad": self.state.samples_bad,
                               "last_sample_problem": self.state.last_problem or None}  # fmt: skip
        if math.isfinite(s.mode_hz) and math.isfinite(s.damping_ratio) and math.isfinite(s.latency_s):
            out["margins"] = loop_margins(s.ki_per_s, s.mode_hz, s.damping_ratio, s.latency_s, s.kp)
        return out

    def status_text(self) -> str:
        """A short status for the live status line."""
        st = self.state
        err = st.error_deg
        ci = math.degrees(math.hypot(*st.integrator))
        text = f"loop {st.status.value}  err {err:5.2f} deg  int {ci:5.2f} deg"
        text += f"  SATURATED ({st.limit})" if st.saturated else ""
        return text + (f"  {self.note}" if getattr(self, "note", "") else "")


def _us_per_rad(design: Any) -> float:
    from cauto_opt.model.servo import pulse_us_per_rad

    return float(pulse_us_per_rad(design))
