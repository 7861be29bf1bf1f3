"""The calibration problem (what is fitted), separate from the method (:mod:`cauto_opt.calibration.method`).

Unknowns: the scaled parameters ``d`` (:mod:`cauto_opt.calibration.parameters`) and, for every
held pose h, the equilibrium of the design's backbone model ``y_h = (q_h, F_h)`` (coordinates and
tendon tensions). Constraints, per hold (written once for any model through
:func:`cauto_opt.model.statics.statics_expressions`):

* static equilibrium of the backbone, the tendon forces, the carried mass (mass ``m`` at height
  ``h`` on z_S) and the disks' weights, each row divided by the prior stiffness scale;
* servo-held elastic tendons: the servo at command ``c_i`` holds length
  ``L_i = ell - s_i (c_i - z_i) rho`` and the tendon (stiffness ``k_s`` in series with the servo
  loop ``k_servo / rho^2``) pulls ``F_i = max(0, l_i(q) - L_i) / (1/k_s + rho^2/k_servo)``, written
  as a smoothed Fischer-Burmeister equation (slack tendons allowed).

Residuals, per hold: the rotation from the predicted IMU orientation ``R_S(q_h) R_mount`` to the
measured one as a rotation vector in IMU axes (small-angle ``vee(skew(R_pred^T R_meas))``) [rad],
and the tension errors ``F_h - F_meas`` [N] when the log has load cells; each divided by the
standard error of the hold's mean (stated sample noise / sqrt(samples)).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cauto_opt.calibration.holds import Hold
from cauto_opt.calibration.parameters import ParameterSet, parameter_set
from cauto_opt.errors import InputError
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.design import STANDARD_GRAVITY_M_S2, Design
from cauto_opt.model.servo import held_tendon_compliance_m_per_N
from cauto_opt.model.statics import statics_expressions

__all__ = ["CalibrationProblem", "NoiseModel", "rotation_zyx_casadi"]

#: Tension scale of the complementarity equations [N].
F_REF_N = 1.0
#: Smoothing of the Fischer-Burmeister root (in units of F_REF_N): changes a tension by < 1e-4 N.
FB_EPS = 1e-4


@dataclass(frozen=True)
class NoiseModel:
    """Stated noise of one log sample: IMU angles [deg] RMS per axis, tensions [N] RMS; and the sensors'
    systematic errors, the same on every sample and so not averaged away by more holds (0: none stated):
    ``acc_scale_sd`` the accelerometer's sensitivity error per axis x, y, z (a zero-g offset along z
    acts on the tilt as a z sensitivity error of ``offset / g``), ``loadcell_gain_sd`` each load
    cell's sensitivity error, ``loadcell_zero_sd_N`` its residual zero [N]. A recording states them
    (``# sensor_errors:``, :func:`sensor_errors_from_provenance`); the calibration propagates them into
    the standard errors (:func:`cauto_opt.calibration.calibrate.calibrate`)."""

    imu_deg: float = 0.1
    tension_N: float = 0.05
    acc_scale_sd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    loadcell_gain_sd: float = 0.0
    loadcell_zero_sd_N: float = 0.0

    @property
    def has_systematic(self) -> bool:
        return any(v > 0 for v in (*self.acc_scale_sd, self.loadcell_gain_sd, self.loadcell_zero_sd_N))


#: The keys of a recording's ``# sensor_errors:`` line and the NoiseModel fields they set.
SENSOR_ERROR_KEYS = ("acc_x_scale", "acc_y_scale", "acc_z_scale", "loadcell_gain", "loadcell_zero_N")


def sensor_errors_from_provenance(value: str, where: str = "# sensor_errors") -> dict[str, float]:
    """The ``key sd`` pairs of a ``# sensor_errors:`` header line (``acc_x_scale 0.01 ...``; text in
    parentheses ignored) as a dict; :class:`InputError` naming the line for anything else."""
    body = value.split("(", 1)[0].split()
    if len(body) % 2:
        raise InputError(where, value, f"pairs 'key sd' with keys {', '.join(SENSOR_ERROR_KEYS)}")
    out: dict[str, float] = {}
    for k, v in zip(body[::2], body[1::2], strict=True):
        try:
            x = float(v)
        except ValueError:
            x = math.nan
        if k not in SENSOR_ERROR_KEYS or not (math.isfinite(x) and x >= 0):
            raise InputError(where, f"{k} {v}", f"one of {', '.join(SENSOR_ERROR_KEYS)} followed by a standard deviation >= 0")
        out[k] = x
    return out


def rotation_zyx_casadi(roll, pitch, yaw):
    """``Rz(yaw) Ry(pitch) Rx(roll)`` as a CasADi 3x3."""
    cr, sr, cp, sp, cy, sy = ca.cos(roll), ca.sin(roll), ca.cos(pitch), ca.sin(pitch), ca.cos(yaw), ca.sin(yaw)
    rz = ca.vertcat(ca.horzcat(cy, -sy, 0), ca.horzcat(sy, cy, 0), ca.horzcat(0, 0, 1))
    ry = ca.vertcat(ca.horzcat(cp, 0, sp), ca.horzcat(0, 1, 0), ca.horzcat(-sp, 0, cp))
    rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr, cr))
    return rz @ ry @ rx


@functools.lru_cache(maxsize=8)
def _hold_functions(design: Design, pset: ParameterSet) -> tuple[ca.Function, ...]:
    """``G(y, d, cmd, w) -> constraints (ny,)`` (``w`` a known external wrench on the top, (6,)) and
    ``E(y, d, Rm, Fm) -> (e_imu (3,), e_F (n,))``: with their Jacobians (sensitivities) and without (the NLP)."""
    bm = bind_model(design)
    model = bm.model
    n, nq = model.n_tendons, model.nq
    y = ca.SX.sym("y", nq + n)
    d = ca.SX.sym("d", len(pset))
    cmd = ca.SX.sym("cmd", n)
    rm = ca.SX.sym("Rm", 9)
    fm = ca.SX.sym("Fm", n)
    wr = ca.SX.sym("w", 6)
    q, f = y[:nq], y[nq:]
    v = pset.values(d)

    def get(key, default):
        return v.get(key, default)

    kb = get("bending_stiffness_Nm_per_rad", design.bending_stiffness_Nm_per_rad)
    kt = get("torsional_stiffness_Nm_per_rad", design.torsional_stiffness_Nm_per_rad)
    kc = get("axial_stiffness_N_per_m", design.axial_stiffness_N_per_m)
    ks = get("tendon_stiffness_N_per_m", design.tendon_stiffness_N_per_m)
    rho = get("spool_radius_m", design.spool_radius_m)
    mass = get("carried_mass_kg", design.carried_mass_kg)
    h = get("carried_com_m[3]", design.carried_com_m[2])
    z = ca.vertcat(*[get(f"servo_zero_offsets_deg[{i + 1}]", design.servo_zero_offsets_deg[i]) for i in range(n)]) * (math.pi / 180)
    mount = [get(f"imu_mount_{a}_deg", 0.0) * (math.pi / 180) for a in ("roll", "pitch", "yaw")]
    # the model's parameter vector with the fitted stiffnesses symbolic (the rest as the design's)
    fitted = {"bending_stiffness_Nm_per_rad": kb, "axial_stiffness_N_per_m": kc, "torsional_stiffness_Nm_per_rad": kt}
    names = bm.parameter_names
    missing = [k for k in fitted if k in v and k not in names]
    if missing:
        raise InputError("calibration parameters", missing, f"parameters of the {bm.spec} model: {list(names)}")
    params = ca.vertcat(*[fitted.get(name, float(x)) for name, x in zip(names, bm.params, strict=True)])
    load = ca.vertcat(mass, design.carried_com_m[0], design.carried_com_m[1], h, 0.0, 0.0, -STANDARD_GRAVITY_M_S2, wr)
    ex = statics_expressions(model, q, params, f, load)
    scale0 = np.asarray(bm.stiffness_scale, float)
    res = ex["residual"] / ca.DM(scale0)
    s = ca.DM(np.asarray(design.servo_directions, float))
    ell = design.backbone_length_m
    lengths_cmd = ell - s * (cmd - z) * rho
    comp = 0.0
    if math.isfinite(design.tendon_stiffness_N_per_m):
        comp = comp + 1.0 / ks
    if math.isfinite(design.servo_stiffness_Nm_per_rad):
        comp = comp + rho**2 / design.servo_stiffness_Nm_per_rad
    k_ref = 1.0 / max(held_tendon_compliance_m_per_N(design), 1e-9)
    gap = lengths_cmd + comp * f - ex["l"]
    a = f / F_REF_N
    b = k_ref * gap / F_REF_N
    fb = a + b - ca.sqrt(a**2 + b**2 + FB_EPS**2)
    g = ca.vertcat(res, fb)
    r_pred = ex["R"] @ rotation_zyx_casadi(*mount)
    r_meas = ca.reshape(rm, 3, 3).T  # row-major input
    am = r_pred.T @ r_meas
    e_imu = 0.5 * ca.vertcat(am[2, 1] - am[1, 2], am[0, 2] - am[2, 0], am[1, 0] - am[0, 1])
    e_f = f - fm
    gfun = ca.Function("calib_hold_g", [y, d, cmd, wr], [g, ca.jacobian(g, y), ca.jacobian(g, d)], ["y", "d", "cmd", "w"], ["g", "g_y", "g_d"])
    e = ca.vertcat(e_imu, e_f)
    efun = ca.Function("calib_hold_e", [y, d, rm, fm], [e, ca.jacobian(e, y), ca.jacobian(e, d)], ["y", "d", "Rm", "Fm"], ["e", "e_y", "e_d"])
    g_only = ca.Function("calib_hold_g0", [y, d, cmd, wr], [g])
    e_only = ca.Function("calib_hold_e0", [y, d, rm, fm], [e])
    return gfun, efun, g_only, e_only


class CalibrationProblem:
    """Fitting problem over the holds of one or more logs (see the module docstring).

    Parameters
    ----------
    design : Design or BoundModel
        The prior design (or its bound model); its ``backbone_model`` selects the model.
    holds : list of Hold
    noise : NoiseModel
    use_tensions : bool
        Fit the logged tensions (all holds must have them).
    wrenches : array_like, shape (6, H), optional
        Known external wrench on the top at each hold (:class:`~cauto_opt.model.statics.Load`
        ``wrench``) [N, N m]; zero by default (logs record none: the plan's advice uses it to
        evaluate holds under an applied load).
    """

    def __init__(self, design: Design | BoundModel, holds: list[Hold], noise: NoiseModel | None = None, use_tensions: bool | None = None,
                 wrenches: np.ndarray | None = None) -> None:  # fmt: skip
        self.bound = bind_model(design)
        self.design = design = self.bound.design
        self.model = self.bound.model
        self.pset = parameter_set(design)
        self.holds = list(holds)
        self.noise = noise or NoiseModel()
        have = all(h.tensions_N is not None for h in self.holds)
        self.use_tensions = have if use_tensions is None else bool(use_tensions and have)
        self.g_fun, self.e_fun, self.g_expr, self.e_expr = _hold_functions(design, self.pset)
        n = self.model.n_tendons
        self.ny = self.model.nq + n
        self.ne = 3 + (n if self.use_tensions else 0)
        self.commands = np.array([h.commands_rad for h in self.holds]).T  # (n, H)
        self.wrenches = np.zeros((6, len(self.holds)))
        if wrenches is not None:
            w = np.asarray(wrenches, float)
            if w.shape != self.wrenches.shape or not np.all(np.isfinite(w)):
                raise InputError("wrenches", w.tolist(), f"finite wrenches of shape (6, {len(self.holds)}) [N, N m]")
            self.wrenches = w
        from cauto_opt.model.orientation import rotation_from_euler_zyx

        self.r_meas = np.array([rotation_from_euler_zyx(h.imu_rad).reshape(-1) for h in self.holds]).T  # (9, H)
        self.f_meas = np.array([h.tensions_N if h.tensions_N is not None else np.zeros(n) for h in self.holds]).T
        samples = np.array([max(h.samples, 1) for h in self.holds], float)
        sig = [np.full((3, len(self.holds)), math.radians(self.noise.imu_deg)) / np.sqrt(samples)]
        if self.use_tensions:
            sig.append(np.full((n, len(self.holds)), self.noise.tension_N) / np.sqrt(samples))
        self.sigma = np.vstack(sig)  # (ne, H)

    @property
    def n_holds(self) -> int:
        return len(self.holds)

    def residual_kinds(self) -> np.ndarray:
        """Per residual row of a hold: ``"imu"`` or ``"tension"``, shape (ne,)."""
        return np.array(["imu"] * 3 + ["tension"] * (self.ne - 3))

    def initial_equilibria(self, d: np.ndarray | None = None) -> np.ndarray:
        """Equilibria ``y`` (ny, H) of the model at the commands, for parameters d (default the prior)."""
        from cauto_opt.analysis.ik import forward_statics_from_servo_angles
        from cauto_opt.model.statics import Load

        bm = self.bound if d is None else bind_model(self.design_for(d, np.ones(len(self.pset), bool)))
        design = bm.design
        cmds = np.clip(self.commands.T, 0.0, math.radians(design.servo_range_deg))
        y = np.empty((self.ny, self.n_holds))
        for w in np.unique(self.wrenches.T, axis=0):  # one batch per distinct applied wrench
            cols = np.flatnonzero(np.all(self.wrenches.T == w, axis=1))
            res = forward_statics_from_servo_angles(bm, cmds[cols], Load.from_design(design, wrench=w))
            y[:, cols] = np.hstack([np.asarray(res.coordinates).reshape(cols.size, -1), np.asarray(res.tensions_N).reshape(cols.size, -1)]).T
        return y

    def design_for(self, d: np.ndarray, mask: np.ndarray) -> Design:
        """The prior design with the parameters in ``mask`` set from d (IMU mounting excluded)."""
        changes: dict = {}
        z = list(self.design.servo_zero_offsets_deg)
        com = list(self.design.carried_com_m)
        for k, p in enumerate(self.pset.parameters):
            if not mask[k] or not p.in_design:
                continue
            val = float(p.value(d[k]))
            if p.name.startswith("servo_zero_offsets_deg["):
                z[int(p.name[len("servo_zero_offsets_deg[") : -1]) - 1] = val
            elif p.name == "carried_com_m[3]":
                com[2] = val
            else:
                changes[p.name] = val
        changes["servo_zero_offsets_deg"] = tuple(z)
        changes["carried_com_m"] = tuple(com)
        return self.design.replace(**changes)

    def evaluate(self, d: np.ndarray, y: np.ndarray) -> dict[str, np.ndarray]:
        """Constraints, whitened residuals and their sensitivities at (d, y).

        Returns
        -------
        dict
            ``g`` (ny, H); ``z`` (ne, H) whitened residuals; ``e`` (ne, H) raw residuals (rad, N);
            ``J`` (H*ne, P) d z / d d with the equilibria eliminated (implicit function theorem),
            rows hold by hold (the order of ``z.T.ravel()``).
        """
        H, P = self.n_holds, len(self.pset)
        dm = np.repeat(np.asarray(d, float)[:, None], H, axis=1)
        g, g_y, g_d = self.g_fun.map(H)(y, dm, self.commands, self.wrenches)
        e, e_y, e_d = self.e_fun.map(H)(y, dm, self.r_meas, self.f_meas)
        g, e = np.asarray(g), np.asarray(e)[: self.ne]
        g_y = np.asarray(g_y).reshape(self.ny, H, self.ny)
        g_d = np.asarray(g_d).reshape(self.ny, H, P)
        e_y = np.asarray(e_y)[: self.ne].reshape(self.ne, H, self.ny)
        e_d = np.asarray(e_d)[: self.ne].reshape(self.ne, H, P)
        jac = np.empty((self.ne, H, P))
        for h in range(H):
            dy = -np.linalg.solve(g_y[:, h, :], g_d[:, h, :])
            jac[:, h, :] = e_d[:, h, :] + e_y[:, h, :] @ dy
        z = e / self.sigma
        jz = (jac / self.sigma[:, :, None]).transpose(1, 0, 2).reshape(H * self.ne, P)
        return {"g": g, "e": e, "z": z, "J": jz}
