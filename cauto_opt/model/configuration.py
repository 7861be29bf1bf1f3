"""The paper's configuration and the bending coordinates, and how a batch evaluation is done.

Configuration ``q = (theta, phi, dl, dphi)`` [rad, rad, m, rad], as in the paper: bending angle,
bending direction, total elongation, total torsion; the bending coordinates
``b = (u_x, u_y, dl, dphi)`` with ``(u_x, u_y) = theta (cos phi, sin phi)``, the first four
coordinates of every backbone model. These conversions and :class:`Evaluator` sit below the
bound model and the kinematics, which both use them.
"""

from __future__ import annotations

import enum
import math
from typing import Any

import numpy as np

__all__ = [
    "Evaluator",
    "bending_coordinates_from_configuration",
    "bending_vector_of",
    "check_last",
    "configuration_from_bending_coordinates",
]


class Evaluator(enum.Enum):
    """How :func:`forward_kinematics_from_configuration` evaluates the model."""

    #: Compiled CasADi C code of the model when a C compiler is available, else numpy.
    AUTO = "auto"
    #: Cache-blocked numpy evaluation of the backend-generic formulas.
    NUMPY = "numpy"
    #: Compiled CasADi C code (raises if no C compiler is available).
    COMPILED = "compiled"


def bending_coordinates_from_configuration(q: Any) -> np.ndarray:
    """Configuration (theta, phi, dl, dphi) -> bending coordinates (u_x, u_y, dl, dphi).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Configuration [rad, rad, m, rad].

    Returns
    -------
    b : ndarray, shape (..., 4)
    """
    q = np.asarray(q, dtype=float)
    check_last(q, 4, "configuration")
    th, ph = q[..., 0], q[..., 1]
    return np.stack([th * np.cos(ph), th * np.sin(ph), q[..., 2], q[..., 3]], axis=-1)


def bending_vector_of(theta: float, phi: float) -> tuple[float, float]:
    """The bending vector ``(u_x, u_y) = theta (cos phi, sin phi)`` [rad] of one bending angle and
    direction, as plain floats: :func:`bending_coordinates_from_configuration` for a single pose
    without the array round trip (a solver's per-target parameters)."""
    return theta * math.cos(phi), theta * math.sin(phi)


def configuration_from_bending_coordinates(b: Any) -> np.ndarray:
    """Bending coordinates -> configuration, with theta >= 0 and phi in [0, 2 pi) (phi = 0 at theta = 0).

    Parameters
    ----------
    b : array_like, shape (..., 4)

    Returns
    -------
    q : ndarray, shape (..., 4)
    """
    b = np.asarray(b, dtype=float)
    check_last(b, 4, "bending coordinates")
    th = np.hypot(b[..., 0], b[..., 1])
    ph = np.mod(np.arctan2(b[..., 1], b[..., 0]), 2.0 * np.pi)
    return np.stack([th, ph, b[..., 2], b[..., 3]], axis=-1)


def check_last(a: np.ndarray, k: int, what: str) -> None:
    if a.ndim == 0 or a.shape[-1] != k:
        raise ValueError(f"{what} must have shape (..., {k}), got {a.shape}")
