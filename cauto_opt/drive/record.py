"""Recording a stream: the board's sensor samples as a calibration log with a provenance header.

File format
-----------
``#`` comment lines first (the provenance), then one CSV header line and one row per sensor sample
(``D`` line) received after the first ``P`` line was sent. The columns are those of the calibration
log (:mod:`cauto_opt.calibration.log`, which reads the file unchanged and ignores the extra ones):

=================================  ===================================================================
column                             meaning
=================================  ===================================================================
``time_s``                         host time from the start of the recording [s] (see "Time" below)
``cmd1_deg`` .. ``cmdN_deg``       servo angle of the last ``P`` line sent before the sample arrived,
                                   from its pulse widths through the host's design [deg]
``roll_deg, pitch_deg, yaw_deg``   IMU orientation in the base frame, Z-Y-X (``R = Rz(yaw) Ry(pitch)
                                   Rx(roll)``), fused on the host (see "Orientation" below) [deg]
``gyro_x/y/z_rad_s``               IMU angular velocity, IMU axes, minus the bias measured while still [rad/s]
``acc_x/y/z_m_s2``                 IMU specific force (reads +g up at rest), IMU axes [m/s^2]
``tension1_N`` .. ``tensionN_N``   load-cell tensions [N], only when the board has one cell per
                                   tendon (``lc<N>``); fewer cells are written as ``loadcellI_N``
``bus_V, current_A, power_W``      the servo supply as the INA219 measures it
``hold``                           1 on samples of a held pose (below), else 0
``board_time_us``                  the sample's board time [us] (mod 2**32, as sent)
``sample``                         the board's sample counter (mod 65536; gaps are samples lost)
``true_roll/pitch/yaw/theta_deg``  co-simulation only: the twin's true IMU orientation (below)
=================================  ===================================================================

A value the board could not read is ``nan``.

Header lines, in this order: ``# cauto-opt recording``, ``# design_sha256: <hex>`` (of the design the
host plans with, :func:`design_sha256`), ``# firmware: ...``, ``# protocol: 3``, ``# port: ...``,
``# start_utc: <ISO 8601>``, ``# orientation: fused on host (...)``, ``# plant_design_sha256: <hex>``
(co-simulation only), then ``# sensors: <the handshake's>``, ``# sensor_errors: ...`` (the devices'
systematic errors as standard deviations, :func:`sensor_errors_line`; read by the calibration), ``# time:
...`` (the time base) and, in a co-simulation, ``# sensor_seed: <int>`` and ``# sensor_scales: noise <x> bias
<y> ...`` (the devices' noise and bias relative to the datasheet's; the stated errors scale with the bias). With a still phase the header is
written when it ends (its orientation line says whether the accelerometer was levelled).

Time
----
``time_s`` follows the board's clock (its microseconds, unwrapped), anchored so that the first
sample's ``time_s`` is the host time (from the start of the recording) at which it arrived: rows are
spaced by the board's exact sample intervals, not by the host's read jitter (replies and samples
share the line, so a host reads them in bursts). In a co-simulation host and board share the
simulated clock: ``time_s`` is the simulated time (and the file is deterministic).

Orientation
-----------
Fused on the host by a Mahony complementary filter (Mahony, Hamel, Pflimlin 2008) on the IMU's
gyro and accelerometer: ``e = a_hat x (R^T z)``, ``omega_c = omega - b + Kp e + Ki int e dt``,
``q <- q exp(omega_c dt / 2)`` with ``Kp`` :data:`MAHONY_KP` and ``Ki`` :data:`MAHONY_KI`; yaw is
the gyro's integral (unobservable without a magnetometer). The accelerometer measures gravity only
while the IMU does not accelerate: on a moving torso its specific force also carries the top's
centripetal and tangential acceleration (a loop around the rim tilts it by several degrees, for
seconds), which an always-on correction turns into a tilt error of that order. So the correction
acts only while the gyro is quiet (``|omega - b|`` below :data:`HOLD_GYRO_QUIET_RAD_S`, the torso
still: held poses and the rest at the centre); in motion the gyro alone carries the attitude.

The recording starts with ``still_s`` of the first command held (the torso at rest): the mean gyro
over those samples is the gyro bias ``b``, the mean accelerometer the initial tilt (yaw 0); those
rows are written once the still phase is over. Levelling: when the first command is symmetric
(every servo at the same angle: the torso upright by symmetry, the base level), the IMU's z axis is
the base's there, so the mean specific force's x and y components are the accelerometer's zero-g
offset across gravity (an MPU-6050's 15 mg per axis tilts the reading by about a degree); they are
subtracted from every accelerometer sample the filter uses (the ``acc_*`` columns stay as
measured) and the header's ``orientation`` line names them. Otherwise nothing is trimmed and the
initial tilt is the accelerometer's, offset included.

In a co-simulation the recording also carries the twin's true orientation of the IMU site at each
sample (``true_roll_deg, true_pitch_deg, true_yaw_deg``, same convention; ``true_theta_deg`` its
angle from the base's z axis), the reference the fused orientation is checked against; a board
recording has no such columns.

Hold flag
---------
``hold`` is 1 once the command has been unchanged for :data:`HOLD_SETTLE_S` and the gyro has stayed
below :data:`HOLD_GYRO_QUIET_RAD_S` for the last :data:`HOLD_QUIET_S`, and stays 1 until the command
changes (causal: the flag is written with each row).

Failures
--------
Every row is flushed as it is written. A write that fails (a full disk, a removed drive) stops the
recording: :attr:`Recorder.failure` says why and the stream stops cleanly; every row written before
stays in the file.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from cauto_opt.drive.protocol import PROTOCOL_VERSION, SensorSample, SensorSet
from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.model.servo import servo_angles_from_pulse_widths

__all__ = [
    "HOLD_GYRO_QUIET_RAD_S",
    "HOLD_QUIET_S",
    "HOLD_SETTLE_S",
    "MAHONY_KI",
    "MAHONY_KP",
    "MahonyFilter",
    "Recorder",
    "SYMMETRIC_COMMAND_RAD",
    "TRUE_COLUMNS",
    "design_sha256",
    "record_columns",
    "sensor_errors_line",
]

MAHONY_KP = 1.0  # [1/s]
MAHONY_KI = 0.05  # [1/s^2]
DEFAULT_STILL_S = 1.0
HOLD_SETTLE_S = 1.0
HOLD_QUIET_S = 0.25
HOLD_GYRO_QUIET_RAD_S = 0.05
#: Decimals: time [s], angles [deg], rates, accelerations, electrical values.
_FMT = {"time": "%.6f", "deg": "%.6f", "rate": "%.6f", "acc": "%.5f", "N": "%.5f", "V": "%.4f", "A": "%.5f", "W": "%.4f"}


def design_sha256(design: Design) -> str:
    """sha256 of the design's canonical JSON (every field, sorted keys): the same design, the same hash,
    whether it came from a preset or a file."""
    text = json.dumps(dataclasses.asdict(design), sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


#: The co-simulation's extra columns: the twin's true orientation of the IMU site.
TRUE_COLUMNS = ("true_roll_deg", "true_pitch_deg", "true_yaw_deg", "true_theta_deg")
#: A first command whose servo angles differ by less than this is symmetric (levelling) [rad].
SYMMETRIC_COMMAND_RAD = 1e-4


def sensor_errors_line(sensors: SensorSet, bias_scale: float = 1.0) -> str:
    """The ``# sensor_errors:`` value: the fitted devices' systematic errors as standard deviations
    (:mod:`cauto_opt.drive.sensors`: the MPU-6050's sensitivity error per axis, on z together with its
    zero-g offset along gravity, which levelling cannot see and which scales the tilt like a z
    sensitivity error; each load cell's gain and residual zero [N]), times ``bias_scale`` (a
    co-simulation's device bias scale); empty without such devices."""
    from cauto_opt.drive import sensors as dev

    parts = []
    if sensors.imu:
        xy, z = bias_scale * dev.IMU_SENSITIVITY_SD, bias_scale * math.hypot(dev.IMU_SENSITIVITY_SD, dev.ACC_BIAS_SD_G)
        parts.append(f"acc_x_scale {xy:.4g} acc_y_scale {xy:.4g} acc_z_scale {z:.4g}")
    if sensors.loadcells:
        parts.append(f"loadcell_gain {bias_scale * dev.LOADCELL_GAIN_SD:.4g} loadcell_zero_N {bias_scale * dev.LOADCELL_ZERO_SD_N:.4g}")
    if not parts:
        return ""
    return " ".join(parts) + " (systematic: the same on every sample; calibrate propagates them into its standard errors)"


def record_columns(n: int, sensors: SensorSet, truth: bool = False) -> list[str]:
    """Column names of a recording of ``n`` servos from a board with ``sensors`` (``truth``: a
    co-simulation's :data:`TRUE_COLUMNS` at the end)."""
    cols = ["time_s", *[f"cmd{i + 1}_deg" for i in range(n)], "roll_deg", "pitch_deg", "yaw_deg",
            "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s", "acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2"]  # fmt: skip
    k = sensors.loadcells
    if k:
        cols += [f"tension{i + 1}_N" for i in range(k)] if k == n else [f"loadcell{i + 1}_N" for i in range(k)]
    return cols + ["bus_V", "current_A", "power_W", "hold", "board_time_us", "sample", *(TRUE_COLUMNS if truth else ())]


def _rotation(q: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    """Rotation matrix of the unit quaternion (w, x, y, z), rows."""
    w, x, y, z = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))  # fmt: skip


def _euler_zyx(q: Sequence[float]) -> tuple[float, float, float]:
    r = _rotation(q)
    return (math.atan2(r[2][1], r[2][2]), -math.asin(max(-1.0, min(1.0, r[2][0]))), math.atan2(r[1][0], r[0][0]))


def _tilt(q: Sequence[float]) -> float:
    w, x, y, z = q
    return math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y))))


class MahonyFilter:
    """Attitude of the IMU in the base frame from gyro and accelerometer (module docstring); plain
    floats (a sample costs microseconds, not the tens a small-array library would).

    Parameters
    ----------
    kp, ki : float
        Proportional [1/s] and integral [1/s^2] gains.
    quiet_rad_s : float
        The accelerometer corrects only while the gyro's rate is below this [rad/s] (inf: always).
    """

    def __init__(self, kp: float = MAHONY_KP, ki: float = MAHONY_KI, quiet_rad_s: float = HOLD_GYRO_QUIET_RAD_S) -> None:
        self.kp, self.ki = float(kp), float(ki)
        self.quiet_rad_s = float(quiet_rad_s)
        self.q = (1.0, 0.0, 0.0, 0.0)
        self.integral = [0.0, 0.0, 0.0]

    def reset_from_accelerometer(self, acc: Sequence[float]) -> None:
        """Tilt from one specific force (yaw 0): roll = atan2(a_y, a_z), pitch = atan2(-a_x, |a_yz|)."""
        ax, ay, az = (float(v) for v in acc)
        roll, pitch = math.atan2(ay, az), math.atan2(-ax, math.hypot(ay, az))
        cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
        self.q = (cr * cp, sr * cp, cr * sp, -sr * sp)  # Ry(pitch) Rx(roll)
        self.integral = [0.0, 0.0, 0.0]

    def update(self, gyro_rad_s: Sequence[float], acc_m_s2: Sequence[float], dt: float) -> None:
        """One step of ``dt`` seconds (gyro already bias-corrected)."""
        gx, gy, gz = (float(v) for v in gyro_rad_s)
        ax, ay, az = (float(v) for v in acc_m_s2)
        if not (math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)) or not dt > 0:
            return
        w, x, y, z = self.q
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        quiet = gx * gx + gy * gy + gz * gz < self.quiet_rad_s * self.quiet_rad_s
        if quiet and math.isfinite(norm) and norm > 1e-6:
            ax, ay, az = ax / norm, ay / norm, az / norm
            vx, vy, vz = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)  # R^T z: estimated up
            ex, ey, ez = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx
            i = self.integral
            i[0] += self.ki * ex * dt
            i[1] += self.ki * ey * dt
            i[2] += self.ki * ez * dt
            gx, gy, gz = gx + self.kp * ex + i[0], gy + self.kp * ey + i[1], gz + self.kp * ez + i[2]
        rate = math.sqrt(gx * gx + gy * gy + gz * gz)
        angle = rate * dt
        if angle > 0:
            c, k = math.cos(angle / 2), math.sin(angle / 2) / rate
            bx, by, bz = gx * k, gy * k, gz * k
            w, x, y, z = (w * c - x * bx - y * by - z * bz, w * bx + x * c + y * bz - z * by,
                          w * by - x * bz + y * c + z * bx, w * bz + x * by - y * bx + z * c)  # fmt: skip
            n = math.sqrt(w * w + x * x + y * y + z * z)
            self.q = (w / n, x / n, y / n, z / n)

    def euler_zyx(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) [rad] of ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
        return _euler_zyx(self.q)

    def bending_angle(self) -> float:
        """Angle between the IMU's z axis and the base's z axis [rad] (the torso's theta)."""
        return _tilt(self.q)


def _fmt(v: float, f: str) -> str:
    return "nan" if not math.isfinite(v) else f % v


class Recorder:
    """Writes a recording (module docstring) from the samples a :class:`~cauto_opt.drive.serial_link.ServoLink` hands on.

    Parameters
    ----------
    out : str, Path or text file object
        Where to write (a path is opened for writing, UTF-8; a file object is written as is).
    design : Design
        The host's design (commands -> angles, header hash).
    provenance : dict
        ``firmware``, ``port`` and optionally ``plant_design_sha256``, ``sensor_seed``,
        ``sensor_noise_scale`` and ``sensor_bias_scale`` (the co-simulated devices' scales).
    simulated_clock : bool
        Co-simulation: ``time_s`` is the board's (simulated) clock itself.
    still_s : float
        Length of the still phase at the start [s] (gyro bias, initial tilt).
    start_utc : str, optional
        The start time written in the header (default: now).
    truth : callable, optional
        Co-simulation: ``truth(t_s)`` the twin's true IMU orientation (w, x, y, z) at board time
        ``t_s`` or None (:meth:`cauto_opt.cosim.plant.TwinPlant.true_orientation_at`); written as
        :data:`TRUE_COLUMNS`.
    """

    def __init__(self, out: str | Path | IO[str], design: Design, provenance: dict[str, Any], simulated_clock: bool = False,
                 still_s: float = DEFAULT_STILL_S, start_utc: str | None = None, host_start: float = 0.0,
                 truth: Callable[[float], Sequence[float] | None] | None = None) -> None:  # fmt: skip
        if not (math.isfinite(still_s) and still_s >= 0):
            raise InputError("--still-s", still_s, "a duration >= 0 s")
        self.design = design
        self.n = design.n_tendons
        self.provenance = dict(provenance)
        self.simulated_clock = simulated_clock
        self.still_s = float(still_s)
        self.start_utc = start_utc or _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
        self.host_start = float(host_start)
        self._own = not hasattr(out, "write")
        self.path = Path(out) if self._own else None
        self._f: IO[str] | None = None if self._own else out  # type: ignore[assignment]
        self.rows_written = 0
        self.samples_before_first_command = 0
        self.failure: str | None = None
        self.filter = MahonyFilter()
        self.gyro_bias = [0.0, 0.0, 0.0]
        self.acc_offset = [0.0, 0.0, 0.0]
        self.levelled: bool | None = None  # decided at the end of the still phase
        self.truth = truth
        self._header_written = False
        self._cmd_deg: list[str] = []
        self.columns: list[str] | None = None
        self.sensors: SensorSet | None = None
        self.last: dict[str, float] = {}
        self._still: list[tuple] = []
        self._still_done = self.still_s == 0
        self._t0_board: int | None = None
        self._t_anchor = 0.0
        self._unwrap = 0
        self._prev_us: int | None = None
        self._prev_t: float | None = None
        self._cmd_prev: tuple[int, ...] | None = None
        self._cmd_since = 0.0
        self._quiet_since: float | None = None
        self._hold = False

    # ------------------------------------------------------------------ header
    def header_lines(self, sensors: SensorSet) -> list[str]:
        p = self.provenance
        if self.levelled:
            level = f"the accelerometer levelled there (offset {self.acc_offset[0]:+.5f} {self.acc_offset[1]:+.5f} m/s^2 on x y)"
        else:
            level = "the accelerometer not levelled (" + ("the first command is not symmetric" if self.levelled is False else "no still phase") + ")"
        orientation = (f"fused on host (Mahony filter, Kp {self.filter.kp:g} 1/s, Ki {self.filter.ki:g} 1/s^2, the accelerometer "
                       f"correcting only while the gyro is below {self.filter.quiet_rad_s:g} rad/s; gyro bias and "
                       f"initial tilt from the first {self.still_s:g} s held still, {level}; "
                       "Z-Y-X roll/pitch/yaw of the IMU in the base frame)")  # fmt: skip
        lines = ["cauto-opt recording", f"design_sha256: {design_sha256(self.design)}", f"firmware: {p.get('firmware', '-')}",
                 f"protocol: {PROTOCOL_VERSION}", f"port: {p.get('port', '-')}", f"start_utc: {self.start_utc}",
                 f"orientation: {orientation}"]  # fmt: skip
        if p.get("plant_design_sha256"):
            lines.append(f"plant_design_sha256: {p['plant_design_sha256']}")
        lines.append(f"sensors: {sensors.token()}")
        errors = sensor_errors_line(sensors, float(p.get("sensor_bias_scale", 1.0)))
        if errors:
            lines.append(f"sensor_errors: {errors}")
        lines.append("time: simulated clock (co-simulation: host and board share it)" if self.simulated_clock else
                     "time: board clock (unwrapped), anchored at the host's receipt of the first sample")  # fmt: skip
        if p.get("sensor_seed") is not None:
            lines.append(f"sensor_seed: {p['sensor_seed']}")
        if p.get("sensor_noise_scale") is not None:
            lines.append(f"sensor_scales: noise {float(p['sensor_noise_scale']):g} bias {float(p.get('sensor_bias_scale', 1.0)):g} "
                         "(times the datasheet's; 0: ideal devices)")
        return ["# " + s for s in lines]

    def _write(self, text: str) -> bool:
        if self.failure is not None:
            return False
        try:
            if self._f is None:
                self._f = self.path.open("w", encoding="utf-8", newline="")  # type: ignore[union-attr]
            self._f.write(text)
            self._f.flush()
        except OSError as e:
            self.failure = f"writing {self.path or 'the recording'} failed after {self.rows_written} rows: {e.strerror or e}"
            return False
        return True

    def begin(self, sensors: SensorSet) -> None:
        """Start (after the handshake told the sensors): the header is written now, or with a still
        phase once it is over (its orientation line says whether the accelerometer was levelled)."""
        self.sensors = sensors
        self.columns = record_columns(self.n, sensors, truth=self.truth is not None)
        self._header_written = False
        if self._still_done:
            self._write_header()

    def _write_header(self) -> None:
        if not self._header_written and self.sensors is not None and self.columns is not None:
            self._header_written = self._write("\n".join(self.header_lines(self.sensors)) + "\n" + ",".join(self.columns) + "\n")

    # ------------------------------------------------------------------ rows
    def on_sample(self, sample: SensorSample, host_time_s: float, pulses: tuple[int, ...] | None) -> None:
        """A sample from the link (its ``on_sample`` callback); never raises on a write failure."""
        if self.failure is not None or self.columns is None:
            return
        if pulses is None:
            self.samples_before_first_command += 1
            return
        us = int(sample.board_time_us)
        if self._prev_us is not None and us < self._prev_us:
            self._unwrap += 1 << 32
        self._prev_us = us
        t_board = us + self._unwrap
        if self._t0_board is None:
            self._t0_board = t_board
            self._t_anchor = t_board / 1e6 if self.simulated_clock else host_time_s - self.host_start
        t = self._t_anchor + (t_board - self._t0_board) / 1e6
        if self._prev_t is not None and t <= self._prev_t:  # a repeated board time: the board reset
            return
        dt = 0.0 if self._prev_t is None else t - self._prev_t
        self._prev_t = t
        item = (t, dt, sample, pulses, t_board / 1e6)
        if not self._still_done:
            self._still.append(item)
            if t - self._still[0][0] < self.still_s - 1e-9:
                return
            self._end_still()
            return
        self._row(*item)

    def _end_still(self) -> None:
        self._still_done = True
        gyros = np.array([s.gyro_rad_s for _, _, s, _, _ in self._still], float)
        accs = np.array([s.acc_m_s2 for _, _, s, _, _ in self._still], float)
        if gyros.size and np.any(np.isfinite(gyros)):
            self.gyro_bias = np.nan_to_num(np.nanmean(gyros, axis=0)).tolist()
        angles = servo_angles_from_pulse_widths(self.design, np.asarray(self._still[0][3], float)) if self._still else np.zeros(1)
        self.levelled = False
        if accs.size and np.any(np.isfinite(accs)):
            mean = np.nan_to_num(np.nanmean(accs, axis=0))
            if float(np.ptp(angles)) < SYMMETRIC_COMMAND_RAD and mean[2] > 0:  # upright: up is the IMU's z
                self.acc_offset = [float(mean[0]), float(mean[1]), 0.0]
                self.levelled = True
                mean = mean - np.asarray(self.acc_offset)
            self.filter.reset_from_accelerometer(mean)
        self._write_header()
        items, self._still = self._still, []
        for i, item in enumerate(items):
            self._row(*item, first=i == 0)

    def _row(self, t: float, dt: float, s: SensorSample, pulses: tuple[int, ...], t_board_s: float, first: bool = False) -> None:
        b, o = self.gyro_bias, self.acc_offset
        gyro = [s.gyro_rad_s[0] - b[0], s.gyro_rad_s[1] - b[1], s.gyro_rad_s[2] - b[2]]
        if not first:
            self.filter.update(gyro, (s.acc_m_s2[0] - o[0], s.acc_m_s2[1] - o[1], s.acc_m_s2[2] - o[2]), dt)
        roll, pitch, yaw = (math.degrees(a) for a in self.filter.euler_zyx())
        # hold flag (causal)
        if pulses != self._cmd_prev:
            self._cmd_prev, self._cmd_since, self._hold, self._quiet_since = pulses, t, False, None
            self._cmd_deg = [_FMT["deg"] % math.degrees(c) for c in servo_angles_from_pulse_widths(self.design, np.asarray(pulses, float))]
        cmd_deg = self._cmd_deg
        g = math.sqrt(sum(v * v for v in gyro))
        g = g if math.isfinite(g) else math.inf
        if g >= HOLD_GYRO_QUIET_RAD_S:
            self._quiet_since = None
        elif self._quiet_since is None:
            self._quiet_since = t
        if not self._hold and t - self._cmd_since >= HOLD_SETTLE_S - 1e-9 and self._quiet_since is not None \
                and t - self._quiet_since >= HOLD_QUIET_S - 1e-9:  # fmt: skip
            self._hold = True
        f = _FMT
        vals = [f["time"] % t, *cmd_deg, *(_fmt(a, f["deg"]) for a in (roll, pitch, yaw)),
                *(_fmt(v, f["rate"]) for v in gyro), *(_fmt(v, f["acc"]) for v in s.acc_m_s2)]  # fmt: skip
        if s.tensions_N is not None:
            vals += [_fmt(v, f["N"]) for v in s.tensions_N]
        vals += [_fmt(s.bus_V, f["V"]), _fmt(s.current_A, f["A"]), _fmt(s.power_W, f["W"]), "1" if self._hold else "0",
                 str(s.board_time_us), str(s.counter)]  # fmt: skip
        if self.truth is not None:
            q = self.truth(t_board_s)
            true = (*_euler_zyx(q), _tilt(q)) if q is not None else (math.nan,) * 4
            vals += [_fmt(math.degrees(a), f["deg"]) for a in true]
        self.last = {"time_s": t, "theta_deg": math.degrees(self.filter.bending_angle()), "power_W": s.power_W}
        if self._write(",".join(vals) + "\n"):
            self.rows_written += 1

    def finish(self) -> None:
        """Write what the still phase holds back (a stream shorter than it) and close a file this recorder opened."""
        if not self._still_done and self._still:
            self._end_still()
        self._write_header()
        if self._own and self._f is not None:
            try:
                self._f.close()
            except OSError as e:
                if self.failure is None:
                    self.failure = f"closing {self.path} failed: {e.strerror or e}"

    def summary(self) -> dict[str, Any]:
        return {"file": str(self.path) if self.path else None, "rows": self.rows_written,
                "samples_before_first_command": self.samples_before_first_command,
                "gyro_bias_rad_s": list(self.gyro_bias), "failure": self.failure}  # fmt: skip
