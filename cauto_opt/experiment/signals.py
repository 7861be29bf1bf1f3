"""Signals of the paper's experiment from IMU samples: bending, torsion, angular accelerations, power.

Conventions (those of the calibration log, :mod:`cauto_opt.calibration.log`):

* Orientation: roll, pitch, yaw (Z-Y-X, ``R = Rz(yaw) Ry(pitch) Rx(roll)``) of the IMU in the base
  frame {S0}; the IMU sits on the last vertebra, its axes those of {S}.
* Bending angle theta, direction phi and torsion delta-phi: the constant-curvature decomposition
  ``R = Rz(phi) Ry(theta) Rz(-phi) Rz(dphi)`` (:func:`cauto_opt.model.orientation.bending_from_rotation`): theta is the angle of z_S from z_0, phi the direction of its horizontal part,
  dphi the remaining rotation about z_S.
* Bending about x and y (the paper's Fig. 8): the components of the rotation vector of the pure
  bending ``Rz(phi) Ry(theta) Rz(-phi)``, i.e. ``beta_x = -theta sin(phi)``, ``beta_y = theta cos(phi)``
  (to first order the roll and pitch).
* Angular accelerations (the paper's Fig. 11): the gyro (IMU axes) resampled on a uniform clock
  and differentiated by a Savitzky-Golay filter (:func:`differentiate`); in the base frame
  ``alpha_0 = R alpha_S`` (exact: ``R [w]x w = 0``). ``alpha_z`` is the component about the
  backbone axis z_S, ``alpha_theta`` the component about the instantaneous bending axis
  ``(-sin phi, cos phi, 0)`` of {S0}; below :data:`BENDING_AXIS_MIN_DEG` of bending that axis is
  undefined, and ``alpha_theta`` is the magnitude of the horizontal part of ``alpha_0`` (the largest
  value the projection could take).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.orientation import bending_from_rotation

__all__ = ["BENDING_AXIS_MIN_DEG", "DerivativeFilter", "angular_accelerations", "angular_velocity_from_rotations",
           "differentiate", "uniform_clock"]

#: Below this bending angle the bending axis (and phi) is undefined [deg].
BENDING_AXIS_MIN_DEG = 0.5
#: Default length of the differentiating window [s].
DEFAULT_WINDOW_S = 0.05
#: Default order of the local polynomial.
DEFAULT_ORDER = 2


@dataclass(frozen=True)
class DerivativeFilter:
    """How the gyro is differentiated: a Savitzky-Golay filter on a uniform clock.

    Each sample's derivative is that of the least-squares polynomial of degree ``order`` through the
    samples within ``window_s`` around it (centred, odd sample count, at least ``order + 2``
    samples); ``mode="interp"`` at the ends (Savitzky and Golay, Analytical Chemistry 36(8), 1964;
    :func:`scipy.signal.savgol_filter`). A longer window smooths more and lowers the peaks: the
    default 50 ms spans 2.5 frames of the 50 Hz servo commands and a tenth of a period of a 2 Hz
    bending sway. The peaks of a differentiated gyro depend strongly on the window, so the result
    reports them for several windows (:data:`cauto_opt.experiment.analysis.SENSITIVITY_WINDOWS_S`).
    """

    window_s: float = DEFAULT_WINDOW_S
    order: int = DEFAULT_ORDER

    def __post_init__(self) -> None:
        if not (math.isfinite(self.window_s) and 0.0 < self.window_s <= 10.0):
            raise InputError("--accel-window-s", self.window_s, "a window in (0, 10] s")
        if int(self.order) != self.order or not 1 <= self.order <= 5:
            raise InputError("accel_order", self.order, "an integer polynomial order in [1, 5]")

    def samples(self, dt: float) -> int:
        """Odd window length in samples at the sample interval ``dt``."""
        k = int(round(self.window_s / dt))
        k = max(k, self.order + 2)
        return k + 1 if k % 2 == 0 else k

    def describe(self, dt: float) -> str:
        return (f"Savitzky-Golay derivative, polynomial order {self.order}, window {self.window_s * 1e3:.4g} ms "
                f"({self.samples(dt)} samples at {1.0 / dt:.4g} Hz), on the gyro resampled to a uniform clock")  # fmt: skip


def uniform_clock(t: np.ndarray) -> np.ndarray:
    """A uniform clock over ``t`` at its median sample interval (first sample to last)."""
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t)))
    count = int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
    return t[0] + dt * np.arange(count)


def differentiate(y: np.ndarray, dt: float, flt: DerivativeFilter) -> np.ndarray:
    """Time derivative of uniformly sampled ``y`` (axis 0) by the Savitzky-Golay filter ``flt``.

    The same numbers as ``scipy.signal.savgol_filter(y, k, order, deriv=1, delta=dt, mode="interp")``
    (a test checks it), computed here with numpy (importing scipy.signal takes seconds): in the
    interior the derivative at the centre of the least-squares polynomial over each window, within
    half a window of the ends the derivative of the polynomial fitted to the first (last) window."""
    y = np.asarray(y, float)
    k = flt.samples(dt)
    if y.shape[0] < k:
        raise InputError("recording", f"{y.shape[0]} samples", f"at least {k} samples for the {flt.window_s:g} s derivative window")
    m, order = k // 2, int(flt.order)
    x = np.arange(-m, m + 1, dtype=float)
    vander = x[:, None] ** np.arange(order + 1)[None, :]  # (k, order+1)
    pinv = np.linalg.pinv(vander)  # polynomial coefficients from a window: a = pinv @ y_window
    # derivative of the fitted polynomial at each window position, per sample of the window: (k, k)
    dvander = np.zeros_like(vander)
    dvander[:, 1:] = np.arange(1, order + 1)[None, :] * x[:, None] ** np.arange(order)[None, :]
    deriv = dvander @ pinv / dt
    flat = y.reshape(y.shape[0], -1)
    out = np.empty_like(flat)
    windows = np.lib.stride_tricks.sliding_window_view(flat, k, axis=0)  # (K-k+1, C, k)
    out[m : flat.shape[0] - m] = windows @ deriv[m]
    out[:m] = deriv[:m] @ flat[:k]
    out[flat.shape[0] - m :] = deriv[m + 1 :] @ flat[-k:]
    return out.reshape(y.shape)


def angular_velocity_from_rotations(rot: np.ndarray, dt: float) -> np.ndarray:
    """Body-frame angular velocity of uniformly sampled rotations by central differences [rad/s], (K, 3).

    ``[w]x = (R_k^T R_(k+1) - R_(k+1)^T R_k) / (2 dt)`` at the midpoints (first order in the step),
    averaged onto the samples (one-sided at the ends)."""
    rot = np.asarray(rot, float)
    rel = np.swapaxes(rot[:-1], -1, -2) @ rot[1:]
    skew = 0.5 * (rel - np.swapaxes(rel, -1, -2))
    w_mid = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], -1) / dt
    w = np.empty((rot.shape[0], 3))
    w[0], w[-1] = w_mid[0], w_mid[-1]
    w[1:-1] = 0.5 * (w_mid[:-1] + w_mid[1:])
    return w


def angular_accelerations(rot: np.ndarray, gyro_rad_s: np.ndarray, dt: float, flt: DerivativeFilter) -> tuple[np.ndarray, np.ndarray]:
    """``(alpha_theta, alpha_z)`` [rad/s^2], shape (K,) each, of uniformly sampled rotations and gyro (IMU axes).

    NaN within half a derivative window of either end (where :func:`differentiate` extrapolates)."""
    alpha_s = differentiate(gyro_rad_s, dt, flt)
    # within half a window of the ends the derivative is an extrapolation of one fit: not reported
    m = flt.samples(dt) // 2
    alpha_s[:m] = np.nan
    alpha_s[alpha_s.shape[0] - m :] = np.nan
    alpha_0 = np.einsum("kij,kj->ki", rot, alpha_s)
    bend = bending_from_rotation(rot)
    theta, phi = bend[:, 0], bend[:, 1]
    axis = np.stack([-np.sin(phi), np.cos(phi)], -1)
    projected = np.sum(axis * alpha_0[:, :2], axis=1)
    horizontal = np.hypot(alpha_0[:, 0], alpha_0[:, 1])
    alpha_theta = np.where(theta >= math.radians(BENDING_AXIS_MIN_DEG), projected, horizontal)
    return alpha_theta, alpha_s[:, 2]
