"""Closed-loop check of a command stream: what the torso does when the servos hold the commanded angles.

For every checked sample the commanded servo angles go through the forward statics with slack
tendons (:func:`cauto_opt.analysis.ik.forward_statics_from_servo_angles`, the design's load or the
planning space's payload) and the equilibrium is compared with the plan:

* converged and **stable** (strict energy minimum on the directions the taut tendons admit);
* every tendon **taut**: at its commanded length within :data:`TAUT_GAP_TOL_M` (far below one pulse
  quantum), and a tension distribution with every tension >= ``tension_min_N`` (within
  :data:`TENSION_TOL_N`) balances the load. With inextensible tendons the tensions are determined
  only up to the null space of ``J_l^T`` (the co-contraction of antagonistic tendons), so the check
  takes the best distribution along that null space (:func:`max_min_tension`), not the arbitrary
  one the Newton solver lands on;
* bending angle <= ``theta_max`` and tendon lengths within range at the equilibrium;
* orientation of {S} equal to the planned one (``u`` at zero torsion) within :data:`POSE_TOL_DEG`.
  (The elongation is not planned: it is whatever the statics gives.)

Offline plans are checked at every sample up to :data:`CLOSED_LOOP_MAX_SAMPLES`, longer streams at
a uniform stride (the last sample always included).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from cauto_opt.analysis.ik import forward_statics_from_servo_angles
from cauto_opt.analysis.trajectory.model_maps import jacobians, rotations
from cauto_opt.analysis.trajectory.results import SampledTrajectory
from cauto_opt.model.bound import BoundModel, bending_angle_and_direction, configuration_parts
from cauto_opt.model.servo import held_tendon_compliance_m_per_N

__all__ = [
    "CLOSED_LOOP_MAX_SAMPLES",
    "POSE_TOL_DEG",
    "TAUT_GAP_TOL_M",
    "TENSION_TOL_N",
    "ClosedLoopCheck",
    "ClosedLoopStatus",
    "closed_loop_check",
    "max_min_tension",
]

#: Largest number of samples checked (a stride is used above it).
CLOSED_LOOP_MAX_SAMPLES = 3000
#: A tendon is at its commanded length when the gap is below this [m] (one pulse quantum of the
#: preset is ~17 um of tendon).
TAUT_GAP_TOL_M = 1e-7
#: Tolerance below tension_min_N [N].
TENSION_TOL_N = 1e-6
#: Largest orientation error of the equilibrium against the plan [deg].
POSE_TOL_DEG = 0.01
_THETA_TOL_RAD = 1e-8
_LENGTH_TOL_M = 1e-9
_RANK_RTOL = 1e-9
_PER_SAMPLE_FIELDS = (
    "configuration", "bending_coordinates", "coordinates", "tensions_N", "tendon_lengths_m", "slack", "residual_norm", "converged", "stable",
)


class ClosedLoopStatus(enum.Enum):
    """Outcome of the closed-loop check."""

    OK = "ok"
    VIOLATED = "violated"
    NOT_RUN = "not_run"


@dataclass(frozen=True)
class ClosedLoopCheck:
    """Closed-loop figures of a command stream.

    Attributes
    ----------
    status : ClosedLoopStatus
    samples_checked : int
    stride : int
    max_pose_error_deg : float
        Largest rotation angle between the planned and the equilibrium orientation of {S} [deg].
    min_tension_N : float
        Smallest tension over the checked samples, best co-contraction (see module docstring) [N].
    max_tendon_gap_m : float
        Largest commanded minus equilibrium tendon length (slack) [m].
    max_bending_angle_deg : float
    tendon_length_range_m : (float, float)
        At the equilibria [m].
    unstable : int
        Samples whose equilibrium is not a strict energy minimum (or did not converge).
    violations : tuple of str
        One line per violated requirement, naming the first failing sample.
    """

    status: ClosedLoopStatus
    samples_checked: int = 0
    stride: int = 1
    max_pose_error_deg: float = math.nan
    min_tension_N: float = math.nan
    max_tendon_gap_m: float = math.nan
    max_bending_angle_deg: float = math.nan
    tendon_length_range_m: tuple[float, float] = (math.nan, math.nan)
    unstable: int = 0
    violations: tuple[str, ...] = ()

    def summary(self) -> dict[str, object]:
        """Unit-suffixed figures for reports."""
        return {
            "status": self.status.value,
            "samples_checked": self.samples_checked,
            "stride": self.stride,
            "max_pose_error_deg": self.max_pose_error_deg,
            "min_tension_N": self.min_tension_N,
            "max_tendon_gap_um": 1e6 * self.max_tendon_gap_m,
            "max_bending_angle_deg": self.max_bending_angle_deg,
            "tendon_length_range_mm": [1e3 * self.tendon_length_range_m[0], 1e3 * self.tendon_length_range_m[1]],
            "unstable": self.unstable,
            "violations": list(self.violations),
        }


def max_min_tension(tensions: np.ndarray, null: np.ndarray) -> np.ndarray:
    """Largest smallest tension reachable by adding null-space co-contractions.

    Parameters
    ----------
    tensions : ndarray, shape (N, n)
        One equilibrium distribution per sample [N].
    null : ndarray, shape (N, n, k)
        Basis of the null space of ``J_l^T`` per sample (k may be 0).

    Returns
    -------
    ndarray, shape (N,)
        ``max_c min_i (F + Z c)_i`` [N] (a lower bound for k = 1 when every null vector entry has
        one sign: the value is then unbounded).
    """
    f = np.asarray(tensions, float)
    z = np.asarray(null, float)
    k = z.shape[-1]
    if k == 0:
        return np.min(f, axis=-1)
    if k == 1:
        zz = z[..., 0]  # (N, n)
        # candidates: c = 0 and every pairwise crossing of the lines F_i + c z_i
        dz = zz[:, :, None] - zz[:, None, :]
        df = f[:, None, :] - f[:, :, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(np.abs(dz) > 0.0, df / dz, 0.0).reshape(f.shape[0], -1)
        c = np.concatenate([np.zeros((f.shape[0], 1)), c], axis=1)  # (N, 1 + n^2)
        vals = np.min(f[:, None, :] + c[:, :, None] * zz[:, None, :], axis=-1)
        return np.max(vals, axis=-1)
    out = np.empty(f.shape[0])
    for s in range(f.shape[0]):  # max t s.t. F + Z c >= t  (rare: more than one co-contraction mode)
        n = f.shape[1]
        a_ub = np.concatenate([-z[s], np.ones((n, 1))], axis=1)
        res = linprog(np.r_[np.zeros(k), -1.0], A_ub=a_ub, b_ub=f[s], bounds=[(None, None)] * (k + 1))
        out[s] = -res.fun if res.status == 0 else np.min(f[s])
    return out


def _null_spaces(jl: np.ndarray) -> np.ndarray:
    """Null-space bases of ``J_l^T`` (nq x n) per sample, shape (N, n, nq) -> (N, n, k)."""
    _, sv, vt = np.linalg.svd(np.swapaxes(jl, -1, -2))  # (N, 4, n): vt (N, n, n)
    n = jl.shape[-2]
    rank = int(np.max(np.sum(sv > _RANK_RTOL * sv[:, :1], axis=-1)))
    return np.swapaxes(vt[:, rank:n, :], -1, -2)


def _rotation_error_rad(design: BoundModel, q_plan: np.ndarray, q_eq: np.ndarray) -> np.ndarray:
    r1 = rotations(design, q_plan)
    r2 = rotations(design, q_eq)
    frob = np.linalg.norm(r1 - r2, axis=(-2, -1))
    return 2.0 * np.arcsin(np.clip(frob / (2.0 * math.sqrt(2.0)), 0.0, 1.0))


def closed_loop_check(tr: SampledTrajectory, max_samples: int = CLOSED_LOOP_MAX_SAMPLES) -> ClosedLoopCheck:
    """Forward statics of the commanded servo angles at (a uniform subset of) the samples.

    Parameters
    ----------
    tr : SampledTrajectory
    max_samples : int
        Largest number of samples checked.

    Returns
    -------
    ClosedLoopCheck
    """
    space = tr.space
    bm = space.bound
    d = bm.design
    n_all = tr.time_s.size
    stride = max(1, math.ceil(n_all / max_samples))
    idx = np.unique(np.r_[np.arange(0, n_all, stride), n_all - 1])
    ang = tr.servo_angles_rad[idx]
    if not np.all(np.isfinite(ang)):
        k = int(idx[np.argmin(np.all(np.isfinite(ang), axis=-1))])
        return ClosedLoopCheck(ClosedLoopStatus.VIOLATED, violations=(f"non-finite command at t = {tr.time_s[k]:.3f} s",))
    commanded = tr.tendon_lengths_m[idx]
    # identical commands (rests) have identical equilibria: solve each distinct command once
    uniq, inverse = np.unique(ang, axis=0, return_inverse=True)
    fu = forward_statics_from_servo_angles(bm, uniq, space.commands.load)
    inverse = inverse.reshape(-1)
    fs = dataclasses.replace(
        fu, **{f: getattr(fu, f)[inverse] for f in _PER_SAMPLE_FIELDS}
    )
    # complementarity gap of the held tendons: commanded length + stretch c F - geometric length
    # (0 for a taut tendon, > 0 for a slack one; rigid tendons have no stretch)
    compliance = held_tendon_compliance_m_per_N(d)
    gap = commanded + compliance * fs.tensions_N - fs.tendon_lengths_m
    if compliance == 0.0:
        # inextensible tendons cannot tell the co-contraction: best distribution along J_l^T's null space
        _, jl = jacobians(bm, fs.coordinates)
        best = max_min_tension(fs.tensions_N, _null_spaces(jl))
    else:
        best = np.min(fs.tensions_N, axis=-1)  # elastic tendons: the stretch fixes every tension
    # planned: the equilibrium's shape with the planned bending vector and zero torsion (the
    # elongation and the internal shape are not planned: they are whatever the statics gives)
    lay = bm.layout
    q_plan = np.array(fs.coordinates, dtype=float, copy=True)
    q_plan[:, lay.bending] = tr.position[idx]
    q_plan[:, lay.twist] = 0.0
    err = np.degrees(_rotation_error_rad(bm, q_plan, fs.coordinates))
    theta = configuration_parts(fs.configuration)[0]
    lengths = fs.tendon_lengths_m
    bad_stable = ~(fs.converged & fs.stable)
    checks = [
        (bad_stable, "equilibrium not converged or unstable"),
        (np.max(gap, axis=-1) > TAUT_GAP_TOL_M, f"a tendon slack (gap > {1e6 * TAUT_GAP_TOL_M:g} um)"),
        (best < d.tension_min_N - TENSION_TOL_N, f"tension below tension_min_N = {d.tension_min_N:g} N"),
        (theta > d.bending_angle_max_rad + _THETA_TOL_RAD, f"bending angle above {d.bending_angle_max_deg:g} deg"),
        (
            (np.min(lengths, axis=-1) < d.tendon_length_min_m - _LENGTH_TOL_M)
            | (np.max(lengths, axis=-1) > d.tendon_length_max_m + _LENGTH_TOL_M),
            "tendon length out of range",
        ),
        (err > POSE_TOL_DEG, f"orientation error above {POSE_TOL_DEG:g} deg"),
    ]
    violations = []
    for mask, what in checks:
        if np.any(mask):
            j = int(np.argmax(mask))
            k = int(idx[j])
            tendon = int(np.argmax(gap[j])) + 1
            theta_k, phi_k = bending_angle_and_direction(tr.position[k])
            violations.append(
                f"closed loop: {what} at {int(np.sum(mask))} of {idx.size} samples; first t = {tr.time_s[k]:.3f} s "
                f"(planned theta = {math.degrees(theta_k):.4f} deg, phi = "
                f"{math.degrees(phi_k):.2f} deg; equilibrium theta = "
                f"{math.degrees(theta[j]):.4f} deg, min tension {best[j]:.4g} N, largest gap {1e6 * gap[j, tendon - 1]:.3g} um "
                f"at tendon {tendon}, orientation error {err[j]:.3g} deg)"
            )
    return ClosedLoopCheck(
        status=ClosedLoopStatus.OK if not violations else ClosedLoopStatus.VIOLATED,
        samples_checked=int(idx.size),
        stride=int(stride),
        max_pose_error_deg=float(np.max(err)),
        min_tension_N=float(np.min(best)),
        max_tendon_gap_m=float(np.max(gap)),
        max_bending_angle_deg=float(np.degrees(np.max(theta))),
        tendon_length_range_m=(float(np.min(lengths)), float(np.max(lengths))),
        unstable=int(np.sum(bad_stable)),
        violations=tuple(violations),
    )
