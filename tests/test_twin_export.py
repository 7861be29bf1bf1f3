"""The exported MJCF opens standing: qpos0, ctrl = 0 and the keyframe hold the neutral pretensioned pose,
and its servo-angle actuators move the torso as the twin's own commands do."""

import json

import numpy as np
import pytest

from cauto_opt.cli.main import main

mujoco = pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def design():
    from cauto_opt.model.design import PRESETS

    return PRESETS["larmbot"]


@pytest.fixture(scope="module")
def exported(design, tmp_path_factory):
    """``cauto-opt twin export`` (the CLI), its JSON and the model loaded from the file."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("export") / "torso.xml"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["twin", "export", "--out", str(out), "--json"]) == 0
    return json.loads(buf.getvalue()), mujoco.MjModel.from_xml_path(str(out))


def _reference(design):
    """The neutral pose computed apart from the export: the twin's fixed-tension equilibrium with the
    default pretension (4 x tension_min_N, the trajectory commands' default) on every tendon."""
    from cauto_opt.analysis.trajectory.commands import DEFAULT_PRETENSION_PER_MIN
    from cauto_opt.twin.statics import twin_statics

    pre = DEFAULT_PRETENSION_PER_MIN * design.tension_min_N
    return pre, twin_statics(design, tensions=np.full(design.n_tendons, pre))


def _run(model, data, steps, top):
    out = np.empty((steps, 3))
    tension = np.empty((steps, model.nu))
    for i in range(steps):
        mujoco.mj_step(model, data)
        out[i] = data.xpos[top]
        tension[i] = -np.array(data.actuator_force)
    return out, tension


@pytest.mark.parametrize("start", ["default", "keyframe"])
def test_exported_model_stands_at_the_neutral_pose(design, exported, start):
    """2 s from MuJoCo's default data (qpos0, ctrl = 0: what the viewer opens) or from keyframe 0: the
    top stays within 0.1 mm of the neutral pretensioned pose and every tendon keeps the pretension.
    (Before: ctrl = 0 was clamped to the shortest length, 50 N per tendon, the torso 4.2 mm lower.)"""
    doc, m = exported
    pre, ref = _reference(design)
    d = mujoco.MjData(m)
    if start == "keyframe":
        assert m.nkey >= 1 and mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_KEY, 0) == "neutral"
        mujoco.mj_resetDataKeyframe(m, d, 0)
    assert np.all(d.ctrl == 0.0)
    top = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"disk{design.vertebra_count}")
    pos, tension = _run(m, d, 2000, top)
    dev_mm = 1e3 * np.max(np.linalg.norm(pos - ref.position, axis=1))
    print(f"{start}: largest distance from the neutral pose {dev_mm:.3g} mm, tensions {tension.min():.4g}..{tension.max():.4g} N (pretension {pre:g} N)")
    assert dev_mm < 0.1
    assert np.max(tension) < 1.05 * pre and np.min(tension) > 0.95 * pre
    assert doc["pretension_N"] == pytest.approx(pre) and doc["keyframe"] == "neutral"
    np.testing.assert_allclose(doc["neutral_position_mm"], 1e3 * ref.position, atol=1e-6)


def test_exported_kinematics_and_forces_equal_the_twin(design, exported, rng):
    """The exported model is the twin's model: at the same qpos (seeded random, printed) every body pose,
    tendon length and passive/bias force is the twin's own (so qpos keeps its meaning: 0 = unloaded
    straight), and a servo angle u from neutral gives the actuator force of the twin's tendon-length
    actuator at the length it commands, ``L_neutral - s rho u``."""
    from cauto_opt.model.servo import tendon_lengths_from_servo_angles
    from cauto_opt.twin.mjcf import build_mjcf, twin_spec

    doc, mx = exported
    mt = mujoco.MjModel.from_xml_string(build_mjcf(design, twin_spec(design)))
    dx, dt = mujoco.MjData(mx), mujoco.MjData(mt)
    neutral = np.radians(doc["neutral_servo_deg"])
    for trial in range(3):
        q = rng.normal(0.0, 0.05, mt.nq) * np.where(np.arange(mt.nq) % 4 == 3, 1e-3, 1.0)
        qd = rng.normal(0.0, 0.2, mt.nq) * np.where(np.arange(mt.nq) % 4 == 3, 1e-3, 1.0)
        u = rng.uniform(-0.3, 0.3, design.n_tendons)
        print(f"trial {trial}: q {np.round(q, 4).tolist()}, u {np.round(u, 4).tolist()}")
        for d, qpos in ((dx, q), (dt, q)):
            d.qpos[:], d.qvel[:] = qpos, qd
        dx.ctrl[:] = u
        dt.ctrl[:] = tendon_lengths_from_servo_angles(design, neutral + u)
        mujoco.mj_forward(mx, dx)
        mujoco.mj_forward(mt, dt)
        np.testing.assert_allclose(dx.xpos, dt.xpos, atol=1e-14)
        np.testing.assert_allclose(dx.xmat, dt.xmat, atol=1e-14)
        np.testing.assert_allclose(dx.ten_length, dt.ten_length, atol=1e-14)
        np.testing.assert_allclose(dx.qfrc_passive, dt.qfrc_passive, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(dx.qfrc_bias, dt.qfrc_bias, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(dx.actuator_force, dt.actuator_force, atol=1e-9)
    d = mujoco.MjData(mx)
    d.qpos[:] = 0.0  # the unloaded straight torso: tendons at the neutral length
    mujoco.mj_forward(mx, d)
    np.testing.assert_allclose(d.ten_length, design.backbone_length_m, rtol=1e-12)


def test_servo_angle_actuators_move_the_torso_like_the_replay(design, exported):
    """A held bend command (neutral, then tendon 1 wound 8 deg and tendon 3 unwound 8 deg at 0.05 s): the
    exported model stepped with ctrl = angle - neutral follows the twin's replay of the same servo
    commands (no slew: the set points jump) step by step."""
    from cauto_opt.twin.replay import ServoCommands, replay

    doc, m = exported
    neutral = np.radians(doc["neutral_servo_deg"])
    bend = neutral + np.radians([8.0, 0.0, -8.0, 0.0])
    cmds = ServoCommands(time_s=np.array([0.0, 0.05]), angles_rad=np.vstack([neutral, bend]))
    res = replay(design, cmds, settle_s=0.4, slew=False, plan_max_samples=2)
    tip = np.column_stack([res.column(c) for c in ("tip_x_mm", "tip_y_mm", "tip_z_mm")]) * 1e-3
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "imu")
    mujoco.mj_forward(m, d)
    ours = [np.array(d.site_xpos[site])]
    dt = m.opt.timestep
    for i in range(tip.shape[0] - 1):
        d.ctrl[:] = (bend if i * dt >= 0.05 - 1e-9 else neutral) - neutral
        mujoco.mj_step(m, d)
        mujoco.mj_kinematics(m, d)  # mj_step leaves the positions of the step's start: those of the new state
        ours.append(np.array(d.site_xpos[site]))
    ours = np.array(ours)
    moved_mm = 1e3 * np.max(np.linalg.norm(tip - tip[0], axis=1))
    diff_mm = 1e3 * np.max(np.linalg.norm(ours - tip, axis=1))
    print(f"the replay moves the tip {moved_mm:.2f} mm; the exported model differs by at most {diff_mm:.3g} mm")
    assert moved_mm > 5.0
    assert diff_mm < 1e-6
