"""``cauto-opt ik``: JSON keys, infeasible answers, malformed requests."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cauto_opt.analysis.ik import BendingTarget, inverse_statics
from cauto_opt.cli.main import main
from cauto_opt.model.statics import Load

KEYS = {"configuration", "tensions_N", "tendon_lengths_mm", "servo_angles_deg", "status", "binding"}


def run_json(capsys, *argv):
    rc = main(["ik", *argv, "--json"])
    out = capsys.readouterr().out
    return rc, json.loads(out)


def test_json_document_matches_the_library(preset, capsys):
    rc, doc = run_json(capsys, "--theta", "8", "--phi", "45", "--payload-kg", "0.5", "--base-tilt-deg", "2,-1",
                       "--wrench", "0.1,0,-1,0,0.01,0")  # fmt: skip
    assert rc == 0
    assert KEYS <= set(doc)
    assert set(doc["configuration"]) == {"theta_deg", "phi_deg", "dl_mm", "dphi_deg"}
    assert doc["status"] == "ok" and doc["binding"] == []
    for key in ("tensions_N", "tendon_lengths_mm", "servo_angles_deg"):
        assert len(doc[key]) == 4
    load = Load.from_design(preset, 0.5, (math.radians(2), math.radians(-1)), [0.1, 0, -1, 0, 0.01, 0])
    r = inverse_statics(preset, BendingTarget(math.radians(8), math.radians(45)), load)
    assert np.allclose(doc["tensions_N"], r.tensions_N, atol=1e-12)
    assert np.allclose(doc["tendon_lengths_mm"], r.tendon_lengths_m * 1e3, atol=1e-12)
    assert np.allclose(doc["servo_angles_deg"], np.degrees(r.servo_angles_rad), atol=1e-12)
    assert doc["configuration"]["theta_deg"] == pytest.approx(8.0, abs=1e-9)
    assert doc["configuration"]["dl_mm"] == pytest.approx(r.configuration[2] * 1e3, abs=1e-12)


def disk_weight_moment(design, theta, dl):
    """m_v g sum_k dz_k/dtheta of the vertebra disks on the arc (disk k at s = k/N: arc of length
    s (ell + dl) bent by s theta, z_k = s (ell + dl) sin(s theta) / (s theta))."""
    n, length, out = design.vertebra_count, design.backbone_length_m + dl, 0.0
    for k in range(1, n + 1):
        s, t = k / n, k / n * theta
        out += s * s * length * (t * math.cos(t) - math.sin(t)) / t**2
    return design.vertebra_mass_kg * 9.80665 * out


def test_zero_payload_means_no_gravity_load(preset, capsys):
    """Bending toward tendon 1 (phi = 0): moment balance F_1 - F_3 = (k_b theta + m g dz_c/dtheta +
    disks) / r, z_c = (ell + dl) sin(theta)/theta + h cos(theta) (see test_ik.py). With
    ``--payload-kg 0`` the carried mass drops out (the disks keep their weight); with the default
    0.8 kg its moment lowers the pull. The revised preset is stiff enough that tendon 1 pulls in
    both cases."""
    _, with_mass = run_json(capsys, "--theta", "10", "--phi", "0")
    _, without = run_json(capsys, "--theta", "10", "--phi", "0", "--payload-kg", "0")
    theta, r_t, h = math.radians(10.0), preset.tendon_radius_m, preset.carried_com_m[2]
    for doc, mass in ((without, 0.0), (with_mass, preset.carried_mass_kg)):
        assert int(np.argmax(doc["tensions_N"])) == 0
        f = doc["tensions_N"]
        dl = doc["configuration"]["dl_mm"] * 1e-3
        length = preset.backbone_length_m + dl
        dz = length * (theta * math.cos(theta) - math.sin(theta)) / theta**2 - h * math.sin(theta)
        moment = preset.bending_stiffness_Nm_per_rad * theta + mass * 9.80665 * dz + disk_weight_moment(preset, theta, dl)
        assert f[0] - f[2] == pytest.approx(moment / r_t, abs=1e-9), (mass, f)
    assert with_mass["tensions_N"][0] - with_mass["tensions_N"][2] < without["tensions_N"][0] - without["tensions_N"][2]


def test_infeasible_target_is_an_answer(capsys):
    rc, doc = run_json(capsys, "--theta", "20", "--phi", "10")
    assert rc == 0
    assert doc["status"] == "infeasible"
    assert "bending_angle_max" in doc["binding"]
    assert doc["tensions_N"] == [None] * 4  # nothing is clamped silently
    rc, near = run_json(capsys, "--theta", "20", "--phi", "10", "--nearest")
    assert rc == 0 and near["status"] == "infeasible" and near["nearest"] is True
    assert near["configuration"]["theta_deg"] <= 15.0 + 1e-6


@pytest.mark.parametrize(
    "argv",
    [
        ["--theta", "abc", "--phi", "0"],
        ["--theta", "5"],
        ["--theta", "5", "--phi", "0", "--objective", "nope"],
        ["--theta", "5", "--phi", "0", "--payload-kg", "-1"],
        ["--theta", "5", "--phi", "0", "--wrench", "1,2,3"],
        ["--theta", "5", "--phi", "0", "--base-tilt-deg", "x,1"],
        ["--theta", "5", "--phi", "0", "--objective", "pretension"],
        ["--theta", "5", "--phi", "0", "--imu-deg", "1,2"],
        ["--forward-servo-deg", "250,90,90,-60"],
        ["--forward-servo-deg", "90,90,90,nan"],
        ["--forward-lengths-mm", "101,129,129,129"],
        ["--forward-lengths-mm", "129,129,nan,129"],
    ],
)
def test_malformed_request_exits_2(argv, capsys):
    try:
        rc = main(["ik", *argv, "--json"])
    except SystemExit as e:  # argparse's own usage errors
        rc = e.code
    captured = capsys.readouterr()
    assert rc == 2, captured.err
    assert captured.out == ""
    assert "error" in captured.err


def test_malformed_request_prints_no_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "cauto_opt", "ik", "--theta", "5", "--phi", "0", "--wrench", "1,2", "--json"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and proc.stdout == ""


def test_other_targets_and_objectives(capsys):
    rc, doc = run_json(capsys, "--imu-deg", "3,-2")
    assert rc == 0 and doc["status"] == "ok"
    rc, doc = run_json(capsys, "--theta", "6", "--phi", "100", "--objective", "pretension", "--pretension", "5")
    assert rc == 0 and doc["status"] == "ok"
    rc, doc = run_json(capsys, "--theta", "6", "--phi", "100", "--objective", "min_max_tension")
    assert rc == 0 and doc["status"] == "ok"


def test_forward_servo_command_returns_the_ik_target(capsys):
    """IK servo angles fed back through ``--forward-servo-deg`` give the target (round trip via the CLI)."""
    _, ik = run_json(capsys, "--theta", "7", "--phi", "200")
    angles = ",".join(repr(a) for a in ik["servo_angles_deg"])
    rc, fw = run_json(capsys, "--forward-servo-deg", angles)
    assert rc == 0 and fw["status"] == "ok" and fw["stable"] is True and fw["binding"] == []
    assert fw["configuration"]["theta_deg"] == pytest.approx(7.0, abs=1e-7)
    assert fw["configuration"]["phi_deg"] == pytest.approx(200.0, abs=1e-7)
    assert np.allclose(fw["tendon_lengths_mm"], ik["tendon_lengths_mm"], atol=1e-9)
    assert main(["ik", "--forward-servo-deg", angles, "--theta", "3", "--phi", "0"]) == 2
    capsys.readouterr()


@pytest.mark.parametrize(
    ("option", "value", "allowed"),
    [
        ("--forward-servo-deg", "250,90,90,-60", "[0, 180] deg"),
        ("--forward-servo-deg", "90,90,180.001,90", "[0, 180] deg"),
        ("--forward-lengths-mm", "101,129,129,129", "L1 in [113.2920, 144.7080]"),
    ],
)
def test_forward_command_outside_the_servo_range_names_option_value_and_range(option, value, allowed, capsys):
    """Review: ``--forward-servo-deg 250,90,90,-60`` printed status ok with 342 N; now exit 2."""
    rc = main(["ik", option, value, "--json"])
    captured = capsys.readouterr()
    assert rc == 2 and captured.out == "", (option, value, captured)
    assert option in captured.err and value in captured.err and allowed in captured.err, captured.err


def test_forward_command_beyond_the_design_limits_is_limits_violated(preset, capsys):
    """Servo 1 wound and servo 4 unwound by 90 deg (tendon 1 15.7 mm shorter than neutral, l_min is
    9 mm below; tendon 4 15.7 mm longer, slack). The shipped tendons and servos are elastic: every
    taut tendon is stretched by c F beyond its commanded length."""
    from cauto_opt.model.servo import tendon_lengths_from_servo_angles

    rc, doc = run_json(capsys, "--forward-servo-deg", "180,90,90,0")
    assert rc == 0
    assert doc["status"] == "limits_violated", doc
    assert "tendon_length_min[1]" in doc["binding"], doc["binding"]
    assert doc["slack"][3] is True and doc["slack"][0] is False
    cmd = tendon_lengths_from_servo_angles(preset, np.radians([180.0, 90.0, 90.0, 0.0]))
    # tendon with spool and the servo loop in series: c = 1/k_s + rho^2/k_servo
    compliance = 1.0 / preset.tendon_stiffness_N_per_m + preset.spool_radius_m**2 / preset.servo_stiffness_Nm_per_rad
    for i in range(4):
        stretch = doc["tendon_lengths_mm"][i] * 1e-3 - cmd[i]
        if doc["slack"][i]:
            assert stretch <= 1e-12
        else:
            assert stretch == pytest.approx(doc["tensions_N"][i] * compliance, rel=1e-9, abs=1e-13)
    assert max(doc["tensions_N"]) > preset.tension_max_N
    assert any(f"tension_max[{i + 1}]" in doc["binding"] for i, f in enumerate(doc["tensions_N"]) if f > preset.tension_max_N)
    if doc["configuration"]["theta_deg"] > preset.bending_angle_max_deg:
        assert "bending_angle_max" in doc["binding"]
    rc, ok = run_json(capsys, "--forward-servo-deg", "90,90,90,90")
    assert rc == 0 and ok["status"] == "ok" and ok["binding"] == [] and ok["stable"] is True
