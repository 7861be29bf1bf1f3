"""Forward statics with slack tendons: commanded tendon lengths (or servo angles) + load -> equilibrium.

A servo holds tendon i at the length L_i it commands; the tendon (with its spool and the servo's
position loop in series, stiffness ``k_s``: :func:`~cauto_opt.model.servo.held_tendon_compliance_m_per_N`,
``inf`` for rigid) can only pull, so its tension is ``F_i = k_s max(0, l_i(q) - L_i)``, i.e. the
complementarity::

    dU/dq + J_l(q)^T F - (load) = 0,
    F_i >= 0,   L_i + F_i / k_s - l_i(q) >= 0,   F_i (L_i + F_i / k_s - l_i(q)) = 0,

in the coordinates q of the design's backbone model. The complementarity pairs are written with
the Fischer-Burmeister function ``phi(a, c) = a + c - sqrt(a^2 + c^2)`` (zero iff ``a, c >= 0,
a c = 0``) on ``a = F_i / F_ref`` and ``c = k_c (L_i + F_i / k_s - l_i) / F_ref`` and the whole system is solved by a damped semismooth Newton
method, batched over many commands. The equilibrium residual is the model's
(:func:`cauto_opt.model.statics.statics_expressions`). ``stable`` reports whether the potential
energy is a strict minimum: with rigid tendons on the directions that keep every taut tendon at
its length, with elastic tendons of the Hessian plus ``k_s J_i^T J_i`` of every taut tendon (for
loads without an external moment, where the energy exists).

With rigid tendons all taut the tensions are determined only up to the null space of ``J_l^T``
(the co-contraction of the antagonistic pairs, e.g. ``c (1, -1, 1, -1)`` for four tendons at 90
deg): inextensible tendons cannot tell it, while the configuration is unique. Elastic tendons
determine it (the tension a held pose keeps follows from the stretch). The solver returns one
admissible distribution (the one its minimum-norm Newton steps reach); the inverse statics picks
the distribution by its objective.

Inputs are what the servos can command: servo angles in ``[0, servo range]``, tendon lengths in
the range those angles reach (:func:`commanded_length_limits_m`); anything else is an
:class:`~cauto_opt.errors.InputError`. An equilibrium that breaks a design limit (a tension above
``F_max``, a tendon length outside ``[l_min, l_max]``, a bending angle above ``theta_max``) is an
answer, reported with :attr:`ForwardStatus.LIMITS_VIOLATED` and the names of the violated limits
(tendons numbered 1..n); slack tendons (tension 0 < ``F_min``) are reported in ``slack``, not as
violations.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.analysis.ik.problem import tendon_label
from cauto_opt.errors import InputError
from cauto_opt.model.backbone import BackboneModel
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.design import Design
from cauto_opt.model.kinematics import (
    bending_coordinates_from_configuration,
    configuration_from_bending_coordinates,
    configuration_from_tendon_lengths,
)
from cauto_opt.model.servo import (
    held_tendon_compliance_m_per_N,
    servo_angle_limits_rad,
    tendon_lengths_from_servo_angles,
)
from cauto_opt.model.statics import LOAD_SIZE, Load, statics_expressions

__all__ = [
    "ForwardStatus",
    "SlackStaticsResult",
    "commanded_length_limits_m",
    "forward_statics_from_servo_angles",
    "forward_statics_slack",
]

_MAX_ITER = 100
_MAX_HALVINGS = 40
_ARMIJO = 1e-4
#: Converged when the largest scaled residual (units of b; F / F_ref) is below this.
_TOL = 1e-14
#: A point whose line search can no longer decrease the residual stops once it is this small (the
#: convergence criterion of the result): round-off, not a failure.
_STALL_TOL = 1e3 * _TOL
#: Keeps the Fischer-Burmeister root differentiable at (0, 0) (changes phi by < 1e-20).
_FB_SMOOTHING = 1e-40
#: Tension [N] below which a tendon counts as slack.
SLACK_TENSION_N = 1e-9
_INITIAL_TENSION_FRACTION = 0.05
_PINV_RCOND = 1e-12
#: Bending angle of the restarts, as a fraction of the design's largest bending angle.
_RESTART_THETA_FRACTION = 0.5
#: Tolerance on commanded inputs at the ends of the servo range (round-off of unit conversions).
COMMAND_TOL_RAD = 1e-12
#: A limit counts as violated beyond this fraction of its value (F_max, l_min, l_max, theta_max).
LIMIT_REL_TOL = 1e-9


class ForwardStatus(enum.Enum):
    """Outcome of a forward statics solve (worst first: NOT_CONVERGED > LIMITS_VIOLATED > UNSTABLE > OK)."""

    #: Stable equilibrium within every design limit.
    OK = "ok"
    #: Equilibrium found, but a tension exceeds F_max, a tendon length leaves [l_min, l_max] or theta > theta_max.
    LIMITS_VIOLATED = "limits_violated"
    #: Equilibrium within the limits, but not a strict energy minimum (the torso would not stay there).
    UNSTABLE = "unstable"
    #: The Newton iteration found no equilibrium.
    NOT_CONVERGED = "not_converged"


@dataclass(frozen=True)
class SlackStaticsResult:
    """Equilibrium under commanded tendon lengths.

    Attributes
    ----------
    configuration : ndarray, shape (..., 4)
        (theta, phi, dl, dphi) [rad, rad, m, rad].
    bending_coordinates : ndarray, shape (..., 4)
        (u_x, u_y, dl, dphi), the first four model coordinates.
    coordinates : ndarray, shape (..., nq)
        All coordinates of the design's backbone model.
    joint_profile : ndarray, shape (..., N, 4)
        Per-joint deflection (:meth:`~cauto_opt.model.backbone.BackboneModel.joint_profile`).
    tensions_N : ndarray, shape (..., n)
        Tendon tensions (>= 0) [N].
    tendon_lengths_m : ndarray, shape (..., n)
        Geometric tendon lengths l_i(b) at equilibrium (<= commanded) [m].
    slack : ndarray of bool, shape (..., n)
        Tendons carrying no tension.
    residual_norm : ndarray, shape (...)
        Largest scaled residual.
    converged : ndarray of bool, shape (...)
    stable : ndarray of bool, shape (...)
        Strict energy minimum on the directions admitted by the taut tendons.
    iterations : int
    status : ndarray of ForwardStatus, shape (...)
        Per command (object array; ``status[()]`` for a single command).
    tension_max_violated : ndarray of bool, shape (..., n)
        Tension above F_max.
    tendon_length_min_violated, tendon_length_max_violated : ndarray of bool, shape (..., n)
        Geometric tendon length below l_min / above l_max.
    bending_angle_violated : ndarray of bool, shape (...)
        Bending angle above theta_max.
    """

    configuration: np.ndarray
    bending_coordinates: np.ndarray
    coordinates: np.ndarray
    joint_profile: np.ndarray
    tensions_N: np.ndarray
    tendon_lengths_m: np.ndarray
    slack: np.ndarray
    residual_norm: np.ndarray
    converged: np.ndarray
    stable: np.ndarray
    iterations: int
    status: np.ndarray
    tension_max_violated: np.ndarray
    tendon_length_min_violated: np.ndarray
    tendon_length_max_violated: np.ndarray
    bending_angle_violated: np.ndarray

    def binding_at(self, index: tuple[int, ...] = ()) -> tuple[str, ...]:
        """Names of the design limits the equilibrium of command ``index`` violates (tendons 1..n).

        E.g. ``("tension_max[1]", "tendon_length_min[1]", "bending_angle_max")``; empty when within limits.
        """
        out: list[str] = []
        groups = (
            ("tension_max", self.tension_max_violated),
            ("tendon_length_min", self.tendon_length_min_violated),
            ("tendon_length_max", self.tendon_length_max_violated),
        )
        for group, flags in groups:
            out.extend(tendon_label(group, i) for i in np.flatnonzero(flags[index]))
        if bool(self.bending_angle_violated[index]):
            out.append("bending_angle_max")
        return tuple(out)


@functools.lru_cache(maxsize=16)
def _system(model: BackboneModel) -> ca.Function:
    """``(z, params, load, L, F_ref) -> (phi (nq+n), dphi/dz, l (n), H_q (nq, nq), J_l (n, nq))``.

    ``params`` is the model's parameter vector followed by ``1 / k_s`` (0 for rigid tendons).
    """
    n, nq = model.n_tendons, model.nq
    z = ca.SX.sym("z", nq + n)
    params = ca.SX.sym("params", model.n_params + 1)
    load = ca.SX.sym("load", LOAD_SIZE)
    cmd = ca.SX.sym("L", n)
    f_ref = ca.SX.sym("F_ref")
    q, f_t = z[0:nq], z[nq:]
    mp = params[: model.n_params]
    compliance = params[model.n_params]
    e = statics_expressions(model, q, mp, f_t, load)
    a = f_t / f_ref
    c = e["scale"][2] * (cmd + compliance * f_t - e["l"]) / f_ref
    fb = a + c - ca.sqrt(a * a + c * c + _FB_SMOOTHING)
    phi = ca.vertcat(e["residual"] / e["scale"], fb)
    hess_q = ca.jacobian(e["residual"], q)
    return ca.Function(
        "slack_statics",
        [z, params, load, cmd, f_ref],
        [phi, ca.jacobian(phi, z), e["l"], hess_q, ca.jacobian(e["l"], q)],
        ["z", "params", "load", "L", "F_ref"],
        ["phi", "jac", "l", "hess_q", "J_l"],
        {"cse": True},  # the residual, its Jacobian and J_l share most subexpressions
    )


class _CompiledSystem:
    """:func:`_system` as one compiled C loop over commands (the same expressions, generated C).

    Per row ``x = (z, L)``; shared ``p = (params, load, F_ref)``. Outputs are dense, column-major
    vectors, so they are read back exactly as the CasADi evaluation's.
    """

    def __init__(self, model: BackboneModel) -> None:
        from cauto_opt.model.compile_cache import compiled_batch

        n, nq = model.n_tendons, model.nq
        fun = _system(model)
        x = ca.SX.sym("x", nq + n + n)
        p = ca.SX.sym("p", model.n_params + 1 + LOAD_SIZE + 1)
        z, cmd = x[: nq + n], x[nq + n :]
        params, load, f_ref = p[: model.n_params + 1], p[model.n_params + 1 : -1], p[-1]
        outs = fun(z, params, load, cmd, f_ref)
        flat = [ca.vec(ca.densify(o)) for o in outs]
        self.sizes = [int(o.numel()) for o in flat]
        self.batch = compiled_batch(ca.Function("slack_statics_rows", [x, p], flat, {"cse": True}))

    def __call__(self, z: np.ndarray, params: np.ndarray, lv: np.ndarray, cmd: np.ndarray, f_ref: float) -> list[np.ndarray]:
        m = z.shape[0]
        x = np.ascontiguousarray(np.concatenate([z, cmd], axis=1), dtype=float)
        p = np.concatenate([params, lv, [f_ref]]).astype(float)
        outs = [np.empty((m, s)) for s in self.sizes]
        self.batch(x, p, *outs)
        return outs


@functools.lru_cache(maxsize=16)
def _compiled_system(model: BackboneModel) -> _CompiledSystem | None:
    """The compiled evaluator for a model with affine tendon lengths (small C, compiled in seconds);
    None without a C compiler or for other models (their Hessian's C code is large: CasADi then)."""
    from cauto_opt.errors import CompileError
    from cauto_opt.model.backbone import Capability
    from cauto_opt.model.compile_cache import find_compiler

    if not model.has(Capability.AFFINE_TENDON_LENGTHS) or find_compiler() is None:
        return None
    try:
        return _CompiledSystem(model)
    except CompileError:
        return None


#: Fewest commands for which the compiled evaluator is used (below, CasADi's call overhead is small).
_COMPILED_MIN_ROWS = 8


def _evaluate(fun: ca.Function, z: np.ndarray, params: np.ndarray, lv: np.ndarray, cmd: np.ndarray, f_ref: float,
              compiled: _CompiledSystem | None = None):
    m, k = z.shape
    if compiled is not None and m >= _COMPILED_MIN_ROWS:
        n = cmd.shape[1]
        nq = k - n
        phi, jac, lengths, hess, jl = compiled(z, params, lv, cmd, f_ref)
        return (phi.reshape(m, k), jac.reshape(m, k, k).transpose(0, 2, 1), lengths.reshape(m, n),
                hess.reshape(m, nq, nq).transpose(0, 2, 1), jl.reshape(m, nq, n).transpose(0, 2, 1))
    phi, jac, lengths, hess, jl = fun(z.T, params, lv, cmd.T, f_ref)
    n = cmd.shape[1]
    nq = k - n
    phi = np.asarray(phi).T.reshape(m, k)
    jac = np.asarray(jac).T.reshape(m, k, k).transpose(0, 2, 1)
    lengths = np.asarray(lengths).T.reshape(m, n)
    hess = np.asarray(hess).T.reshape(m, nq, nq).transpose(0, 2, 1)
    jl = np.asarray(jl).T.reshape(m, nq, n).transpose(0, 2, 1)
    return phi, jac, lengths, hess, jl


def _compliance(design: Design) -> float:
    """Compliance of a servo-held tendon [m/N] (tendon, spool and servo loop in series); 0 when rigid."""
    return held_tendon_compliance_m_per_N(design)


def forward_statics_slack(
    design: Design | BoundModel, lengths_m: Any, load: Load | None = None, initial_configuration: Any = None
) -> SlackStaticsResult:
    """Equilibrium of the torso when the servos hold the tendons at lengths ``lengths_m``.

    Parameters
    ----------
    design : Design
    lengths_m : array_like, shape (..., n)
        Commanded tendon lengths L_i [m], within what the servos reach
        (:func:`commanded_length_limits_m`; otherwise :class:`~cauto_opt.errors.InputError`).
    load : Load, optional
        Default: the design's carried mass, upright base (:meth:`Load.from_design`).
    initial_configuration : array_like, shape (..., 4), optional
        Start of the Newton iteration as (theta, phi, dl, dphi), uniform shape (default: the
        all-taut least-squares configuration).

    Returns
    -------
    SlackStaticsResult
    """
    bm = bind_model(design)
    design = bm.design
    n = design.n_tendons
    cmd = np.asarray(lengths_m, dtype=float)
    if cmd.ndim == 0 or cmd.shape[-1] != n or not np.all(np.isfinite(cmd)):
        raise InputError("tendon_lengths", np.asarray(lengths_m).tolist(), f"finite lengths of shape (..., {n}), m")
    if np.any(cmd <= 0.0):
        raise InputError("tendon_lengths", cmd.tolist(), "positive lengths, m")
    lo, hi = commanded_length_limits_m(design)
    tol = COMMAND_TOL_RAD * design.spool_radius_m
    if np.any(cmd < lo - tol) or np.any(cmd > hi + tol):
        ranges = ", ".join(f"tendon {i + 1}: [{lo[i]:.6g}, {hi[i]:.6g}]" for i in range(n))
        raise InputError("tendon_lengths", cmd.tolist(), f"lengths the servos can command ({ranges}) m")
    load = Load.from_design(design) if load is None else load
    lead = cmd.shape[:-1]
    flat = cmd.reshape(-1, n)
    if flat.shape[0] == 0:
        raise InputError("commanded lengths", list(cmd.shape), f"at least one command of {n} lengths")
    model = bm.model
    nq = model.nq
    if initial_configuration is None:
        b0 = bending_coordinates_from_configuration(configuration_from_tendon_lengths(bm, flat).configuration)
    else:
        b0 = bending_coordinates_from_configuration(np.broadcast_to(np.asarray(initial_configuration, float), (*lead, 4)).reshape(-1, 4))
    b0 = model.coordinates_from_bending_coordinates(b0)
    z, phi, lengths, hess, jl, it = _newton(bm, b0, flat, load)
    stable = _stability(design, z, hess, jl)
    if initial_configuration is None:
        # An unstable equilibrium (e.g. upright with every tendon slack under a destabilising load)
        # is not where the torso stays: restart from poses bent between and toward the tendons.
        for alpha in _restart_directions(design):
            retry = np.flatnonzero((np.max(np.abs(phi), axis=1) <= 1e3 * _TOL) & ~stable | (np.max(np.abs(phi), axis=1) > 1e3 * _TOL))
            if retry.size == 0:
                break
            theta0 = _RESTART_THETA_FRACTION * design.bending_angle_max_rad
            b_start = b0[retry].copy()
            b_start[:, model.layout.bending] = theta0 * np.array([np.cos(alpha), np.sin(alpha)])
            z_r, phi_r, l_r, h_r, jl_r, it_r = _newton(bm, b_start, flat[retry], load)
            st_r = _stability(design, z_r, h_r, jl_r)
            good = (np.max(np.abs(phi_r), axis=1) <= 1e3 * _TOL) & st_r
            sel = retry[good]
            z[sel], phi[sel], lengths[sel], hess[sel], jl[sel], stable[sel] = (
                z_r[good], phi_r[good], l_r[good], h_r[good], jl_r[good], True,
            )  # fmt: skip
            it = max(it, it_r)
    res_norm = np.max(np.abs(phi), axis=1)
    converged = res_norm <= 1e3 * _TOL
    tensions = z[:, nq:]
    taut = tensions > SLACK_TENSION_N
    coords = z[:, :nq]
    b = model.bending_coordinates_from_coordinates(coords)
    f_hi = tensions > design.tension_max_N * (1.0 + LIMIT_REL_TOL)
    l_lo = lengths < design.tendon_length_min_m * (1.0 - LIMIT_REL_TOL)
    l_hi = lengths > design.tendon_length_max_m * (1.0 + LIMIT_REL_TOL)
    th_hi = np.linalg.norm(bm.bending_vector(coords), axis=-1) > design.bending_angle_max_rad * (1.0 + LIMIT_REL_TOL)
    violated = np.any(f_hi | l_lo | l_hi, axis=1) | th_hi
    status = np.empty(flat.shape[0], dtype=object)
    status[:] = ForwardStatus.OK
    status[~stable] = ForwardStatus.UNSTABLE
    status[violated] = ForwardStatus.LIMITS_VIOLATED
    status[~converged] = ForwardStatus.NOT_CONVERGED
    return SlackStaticsResult(
        status=status.reshape(lead),
        tension_max_violated=f_hi.reshape(*lead, n),
        tendon_length_min_violated=l_lo.reshape(*lead, n),
        tendon_length_max_violated=l_hi.reshape(*lead, n),
        bending_angle_violated=th_hi.reshape(lead),
        configuration=configuration_from_bending_coordinates(b).reshape(*lead, 4),
        bending_coordinates=b.reshape(*lead, 4),
        coordinates=coords.reshape(*lead, nq),
        joint_profile=model.joint_profile(coords).reshape(*lead, model.vertebra_count, 4),
        tensions_N=tensions.reshape(*lead, n),
        tendon_lengths_m=lengths.reshape(*lead, n),
        slack=~taut.reshape(*lead, n),
        residual_norm=res_norm.reshape(lead),
        converged=converged.reshape(lead),
        stable=stable.reshape(lead),
        iterations=it,
    )


def _restart_directions(design: Design) -> np.ndarray:
    """Directions midway between neighbouring tendons, then the tendon directions [rad]."""
    ang = np.sort(np.mod(design.tendon_angles_rad, 2.0 * np.pi))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 2.0 * np.pi]]))
    return np.concatenate([ang + 0.5 * gaps, ang])


def _stability(design: Design, z: np.ndarray, hess: np.ndarray, jl: np.ndarray) -> np.ndarray:
    n = design.n_tendons
    taut = z[:, -n:] > SLACK_TENSION_N
    c = _compliance(design)
    if c == 0.0:
        return np.array([_reduced_hessian_pd(hess[k], jl[k][taut[k]]) for k in range(z.shape[0])], dtype=bool)
    out = np.empty(z.shape[0], dtype=bool)
    for k in range(z.shape[0]):
        jt = jl[k][taut[k]]
        out[k] = _reduced_hessian_pd(hess[k] + jt.T @ jt / c, jt[:0])
    return out


def _newton(bm: BoundModel, b0: np.ndarray, flat: np.ndarray, load: Load):
    design, model = bm.design, bm.model
    n = design.n_tendons
    m = flat.shape[0]
    f_ref = design.tension_max_N
    z = np.concatenate([b0, np.full((m, n), _INITIAL_TENSION_FRACTION * f_ref)], axis=1)
    fun = _system(model)
    comp = _compiled_system(model)
    params = np.concatenate([bm.params, [_compliance(design)]])
    lv = load.vector()
    phi, jac, lengths, hess, jl = _evaluate(fun, z, params, lv, flat, f_ref, comp)
    merit = 0.5 * np.sum(phi * phi, axis=1)
    done = np.zeros(m, dtype=bool)  # stalled at round-off, already within the convergence tolerance
    it = 0
    while it < _MAX_ITER:
        it += 1
        active = (np.max(np.abs(phi), axis=1) > _TOL) & ~done
        if not np.any(active):
            break
        idx = np.flatnonzero(active)
        # Minimum-norm Newton step: with every tendon taut the Jacobian is singular along the
        # co-contraction mode of the tensions (null space of J_l^T), which the lengths cannot fix.
        step = np.einsum("kij,kj->ki", np.linalg.pinv(jac[idx], rcond=_PINV_RCOND), -phi[idx])
        # A command already within the convergence criterion (residual <= _STALL_TOL) is at the
        # end of its quadratic convergence: one full Newton step reaches round-off. Halving that step
        # only trades round-off for round-off, so such a command takes the full step (when it
        # decreases the merit) and stops as soon as the step no longer halves the residual.
        res = np.max(np.abs(phi[idx]), axis=1)
        near = res <= _STALL_TOL
        if np.any(near):
            ni = idx[near]
            trial = z[ni] + step[near]
            p_t, j_t, l_t, h_t, jl_t = _evaluate(fun, trial, params, lv, flat[ni], f_ref, comp)
            m_t = 0.5 * np.sum(p_t * p_t, axis=1)
            accept = m_t <= (1.0 - 2.0 * _ARMIJO) * merit[ni]
            sel = ni[accept]
            z[sel], phi[sel], jac[sel], lengths[sel], hess[sel], jl[sel], merit[sel] = (
                trial[accept], p_t[accept], j_t[accept], l_t[accept], h_t[accept], jl_t[accept], m_t[accept],
            )  # fmt: skip
            done[ni[~accept | (np.max(np.abs(p_t), axis=1) > 0.5 * res[near])]] = True
            idx, step = idx[~near], step[~near]
            if idx.size == 0:
                continue
        alpha = np.ones(idx.size)
        pending = np.ones(idx.size, dtype=bool)
        for _ in range(_MAX_HALVINGS):
            trial = z[idx[pending]] + alpha[pending, None] * step[pending]
            p_t, j_t, l_t, h_t, jl_t = _evaluate(fun, trial, params, lv, flat[idx[pending]], f_ref, comp)
            m_t = 0.5 * np.sum(p_t * p_t, axis=1)
            accept = m_t <= (1.0 - 2.0 * _ARMIJO * alpha[pending]) * merit[idx[pending]]
            sel = idx[pending][accept]
            z[sel], phi[sel], jac[sel], lengths[sel], hess[sel], jl[sel], merit[sel] = (
                trial[accept], p_t[accept], j_t[accept], l_t[accept], h_t[accept], jl_t[accept], m_t[accept],
            )  # fmt: skip
            still = np.flatnonzero(pending)[~accept]
            pending[:] = False
            pending[still] = True
            alpha[still] *= 0.5
            if not np.any(pending):
                break
        if np.any(pending):  # no decrease possible: take the full step to escape (rarely needed)
            rest = idx[pending]
            stalled = np.max(np.abs(phi[rest]), axis=1) <= _STALL_TOL
            done[rest[stalled]] = True
            keep = ~stalled
            rest = rest[keep]
            if rest.size == 0:
                continue
            z[rest] += step[pending][keep]
            phi[rest], jac[rest], lengths[rest], hess[rest], jl[rest] = _evaluate(fun, z[rest], params, lv, flat[rest], f_ref, comp)
            merit[rest] = 0.5 * np.sum(phi[rest] ** 2, axis=1)
    return z, phi, lengths, hess, jl, it


def _reduced_hessian_pd(hess: np.ndarray, jl_taut: np.ndarray) -> bool:
    """Whether the symmetric part of ``hess`` is positive definite on the null space of ``jl_taut``."""
    sym = 0.5 * (hess + hess.T)
    if jl_taut.shape[0] == 0:
        basis = np.eye(hess.shape[0])
    else:
        _, s, vt = np.linalg.svd(jl_taut)
        rank = int(np.sum(s > 1e-12 * max(1.0, s[0])))
        basis = vt[rank:].T
    if basis.shape[1] == 0:
        return True
    return bool(np.min(np.linalg.eigvalsh(basis.T @ sym @ basis)) > 0.0)


def commanded_length_limits_m(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """Shortest and longest tendon length each servo can command (its angle in [0, servo range]).

    Returns
    -------
    lo, hi : ndarray, shape (n,)
        [m] (from :func:`cauto_opt.model.servo.tendon_lengths_from_servo_angles` at both ends).
    """
    a_lo, a_hi = servo_angle_limits_rad(design)
    n = design.n_tendons
    ends = tendon_lengths_from_servo_angles(design, np.array([np.full(n, a_lo), np.full(n, a_hi)]))
    return np.min(ends, axis=0), np.max(ends, axis=0)


def forward_statics_from_servo_angles(
    design: Design | BoundModel, servo_angles_rad: Any, load: Load | None = None, initial_configuration: Any = None
) -> SlackStaticsResult:
    """:func:`forward_statics_slack` for servo angles [rad], shape (..., n) (via :mod:`cauto_opt.model.servo`).

    Angles outside the servo range ``[0, servo_range]`` are an :class:`~cauto_opt.errors.InputError`.
    """
    bm = bind_model(design)
    design = bm.design
    angles = np.asarray(servo_angles_rad, dtype=float)
    if angles.ndim == 0 or angles.shape[-1] != design.n_tendons or not np.all(np.isfinite(angles)):
        raise InputError("servo_angles", np.asarray(servo_angles_rad).tolist(), f"finite angles of shape (..., {design.n_tendons}), rad")
    lo, hi = servo_angle_limits_rad(design)
    if np.any(angles < lo - COMMAND_TOL_RAD) or np.any(angles > hi + COMMAND_TOL_RAD):
        raise InputError("servo_angles", angles.tolist(), f"angles in the servo range [{lo:.6g}, {hi:.6g}] rad")
    return forward_statics_slack(bm, tendon_lengths_from_servo_angles(design, angles), load, initial_configuration)
