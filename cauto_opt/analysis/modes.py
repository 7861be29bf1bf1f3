"""Linearised modes of the torso from the vertebra-chain model: the frequencies a shaper must cancel.

At a static equilibrium ``q*`` of the vertebra chain (:mod:`cauto_opt.model.vertebrae`, N =
``vertebra_count`` disks, whatever ``backbone_model`` the design selects for its statics) held by
the servos, small motions obey ``M dq'' + C dq' + K dq = 0`` with

* ``M = sum_b m_b J_vb^T J_vb + J_wb^T (R_b I_b R_b^T) J_wb`` over the vertebra disks and the
  carried mass (rigid with disk N at ``carried_com_m``, principal inertia
  ``carried_inertia_kg_m2`` scaled with the payload). The disks' inertia is the twin's assumption
  (uniform disks of radius :data:`DISK_RADIUS_FACTOR` r and thickness :data:`DISK_THICKNESS_M`;
  the design has no vertebra inertia);
* ``K = d^2 V / dq^2 + sum_(taut i) k_h J_li^T J_li``: the Hessian of the model's potential at the
  equilibrium tensions (backbone springs, the tensions' geometric stiffness ``F_i d^2 l_i/dq^2``,
  the weights of the disks and of the carried mass) plus the servo-held elastic tendons
  (``k_h = 1 / held_tendon_compliance_m_per_N``: tendon and spool in series with the servo loop);
  a slack tendon adds nothing;
* ``C = beta (K_backbone + sum_(taut i) k_h J_li^T J_li)``: stiffness-proportional damping with
  ``beta`` chosen, as in the twin, so that the first bending mode of the upright torso with slack
  tendons (backbone and gravity only) has ``structural_damping_ratio``.

The same matrices give the tensions while moving (:func:`tendon_dynamics`): a servo-held tendon pulls
``F = k_h (l(q) - l_c) + beta k_h dl/dt`` (spring and its damper, as in the twin), so commanded
lengths ``l_c(t)`` drive ``M dq'' + C dq' + K dq = k_h J_l^T dl_c``. Its quasi-static response
``dq_s = K^-1 k_h J_l^T dl_c`` is what the inverse statics already accounts for; the rest, ``e = dq -
dq_s``, is what the motion adds: ``dF = k_h J_l e + beta k_h J_l dq'``.

The modes are the eigenvalues of the first-order system: natural frequency ``|lambda| / 2 pi``,
damping ratio ``-Re(lambda) / |lambda|``. A mode is *bending* or *torsion* by the share of its strain
energy in the joints' bending or twist springs. This module is independent of the twin (it is in the
analysis layer); ``tests/test_modes.py`` checks it against ``twin modes``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import scipy.linalg

from cauto_opt.errors import InputError
from cauto_opt.model.arc import pose_components
from cauto_opt.model.backbone import symbolic_kinematics
from cauto_opt.model.backend import CASADI
from cauto_opt.model.bound import BoundModel, bind_model, design_of
from cauto_opt.model.design import STANDARD_GRAVITY_M_S2, Design, design_with_scaled_stiffness
from cauto_opt.model.servo import held_tendon_compliance_m_per_N, tendon_lengths_from_servo_angles
from cauto_opt.model.statics import LOAD_SIZE, Load
from cauto_opt.model.vertebrae import Vertebrae

__all__ = [
    "DISK_RADIUS_FACTOR",
    "DISK_THICKNESS_M",
    "ModelMode",
    "ModelModes",
    "TendonDynamics",
    "chain_design",
    "damping_beta",
    "first_bending_mode",
    "modes_at_pose",
    "modes_at_servo_angles",
    "tendon_dynamics",
]

#: Inertial disk radius as a multiple of the tendon radius (assumption shared with the twin's MJCF).
DISK_RADIUS_FACTOR = 1.25
#: Vertebra disk thickness [m] (assumption shared with the twin's MJCF; inertia only).
DISK_THICKNESS_M = 0.004
_SLACK_GAP_M = 1e-9


@dataclass(frozen=True)
class ModelMode:
    """One under-damped mode of the linearised chain.

    Attributes
    ----------
    frequency_Hz : float
        Undamped natural frequency ``|lambda| / 2 pi``.
    damped_frequency_Hz : float
        ``Im(lambda) / 2 pi``.
    damping_ratio : float
    kind : str
        ``bending about x``, ``bending about y``, ``torsion`` or ``axial``.
    energy_share : dict
        Share of the strain energy in the bending, torsion and axial joint springs.
    """

    frequency_Hz: float
    damped_frequency_Hz: float
    damping_ratio: float
    kind: str
    energy_share: dict[str, float]

    @property
    def period_s(self) -> float:
        """Damped period ``1 / damped_frequency_Hz`` [s]."""
        return 1.0 / self.damped_frequency_Hz


@dataclass(frozen=True, eq=False)
class ModelModes:
    """Modes at one equilibrium (ascending natural frequency).

    Attributes
    ----------
    modes : list of ModelMode
    overdamped : int
        Number of real eigenvalues (over-damped high joint modes).
    coordinates : ndarray, shape (nq,)
        Equilibrium of the chain.
    tensions_N : ndarray, shape (n,)
    taut : ndarray of bool, shape (n,)
    servo_angles_rad : ndarray, shape (n,)
    mass, stiffness, damping : ndarray, shape (nq, nq)
    """

    modes: list[ModelMode]
    overdamped: int
    coordinates: np.ndarray
    tensions_N: np.ndarray
    taut: np.ndarray
    servo_angles_rad: np.ndarray
    mass: np.ndarray = field(repr=False)
    stiffness: np.ndarray = field(repr=False)
    damping: np.ndarray = field(repr=False)

    def first(self, kind: str) -> ModelMode:
        """Lowest mode whose kind starts with ``kind`` (``"bending"``, ``"torsion"``)."""
        for m in self.modes:
            if m.kind.startswith(kind):
                return m
        raise LookupError(f"no {kind} mode")

    def summary(self) -> dict[str, Any]:
        """Frequencies and damping ratios of the first bending and torsion modes (JSON-ready)."""
        out: dict[str, Any] = {"taut_tendons": int(np.sum(self.taut)), "tensions_N": self.tensions_N.tolist()}
        for kind in ("bending", "torsion"):
            try:
                m = self.first(kind)
            except LookupError:
                continue
            out[f"first_{kind}"] = {"kind": m.kind, "frequency_Hz": m.frequency_Hz, "damped_frequency_Hz": m.damped_frequency_Hz,
                                    "damping_ratio": m.damping_ratio}  # fmt: skip
        return out


def chain_design(design: Design | BoundModel) -> Design:
    """The design with the vertebra-chain backbone model (same keys otherwise)."""
    design = design_of(design)
    return design if design.backbone_model == "vertebrae" else design.replace(backbone_model="vertebrae")


def _disk_inertia(mass: float, radius: float) -> np.ndarray:
    t = DISK_THICKNESS_M
    ixx = mass * (3 * radius**2 + t**2) / 12.0
    return np.array([ixx, ixx, mass * radius**2 / 2.0])


@functools.lru_cache(maxsize=8)
def _functions(model: Vertebrae) -> ca.Function:
    """``(q, p, tensions, load, mass_diag) -> (M, H, J_l, K_backbone)`` of the chain.

    ``mass_diag`` is ``[m_disk, I_disk (3), m_c, I_c (3)]``; ``H`` is the Hessian of the potential at
    fixed tensions (backbone, tension geometric stiffness, weights).
    """
    nq = model.nq
    q = ca.SX.sym("q", nq)
    p = ca.SX.sym("p", model.n_params)
    f = ca.SX.sym("f", model.n_tendons)
    w = ca.SX.sym("load", LOAD_SIZE)
    md = ca.SX.sym("mass", 8)
    qs = [q[i] for i in range(nq)]
    ps = [p[i] for i in range(model.n_params)]
    e = symbolic_kinematics(model, q, p, jacobians=False)
    par = model.split_parameters(ps, model.n_tendons)
    h = par["ell"] / model.vertebra_count
    # per-disk frames by the chain's recurrence (Vertebrae.kinematics); positions checked against it
    rot = ca.SX.eye(3)
    pos = ca.SX.zeros(3)
    mass_mat = ca.SX.zeros(nq, nq)

    def body_mass(r: Any, x: Any, m: Any, inertia: Any) -> Any:
        jv = ca.jacobian(x, q)
        cols = []
        for k in range(nq):
            dr = ca.jacobian(ca.vec(r), q[k])
            dr = ca.reshape(dr, 3, 3)
            om = dr @ r.T
            cols.append(ca.vertcat(om[2, 1], om[0, 2], om[1, 0]))
        jw = ca.horzcat(*cols)
        i_world = r @ ca.diag(inertia) @ r.T
        return m * (jv.T @ jv) + jw.T @ i_world @ jw

    disk_pos = []
    for vx, vy, s, tau in model.joints(qs):
        pos = pos + rot @ ca.vertcat(0, 0, 0.5 * h)
        jr, _ = pose_components(vx, vy, 0.0 * vx, tau, 0.0, CASADI)
        rot = rot @ ca.vertcat(*[ca.horzcat(*jr[3 * i : 3 * i + 3]) for i in range(3)])
        pos = pos + rot @ ca.vertcat(0, 0, 0.5 * h + s)
        disk_pos.append(pos)
        mass_mat = mass_mat + body_mass(rot, pos, md[0], md[1:4])
    com = pos + rot @ w[1:4]
    mass_mat = mass_mat + body_mass(rot, com, md[4], md[5:8])
    u_el = model.elastic_energy(qs, ps, CASADI)
    grav = w[4:7]
    u_grav = -sum(ca.dot(par["vertebra_mass"] * grav, d) for d in e["disks"]) - ca.dot(w[0] * grav, com)
    potential = u_el + ca.dot(f, e["l"]) + u_grav
    hess = ca.hessian(potential, q)[0]
    k_bb = ca.hessian(u_el, q)[0]
    jl = ca.jacobian(e["l"], q)
    gap = ca.vertcat(*[ca.norm_2(disk_pos[k] - e["disks"][k]) for k in range(len(disk_pos))])
    return ca.Function("chain_modes", [q, p, f, w, md], [mass_mat, hess, jl, k_bb, ca.mmax(gap)])


def _matrices(design: Design | BoundModel, q: np.ndarray, tensions: np.ndarray, load: Load) -> tuple[np.ndarray, ...]:
    bm = bind_model(design)
    design, model = bm.design, bm.model
    assert isinstance(model, Vertebrae)
    m_disk = design.vertebra_mass_kg
    r_disk = DISK_RADIUS_FACTOR * design.tendon_radius_m
    inertia_c = np.asarray(design.carried_inertia_kg_m2, float)
    if design.carried_mass_kg > 0.0 and load.mass_kg != design.carried_mass_kg:
        inertia_c = inertia_c * load.mass_kg / design.carried_mass_kg
    md = np.concatenate([[m_disk], _disk_inertia(m_disk, r_disk), [load.mass_kg], inertia_c])
    out = _functions(model)(q, bm.params, tensions, load.vector(), md)
    m_mat, hess, jl, k_bb, gap = (np.asarray(x) for x in out)
    gap = float(gap.ravel()[0])
    if gap > 1e-12:
        raise RuntimeError(f"disk frames disagree with the chain model by {gap:.3g} m")
    return m_mat, hess, jl, k_bb


def damped_modes(m_mat: np.ndarray, k_mat: np.ndarray, c_mat: np.ndarray) -> tuple[list[tuple[complex, np.ndarray]], int]:
    """Under-damped modes of ``M x'' + C x' + K x = 0`` from the first-order eigenproblem.

    Parameters
    ----------
    m_mat, k_mat, c_mat : ndarray, shape (n, n)
        Mass, stiffness and damping matrices in the same generalised coordinates.

    Returns
    -------
    modes : list of (complex, ndarray of shape (n,))
        Eigenvalue ``lambda`` (imaginary part > 0) and the real mode shape scaled to its largest
        entry, slowest first (by ``|lambda|``, the natural angular frequency).
    overdamped : int
        Number of real eigenvalues (over-damped or rigid motions), not returned as modes.
    """
    n = m_mat.shape[0]
    minv = np.linalg.inv(m_mat)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ k_mat, -minv @ c_mat]])
    lam, vec = np.linalg.eig(a)
    out: list[tuple[complex, np.ndarray]] = []
    over = 0
    for j in np.argsort(np.abs(lam)):
        lj = lam[j]
        if abs(lj.imag) <= 1e-9 * max(abs(lj), 1.0):
            over += 1
            continue
        if lj.imag < 0:
            continue
        x = vec[:n, j]
        out.append((complex(lj), np.real(x / x[np.argmax(np.abs(x))])))
    return out, over


def _modes(m_mat: np.ndarray, k_mat: np.ndarray, c_mat: np.ndarray, design: Design | BoundModel) -> tuple[list[ModelMode], int]:
    bm = bind_model(design)
    design, model = bm.design, bm.model
    n = m_mat.shape[0]
    found, over = damped_modes(m_mat, k_mat, c_mat)
    # joint values are linear in q: joint_profile of the unit vectors gives the map
    basis = model.joint_profile(np.eye(n))  # (nq, N, 4): joint k, component c of unit coordinate j
    nv = model.vertebra_count
    kj = np.array([nv * design.bending_stiffness_Nm_per_rad] * 2 + [nv * design.axial_stiffness_N_per_m, nv * design.torsional_stiffness_Nm_per_rad])
    modes: list[ModelMode] = []
    for lj, x in found:
        joints = np.einsum("jkc,j->kc", basis, x)  # (N, 4): vx, vy, s, tau
        energy = kj * joints**2
        tot = float(np.sum(energy)) or 1.0
        share = {"bending": float(np.sum(energy[:, :2]) / tot), "axial": float(np.sum(energy[:, 2]) / tot),
                 "torsion": float(np.sum(energy[:, 3]) / tot)}  # fmt: skip
        kind = max(share, key=share.get)
        if kind == "bending":
            # joint vector v = (v_x, v_y) is a rotation about (-v_y, v_x): motion along v_y bends about x
            kind = "bending about x" if np.sum(joints[:, 1] ** 2) >= np.sum(joints[:, 0] ** 2) else "bending about y"
        wn = abs(lj)
        modes.append(ModelMode(frequency_Hz=wn / (2 * math.pi), damped_frequency_Hz=abs(lj.imag) / (2 * math.pi),
                               damping_ratio=float(-lj.real / wn), kind=kind, energy_share=share))  # fmt: skip
    return modes, over


@functools.lru_cache(maxsize=16)
def _beta_cached(key: tuple) -> float:
    design = key[0]
    zeta = design.structural_damping_ratio
    if zeta == 0.0:
        return 0.0
    bm = bind_model(chain_design(design))
    d, model = bm.design, bm.model
    load = Load(mass_kg=d.carried_mass_kg, com_m=tuple(d.carried_com_m), gravity_m_s2=(0.0, 0.0, -STANDARD_GRAVITY_M_S2))
    m_mat, hess, _, k_bb = _matrices(bm, np.zeros(model.nq), np.zeros(d.n_tendons), load)
    w2, phi = scipy.linalg.eigh(0.5 * (hess + hess.T), 0.5 * (m_mat + m_mat.T))
    if w2[0] <= 0.0:
        w2, phi = scipy.linalg.eigh(0.5 * (k_bb + k_bb.T), 0.5 * (m_mat + m_mat.T))
    basis = model.joint_profile(np.eye(model.nq))
    for j in range(w2.size):
        joints = np.einsum("jkc,j->kc", basis, phi[:, j])
        if np.sum(joints[:, :2] ** 2) * d.bending_stiffness_Nm_per_rad > 0.5 * (
            np.sum(joints[:, :2] ** 2) * d.bending_stiffness_Nm_per_rad + np.sum(joints[:, 3] ** 2) * d.torsional_stiffness_Nm_per_rad
            + np.sum(joints[:, 2] ** 2) * d.axial_stiffness_N_per_m
        ):
            return float(2.0 * zeta * math.sqrt(w2[j]) / float(phi[:, j] @ k_bb @ phi[:, j]))
    raise RuntimeError("no bending mode of the upright torso")


def damping_beta(design: Design | BoundModel) -> float:
    """Stiffness-proportional damping coefficient beta [s] (see the module docstring)."""
    return _beta_cached((design_of(design),))


def _scaled_chain(design: Design | BoundModel, stiffness_scale: float) -> BoundModel:
    """The vertebra-chain design with every stiffness (backbone, tendons, servo loop) times
    ``stiffness_scale``, bound (the design's own bound model when it is the chain unscaled)."""
    return bind_model(design_with_scaled_stiffness(chain_design(design), stiffness_scale))


def modes_at_servo_angles(
    design: Design | BoundModel, servo_angles_rad: Any, load: Load | None = None, damping_scale: float = 1.0, stiffness_scale: float = 1.0
) -> ModelModes:
    """Modes of the chain held by the servos at ``servo_angles_rad`` under ``load`` (default: the design's).

    ``damping_scale`` and ``stiffness_scale`` multiply the assumed damping and the backbone and
    tendon stiffnesses (sensitivity studies).
    """
    from cauto_opt.analysis.ik import forward_statics_from_servo_angles

    bm = _scaled_chain(design, stiffness_scale)
    d = bm.design
    load = load or Load.from_design(d)
    angles = np.asarray(servo_angles_rad, float).reshape(d.n_tendons)
    st = forward_statics_from_servo_angles(bm, angles, load)
    q = np.asarray(st.coordinates, float).reshape(-1)
    tensions = np.asarray(st.tensions_N, float).reshape(-1)
    if not bool(np.all(st.converged)):
        raise InputError("servo_angles", angles.tolist(), "angles whose servo-held equilibrium converges")
    compliance = held_tendon_compliance_m_per_N(d)
    if compliance == 0.0:
        raise InputError("design", "rigid tendons and servos", "elastic servo-held tendons (finite stiffness) for modes")
    k_h = 1.0 / compliance
    m_mat, hess, jl, k_bb = _matrices(bm, q, tensions, load)
    commanded = tendon_lengths_from_servo_angles(d, angles)
    lengths = np.asarray(st.tendon_lengths_m, float).reshape(-1)
    taut = lengths - commanded > _SLACK_GAP_M
    k_t = k_h * jl[taut].T @ jl[taut]
    k_mat = hess + k_t
    beta = damping_beta(design) * damping_scale
    c_mat = beta * (k_bb + k_t)
    modes, over = _modes(m_mat, k_mat, c_mat, bm)
    return ModelModes(modes=modes, overdamped=over, coordinates=q, tensions_N=tensions, taut=taut, servo_angles_rad=angles, mass=m_mat,
                      stiffness=k_mat, damping=c_mat)  # fmt: skip


def modes_at_pose(
    design: Design | BoundModel, bending_vector: Any = (0.0, 0.0), payload_kg: float | None = None, pretension_N: float | None = None,
    **kwargs: Any,
) -> ModelModes:
    """Modes where the trajectory commands hold the torso: servo angles of the inverse statics of the
    design's model at ``bending_vector`` [rad] under ``payload_kg`` with ``pretension_N`` (defaults as
    :class:`~cauto_opt.analysis.trajectory.commands.StaticsSettings`), held by the vertebra chain."""
    from cauto_opt.analysis.trajectory.commands import StaticsSettings, exact_commands

    statics = StaticsSettings(payload_kg=payload_kg, pretension_N=pretension_N)
    load = statics.resolved(design)[0]
    ex = exact_commands(design, statics, np.asarray(bending_vector, float).reshape(1, 2))
    if not bool(ex.ok[0]):
        raise InputError("bending_vector", np.asarray(bending_vector).tolist(), "a pose the inverse statics can hold")
    return modes_at_servo_angles(design, ex.servo_angles_rad[0], load, **kwargs)


def first_bending_mode(design: Design | BoundModel, bending_vector: Any = (0.0, 0.0), payload_kg: float | None = None,
                       pretension_N: float | None = None) -> ModelMode:  # fmt: skip
    """The lowest bending mode at a pose (see :func:`modes_at_pose`)."""
    return modes_at_pose(design, bending_vector, payload_kg, pretension_N).first("bending")


@dataclass(frozen=True, eq=False)
class TendonDynamics:
    """Linearised response of the tendon tensions to the servo commands at one equilibrium.

    Attributes
    ----------
    modes : ModelModes
        The equilibrium, its matrices ``M, K, C`` (``nq x nq``) and modes.
    length_jacobian : ndarray, shape (n, nq)
        ``d l / d q`` of the tendons at the equilibrium [m per coordinate unit].
    held_stiffness_N_per_m : float
        ``k_h``: tendon and spool in series with the servo loop.
    beta_s : float
        Stiffness-proportional damping coefficient [s].
    commanded_lengths_m : ndarray, shape (n,)
        ``l_c`` of the equilibrium's servo angles [m].
    design : Design
        The vertebra-chain design of the model.
    """

    modes: ModelModes
    length_jacobian: np.ndarray
    held_stiffness_N_per_m: float
    beta_s: float
    commanded_lengths_m: np.ndarray
    design: Design

    def static_tensions(self, servo_angles_rad: Any) -> np.ndarray:
        """Quasi-static tensions of the linear model under commands [N], shape (K, n) -> (K, n):
        ``F* + k_h (J_l dq_s - dl_c)`` (exact at the equilibrium, first order around it)."""
        ang = np.asarray(servo_angles_rad, float)
        kh, j = self.held_stiffness_N_per_m, self.length_jacobian
        dl = tendon_lengths_from_servo_angles(self.design, ang) - self.commanded_lengths_m
        static_map = np.linalg.solve(self.modes.stiffness, kh * j.T)
        return self.modes.tensions_N + kh * (dl @ static_map.T @ j.T - dl)

    def dynamic_tensions(self, servo_angles_rad: Any, dt_s: float, substeps: int = 1, slew: bool = False) -> np.ndarray:
        """What the motion adds to the quasi-static tensions, for commands sampled every ``dt_s``.

        The chain starts at rest at the first command. Without ``slew`` the commands are taken as
        linear between samples; with it each command is held until the next and the servo moves
        toward it at most at ``servo_max_velocity_rad_s`` (a position servo under a command stream:
        fast ramps then holds, which adds a ripple at the command rate). ``substeps`` > 1 resolves
        each period into that many steps.

        Parameters
        ----------
        servo_angles_rad : array_like, shape (K, n)
            Commanded servo angles at ``k dt_s`` [rad].
        dt_s : float
            Sample period [s] (> 0).
        substeps : int
            Steps per period (>= 1).
        slew : bool

        Returns
        -------
        ndarray, shape ((K - 1) substeps + 1, n)
            ``dF`` of each tendon at ``j dt_s / substeps`` [N] (see the module docstring).
        """
        ang = np.asarray(servo_angles_rad, float)
        if ang.ndim != 2 or ang.shape[1] != self.design.n_tendons or not np.all(np.isfinite(ang)):
            raise InputError("servo_angles", f"array of shape {ang.shape}", f"finite angles of shape (K, {self.design.n_tendons}) [rad]")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise InputError("dt_s", dt_s, "a sample period > 0 s")
        if int(substeps) != substeps or substeps < 1:
            raise InputError("substeps", substeps, "an integer >= 1")
        s_n = int(substeps)
        h = dt_s / s_n
        lc = tendon_lengths_from_servo_angles(self.design, ang)
        if slew:
            step = self.design.servo_max_velocity_rad_s * self.design.spool_radius_m * h
            cmd = np.repeat(lc[:-1], s_n, axis=0)  # command in force over each sub-step
            u = np.empty((cmd.shape[0] + 1, lc.shape[1]))
            u[0] = lc[0]
            for j in range(cmd.shape[0]):
                u[j + 1] = u[j] + np.clip(cmd[j] - u[j], -step, step)
        else:
            frac = np.arange(s_n) / s_n
            u = np.concatenate([(lc[:-1, None, :] + frac[None, :, None] * np.diff(lc, axis=0)[:, None, :]).reshape(-1, lc.shape[1]),
                                lc[-1:]])  # fmt: skip
        dl = u - self.commanded_lengths_m
        mm = self.modes
        m_mat, k_mat, c_mat = mm.mass, mm.stiffness, mm.damping
        nq = k_mat.shape[0]
        j = self.length_jacobian
        kh = self.held_stiffness_N_per_m
        nb = dl.shape[1]
        minv = np.linalg.inv(m_mat)
        a = np.block([[np.zeros((nq, nq)), np.eye(nq)], [-minv @ k_mat, -minv @ c_mat]])
        b = np.vstack([np.zeros((nq, nb)), minv @ (kh * j.T)])
        # exact discretisation for an input linear over each step (first-order hold)
        big = np.zeros((2 * nq + 2 * nb, 2 * nq + 2 * nb))
        big[: 2 * nq, : 2 * nq] = a * h
        big[: 2 * nq, 2 * nq : 2 * nq + nb] = b * h
        big[2 * nq : 2 * nq + nb, 2 * nq + nb :] = np.eye(nb)
        e = scipy.linalg.expm(big)
        phi, g0, g1 = e[: 2 * nq, : 2 * nq], e[: 2 * nq, 2 * nq : 2 * nq + nb], e[: 2 * nq, 2 * nq + nb :]
        static_map = np.linalg.solve(k_mat, kh * j.T)  # (nq, n): quasi-static coordinates per length
        state = np.concatenate([static_map @ dl[0], np.zeros(nq)])  # at rest at the first command
        states = np.empty((dl.shape[0], 2 * nq))
        du = np.diff(dl, axis=0)
        for k in range(dl.shape[0]):
            states[k] = state
            if k + 1 < dl.shape[0]:
                state = phi @ state + g0 @ dl[k] + g1 @ du[k]
        # quasi-static part of the held commands' own samples (the statics gives the tensions there)
        lc_samples = np.repeat(lc, s_n, axis=0)[: dl.shape[0]] if slew else u
        q_static = (lc_samples - self.commanded_lengths_m) @ static_map.T
        spring = kh * (states[:, :nq] - q_static) @ j.T
        # what the servo's lag adds to the stretch: setpoint u behind the command
        lag = -kh * (dl - (lc_samples - self.commanded_lengths_m)) if slew else 0.0
        return spring + lag + self.beta_s * kh * states[:, nq:] @ j.T


def tendon_dynamics(
    design: Design | BoundModel, servo_angles_rad: Any, load: Load | None = None, stiffness_scale: float = 1.0, damping_scale: float = 1.0
) -> TendonDynamics:
    """:class:`TendonDynamics` of the chain held by the servos at ``servo_angles_rad`` under ``load``
    (``stiffness_scale`` and ``damping_scale`` as in :func:`modes_at_servo_angles`: a torso stiffer or
    more damped than assumed, under the same commands).

    Raises
    ------
    InputError
        A tendon is slack at that equilibrium (the linear model needs every tendon taut).
    """
    bm = _scaled_chain(design, stiffness_scale)
    d = bm.design
    load = load or Load.from_design(d)
    mm = modes_at_servo_angles(design, servo_angles_rad, load, damping_scale=damping_scale, stiffness_scale=stiffness_scale)
    if not bool(np.all(mm.taut)):
        raise InputError("servo_angles", np.asarray(servo_angles_rad).tolist(), "servo angles that hold every tendon taut")
    _, _, jl, _ = _matrices(bm, mm.coordinates, mm.tensions_N, load)
    return TendonDynamics(
        modes=mm, length_jacobian=np.asarray(jl, float), held_stiffness_N_per_m=1.0 / held_tendon_compliance_m_per_N(d),
        beta_s=damping_beta(design) * damping_scale, commanded_lengths_m=tendon_lengths_from_servo_angles(d, mm.servo_angles_rad),
        design=d,
    )  # fmt: skip
