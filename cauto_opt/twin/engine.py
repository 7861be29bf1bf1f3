"""The twin: a compiled MuJoCo model of a design with the evaluations statics, modes and replay share.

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
from collections.abc import Sequence
from typing import Any

import numpy as np

from cauto_opt.errors import CautoOptError, InputError
from cauto_opt.model.design import Design
from cauto_opt.twin.mjcf import TwinSpec, build_mjcf, compile_model, twin_spec

__all__ = ["SimulationError", "Twin", "euler_zyx_from_matrix"]

#: Central-difference steps of the stiffness: hinges [rad], slides [m].
_FD_STEP_HINGE = 1e-6
_FD_STEP_SLIDE = 1e-8


class SimulationError(CautoOptError):
    """MuJoCo reported a numerical problem (it would otherwise silently reset the state)."""


def euler_zyx_from_matrix(rot: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw [rad] of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (IMU convention), shape (..., 3)."""
    rot = np.asarray(rot, float)
    yaw = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    pitch = -np.arcsin(np.clip(rot[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(rot[..., 2, 1], rot[..., 2, 2])
    return np.stack([roll, pitch, yaw], axis=-1)


class Twin:
    """A compiled twin of one design and load.

    Parameters
    ----------
    design : Design
    spec : TwinSpec, optional
        Payload, gravity and damping (default :func:`cauto_opt.twin.mjcf.twin_spec`).
    """

    def __init__(self, design: Design, spec: TwinSpec | None = None) -> None:
        import mujoco

        self._mj = mujoco
        self.design = design
        self.spec = spec or twin_spec(design)
        self.xml = build_mjcf(design, self.spec)
        self.model = compile_model(self.xml)
        self.data = mujoco.MjData(self.model)
        self.nq = int(self.model.nv)
        self.n_vertebrae = design.vertebra_count
        self.n_tendons = design.n_tendons
        self.joint_stiffness = np.array(self.model.jnt_stiffness, float)
        self.top_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"disk{self.n_vertebrae}")
        self.disk_bodies = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"disk{k}") for k in range(self.n_vertebrae + 1)]
        #: Kind (``"bx"``, ``"by"``, ``"tw"``, ``"ax"``) of every entry of ``q``, (nq,), from the joint names.
        self.kinds = tuple(mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, j).rsplit("_", 1)[1] for j in range(self.model.njnt))
        self._fd_steps = np.array([_FD_STEP_SLIDE if kind == "ax" else _FD_STEP_HINGE for kind in self.kinds])
        self._sensor = {
            name: (int(self.model.sensor_adr[i]), int(self.model.sensor_dim[i]))
            for i in range(self.model.nsensor)
            if (name := mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_SENSOR, i))
        }

    # ------------------------------------------------------------------ indices
    def index(self, kinds: str | Sequence[str]) -> np.ndarray:
        """Indices into ``q`` of the joints of the given kinds (``"bx"``, ``"by"``, ``"tw"``, ``"ax"``)."""
        kinds = (kinds,) if isinstance(kinds, str) else tuple(kinds)
        return np.array([j for j in range(self.nq) if self.kinds[j] in kinds], dtype=int)

    # ------------------------------------------------------------------ evaluation
    def set_actuation(self, enabled: bool) -> None:
        """Enable or disable the servo actuators (disabled: fixed tendon tensions only)."""
        bit = int(self._mj.mjtDisableBit.mjDSBL_ACTUATION)
        if enabled:
            self.model.opt.disableflags &= ~bit
        else:
            self.model.opt.disableflags |= bit

    def check_warnings(self, where: str = "") -> None:
        """Raise :class:`SimulationError` if MuJoCo flagged a numerical problem since the last reset."""
        names = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC", "mjWARN_BADCTRL")
        for name in names:
            w = self.data.warning[int(getattr(self._mj.mjtWarning, name))]
            if w.number > 0:
                raise SimulationError(f"MuJoCo warning {name} at {where or f't = {self.data.time:.4f} s'} (the state was reset)")

    def forward(
        self,
        q: Any,
        qd: Any = None,
        ctrl: Any = None,
        tensions: Any = None,
        wrench: Any = None,
        actuators: bool = True,
    ) -> np.ndarray:
        """Run ``mj_forward`` at ``(q, qd)`` and return the generalised force ``f`` (nq,).

        Parameters
        ----------
        q, qd : array_like, shape (nq,)
        ctrl : array_like, shape (n,), optional
            Commanded tendon lengths [m] (with ``actuators``).
        tensions : array_like, shape (n,), optional
            Fixed tendon tensions [N] (dead loads on the tendon lengths).
        wrench : array_like, shape (6,), optional
            Force and moment at the origin of {S}, components in {S0} [N, N m].
        actuators : bool
            Whether the servos act.
        """
        mj, m, d = self._mj, self.model, self.data
        d.qpos[:] = q
        d.qvel[:] = 0.0 if qd is None else qd
        if ctrl is not None:
            d.ctrl[:] = ctrl
        self.set_actuation(actuators)
        d.qfrc_applied[:] = 0.0
        mj.mj_forward(m, d)
        extra = np.zeros(self.nq)
        if tensions is not None:
            extra -= self.tendon_jacobian().T @ np.asarray(tensions, float)
        if wrench is not None:
            w = np.asarray(wrench, float)
            jp, jr = np.zeros((3, self.nq)), np.zeros((3, self.nq))
            mj.mj_jac(m, d, jp, jr, d.xpos[self.top_body], self.top_body)
            extra += jp.T @ w[:3] + jr.T @ w[3:]
        self.check_warnings("forward evaluation")
        act = d.qfrc_actuator if actuators else 0.0
        return np.array(d.qfrc_passive + act - d.qfrc_bias) + extra

    def tendon_jacobian(self) -> np.ndarray:
        """``d l / d q`` at the last evaluated state, shape (n, nq)."""
        return np.array(self.data.ten_J).reshape(self.n_tendons, self.nq)

    def stiffness(self, q: Any, **kwargs: Any) -> np.ndarray:
        """``K = -d f / d q`` by central differences at ``qd = 0`` (same keywords as :meth:`forward`), (nq, nq)."""
        q = np.asarray(q, float)
        k = np.empty((self.nq, self.nq))
        for j in range(self.nq):
            e = np.zeros(self.nq)
            e[j] = self._fd_steps[j]
            k[:, j] = -(self.forward(q + e, **kwargs) - self.forward(q - e, **kwargs)) / (2.0 * e[j])
        self.forward(q, **kwargs)
        return k

    def damping_matrix(self, q: Any, **kwargs: Any) -> np.ndarray:
        """``C = -d f / d qd`` at ``qd = 0`` by central differences, (nq, nq)."""
        q = np.asarray(q, float)
        c = np.empty((self.nq, self.nq))
        step = 1e-6
        for j in range(self.nq):
            e = np.zeros(self.nq)
            e[j] = step
            c[:, j] = -(self.forward(q, qd=e, **kwargs) - self.forward(q, qd=-e, **kwargs)) / (2.0 * step)
        self.forward(q, **kwargs)
        return c

    def mass_matrix(self, q: Any) -> np.ndarray:
        """Joint-space inertia ``M(q)`` (``mj_fullM``), (nq, nq)."""
        self.forward(q, actuators=False)
        out = np.zeros((self.nq, self.nq))
        self._mj.mj_fullM(self.model, self.data, out)
        return out

    # ------------------------------------------------------------------ read-outs (after forward/step)
    def top_transform(self) -> np.ndarray:
        """Pose of {S} (disk N) in {S0} at the last evaluated state, (4, 4) [m]."""
        t = np.eye(4)
        t[:3, :3] = np.array(self.data.xmat[self.top_body]).reshape(3, 3)
        t[:3, 3] = self.data.xpos[self.top_body]
        return t

    def disk_rotations(self) -> np.ndarray:
        """Orientation of every disk 0..N, (N + 1, 3, 3)."""
        return np.array([np.array(self.data.xmat[b]).reshape(3, 3) for b in self.disk_bodies])

    def joint_bending_deg(self) -> np.ndarray:
        """Bending angle of every joint (angle between the z axes of disks k-1 and k) [deg], (N,)."""
        z = self.disk_rotations()[:, :, 2]
        cosang = np.clip(np.sum(z[:-1] * z[1:], axis=1), -1.0, 1.0)
        return np.degrees(np.arccos(cosang))

    def tendon_lengths(self) -> np.ndarray:
        """Geometric tendon lengths [m], (n,)."""
        return np.array(self.data.ten_length)

    def servo_tensions(self) -> np.ndarray:
        """Tensions the servos pull with (``-actuator_force``) [N], (n,)."""
        return np.maximum(-np.array(self.data.actuator_force), 0.0) + 0.0

    def sensor(self, name: str) -> np.ndarray:
        """Value of sensor ``name`` (``imu_quat``, ``imu_gyro``, ``imu_acc``, ``top_pos``)."""
        adr, dim = self._sensor[name]
        return np.array(self.data.sensordata[adr : adr + dim])


def configuration_from_transform(transform: np.ndarray) -> np.ndarray:
    """``(theta, phi, dl_equiv, dphi)`` of a pose in the constant-curvature convention (dl not defined: NaN).

    ``R = Rz(phi) Ry(theta) Rz(-phi) Rz(dphi)``: theta is the angle between z_S and z_0, phi the
    direction of z_S's horizontal part, dphi the remaining rotation about z_S.
    """
    rot = np.asarray(transform, float)[:3, :3]
    z = rot[:, 2]
    theta = math.acos(max(-1.0, min(1.0, z[2])))
    phi = math.atan2(z[1], z[0]) if theta > 1e-12 else 0.0
    c, s = math.cos(phi), math.sin(phi)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    ct, st = math.cos(theta), math.sin(theta)
    ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    rb = rz @ ry @ rz.T
    rt = rb.T @ rot
    dphi = math.atan2(rt[1, 0], rt[0, 0])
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
