"""``cauto-opt feasible`` and ``cauto-opt map``: JSON keys, files written, bad input exits 2."""

import csv
import json
import math

import numpy as np
import pytest

from cauto_opt.analysis.wrench import LoadCase, wrench_feasibility
from cauto_opt.cli.main import main


def run_json(capsys, argv):
    rc = main(argv + ["--json"])
    out = capsys.readouterr().out
    return rc, json.loads(out)


def test_feasible_json_keys_and_values(capsys, preset):
    rc, data = run_json(capsys, ["feasible", "--theta", "12", "--phi", "40", "--payload-kg", "2", "--wrench-box", "1,1,1,0.1,0.1,0.05"])
    assert rc == 0
    assert isinstance(data["feasible"], bool) and isinstance(data["wrench_closure"], bool)
    assert isinstance(data["capacity_margin"], float)
    assert len(data["tensions_N"]) == 4 and isinstance(data["active"], list) and isinstance(data["limiting_facet"], list)
    # the CLI's default design is the preset as shipped (disks with weight)
    ref = wrench_feasibility(preset, math.radians(12), math.radians(40), LoadCase(payload_kg=2.0, wrench_box=(1, 1, 1, 0.1, 0.1, 0.05)))
    assert data["capacity_margin"] == pytest.approx(ref.capacity_margin, rel=1e-12)
    assert data["tensions_N"] == pytest.approx(list(ref.tensions_N), rel=1e-12)
    assert data["active"] == list(ref.active) and data["limiting_facet"] == list(ref.limiting_facet)
    assert data["tendon_lengths_mm"] == pytest.approx([1e3 * x for x in ref.tendon_lengths_m], rel=1e-12)


def planar_tendon_1_tension(d, theta):
    """Closed form (constant curvature, bend toward tendon 1, tendons 2-4 at F_min): tendon 1's tension.

    Tendon lengths ``l_i = ell + dl - r theta cos(alpha_i)``; potential of the carried mass
    ``m g ((ell + dl) sin(theta)/theta + c_z cos(theta))`` and of disk k at arc fraction s_k = k/N
    ``m_v g (ell + dl) sin(s_k theta)/theta``. Rows theta and dl of the equilibrium::

        k_b theta - r (F_1 - F_3) + dV/dtheta = 0,     k_c dl + sum F + dV/d(dl) = 0,

    solved by a fixed point on dl (a contraction: dl changes the lever by 0.3 %).
    """
    g, r, f0 = 9.80665, d.tendon_radius_m, d.tension_min_N
    m, cz, mv, n = d.carried_mass_kg, d.carried_com_m[2], d.vertebra_mass_kg, d.vertebra_count
    s = np.arange(1, n + 1) / n
    dl = 0.0
    for _ in range(50):
        length = d.backbone_length_m + dl
        dv_dtheta = m * g * (length * (theta * math.cos(theta) - math.sin(theta)) / theta**2 - cz * math.sin(theta))
        dv_dtheta += mv * g * length * float(np.sum((s * theta * np.cos(s * theta) - np.sin(s * theta)) / theta**2))
        dv_ddl = m * g * math.sin(theta) / theta + mv * g * float(np.sum(np.sin(s * theta))) / theta
        f1 = f0 + (d.bending_stiffness_Nm_per_rad * theta + dv_dtheta) / r
        dl = -(f1 + 3 * f0 + dv_ddl) / d.axial_stiffness_N_per_m
    return f1


def test_feasible_checks_the_stroke_and_the_bending_limit(capsys, preset):
    """Review findings: 15 deg toward tendon 1 overshortens tendon 1 (< 120 mm) at the equilibrium
    elongation; 100 deg is outside the workspace (an answer, exit 0); 180 deg is malformed (exit 2)."""
    rc, data = run_json(capsys, ["feasible", "--theta", "15", "--phi", "0"])
    assert rc == 0 and data["feasible"] is False and data["status"] == "infeasible" and data["stroke_limited"], data
    rc, data = run_json(capsys, ["feasible", "--theta", "100", "--phi", "0"])
    assert rc == 0 and data["feasible"] is False and data["status"] == "outside_workspace", data
    rc, data = run_json(capsys, ["feasible", "--theta", "14", "--phi", "0"])
    assert rc == 0 and data["feasible"] and min(data["tendon_lengths_mm"]) >= 120.0, data
    # low tensions (the IK's minimum sum of squares): the stiff backbone needs tendon 1 to pull, the
    # others stay at F_min
    assert data["active"] == ["tension_min[2]", "tension_min[3]", "tension_min[4]"], data
    assert data["tensions_N"][0] == pytest.approx(planar_tendon_1_tension(preset, math.radians(14.0)), rel=1e-9)


def test_feasible_zero_payload_and_infeasible_exit_status(capsys, design):
    rc, data = run_json(capsys, ["feasible", "--theta", "0", "--phi", "0", "--payload-kg", "0"])
    assert rc == 0 and data["feasible"]
    assert data["capacity_margin"] == pytest.approx(design.tendon_radius_m * (design.tension_max_N - design.tension_min_N))
    rc, data = run_json(capsys, ["feasible", "--theta", "15", "--phi", "0", "--payload-kg", "9"])
    assert rc == 0 and data["feasible"] is False and data["capacity_margin"] < 0
    assert data["tensions_N"] == [None] * 4  # NaN -> null: the nominal load cannot be held


@pytest.mark.parametrize(
    "argv",
    [
        ["feasible", "--theta", "nan", "--phi", "0"],
        ["feasible", "--theta", "5", "--phi", "inf"],
        ["feasible", "--theta", "5", "--phi", "0", "--wrench-box", "1,1,1,-0.1,0,0"],
        ["feasible", "--theta", "5", "--phi", "0", "--wrench-box", "1,1,1"],
        ["feasible", "--theta", "5", "--phi", "0", "--tension-min", "40", "--tension-max", "30"],
        ["feasible", "--theta", "5", "--phi", "0", "--payload-kg", "nan"],
        ["feasible", "--theta", "-5", "--phi", "0"],
        ["feasible", "--theta", "180", "--phi", "0"],
        ["map", "--out", "/proc/cauto_opt_cannot_write_here", "--theta-step", "5", "--phi-step", "30"],
        ["map", "--out", "", "--theta-step", "5", "--phi-step", "30"],
        ["map", "--out", "FILE", "--theta-step", "5", "--phi-step", "30"],
        ["map", "--out", "OUT", "--theta-step", "0"],
        ["map", "--out", "OUT", "--payload-kg", "1", "-2"],
    ],
)
def test_bad_input_exits_2_with_message(capsys, tmp_path, argv):
    (tmp_path / "f").write_text("x")
    argv = [str(tmp_path / "m") if a == "OUT" else str(tmp_path / "f") if a == "FILE" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "allowed" in err and "Traceback" not in err


def test_map_writes_csv_plots_and_summary(capsys, tmp_path):
    out = tmp_path / "maps"
    rc, data = run_json(capsys, ["map", "--payload-kg", "0.8", "5", "--wrench-box", "2,2,2,0.2,0.2,0.1", "--out", str(out)])
    assert rc == 0
    for key in ("feasible_fraction", "theta_max_all_directions_deg", "n_poses", "analysis_time_s"):
        assert key in data
    assert data["n_poses"] >= 5000 and 0 < data["feasible_fraction"] < 1
    for name in ("wrench_map.csv", "wrench_boundary.csv", "wrench_summary.json", "wrench_feasible.png",
                 "wrench_feasible.svg", "wrench_capacity_margin.png", "wrench_tension_max.svg", "wrench_tension_min.png", "wrench_binding.png", "wrench_binding.svg"):  # fmt: skip
        assert (out / name).is_file(), name
    with (out / "wrench_map.csv").open() as fh:
        assert sum(1 for _ in csv.DictReader(fh)) == data["n_poses"]
    assert json.loads((out / "wrench_summary.json").read_text())["feasible_fraction"] == data["feasible_fraction"]


def test_map_no_plots_coarse(capsys, tmp_path):
    rc, data = run_json(capsys, ["map", "--theta-step", "1", "--phi-step", "10", "--no-plots", "--out", str(tmp_path)])
    assert rc == 0 and data["n_phi"] == 36 and data["n_theta"] == 16
    assert not list(tmp_path.glob("*.png"))


def test_feasible_exact_vertices_flag(capsys):
    argv = ["feasible", "--theta", "12", "--phi", "40", "--payload-kg", "3", "--wrench-box", "2,0,1,0,0.2,0.1"]
    _, lin = run_json(capsys, argv + ["--approximate"])
    _, exact = run_json(capsys, argv + ["--exact-vertices"])
    _, default = run_json(capsys, argv)
    assert lin["load"]["vertex_model"] == "linearised" and exact["load"]["vertex_model"] == "exact"
    assert default == exact  # exact is the default
    # the approximation never prints under the README's names, and says what it is
    assert "tension_margin_N" not in lin and "capacity_margin" not in lin and "feasible" not in lin
    assert lin["approximation"].startswith("linearised") and exact["approximation"] is None
    assert exact["capacity_margin"] != lin["capacity_margin_approximate"]
    assert exact["capacity_margin"] == pytest.approx(lin["capacity_margin_approximate"], abs=0.1)


def test_feasible_says_why_in_words(capsys):
    """The README's infeasible example names the tendon and its limit in words."""
    rc, data = run_json(capsys, ["feasible", "--theta", "15", "--phi", "0"])
    assert rc == 0 and data["feasible"] is False
    assert "tendon length min, tendon 1 (120 mm)" in data["why"] and "short by about" in data["why"]
    assert data["tension_margin_exact"] is False and "an estimate" in data["why"]  # an infeasible pose's margin
    rc, data = run_json(capsys, ["feasible", "--theta", "10", "--phi", "30"])
    assert data["feasible"] is True and data["why"].startswith("held")
