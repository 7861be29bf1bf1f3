"""Static equilibrium of the twin by Newton's method on MuJoCo's generalised forces.

Settling a simulation finds only stable equilibria (and slowly); here ``f(q) = 0`` is solved
directly, with the stiffness ``K = -df/dq`` by central differences of MuJoCo's forces and a
backtracking line search on the scaled residual. Stability is read from the eigenvalues of the
symmetric part of ``D^-1/2 K D^-1/2`` (``D`` the joint stiffnesses): the smallest is the *relative
stiffness* (1 for the bare backbone, as :class:`cauto_opt.model.statics.StaticsResult` defines it),
negative for an unstable equilibrium.

Two loadings: fixed tendon tensions (servos off; tensions are dead loads on the tendon lengths), or
servo commands (servos as position actuators on tendon length, pull only, force-limited).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.model.servo import servo_angle_limits_rad, tendon_lengths_from_servo_angles
from cauto_opt.twin.engine import Twin, check_tensions, configuration_from_transform
from cauto_opt.twin.mjcf import twin_spec

__all__ = ["EquilibriumPath", "TwinStatics", "servo_held_angles", "servo_held_equilibria", "twin_statics"]

_MAX_ITER = 60
#: Convergence: largest |f_j| / k_j (rad or m).
_TOL = 1e-12
#: Shortest line-search step before a Newton step is taken as it is.
_MIN_STEP = 1e-6
_COMMAND_TOL_RAD = 1e-9


@dataclass(frozen=True)
class TwinStatics:
    """Equilibrium of the twin.

    Attributes
    ----------
    q : ndarray, shape (4N,)
        Joint coordinates (see :mod:`cauto_opt.twin.engine`).
    transform : ndarray, shape (4, 4)
        Pose of {S} in {S0} [m].
    configuration : ndarray, shape (4,)
        (theta, phi, dl, dphi) of {S} [rad, rad, m, rad]; dl is the summed axial slide.
    tendon_lengths : ndarray, shape (n,)
        [m].
    tensions : ndarray, shape (n,)
        Given (fixed) or servo tensions [N].
    joint_bending_deg : ndarray, shape (N,)
        Bending angle of each joint, base first [deg].
    relative_stiffness : float
        Smallest eigenvalue of the scaled symmetric stiffness.
    stiffness_eigenvalues : ndarray, shape (4N,)
        All of them, ascending.
    converged : bool
    residual : float
        Largest ``|f_j| / k_j`` at the returned point [rad or m].
    iterations : int
    """

    q: np.ndarray
    transform: np.ndarray
    configuration: np.ndarray
    tendon_lengths: np.ndarray
    tensions: np.ndarray
    joint_bending_deg: np.ndarray
    relative_stiffness: float
    stiffness_eigenvalues: np.ndarray
    converged: bool
    residual: float
    iterations: int

    @property
    def stable(self) -> bool:
        """Strict energy minimum (``relative_stiffness > 0``)."""
        return self.relative_stiffness > 0.0

    @property
    def position(self) -> np.ndarray:
        """Origin of {S} in {S0} [m], (3,)."""
        return self.transform[:3, 3]


def _damped_newton_step(twin: Twin, q: np.ndarray, f: np.ndarray, k: np.ndarray, kwargs: dict[str, Any]
                        ) -> tuple[np.ndarray, np.ndarray, float, int]:
    """One Newton step ``K dq = f`` halved until the scaled merit ``sum f^2 / k_j`` decreases.

    Returns ``(q_new, f_new, step, evaluations)``: the accepted point, its forces, the step length
    taken (1 = a full step) and the MuJoCo force evaluations used.
    """
    kj = twin.joint_stiffness
    try:
        dq = np.linalg.solve(k, f)
    except np.linalg.LinAlgError:
        dq = np.linalg.lstsq(k, f, rcond=None)[0]
    merit = float(np.sum(f * f / kj))
    step, evals = 1.0, 0
    while True:
        q_new = q + step * dq
        f_new = twin.forward(q_new, **kwargs)
        evals += 1
        if float(np.sum(f_new * f_new / kj)) < merit or step < _MIN_STEP:
            return q_new, f_new, step, evals
        step *= 0.5


def _solve(twin: Twin, q0: np.ndarray, kwargs: dict[str, Any]) -> tuple[np.ndarray, float, int, np.ndarray]:
    kj = twin.joint_stiffness
    q = np.array(q0, float)
    f = twin.forward(q, **kwargs)
    res = float(np.max(np.abs(f) / kj))
    it = 0
    k = None
    while it < _MAX_ITER and res > _TOL:
        it += 1
        k = twin.stiffness(q, **kwargs)
        q, f, _, _ = _damped_newton_step(twin, q, f, k, kwargs)
        res = float(np.max(np.abs(f) / kj))
    k = twin.stiffness(q, **kwargs)
    return q, res, it, k


def twin_statics(
    design: Design,
    tensions: Any = None,
    servo_angles_rad: Any = None,
    payload_kg: float | None = None,
    gravity_m_s2: Any = None,
    wrench: Any = None,
    twin: Twin | None = None,
    q0: Any = None,
) -> TwinStatics:
    """Static equilibrium of the twin under fixed tensions *or* servo commands.

    Parameters
    ----------
    design : Design
    tensions : array_like, shape (n,), optional
        Fixed tendon tensions [N] (servos off).
    servo_angles_rad : array_like, shape (n,), optional
        Servo angles [rad] in the servo range; the servos hold the tendon lengths they command.
    payload_kg : float, optional
        Carried mass [kg]; default the design's (0 = none).
    gravity_m_s2 : array_like, shape (3,), optional
        Gravity in {S0}; default upright standard gravity. ``(0, 0, 0)`` removes every weight.
    wrench : array_like, shape (6,), optional
        External wrench at the origin of {S}, components in {S0} [N, N m].
    twin : Twin, optional
        Reuse a compiled twin (its payload/gravity are used, ``payload_kg``/``gravity_m_s2`` ignored).
    q0 : array_like, optional
        Initial guess (default straight).
    """
    if (tensions is None) == (servo_angles_rad is None):
        raise InputError("tensions", tensions, "either tensions or servo angles (exactly one)")
    twin = twin or Twin(design, twin_spec(design, payload_kg=payload_kg, gravity_m_s2=gravity_m_s2))
    kwargs: dict[str, Any] = {"wrench": wrench}
    if tensions is not None:
        f_fixed = check_tensions(design, tensions)
        kwargs.update(tensions=f_fixed, actuators=False)
    else:
        angles = np.asarray(servo_angles_rad, float).reshape(-1)
        lo, hi = servo_angle_limits_rad(design)
        if angles.size != design.n_tendons or not np.all(np.isfinite(angles)) or np.any(angles < lo - _COMMAND_TOL_RAD) or np.any(angles > hi + _COMMAND_TOL_RAD):
            raise InputError("servo_angles", angles.tolist(), f"{design.n_tendons} angles in the servo range [{lo:.6g}, {hi:.6g}] rad")
        kwargs.update(ctrl=tendon_lengths_from_servo_angles(design, angles), actuators=True)
    q, res, it, k = _solve(twin, np.zeros(twin.nq) if q0 is None else np.asarray(q0, float), kwargs)
    twin.forward(q, **kwargs)
    inv = 1.0 / np.sqrt(twin.joint_stiffness)
    scaled = inv[:, None] * k * inv[None, :]
    eig = np.linalg.eigvalsh(0.5 * (scaled + scaled.T))
    transform = twin.top_transform()
    conf = configuration_from_transform(transform)
    conf[2] = float(np.sum(q[twin.index("ax")]))
    return TwinStatics(
        q=q,
        transform=transform,
        configuration=conf,
        tendon_lengths=twin.tendon_lengths(),
        tensions=np.array(kwargs["tensions"]) if tensions is not None else twin.servo_tensions(),
        joint_bending_deg=twin.joint_bending_deg(),
        relative_stiffness=float(eig[0]),
        stiffness_eigenvalues=eig,
        converged=bool(res <= 1e3 * _TOL),
        residual=res,
        iterations=it,
    )


@dataclass(frozen=True)
class EquilibriumPath:
    """Servo-held equilibria of the twin at a sequence of commands (:func:`servo_held_equilibria`).

    Attributes
    ----------
    q : ndarray, shape (K, 4N)
        Joint coordinates of each equilibrium.
    positions : ndarray, shape (K, 3)
        Origin of {S} in {S0} [m].
    converged : ndarray of bool, shape (K,)
        Same criterion as :attr:`TwinStatics.converged`.
    residual : ndarray, shape (K,)
        Largest ``|f_j| / k_j`` [rad or m].
    evaluations : int
        MuJoCo force evaluations used (a stiffness from ``mjd_inverseFD`` counts ``nq``, one per column).
    """

    q: np.ndarray
    positions: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    evaluations: int


#: A Broyden-updated stiffness is recomputed (MuJoCo's finite differences) when an iteration shrinks the residual less than this.
_SECANT_RATE = 0.5


def _servo_stiffness(twin: Twin, q: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
    """``K = -df/dq`` of the servo-held twin at rest, by MuJoCo's own forward differences of the inverse dynamics.

    ``mjd_inverseFD`` differentiates ``qfrc_inverse = M qacc + bias - passive - actuator`` (= ``-f`` at
    ``qacc = qd = 0``) in C; it agrees with :meth:`Twin.stiffness` (central differences in Python,
    five times slower) to about 1e-8 relative, which only affects the iteration, not the solution.
    """
    twin.forward(q, ctrl=ctrl, actuators=True)
    twin.data.qacc[:] = 0.0
    out = np.zeros((twin.nq, twin.nq))
    twin._mj.mjd_inverseFD(twin.model, twin.data, 1e-6, 1, out, None, None, None, None, None, None)
    return out.T


def servo_held_equilibria(design: Design, servo_angles_rad: Any, twin: Twin, q0: Any = None) -> EquilibriumPath:
    """Servo-held equilibria at each row of commands, each Newton solve started from the previous one.

    The same equations and tolerance as :func:`twin_statics` (servo commands, the twin's load), for a
    path of nearby commands: quasi-Newton iterations whose stiffness is carried from command to
    command and corrected by Broyden's rank-one update after every step; it is recomputed by MuJoCo's
    forward differences of the inverse dynamics (:func:`_servo_stiffness`; :func:`twin_statics` takes
    central differences every iteration) only when an iteration shrinks the
    residual by less than :data:`_SECANT_RATE` or needs a line search. A command's equilibrium is
    the start of the next one. Stability is not evaluated (it needs the stiffness at the solution:
    :func:`twin_statics` with ``q0`` from here converges at once and adds it).

    Parameters
    ----------
    servo_angles_rad : array_like, shape (K, n)
        Servo angles [rad] in the servo range.
    twin : Twin
    q0 : array_like, shape (4N,), optional
        Start of the first solve (default straight).
    """
    angles = np.atleast_2d(np.asarray(servo_angles_rad, float))
    lo, hi = servo_angle_limits_rad(design)
    if angles.shape[-1] != design.n_tendons or not np.all(np.isfinite(angles)) or np.any(angles < lo - _COMMAND_TOL_RAD) or np.any(angles > hi + _COMMAND_TOL_RAD):
        raise InputError("servo_angles", angles.tolist(), f"rows of {design.n_tendons} angles in the servo range [{lo:.6g}, {hi:.6g}] rad")
    ctrl = tendon_lengths_from_servo_angles(design, angles)
    kj = twin.joint_stiffness
    q = np.zeros(twin.nq) if q0 is None else np.array(q0, float)
    k = None
    evals = 0
    out_q = np.empty((angles.shape[0], twin.nq))
    pos = np.empty((angles.shape[0], 3))
    res_out = np.empty(angles.shape[0])
    for i, c in enumerate(ctrl):
        kwargs: dict[str, Any] = {"ctrl": c, "actuators": True}
        f = twin.forward(q, **kwargs)
        evals += 1
        res = float(np.max(np.abs(f) / kj))
        it = 0
        while res > _TOL and it < _MAX_ITER:
            it += 1
            if k is None:
                k = _servo_stiffness(twin, q, c)
                evals += twin.nq
            q_new, f_new, step, n_f = _damped_newton_step(twin, q, f, k, kwargs)
            evals += n_f
            res_new = float(np.max(np.abs(f_new) / kj))
            if step < 1.0 or res_new > _SECANT_RATE * res:
                k = None  # recompute (MuJoCo's finite differences) at the next iteration
            else:
                s_q = q_new - q
                k = k + np.outer(-(f_new - f) - k @ s_q, s_q) / float(s_q @ s_q)  # K = -df/dq
            q, f, res = q_new, f_new, res_new
        out_q[i] = q  # the last evaluation was at q
        pos[i] = twin.data.xpos[twin.top_body]
        res_out[i] = res
    return EquilibriumPath(q=out_q, positions=pos, converged=res_out <= 1e3 * _TOL, residual=res_out, evaluations=evals)


def servo_held_angles(design: Design, tensions: Any, twin: Twin, wrench: Any = None) -> tuple[np.ndarray, TwinStatics]:
    """Servo angles that hold the fixed-tension equilibrium with exactly these tensions.

    The commanded length is the geometric length minus the servo/tendon stretch ``F / kp``, so the
    servo-held equilibrium at these commands is the same pose with the same tensions (a tendon with
    zero tension is commanded at its geometric length).
    """
    from cauto_opt.model.servo import servo_angles_from_tendon_lengths
    from cauto_opt.twin.mjcf import tendon_servo_stiffness_N_per_m

    st = twin_statics(design, tensions=tensions, twin=twin, wrench=wrench)
    kp = tendon_servo_stiffness_N_per_m(design)
    lengths = st.tendon_lengths - st.tensions / kp
    return servo_angles_from_tendon_lengths(design, lengths), st
