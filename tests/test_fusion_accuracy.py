"""The host's fused orientation (cauto_opt.drive.record) against the truth.

Closed forms: an accelerometer with a zero-g offset at rest (levelling), and a tilted IMU coning about
the vertical whose accelerometer also reads its centripetal acceleration (the correction gated off in
motion). Co-simulation: the twin's true orientation of the IMU site (its framequat, the ``true_*``
columns a co-simulated recording carries) against the fused one, at rest, at held poses and over the
whole run, with the bounds the seeded MPU-6050's own offset and gain errors imply (recomputed here from
the device model, not read from the recording)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cauto_opt.drive import protocol
from cauto_opt.drive.record import TRUE_COLUMNS, MahonyFilter, Recorder
from cauto_opt.model.design import PRESETS

DESIGN = PRESETS["larmbot"]
G = protocol.STANDARD_GRAVITY
SENSORS = protocol.SensorSet(imu=True, ina=True)
SYMMETRIC = (1529, 1529, 1529, 1529)
BENT = (1600, 1529, 1458, 1529)


def _sample(counter, t_us, acc, gyro=(0.0, 0.0, 0.0)):
    imu = [round(a / G * protocol.ACCEL_LSB_PER_G) for a in acc] + [round(math.degrees(g) * protocol.GYRO_LSB_PER_DEG_S) for g in gyro]
    return protocol.parse_board_line(protocol.encode_sample_line(counter, t_us, imu, (0x2EE0, 5000, 500)), sensors=SENSORS)


def _theta_after_rest(tmp_path, pulses, offset):
    """Fused theta [deg] after 1 s still and 2 s more at rest, the accelerometer reading g up plus ``offset``."""
    rec = Recorder(tmp_path / "r.csv", DESIGN, {}, simulated_clock=True, still_s=1.0, start_utc="T0")
    rec.begin(SENSORS)
    acc = (offset[0], offset[1], G + offset[2])
    for k in range(300):
        rec.on_sample(_sample(k, 10_000 * k, acc), 0.0, pulses)
    rec.finish()
    return rec.last["theta_deg"], (tmp_path / "r.csv").read_text()


def test_accelerometer_offset_is_levelled_at_a_symmetric_first_command(tmp_path):
    """Upright at rest (a symmetric command), an accelerometer offset of (0.2, -0.15) m/s^2 across gravity read
    theta = atan(|b_xy| / (g + b_z)) (about 1.46 deg, the offset's closed-form tilt) before levelling; levelled,
    the torso at rest reads upright (to the 16-bit quantisation)."""
    offset = (0.2, -0.15, 0.1)
    implied = math.degrees(math.atan2(math.hypot(offset[0], offset[1]), G + offset[2]))
    theta, text = _theta_after_rest(tmp_path, SYMMETRIC, offset)
    assert theta < 0.01 < implied
    assert "accelerometer levelled there (offset +0.1999" in text


def test_no_levelling_when_the_first_command_is_not_symmetric(tmp_path):
    """A bent first command says nothing about the IMU's tilt there: the accelerometer is the tilt, offset
    included (closed form), and the header says it was not levelled."""
    offset = (0.2, -0.15, 0.1)
    implied = math.degrees(math.atan2(math.hypot(offset[0], offset[1]), G + offset[2]))
    theta, text = _theta_after_rest(tmp_path, BENT, offset)
    assert theta == pytest.approx(implied, abs=0.01)
    assert "not levelled (the first command is not symmetric)" in text


def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_centripetal_acceleration_in_motion_does_not_tilt_the_fused_orientation():
    """An IMU tilted 15 deg and circling the vertical axis at 2 rad/s, 0.1 m off it (a loop around the rim):
    R(t) = Rz(w t) Rx(15 deg), body rate R^T (0, 0, w), specific force R^T (g z - w^2 r e_r) (closed form). The
    accelerometer's apparent up leans 2.3 deg inward; with the correction on in motion the fused tilt followed it
    by degrees, gated it stays on the gyro's exact integral."""
    tilt, w, r, dt = math.radians(15.0), 2.0, 0.1, 0.01
    f = MahonyFilter()
    r0 = _rot_x(tilt)
    f.q = (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)
    worst = 0.0
    for k in range(1, 1001):  # 10 s: three turns
        psi = w * k * dt
        rot = _rot_z(psi) @ r0
        e_r = np.array([math.cos(psi), math.sin(psi), 0.0])
        f.update(rot.T @ np.array([0.0, 0.0, w]), rot.T @ (np.array([0.0, 0.0, G]) - w * w * r * e_r), dt)
        worst = max(worst, abs(math.degrees(f.bending_angle()) - 15.0))
    assert worst < 0.01


# ----------------------------------------------------------------------------------------------- co-simulation
def _plan(tmp_path, segments, rate=100.0, ramp_s=1.0):
    """Servo CSV: each (seconds, angles) held, reached by a linear ramp of ``ramp_s`` from the previous."""
    rows, t, prev = [], 0.0, None
    for seconds, angles in segments:
        ramp = [] if prev is None else [np.asarray(prev) + (np.asarray(angles) - prev) * (k + 1) / (ramp_s * rate)
                                        for k in range(int(round(ramp_s * rate)))]  # fmt: skip
        for row in [*ramp, *[angles] * int(round(seconds * rate))]:
            rows.append(f"{t:.6f}," + ",".join(f"{a:.2f}" for a in row) + "\n")
            t += 1.0 / rate
        prev = angles
    p = tmp_path / "plan.csv"
    p.write_text("time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg\n" + "".join(rows))
    return str(p)


def _cosim_record(tmp_path, *argv):
    from cauto_opt.cli.main import main

    pytest.importorskip("mujoco")
    rec = tmp_path / "rec.csv"
    assert main(["stream", "--port", "sim", "--sim", "python", "--design", "larmbot", "--record", str(rec), "--no-realtime",
                 "--ack-timeout", "10", "--sensor-seed", "0", *argv]) == 0  # fmt: skip
    import pandas as pd

    return pd.read_csv(rec, comment="#")


def _rot(df, prefix=""):
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYX", np.c_[df[prefix + "yaw_deg"], df[prefix + "pitch_deg"], df[prefix + "roll_deg"]], degrees=True)


def _tilt_error_deg(df):
    """Angle between the fused and the true IMU z axis [deg], per row."""
    zf, zt = _rot(df).apply([0, 0, 1.0]), _rot(df, "true_").apply([0, 0, 1.0])
    return np.degrees(np.arccos(np.clip(np.sum(zf * zt, axis=1), -1.0, 1.0)))


def _accelerometer_implied_error_deg(df, seed=0):
    """The tilt error the seeded MPU-6050's offset and gain leave at each row's true pose (static: g only), once
    its x/y offset at the upright rest of row 0 is levelled away: angle between G g u + b - (G g u0 + b)_xy and u,
    u the true up in IMU axes. Without levelling: angle between G g u + b and u."""
    from cauto_opt.drive.sensors import SensorSuite

    mpu = SensorSuite(seed=seed).mpu
    ups = _rot(df, "true_").inv().apply([0, 0, 1.0])
    reading = mpu.acc_gain * G * ups + mpu.acc_bias_m_s2
    level = np.array([reading[0, 0], reading[0, 1], 0.0])

    def angle(a):
        a = a / np.linalg.norm(a, axis=1)[:, None]
        return np.degrees(np.arccos(np.clip(np.sum(a * ups, axis=1), -1.0, 1.0)))

    return angle(reading - level), angle(reading)


def test_cosim_fused_orientation_at_rest_held_poses_and_in_between(tmp_path):
    """The calibrate plan's centre, two bent poses of it held 3 s each, the centre again, streamed to the
    co-simulated board (seed 0, whose accelerometer offset tilts its reading by about 1.4 deg at rest). Against the
    twin's true orientation: at rest within a tenth of what that offset implies (the fused tilt read all of it
    before levelling); at the end of each hold within the error the device's remaining offset and gain imply at
    that pose plus 0.1 deg (the correction's residual); over the whole run within 0.5 deg (the gyro's integral in
    motion)."""
    centre, a, b = (92.61,) * 4, (112.59, 100.89, 73.35, 84.60), (73.35, 84.60, 112.59, 100.89)
    df = _cosim_record(tmp_path, "--plan", _plan(tmp_path, [(1.5, centre), (3.0, a), (3.0, b), (1.0, centre)]))
    assert all(c in df.columns for c in TRUE_COLUMNS) and np.isfinite(df[list(TRUE_COLUMNS)].to_numpy()).all()
    err = _tilt_error_deg(df)
    levelled, raw = _accelerometer_implied_error_deg(df)
    rest = df.time_s < 1.0
    assert raw[0] > 1.0  # the offset this seed's device has: the test can see it
    assert err[rest].max() < raw[0] / 10
    cmd = df[[f"cmd{i}_deg" for i in range(1, 5)]].to_numpy()
    ends = [i for i in range(len(df) - 1) if df.hold[i] == 1 and (cmd[i + 1] != cmd[i]).any()]
    bent = [i for i in ends if df.true_theta_deg[i] > 5.0]
    assert len(ends) == 3 and len(bent) == 2  # the rest's hold, the two bent ones
    for i in bent:
        assert err[i] < levelled[i] + 0.1, (i, err[i], levelled[i])
    assert err.max() < 0.5


@pytest.mark.slow
def test_cosim_experiment_run_fused_orientation_follows_the_twin(tmp_path):
    """The scripted joystick experiment (four pushes, a loop around the rim, releases): the torso top's centripetal
    acceleration leans the accelerometer's up by up to several degrees for seconds, which the always-on correction
    turned into a fused tilt up to 3.5 deg off the twin (theta up to 3 deg low). Now within 1 deg over the whole run
    (the gyro's integral at 100 Hz carries the motion; 0.7 deg is what integrating it alone from the truth gives)."""
    df = _cosim_record(tmp_path, "--joystick", "experiment")
    err = _tilt_error_deg(df)
    theta = np.degrees(np.arccos(np.clip(_rot(df).apply([0, 0, 1.0])[:, 2], -1.0, 1.0)))
    assert err.max() < 1.0
    assert np.abs(theta - df.true_theta_deg).max() < 1.0
