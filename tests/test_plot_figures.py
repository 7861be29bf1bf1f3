"""Plot functions outside the report return matplotlib Figures (``*_figure``) that hold the data
they were given, write nothing, and the file-writing ``plot_*`` functions keep writing the file
and returning its path.

Reference: the arrays passed in (each line of a figure is compared with the array it draws).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.figure import Figure

from cauto_opt import load_design


@pytest.fixture(scope="module")
def design():
    return load_design("larmbot")


@pytest.fixture(scope="module")
def trajectory(design):
    from cauto_opt.analysis.trajectory import plan_point_to_point, planning_space

    return plan_point_to_point(planning_space(design), [0.0, 0.0], [np.radians(8.0), 0.0]).trajectory


def _lines(ax):
    return [line.get_ydata() for line in ax.get_lines() if np.size(line.get_xdata()) > 2]


def test_trajectory_figure_draws_the_samples_and_writes_nothing(trajectory, tmp_path, monkeypatch):
    from cauto_opt.analysis.trajectory.plot import plot_trajectory, trajectory_figure

    monkeypatch.chdir(tmp_path)
    fig = trajectory_figure(trajectory, "a title")
    assert isinstance(fig, Figure) and len(fig.axes) == 6
    assert list(tmp_path.iterdir()) == []
    np.testing.assert_allclose(_lines(fig.axes[0])[0], np.degrees(trajectory.theta_rad))
    np.testing.assert_allclose(_lines(fig.axes[1])[0], np.degrees(trajectory.phi_rad))
    servo = np.array(_lines(fig.axes[2])).T
    np.testing.assert_allclose(servo, np.degrees(trajectory.servo_angles_rad))
    assert fig.axes[0].get_title() == "a title"
    out = plot_trajectory(trajectory, tmp_path / "t.png")
    assert out == tmp_path / "t.png" and out.stat().st_size > 1000


def test_workspace_figure_draws_the_border(design, tmp_path, monkeypatch):
    from cauto_opt.analysis.workspace import geometric_workspace
    from cauto_opt.analysis.workspace_plot import plot_workspace, workspace_figure

    monkeypatch.chdir(tmp_path)
    ws = geometric_workspace(design, n_theta=7, n_phi=13)
    fig = workspace_figure(ws, title="ws")
    assert isinstance(fig, Figure) and len(fig.axes) >= 2
    assert list(tmp_path.iterdir()) == []
    border = fig.axes[1].get_lines()[0]
    np.testing.assert_allclose(border.get_xdata(), 1e3 * ws.positions[-1, :, 0])
    np.testing.assert_allclose(border.get_ydata(), 1e3 * ws.positions[-1, :, 1])
    out = plot_workspace(ws, tmp_path / "w.svg")
    assert out == tmp_path / "w.svg" and "<svg" in out.read_text()[:500]


def test_replay_figures_draw_the_log_columns(design, tmp_path, monkeypatch):
    from cauto_opt.twin.replay import ReplayResult, log_header, plot_replay, replay_figures

    monkeypatch.chdir(tmp_path)
    hdr = log_header(4)
    rng = np.random.default_rng(3)
    log = rng.normal(size=(50, len(hdr)))
    log[:, 0] = np.arange(50) * 1e-3
    res = ReplayResult(log=log, summary={"stops": [{"start_s": 0.02}]}, n_tendons=4)
    figs = replay_figures(res, design)
    assert set(figs) == {"sway", "tensions"} and all(isinstance(f, Figure) for f in figs.values())
    assert list(tmp_path.iterdir()) == []
    np.testing.assert_allclose(_lines(figs["sway"].axes[0])[0], res.column("tip_x_mm"))
    np.testing.assert_allclose(_lines(figs["sway"].axes[1])[1], res.column("pitch_deg"))
    tensions = np.array(_lines(figs["tensions"].axes[0])[:4]).T
    np.testing.assert_allclose(tensions, log[:, [hdr.index(f"tension{i}_N") for i in range(1, 5)]])
    paths = plot_replay(res, design, tmp_path)
    assert paths == [tmp_path / "sway.png", tmp_path / "tensions.png"] and all(p.stat().st_size > 1000 for p in paths)


@pytest.mark.parametrize("use_tensions", [False, True])
def test_residuals_figure_draws_each_hold(use_tensions, tmp_path, monkeypatch):
    from cauto_opt.calibration.plot import plot_residuals, residuals_figure

    monkeypatch.chdir(tmp_path)
    rng = np.random.default_rng(5)
    n_holds = 6
    rms = {"imu_deg": 0.1, "tension_N": 0.2}
    result = SimpleNamespace(
        problem=SimpleNamespace(use_tensions=use_tensions, n_holds=n_holds),
        residual_before=rng.normal(size=(7, n_holds)), residual_after=1e-2 * rng.normal(size=(7, n_holds)),
        report={"residual_rms_before": rms, "residual_rms_after": rms},
    )
    fig = residuals_figure(result)
    assert isinstance(fig, Figure) and len(fig.axes) == (2 if use_tensions else 1)
    assert list(tmp_path.iterdir()) == []
    imu_before = fig.axes[0].get_lines()[0].get_ydata()
    np.testing.assert_allclose(imu_before, np.degrees(np.linalg.norm(result.residual_before[:3], axis=0)) + 1e-6)
    if use_tensions:
        tension_after = fig.axes[1].get_lines()[1].get_ydata()
        np.testing.assert_allclose(tension_after, np.sqrt(np.mean(result.residual_after[3:] ** 2, axis=0)) + 1e-6)
    out = plot_residuals(result, tmp_path / "r.png")
    assert out == tmp_path / "r.png" and out.stat().st_size > 1000


@pytest.fixture(scope="module")
def wrench_ws():
    import math

    from cauto_opt.analysis.wrench import LoadCase, wrench_feasible_workspace

    cases = [LoadCase(payload_kg=0.8, name="0.8 kg"), LoadCase(payload_kg=5.0, name="5 kg")]
    return wrench_feasible_workspace(load_design("larmbot"), cases, math.radians(3.0), math.radians(30.0))


def test_wrench_map_figures_draw_the_map_values(wrench_ws, tmp_path, monkeypatch):
    from cauto_opt.analysis.wrench.plots import MapQuantity, plot_wrench_maps, wrench_map_figures

    monkeypatch.chdir(tmp_path)
    m = wrench_ws.map
    figs = wrench_map_figures(wrench_ws, title="t: ")
    assert set(figs) == set(MapQuantity) and all(isinstance(f, Figure) for f in figs.values())
    assert list(tmp_path.iterdir()) == []
    expected = {MapQuantity.FEASIBLE: m.feasible.astype(float), MapQuantity.CAPACITY_MARGIN: m.capacity_margin,
                MapQuantity.TENSION_MAX: m.tension_max_N, MapQuantity.TENSION_MIN: m.tension_min_N}  # fmt: skip
    for q, fig in figs.items():
        mesh = fig.axes[0].collections[0]
        drawn = np.ma.filled(np.ma.asarray(mesh.get_array(), dtype=float), np.nan).reshape(m.feasible.shape)
        want = np.where(m.in_workspace & np.isfinite(expected[q]), expected[q], np.nan)
        np.testing.assert_array_equal(drawn, want, err_msg=q.value)
        dashed = next(line for line in fig.axes[0].get_lines() if line.get_label() == "wrench-feasible boundary")
        np.testing.assert_allclose(dashed.get_ydata()[:-1], np.degrees(wrench_ws.theta_feasible_per_direction_rad))
    paths = plot_wrench_maps(wrench_ws, tmp_path)
    assert sorted(p.name for p in paths) == sorted(f"wrench_{q.value}{e}" for q in MapQuantity for e in (".png", ".svg"))


def test_binding_and_comparison_figures(wrench_ws, tmp_path, monkeypatch):
    from cauto_opt.analysis.wrench.plots import (
        MapQuantity,
        binding_limits_figure,
        plot_binding_limits,
        plot_wrench_map_comparison,
        wrench_map_comparison_figure,
    )

    monkeypatch.chdir(tmp_path)
    fig = binding_limits_figure(wrench_ws)
    assert isinstance(fig, Figure) and fig.axes and fig.axes[0].name == "polar"
    drawn = np.concatenate([c.get_offsets()[:, 1] for c in fig.axes[0].collections])
    assert set(np.round(drawn, 9)) <= set(np.round(np.degrees(wrench_ws.theta_feasible_per_direction_rad), 9))
    assert drawn.size == len(wrench_ws.binding_per_direction)
    comparison = wrench_map_comparison_figure([("a", wrench_ws), ("b", wrench_ws)], [MapQuantity.TENSION_MAX])
    assert len([ax for ax in comparison.axes if ax.name == "polar"]) == 3  # a, b and their difference
    diff = np.ma.filled(np.ma.asarray(comparison.axes[2].collections[0].get_array(), dtype=float), np.nan)
    assert np.nanmax(np.abs(diff)) == 0.0  # a map minus itself
    assert list(tmp_path.iterdir()) == []
    assert [p.name for p in plot_binding_limits(wrench_ws, tmp_path)] == ["wrench_binding.png", "wrench_binding.svg"]
    out = plot_wrench_map_comparison([("a", wrench_ws)], [MapQuantity.FEASIBLE], tmp_path / "cmp.png")
    assert [p.name for p in out] == ["cmp.png", "cmp.svg"] and all(p.stat().st_size > 1000 for p in out)


def test_error_map_figures_draw_each_model_and_payload(tmp_path, monkeypatch):
    from cauto_opt.twin.error_maps import error_map, error_map_figures, plot_error_map

    monkeypatch.chdir(tmp_path)
    emap = error_map(load_design("larmbot"), payloads_kg=[0.0], theta_step_deg=7.5, phi_step_deg=90.0)
    figs = error_map_figures(emap)
    assert set(figs) == {"tip_error", "orientation_error"} and all(isinstance(f, Figure) for f in figs.values())
    assert list(tmp_path.iterdir()) == []
    for r, model in enumerate(emap.models):
        ax = [a for a in figs["tip_error"].axes if a.name == "polar"][r]
        held = emap.held[0]
        np.testing.assert_allclose(ax.collections[0].get_array(), emap.tip_error_mm[model][0][held])
    paths = plot_error_map(emap, tmp_path, formats=("png",))
    assert [p.name for p in paths] == ["tip_error.png", "orientation_error.png"]
