"""Linear-stiffness statics of the torso (paper Eq. 5-7), derived from the kinematics by virtual work.

Generalised coordinates are the bending coordinates ``b = (u_x, u_y, dl, dphi)`` of
:mod:`cauto_opt.model.kinematics`. The backbone stores ``U(b) = 1/2 k_b (u_x^2 + u_y^2) + 1/2 k_c dl^2
+ 1/2 k_t dphi^2`` (Eq. 5: ``M_theta = k_b theta``, ``F_z = k_c dl``, ``M_z = k_t dphi``). A tendon of
tension ``F_i >= 0`` does virtual work ``-F_i dl_i``; a wrench ``w = (P, W)`` at the origin of {S},
components in {S0}, does ``P . dt + W . domega``. Equilibrium is therefore::

    K b + J_l(b)^T F - J_pose(b)^T w(b) = 0,

with ``w(b)`` the external wrench plus the weight of the carried mass (its moment about the origin
of {S} depends on the pose). In this convention the tendon moments on the upper torso are
``M_x = r (F_4 - F_2)``, ``M_y = r (F_1 - F_3)``: paper Eq. 6 with the opposite sign (the paper writes
the backbone's reaction), and ``F_z = -sum F_i`` compresses the backbone (``dl = -sum F_i / k_c``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import STANDARD_GRAVITY_M_S2, Design
from cauto_opt.model.kinematics import (
    CasadiModel,
    configuration_from_bending_coordinates,
    tendon_lengths_from_bending_coordinates,
    transform_from_bending_coordinates,
)

__all__ = [
    "LOAD_SIZE",
    "Load",
    "StaticsResult",
    "base_rotation_from_roll_pitch",
    "casadi_statics",
    "equilibrium_residual",
    "forward_statics",
    "potential_energy",
    "statics_expressions",
]

#: Number of load parameters: mass, centre of mass (3), gravity vector (3), wrench (6).
LOAD_SIZE = 13
_NEWTON_MAX_ITER = 50
_NEWTON_TOL = 1e-13  # on the residual scaled by the stiffness


def base_rotation_from_roll_pitch(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """Orientation from roll and pitch as an IMU reports them: ``Ry(pitch) Rx(roll)``.

    The convention is the Z-Y-X (yaw-pitch-roll) Tait-Bryan sequence of aerospace and of most IMUs,
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``, with yaw = 0 (yaw does not change the gravity direction).

    Returns
    -------
    R : ndarray, shape (3, 3)
    """
    cr, sr, cp, sp = math.cos(roll_rad), math.sin(roll_rad), math.cos(pitch_rad), math.sin(pitch_rad)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return ry @ rx


@dataclass(frozen=True)
class Load:
    """External load on the upper torso.

    Attributes
    ----------
    mass_kg : float
        Mass carried above {S} [kg]; 0 means no gravity load.
    com_m : tuple of float, shape (3,)
        Its centre of mass in {S} [m].
    gravity_m_s2 : tuple of float, shape (3,)
        Gravity vector in {S0} [m/s^2]; ``(0, 0, -g)`` for an upright base.
    wrench : tuple of float, shape (6,)
        Extra wrench (P_x, P_y, P_z, W_x, W_y, W_z) at the origin of {S}, components in {S0} [N, N m].
    """

    mass_kg: float = 0.0
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity_m_s2: tuple[float, float, float] = (0.0, 0.0, -STANDARD_GRAVITY_M_S2)
    wrench: tuple[float, ...] = field(default=(0.0,) * 6)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_kg) and self.mass_kg >= 0.0):
            raise InputError("payload_kg", self.mass_kg, "a finite mass >= 0 kg")
        for name, v, k in (("com_m", self.com_m, 3), ("gravity_m_s2", self.gravity_m_s2, 3), ("wrench", self.wrench, 6)):
            if len(v) != k or not all(math.isfinite(float(x)) for x in v):
                raise InputError(name, list(v), f"{k} finite numbers")

    @classmethod
    def from_design(
        cls,
        design: Design,
        payload_kg: float | None = None,
        base_roll_pitch_rad: tuple[float, float] = (0.0, 0.0),
        wrench: Any = None,
    ) -> Load:
        """Gravity of the design's carried mass (or ``payload_kg``) at its centre of mass, plus a wrench.

        Parameters
        ----------
        payload_kg : float, optional
            Overrides ``design.carried_mass_kg``; 0 means no gravity load.
        base_roll_pitch_rad : (float, float)
            Tilt of the base {S0} in the world [rad] (see :func:`base_rotation_from_roll_pitch`).
        wrench : array_like, shape (6,), optional
            External wrench at the origin of {S}, components in {S0} [N, N m].
        """
        mass = design.carried_mass_kg if payload_kg is None else float(payload_kg)
        r_base = base_rotation_from_roll_pitch(*base_roll_pitch_rad)
        g0 = r_base.T @ np.array([0.0, 0.0, -STANDARD_GRAVITY_M_S2])
        w = (0.0,) * 6 if wrench is None else tuple(float(x) for x in np.asarray(wrench, float).reshape(6))
        return cls(mass_kg=mass, com_m=tuple(design.carried_com_m), gravity_m_s2=tuple(g0), wrench=w)

    def vector(self) -> np.ndarray:
        """``[m, com (3), g (3), wrench (6)]``, shape (13,), the load parameter of the CasADi functions."""
        return np.concatenate([[self.mass_kg], self.com_m, self.gravity_m_s2, self.wrench])


def statics_expressions(b: Any, params: Any, tensions: Any, load: Any, n: int) -> dict[str, Any]:
    """Symbolic statics for CasADi symbols.

    Parameters
    ----------
    b : casadi SX/MX, shape (4,)
        Bending coordinates.
    params : casadi SX/MX, shape (5 + n,)
        ``[ell, r, alpha_1..n, k_b, k_c, k_t]`` (:meth:`Design.statics_vector`).
    tensions : casadi SX/MX, shape (n,)
        Tendon tensions [N].
    load : casadi SX/MX, shape (13,)
        :meth:`Load.vector`.

    Returns
    -------
    dict
        ``residual`` (4,) generalised force balance (zero at equilibrium), ``tendon_force`` (4,)
        ``-J_l^T F``, ``load_force`` (4,) ``J_pose^T w(b)``, ``elastic_force`` (4,) ``K b``, ``energy``
        (potential, valid when the external moment is zero), plus the kinematic expressions.
    """
    geom = params[: 2 + n]
    kb, kc, kt = params[2 + n], params[3 + n], params[4 + n]
    e = CasadiModel.expressions(b, geom, n)
    mass, com, grav, wrench = load[0], load[1:4], load[4:7], load[7:13]
    weight = mass * grav
    lever = e["R"] @ com
    force = wrench[0:3] + weight
    moment = wrench[3:6] + ca.cross(lever, weight)
    w_total = ca.vertcat(force, moment)
    k_diag = ca.vertcat(kb, kb, kc, kt)
    elastic = k_diag * b
    tendon = -(e["J_l"].T @ tensions)
    load_force = e["J_pose"].T @ w_total
    energy = 0.5 * ca.dot(k_diag * b, b) + ca.dot(tensions, e["l"]) - ca.dot(force, e["t"]) - ca.dot(weight, lever)
    return {
        **e,
        "residual": elastic - tendon - load_force,
        "tendon_force": tendon,
        "load_force": load_force,
        "elastic_force": elastic,
        "wrench_total": w_total,
        "energy": energy,
    }


@functools.lru_cache(maxsize=8)
def casadi_statics(n: int = 4) -> ca.Function:
    """``(b, params, tensions, load) -> (residual (4,), d residual / d b (4, 4), energy)`` for n tendons."""
    b = ca.SX.sym("b", 4)
    p = ca.SX.sym("params", 5 + n)
    f = ca.SX.sym("tensions", n)
    w = ca.SX.sym("load", LOAD_SIZE)
    e = statics_expressions(b, p, f, w, n)
    return ca.Function(
        "torso_statics",
        [b, p, f, w],
        [e["residual"], ca.jacobian(e["residual"], b), e["energy"]],
        ["b", "params", "tensions", "load"],
        ["residual", "jacobian", "energy"],
    )


def equilibrium_residual(design: Design, b: Any, tensions: Any, load: Load | None = None) -> np.ndarray:
    """Generalised force balance ``K b + J_l^T F - J_pose^T w`` at bending coordinates ``b``.

    Parameters
    ----------
    b : array_like, shape (4,)
    tensions : array_like, shape (n,)
        [N].

    Returns
    -------
    residual : ndarray, shape (4,)
        [N m/rad, N m/rad, N, N m/rad]; zero at equilibrium.
    """
    load = load or Load()
    r, _, _ = casadi_statics(design.n_tendons)(np.asarray(b, float), design.statics_vector(), np.asarray(tensions, float), load.vector())
    return np.asarray(r).ravel()


def potential_energy(design: Design, b: Any, tensions: Any, load: Load | None = None) -> float:
    """Total potential energy [J] of backbone, tendons (dead loads) and load (zero external moment)."""
    load = load or Load()
    _, _, e = casadi_statics(design.n_tendons)(np.asarray(b, float), design.statics_vector(), np.asarray(tensions, float), load.vector())
    return float(e)


@dataclass(frozen=True)
class StaticsResult:
    """Equilibrium under given tensions and load.

    Attributes
    ----------
    configuration : ndarray, shape (..., 4)
        (theta, phi, dl, dphi) [rad, rad, m, rad].
    bending_coordinates : ndarray, shape (..., 4)
    transform : ndarray, shape (..., 4, 4)
        Pose of {S} in {S0} [m].
    tendon_lengths : ndarray, shape (..., n)
        [m].
    residual_norm : ndarray, shape (...)
        Largest stiffness-scaled residual at the returned point.
    converged : ndarray of bool, shape (...)
    iterations : int
    relative_stiffness : ndarray, shape (...)
        Smallest eigenvalue of the symmetric part of ``d residual / d b`` scaled by the backbone
        stiffness, ``K^-1/2 J K^-1/2``: 1 for the bare backbone, lowered by a destabilising load
        (the weight of a carried mass), negative where the equilibrium is unstable under the given
        (fixed) tensions. With zero external moment J is the Hessian of the potential energy.
    """

    configuration: np.ndarray
    bending_coordinates: np.ndarray
    transform: np.ndarray
    tendon_lengths: np.ndarray
    residual_norm: np.ndarray
    converged: np.ndarray
    iterations: int
    relative_stiffness: np.ndarray

    @property
    def stable(self) -> np.ndarray:
        """Whether the equilibrium is stable under fixed tensions (``relative_stiffness > 0``)."""
        return self.relative_stiffness > 0.0

    @property
    def position(self) -> np.ndarray:
        """Origin of {S} in {S0} [m], shape (..., 3)."""
        return self.transform[..., :3, 3]


def forward_statics(design: Design, tensions: Any, load: Load | None = None) -> StaticsResult:
    """Equilibrium configuration for given tendon tensions and load (Newton's method, batched).

    Parameters
    ----------
    design : Design
    tensions : array_like, shape (..., n)
        Tendon tensions [N] (any sign is accepted; physically F_i >= 0).
    load : Load, optional
        Gravity of a carried mass and an external wrench; default none.

    Returns
    -------
    StaticsResult
    """
    tensions = np.asarray(tensions, dtype=float)
    n = design.n_tendons
    if tensions.ndim == 0 or tensions.shape[-1] != n:
        raise InputError("tensions", tensions.tolist(), f"{n} values (one per tendon), N")
    if not np.all(np.isfinite(tensions)):
        raise InputError("tensions", tensions.tolist(), "finite numbers, N")
    load = load or Load()
    lead = tensions.shape[:-1]
    f = tensions.reshape(-1, n)
    m = f.shape[0]
    fun = casadi_statics(n)
    params = design.statics_vector()
    lv = load.vector()
    scale = design.stiffness_diagonal
    b = np.zeros((m, 4))
    res_norm = np.full(m, np.inf)
    iterations = 0
    while iterations < _NEWTON_MAX_ITER:
        iterations += 1
        r, jac, _ = fun(b.T, params, f.T, lv)
        r = np.asarray(r).T  # (m, 4)
        jac = np.asarray(jac).T.reshape(m, 4, 4).transpose(0, 2, 1)
        res_norm = np.max(np.abs(r) / scale, axis=1)
        active = res_norm > _NEWTON_TOL
        if not np.any(active):
            break
        step = np.linalg.solve(jac[active], -r[active][..., None])[..., 0]
        b[active] += step
    r, jac, _ = fun(b.T, params, f.T, lv)
    res_norm = np.max(np.abs(np.asarray(r).T) / scale, axis=1)
    converged = res_norm <= 1e3 * _NEWTON_TOL
    jac = np.asarray(jac).T.reshape(m, 4, 4).transpose(0, 2, 1)
    inv_sqrt = 1.0 / np.sqrt(scale)
    scaled = inv_sqrt[:, None] * jac * inv_sqrt[None, :]
    rel_stiffness = np.linalg.eigvalsh(0.5 * (scaled + scaled.transpose(0, 2, 1)))[:, 0]
    b = b.reshape(lead + (4,))
    return StaticsResult(
        configuration=configuration_from_bending_coordinates(b),
        bending_coordinates=b,
        transform=transform_from_bending_coordinates(design, b),
        tendon_lengths=tendon_lengths_from_bending_coordinates(design, b),
        residual_norm=res_norm.reshape(lead),
        converged=converged.reshape(lead),
        iterations=iterations,
        relative_stiffness=rel_stiffness.reshape(lead),
    )
