"""The replay log's row r is the twin's state at t = r dt: checked against MuJoCo stepped by hand.

Independent method: the same twin started at rest the same way, stepped with ``mj_step`` one step
at a time under the command in force at each instant (no servo slew, so the control is the
command's tendon length), and its sensors evaluated with ``mj_forward`` after every step, under the
command in force at the new instant. The
replay uses ``mujoco.rollout`` and must log the same values at the same instants, including the
last one.
"""

import numpy as np
import pytest

from cauto_opt.model.design import PRESETS
from cauto_opt.twin.engine import Twin
from cauto_opt.twin.mjcf import twin_spec
from cauto_opt.twin.replay import ServoCommands, replay, start_at_rest


@pytest.fixture(scope="module")
def case():
    """A piece of the planner's full-speed move 0 -> 10 deg toward tendon 1 (tendons taut, moving)."""
    from cauto_opt.analysis.trajectory import PlannerSettings, planning_space
    from cauto_opt.analysis.trajectory.planning import PassThrough, WaypointPath, plan_waypoints

    design = PRESETS["larmbot"]
    path = WaypointPath(np.radians([[0.0, 0.0], [10.0, 0.0]]))
    settings = PlannerSettings(rate_hz=100.0, pass_through=PassThrough.STOP, speed_fraction=1.0, check_tensions=False)
    tr = plan_waypoints(planning_space(design), path, settings).trajectory
    t = np.asarray(tr.time_s)
    keep = (t >= 0.1) & (t <= 0.16 + 1e-9)
    angles = np.asarray(tr.servo_angles_rad)[keep]
    print("servo commands [deg]:", np.degrees(angles).round(4).tolist())
    commands = ServoCommands(time_s=t[keep] - t[keep][0], angles_rad=angles, source="plan piece")
    result = replay(design, commands, settle_s=0.005, slew=False, plan_max_samples=2)
    return design, commands, result


def _by_hand(design, commands, n_steps):
    import mujoco

    twin = Twin(design, twin_spec(design))
    m, d = twin.model, twin.data
    ctrl_all, _ = start_at_rest(design, twin, commands.angles_rad)
    adr = twin._sensor["imu_gyro"][0], twin._sensor["imu_acc"][0], twin._sensor["top_pos"][0]
    dt = float(m.opt.timestep)
    rows = [np.concatenate([d.sensordata[adr[0] : adr[0] + 3], d.sensordata[adr[1] : adr[1] + 3], d.sensordata[adr[2] : adr[2] + 3]])]
    for r in range(n_steps):
        k = np.searchsorted(commands.time_s, r * dt + 1e-9, side="right") - 1  # the command in force at t_r
        d.ctrl[:] = ctrl_all[k]
        mujoco.mj_step(m, d)
        # the sensors at t_(r+1) under the set point held from t_(r+1) on (the acceleration jumps
        # with a new command: the log gives its value after the command, as it gives the command)
        d.ctrl[:] = ctrl_all[np.searchsorted(commands.time_s, (r + 1) * dt + 1e-9, side="right") - 1]
        mujoco.mj_forward(m, d)
        rows.append(np.concatenate([d.sensordata[adr[0] : adr[0] + 3], d.sensordata[adr[1] : adr[1] + 3], d.sensordata[adr[2] : adr[2] + 3]]))
    return np.array(rows), dt


def test_each_log_row_is_the_state_at_its_own_time(case):
    design, commands, result = case
    n_steps = result.log.shape[0] - 1
    expected, dt = _by_hand(design, commands, n_steps)
    np.testing.assert_allclose(result.column("time_s"), np.arange(n_steps + 1) * dt, atol=1e-12)
    got = np.column_stack([result.column(c) for c in ("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s", "acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2")])
    np.testing.assert_allclose(got, expected[:, :6], rtol=1e-9, atol=1e-9)
    tip = np.column_stack([result.column(c) for c in ("tip_x_mm", "tip_y_mm", "tip_z_mm")])
    np.testing.assert_allclose(tip, 1e3 * expected[:, 6:], rtol=1e-9, atol=1e-9)


def test_the_logged_command_is_the_one_in_force_at_the_row_time(case):
    _, commands, result = case
    t = result.column("time_s")
    k = np.searchsorted(commands.time_s, t + 1e-9, side="right") - 1
    np.testing.assert_allclose(result.column("cmd1_deg"), np.degrees(commands.angles_rad[k, 0]))
    # the second command (10 ms) shows in the row of 10 ms, not one row later
    assert result.column("cmd1_deg")[10] == pytest.approx(np.degrees(commands.angles_rad[1, 0]))
    assert result.column("cmd1_deg")[9] == pytest.approx(np.degrees(commands.angles_rad[0, 0]))


def test_the_twin_moves_in_this_case(case):
    """Guard of the check above: tendons taut and the top accelerating, so a lag would show."""
    _, _, result = case
    assert np.min(result.column("tension1_N")) > 1.0
    assert np.ptp(result.column("gyro_y_rad_s")) > 1e-3
