"""The MuJoCo twin as the board's plant: the pulses the board outputs drive the twin's servos, the twin's
IMU site and the servo power model feed the board's devices.

Servo model (the same as :func:`cauto_opt.twin.replay.replay`'s, on the plant's own design): each
PWM frame's pulse is the servo's command, ``angle = (pulse - pulse_min) / pulse_us_per_rad``
(:func:`cauto_opt.model.servo.servo_angles_from_pulse_widths`, clipped to the servo range); the set
point moves toward it at most at ``servo_max_velocity_rad_s`` per 1 ms step (a position servo slews,
it does not jump) and is the tendon-length position actuator's ``ctrl`` (tendon length from the servo
angle, :func:`cauto_opt.model.servo.tendon_lengths_from_servo_angles`). Before the board has output
any pulse the servos are limp: the plant holds still where :meth:`TwinPlant.prepare` put it (at rest
under the first command the host will send, as if powered up there).

What the devices read at an instant (:class:`cauto_opt.drive.sensors.PlantState`): the ``imu_acc``
(specific force, +g up at rest) and ``imu_gyro`` sensors of the ``imu`` site (the IMU frame is {S});
the tendon tensions (``-`` actuator force, 0 when slack); each servo's output torque ``F rho`` and
shaft speed ``-d(l_set + F / k_servo)/dt / rho`` (positive winding against the tension: the spool's
paid-out length is the set point plus the servo loop's deflection), which the power model
(:class:`cauto_opt.drive.sensors.ServoPowerModel`) turns into bus current and power.

The true orientation (diagnostics, not a device's input): each :meth:`TwinPlant.state` also notes the
``imu_quat`` sensor (the framequat of the ``imu`` site in {S0}, of the same instant as the gyro and
accelerometer readings) with its time; :meth:`TwinPlant.true_orientation_at` gives the last one at
or before a time, which a co-simulated recording writes beside the host's fused orientation
(``true_*`` columns, :mod:`cauto_opt.drive.record`) so the fusion can be checked against the twin.
"""

from __future__ import annotations

import bisect
import math
import time
from typing import Any

import numpy as np

from cauto_opt.drive.sensors import PlantState
from cauto_opt.model.design import Design
from cauto_opt.model.servo import servo_angles_from_pulse_widths, tendon_lengths_from_servo_angles
from cauto_opt.twin.engine import SimulationError, Twin
from cauto_opt.twin.mjcf import servo_linear_stiffness_N_per_m, twin_spec
from cauto_opt.twin.replay import start_at_rest

__all__ = ["TwinPlant"]

#: States whose true orientation is kept (the recording reads them a control period or two later).
_TRUTH_KEPT = 20_000


class TwinPlant:
    """The twin of ``design`` stepped on simulated time by :meth:`__call__` (see the module docstring).

    Parameters
    ----------
    design : Design
        The plant's design (``--plant-design``: may differ from the one the host plans with).
    payload_kg : float, optional
        Carried mass (default: the design's).

    Attributes
    ----------
    time_s : float
        Simulated time the twin has reached [s].
    steps : int
        MuJoCo steps taken.
    wall_s : float
        Wall time spent stepping [s] (the plant's share of the co-simulation's cost).
    """

    def __init__(self, design: Design, payload_kg: float | None = None, twin: Twin | None = None) -> None:
        import mujoco

        self._mj = mujoco
        self.design = design
        self.twin = twin or Twin(design, twin_spec(design, payload_kg=payload_kg))
        self.model, self.data = self.twin.model, self.twin.data
        self.dt = float(self.model.opt.timestep)
        self.n = design.n_tendons
        self.k_lin = servo_linear_stiffness_N_per_m(design)
        self.rho = design.spool_radius_m
        self.max_step_rad = design.servo_max_velocity_rad_s * self.dt
        self.angle_hi = math.radians(design.servo_range_deg)
        s = self.twin._sensor
        self._acc = slice(s["imu_acc"][0], s["imu_acc"][0] + 3)
        self._gyro = slice(s["imu_gyro"][0], s["imu_gyro"][0] + 3)
        self._force = slice(s["servo1_force"][0], s["servo1_force"][0] + self.n)
        self._quat = slice(s["imu_quat"][0], s["imu_quat"][0] + 4)
        self._truth_t: list[float] = []
        self._truth_q: list[tuple[float, float, float, float]] = []
        self.time_s = 0.0
        self.steps = 0
        self.wall_s = 0.0
        self.setpoint_rad: np.ndarray | None = None
        self._spool_prev: np.ndarray | None = None
        self._speed = np.zeros(self.n)
        self._prepared = False

    def angles_from_pulses(self, pulses_us: Any) -> np.ndarray:
        """The servo commands of ``pulses_us`` on the plant's servos [rad] (clipped to their range)."""
        return np.clip(servo_angles_from_pulse_widths(self.design, np.asarray(pulses_us, float)), 0.0, self.angle_hi)

    def prepare(self, pulses_us: Any) -> None:
        """Put the twin at its static equilibrium under ``pulses_us`` (servos on), time 0."""
        ang = self.angles_from_pulses(pulses_us)
        start_at_rest(self.design, self.twin, ang[None, :])
        self.setpoint_rad = ang.copy()
        self.time_s = float(self.data.time)
        self._spool_prev = self._spool()
        self._prepared = True

    def _tensions(self) -> np.ndarray:
        return np.maximum(-np.asarray(self.data.sensordata[self._force]), 0.0)

    def _spool(self) -> np.ndarray:
        return np.asarray(self.data.ctrl, float) + self._tensions() / self.k_lin

    def state(self) -> PlantState:
        """What the devices read now."""
        sd = self.data.sensordata
        ten = self._tensions()
        q = tuple(float(x) for x in sd[self._quat])
        if self._truth_t and self._truth_t[-1] >= self.time_s - 1e-12:
            self._truth_q[-1] = q  # type: ignore[assignment]
        else:
            self._truth_t.append(self.time_s)
            self._truth_q.append(q)  # type: ignore[arg-type]
            if len(self._truth_t) > _TRUTH_KEPT:
                del self._truth_t[: _TRUTH_KEPT // 2], self._truth_q[: _TRUTH_KEPT // 2]
        return PlantState(time_s=self.time_s, specific_force_m_s2=tuple(float(x) for x in sd[self._acc]),
                          angular_velocity_rad_s=tuple(float(x) for x in sd[self._gyro]),
                          tensions_N=tuple(ten.tolist()), servo_torques_Nm=tuple((ten * self.rho).tolist()),
                          servo_speeds_rad_s=tuple((self._speed / self.rho).tolist()))  # fmt: skip

    def true_orientation_at(self, t_s: float) -> tuple[float, float, float, float] | None:
        """The imu site's true orientation (w, x, y, z) in {S0} at the last :meth:`state` at or before
        ``t_s`` [s] (None before the first, or older than the kept history)."""
        k = bisect.bisect_right(self._truth_t, float(t_s) + 1e-9) - 1
        return self._truth_q[k] if k >= 0 else None

    def __call__(self, t_s: float, pulses_us: Any) -> PlantState:
        """Step to simulated time ``t_s`` with the servos commanded ``pulses_us`` (None: limp, the twin
        holds still) and return the state there."""
        if not self._prepared:
            if pulses_us is None:
                self.time_s = max(self.time_s, float(t_s))
                return PlantState.at_rest(self.n)
            self.prepare(pulses_us)
        n_steps = int(math.floor((t_s - self.time_s) / self.dt + 1e-6))
        if pulses_us is None or n_steps <= 0:
            return self.state()
        wall0 = time.perf_counter()
        target = self.angles_from_pulses(pulses_us)
        mj, m, d = self._mj, self.model, self.data
        # toward a held target at most max_step per step: after k steps sp + sign(gap) min(k max_step, |gap|)
        gap = target - self.setpoint_rad
        moved = np.minimum(np.arange(1, n_steps + 1)[:, None] * self.max_step_rad, np.abs(gap)[None, :])
        sps = self.setpoint_rad + np.sign(gap) * moved
        ctrls = tendon_lengths_from_servo_angles(self.design, sps)
        ctrl = d.ctrl
        step = mj.mj_step
        for k in range(n_steps):
            ctrl[:] = ctrls[k]
            step(m, d)
        self.setpoint_rad = sps[-1]
        self.steps += n_steps
        self.time_s += n_steps * self.dt
        if not np.all(np.isfinite(d.sensordata)):
            raise SimulationError(f"MuJoCo blew up in the co-simulation before t = {self.time_s:.4f} s")
        spool = self._spool()
        # speed over the last step only would see one step's rounding; the sample interval's mean winding rate
        self._speed = -(spool - self._spool_prev) / (n_steps * self.dt)
        self._spool_prev = spool
        self.wall_s += time.perf_counter() - wall0
        return self.state()
