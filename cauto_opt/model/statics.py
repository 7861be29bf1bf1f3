"""Linear-stiffness statics of any backbone model (paper Eq. 5-7), derived by virtual work.

Generalised coordinates ``q`` are those of the design's backbone model
(:mod:`cauto_opt.model.backbone`; for the constant-curvature model the bending coordinates
``b = (u_x, u_y, dl, dphi)``). The backbone stores the model's elastic energy ``U(q)`` (for the
arc ``1/2 k_b (u_x^2 + u_y^2) + 1/2 k_c dl^2 + 1/2 k_t dphi^2``, paper Eq. 5). A tendon of tension
``F_i >= 0`` does virtual work ``-F_i dl_i``; a wrench ``w = (P, W)`` at the origin of {S},
components in {S0}, does ``P . dt + W . domega``; the weight of each vertebra disk does
``m_v g . dp_k``. Equilibrium is therefore::

    dU/dq + J_l(q)^T F - J_pose(q)^T w(q) - sum_k J_k(q)^T m_v g = 0,

with ``w(q)`` the external wrench plus the weight of the carried mass (its moment about the origin
of {S} depends on the pose). Written once for every model: kinematics and statics cannot
disagree. In this convention the tendon moments on the upper torso are ``M_x = r (F_4 - F_2)``,
``M_y = r (F_1 - F_3)``: paper Eq. 6 with the opposite sign (the paper writes the backbone's
reaction), and ``F_z = -sum F_i`` compresses the backbone (``dl = -sum F_i / k_c``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.errors import CompileError, InputError
from cauto_opt.model.backbone import (
    BackboneModel,
    evaluate_numpy,
    model_functions,
    moment_generalised_force,
    symbolic_kinematics,
)
from cauto_opt.model.backend import CASADI
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.compile_cache import compiled_batch, register_memo
from cauto_opt.model.design import STANDARD_GRAVITY_M_S2, Design
from cauto_opt.model.kinematics import Evaluator, configuration_from_bending_coordinates

__all__ = [
    "LOAD_SIZE",
    "Load",
    "StaticsResult",
    "base_rotation_from_roll_pitch",
    "backbone_stiffness_matrix",
    "batch_forward_kinematics",
    "relative_stiffness",
    "stiffness_scale",
    "casadi_statics",
    "check_representable_load",
    "compiled_statics",
    "equilibrium_residual",
    "forward_statics",
    "potential_energy",
    "representable_force_N",
    "statics_expressions",
    "statics_jacobian",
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


def representable_force_N(design: Design) -> float:
    """Largest force the backbone model represents [N]: ``axial_stiffness * backbone_length``.

    That force would compress the linear backbone to zero length, so every equilibrium under a
    load at or beyond it is meaningless (negative lengths). Moments are bounded by this force times
    the backbone length. :func:`check_representable_load` applies the bound.
    """
    return float(design.axial_stiffness_N_per_m) * float(design.backbone_length_m)


def check_representable_load(
    design: Design, field: str, value: Any, forces_n: Any = (), moments_nm: Any = (), note: str = ""
) -> None:
    """The one rule for loads the model represents: refuse forces and moments at or beyond its bound.

    The sum of the magnitudes of ``forces_n`` must stay below :func:`representable_force_N` and
    every moment of ``moments_nm`` below that force times the backbone length. Every entry point
    that accepts a load (the statics, the inverse statics, the wrench analysis and their CLI
    commands) applies this rule, so one load gets one answer everywhere.

    Parameters
    ----------
    field, value : str, Any
        Named in the :class:`InputError` (the field or option and the value as given).
    forces_n, moments_nm : sequence of float
        Forces [N] and moments [N m] the value stands for.
    note : str
        Appended to what is allowed (e.g. the bound converted to the unit of ``value``).
    """
    f_max = representable_force_N(design)
    m_max = f_max * float(design.backbone_length_m)
    total = float(sum(abs(float(f)) for f in forces_n))
    if not math.isfinite(total) or total >= f_max:
        raise InputError(
            field, value,
            f"loads the model represents: total force below {f_max:.4g} N (axial stiffness x backbone length, "
            f"which would compress the backbone to zero length){note}",
        )  # fmt: skip
    if any(not math.isfinite(float(m)) or abs(float(m)) >= m_max for m in moments_nm):
        raise InputError(field, value, f"moments below {m_max:.4g} N m in magnitude (what the model represents){note}")


@dataclass(frozen=True)
class Load:
    """External load on the upper torso.

    Gravity acts on the carried mass and on every vertebra disk (``design.vertebra_mass_kg``
    each), both along ``gravity_m_s2``: a carried mass of 0 removes the first only; a zero gravity
    vector (:meth:`from_design` with ``gravity=False``) removes both, the weightless case.

    Attributes
    ----------
    mass_kg : float
        Mass carried above {S} [kg]; 0 means no carried mass (the disks still weigh).
    com_m : tuple of float, shape (3,)
        Its centre of mass in {S} [m].
    gravity_m_s2 : tuple of float, shape (3,)
        Gravity vector in {S0} [m/s^2]; ``(0, 0, -g)`` for an upright base, zero for no gravity.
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
        gravity: bool = True,
    ) -> Load:
        """Gravity of the design's carried mass (or ``payload_kg``) at its centre of mass, plus a wrench.

        Parameters
        ----------
        payload_kg : float, optional
            Overrides ``design.carried_mass_kg``; 0 means no carried mass (the disks still weigh).
        base_roll_pitch_rad : (float, float)
            Tilt of the base {S0} in the world [rad] (see :func:`base_rotation_from_roll_pitch`).
        wrench : array_like, shape (6,), optional
            External wrench at the origin of {S}, components in {S0} [N, N m].
        gravity : bool
            False: no gravity at all (neither the carried mass nor the disks weigh).
        """
        if not isinstance(gravity, (bool, np.bool_)):
            raise InputError("gravity", gravity, "True or False (False: no gravity, nothing weighs)")
        mass = design.carried_mass_kg if payload_kg is None else float(payload_kg)
        r_base = base_rotation_from_roll_pitch(*base_roll_pitch_rad)
        g0 = r_base.T @ np.array([0.0, 0.0, -STANDARD_GRAVITY_M_S2]) if gravity else np.zeros(3)
        w = (0.0,) * 6 if wrench is None else tuple(float(x) for x in np.asarray(wrench, float).reshape(6))
        return cls(mass_kg=mass, com_m=tuple(design.carried_com_m), gravity_m_s2=tuple(float(x) for x in g0), wrench=w)

    @property
    def gravity(self) -> bool:
        """Whether gravity acts (a nonzero gravity vector): then the carried mass and the disks weigh."""
        return any(float(x) != 0.0 for x in self.gravity_m_s2)

    def gravity_loads(self, design: Design) -> dict[str, Any]:
        """The gravity loads this load applies to ``design``, for reports: whether gravity acts, the
        gravity vector in {S0} [m/s^2], the carried mass [kg] and its weight [N], the vertebra disks
        (count, mass each [kg]) and their total weight [N]."""
        g = float(np.linalg.norm(self.gravity_m_s2))
        return {
            "gravity": self.gravity,
            "gravity_m_s2": [float(x) for x in self.gravity_m_s2],
            "carried_mass_kg": float(self.mass_kg),
            "carried_weight_N": float(self.mass_kg) * g,
            "disk_count": int(design.vertebra_count),
            "disk_mass_kg": float(design.vertebra_mass_kg),
            "disk_weight_N": int(design.vertebra_count) * float(design.vertebra_mass_kg) * g,
        }

    def check_representable(self, design: Design) -> None:
        """Refuse a load the model cannot represent (:func:`check_representable_load`): the weight of
        the carried mass (field ``payload_kg``) and the wrench (field ``wrench``), each on its own."""
        g = float(np.linalg.norm(self.gravity_m_s2))
        note = f"; a carried mass below {representable_force_N(design) / g:.4g} kg at |g| = {g:.6g} m/s^2" if g > 0.0 else ""
        check_representable_load(design, "payload_kg", float(self.mass_kg), [self.mass_kg * g], note=note)
        check_representable_load(design, "wrench", [float(x) for x in self.wrench], self.wrench[:3], self.wrench[3:])

    def vector(self) -> np.ndarray:
        """``[m, com (3), g (3), wrench (6)]``, shape (13,), the load parameter of the CasADi functions."""
        return np.concatenate([[self.mass_kg], self.com_m, self.gravity_m_s2, self.wrench])


def statics_expressions(
    model: BackboneModel, q: Any, params: Any, tensions: Any, load: Any, jacobians: bool = False
) -> dict[str, Any]:
    """Symbolic statics of a backbone model for CasADi symbols, derived by virtual work.

    Parameters
    ----------
    model : BackboneModel
    q : casadi SX/MX, shape (nq,)
        Generalised coordinates of the model.
    params : casadi SX/MX, shape (n_params,)
        :meth:`BackboneModel.parameter_vector`.
    tensions : casadi SX/MX, shape (n,)
        Tendon tensions [N].
    load : casadi SX/MX, shape (13,)
        :meth:`Load.vector`.
    jacobians : bool
        Also form ``J_pose`` and ``J_l`` (costly for many coordinates; the residual never needs them).

    Returns
    -------
    dict
        ``residual`` (nq,) generalised force balance (zero at equilibrium), ``tendon_force`` (nq,)
        ``-J_l^T F``, ``load_force`` (nq,) ``J_pose^T w(q)`` plus the disks' weights,
        ``elastic_force`` (nq,) ``dU/dq``, ``energy`` (potential, valid when the external moment is
        zero), ``scale`` (nq,) the stiffness scale of each row, plus the kinematic expressions of
        :func:`~cauto_opt.model.backbone.symbolic_kinematics`.
    """
    e = symbolic_kinematics(model, q, params, jacobians=jacobians)
    mass, com, grav, wrench = load[0], load[1:4], load[4:7], load[7:13]
    vertebra_mass = params[model.n_params - 1]
    weight = mass * grav
    lever = e["R"] @ com
    force = wrench[0:3] + weight
    moment = wrench[3:6] + ca.cross(lever, weight)
    w_total = ca.vertcat(force, moment)
    u_elastic = model.elastic_energy([q[i] for i in range(model.nq)], [params[i] for i in range(model.n_params)], CASADI)
    elastic = ca.gradient(u_elastic, q)
    # generalised forces by reverse-mode products (J^T v): no Jacobian matrix is formed
    tendon = -ca.jtimes(e["l"], q, tensions, True)
    disk_weight = vertebra_mass * grav
    u_disks = -sum(ca.dot(disk_weight, d) for d in e["disks"]) if model.disk_weights else ca.SX(0.0) * vertebra_mass
    load_force = ca.jtimes(e["t"], q, force, True) + moment_generalised_force(e["R"], q, moment) - ca.gradient(u_disks, q)
    energy = u_elastic + ca.dot(tensions, e["l"]) - ca.dot(force, e["t"]) - ca.dot(weight, lever) + u_disks
    # the energy without the carried mass's lever term -<weight com^T, R>: see statics_jacobian
    energy_rest = u_elastic + ca.dot(tensions, e["l"]) - ca.dot(force, e["t"]) + u_disks
    scale = ca.vertcat(*model.stiffness_scale([params[i] for i in range(model.n_params)]))
    return {
        **e,
        "residual": elastic - tendon - load_force,
        "tendon_force": tendon,
        "load_force": load_force,
        "elastic_force": elastic,
        "wrench_total": w_total,
        "energy": energy,
        "energy_rest": energy_rest,
        "scale": scale,
    }


def statics_jacobian(q: Any, load: Any, e: dict[str, Any], model: BackboneModel | None = None, params: Any = None, tensions: Any = None) -> Any:
    """``d residual / d q`` (nq, nq) from :func:`statics_expressions` ``e`` of symbols ``q`` and ``load``.

    The residual is ``grad E - m`` with ``E`` the potential energy of every conservative load and
    ``m_k = <M R, dR/dq_k>`` the generalised force of the external moment W (``M`` holds W where
    ``vee`` reads it, see :func:`~cauto_opt.model.backbone.moment_generalised_force`). Both the
    carried mass's lever term of E, ``-<w c^T, R>``, and ``m`` are linear in R, so with a constant
    matrix ``C``::

        d residual / d q = hess(E_rest - <C, R>) |_(C = w c^T + M R)  -  J_R^T (I (x) M) J_R,

    ``E_rest`` the energy without the lever term and ``J_R = d vec(R) / d q`` (column-major vec).
    This is the same matrix as ``hess(E) - jacobian(m, q)`` (an exact identity), without
    differentiating the moment's reverse-mode sweep a second time: the Hessian sweeps see the
    rotation once, through ``<C, R>``.

    A model whose joint values are linear in its coordinates (``joint_matrix()`` ``T`` and
    ``kinematics_of_joints``, the vertebra chain; pass ``model``, ``params`` and ``tensions``) has
    the load terms differentiated in the joint values ``theta = T q`` instead: each tendon chord
    depends on one joint there, so its second derivatives are a block diagonal that the Hessian
    sweeps find for free, and ``d residual / d q = T^T (d residual / d theta) T`` (chain rule of a
    linear map, exact) plus the elastic energy's Hessian.
    """
    mass, com, grav, moment = load[0], load[1:4], load[4:7], load[LOAD_SIZE - 3 :]
    if model is not None and hasattr(model, "joint_matrix") and params is not None and tensions is not None:
        return _joint_space_jacobian(model, q, params, tensions, load)
    rot = e["R"]
    c = ca.SX.sym("c", 3, 3)
    hess = ca.hessian(e["energy_rest"] - ca.dot(ca.vec(c), ca.vec(rot)), q)[0]
    m = ca.SX.zeros(3, 3)
    m[2, 1] = moment[0]
    m[0, 2] = moment[1]
    m[1, 0] = moment[2]
    hess = ca.substitute(hess, c, (mass * grav) @ com.T + m @ rot)
    j_r = ca.jacobian(ca.vec(rot), q)
    return hess - j_r.T @ (ca.kron(ca.SX.eye(3), m) @ j_r)


def _joint_space_jacobian(model: Any, q: Any, params: Any, tensions: Any, load: Any) -> Any:
    """:func:`statics_jacobian` of a model with joint values ``theta = T q`` (see there)."""
    mass, com, grav, wrench = load[0], load[1:4], load[4:7], load[7:13]
    moment = wrench[3:6]
    t_map = model.joint_matrix()
    n_theta = t_map.shape[0]
    theta = ca.SX.sym("theta", n_theta)
    par = [params[i] for i in range(model.n_params)]
    kin = model.kinematics_of_joints([tuple(theta[4 * k + c] for c in range(4)) for k in range(n_theta // 4)], par, CASADI)
    rot = ca.vertcat(*[ca.horzcat(*kin.rotation[3 * i : 3 * i + 3]) for i in range(3)])
    weight = mass * grav
    force = wrench[0:3] + weight
    u_disks = -sum(ca.dot(params[model.n_params - 1] * grav, ca.vertcat(*d)) for d in kin.disk_positions) if model.disk_weights else 0.0
    c = ca.SX.sym("c", 3, 3)
    load_energy = ca.dot(tensions, ca.vertcat(*kin.tendon_lengths)) - ca.dot(force, ca.vertcat(*kin.translation)) + u_disks
    hess = ca.hessian(load_energy - ca.dot(ca.vec(c), ca.vec(rot)), theta)[0]
    m = ca.SX.zeros(3, 3)
    m[2, 1] = moment[0]
    m[0, 2] = moment[1]
    m[1, 0] = moment[2]
    j_r = ca.jacobian(ca.vec(rot), theta)
    jac_theta = ca.substitute(hess, c, weight @ com.T + m @ rot) - j_r.T @ (ca.kron(ca.SX.eye(3), m) @ j_r)
    t_sx = ca.SX(ca.DM(ca.sparsify(ca.DM(t_map))))
    jac_theta = ca.substitute(jac_theta, theta, t_sx @ q)
    u_elastic = model.elastic_energy([q[i] for i in range(model.nq)], par, CASADI)
    return t_sx.T @ jac_theta @ t_sx + ca.hessian(u_elastic, q)[0]


@functools.lru_cache(maxsize=32)
def casadi_statics(model: BackboneModel) -> ca.Function:
    """``(q, params, tensions, load) -> (residual (nq,), d residual / d q (nq, nq), energy)`` of a model."""
    q = ca.SX.sym("q", model.nq)
    p = ca.SX.sym("params", model.n_params)
    f = ca.SX.sym("tensions", model.n_tendons)
    w = ca.SX.sym("load", LOAD_SIZE)
    e = statics_expressions(model, q, p, f, w)
    # d residual / dq: the Hessian of the potential energy (exact for every conservative load:
    # tensions, forces, the carried mass's and the disks' weights) minus the derivative of the
    # external moment's generalised force, the one non-conservative term (statics_jacobian): the
    # same matrix as ca.jacobian(residual, q) with fewer instructions
    jac = statics_jacobian(q, w, e, model, p, f)
    return ca.Function(
        "torso_statics",
        [q, p, f, w],
        [e["residual"], jac, e["energy"]],
        ["q", "params", "tensions", "load"],
        ["residual", "jacobian", "energy"],
    )


def equilibrium_residual(design: Design | BoundModel, q: Any, tensions: Any, load: Load | None = None) -> np.ndarray:
    """Generalised force balance ``dU/dq + J_l^T F - J_pose^T w - (disk weights)`` at coordinates ``q``.

    Parameters
    ----------
    q : array_like, shape (nq,)
        Coordinates of the design's backbone model.
    tensions : array_like, shape (n,)
        [N].

    Returns
    -------
    residual : ndarray, shape (nq,)
        In the units of the generalised forces (N m/rad for angles, N for lengths); zero at equilibrium.
    """
    load = load or Load()
    bm = bind_model(design)
    r, _, _ = casadi_statics(bm.model)(np.asarray(q, float), bm.params, np.asarray(tensions, float), load.vector())
    return np.asarray(r).ravel()


def potential_energy(design: Design | BoundModel, q: Any, tensions: Any, load: Load | None = None) -> float:
    """Total potential energy [J] of backbone, tendons (dead loads) and load (zero external moment)."""
    load = load or Load()
    bm = bind_model(design)
    _, _, e = casadi_statics(bm.model)(np.asarray(q, float), bm.params, np.asarray(tensions, float), load.vector())
    return float(e)


@functools.lru_cache(maxsize=32)
def _elastic_hessian_function(model: BackboneModel) -> ca.Function:
    q = ca.SX.sym("q", model.nq)
    p = ca.SX.sym("p", model.n_params)
    u = model.elastic_energy([q[i] for i in range(model.nq)], [p[i] for i in range(model.n_params)], CASADI)
    return ca.Function("elastic_hessian", [q, p], [ca.hessian(u, q)[0]])


def backbone_stiffness_matrix(design: Design | BoundModel) -> np.ndarray:
    """Stiffness matrix ``K_0 = d^2 U / dq^2`` of the bare backbone at the straight pose, shape (nq, nq)."""
    bm = bind_model(design)
    return np.asarray(_elastic_hessian_function(bm.model)(np.zeros(bm.nq), bm.params))


def relative_stiffness(design: Design | BoundModel, jacobian: np.ndarray) -> np.ndarray:
    """Smallest generalised eigenvalue of ``(sym(J), K_0)``: the stiffness left relative to the bare backbone.

    Parameters
    ----------
    jacobian : ndarray, shape (..., nq, nq)
        ``d residual / d q`` of the equilibrium.

    Returns
    -------
    ndarray, shape (...)
        1 for the bare backbone, lowered by destabilising loads, negative where unstable.
    """
    k0 = backbone_stiffness_matrix(design)
    l_inv = np.linalg.inv(np.linalg.cholesky(k0))
    sym = 0.5 * (jacobian + np.swapaxes(jacobian, -1, -2))
    return np.linalg.eigvalsh(l_inv @ sym @ l_inv.T)[..., 0]


def stiffness_scale(design: Design | BoundModel) -> np.ndarray:
    """Stiffness scale of each coordinate of the design's model at the straight pose, shape (nq,)."""
    return np.array(bind_model(design).stiffness_scale)


@dataclass(frozen=True)
class StaticsResult:
    """Equilibrium under given tensions and load.

    Attributes
    ----------
    configuration : ndarray, shape (..., 4)
        (theta, phi, dl, dphi) [rad, rad, m, rad] of the total bending coordinates.
    bending_coordinates : ndarray, shape (..., 4)
        (u_x, u_y, dl, dphi), the first four model coordinates.
    coordinates : ndarray, shape (..., nq)
        All coordinates of the backbone model.
    transform : ndarray, shape (..., 4, 4)
        Pose of {S} in {S0} [m].
    tendon_lengths : ndarray, shape (..., n)
        [m].
    residual_norm : ndarray, shape (...)
        Largest stiffness-scaled residual at the returned point.
    converged : ndarray of bool, shape (...)
    iterations : int
    relative_stiffness : ndarray, shape (...)
        Smallest generalised eigenvalue of the symmetric part of ``d residual / d q`` relative to
        the bare backbone's stiffness matrix (:func:`relative_stiffness`): 1 for the bare backbone, lowered by a destabilising load
        (the weight of a carried mass), negative where the equilibrium is unstable under the given
        (fixed) tensions. With zero external moment J is the Hessian of the potential energy.
    joint_profile : ndarray, shape (..., N, 4)
        Per-joint deflection (:meth:`BackboneModel.joint_profile`).
    model : str
        The backbone model (``--model`` spelling).
    """

    configuration: np.ndarray
    bending_coordinates: np.ndarray
    coordinates: np.ndarray
    transform: np.ndarray
    tendon_lengths: np.ndarray
    residual_norm: np.ndarray
    converged: np.ndarray
    iterations: int
    relative_stiffness: np.ndarray
    joint_profile: np.ndarray
    model: str

    @property
    def stable(self) -> np.ndarray:
        """Whether the equilibrium is stable under fixed tensions (``relative_stiffness > 0``)."""
        return self.relative_stiffness > 0.0

    @property
    def position(self) -> np.ndarray:
        """Origin of {S} in {S0} [m], shape (..., 3)."""
        return self.transform[..., :3, 3]


@functools.lru_cache(maxsize=32)
def _compiled_fk(model: BackboneModel) -> Any:
    """The compiled batch FK of a model, or None when no library can be built (logged by the cache)."""
    try:
        return compiled_batch(model_functions(model).fk_flat)
    except CompileError:
        return None


def batch_forward_kinematics(design: Design | BoundModel, q: Any, evaluator: Evaluator = Evaluator.AUTO) -> tuple[np.ndarray, np.ndarray]:
    """Pose of {S} and tendon lengths of the design's backbone model at coordinates q.

    Parameters
    ----------
    q : array_like, shape (..., nq)
        Coordinates of the design's model.
    evaluator : Evaluator
        ``AUTO``: compiled C code of the model's CasADi expressions when a compiler works, else
        numpy; ``COMPILED`` raises :class:`~cauto_opt.errors.CompileError` without one; ``NUMPY``.

    Returns
    -------
    T : ndarray, shape (..., 4, 4)
    l : ndarray, shape (..., n)
    """
    bm = bind_model(design)
    model = bm.model
    q = np.asarray(q, dtype=float)
    if q.ndim == 0 or q.shape[-1] != model.nq:
        raise ValueError(f"coordinates must have shape (..., {model.nq}), got {q.shape}")
    lead = q.shape[:-1]
    p = bm.params
    if evaluator is not Evaluator.NUMPY:
        fast = compiled_batch(model_functions(model).fk_flat) if evaluator is Evaluator.COMPILED else _compiled_fk(model)
        if fast is not None:
            flat = np.ascontiguousarray(q.reshape(-1, model.nq))
            t = np.empty((flat.shape[0], 4, 4))
            lengths = np.empty((flat.shape[0], model.n_tendons))
            fast(flat, p, t, lengths)
            return t.reshape(lead + (4, 4)), lengths.reshape(lead + (model.n_tendons,))
    kin = evaluate_numpy(model, q, p)
    t = np.zeros(lead + (4, 4))
    for k in range(9):
        t[..., k // 3, k % 3] = kin.rotation[k]
    for k in range(3):
        t[..., k, 3] = kin.translation[k]
    t[..., 3, 3] = 1.0
    lengths = np.stack([np.broadcast_to(x, lead) for x in kin.tendon_lengths], axis=-1)
    return t, lengths


@functools.lru_cache(maxsize=32)
def _packed_statics(model: BackboneModel) -> ca.Function:
    """``(x = [q, tensions, load], params) -> (residual (nq,), jacobian (nq * nq,), J_l (n * nq,), l (n,))``
    (matrices column-major): the statics of :func:`casadi_statics` plus the tendon lengths and their
    Jacobian, in the two-input form that :func:`compiled_batch` loops over."""
    x = ca.SX.sym("x", model.nq + model.n_tendons + LOAD_SIZE)
    p = ca.SX.sym("params", model.n_params)
    q, f, w = x[: model.nq], x[model.nq : model.nq + model.n_tendons], x[model.nq + model.n_tendons :]
    e = statics_expressions(model, q, p, f, w)
    outs = [e["residual"], ca.vec(statics_jacobian(q, w, e, model, p, f)), ca.vec(ca.jacobian(e["l"], q)), e["l"]]
    return ca.Function(f"statics_{model.key}", [x, p], [ca.densify(o) for o in outs], ["x", "params"], ["residual", "jacobian", "J_l", "l"])


#: Per model: the compiled statics or the reason it cannot be built (emptied by compile_cache.clear_memo).
_STATICS_MEMO: dict[BackboneModel, Any] = register_memo({})


def compiled_statics(model: BackboneModel) -> Any:
    """The compiled batch statics of a model (built on first use, cached on disk).

    Call it as ``fn(x, params, residual, jacobian, J_l, l)`` with ``x`` (k, nq + n + 13) rows
    ``[q, tensions, Load.vector()]`` and preallocated outputs of k x (nq, nq * nq, n * nq, n)
    doubles (matrices column-major): see :class:`~cauto_opt.model.compile_cache.CompiledBatch`.
    The residual and its Jacobian are those of :func:`casadi_statics`.

    Raises
    ------
    CompileError
        The library cannot be built (remembered for the process).
    """
    known = _STATICS_MEMO.get(model)
    if known is None:
        try:
            known = compiled_batch(_packed_statics(model))
        except CompileError as exc:
            known = exc
        _STATICS_MEMO[model] = known
    if isinstance(known, CompileError):
        raise CompileError(known.reason, known.command)
    return known


def _statics_evaluator(model: BackboneModel, evaluator: Evaluator) -> Any:
    """``(q (k, nq), params, tensions (k, n), load (13,)) -> (residual (k, nq), jacobian (k, nq, nq))``."""
    nq, n = model.nq, model.n_tendons
    if evaluator is Evaluator.COMPILED:
        fast = compiled_statics(model)

        def compiled(q: np.ndarray, params: np.ndarray, f: np.ndarray, lv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            k = q.shape[0]
            x = np.ascontiguousarray(np.concatenate([q, f, np.broadcast_to(lv, (k, LOAD_SIZE))], axis=1))
            r, jac = np.empty((k, nq)), np.empty((k, nq, nq))
            fast(x, params, r, jac, np.empty((k, n * nq)), np.empty((k, n)))
            return r, jac.transpose(0, 2, 1)  # column-major vec -> (nq, nq)

        return compiled
    fun = casadi_statics(model)

    def vm(q: np.ndarray, params: np.ndarray, f: np.ndarray, lv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = q.shape[0]
        r, jac, _ = fun(q.T, params, f.T, lv)
        return np.asarray(r).T.reshape(k, nq), np.asarray(jac).T.reshape(k, nq, nq).transpose(0, 2, 1)

    return vm


def forward_statics(
    design: Design | BoundModel,
    tensions: Any,
    load: Load | None = None,
    evaluator: Evaluator = Evaluator.NUMPY,
    initial: Any = None,
) -> StaticsResult:
    """Equilibrium configuration for given tendon tensions and load (Newton's method, batched).

    Parameters
    ----------
    design : Design or BoundModel
        Its ``backbone_model`` selects the model.
    tensions : array_like, shape (..., n)
        Tendon tensions [N] (any sign is accepted; physically F_i >= 0).
    load : Load, optional
        Gravity of a carried mass and an external wrench; default none.
    evaluator : Evaluator
        How the residual and its Jacobian are evaluated: ``NUMPY`` (default) in CasADi's virtual
        machine (nothing to compile); ``COMPILED`` as C code of the same expressions, compiled once
        and cached on disk (:mod:`cauto_opt.model.compile_cache`; raises
        :class:`~cauto_opt.errors.CompileError` without a working compiler): worth it for the
        vertebra chain's large batches; ``AUTO`` is ``NUMPY`` (no call compiles by surprise).
    initial : array_like, shape (..., nq), optional
        Starting coordinates of Newton's method (default: the straight pose). The same equilibrium
        is found from any start in its basin; a close start saves iterations.

    Returns
    -------
    StaticsResult
    """
    tensions = np.asarray(tensions, dtype=float)
    n = bind_model(design).n_tendons
    if tensions.ndim == 0 or tensions.shape[-1] != n:
        raise InputError("tensions", tensions.tolist(), f"{n} values (one per tendon), N")
    if not np.all(np.isfinite(tensions)):
        raise InputError("tensions", tensions.tolist(), "finite numbers, N")
    if not isinstance(evaluator, Evaluator):
        raise InputError("evaluator", evaluator, f"an Evaluator: {[e.name for e in Evaluator]}")
    load = load or Load()
    bm = bind_model(design)
    design, model = bm.design, bm.model
    nq = model.nq
    lead = tensions.shape[:-1]
    f = tensions.reshape(-1, n)
    m = f.shape[0]
    evaluate = _statics_evaluator(model, evaluator)
    params = bm.params
    lv = load.vector()
    scale = bm.stiffness_scale
    if initial is None:
        q = np.zeros((m, nq))
    else:
        q = np.array(np.broadcast_to(np.asarray(initial, dtype=float), lead + (nq,)), dtype=float).reshape(m, nq)
        if not np.all(np.isfinite(q)):
            raise InputError("initial", q.tolist(), f"finite coordinates, shape (..., {nq})")
    res_norm = np.full(m, np.inf)
    jac = np.empty((m, nq, nq))
    active = np.arange(m)
    evaluations = 0
    while active.size:  # at most _NEWTON_MAX_ITER steps, each point evaluated after its last one
        evaluations += 1
        r, j = evaluate(q[active], params, f[active], lv)
        res_norm[active] = np.max(np.abs(r) / scale, axis=1)
        jac[active] = j  # the Jacobian at the returned point: kept for the stability measure
        if evaluations > _NEWTON_MAX_ITER:
            break
        more = res_norm[active] > _NEWTON_TOL
        r, j, active = r[more], j[more], active[more]
        if active.size:
            q[active] += np.linalg.solve(j, -r[..., None])[..., 0]
    iterations = min(evaluations, _NEWTON_MAX_ITER)
    converged = res_norm <= 1e3 * _NEWTON_TOL
    rel_stiffness = relative_stiffness(design, jac)
    q = q.reshape(lead + (nq,))
    b = model.bending_coordinates_from_coordinates(q)
    t_flat, l_flat = model_functions(model).fk_flat(q.reshape(-1, nq).T, params)  # CasADi VM: no compile, no disks
    transform = np.asarray(t_flat).T.reshape(lead + (4, 4))
    lengths = np.asarray(l_flat).T.reshape(lead + (n,))
    return StaticsResult(
        configuration=configuration_from_bending_coordinates(b),
        bending_coordinates=b,
        coordinates=q,
        transform=transform,
        tendon_lengths=lengths,
        residual_norm=res_norm.reshape(lead),
        converged=converged.reshape(lead),
        iterations=iterations,
        relative_stiffness=rel_stiffness.reshape(lead),
        joint_profile=model.joint_profile(q),
        model=model.spec,
    )
