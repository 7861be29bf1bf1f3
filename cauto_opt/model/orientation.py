"""Orientations: the IMU's Z-Y-X Euler angles and the bending of a frame's rotation.

Two conventions meet here, once for the whole package:

- **Z-Y-X Euler angles** (roll, pitch, yaw) [rad], ``R = Rz(yaw) Ry(pitch) Rx(roll)``: how the IMU,
  the twin's replay log and every recording state an orientation.
- **Bending of a rotation** (theta, phi, dphi) [rad], ``R = Rz(phi) Ry(theta) Rz(-phi) Rz(dphi)``:
  theta the angle between the frame's z axis and the base's, phi the direction of that z axis's
  horizontal part, dphi the remaining rotation about the z axis (the paper's configuration without
  the elongation). The bending vector is ``theta (cos phi, sin phi)``
  (:func:`cauto_opt.model.configuration.bending_vector_of`).

Every function takes a batch ``(..., 3)`` or ``(..., 3, 3)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cauto_opt.model.configuration import check_last

__all__ = ["THETA_UNDEFINED_RAD", "bending_from_rotation", "euler_zyx_from_rotation", "rotation_from_bending",
           "rotation_from_euler_zyx"]  # fmt: skip

#: Below this bending angle the direction phi is undefined and set to 0 [rad].
THETA_UNDEFINED_RAD = 1e-12


def _rotations(rot: Any) -> np.ndarray:
    rot = np.asarray(rot, dtype=float)
    if rot.ndim < 2 or rot.shape[-2:] != (3, 3):
        raise ValueError(f"rotation: shape {rot.shape}; allowed (..., 3, 3)")
    return rot


def rotation_from_euler_zyx(rpy: Any) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` of Euler angles.

    Parameters
    ----------
    rpy : array_like, shape (..., 3)
        Roll, pitch, yaw [rad].

    Returns
    -------
    rot : ndarray, shape (..., 3, 3)
    """
    rpy = np.asarray(rpy, dtype=float)
    check_last(rpy, 3, "roll, pitch, yaw")
    cr, sr, cp, sp, cy, sy = (f(rpy[..., i]) for i in range(3) for f in (np.cos, np.sin))
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1),
    ], -2)  # fmt: skip


def euler_zyx_from_rotation(rot: Any) -> np.ndarray:
    """Roll, pitch, yaw [rad] of ``R = Rz(yaw) Ry(pitch) Rx(roll)``, shape (..., 3, 3) -> (..., 3)
    (pitch in [-pi/2, pi/2])."""
    rot = _rotations(rot)
    yaw = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    pitch = -np.arcsin(np.clip(rot[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(rot[..., 2, 1], rot[..., 2, 2])
    return np.stack([roll, pitch, yaw], axis=-1)


def rotation_from_bending(bending: Any) -> np.ndarray:
    """``Rz(phi) Ry(theta) Rz(-phi) Rz(dphi)`` of (theta, phi, dphi) [rad], shape (..., 3) -> (..., 3, 3)."""
    b = np.asarray(bending, dtype=float)
    check_last(b, 3, "theta, phi, dphi")
    theta, phi, dphi = b[..., 0], b[..., 1], b[..., 2]
    zero, one = np.zeros_like(theta), np.ones_like(theta)

    def rz(a: np.ndarray) -> np.ndarray:
        c, s = np.cos(a), np.sin(a)
        return np.stack([np.stack([c, -s, zero], -1), np.stack([s, c, zero], -1), np.stack([zero, zero, one], -1)], -2)

    ct, st = np.cos(theta), np.sin(theta)
    ry = np.stack([np.stack([ct, zero, st], -1), np.stack([zero, one, zero], -1), np.stack([-st, zero, ct], -1)], -2)
    return rz(phi) @ ry @ rz(-phi) @ rz(dphi)


def bending_from_rotation(rot: Any) -> np.ndarray:
    """(theta, phi, dphi) [rad] of rotations (module docstring), shape (..., 3, 3) -> (..., 3).

    theta in [0, pi], phi in (-pi, pi] (0 where theta is below :data:`THETA_UNDEFINED_RAD`), dphi in
    (-pi, pi]; :func:`rotation_from_bending` inverts it."""
    rot = _rotations(rot)
    z = rot[..., :, 2]
    theta = np.arccos(np.clip(z[..., 2], -1.0, 1.0))
    phi = np.where(theta > THETA_UNDEFINED_RAD, np.arctan2(z[..., 1], z[..., 0]), 0.0)
    rb = rotation_from_bending(np.stack([theta, phi, np.zeros_like(theta)], -1))
    rt = np.swapaxes(rb, -1, -2) @ rot  # Rz(dphi)
    dphi = np.arctan2(rt[..., 1, 0], rt[..., 0, 0])
    return np.stack([theta, phi, dphi], -1)
