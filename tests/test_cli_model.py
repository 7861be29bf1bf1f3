"""CLI of the foundation: JSON keys, design round trip through files, exit status 2 on bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

REQUIRED_DESIGN_KEYS = {
    "backbone_length_m", "tendon_radius_m", "tendon_angles_deg", "tendon_length_min_m", "tendon_length_max_m",
    "bending_stiffness_Nm_per_rad", "axial_stiffness_N_per_m", "torsional_stiffness_Nm_per_rad", "tension_min_N",
    "tension_max_N", "spool_radius_m", "carried_mass_kg", "servo_max_velocity_rad_s", "servo_max_acceleration_rad_s2",
    "servo_max_jerk_rad_s3",
}  # fmt: skip


def cli(*args):
    return subprocess.run([sys.executable, "-m", "cauto_opt", *args], capture_output=True, text=True, timeout=120)


def test_design_json_round_trip(tmp_path):
    out = cli("design", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert REQUIRED_DESIGN_KEYS <= set(data)
    p = tmp_path / "mine.json"
    p.write_text(out.stdout)
    again = cli("design", "--design", str(p), "--json")
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout) == data


def test_fk_json():
    out = cli("fk", "--theta", "15", "--phi", "0", "--json")
    data = json.loads(out.stdout)
    np.testing.assert_allclose(data["tendon_lengths_mm"], [120.0988, 129.0, 137.9012, 129.0], atol=1e-3)
    np.testing.assert_allclose(data["position_mm"], [16.7898, 0, 127.5315], atol=1e-3)
    assert np.array(data["rotation"]).shape == (3, 3)


def test_statics_json(tmp_path):
    bare = tmp_path / "bare.json"  # weightless disks: the closed form below has no gravity term
    bare.write_text(json.dumps({"preset": "larmbot", "vertebra_mass_kg": 0.0}))
    out = cli("statics", "--design", str(bare), "--tensions", "4,0,0,0", "--payload-kg", "0", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    # closed form k_b theta = r F1 (see test_statics), k_b = 2.5 N m/rad (docs/assumptions.md)
    assert data["configuration"]["theta_deg"] == pytest.approx(np.degrees(0.034 * 4 / 2.5), rel=1e-9)
    assert set(data["configuration"]) == {"theta_deg", "phi_deg", "dl_mm", "dphi_deg"}
    assert len(data["position_mm"]) == 3
    assert data["stable"] is True and data["violations"] == ["tension_min[2]", "tension_min[3]", "tension_min[4]"]
    # default load = the design's carried mass: the revised preset stays upright and stable, with
    # less stiffness left than unloaded (gravity and the tendons' compression destabilise)
    loaded = json.loads(cli("statics", "--tensions", "2,2,2,2", "--json").stdout)
    assert loaded["payload_kg"] == pytest.approx(0.8) and loaded["stable"] is True
    assert 0.0 < loaded["relative_stiffness"] < 1.0 and loaded["configuration"]["theta_deg"] < 1e-6
    assert loaded["model"] == "constant_curvature" and len(loaded["joint_profile"]) == 8


def test_fk_flags_limit_violations():
    data = json.loads(cli("fk", "--theta", "20", "--phi", "0", "--json").stdout)
    assert data["violations"] == ["bending_angle_max", "tendon_length_min[1]", "tendon_length_max[3]"]
    assert json.loads(cli("fk", "--theta", "10", "--phi", "0", "--json").stdout)["violations"] == []


def test_workspace_json_and_plot(tmp_path):
    fig = tmp_path / "ws.svg"
    out = cli("workspace", "--json", "--plot", str(fig))
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    np.testing.assert_allclose(data["tendon_length_range_mm"], [120.10, 137.90], atol=5e-3)
    assert data["theta_max_deg"] == pytest.approx(15.0)
    assert fig.exists()


def test_human_readable_table():
    out = cli("fk", "--theta", "5", "--phi", "90")
    assert out.returncode == 0 and "tendon_lengths_mm" in out.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("design", "--design", "nope"), "--design"),
        (("statics", "--tensions", "1,2,3"), "--tensions"),
        (("statics", "--tensions", "1,2,3,4", "--wrench", "1,2"), "--wrench"),
        (("fk", "--theta", "abc", "--phi", "0"), "--theta"),
        (("workspace", "--plot", "x.pdf"), "--plot"),
        (("fk", "--theta", "500", "--phi", "0"), "--theta"),
        (("statics", "--tensions=-1,2,3,4"), "--tensions"),
        (("bench", "--design", "nope", "--select", "nothing"), "--design"),
    ],
)
def test_bad_input_exit_2_without_traceback(args, needle):
    out = cli(*args)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert needle in out.stderr


def test_non_utf8_design_file_exit_2(tmp_path):
    p = tmp_path / "bad.json"
    p.write_bytes(b"\xff\xfe\x00garbage")
    out = cli("design", "--design", str(p))
    assert out.returncode == 2 and "UTF-8" in out.stderr and "Traceback" not in out.stderr


def test_bad_design_file_exit_2(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('preset = "larmbot"\ntendon_radius_m = -0.01\n')
    out = cli("fk", "--design", str(p), "--theta", "1", "--phi", "0", "--json")
    assert out.returncode == 2 and "tendon_radius_m" in out.stderr and "Traceback" not in out.stderr
