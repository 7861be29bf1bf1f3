"""Held poses in a log: where the commands are constant long enough and the gyro is quiet.

A *hold* is a run of samples with unchanged commands lasting at least ``min_hold_s``; its
*quiet window* starts ``settle_s`` after the change, or later, at the first sample after which the
gyro's magnitude stays below ``gyro_quiet_rad_s`` until the end of the run. A log with a ``hold``
column gives the runs itself (consecutive flagged samples with constant commands). Each hold is
reduced to one observation per measured quantity, a Huber M-estimate of the location over the
quiet window (median start, MAD scale), so isolated outliers in the samples do not move it; the
scatter of the samples gives the observation's standard error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cauto_opt.calibration.log import CalibrationLog

__all__ = ["Hold", "HoldSettings", "find_holds", "huber_location"]

_CMD_TOL_RAD = 1e-9
_HUBER_K = 1.5
_MAD_TO_SD = 1.4826


@dataclass(frozen=True)
class HoldSettings:
    """Hold detection. Attributes: ``min_hold_s`` [s], ``settle_s`` [s], ``gyro_quiet_rad_s``, ``min_samples``."""

    min_hold_s: float = 1.0
    settle_s: float = 0.3
    gyro_quiet_rad_s: float = 0.05
    min_samples: int = 5


@dataclass(frozen=True)
class Hold:
    """One held pose.

    Attributes
    ----------
    source : str
    start_s, end_s : float
        Quiet window used [s].
    first_line : int
        File line of the window's first sample.
    commands_rad : ndarray, shape (n,)
    imu_rad : ndarray, shape (3,)
        Robust mean roll, pitch, yaw [rad].
    imu_sd_rad : ndarray, shape (3,)
        Sample scatter (robust) [rad].
    tensions_N, tensions_sd_N : ndarray, shape (n,), or None
    samples : int
    """

    source: str
    start_s: float
    end_s: float
    first_line: int
    commands_rad: np.ndarray
    imu_rad: np.ndarray
    imu_sd_rad: np.ndarray
    tensions_N: np.ndarray | None
    tensions_sd_N: np.ndarray | None
    samples: int


def huber_location(x: np.ndarray, iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Huber location and robust scale (MAD) of samples along axis 0, shape (K, m) -> (m,), (m,)."""
    x = np.asarray(x, float)
    mu = np.median(x, axis=0)
    s = _MAD_TO_SD * np.median(np.abs(x - mu), axis=0)
    s = np.where(s > 0, s, np.maximum(np.std(x, axis=0), 1e-15))
    for _ in range(iterations):
        r = (x - mu) / s
        w = np.minimum(1.0, _HUBER_K / np.maximum(np.abs(r), 1e-300))
        mu = np.sum(w * x, axis=0) / np.sum(w, axis=0)
    return mu, s


def _runs(mask_change: np.ndarray) -> list[tuple[int, int]]:
    starts = np.flatnonzero(mask_change)
    ends = np.append(starts[1:], mask_change.size)
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def find_holds(log: CalibrationLog, settings: HoldSettings | None = None) -> list[Hold]:
    """The held poses of a log (see the module docstring), in time order."""
    s = settings or HoldSettings()
    t, cmd = log.time_s, log.commands_rad
    change = np.concatenate([[True], np.any(np.abs(np.diff(cmd, axis=0)) > _CMD_TOL_RAD, axis=1)])
    if log.hold is not None:
        flag = log.hold
        change = change | np.concatenate([[True], flag[1:] != flag[:-1]])
    gyro = np.linalg.norm(log.gyro_rad_s, axis=1)
    holds = []
    for a, b in _runs(change):
        if log.hold is not None:
            if not flag[a]:
                continue
            lo = a
        else:
            if t[b - 1] - t[a] < s.min_hold_s - 1e-9:
                continue
            lo = int(np.searchsorted(t, t[a] + s.settle_s - 1e-12, side="left"))
            loud = np.flatnonzero(gyro[a:b] >= s.gyro_quiet_rad_s)
            if loud.size:
                lo = max(lo, a + int(loud[-1]) + 1)
        if b - lo < s.min_samples:
            continue
        imu, imu_sd = huber_location(log.imu_rad[lo:b])
        ten = ten_sd = None
        if log.tensions_N is not None:
            ten, ten_sd = huber_location(log.tensions_N[lo:b])
        holds.append(Hold(source=log.source, start_s=float(t[lo]), end_s=float(t[b - 1]), first_line=int(log.lines[lo]),
                          commands_rad=cmd[a].copy(), imu_rad=imu, imu_sd_rad=imu_sd, tensions_N=ten,
                          tensions_sd_N=ten_sd, samples=int(b - lo)))  # fmt: skip
    return holds
