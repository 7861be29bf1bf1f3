"""The paper's experiment (its Figs. 8-12 and Table 3) from a recording, beside the model and the twin.

A recording is a calibration log with the sensing board's extra columns and a provenance header
(:mod:`cauto_opt.calibration.log`; ``cauto-opt stream --record`` writes it). :func:`analyse_recording`
computes, on a uniform clock at the recording's median sample interval:

* the bending about x and y, theta and delta-phi from the IMU orientation (:mod:`.signals`);
* the endpoint of the backbone centreline that the measured orientation means (the design's forward
  kinematics at the measured theta, phi, delta-phi and no elongation), for the top view against the
  workspace border of :func:`cauto_opt.analysis.workspace.geometric_workspace` (paper Fig. 10);
* alpha_theta and alpha_z from the gyro (:func:`.signals.angular_accelerations`, the filter stated);
* the supply power (``power_W``, else ``bus_V * current_A``);

and the same quantities for two predictions of the same commands (the commands as recorded, held
between samples; a command first logged on a row acts from that row's time, see
:func:`_command_times`):

* **model** (quasi-static): the project's slack-tendon statics of each command
  (:func:`cauto_opt.analysis.ik.forward_statics_from_servo_angles`, the design's backbone model and
  carried mass), its orientation differentiated twice with the same filter. It has no dynamics: its
  accelerations are those of the commands' own steps, and it predicts no electrical power.
* **twin**: the MuJoCo replay of the commands (:func:`cauto_opt.twin.replay.replay`: servo slew,
  1 ms steps, from rest under the first command), analysed exactly as the recording. Its power is
  the supply power that the co-simulation's servo power model
  (:class:`cauto_opt.drive.sensors.ServoPowerModel`) gives for the twin's tensions and shaft speeds.

Delta-phi is reported relative to its value at rest before the motion (the median over the first
samples while the gyro stays below :data:`REST_GYRO_RAD_S`, at most :data:`DPHI_REFERENCE_S`; the
first sample when the motion starts at once): an IMU's yaw has no absolute reference without a
magnetometer, and its mounting adds a constant.
Table 3 lists the largest |value| of each quantity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.calibration.log import CalibrationLog, read_log
from cauto_opt.errors import InputError
from cauto_opt.experiment.signals import (
    DerivativeFilter,
    angular_accelerations,
    angular_velocity_from_rotations,
    uniform_clock,
)
from cauto_opt.model.design import Design
from cauto_opt.model.orientation import bending_from_rotation, rotation_from_euler_zyx

__all__ = ["DPHI_REFERENCE_S", "PAPER_TABLE3", "SENSITIVITY_WINDOWS_S", "ExperimentResult", "ExperimentSeries",
           "Table3Row", "analyse_log", "analyse_recording", "recording_series"]

#: Delta-phi is measured from its median at rest over at most this first part of each source [s].
DPHI_REFERENCE_S = 0.5
#: Gyro magnitude below which the torso counts as at rest (the delta-phi reference) [rad/s].
REST_GYRO_RAD_S = 0.02
#: Derivative windows of the acceleration sensitivity table [s].
SENSITIVITY_WINDOWS_S = (0.02, 0.05, 0.1, 0.2)
#: At most this many distinct commands are solved for the quasi-static model (a uniform stride
#: above it; the bending coordinates are interpolated in time between them).
MODEL_MAX_COMMANDS = 600
#: What the twin's power is.
TWIN_POWER_KIND = "supply power of the servo power model (drive.sensors.ServoPowerModel) from the twin's tensions and shaft speeds"
#: Recordings with a sample interval above this cannot resolve the experiment's motion [s].
MAX_SAMPLE_INTERVAL_S = 0.1
#: Board clock period (``board_time_us`` is modulo 2^32 us).
BOARD_CLOCK_WRAP_US = 2**32
#: Sample counter period (``sample`` is modulo 65536).
SAMPLE_COUNTER_WRAP = 65536

#: The paper's Table 3 (and Fig. 12's "below 15 W"): key -> (value, text).
PAPER_TABLE3: dict[str, tuple[float, str]] = {
    "theta_deg": (17.95, "17.95"),
    "dphi_deg": (1.54, "1.54"),
    "alpha_theta_rad_s2": (35.75, "35.75"),
    "alpha_z_rad_s2": (8.32, "8.32"),
    "power_W": (15.0, "< 15"),
}
_QUANTITIES = (
    ("theta_deg", "largest bending angle theta", "deg"),
    ("dphi_deg", "largest torsion delta-phi (absolute)", "deg"),
    ("alpha_theta_rad_s2", "largest alpha_theta about the bending axis (absolute)", "rad/s^2"),
    ("alpha_z_rad_s2", "largest alpha_z about the backbone axis (absolute)", "rad/s^2"),
    ("power_W", "largest supply power", "W"),
)


@dataclass(frozen=True)
class ExperimentSeries:
    """One source (recording, model or twin) on a uniform clock.

    Attributes
    ----------
    label : str
    time_s : ndarray, shape (K,)
    theta_deg, phi_deg, dphi_deg : ndarray, shape (K,)
        Bending angle, direction, torsion (delta-phi from its start median) [deg].
    bend_x_deg, bend_y_deg : ndarray, shape (K,)
        Bending about x0 and y0 (rotation-vector components) [deg].
    alpha_theta_rad_s2, alpha_z_rad_s2 : ndarray, shape (K,)
    endpoint_mm : ndarray, shape (K, 3)
        Endpoint of the backbone centreline the orientation means, in {S0} [mm].
    power_W : ndarray, shape (K,), or None
        Supply power (recording), mechanical spool power (twin), None (model or no monitor).
    power_kind : str
        What ``power_W`` is ("" when None).
    """

    label: str
    time_s: np.ndarray
    theta_deg: np.ndarray
    phi_deg: np.ndarray
    dphi_deg: np.ndarray
    bend_x_deg: np.ndarray
    bend_y_deg: np.ndarray
    alpha_theta_rad_s2: np.ndarray
    alpha_z_rad_s2: np.ndarray
    endpoint_mm: np.ndarray
    power_W: np.ndarray | None = None
    power_kind: str = ""

    def peaks(self) -> dict[str, float | None]:
        """Table 3's figures of this source: the largest |value| of each quantity."""

        def top(x: np.ndarray | None) -> float | None:
            if x is None or not np.any(np.isfinite(x)):
                return None
            return float(np.nanmax(np.abs(x)))

        return {"theta_deg": top(self.theta_deg), "dphi_deg": top(self.dphi_deg),
                "alpha_theta_rad_s2": top(self.alpha_theta_rad_s2), "alpha_z_rad_s2": top(self.alpha_z_rad_s2),
                "power_W": top(self.power_W)}  # fmt: skip


@dataclass(frozen=True)
class Table3Row:
    """One row of Table 3: a quantity as the paper, the recording, the model and the twin give it."""

    key: str
    quantity: str
    unit: str
    paper: float | None
    paper_text: str
    recording: float | None
    model: float | None
    twin: float | None

    @property
    def recording_minus_model(self) -> float | None:
        return None if self.recording is None or self.model is None else self.recording - self.model

    @property
    def recording_minus_twin(self) -> float | None:
        return None if self.recording is None or self.twin is None else self.recording - self.twin

    def as_dict(self) -> dict[str, Any]:
        return {"key": self.key, "quantity": self.quantity, "unit": self.unit, "paper": self.paper,
                "paper_text": self.paper_text, "recording": self.recording, "model": self.model, "twin": self.twin,
                "recording_minus_model": self.recording_minus_model, "recording_minus_twin": self.recording_minus_twin}  # fmt: skip


@dataclass(frozen=True)
class ExperimentResult:
    """Everything the experiment's figures and Table 3 show.

    Attributes
    ----------
    source : str
        The recording file.
    design_name : str
        The design the model and the twin predict with.
    provenance : tuple of (str, str)
        The recording's ``# key: value`` header.
    recording, model, twin : ExperimentSeries (model/twin None when not computed)
    table : tuple of Table3Row
    sensitivity : tuple of (float, int, float, float)
        ``(window_s, window samples, alpha_theta max, alpha_z max)`` of the recording per derivative
        window (a window shorter than the filter's fewest samples is widened to them).
    filter_text : str
        How the gyro was differentiated.
    workspace_border_mm : ndarray, shape (P, 3)
        Endpoint on the geometric workspace border, in {S0} [mm].
    samples : int
        Rows of the recording.
    sample_rate_hz : float
        Median rate of the recording.
    lost_samples : int or None
        Gaps of the board's sample counter (None without the column).
    clock : str
        Which clock the derivative used ("board_time_us" or "time_s").
    notes : tuple of str
        Caveats found while analysing (design hash mismatch, no power monitor, ...).
    """

    source: str
    design_name: str
    provenance: tuple[tuple[str, str], ...]
    recording: ExperimentSeries
    model: ExperimentSeries | None
    twin: ExperimentSeries | None
    table: tuple[Table3Row, ...]
    sensitivity: tuple[tuple[float, int, float, float], ...]
    filter_text: str
    workspace_border_mm: np.ndarray
    samples: int
    sample_rate_hz: float
    lost_samples: int | None
    clock: str
    notes: tuple[str, ...] = field(default=())

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures (no time series)."""
        return {
            "recording": self.source,
            "design": self.design_name,
            "provenance": dict(self.provenance),
            "samples": self.samples,
            "sample_rate_hz": self.sample_rate_hz,
            "lost_samples": self.lost_samples,
            "clock": self.clock,
            "acceleration_filter": self.filter_text,
            "table3": [r.as_dict() for r in self.table],
            "acceleration_window_sensitivity": [{"window_s": w, "window_samples": k, "alpha_theta_rad_s2": a, "alpha_z_rad_s2": z}
                                                for w, k, a, z in self.sensitivity],  # fmt: skip
            "power_kind": {s.label: s.power_kind for s in (self.recording, self.model, self.twin) if s is not None and s.power_kind},
            "notes": list(self.notes),
        }


# ------------------------------------------------------------------------------------------ clocks


def _unwrap(values: np.ndarray, period: float) -> np.ndarray:
    steps = np.diff(values)
    steps = np.where(steps < 0, steps + period, steps)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _clock(log: CalibrationLog) -> tuple[np.ndarray, str]:
    """Sample times for differentiation: the board's clock (unwrapped) when logged on every sample, else time_s."""
    bt = log.board_time_us
    if bt is not None and np.all(np.isfinite(bt)):
        t = _unwrap(bt, BOARD_CLOCK_WRAP_US) * 1e-6
        if np.all(np.diff(t) > 0):
            return t, "board_time_us"
    return log.time_s - log.time_s[0], "time_s"


def _lost_samples(log: CalibrationLog) -> int | None:
    s = log.sample
    if s is None or not np.all(np.isfinite(s)):
        return None
    steps = np.diff(s) % SAMPLE_COUNTER_WRAP
    return int(np.sum(np.maximum(steps - 1, 0)))


def _interp(t_new: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, float)
    if y.ndim == 1:
        return np.interp(t_new, t, y)
    return np.column_stack([np.interp(t_new, t, y[:, j]) for j in range(y.shape[1])])


def _hold(t_new: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Zero-order hold of rows ``y`` (the value of the last sample at or before each new time)."""
    k = np.clip(np.searchsorted(t, t_new + 1e-9, side="right") - 1, 0, len(t) - 1)
    return np.asarray(y)[k]


# ------------------------------------------------------------------------------------------ series


def _endpoint_mm(design: Design, bend: np.ndarray) -> np.ndarray:
    """Endpoint [mm] at the measured (theta, phi, dphi) and no elongation (the design's forward kinematics)."""
    from cauto_opt.model.kinematics import position_from_configuration

    q = np.column_stack([bend[:, 0], bend[:, 1], np.zeros(len(bend)), bend[:, 2]])
    return 1e3 * np.asarray(position_from_configuration(design, q))


def _rest_end(t: np.ndarray, gyro: np.ndarray) -> int:
    """Samples at rest before the motion: while the gyro stays below :data:`REST_GYRO_RAD_S`, at most
    :data:`DPHI_REFERENCE_S` (0 when it moves at once)."""
    moving = np.flatnonzero(np.linalg.norm(gyro, axis=1) > REST_GYRO_RAD_S)
    end = int(moving[0]) if moving.size else t.size
    return min(end, int(np.searchsorted(t, t[0] + DPHI_REFERENCE_S, side="right")))


def _dphi_reference(t: np.ndarray, dphi: np.ndarray, gyro: np.ndarray) -> float:
    """Delta-phi at rest before the motion (:func:`_rest_end`); the first sample when it moves at once."""
    return float(np.median(dphi[: max(_rest_end(t, gyro), 1)]))


def _series(label: str, design: Design, t: np.ndarray, rot: np.ndarray, gyro: np.ndarray, flt: DerivativeFilter,
            power: np.ndarray | None = None, power_kind: str = "") -> ExperimentSeries:  # fmt: skip
    """A series from uniformly sampled rotations and gyro (IMU axes)."""
    dt = float(t[1] - t[0])
    bend = bending_from_rotation(rot)
    theta, phi, dphi = bend[:, 0], bend[:, 1], bend[:, 2]
    dphi = np.angle(np.exp(1j * (dphi - _dphi_reference(t, dphi, gyro))))
    a_theta, a_z = angular_accelerations(rot, gyro, dt, flt)
    return ExperimentSeries(label=label, time_s=t - t[0], theta_deg=np.degrees(theta), phi_deg=np.degrees(phi),
                            dphi_deg=np.degrees(dphi), bend_x_deg=np.degrees(-theta * np.sin(phi)),
                            bend_y_deg=np.degrees(theta * np.cos(phi)), alpha_theta_rad_s2=a_theta, alpha_z_rad_s2=a_z,
                            endpoint_mm=_endpoint_mm(design, bend), power_W=power, power_kind=power_kind if power is not None else "")  # fmt: skip


def _check_rate(log: CalibrationLog, t: np.ndarray) -> None:
    dt = float(np.median(np.diff(t)))
    if dt > MAX_SAMPLE_INTERVAL_S:
        raise InputError(f"{log.source}: time_s", f"median sample interval {dt:.4g} s",
                         f"a recording sampled at >= {1 / MAX_SAMPLE_INTERVAL_S:g} Hz (the board samples at >= 100 Hz)")  # fmt: skip


def _power(log: CalibrationLog) -> tuple[np.ndarray | None, str]:
    if log.power_W is not None and np.any(np.isfinite(log.power_W)):
        return log.power_W, "supply power (power_W, the current monitor)"
    if log.bus_V is not None and log.current_A is not None and np.any(np.isfinite(log.bus_V * log.current_A)):
        return log.bus_V * log.current_A, "supply power (bus_V x current_A)"
    return None, ""


def recording_series(design: Design, log: CalibrationLog, flt: DerivativeFilter, label: str = "recording") -> tuple[ExperimentSeries, str]:
    """The recording's series and the clock used ("board_time_us" or "time_s")."""
    t_raw, clock = _clock(log)
    _check_rate(log, t_raw)
    t = uniform_clock(t_raw)
    rpy = np.column_stack([log.imu_rad[:, 0], log.imu_rad[:, 1], np.unwrap(log.imu_rad[:, 2])])
    rot = rotation_from_euler_zyx(_interp(t, t_raw, rpy))
    gyro = _interp(t, t_raw, log.gyro_rad_s)
    power, kind = _power(log)
    if power is not None:
        ok = np.isfinite(power)
        power = np.interp(t, t_raw[ok], power[ok]) if np.count_nonzero(ok) >= 2 else None
    return _series(label, design, t, rot, gyro, flt, power, kind), clock


def _command_times(t_raw: np.ndarray) -> np.ndarray:
    """When each row's command takes effect: at the row's own time.

    A row logs the command in force at its instant (as the twin replay's log does); a recording's
    true send instant lies between the row that first shows a command and the row before, so this
    is at most one sample interval late."""
    return np.asarray(t_raw, float)


def _commands_on(t_new: np.ndarray, log: CalibrationLog, t_raw: np.ndarray) -> np.ndarray:
    return _hold(t_new, _command_times(t_raw), log.commands_rad)


def model_series(design: Design, log: CalibrationLog, t: np.ndarray, t_raw: np.ndarray,
                 flt: DerivativeFilter) -> tuple[ExperimentSeries, int, int]:  # fmt: skip
    """The quasi-static model's series of the recorded commands (see the module docstring), the number of
    distinct commands solved and of those whose statics did not converge."""
    from cauto_opt.analysis.ik import forward_statics_from_servo_angles
    from cauto_opt.model.kinematics import transform_from_bending_coordinates
    from cauto_opt.model.statics import Load

    cmd = _commands_on(t, log, t_raw)
    change = np.concatenate([[True], np.any(np.diff(cmd, axis=0) != 0.0, axis=1)])
    idx = np.flatnonzero(change)
    if idx.size > MODEL_MAX_COMMANDS:
        idx = idx[np.unique(np.round(np.linspace(0, idx.size - 1, MODEL_MAX_COMMANDS)).astype(int))]
    distinct, inverse = np.unique(cmd[idx], axis=0, return_inverse=True)
    res = forward_statics_from_servo_angles(design, distinct, Load.from_design(design))
    b_idx = np.asarray(res.bending_coordinates)[..., :4][inverse.reshape(-1)]
    # each solved command holds until the next change; between strided solves, interpolate in time
    if idx.size == int(np.count_nonzero(change)):
        b = _hold(t, t[idx], b_idx)
    else:
        b = _interp(t, t[idx], b_idx)
    rot = np.asarray(transform_from_bending_coordinates(design, b))[..., :3, :3]
    gyro = angular_velocity_from_rotations(rot, float(t[1] - t[0]))
    failed = int(np.count_nonzero(~np.asarray(res.converged, bool)))
    return _series("model (quasi-static)", design, t, rot, gyro, flt), int(distinct.shape[0]), failed


def twin_series(design: Design, log: CalibrationLog, t: np.ndarray, t_raw: np.ndarray, flt: DerivativeFilter) -> ExperimentSeries:
    """The twin replay's series of the recorded commands (see the module docstring)."""
    from cauto_opt.twin.replay import ServoCommands, replay

    cmd = log.commands_rad
    change = np.concatenate([[True], np.any(np.diff(cmd, axis=0) != 0.0, axis=1)])
    t_cmd = _command_times(t_raw)[change] - t_raw[0]
    end = float(t_raw[-1] - t_raw[0])
    res = replay(design, ServoCommands(t_cmd, cmd[change], source=log.source), settle_s=max(0.0, end - float(t_cmd[-1])),
                 plan_max_samples=2)  # fmt: skip
    tt = res.column("time_s")
    rpy = np.radians(np.column_stack([res.column(c) for c in ("roll_deg", "pitch_deg", "yaw_deg")]))
    rpy[:, 2] = np.unwrap(rpy[:, 2])
    tu = t - t[0]
    rot = rotation_from_euler_zyx(_interp(tu, tt, rpy))
    # the gyro averaged over each sample interval of the recording (the replay steps at 1 ms)
    gyro_1ms = np.column_stack([res.column(c) for c in ("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s")])
    gyro = _interp(tu, tt, gyro_1ms)
    power = _twin_power(design, res, tu)
    return _series("twin", design, t, rot, gyro, flt, power, TWIN_POWER_KIND)


def _twin_power(design: Design, res: Any, t: np.ndarray) -> np.ndarray:
    """Supply power the servo power model predicts from the replay on the clock ``t`` [W].

    :class:`cauto_opt.drive.sensors.ServoPowerModel` (the co-simulation's): output torque ``F rho``
    and shaft speed ``-d l_paid / dt / rho`` (positive winding against the tension; ``l_paid`` the
    tendon length the shaft pays out, set point plus the servo loop's deflection), the speed the
    mean over each sample interval of ``t``, as the co-simulated monitor sees it."""
    from cauto_opt.drive.sensors import ServoPowerModel
    from cauto_opt.model.servo import tendon_lengths_from_servo_angles

    n = design.n_tendons
    tt = res.column("time_s")
    shaft = np.radians(np.column_stack([res.column(f"servo{i + 1}_deg") for i in range(n)]))
    tension = np.column_stack([res.column(f"tension{i + 1}_N") for i in range(n)])
    paid = _interp(t, tt, tendon_lengths_from_servo_angles(design, shaft))
    speed = np.zeros_like(paid)
    speed[1:] = -np.diff(paid, axis=0) / np.diff(t)[:, None] / design.spool_radius_m
    torque = _interp(t, tt, tension) * design.spool_radius_m
    model = ServoPowerModel()
    return np.array([model.bus(torque[k], speed[k])[2] for k in range(t.size)])


# ------------------------------------------------------------------------------------------ table


def _design_notes(design: Design, log: CalibrationLog) -> list[str]:
    """Caveats of the header: a plain log, a recording made with another design, the plant of a co-simulation."""
    from cauto_opt.drive.record import design_sha256

    notes = []
    prov = log.provenance_dict()
    if not log.is_recording:
        notes.append("the file has no '# cauto-opt recording' header: a plain calibration log, no provenance")
    ours = design_sha256(design)
    host = prov.get("design_sha256", "").strip()
    if host and host != ours:
        notes.append(f"the recording's host planned with design {host[:12]}..., the predictions use {design.name} "
                     f"({ours[:12]}...)")  # fmt: skip
    plant = prov.get("plant_design_sha256", "").strip()
    if plant:
        notes.append("co-simulated recording, the plant is the design the predictions use" if plant == ours else
                     f"co-simulated recording: the plant was another design ({plant[:12]}...) than the predictions' "
                     f"{design.name} ({ours[:12]}...)")  # fmt: skip
    return notes


def _rest_notes(log: CalibrationLog) -> list[str]:
    """The bending the IMU reads at rest before the motion (IMU mounting or accelerometer bias), when above 0.5 deg."""
    t, _ = _clock(log)
    end = _rest_end(t, log.gyro_rad_s)
    if end < 2:
        return []
    theta0 = float(np.degrees(np.median(bending_from_rotation(rotation_from_euler_zyx(log.imu_rad[:end]))[:, 0])))
    if theta0 <= 0.5:
        return []
    return [f"the IMU reads theta = {theta0:.3g} deg at rest before the motion (the model and the twin start at their "
            "own rest pose): IMU mounting, or accelerometer bias taken as tilt by the host's fusion"]  # fmt: skip


def analyse_log(design: Design, log: CalibrationLog, flt: DerivativeFilter | None = None, model: bool = True,
                twin: bool = True) -> ExperimentResult:  # fmt: skip
    """Analyse a read recording (see the module docstring)."""
    from cauto_opt.analysis.workspace import geometric_workspace
    from cauto_opt.model.kinematics import position_from_configuration

    flt = flt or DerivativeFilter()
    rec, clock = recording_series(design, log, flt)
    t_raw, _ = _clock(log)
    t = uniform_clock(t_raw)
    dt = float(t[1] - t[0])
    mod, solved, failed = model_series(design, log, t, t_raw, flt) if model else (None, 0, 0)
    tw = twin_series(design, log, t, t_raw, flt) if twin else None
    notes = _design_notes(design, log) + _rest_notes(log)
    if failed:
        notes.append(f"the model's statics did not converge for {failed} of the {solved} distinct commands solved "
                     "(their poses are the solver's last iterate)")  # fmt: skip
    if rec.power_W is None:
        notes.append("no power in the recording (no power_W, bus_V or current_A values): Fig. 12 is empty")
    sens = []
    for w in SENSITIVITY_WINDOWS_S:
        f_w = DerivativeFilter(w, flt.order)
        try:
            s, _ = recording_series(design, log, f_w)
        except InputError:  # fewer samples than the window
            continue
        pk = s.peaks()
        sens.append((w, f_w.samples(dt), float(pk["alpha_theta_rad_s2"]), float(pk["alpha_z_rad_s2"])))
    peaks = {s.label: s.peaks() for s in (rec, mod, tw) if s is not None}
    rows = []
    for key, quantity, unit in _QUANTITIES:
        paper, paper_text = PAPER_TABLE3[key]
        rows.append(Table3Row(key=key, quantity=quantity, unit=unit, paper=paper, paper_text=paper_text,
                              recording=peaks["recording"][key], model=peaks[mod.label][key] if mod else None,
                              twin=peaks[tw.label][key] if tw else None))  # fmt: skip
    ws = geometric_workspace(design)
    if ws.empty:
        border = np.zeros((0, 3))
    else:
        phi = ws.phi
        q = np.column_stack([ws.theta_max, phi, np.zeros_like(phi), np.zeros_like(phi)])
        border = 1e3 * np.asarray(position_from_configuration(design, q))
    return ExperimentResult(source=log.source, design_name=design.name, provenance=log.provenance, recording=rec, model=mod,
                            twin=tw, table=tuple(rows), sensitivity=tuple(sens), filter_text=flt.describe(dt),
                            workspace_border_mm=border, samples=int(log.time_s.size), sample_rate_hz=1.0 / dt,
                            lost_samples=_lost_samples(log), clock=clock, notes=tuple(notes))  # fmt: skip


def analyse_recording(design: Design, path: str | Path, flt: DerivativeFilter | None = None, model: bool = True,
                      twin: bool = True) -> ExperimentResult:  # fmt: skip
    """Read a recording (:func:`cauto_opt.calibration.log.read_log`) and :func:`analyse_log` it.

    Raises
    ------
    InputError
        The recording is unreadable or malformed (the message names the file, the line and the
        field), or sampled too slowly for the experiment.
    """
    return analyse_log(design, read_log(design, path), flt, model=model, twin=twin)
