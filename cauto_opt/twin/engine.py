"""The twin: a compiled MuJoCo model of a design with the evaluations statics, modes and replay share.

:class:`Twin` is defined in :mod:`cauto_opt.twin.mjcf`, beside the MJCF it compiles (the default
damping of :func:`~cauto_opt.twin.mjcf.twin_spec` is measured on a Twin), and is importable from here.

Generalised coordinates ``q`` are MuJoCo's ``qpos`` (= ``qvel`` layout, 4 N entries): for joint k =
1..N the entries ``4(k-1) + (0, 1, 2, 3)`` are the two bending hinges in the order MuJoCo applies
them (x then y for odd k, y then x for even k: :func:`cauto_opt.twin.mjcf.joint_kinds`), the twist
hinge [rad] and the axial slide [m]. Use :meth:`Twin.index` (or :attr:`Twin.kinds`) rather than
fixed offsets.

The generalised force ``f(q, qd)`` is everything MuJoCo applies except inertia, ``qfrc_passive +
qfrc_actuator + qfrc_applied - qfrc_bias`` (springs, damping, servos, fixed tendon tensions and
external wrenches, gravity and velocity products), so ``M qdd = f`` and a static equilibrium is
``f(q, 0) = 0``. The stiffness is ``K = -df/dq`` by central differences.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.model.orientation import bending_from_rotation

# the compiled twin lives beside the MJCF it compiles: the default damping of twin_spec is measured
# on a Twin, and a Twin's default spec is twin_spec (one module, no import circle)
from cauto_opt.twin.mjcf import SimulationError, Twin

__all__ = ["SimulationError", "Twin", "check_tensions", "configuration_from_transform"]


def configuration_from_transform(transform: np.ndarray) -> np.ndarray:
    """``(theta, phi, dl_equiv, dphi)`` of a pose's rotation (:func:`cauto_opt.model.orientation.bending_from_rotation`;
    dl is not defined by a rotation: NaN), shape (4, 4) or (3, 3) -> (4,)."""
    theta, phi, dphi = bending_from_rotation(np.asarray(transform, float)[:3, :3])
    return np.array([theta, phi, math.nan, dphi])


def rotation_angle_between(r1: np.ndarray, r2: np.ndarray) -> float:
    """Angle of the rotation ``r1^T r2`` [rad]."""
    c = (np.trace(np.asarray(r1)[:3, :3].T @ np.asarray(r2)[:3, :3]) - 1.0) / 2.0
    return float(math.acos(max(-1.0, min(1.0, c))))


def check_tensions(design: Design, tensions: Any, option: str = "tensions") -> np.ndarray:
    """Tensions as an array of n finite values >= 0 [N] (an :class:`InputError` otherwise)."""
    f = np.asarray(tensions, float).reshape(-1)
    if f.size != design.n_tendons or not np.all(np.isfinite(f)) or np.any(f < 0.0):
        raise InputError(option, np.asarray(tensions).tolist(), f"{design.n_tendons} finite tensions >= 0 N (tendons only pull)")
    return f
