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

import ctypes
import functools
import logging
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.errors import CompileError, InputError
from cauto_opt.model.backbone import (
    BackboneModel,
    model_functions,
    moment_generalised_force,
    symbolic_kinematics,
)
from cauto_opt.model.backend import CASADI
from cauto_opt.model.bound import BoundModel, bind_model, compiled_model_fk
from cauto_opt.model.c_linalg import DENSE_LINALG_C
from cauto_opt.model.compile_cache import compile_functions, compiled_batch, find_compiler, register_memo, thread_count
from cauto_opt.model.design import PAYLOAD_KG_MAX, STANDARD_GRAVITY_M_S2, Design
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
    "check_elongation",
    "check_payload_kg",
    "check_representable_load",
    "compiled_joint_statics",
    "compiled_statics",
    "equilibrium_residual",
    "forward_statics",
    "has_chain_structure",
    "joint_map_columns",
    "joint_statics_function",
    "potential_energy",
    "representable_force_N",
    "statics_expressions",
    "statics_jacobian",
]

_LOG = logging.getLogger(__name__)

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


#: Units :func:`check_elongation` states an elongation in, as factors from metres.
_LENGTH_UNITS = {"m": 1.0, "mm": 1e3}


def check_elongation(design: Design, value: Any, field: str = "dl", unit: str = "m") -> float:
    """``value`` (a backbone elongation in ``unit``, "m" or "mm") if it is within ``(-L, +L)``, L the
    design's backbone length: a backbone of length <= 0 (or doubled) is outside what the model
    represents. Else :class:`InputError` naming ``field``, the value and the bound in ``unit``.
    Returns the elongation in metres."""
    scale = _LENGTH_UNITS[unit]
    length = scale * float(design.backbone_length_m)
    allowed = f"an elongation in (-{length:g}, {length:g}) {unit} (the backbone length L)"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(field, value, allowed)
    v = float(value)
    if not -length < v < length:  # nan too
        raise InputError(field, value, allowed)
    return v / scale


def check_payload_kg(value: Any, field: str = "payload_kg") -> float:
    """``value`` as a float if it is a carried mass the model represents, in
    ``[0, PAYLOAD_KG_MAX]`` kg (:data:`cauto_opt.model.design.PAYLOAD_KG_MAX`), else
    :class:`InputError` naming ``field``. The one check of every carried mass given to a load, a
    twin or a plan."""
    allowed = f"a finite carried mass in [0, {PAYLOAD_KG_MAX:g}] kg"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(field, value, allowed)
    v = float(value)
    if not (math.isfinite(v) and 0.0 <= v <= PAYLOAD_KG_MAX):
        raise InputError(field, value, allowed)
    return v


@dataclass(frozen=True)
class Load:
    """External load on the upper torso.

    Gravity acts on the carried mass and on every vertebra disk (``design.vertebra_mass_kg``
    each), both along ``gravity_m_s2``: a carried mass of 0 removes the first only; a zero gravity
    vector (:meth:`from_design` with ``gravity=False``) removes both, the weightless case.

    Attributes
    ----------
    mass_kg : float
        Mass carried above {S} [kg], in ``[0, PAYLOAD_KG_MAX]`` (:func:`check_payload_kg`); 0 means
        no carried mass (the disks still weigh).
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
        check_payload_kg(self.mass_kg)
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


def has_chain_structure(model: BackboneModel) -> bool:
    """Whether the model is a serial chain of N four-valued joints with values ``theta = T q``, T
    square (``joint_matrix``, ``kinematics_of_joints`` and ``joint_elastic_energy``), whose
    tendons run as straight chords between holes of its disks (the vertebra chain): the models
    whose statics run in the joint values (:func:`joint_statics_function`)."""
    return all(hasattr(model, a) for a in ("joint_matrix", "kinematics_of_joints", "joint_elastic_energy")) and (
        model.nq == 4 * model.vertebra_count
    )


_has_chain_structure = has_chain_structure


@functools.lru_cache(maxsize=32)
def _chain_joint_function(model: BackboneModel) -> ca.Function:
    """One joint of a chain model, local to its joint values ``theta_k = (v_x, v_y, s, tau)``.

    ``(theta_k (4,), params, tensions) -> (A (3, 4), dA (12, 4), d2A (48, 4), omega (3, 4), v (3, 4),
    g (4,), H (4, 4), G_l (4, n), l (n,))``: the joint's transform ``A_k`` (top three rows of the homogeneous matrix,
    column-major), its first and second derivatives in ``theta_k``, the joint twists of the four
    joint values in the lower disk's frame (``dA A^-1 = [omega^, v]``), and the gradient and Hessian
    of ``sum_i F_i chord_i(theta_k)``, each chord's gradient and length: every tendon chord depends
    on this joint only.
    """
    th = ca.SX.sym("th", 4)
    p = ca.SX.sym("p", model.n_params)
    f = ca.SX.sym("f", model.n_tendons)
    kin = model.kinematics_of_joints([tuple(th[c] for c in range(4))], [p[i] for i in range(model.n_params)], CASADI)
    rot = ca.vertcat(*[ca.horzcat(*kin.rotation[3 * i : 3 * i + 3]) for i in range(3)])
    trans = ca.vertcat(*kin.translation)
    a = ca.horzcat(rot, trans)
    da = ca.jacobian(ca.vec(a), th)
    d2a = ca.jacobian(da, th)
    omega, vel = [], []
    for c in range(4):
        dr = ca.reshape(da[:9, c], 3, 3)
        w = dr @ rot.T
        om = ca.vertcat(w[2, 1], w[0, 2], w[1, 0])
        omega.append(om)
        vel.append(da[9:12, c] - ca.cross(om, trans))
    # chord i = A (o_i, 1) - o_i with o_i the hole offset in the disk plane (the chain's
    # kinematics_of_joints): its derivatives are those of A, so the gradient and Hessian of
    # sum F_i |chord_i| follow from dA and d2A without differentiating the lengths again
    par = model.split_parameters([p[i] for i in range(model.n_params)])
    grad = ca.SX.zeros(4)
    hess = ca.SX.zeros(4, 4)
    chord_grads, chord_lengths = [], []
    for i, alpha in enumerate(par["angles"]):
        ox, oy = par["radius"] * ca.cos(alpha), par["radius"] * ca.sin(alpha)
        hole = ca.vertcat(ox, oy, 0.0, 1.0)
        d = a @ hole - ca.vertcat(ox, oy, 0.0)
        length = ca.norm_2(d)
        u = d / length
        jd = ca.horzcat(*[ca.reshape(da[:, c], 3, 4) @ hole for c in range(4)])  # (3, 4)
        gl = jd.T @ u
        chord_grads.append(gl)
        chord_lengths.append(length)
        grad = grad + f[i] * gl
        curv = ca.SX.zeros(4, 4)
        for c in range(4):
            for c2 in range(c, 4):
                v = ca.dot(u, ca.reshape(d2a[12 * c2 : 12 * c2 + 12, c], 3, 4) @ hole)
                curv[c, c2] = v
                curv[c2, c] = v
        hess = hess + f[i] * ((jd.T @ jd - gl @ gl.T) / length + curv)
    return ca.Function(
        f"chain_joint_{model.key}", [th, p, f],
        [a, da, d2a, ca.horzcat(*omega), ca.horzcat(*vel), grad, hess, ca.horzcat(*chord_grads), ca.vertcat(*chord_lengths)],
        ["theta", "params", "tensions"], ["A", "dA", "d2A", "omega", "v", "g", "H", "G_l", "l"],
    )  # fmt: skip


def _homogeneous(a: Any) -> Any:
    return ca.vertcat(a, ca.horzcat(0, 0, 0, 1))


def chain_joint_statics(model: BackboneModel, theta: Any, params: Any, tensions: Any, load: Any, locs: Any = None,
                        parts: dict[str, Any] | None = None) -> tuple[Any, Any]:
    """Residual and Jacobian of a chain model in its joint values ``theta``, by sweeps along the chain.

    ``locs``: the outputs of :func:`_chain_joint_function` for each joint (default: evaluated here,
    inlined); symbols stand for them when the sweeps are a function of their own (:func:`joint_statics_function`).
    ``parts``: if given, filled with the pieces in the joint values (``tendon`` ``J_l^T F``, ``load``
    the load's generalised force with the sign of ``load_force``, ``elastic``, ``J_l`` (n, 4N),
    ``J_pose`` (6, 4N), ``l`` (n,)).

    The same quantities as :func:`statics_expressions` and :func:`statics_jacobian` (an exact
    rewriting, equal to round-off), built from the chain's structure instead of differentiating the
    whole expanded chain. With the joint values ``theta = T q`` (``joint_matrix``), the chain's
    transforms ``T_e = A_1 ... A_e`` and the load written as ``sum_e <G_e, T_e>`` (the end
    ``G_N = -[C, P]`` with ``C = w c^T + M R`` held fixed as in :func:`statics_jacobian`, every
    disk ``G_e = -[0, m_v g]``):

    * gradient of joint k's values: ``<Gamma_k, dA_k>``, ``Gamma_k = P_(k-1)^T Lambda_k`` with the
      prefix ``P_(k-1)`` and the backward sweep ``Lambda_k = G_k + Lambda_(k+1) A_(k+1)^T``;
    * second derivatives within joint k: ``<Gamma_k, d2A_k>``; between joints i < j:
      ``<Q_j, S_a^ S_b^>`` with the spatial twists ``S`` of the joint values and
      ``Q_j = sum_(e >= j) G_e T_e^T`` (a backward sweep), i.e.
      ``omega_a . ((Q1^T - tr Q1) omega_b + v_b x q2)``;
    * the external moment's term ``-<dR/da, M dR/db> = -tr(omega_a^ ^T M omega_b^)``;
    * the tendon chords: local to each joint (block diagonal);

    then ``r_q = T^T r_theta + dU/dq`` and ``J_q = T^T J_theta T + d^2U/dq^2`` (chain rule of the
    linear map).
    """
    n_j = model.vertebra_count
    mass, com, grav, wrench = load[0], load[1:4], load[4:7], load[7:13]
    m = ca.SX.zeros(3, 3)
    m[2, 1] = wrench[3]
    m[0, 2] = wrench[4]
    m[1, 0] = wrench[5]
    weight = mass * grav
    force = wrench[0:3] + weight
    joint = _chain_joint_function(model)
    if locs is None:
        locs = [joint.call([theta[4 * k : 4 * k + 4], params, tensions]) for k in range(n_j)]
    a_mats = [_homogeneous(loc[0]) for loc in locs]
    prefix = [ca.SX.eye(4)]
    for a in a_mats:
        prefix.append(prefix[-1] @ a)
    rot = prefix[-1][:3, :3]
    c_fixed = weight @ com.T + m @ rot
    g_disk = -params[model.n_params - 1] * grav if model.disk_weights else None

    def g_of(e: int) -> Any:  # G_e (4x4, bottom row zero) of the frame after joint e (1-based)
        g = ca.SX.zeros(4, 4)
        if e == n_j:
            g[:3, :3] = -c_fixed
            g[:3, 3] = -force
        if g_disk is not None:
            g[:3, 3] = g[:3, 3] + g_disk
        return g

    lam = [None] * (n_j + 1)  # lam[k], k = 1..N
    qmat = [None] * (n_j + 2)
    lam[n_j] = g_of(n_j)
    qmat[n_j] = g_of(n_j) @ prefix[n_j].T
    for k in range(n_j - 1, 0, -1):
        lam[k] = g_of(k) + lam[k + 1] @ a_mats[k].T  # a_mats[k] is A_(k+1)
        qmat[k] = qmat[k + 1] + g_of(k) @ prefix[k].T
    n_th = 4 * n_j
    grad = [None] * n_th
    hess = ca.SX.zeros(n_th, n_th)
    omegas, vels = [], []
    for k in range(1, n_j + 1):
        _, da, d2a, om_loc, v_loc, g_t, h_t = locs[k - 1][:7]
        gam = (prefix[k - 1].T @ lam[k])[:3, :]
        gam_v = ca.vec(gam)
        rp, pp = prefix[k - 1][:3, :3], prefix[k - 1][:3, 3]
        for c in range(4):
            grad[4 * (k - 1) + c] = ca.dot(gam_v, da[:, c]) + g_t[c]
            om = rp @ om_loc[:, c]
            omegas.append(om)
            vels.append(rp @ v_loc[:, c] + ca.cross(pp, om))
        blk = ca.SX.zeros(4, 4)
        for c in range(4):
            for c2 in range(c, 4):
                v = ca.dot(gam_v, d2a[12 * c2 : 12 * c2 + 12, c]) + h_t[c, c2]
                blk[c, c2] = v
                blk[c2, c] = v
        hess[4 * (k - 1) : 4 * k, 4 * (k - 1) : 4 * k] = blk
    for j in range(2, n_j + 1):
        q1, q2 = qmat[j][:3, :3], qmat[j][:3, 3]
        b1 = q1.T - ca.trace(q1) * ca.SX.eye(3)
        for cb in range(4):
            b = 4 * (j - 1) + cb
            y = b1 @ omegas[b] + ca.cross(vels[b], q2)
            for a in range(4 * (j - 1)):
                h = ca.dot(omegas[a], y)
                hess[a, b] = h
                hess[b, a] = h
    hats = [ca.DM([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]]) for e in ([1, 0, 0], [0, 1, 0], [0, 0, 1])]
    kmom = ca.SX.zeros(3, 3)
    for i in range(3):
        for j in range(3):
            kmom[i, j] = ca.trace(hats[i].T @ m @ hats[j])
    om_mat = ca.horzcat(*omegas)
    jac_theta = hess - om_mat.T @ (kmom @ om_mat)
    par = [params[i] for i in range(model.n_params)]
    th = ca.SX.sym("theta", n_th)  # the elastic energy is differentiated in a symbol, then evaluated at theta
    u_elastic = model.joint_elastic_energy([tuple(th[4 * k + c] for c in range(4)) for k in range(n_j)], par, CASADI)
    el_hess, el_grad = ca.substitute(ca.hessian(u_elastic, th), [th], [theta])
    if parts is not None:
        tendon = ca.vertcat(*[locs[k][5] for k in range(n_j)])
        pos = prefix[-1][:3, 3]
        parts["tendon"] = tendon
        parts["load"] = tendon - ca.vertcat(*grad)  # -(gradient of the load's potential, C held fixed)
        parts["elastic"] = el_grad
        parts["J_l"] = ca.vertcat(*[locs[k][7] for k in range(n_j)]).T
        parts["J_pose"] = ca.vertcat(ca.horzcat(*[vels[a] + ca.cross(omegas[a], pos) for a in range(n_th)]), om_mat)
        parts["l"] = sum(locs[k][8] for k in range(n_j))
    return ca.vertcat(*grad) + el_grad, jac_theta + el_hess


def chain_statics_expressions(model: BackboneModel, q: Any, params: Any, tensions: Any, load: Any) -> tuple[Any, Any]:
    """Residual (nq,) and ``d residual / d q`` (nq, nq) of a chain model (:func:`chain_joint_statics`
    mapped to the coordinates: ``r_q = T^T r_theta``, ``J_q = T^T J_theta T`` with ``theta = T q``)."""
    t_sx = ca.SX(ca.sparsify(ca.DM(model.joint_matrix())))
    r_theta, j_theta = chain_joint_statics(model, t_sx @ q, params, tensions, load)
    return t_sx.T @ r_theta, t_sx.T @ j_theta @ t_sx




def chain_structure_expressions(model: BackboneModel, q: Any, params: Any, tensions: Any, load: Any) -> dict[str, Any]:
    """The wrench analysis's structure of a chain model in its coordinates, from the sweeps
    (:func:`chain_joint_statics`): ``A_full`` (nq, n) ``= -J_l^T``, ``J_pose`` (6, nq),
    ``elastic`` ``dU/dq``, ``load_force``, ``jacobian`` ``d residual / d q`` and ``lengths``; the
    same quantities as from :func:`statics_expressions` (equal to round-off)."""
    t_sx = ca.SX(ca.sparsify(ca.DM(model.joint_matrix())))
    parts: dict[str, Any] = {}
    _, j_theta = chain_joint_statics(model, t_sx @ q, params, tensions, load, parts=parts)
    return {
        "A_full": -(t_sx.T @ parts["J_l"].T),
        "J_pose": parts["J_pose"] @ t_sx,
        "elastic": t_sx.T @ parts["elastic"],
        "load_force": t_sx.T @ parts["load"],
        "jacobian": t_sx.T @ j_theta @ t_sx,
        "lengths": parts["l"],
    }


@functools.lru_cache(maxsize=32)
def chain_functions(model: BackboneModel) -> dict[str, ca.Function]:
    """A chain model's statics as functions that call the one-joint function N times and the sweeps
    once (instead of inlining N copies of the joint's expressions): their C code is a few times
    smaller and compiles in seconds. All take ``(q, params, tensions, load)``:

    * ``residual``: the residual (nq,) of :func:`casadi_statics`;
    * ``statics``: the residual and ``d residual / d q`` (nq, nq);
    * ``structure``: ``A_full`` (nq, n), ``J_pose`` (6, nq), ``elastic``, ``load_force``,
      ``jacobian`` (nq, nq), ``lengths`` (n,), as :func:`chain_structure_expressions`.

    The same expressions as :func:`chain_statics_expressions` (the numbers agree to round-off).
    """
    joint = _chain_joint_function(model)
    n_j, nq, n = model.vertebra_count, model.nq, model.n_tendons
    th_s = ca.SX.sym("theta", 4 * n_j)
    p_s = ca.SX.sym("params", model.n_params)
    f_s = ca.SX.sym("tensions", n)
    w_s = ca.SX.sym("load", LOAD_SIZE)
    loc_syms = [[ca.SX.sym(f"j{k}_{joint.name_out(i)}", joint.sparsity_out(i)) for i in range(joint.n_out())] for k in range(n_j)]
    parts: dict[str, Any] = {}
    r_s, j_s = chain_joint_statics(model, th_s, p_s, f_s, w_s, loc_syms, parts)
    first = (0, 1, 5)  # A, dA, g: all the residual needs of a joint
    joint_r = ca.Function(f"{joint.name()}_r", joint.sx_in(), [joint.call(joint.sx_in())[i] for i in first])
    base = [th_s, p_s, f_s, w_s]
    sweep_r = ca.Function(f"chain_sweep_r_{model.key}", base + [loc[i] for loc in loc_syms for i in first], [r_s])
    sweep_rj = ca.Function(f"chain_sweep_rj_{model.key}", base + [x for loc in loc_syms for x in loc], [r_s, ca.densify(j_s)])
    sweep_st = ca.Function(f"chain_sweep_st_{model.key}", base + [x for loc in loc_syms for x in loc],
                           [ca.densify(parts[k]) for k in ("J_l", "J_pose", "elastic", "load")] + [ca.densify(j_s), parts["l"]])  # fmt: skip
    q = ca.MX.sym("q", nq)
    p = ca.MX.sym("params", model.n_params)
    f = ca.MX.sym("tensions", n)
    w = ca.MX.sym("load", LOAD_SIZE)
    t_mx = ca.MX(ca.sparsify(ca.DM(model.joint_matrix())))
    theta = t_mx @ q
    ins, names = [q, p, f, w], ["q", "params", "tensions", "load"]
    locs_r = [joint_r.call([theta[4 * k : 4 * k + 4], p, f]) for k in range(n_j)]
    (r_theta,) = sweep_r.call([theta, p, f, w] + [x for loc in locs_r for x in loc])
    locs = [joint.call([theta[4 * k : 4 * k + 4], p, f]) for k in range(n_j)]
    r2, j2 = sweep_rj.call([theta, p, f, w] + [x for loc in locs for x in loc])
    j_l, j_pose, elastic, load_t, j3, lengths = sweep_st.call([theta, p, f, w] + [x for loc in locs for x in loc])
    jac = t_mx.T @ j2 @ t_mx
    return {
        "residual": ca.Function(f"chain_residual_{model.key}", ins, [t_mx.T @ r_theta], names, ["residual"]),
        "statics": ca.Function(f"chain_statics_{model.key}", ins, [t_mx.T @ r2, jac], names, ["residual", "jacobian"]),
        "structure": ca.Function(
            f"chain_structure_{model.key}", ins,
            [-(t_mx.T @ j_l.T), j_pose @ t_mx, t_mx.T @ elastic, t_mx.T @ load_t, t_mx.T @ j3 @ t_mx, lengths], names,
            ["A_full", "J_pose", "elastic", "load_force", "jacobian", "lengths"],
        ),
    }  # fmt: skip


@functools.lru_cache(maxsize=32)
def joint_statics_function(model: BackboneModel) -> ca.Function:
    """``(x = [q, tensions, load], params) -> (r_theta (4N,), J_theta (4N * 4N,) column-major, G_theta
    (4N, n), l (n,))`` of a chain model: ``G_theta = d r_theta / d tensions`` (the tendon-length
    Jacobian in the joint values, transposed) and the tendon lengths are what the inverse statics
    add (:mod:`cauto_opt.analysis.ik.structured`); the forward statics' C driver leaves them unwritten.

    The residual and its Jacobian in the joint values ``theta = T q`` (:func:`chain_joint_statics`;
    ``r_q = T^T r_theta``, ``J_q = T^T J_theta T``), as a function that calls the one-joint function
    N times and the sweeps once instead of inlining N copies: its C code is a few times smaller,
    so it compiles in seconds.
    """
    nq, n = model.nq, model.n_tendons
    joint = _chain_joint_function(model)
    n_j = model.vertebra_count
    # the sweeps as an SX function of the joint functions' outputs (symbols of their sparsity)
    th_s = ca.SX.sym("theta", 4 * n_j)
    p_s = ca.SX.sym("params", model.n_params)
    f_s = ca.SX.sym("tensions", n)
    w_s = ca.SX.sym("load", LOAD_SIZE)
    loc_syms = [[ca.SX.sym(f"j{k}_{joint.name_out(i)}", joint.sparsity_out(i)) for i in range(joint.n_out())] for k in range(n_j)]
    r_s, j_s = chain_joint_statics(model, th_s, p_s, f_s, w_s, loc_syms)
    sweep = ca.Function(f"chain_sweeps_{model.key}", [th_s, p_s, f_s, w_s, *[x for loc in loc_syms for x in loc]], [r_s, ca.densify(ca.vec(j_s))])
    x = ca.MX.sym("x", nq + n + LOAD_SIZE)
    p = ca.MX.sym("params", model.n_params)
    q, f, w = x[:nq], x[nq : nq + n], x[nq + n :]
    theta = ca.MX(ca.sparsify(ca.DM(model.joint_matrix()))) @ q
    locs = [joint.call([theta[4 * k : 4 * k + 4], p, f]) for k in range(n_j)]
    r, jac = sweep.call([theta, p, f, w, *[x for loc in locs for x in loc]])
    # d r_theta / d tensions: each tendon's chord gradients, joint by joint (the chords are local)
    g_f = ca.densify(ca.vertcat(*[loc[7] for loc in locs]))
    lengths = sum(loc[8] for loc in locs)
    return ca.Function(f"joint_statics_{model.key}", [x, p], [r, jac, g_f, ca.densify(lengths)], ["x", "params"],
                       ["r_theta", "J_theta", "G_theta", "l"])  # fmt: skip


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
    # same matrix as ca.jacobian(residual, q) with fewer instructions; a chain model's by sweeps
    # along the chain (chain_statics_expressions, the same numbers with far fewer instructions)
    if _has_chain_structure(model):
        residual, jac = chain_statics_expressions(model, q, p, f, w)
    else:
        residual, jac = e["residual"], statics_jacobian(q, w, e, model, p, f)
    return ca.Function(
        "torso_statics",
        [q, p, f, w],
        [residual, jac, e["energy"]],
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


def batch_forward_kinematics(design: Design | BoundModel, q: Any, evaluator: Evaluator = Evaluator.AUTO) -> tuple[np.ndarray, np.ndarray]:
    """Pose of {S} (..., 4, 4) and tendon lengths (..., n) of the design's backbone model at its
    coordinates q (..., nq): :meth:`cauto_opt.model.bound.BoundModel.forward_kinematics`."""
    return bind_model(design).forward_kinematics(q, evaluator)


@functools.lru_cache(maxsize=32)
def _packed_statics(model: BackboneModel) -> ca.Function:
    """``(x = [q, tensions, load], params) -> (residual (nq,), jacobian (nq * nq,), J_l (n * nq,), l (n,))``
    (matrices column-major): the statics of :func:`casadi_statics` plus the tendon lengths and their
    Jacobian, in the two-input form that :func:`compiled_batch` loops over."""
    x = ca.SX.sym("x", model.nq + model.n_tendons + LOAD_SIZE)
    p = ca.SX.sym("params", model.n_params)
    q, f, w = x[: model.nq], x[model.nq : model.nq + model.n_tendons], x[model.nq + model.n_tendons :]
    e = statics_expressions(model, q, p, f, w)
    if _has_chain_structure(model):
        residual, jac = chain_statics_expressions(model, q, p, f, w)
    else:
        residual, jac = e["residual"], statics_jacobian(q, w, e, model, p, f)
    outs = [residual, ca.vec(jac), ca.vec(ca.jacobian(e["l"], q)), e["l"]]
    return ca.Function(f"statics_{model.key}", [x, p], [ca.densify(o) for o in outs], ["x", "params"], ["residual", "jacobian", "J_l", "l"])


def _packed_chain_statics(model: BackboneModel) -> ca.Function:
    """:func:`_packed_statics` of a chain model from :func:`chain_functions` (the same outputs)."""
    chain = chain_functions(model)
    x = ca.MX.sym("x", model.nq + model.n_tendons + LOAD_SIZE)
    p = ca.MX.sym("params", model.n_params)
    q, f, w = x[: model.nq], x[model.nq : model.nq + model.n_tendons], x[model.nq + model.n_tendons :]
    (residual,) = chain["residual"].call([q, p, f, w])
    a_full, _, _, _, jac, lengths = chain["structure"].call([q, p, f, w])
    outs = [residual, ca.vec(jac), ca.vec(-a_full.T), lengths]
    return ca.Function(f"chain_packed_statics_{model.key}", [x, p], [ca.densify(o) for o in outs], ["x", "params"],
                       ["residual", "jacobian", "J_l", "l"])  # fmt: skip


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
            if _has_chain_structure(model):  # calls the chain's one-joint function: small C code, seconds to compile
                known = compiled_batch(_packed_chain_statics(model), opt_level=CHAIN_OPT_LEVEL)
            else:
                known = compiled_batch(_packed_statics(model))
        except CompileError as exc:
            known = exc
        _STATICS_MEMO[model] = known
    if isinstance(known, CompileError):
        raise CompileError(known.reason, known.command)
    return known


#: C driver of the chain's Newton iteration, compiled with :func:`joint_statics_function` (per pose:
#: the same steps as :func:`forward_statics`' batched numpy loop, the LU solve with partial
#: pivoting as LAPACK's, and the smallest eigenvalue of the scaled symmetric Jacobian by
#: Householder tridiagonalisation and Sturm bisection).
_CHAIN_NEWTON_C = r"""
#include <math.h>
#include <float.h>
#include <stdlib.h>
#include <string.h>
#define CN_NQ %(nq)d
#define CN_NX %(nx)d

%(dense_linalg)s
static int cn_sturm(const double *d, const double *e2, double x, double pivmin, int n) {
  int i, count = 0;
  double q = d[0] - x;
  if (fabs(q) < pivmin) q = -pivmin;
  if (q < 0.0) ++count;
  for (i = 1; i < n; ++i) {
    q = d[i] - x - e2[i - 1] / q;
    if (fabs(q) < pivmin) q = -pivmin;
    if (q < 0.0) ++count;
  }
  return count;
}

/* Smallest eigenvalue of the tridiagonal (d, e off-diagonal; e2 scratch) to relative precision:
   bisection on Sturm counts from the Gershgorin interval until the bracket [lo, hi] (no eigenvalue
   below lo, at least one up to hi) is narrow, then Newton's method on the characteristic
   polynomial from lo (from the left of the smallest root it never passes it; a step that would,
   or no convergence, goes back to bisection). */
#define CN_NEWTON_WIDTH 1e-3
#define CN_NEWTON_MAX 12
static double cn_smallest_tridiagonal(const double *d, const double *e, double *e2, int n) {
  double lo = d[0], hi = d[0], norm, pivmin, mid;
  int i, it;
  for (i = 0; i < n; ++i) {
    double r = (i > 0 ? fabs(e[i - 1]) : 0.0) + (i < n - 1 ? fabs(e[i]) : 0.0);
    if (d[i] - r < lo) lo = d[i] - r;
    if (d[i] + r > hi) hi = d[i] + r;
    if (i < n - 1) e2[i] = e[i] * e[i];
  }
  norm = fabs(lo) > fabs(hi) ? fabs(lo) : fabs(hi);
  pivmin = DBL_MIN * (norm > 1.0 ? norm : 1.0);
  lo -= 2.0 * DBL_EPSILON * norm + pivmin;
  hi += 2.0 * DBL_EPSILON * norm + pivmin;
  for (it = 0; it < 200; ++it) {
    double big = fabs(lo) > fabs(hi) ? fabs(lo) : fabs(hi);
    mid = 0.5 * (lo + hi);
    if (hi - lo <= 2.0 * DBL_EPSILON * big + pivmin || mid == lo || mid == hi) break;
    if (hi - lo <= CN_NEWTON_WIDTH * norm) {
      double x = lo, step;
      int nt;
      for (nt = 0; nt < CN_NEWTON_MAX; ++nt) {
        /* pivots q_i of T - x I and their derivatives: p'/p = sum q_i'/q_i */
        double q = d[0] - x, dq = -1.0, s;
        if (!(q > 0.0)) break;
        s = dq / q;
        for (i = 1; i < n; ++i) {
          double r = e2[i - 1] / q;
          dq = -1.0 + r * dq / q;
          q = d[i] - x - r;
          if (!(q > 0.0)) break;
          s += dq / q;
        }
        if (i < n || !(s < 0.0)) break;
        step = -1.0 / s;
        if (!(x + step < hi)) break;
        x += step;
        if (step <= 2.0 * DBL_EPSILON * fabs(x) + pivmin) return x;
      }
      if (x > lo && cn_sturm(d, e2, x, pivmin, n) == 0) lo = x;
      mid = 0.5 * (lo + hi);
      if (hi - lo <= 2.0 * DBL_EPSILON * big + pivmin || mid == lo || mid == hi) break;
    }
    if (cn_sturm(d, e2, mid, pivmin, n) >= 1) hi = mid; else lo = mid;
  }
  return 0.5 * (lo + hi);
}

/* Smallest eigenvalue of the symmetric a (CN_NQ x CN_NQ, full storage, destroyed): Householder
   tridiagonalisation (the symmetric product and the rank-2 update as row operations), then
   cn_smallest_tridiagonal. */
static double cn_smallest_eig(double *a) {
  double d[CN_NQ], e[CN_NQ], e2[CN_NQ], v[CN_NQ], p[CN_NQ];
  int i, k;
  for (k = 0; k < CN_NQ - 2; ++k) {
    double xn = 0.0, alpha, vn, beta, vp;
    const int o = k + 1;
    for (i = o; i < CN_NQ; ++i) { v[i] = a[k * CN_NQ + i]; xn += v[i] * v[i]; }
    if (xn == 0.0) { e[k] = 0.0; continue; }
    alpha = v[o] > 0.0 ? -sqrt(xn) : sqrt(xn);
    v[o] -= alpha;
    vn = 0.0;
    for (i = o; i < CN_NQ; ++i) vn += v[i] * v[i];
    e[k] = alpha;
    if (vn == 0.0) continue;
    beta = 2.0 / vn;
    for (i = o; i < CN_NQ; ++i) p[i] = 0.0;
    for (i = o; i < CN_NQ; ++i) cl_axpy(p, a + i * CN_NQ, -beta * v[i], o, CN_NQ);  /* p = beta A22 v (A22 symmetric) */
    vp = 0.0;
    for (i = o; i < CN_NQ; ++i) vp += v[i] * p[i];
    cl_axpy(p, v, 0.5 * beta * vp, o, CN_NQ);
    for (i = o; i < CN_NQ; ++i) {  /* A22 -= v p^T + p v^T */
      cl_axpy(a + i * CN_NQ, p, v[i], o, CN_NQ);
      cl_axpy(a + i * CN_NQ, v, p[i], o, CN_NQ);
    }
  }
  e[CN_NQ - 2] = a[(CN_NQ - 2) * CN_NQ + CN_NQ - 1];
  for (i = 0; i < CN_NQ; ++i) d[i] = a[i * CN_NQ + i];
  return cn_smallest_tridiagonal(d, e, e2, CN_NQ);
}

#define CN_NT (CN_NX - CN_NQ - 13)
#define CN_NQ2 (CN_NQ * CN_NQ)

/* Newton on rows [i0, i1): x rows [q, tensions, load] (updated in place: q); T (theta = T q) and
   T^-T as sparse compressed columns (t_*, u_*), the residual scale, s (the joint stiffness's
   inverse square roots, for the relative stiffness). Each step solves J_theta dtheta = -r_theta
   and takes dq = T^-1 dtheta; convergence is judged on r_q = T^T r_theta. zero_start: every row
   starts at q = 0 under the same load; there the residual and its Jacobian are affine in the
   tensions (r = r_0 + G F, J = J_0 + sum_i F_i H_i), so the first evaluation of each row is
   assembled from n + 1 evaluations per call instead of evaluated. Outputs per row: the residual
   norm, the Jacobian J_theta (row-major) at the returned point, the relative stiffness and the
   number of evaluations. Returns 1 if a pivot was zero. */
CASADI_SYMBOL_EXPORT int %(name)s_newton(double *x, const double *p, const int *t_ptr, const int *t_idx, const double *t_val,
    const int *u_ptr, const int *u_idx, const double *u_val, const double *scale, const double *s, long i0, long i1,
    int max_iter, double tol, int zero_start, double *res_norm, double *jac, double *rel, int *evals) {
  const casadi_real* arg[%(n_arg)d];
  casadi_real* res[%(n_res)d];
  casadi_int iw[%(n_iw)d + 1];
  casadi_real w[%(n_w)d + 1];
  double r[CN_NQ], rq[CN_NQ], dq[CN_NQ], jcm[CN_NQ2], a[CN_NQ2];
  double *start = 0;  /* r_0 (nq), G (n columns of nq), J_0 (nq^2), H_i (n of nq^2) */
  long row;
  int i, j, n_eval;
  for (j = 0; j < %(n_arg)d; ++j) arg[j] = 0;
  for (j = 0; j < %(n_res)d; ++j) res[j] = 0;
  if (zero_start && i1 - i0 > CN_NT + 1)
    start = (double *)malloc(sizeof(double) * ((long)CN_NQ * (CN_NT + 1) + (long)CN_NQ2 * (CN_NT + 1)));
  if (start) {
    double xz[CN_NX], *r0 = start, *gf = start + CN_NQ, *j0 = gf + CN_NQ * CN_NT, *hf = j0 + CN_NQ2;
    int t;
    memcpy(xz, x + (long)CN_NX * i0, sizeof xz);
    for (j = 0; j < CN_NQ + CN_NT; ++j) xz[j] = 0.0;
    arg[0] = xz; arg[1] = p; res[0] = r0; res[1] = j0;
    if (%(name)s(arg, res, iw, w, 0)) { free(start); return 2; }
    for (t = 0; t < CN_NT; ++t) {
      xz[CN_NQ + t] = 1.0;
      res[0] = gf + CN_NQ * t; res[1] = hf + (long)CN_NQ2 * t;
      if (%(name)s(arg, res, iw, w, 0)) { free(start); return 2; }
      xz[CN_NQ + t] = 0.0;
      cl_axpy(gf + CN_NQ * t, r0, 1.0, 0, CN_NQ);
      cl_axpy(hf + (long)CN_NQ2 * t, j0, 1.0, 0, CN_NQ2);
    }
  }
  for (row = i0; row < i1; ++row) {
    double *xr = x + (long)CN_NX * row;
    double norm = 0.0;
    n_eval = 0;
    for (;;) {
      ++n_eval;
      if (start && n_eval == 1) {
        int t;
        memcpy(r, start, sizeof r);
        memcpy(jcm, start + CN_NQ * (CN_NT + 1), sizeof jcm);
        for (t = 0; t < CN_NT; ++t) {
          cl_axpy(r, start + CN_NQ * (t + 1), -xr[CN_NQ + t], 0, CN_NQ);
          cl_axpy(jcm, start + CN_NQ * (CN_NT + 1) + (long)CN_NQ2 * (t + 1), -xr[CN_NQ + t], 0, CN_NQ2);
        }
      } else {
        arg[0] = xr; arg[1] = p; res[0] = r; res[1] = jcm;
        if (%(name)s(arg, res, iw, w, 0)) { free(start); return 2; }
      }
      cl_vecmat(t_ptr, t_idx, t_val, r, rq, CN_NQ);
      norm = 0.0;
      for (j = 0; j < CN_NQ; ++j) {
        double v = fabs(rq[j]) / scale[j];
        if (isnan(v)) { norm = v; } else if (!(isnan(norm)) && v > norm) norm = v;
      }
      if (n_eval > max_iter || !(norm > tol)) break;
      for (i = 0; i < CN_NQ; ++i) r[i] = -r[i];
      if (cl_lu_solve(jcm, r, CN_NQ)) { free(start); return 1; }  /* jcm is J_theta column-major */
      cl_vecmat(u_ptr, u_idx, u_val, r, dq, CN_NQ);
      for (j = 0; j < CN_NQ; ++j) xr[j] += dq[j];
    }
    res_norm[row] = norm;
    evals[row] = n_eval;
    for (i = 0; i < CN_NQ; ++i)
      for (j = 0; j < CN_NQ; ++j) {
        jac[(long)CN_NQ * CN_NQ * row + i * CN_NQ + j] = jcm[j * CN_NQ + i];
        a[i * CN_NQ + j] = 0.5 * (jcm[j * CN_NQ + i] + jcm[i * CN_NQ + j]) * s[i] * s[j];
      }
    rel[row] = cn_smallest_eig(a);
  }
  free(start);
  return 0;
}
"""


#: Optimisation level of the chain's functions that call its one-joint function (the joint-space
#: statics, :func:`chain_functions`): -O2 compiles their generated code in about two thirds of
#: -O3's time and runs it about as fast.
CHAIN_OPT_LEVEL = 2
_JOINT_OPT_LEVEL = CHAIN_OPT_LEVEL
#: Most joints of a chain whose statics ``Evaluator.AUTO`` compiles (the generated sweeps grow as
#: the square of the joints; longer chains run in the virtual machine unless ``COMPILED`` is asked).
AUTO_COMPILE_MAX_JOINTS = 16
#: Rows per thread below which the chain's Newton loop runs on the calling thread only.
_MIN_ROWS_PER_THREAD = 32


@dataclass(frozen=True, eq=False)
class ChainNewton:
    """The compiled Newton loop of a chain model's forward statics (:func:`compiled_joint_statics`)."""

    model: BackboneModel
    library: Any
    fn: Any

    def __call__(self, x: np.ndarray, params: np.ndarray, scale: np.ndarray, stiffness_isqrt: np.ndarray, max_iter: int,
                 tol: float, zero_start: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """Run Newton on every row of ``x`` (k, nq + n + 13), updating its coordinates in place.
        ``zero_start``: every row starts at q = 0 under the same load (the first evaluations are
        then assembled from their affine dependence on the tensions).

        Returns the residual norms (k,), ``J_theta`` at the returned points (k, nq, nq), the
        relative stiffness (k,) and the evaluations per row (k,).

        Raises
        ------
        numpy.linalg.LinAlgError
            A Jacobian was singular (as ``numpy.linalg.solve`` would raise).
        """
        nq = self.model.nq
        k = x.shape[0]
        res, jac, rel = np.empty(k), np.empty((k, nq, nq)), np.empty(k)
        evals = np.zeros(k, dtype=np.intc)
        t_cols, u_cols = joint_map_columns(self.model)
        consts = [np.ascontiguousarray(params, dtype=np.float64), *t_cols, *u_cols,
                  *(np.ascontiguousarray(a, dtype=np.float64) for a in (scale, stiffness_isqrt))]  # fmt: skip
        ptr = ctypes.c_void_p
        status = []

        def call(i0: int, i1: int) -> None:
            status.append(self.fn(ptr(x.ctypes.data), *(ptr(a.ctypes.data) for a in consts), ctypes.c_long(i0), ctypes.c_long(i1),
                                  ctypes.c_int(max_iter), ctypes.c_double(tol), ctypes.c_int(int(zero_start)),
                                  ptr(res.ctypes.data), ptr(jac.ctypes.data),
                                  ptr(rel.ctypes.data), ptr(evals.ctypes.data)))  # fmt: skip

        threads = min(thread_count(), max(1, k // _MIN_ROWS_PER_THREAD))
        if threads <= 1:
            call(0, k)
        else:
            edges = np.linspace(0, k, threads + 1).astype(int)
            with ThreadPoolExecutor(max_workers=threads) as pool:
                list(pool.map(lambda j: call(int(edges[j]), int(edges[j + 1])), range(threads)))
        if any(st == 1 for st in status):
            raise np.linalg.LinAlgError("Singular matrix")
        if any(st for st in status):
            raise RuntimeError(f"compiled chain statics of {self.model.spec} failed")
        return res, jac, rel, evals


#: Per chain model: the compiled Newton loop or the reason it cannot be built.
_JOINT_MEMO: dict[BackboneModel, Any] = register_memo({})


def compiled_joint_statics(model: BackboneModel) -> ChainNewton:
    """The compiled Newton loop of a chain model's forward statics (built on first use, cached on disk).

    :func:`joint_statics_function` and the C driver :data:`_CHAIN_NEWTON_C` in one library.

    Raises
    ------
    CompileError
        The library cannot be built (remembered for the process).
    """
    known = _JOINT_MEMO.get(model)
    if known is None:
        try:
            fn = joint_statics_function(model)
            name = fn.name()
            driver = _CHAIN_NEWTON_C % {"dense_linalg": DENSE_LINALG_C, "nq": model.nq, "nx": model.nq + model.n_tendons + LOAD_SIZE, "name": name, "n_arg": fn.sz_arg(),
                                        "n_res": fn.sz_res(), "n_iw": fn.sz_iw(), "n_w": fn.sz_w()}  # fmt: skip
            lib = compile_functions([fn], driver, name, opt_level=_JOINT_OPT_LEVEL)
            newton = lib.symbol(f"{name}_newton")
            newton.restype = ctypes.c_int
            known = ChainNewton(model, lib, newton)
        except CompileError as exc:
            known = exc
        _JOINT_MEMO[model] = known
    if isinstance(known, CompileError):
        raise CompileError(known.reason, known.command)
    return known


@functools.lru_cache(maxsize=32)
def _joint_maps(model: BackboneModel) -> tuple[np.ndarray, np.ndarray]:
    """``T`` (``theta = T q``) and ``T^-T`` of a chain model (row-vector forms: ``r_q = r_theta @ T``,
    ``dq = dtheta @ T^-T``)."""
    t = model.joint_matrix()
    return t, np.linalg.inv(t).T


def sparse_columns(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compressed columns ``(ptr (ncol + 1,) int32, idx int32, val float64)`` of a dense matrix's
    nonzeros, rows ascending within each column: the form the C drivers multiply by."""
    m = np.asarray(m, dtype=float)
    ptr, idx, val = [0], [], []
    for j in range(m.shape[1]):
        rows = np.flatnonzero(m[:, j])
        idx.extend(rows.tolist())
        val.extend(m[rows, j].tolist())
        ptr.append(len(idx))
    return np.array(ptr, dtype=np.intc), np.array(idx, dtype=np.intc), np.array(val, dtype=np.float64)


@functools.lru_cache(maxsize=32)
def joint_map_columns(model: BackboneModel) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """``T`` and ``T^-T`` of :func:`_joint_maps` as :func:`sparse_columns` (``r_q = r_theta T``,
    ``dq = dtheta T^-T`` as row vectors)."""
    t, u = _joint_maps(model)
    return sparse_columns(t), sparse_columns(u)


@functools.lru_cache(maxsize=32)
def _joint_elastic_hessian_function(model: BackboneModel) -> ca.Function:
    th = ca.SX.sym("theta", 4 * model.vertebra_count)
    p = ca.SX.sym("p", model.n_params)
    u = model.joint_elastic_energy([tuple(th[4 * k + c] for c in range(4)) for k in range(model.vertebra_count)],
                                   [p[i] for i in range(model.n_params)], CASADI)  # fmt: skip
    return ca.Function("joint_elastic_hessian", [th, p], [ca.hessian(u, th)[0]])


def _joint_relative_stiffness(model: BackboneModel, params: np.ndarray, jac_theta: np.ndarray) -> np.ndarray:
    """:func:`relative_stiffness` from ``J_theta``: the generalised eigenvalues of ``(sym J_q, K_0)``
    are those of ``(sym J_theta, K_theta)`` (a congruence by ``T``), ``K_theta`` the bare chain's
    joint stiffness, diagonal for the chain (then the scaling is elementwise)."""
    k0 = np.asarray(_joint_elastic_hessian_function(model)(np.zeros(4 * model.vertebra_count), params))
    sym = 0.5 * (jac_theta + np.swapaxes(jac_theta, -1, -2))
    d = np.diag(k0)
    if np.count_nonzero(k0 - np.diag(d)) == 0 and np.all(d > 0.0):
        s = 1.0 / np.sqrt(d)
        return np.linalg.eigvalsh(sym * s[:, None] * s[None, :])[..., 0]
    l_inv = np.linalg.inv(np.linalg.cholesky(k0))
    return np.linalg.eigvalsh(l_inv @ sym @ l_inv.T)[..., 0]


def _use_joint_statics(model: BackboneModel, evaluator: Evaluator) -> bool:
    """Whether forward statics run in the chain's joint values, compiled: ``COMPILED`` for a chain
    model, or ``AUTO`` when its library can be built (else the virtual machine)."""
    if not _has_chain_structure(model) or evaluator is Evaluator.NUMPY:
        return False
    if evaluator is Evaluator.COMPILED:
        compiled_joint_statics(model)  # raises without a compiler
        return True
    if model.vertebra_count > AUTO_COMPILE_MAX_JOINTS:
        return False
    try:
        compiled_joint_statics(model)
    except CompileError as exc:
        level = logging.WARNING if find_compiler() is not None else logging.INFO
        _LOG.log(level, "compiled chain statics unavailable, CasADi's virtual machine is used: %s", exc.reason)
        return False
    return True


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
    evaluator: Evaluator = Evaluator.AUTO,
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
        How the residual and its Jacobian are evaluated: ``NUMPY`` in CasADi's virtual machine
        (nothing to compile); ``COMPILED`` as C code of the same expressions, compiled once and
        cached on disk (:mod:`cauto_opt.model.compile_cache`; raises
        :class:`~cauto_opt.errors.CompileError` without a working compiler); ``AUTO`` (default):
        a chain model (the vertebra chain) of at most :data:`AUTO_COMPILE_MAX_JOINTS` joints
        compiled when a C compiler works, in its joint values (:func:`joint_statics_function` and
        a C Newton loop, a library that compiles in seconds), else the virtual machine; every other
        model in the virtual machine (nothing compiles).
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
    joint_space = _use_joint_statics(model, evaluator)
    if not joint_space:
        evaluate = _statics_evaluator(model, Evaluator.NUMPY if evaluator is Evaluator.AUTO else evaluator)
    params = bm.params
    lv = load.vector()
    scale = bm.stiffness_scale
    if initial is None:
        q = np.zeros((m, nq))
    else:
        q = np.array(np.broadcast_to(np.asarray(initial, dtype=float), lead + (nq,)), dtype=float).reshape(m, nq)
        if not np.all(np.isfinite(q)):
            raise InputError("initial", q.tolist(), f"finite coordinates, shape (..., {nq})")
    if joint_space:  # Newton in the joint values theta = T q, in C: the same iterates (T is invertible)
        return _joint_forward_statics(bm, q, f, lv, scale, lead, zero_start=initial is None)
    res_norm = np.full(m, np.inf)
    jac = np.empty((m, nq, nq))
    active = np.arange(m)
    evaluations = 0
    while active.size:  # at most _NEWTON_MAX_ITER steps, each point evaluated after its last one
        evaluations += 1
        r, j = evaluate(q[active], params, f[active], lv)
        # r_q = T^T r_theta in joint space: the residual in the coordinates decides convergence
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


def _joint_forward_statics(bm: BoundModel, q: np.ndarray, f: np.ndarray, lv: np.ndarray, scale: np.ndarray, lead: tuple[int, ...],
                           zero_start: bool = False) -> StaticsResult:  # fmt: skip
    """:func:`forward_statics` of a chain model by its compiled Newton loop (:class:`ChainNewton`)."""
    model, params = bm.model, bm.params
    nq, n, m = model.nq, model.n_tendons, q.shape[0]
    newton = compiled_joint_statics(model)
    k0 = np.asarray(_joint_elastic_hessian_function(model)(np.zeros(nq), params))
    d = np.diag(k0).copy()
    diagonal = np.count_nonzero(k0 - np.diag(d)) == 0 and bool(np.all(d > 0.0))
    x = np.ascontiguousarray(np.concatenate([q, f, np.broadcast_to(lv, (m, LOAD_SIZE))], axis=1))
    res_norm, jac, rel, evals = newton(x, params, scale, 1.0 / np.sqrt(d) if diagonal else np.ones(nq), _NEWTON_MAX_ITER, _NEWTON_TOL,
                                       zero_start)  # fmt: skip
    if not diagonal:
        rel = _joint_relative_stiffness(model, params, jac)
    q = x[:, :nq].reshape(lead + (nq,))
    fk = compiled_model_fk(model)  # compiled already where the statics are
    if fk is not None:
        flat = np.ascontiguousarray(q.reshape(-1, nq))
        transform, lengths = np.empty((m, 4, 4)), np.empty((m, n))
        fk(flat, params, transform, lengths)
    else:
        t_flat, l_flat = model_functions(model).fk_flat(q.reshape(-1, nq).T, params)
        transform, lengths = np.asarray(t_flat).T, np.asarray(l_flat).T
    b = model.bending_coordinates_from_coordinates(q)
    return StaticsResult(
        configuration=configuration_from_bending_coordinates(b),
        bending_coordinates=b,
        coordinates=q,
        transform=transform.reshape(lead + (4, 4)),
        tendon_lengths=lengths.reshape(lead + (n,)),
        residual_norm=res_norm.reshape(lead),
        converged=(res_norm <= 1e3 * _NEWTON_TOL).reshape(lead),
        iterations=int(min(int(evals.max()) if m else 0, _NEWTON_MAX_ITER)),
        relative_stiffness=rel.reshape(lead),
        joint_profile=model.joint_profile(q),
        model=model.spec,
    )
