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
