"""MuJoCo twin: linearised modes (known answers, free vibration) and replay of servo CSVs."""

import csv
import json
import math

import numpy as np
import pytest

from cauto_opt.cli.main import main
from cauto_opt.twin.engine import SimulationError, Twin
from cauto_opt.twin.mjcf import twin_spec
from cauto_opt.twin.modes import twin_modes, undamped_modes
from cauto_opt.twin.replay import _frequency, log_header, read_servo_csv, replay, write_log_csv
from cauto_opt.twin.statics import twin_statics

NO_G = (0.0, 0.0, 0.0)


@pytest.fixture
def design():
    """The preset as shipped (disk weights, elastic tendons): the twin models both."""
    from cauto_opt.model.design import PRESETS

    return PRESETS["larmbot"]


def test_single_vertebra_bending_frequencies_known_answer(design):
    """N = 1, no gravity, slack tendons: omega^2 = k_b / I about the joint (parallel-axis theorem by hand)."""
    d = design.replace(vertebra_count=1)
    twin = Twin(d, twin_spec(d, gravity_m_s2=NO_G))
    res = twin_modes(d, tensions=np.zeros(4), twin=twin)
    f_hz, _ = undamped_modes(res.stiffness, res.mass)
    half = d.backbone_length_m / 2
    m_d, m_c, zc = d.vertebra_mass_kg, d.carried_mass_kg, d.carried_com_m[2]
    r_disk = 1.25 * d.tendon_radius_m  # the MJCF's assumed disk (DISK_RADIUS_FACTOR)
    i_disk = m_d * (3 * r_disk**2 + 0.004**2) / 12
    ixx, iyy, _ = d.carried_inertia_kg_m2
    expect = sorted(
        math.sqrt(d.bending_stiffness_Nm_per_rad / (i_disk + m_d * half**2 + ic + m_c * (half + zc) ** 2)) / (2 * math.pi)
        for ic in (ixx, iyy)
    )
    np.testing.assert_allclose(f_hz[:2], expect, rtol=1e-6)
    assert res.modes[0].kind == "bending about y"  # the box is longer along x: larger inertia about y


def test_first_bending_mode_has_the_design_damping_ratio(design):
    res = twin_modes(design, tensions=np.zeros(4))
    first = res.modes[0]
    assert first.kind.startswith("bending") and first.nodes == 0
    assert first.damping_ratio == pytest.approx(design.structural_damping_ratio, abs=2e-3)
    # servo-held: the servos stiffen bending (the first mode is then no longer a single arc)
    held = twin_modes(design)
    assert held.equilibrium.stable
    assert held.modes[0].frequency_Hz > 2 * first.frequency_Hz


def test_free_vibration_frequency_matches_linearisation(design):
    """Undamped twin released from a small first-mode displacement: MuJoCo's oscillation = the modal frequency.

    Without damping the stiff joint modes (kHz) need steps well below 1 ms (see the blow-up test).
    """
    import mujoco

    d = design.replace(structural_damping_ratio=0.0, vertebra_count=4)
    twin = Twin(d)
    res = twin_modes(d, tensions=np.zeros(4), twin=twin)
    f_hz, phi = undamped_modes(res.stiffness, res.mass)
    m, data = twin.model, twin.data
    twin.set_actuation(False)
    mujoco.mj_resetData(m, data)
    m.opt.timestep = 1e-4
    data.qpos[:] = res.equilibrium.q + 1e-3 * phi[:, 0] / np.max(np.abs(phi[:, 0]))
    steps = 25000
    tip = np.empty((steps, 3))
    for k in range(steps):
        mujoco.mj_step(m, data)
        tip[k] = data.xpos[twin.top_body]
    twin.check_warnings()
    t = (np.arange(steps) + 1) * m.opt.timestep
    assert _frequency(t, tip) == pytest.approx(f_hz[0], rel=5e-3)


# ------------------------------------------------------------------ replay
@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """Servo CSVs from the project's planner: 0 -> 10 deg -> 0 toward tendon 1 at full and 5 % speed."""
    from cauto_opt.analysis.trajectory import PlannerSettings, planning_space
    from cauto_opt.analysis.trajectory.planning import PassThrough, WaypointPath, plan_waypoints
    from cauto_opt.drive.formats import write_servo_csv
    from cauto_opt.model.design import PRESETS

    design = PRESETS["larmbot"]
    space = planning_space(design)
    path = WaypointPath(np.radians([[0.0, 0.0], [10.0, 0.0], [0.0, 0.0]]))
    out = {}
    for name, speed in (("fast", 1.0), ("slow", 0.05)):
        settings = PlannerSettings(rate_hz=100.0, pass_through=PassThrough.STOP, speed_fraction=speed, check_tensions=False)
        tr = plan_waypoints(space, path, settings).trajectory
        out[name] = write_servo_csv(tmp_path_factory.mktemp(name) / f"{name}.csv", tr)
    return out


@pytest.fixture(scope="module")
def fast_result(plans):
    from cauto_opt.model.design import PRESETS

    design = PRESETS["larmbot"]
    return replay(design, read_servo_csv(design, plans["fast"]), settle_s=2.0)


def test_replay_log_and_settled_state(design, plans, fast_result, tmp_path):
    res = fast_result
    cmds = read_servo_csv(design, plans["fast"])
    steps = int(round((cmds.time_s[-1] + 2.0) / 1e-3))
    assert res.log.shape == (steps + 1, len(log_header(4)))
    # the log file has the documented header and the same numbers
    path = write_log_csv(tmp_path / "log.csv", res)
    with path.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == log_header(4) and len(rows) == steps + 2
    # after 2 s of settling the top rests at the twin's static equilibrium of the last command
    st = twin_statics(design, servo_angles_rad=cmds.angles_rad[-1])
    tip_end = res.log[-1, -3:] * 1e-3
    assert np.linalg.norm(tip_end - st.position) < 2e-5
    # IMU at rest: accelerometer reads g, gyro zero, tilt equal to the static pose
    assert np.linalg.norm(res.log[-1, [log_header(4).index(c) for c in ("acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2")]]) == pytest.approx(9.80665, rel=1e-4)
    assert np.max(np.abs(res.column("gyro_y_rad_s")[-10:])) < 1e-3
    assert res.column("pitch_deg")[-1] == pytest.approx(math.degrees(st.configuration[0]) * np.sign(st.position[0] or 1), abs=1e-3)
    # the move bends toward tendon 1: the tip goes to +x and pitch is positive on the way
    assert np.max(res.column("tip_x_mm")) > 10.0 and np.max(res.column("pitch_deg")) > 5.0


def test_replay_summary_figures(design, fast_result):
    s = fast_result.summary
    assert s["stops"] and s["stops"][-1]["start_s"] == pytest.approx(s["command_duration_s"], abs=0.011)
    last = s["stops"][-1]
    # the sway decays and oscillates near the servo-held first bending mode
    held = twin_modes(design)
    assert last["amplitude_after_0p5s_mm"] < last["amplitude_mm"]
    assert last["frequency_Hz"] == pytest.approx(held.modes[0].damped_frequency_Hz, rel=0.1)
    assert all(0.0 <= x <= 1.0 for x in s["slack_fraction_moving"] + s["slack_fraction_settling"] + s["slack_fraction_whole_run"])
    assert max(s["tension_peak_N"]) <= design.tension_max_N + 1e-9
    assert s["tracking_error_mm"]["plan_converged"]
    assert s["tracking_error_mm"]["max"] > 2.0  # full speed: dynamics matter
    assert s["dynamic_error_mm"]["max"] > 5 * s["model_offset_mm"]["max"]


@pytest.mark.slow
def test_slow_replay_is_quasi_static(design, plans, fast_result):
    res = replay(design, read_servo_csv(design, plans["slow"]), settle_s=0.5)
    s = res.summary
    # at 5 % of the servo limits the twin stays near its own quasi-static equilibrium (a lag of
    # some 10-30 ms from the hold and the damping remains); against the plan what is left is the
    # model difference (vertebra chain under gravity vs single arc, servo compliance)
    assert s["dynamic_error_mm"]["max"] < 0.1 * fast_result.summary["dynamic_error_mm"]["max"]
    assert abs(s["tracking_error_mm"]["max"] - s["model_offset_mm"]["max"]) <= s["dynamic_error_mm"]["max"] + 0.02
    assert s["tracking_error_mm"]["max"] < 1.0
    assert s["slack_fraction_moving"] == [0.0] * 4 and s["slack_fraction_whole_run"] == [0.0] * 4


def test_replay_slack_while_moving_is_counted_apart_from_the_settling(design, plans, fast_result):
    """At the full servo limits a tendon goes slack during the 0 -> 10 -> 0 move. The summary's
    moving fraction equals a count over the log (every step) up to the end of the motion read off
    the CSV itself (the last row whose pulse widths differ from the row before); the settle time
    does not dilute it: a replay settling 0.3 s instead of 2 s has the same moving fraction (the same
    simulation up to the end of the move) and a larger whole-run one."""
    with open(plans["fast"], newline="") as f:
        rows = list(csv.reader(f))
    us = [i for i, h in enumerate(rows[0]) if h.endswith("_us")]
    data = rows[1:]
    changed = [k for k in range(1, len(data)) if [data[k][i] for i in us] != [data[k - 1][i] for i in us]]
    move_end = float(data[changed[-1]][0])
    hdr = log_header(4)
    ten = fast_result.log[:, [hdr.index(f"tension{i + 1}_N") for i in range(4)]]
    moving = fast_result.log[:, 0] <= move_end + 1e-9
    expect_moving = np.mean(ten[moving] < design.tension_min_N, axis=0)
    s = fast_result.summary
    assert s["move_end_s"] == pytest.approx(move_end, abs=1e-12)
    assert np.max(expect_moving) > 0.2, expect_moving  # the case this test needs: a tendon slack for much of the move
    np.testing.assert_allclose(s["slack_fraction_moving"], expect_moving, rtol=0, atol=1e-15)
    np.testing.assert_allclose(s["slack_fraction_settling"], np.mean(ten[~moving] < design.tension_min_N, axis=0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(s["slack_fraction_whole_run"], np.mean(ten < design.tension_min_N, axis=0), rtol=0, atol=1e-15)
    worst = int(np.argmax(expect_moving))
    assert s["slack_fraction_whole_run"][worst] < 0.5 * s["slack_fraction_moving"][worst]  # 2 s of settling dilute the whole run
    short = replay(design, read_servo_csv(design, plans["fast"]), settle_s=0.3).summary
    assert short["slack_fraction_moving"] == s["slack_fraction_moving"]
    assert short["slack_fraction_whole_run"][worst] > s["slack_fraction_whole_run"][worst]


def test_replay_is_deterministic(design, plans, fast_result):
    again = replay(design, read_servo_csv(design, plans["fast"]), settle_s=2.0)
    assert np.array_equal(again.log, fast_result.log)


def test_blow_up_is_reported_not_reset(design, tmp_path):
    """No damping: the 1 kHz axial joint modes are unstable at 1 ms; MuJoCo would warn and reset silently."""
    d = design.replace(structural_damping_ratio=0.0, axial_stiffness_N_per_m=5e6)
    p = tmp_path / "c.csv"
    p.write_text("time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg\n0,100,90,80,90\n0.01,110,90,70,90\n", encoding="utf-8")
    with pytest.raises(SimulationError):
        replay(d, read_servo_csv(d, p), settle_s=1.0)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("theta_deg,phi_deg\n0,0\n", "line 1"),
        ("time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg\n0,90,90,90,90\n0,91,90,90,90\n", "line 3"),
        ("time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg\n0,90,90,90,90\n0.1,190,90,90,90\n", "line 3"),
        ("time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg\n0,90,90,x,90\n", "line 2"),
    ],
)
def test_bad_servo_csv_exits_2_naming_the_line(tmp_path, capsys, text, needle):
    p = tmp_path / "bad.csv"
    p.write_text(text, encoding="utf-8")
    assert main(["twin", "replay", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1


def test_cli_replay_and_modes(plans, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["twin", "replay", str(plans["fast"]), "--out", str(out), "--settle-s", "0.5", "--log-every", "10", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    stored = json.loads((out / "summary.json").read_text())
    assert printed["tracking_error_mm"] == stored["tracking_error_mm"]
    assert (out / "log.csv").exists() and (out / "sway.png").stat().st_size > 0 and (out / "tensions.png").exists()
    assert main(["twin", "modes", "--json", "--count", "3"]) == 0
    modes = json.loads(capsys.readouterr().out)["modes"]
    assert len(modes) == 3 and modes[0]["frequency_Hz"] <= modes[1]["frequency_Hz"]


def test_servo_held_equilibria_equal_twin_statics_along_a_plan(design, plans):
    """The replay summary's path solver (carried Broyden stiffness, MuJoCo's inverse-dynamics
    differences) against :func:`twin_statics` (central differences, Newton from the previous point)."""
    from cauto_opt.twin.statics import servo_held_equilibria

    cmds = read_servo_csv(design, plans["fast"])
    twin = Twin(design)
    idx = np.unique(np.linspace(0, cmds.time_s.size - 1, 12).round().astype(int))
    start = twin_statics(design, servo_angles_rad=cmds.angles_rad[0], twin=twin)
    path = servo_held_equilibria(design, cmds.angles_rad[idx], twin, q0=start.q)
    assert np.all(path.converged)
    q = start.q
    for j, k in enumerate(idx):
        ref = twin_statics(design, servo_angles_rad=cmds.angles_rad[k], twin=twin, q0=q)
        q = ref.q
        assert np.linalg.norm(path.positions[j] - ref.position) < 1e-10, f"command {k}"
    # far fewer MuJoCo evaluations than a central-difference Newton solve per point (>= 65 each)
    assert path.evaluations < 65 * idx.size


def test_slew_limited_equals_the_per_step_rate_limiter(rng):
    from cauto_opt.twin.replay import slew_limited

    for case in range(50):
        holds = rng.integers(1, 15, size=int(rng.integers(1, 40)))
        target = np.repeat(rng.uniform(0.1, 0.2, size=(holds.size, 4)), holds, axis=0)
        start, step = rng.uniform(0.1, 0.2, 4), float(rng.uniform(1e-4, 2e-2))
        expect, cur = np.empty_like(target), start.copy()
        for k in range(target.shape[0]):
            cur = cur + np.clip(target[k] - cur, -step, step)
            expect[k] = cur
        got = slew_limited(target, start, step)
        assert np.max(np.abs(got - expect)) < 1e-12, f"case {case}: holds {holds.tolist()}, start {start.tolist()}, step {step}"


def test_cli_replay_plan_samples(plans, tmp_path, capsys):
    """``--plan-samples K`` caps the plan's command instants (uniform stride plus the last); below 2 exits 2."""
    out = tmp_path / "rep"
    args = ["twin", "replay", str(plans["fast"]), "--out", str(out), "--settle-s", "0.2", "--log-every", "10", "--no-plots", "--json"]
    assert main([*args, "--plan-samples", "5"]) == 0
    s = json.loads(capsys.readouterr().out)
    commands = s["commands"]
    stride = math.ceil(commands / 5)
    assert s["tracking_error_mm"]["samples"] == len(set(range(0, commands, stride)) | {commands - 1})
    assert main([*args, "--plan-samples", "1"]) == 2
    assert "--plan-samples" in capsys.readouterr().err
