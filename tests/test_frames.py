"""Tabular results as pandas DataFrames: each frame holds exactly the arrays of the result it was
made from (the reference: those arrays, and for a study the rows of study.sqlite read with sqlite3)."""

from __future__ import annotations

import json
import math
import sqlite3
import sys
import textwrap

import numpy as np
import pytest

from cauto_opt import PRESETS, load_design
from cauto_opt.analysis.frames import trajectory_frame, workspace_border_frame, wrench_map_frame
from cauto_opt.errors import InputError

pd = pytest.importorskip("pandas")

TINY_STUDY = """
[study]
name = "tiny"
method = "grid"

[base]
preset = "larmbot"

[[variables]]
field = "tendon_radius_m"
lower = 0.020
upper = 0.040
points = 3

[[objectives]]
metric = "theta_all_directions_rad"

[evaluation]
n_theta = 7
n_phi = 24
"""


@pytest.fixture(scope="module")
def wrench_ws():
    from cauto_opt.analysis.wrench import LoadCase, wrench_feasible_workspace

    cases = [LoadCase(payload_kg=0.8, name="0.8 kg"), LoadCase(payload_kg=5.0, name="5 kg")]
    return wrench_feasible_workspace(PRESETS["larmbot"], cases, math.radians(3.0), math.radians(30.0))


def test_wrench_map_frame_rows_are_the_grid_poses(wrench_ws):
    m = wrench_ws.map
    full = wrench_map_frame(wrench_ws, analysed_only=False)
    assert len(full) == m.theta_rad.size * m.phi_rad.size
    for i, j in [(0, 0), (3, 5), (m.theta_rad.size - 1, m.phi_rad.size - 1)]:
        row = full.iloc[i * m.phi_rad.size + j]
        assert row["theta_rad"] == m.theta_rad[i] and row["phi_rad"] == m.phi_rad[j]
        assert row["theta_deg"] == pytest.approx(math.degrees(m.theta_rad[i]))
        assert bool(row["feasible"]) == bool(m.feasible[i, j])
        assert row["binding"] == (m.binding[i, j] if m.binding is not None else "")
    np.testing.assert_array_equal(full["tension_margin_N"].to_numpy().reshape(m.feasible.shape), m.tension_margin_N)
    np.testing.assert_array_equal(full["capacity_margin_Nm"].to_numpy().reshape(m.feasible.shape), m.capacity_margin)
    np.testing.assert_array_equal(full["tension_max_N"].to_numpy().reshape(m.feasible.shape), m.tension_max_N)
    analysed = wrench_map_frame(wrench_ws)
    assert len(analysed) == int(np.count_nonzero(m.in_workspace)) and analysed["in_workspace"].all()
    assert analysed["feasible"].sum() == int(np.count_nonzero(m.feasible & m.in_workspace))
    assert set(analysed["binding"]) <= set(np.asarray(m.binding).ravel()) | {""}
    # the map itself is accepted too
    pd.testing.assert_frame_equal(wrench_map_frame(m), analysed)


def test_workspace_border_frame_is_one_row_per_direction():
    from cauto_opt.analysis.workspace import geometric_workspace

    ws = geometric_workspace(load_design("larmbot"), n_theta=5, n_phi=19)
    f = workspace_border_frame(ws)
    assert len(f) == ws.phi.size
    np.testing.assert_array_equal(f["theta_max_rad"], ws.theta_max)
    np.testing.assert_allclose(f["theta_max_deg"], np.degrees(ws.theta_max))
    np.testing.assert_allclose(f["phi_deg"], np.degrees(ws.phi))
    assert list(f["limit"]) == [lim.value for lim in ws.limit]
    np.testing.assert_allclose(f[["x_mm", "y_mm", "z_mm"]].to_numpy(), 1e3 * ws.positions[-1])


def test_trajectory_frame_is_one_row_per_sample():
    from cauto_opt.analysis.trajectory import plan_point_to_point, planning_space

    design = load_design("larmbot")
    result = plan_point_to_point(planning_space(design), [0.0, 0.0], [math.radians(6.0), math.radians(3.0)])
    tr = result.trajectory
    f = trajectory_frame(result)
    assert len(f) == tr.time_s.size
    np.testing.assert_array_equal(f["time_s"], tr.time_s)
    np.testing.assert_allclose(f["theta_deg"], np.degrees(np.hypot(tr.position[:, 0], tr.position[:, 1])))
    np.testing.assert_allclose(f["phi_deg"], np.degrees(tr.phi_rad))
    np.testing.assert_array_equal(f[["ux_rad", "uy_rad"]].to_numpy(), tr.position)
    n = design.n_tendons
    np.testing.assert_allclose(f[[f"servo{i + 1}_deg" for i in range(n)]].to_numpy(), np.degrees(tr.servo_angles_rad))
    np.testing.assert_allclose(f[[f"servo{i + 1}_rad_s" for i in range(n)]].to_numpy(), tr.servo_velocities_rad_s)
    np.testing.assert_allclose(f[[f"tendon{i + 1}_length_mm" for i in range(n)]].to_numpy(), 1e3 * tr.tendon_lengths_m)
    pd.testing.assert_frame_equal(trajectory_frame(tr), f)


def test_evaluations_frame_matches_study_sqlite(tmp_path):
    from cauto_opt.study import RunOptions, evaluations_frame, load_study, run_study
    from cauto_opt.study.runner import ProgressMode

    src = tmp_path / "tiny.toml"
    src.write_text(textwrap.dedent(TINY_STUDY))
    summary = run_study(load_study(src), RunOptions(results_dir=tmp_path / "results", workers=1,
                                                    progress=ProgressMode.NEVER, report=False))  # fmt: skip
    f = evaluations_frame(summary.directory)
    with sqlite3.connect(summary.directory / "study.sqlite") as con:
        rows = con.execute("SELECT idx, kind, status, design_values, metrics FROM evaluations ORDER BY idx").fetchall()
    assert len(f) == len(rows) == 4  # the baseline and the three grid points
    assert list(f["kind"]) == [r[1] for r in rows] == ["baseline", "sample", "sample", "sample"]
    assert list(f.columns[:6]) == ["index", "kind", "status", "message", "elapsed_s", "key"]
    for (idx, _kind, status, values, metrics), (_, row) in zip(rows, f.iterrows(), strict=True):
        assert row["index"] == idx and row["status"] == status
        for name, value in {**json.loads(values), **json.loads(metrics)}.items():
            assert row[name] == pytest.approx(value), name
    np.testing.assert_allclose(sorted(f.loc[f["kind"] == "sample", "tendon_radius_m"]), [0.020, 0.030, 0.040])
    pd.testing.assert_frame_equal(evaluations_frame(summary.directory / "study.sqlite"), f)


def test_evaluations_frame_refuses_a_directory_without_a_study(tmp_path):
    from cauto_opt.study import evaluations_frame

    with pytest.raises(InputError) as e:
        evaluations_frame(tmp_path)
    assert e.value.field == "directory" and str(tmp_path) in str(e.value) and "study.sqlite" in str(e.value)
    assert not (tmp_path / "study.sqlite").exists()  # nothing created


def test_missing_pandas_is_a_clear_import_error(monkeypatch):
    from cauto_opt.analysis.workspace import geometric_workspace

    ws = geometric_workspace(load_design("larmbot"), n_theta=3, n_phi=5)
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    with pytest.raises(ImportError, match=r"workspace_border_frame .*pandas is not installed.*pip install"):
        workspace_border_frame(ws)
