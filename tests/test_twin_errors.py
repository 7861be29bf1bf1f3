"""MuJoCo twin: error maps of the project's models against the twin."""

import csv
import json
import math

import numpy as np
import pytest

from cauto_opt.cli.main import main
from cauto_opt.model.registry import MODEL_REGISTRY
from cauto_opt.twin.error_maps import error_map, error_map_columns, write_error_map_csv

NO_G = (0.0, 0.0, 0.0)

COLUMNS = [
    "payload_kg", "theta_deg", "phi_deg", "held", "binding",
    "tension1_N", "tension2_N", "tension3_N", "tension4_N",
    "twin_x_mm", "twin_y_mm", "twin_z_mm", "twin_theta_deg", "twin_phi_deg", "twin_stable", "twin_converged",
    # then three columns per registered model, in the registry's order (every model is compared)
    *[f"{m}_{c}" for m in MODEL_REGISTRY for c in ("tip_error_mm", "orientation_error_deg", "converged")],
]  # fmt: skip


def _rc(argv):
    """Exit status of the CLI, argparse's own errors (SystemExit) included."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


@pytest.fixture(scope="module")
def design():
    from cauto_opt.model.design import PRESETS

    return PRESETS["larmbot"]


@pytest.fixture(scope="module")
def emap(design):
    """The default map: N = 8, payloads 0 and 0.8 kg, theta 2.5..15 deg, phi every 30 deg."""
    return error_map(design)


def test_csv_columns_and_rows(emap, tmp_path):
    assert error_map_columns(4) == COLUMNS
    path = write_error_map_csv(tmp_path / "map.csv", emap)
    rows = list(csv.DictReader(path.open(encoding="utf-8")))
    assert list(rows[0]) == COLUMNS
    assert len(rows) == 2 * 6 * 12
    assert {float(r["payload_kg"]) for r in rows} == {0.0, 0.8}
    held = [r for r in rows if r["held"] == "1"]
    not_held = [r for r in rows if r["held"] == "0"]
    assert len(held) + len(not_held) == len(rows) and held
    for r in held:
        assert r["binding"] == "" and r["twin_converged"] == "1" and r["twin_stable"] == "1"
        assert min(float(r[f"tension{i}_N"]) for i in range(1, 5)) >= 0.5 - 1e-9  # tension_min_N
        # the twin reaches nearly the pose the (single-arc) inverse statics asked for: 0.1-1.4 % more
        assert float(r["twin_theta_deg"]) == pytest.approx(float(r["theta_deg"]), rel=0.02)
    # at the full 15 deg straight toward a tendon, its length limit binds: kept, named, no errors
    assert not_held and all(r["theta_deg"] == "15" and float(r["phi_deg"]) % 90 == 0 for r in not_held)
    for r in not_held:
        assert r["binding"].startswith("tendon_length_min[")
        assert r["vertebrae_tip_error_mm"] == "" and r["constant_curvature_tip_error_mm"] == ""


def test_vertebrae_model_equals_twin(emap):
    """Same mechanics: <= 0.01 mm at every grid point; in the tendon planes exact.

    Out of the tendon planes the twin's joint is a pair of hinges, the model's a bending vector; the
    hinge order alternates along the chain so the second-order twist ``+-a b / 2`` of each pair
    cancels (mjcf docstring). What is left is third order in theta (the 15 deg error is 2^3 times the
    7.5 deg one): 0.0069 mm at 15 deg with 0.8 kg, N = 8 (before the alternation 0.017 mm).
    """
    v = emap.tip_error_mm["vertebrae"]
    h = emap.held
    assert np.all(np.isfinite(v[h])) and np.all(emap.model_converged["vertebrae"][h])
    in_plane = np.isclose(np.mod(emap.phi_deg, 90.0), 0.0)
    assert np.all(v[:, :, in_plane][h[:, :, in_plane]] < 1e-6)
    worst = float(np.nanmax(v))
    print(f"worst twin vs vertebrae on the default grid: {worst:.3g} mm")
    assert worst <= 0.01
    i75, i15 = list(emap.theta_deg).index(7.5), list(emap.theta_deg).index(15.0)
    ratio = np.nanmax(v[:, i15], axis=1) / np.nanmax(v[:, i75], axis=1)
    np.testing.assert_allclose(ratio, 8.0, rtol=0.1)


def test_vertebrae_within_0p01_mm_at_every_grid_point_at_n16(design, monkeypatch):
    """The twin and the vertebrae model at N = 16 agree as at N = 8 (0.01 mm at every held point).

    The inverse statics only picks the grid's tensions (the same SQP, run in CasADi's virtual
    machine instead of compiled: the compiled solver of a 16-vertebra design is a very large C
    source that takes minutes to compile, and test_ik covers the compiled path); the comparison,
    the twin and the model under test are the same as by default, the other models are left out."""
    import cauto_opt.analysis.ik as ik
    from cauto_opt.analysis.ik import Method

    default_solver = ik.ik_solver
    monkeypatch.setattr(ik, "ik_solver", lambda d, *a, **k: default_solver(d, *a, **{**k, "method": Method.SQP}))
    # only the vertebrae model is compared (each model is compared on its own, after the twin)
    fine = error_map(design.replace(vertebra_count=16), theta_step_deg=5.0, phi_step_deg=30.0, models=("vertebrae",))
    assert fine.held.sum() > 0.8 * fine.held.size  # the grid is held (all but about 15 deg straight toward a tendon)
    v = fine.tip_error_mm["vertebrae"]
    assert np.all(np.isfinite(v[fine.held]))
    assert np.max(v[fine.held]) <= 0.01


def test_constant_curvature_error_shrinks_with_n_under_tendon_loads(design):
    """Tendon loads alone (no gravity): the single arc is the limit of the chain, error ~ 1/N^2."""
    err = {}
    for n in (4, 8, 16):
        m = error_map(design.replace(vertebra_count=n), payloads_kg=[0.0], theta_step_deg=5.0, phi_step_deg=45.0, gravity_m_s2=NO_G)
        assert not m.gravity and np.all(m.twin_converged[m.held])
        err[n] = m.tip_error_mm["constant_curvature"][m.held]
    assert np.all(err[8] < err[4]) and np.all(err[16] < err[8])  # at every held grid point
    for a, b in ((4, 8), (8, 16)):
        assert 3.0 < np.max(err[a]) / np.max(err[b]) < 5.0


def test_cli_errors_writes_map(tmp_path, capsys):
    out = tmp_path / "maps"
    rc = main(["twin", "errors", "--out", str(out), "--theta-step", "5", "--phi-step", "90", "--payload-kg", "0", "0.8", "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    for name in ("error_map.csv", "summary.json", "tip_error.png", "tip_error.svg", "orientation_error.png", "orientation_error.svg"):
        assert (out / name).stat().st_size > 0
    header = next(csv.reader((out / "error_map.csv").open(encoding="utf-8")))
    assert header == COLUMNS
    assert data["points"] == 2 * 3 * 4 and data["held_points"] == 2 * 2 * 4  # 15 deg toward a tendon is not held
    assert [p["payload_kg"] for p in data["payloads"]] == [0.0, 0.8]
    cc = data["payloads"][1]["models"]["constant_curvature"]
    assert cc["tip_error_max_mm"] > data["payloads"][1]["models"]["vertebrae"]["tip_error_max_mm"]
    assert math.isfinite(cc["orientation_error_max_deg"])
    # an existing directory is fine (rerun)
    assert main(["twin", "errors", "--out", str(out), "--theta-step", "15", "--phi-step", "360", "--payload-kg", "0", "--no-plots"]) == 0


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--theta-step", "0"], "--theta-step"),
        (["--theta-step", "20"], "--theta-step"),
        (["--theta-step", "nan"], "--theta-step"),
        (["--phi-step", "-30"], "--phi-step"),
        (["--phi-step", "400"], "--phi-step"),
        (["--payload-kg", "0", "-1"], "--payload-kg"),
        (["--payload-kg", "2e4"], "--payload-kg"),
        (["--vertebrae", "0"], "--vertebrae"),
        (["--theta-step", "0.001", "--phi-step", "0.01"], "grid points"),
    ],
)
def test_bad_options_exit_2_naming_them(tmp_path, capsys, argv, needle):
    assert _rc(["twin", "errors", "--out", str(tmp_path / "o"), *argv]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before anything is created


def test_out_must_be_a_directory(tmp_path, capsys):
    f = tmp_path / "file.csv"
    f.write_text("x\n")
    assert _rc(["twin", "errors", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err
    assert _rc(["twin", "errors", "--out="]) == 2
    assert "--out" in capsys.readouterr().err
