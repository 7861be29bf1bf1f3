"""The accelerometer's zero-g offset from poses related by the gyro-integrated rotation.

Why poses
---------
A static reading ``a = R^T g + b`` (specific force in the IMU frame: gravity's reaction seen in the
sensor's orientation, plus the offset ``b``) cannot separate the offset from a tilted base: a base
rolled by ``b_y / g`` reads the same as a level one with the offset ``b_y``. Turning the sensor does:
held at poses ``i`` whose orientation relative to the first pose is known from the gyro
(``v_i = R_i^T v_0`` for a vector fixed in the room, ``R_0 = I``), the readings are

    a_i = R_i^T g_0 + b        (g_0: the up direction's specific force in the first pose's frame)

linear in the six unknowns ``(g_0, b)``. Eliminating ``b`` (``a_i - a_mean = (R_i^T - R_mean^T) g_0``)
shows what makes them identifiable: ``sum_i (R_i^T - R_mean^T)^T (R_i^T - R_mean^T)`` must have full
rank, i.e. the poses must be turned about **two different axes** (turned about one axis ``n`` only,
``g_0 + t n`` and ``b - t n`` read the same for every ``t``). The square root of its smallest
eigenvalue is the turn about the weakest axis [rad]; :func:`estimate_acc_offset` refuses poses whose
weakest turn is below :attr:`OffsetCalibrationSettings.min_turn_deg`, naming it.

The estimate is weighted least squares on the poses' mean readings (each axis weighted by its
standard error, the sample standard deviation over ``sqrt(n)``), its covariance ``(A^T W A)^-1``
inflated by the reduced chi-square when that exceeds 1 (the misfit of what the model leaves out:
the gyro's integration error, the residual sway, show up as a larger stated uncertainty instead of
an overconfident one), plus the share of the sensor's **scale errors** the model does not estimate:
each axis's sensitivity of the accelerometer and of the gyro off by ``scale_sd`` (a fraction, one
standard deviation each, independent), propagated to the estimate by differentiating the fit
(readings regenerated from the fitted ``g_0, b`` with one scale off, the rotations' angles scaled
for the gyro's, refitted). It matters for ``b_z`` most: a 1 % scale error on the large ``g_z``
against the turn measured by the gyro reads as a z offset of about 0.1 m/s^2; the x/y offset,
which is what the tilt loop needs, takes only the scale error times the small horizontal ``g``.

The routine (:class:`OffsetCalibration`)
----------------------------------------
The start pose (the stream's still phase: the first reference held), then the reference bent by
:attr:`OffsetCalibrationSettings.tilt_deg` along +x, -x, +y, -y from it and back to it, each pose
held :attr:`OffsetCalibrationSettings.settle_s` (not used: the mode's sway and the loop's lags) plus
:attr:`OffsetCalibrationSettings.hold_s` (averaged). The gyro, less its bias (the start pose's mean
rate), is integrated exactly (Rodrigues, per sample, the board's sample times) from the end of the
start pose; a pose's rotation is the average of the integrated rotations over its window, projected
back onto SO(3). The torso moves open loop meanwhile; the loop closes once the offset is known.

Quasi-static moves
------------------
The routine has no reason to be fast, and its moves must not slacken a tendon of a plant that is off
the host's model. :meth:`OffsetCalibration.positions` plays them on the routine's own streaming
planner (the stream's space and shaper), each pose reached at rest, at the largest speed
fraction of 1, 1/2, 1/4 (:meth:`OffsetCalibration.speed_fraction`; the slowest if none is) whose tension forecast
(:func:`cauto_opt.analysis.trajectory.tensions.forecast_tensions`) keeps the dynamic swing within
:data:`DYNAMIC_SHARE` of the routine's static margin (its smallest static tension less
``tension_min_N``). At the stream's own speed the moves emptied a tendon of a plant 50 % heavier
on a rolled base, though the host model's forecast held: the share leaves room for such a plant.
The poses are not visited through the start pose: the moves through it are forecast like the others,
and every extra move lengthens the gyro integration the poses' rotations rest on (its drift and its
scale error grow with the time and the turn).
(:meth:`OffsetCalibration.targets`, the poses as targets with :attr:`OffsetCalibrationSettings.move_s`
per move for a caller's planner, remains for scripted tests.)
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.errors import InputError

__all__ = ["AccOffsetEstimate", "OffsetCalibration", "OffsetCalibrationSettings", "PoseReading", "estimate_acc_offset"]

STANDARD_GRAVITY = 9.80665
#: The routine's moves keep the forecast's dynamic tension swing within this share of the routine's
#: static tension margin (module docstring, *quasi-static moves*).
DYNAMIC_SHARE = 0.5
#: The slowest speed fraction the routine's choice goes down to: slower moves lengthen the gyro
#: integration the poses' rotations rest on, and in the co-simulation the z offset's error then grows
#: past its stated uncertainty (about 1.1, 1.7 and 2.3 stated sd at 1/2, 1/4 and 1/8 of the speed).
MIN_SPEED_FRACTION = 0.25
#: Longest one move of the routine may take to come to rest [s] (a guard).
_MOVE_MAX_S = 20.0


@dataclass(frozen=True)
class OffsetCalibrationSettings:
    """The start-up routine's poses and what the estimate needs (module docstring).

    Attributes
    ----------
    tilt_deg : float
        Each pose's bend from the start pose, along +x, -x, +y, -y of the bending vector [deg].
    settle_s : float
        Part of each hold not used (the mode's sway after the move, the loop's lags) [s].
    hold_s : float
        Part of each hold averaged [s].
    move_s : float
        Time given to each move between poses before the hold starts [s] (the planner's shaped move
        of ``tilt_deg`` at the stream's speed fraction fits in it).
    min_turn_deg : float
        Smallest turn about the weakest axis for the offset to count as identifiable [deg].
    min_samples : int
        Fewest good samples a pose's window must hold.
    scale_sd : float
        Sensitivity error of each accelerometer and gyro axis (one standard deviation, a fraction)
        whose share the stated uncertainty includes (the MPU-6050's datasheet tolerance is +-3 %,
        about 1 % sd).
    """

    tilt_deg: float = 10.0
    settle_s: float = 0.5
    hold_s: float = 1.0
    move_s: float = 0.8
    min_turn_deg: float = 2.0
    min_samples: int = 20
    scale_sd: float = 0.01

    def __post_init__(self) -> None:
        for name in ("tilt_deg", "hold_s", "move_s", "min_turn_deg"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(name, v, "a finite number > 0")
        if not (isinstance(self.settle_s, int | float) and math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise InputError("settle_s", self.settle_s, "a finite duration >= 0 s")
        if not (isinstance(self.scale_sd, int | float) and math.isfinite(self.scale_sd) and 0 <= self.scale_sd < 0.5):
            raise InputError("scale_sd", self.scale_sd, "a sensitivity error sd in [0, 0.5)")
        if not (isinstance(self.min_samples, int) and self.min_samples >= 2):
            raise InputError("min_samples", self.min_samples, "an integer >= 2")

    def offsets_rad(self) -> list[tuple[float, float]]:
        """The poses' bending-vector offsets from the start pose [rad], the start pose first and last."""
        t = math.radians(self.tilt_deg)
        return [(0.0, 0.0), (t, 0.0), (-t, 0.0), (0.0, t), (0.0, -t), (0.0, 0.0)]

    def duration_s(self) -> float:
        """The routine's length after the still phase [s]."""
        return (len(self.offsets_rad()) - 1) * (self.move_s + self.settle_s + self.hold_s)


@dataclass(frozen=True)
class PoseReading:
    """One held pose: its rotation relative to the first pose (``v_i = R^T v_0``), the mean
    accelerometer reading [m/s^2] and its standard error per axis [m/s^2]."""

    rotation: np.ndarray
    acc_mean_m_s2: np.ndarray
    acc_sem_m_s2: np.ndarray
    samples: int = 0


@dataclass(frozen=True)
class AccOffsetEstimate:
    """What :func:`estimate_acc_offset` found.

    Attributes
    ----------
    offset_m_s2 : ndarray (3,)
        The zero-g offset ``b`` [m/s^2] (subtract it from every reading).
    covariance : ndarray (3, 3)
        Its covariance [(m/s^2)^2] (the reduced chi-square's inflation included).
    gravity_first_pose_m_s2 : ndarray (3,)
        ``g_0``: the up direction's specific force in the first pose's frame [m/s^2].
    weakest_turn_deg : float
        The turn about the weakest axis [deg] (module docstring).
    reduced_chi2 : float
        The fit's chi-square per degree of freedom (nan without redundancy).
    poses : int
    """

    offset_m_s2: np.ndarray
    covariance: np.ndarray
    gravity_first_pose_m_s2: np.ndarray
    weakest_turn_deg: float
    reduced_chi2: float
    poses: int

    @property
    def sd_m_s2(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    def tilt_equivalent_deg(self) -> float:
        """The x/y offset as the tilt it would read as, uncorrected [deg]."""
        return math.degrees(math.atan2(math.hypot(*self.offset_m_s2[:2]), STANDARD_GRAVITY))

    def summary(self) -> dict[str, Any]:
        return {"offset_m_s2": self.offset_m_s2.tolist(), "sd_m_s2": self.sd_m_s2.tolist(),
                "tilt_equivalent_deg": self.tilt_equivalent_deg(), "gravity_first_pose_m_s2": self.gravity_first_pose_m_s2.tolist(),
                "weakest_turn_deg": self.weakest_turn_deg, "reduced_chi2": self.reduced_chi2, "poses": self.poses}  # fmt: skip

    def describe(self) -> str:
        """One line: the offset with its standard deviation per axis."""
        b, sd = self.offset_m_s2, self.sd_m_s2
        axes = " ".join(f"{n} {v:+.4f}+-{s:.4f}" for n, v, s in zip("xyz", b, sd, strict=True))
        return f"acc offset {axes} m/s^2 ({self.poses} poses, weakest turn {self.weakest_turn_deg:.1f} deg)"


def _log_so3(r: np.ndarray) -> np.ndarray:
    c = max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0))
    th = math.acos(c)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    return v * (th / math.sin(th)) if th > 1e-9 else v


def estimate_acc_offset(poses: Sequence[PoseReading], min_turn_deg: float = 2.0, scale_sd: float = 0.0) -> AccOffsetEstimate:
    """The offset ``b`` and the first pose's gravity ``g_0`` by weighted least squares on
    ``a_i = R_i^T g_0 + b`` (module docstring), with the covariance (``scale_sd``: the share of the
    sensor's scale errors included, module docstring; 0: the noise and the misfit only).

    Raises
    ------
    InputError
        Fewer than 3 poses, a rotation that is not one, a reading that is not finite, a standard error
        that is not > 0, or poses not turned about two different axes by ``min_turn_deg`` (the offset
        is then not identifiable: the error says the weakest turn).
    """
    if len(poses) < 3:
        raise InputError("poses", len(poses), "at least 3 held poses (the first and two turned about different axes)")
    rows, rhs, w = [], [], []
    rts = []
    for i, p in enumerate(poses):
        r = np.asarray(p.rotation, float)
        a = np.asarray(p.acc_mean_m_s2, float)
        s = np.asarray(p.acc_sem_m_s2, float)
        if r.shape != (3, 3) or not np.all(np.isfinite(r)) or not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise InputError(f"poses[{i}].rotation", r.tolist(), "a rotation matrix (3x3, orthonormal, det +1)")
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise InputError(f"poses[{i}].acc_mean_m_s2", a.tolist(), "3 finite readings [m/s^2]")
        if s.shape != (3,) or not np.all(np.isfinite(s)) or not np.all(s > 0):
            raise InputError(f"poses[{i}].acc_sem_m_s2", s.tolist(), "3 standard errors > 0 [m/s^2]")
        rts.append(r.T)
        rows.append(np.hstack([r.T, np.eye(3)]))
        rhs.append(a)
        w.append(1.0 / s)
    rt = np.array(rts)
    d = rt - rt.mean(axis=0)
    m = np.einsum("kji,kjl->il", d, d)
    weakest = math.degrees(math.sqrt(max(0.0, float(np.linalg.eigvalsh(m)[0]))))
    if not weakest >= min_turn_deg:
        raise InputError("poses", f"weakest turn {weakest:.3g} deg",
                         f"poses turned about two different axes by >= {min_turn_deg:g} deg each (turned about one axis only, "
                         "the offset along it and the tilt about it read the same: the offset is not identifiable)")  # fmt: skip
    a_mat = np.vstack(rows)
    y = np.concatenate(rhs)
    wv = np.concatenate(w)
    aw, yw = a_mat * wv[:, None], y * wv
    x, *_ = np.linalg.lstsq(aw, yw, rcond=None)
    cov = np.linalg.inv(aw.T @ aw)
    dof = y.size - 6
    chi2 = float(np.sum((yw - aw @ x) ** 2)) / dof if dof > 0 else math.nan
    if math.isfinite(chi2) and chi2 > 1.0:
        cov = cov * chi2
    if scale_sd > 0:
        g0 = x[:3]
        phis = [_log_so3(np.asarray(p.rotation, float)) for p in poses]
        for kind in ("acc", "gyro"):
            for axis in range(3):
                scale = np.ones(3)
                scale[axis] += scale_sd
                yp = []
                for rt_i, phi in zip(rts, phis, strict=True):
                    if kind == "acc":
                        yp.append(scale * (rt_i @ g0) + x[3:])
                    else:  # the true turn is the measured one with this axis's rate scaled back
                        yp.append(_rodrigues(phi / scale).T @ g0 + x[3:])
                xp, *_ = np.linalg.lstsq(aw, np.concatenate(yp) * wv, rcond=None)
                j = xp - x
                cov = cov + np.outer(j, j)
    return AccOffsetEstimate(offset_m_s2=x[3:], covariance=cov[3:, 3:], gravity_first_pose_m_s2=x[:3], weakest_turn_deg=weakest,
                             reduced_chi2=chi2, poses=len(poses))  # fmt: skip


def _rodrigues(w: Sequence[float]) -> np.ndarray:
    th = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + math.sin(th) / th * k + (1.0 - math.cos(th)) / (th * th) * (k @ k)


def _project_so3(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


class OffsetCalibration:
    """The start-up routine of the module docstring, driven cycle by cycle.

    ``targets(start)`` yields the planner's target for every cycle after the still phase (the stream
    steps its planner toward it and sends the open-loop command); :meth:`on_sample` takes every IMU
    sample as it arrives, the still phase's too (they are the first pose). :meth:`finish` estimates
    (:func:`estimate_acc_offset`); a failure (not identifiable, too few samples) is kept in
    :attr:`error`, not raised: the stream goes on uncalibrated and says so.
    """

    def __init__(self, settings: OffsetCalibrationSettings, rate_hz: float) -> None:
        self.settings = settings
        self.rate_hz = float(rate_hz)
        self._window: int | None = 0  # the still phase is pose 0
        self._samples: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._r = np.eye(3)
        self._bias: np.ndarray | None = None
        self._prev_us: int | None = None
        self.estimate: AccOffsetEstimate | None = None
        self.error: str | None = None
        self.last_acc_m_s2: np.ndarray | None = None  # the last pose's mean reading (the start pose again)
        self.done = False
        #: the length of the routine :meth:`positions` played [s] (None before)
        self.length_s: float | None = None
        #: the speed fractions :meth:`speed_fraction` tried, with their forecasts
        self.forecasts: list[dict[str, float]] = []
        self._fraction: tuple[Any, float] | None = None

    def positions(self, planner: Any) -> Iterator[tuple[float, float]]:
        """The bending vector to command per cycle after the still phase (module docstring, *quasi-static
        moves*): the routine's own streaming planner from ``planner``'s position (at rest), in its space,
        at its rate and with its shaper, at :meth:`speed_fraction`'s speed, each pose reached at rest and held :attr:`OffsetCalibrationSettings.settle_s` plus
        :attr:`OffsetCalibrationSettings.hold_s` (averaged) once at rest. Ends at rest at the start pose,
        so ``planner`` (not stepped meanwhile) goes on from where it is. :attr:`length_s` is its length."""
        start = (float(planner.position[0]), float(planner.position[1]))
        shaper = getattr(planner, "shaper", None)
        fraction = self.speed_fraction(planner.space, start, shaper)
        rows = self._play(planner.space, start, shaper, fraction)[0]
        self.length_s = len(rows) / self.rate_hz
        self._begin_rotation()
        for x, y, window in rows:
            self._window = window
            yield (x, y)
        self._window = None

    def _play(self, space: Any, start: tuple[float, float], shaper: Any, fraction: float) -> tuple[list, np.ndarray]:
        """The routine's cycles ``(x, y, window)`` at ``fraction`` and its (position, velocity,
        acceleration) per cycle, shape (K, 6)."""
        from cauto_opt.analysis.trajectory import StreamingPlanner

        s = self.settings
        p = StreamingPlanner(space, self.rate_hz, fraction, start=start, shaper=shaper)
        n_settle, n_hold = (int(round(v * self.rate_hz)) for v in (s.settle_s, s.hold_s))
        cap = int(round(_MOVE_MAX_S * self.rate_hz))
        rows: list[tuple[float, float, int | None]] = []
        states: list[tuple[float, ...]] = []

        def cycle(target: tuple[float, float], window: int | None) -> None:
            p.step(*target)
            rows.append((p.position[0], p.position[1], window))
            states.append((*p.position, *p.velocity, *p.acceleration))

        def go(target: tuple[float, float]) -> None:
            for _ in range(cap):
                cycle(target, None)
                if p.finished and math.hypot(p.target[0] - target[0], p.target[1] - target[1]) < 1e-12:
                    return
            raise InputError("acc calibration move", f"to {target} not at rest after {_MOVE_MAX_S} s", "a move the planner completes")

        for i, (dx, dy) in enumerate(s.offsets_rad()[1:], start=1):
            target = (start[0] + dx, start[1] + dy)
            go(target)
            for _ in range(n_settle):
                cycle(target, None)
            for _ in range(n_hold):
                cycle(target, i)
        return rows, np.array(states)

    def speed_fraction(self, space: Any, start: Sequence[float] = (0.0, 0.0), shaper: Any = None) -> float:
        """The routine's speed fraction (module docstring, *quasi-static moves*): the largest of 1, 1/2,
        1/4 (:data:`MIN_SPEED_FRACTION`, taken if none is) whose tension forecast's dynamic swing is at most
        :data:`DYNAMIC_SHARE` of the routine's static margin (its smallest static tension less the
        design's ``tension_min_N``). Computed once per space and start."""
        key = (id(space), float(start[0]), float(start[1]), id(shaper))
        if self._fraction is not None and self._fraction[0] == key:
            return self._fraction[1]
        from cauto_opt.analysis.trajectory.results import SampledTrajectory
        from cauto_opt.analysis.trajectory.tensions import forecast_tensions

        st = (float(start[0]), float(start[1]))
        f = 1.0
        self.forecasts = []
        while True:
            _, states = self._play(space, st, shaper, f)
            n = states.shape[0]
            tr = SampledTrajectory(space=space, time_s=np.arange(n) / self.rate_hz, position=states[:, :2], velocity=states[:, 2:4],
                                   acceleration=states[:, 4:6], rate_hz=self.rate_hz)  # fmt: skip
            fc = forecast_tensions(tr)
            static_min = float(np.min(space.commands.exact(states[:, :2]).tensions_N))
            margin = static_min - float(space.design.tension_min_N)
            self.forecasts.append({"speed_fraction": f, "swing_N": fc.swing_N, "forecast_min_N": fc.min_N, "static_min_N": static_min})
            if fc.swing_N <= DYNAMIC_SHARE * margin or f / 2.0 < MIN_SPEED_FRACTION - 1e-12:
                break
            f /= 2.0
        self._fraction = (key, f)
        return f

    def targets(self, start: Sequence[float]) -> Iterator[tuple[float, float]]:
        """The target per cycle after the still phase, the last pose (the start again) included."""
        s = self.settings
        sx, sy = float(start[0]), float(start[1])
        self._begin_rotation()
        n_move, n_settle, n_hold = (int(round(v * self.rate_hz)) for v in (s.move_s, s.settle_s, s.hold_s))
        for i, (dx, dy) in enumerate(s.offsets_rad()[1:], start=1):
            target = (sx + dx, sy + dy)
            self._window = None
            for _ in range(n_move + n_settle):
                yield target
            self._window = i
            for _ in range(n_hold):
                yield target
        self._window = None

    def _begin_rotation(self) -> None:
        still = self._samples.get(0, [])
        if still:
            self._bias = np.mean([g for _, g, _ in still], axis=0)
        self._r = np.eye(3)

    def on_sample(self, acc: Sequence[float], gyro: Sequence[float], board_time_us: int | None = None) -> None:
        a = np.asarray(acc, float)
        g = np.asarray(gyro, float)
        if a.shape != (3,) or g.shape != (3,) or not (np.all(np.isfinite(a)) and np.all(np.isfinite(g))):
            return
        dt = 1.0 / self.rate_hz
        if board_time_us is not None:
            if self._prev_us is not None:
                dt = ((int(board_time_us) - self._prev_us) % (1 << 32)) / 1e6
            self._prev_us = int(board_time_us)
        if self._bias is not None and 0.0 < dt < 0.5:
            self._r = self._r @ _rodrigues((g - self._bias) * dt)
        if self._window is not None:
            self._samples.setdefault(self._window, []).append((a, g, self._r.copy()))

    def finish(self) -> AccOffsetEstimate | None:
        """The estimate of the poses held (None, with :attr:`error` set, if there is none)."""
        self.done = True
        poses = []
        try:
            for i in range(len(self.settings.offsets_rad())):
                got = self._samples.get(i, [])
                if len(got) < self.settings.min_samples:
                    raise InputError(f"pose {i}", f"{len(got)} good IMU samples", f">= {self.settings.min_samples} samples in its hold")
                acc = np.array([a for a, _, _ in got])
                rot = _project_so3(np.mean([r for _, _, r in got], axis=0))
                sem = np.maximum(acc.std(axis=0, ddof=1) / math.sqrt(len(got)), 1e-6)
                poses.append(PoseReading(rot, acc.mean(axis=0), sem, len(got)))
            self.estimate = estimate_acc_offset(poses, self.settings.min_turn_deg, self.settings.scale_sd)
            self.last_acc_m_s2 = poses[-1].acc_mean_m_s2
        except InputError as e:
            self.error = str(e)
            self.estimate = None
        return self.estimate

    def describe(self) -> str:
        """One line for the status line and the record header."""
        if self.estimate is not None:
            return self.estimate.describe()
        if self.error is not None:
            return f"acc offset not calibrated ({self.error})"
        return "acc offset calibration not finished"

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"settings": dict(self.settings.__dict__), "done": self.done, "error": self.error,
                               "length_s": self.length_s, "speed_fraction": self._fraction[1] if self._fraction else None,
                               "speed_forecasts": list(self.forecasts)}  # fmt: skip
        if self.estimate is not None:
            out["estimate"] = self.estimate.summary()
        return out
