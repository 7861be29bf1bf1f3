"""Geometric workspace: closed-form bending limits, area by independent quadrature, figure output."""

import numpy as np
import pytest
from scipy.integrate import quad

from cauto_opt.analysis.workspace import Limit, geometric_workspace, theta_max_per_direction
from cauto_opt.analysis.workspace_plot import plot_workspace
from cauto_opt.errors import InputError
from cauto_opt.model.kinematics import tendon_lengths_from_configuration


def test_preset_limited_by_bending_angle(design):
    ws = geometric_workspace(design)
    # tendon limits alone would allow (ell - l_min)/r = 9/34 rad = 15.17 deg > 15 deg (Table 2, inferred)
    assert ws.theta_max_deg == pytest.approx(15.0, abs=1e-12)
    assert set(ws.limit) == {Limit.BENDING_ANGLE}
    np.testing.assert_allclose(ws.tendon_length_range_m, (0.12010, 0.13790), atol=5e-6)


def test_tendon_limited_closed_form(design):
    d = design.replace(tendon_length_min_m=0.125, tendon_length_max_m=0.131, bending_angle_max_deg=30.0)
    phi = np.array([0.0, np.pi / 4, np.pi / 2, np.pi])
    th = theta_max_per_direction(d, phi)
    r = d.tendon_radius_m
    # phi = 0: tendon 3 lengthens by theta r, limit 2 mm; tendon 1 shortens, limit 4 mm -> 2 mm binds
    assert th[0] == pytest.approx(0.002 / r, rel=1e-12)
    # phi = 45 deg: tendons 3, 4 lengthen by theta r cos 45
    assert th[1] == pytest.approx(0.002 / (r * np.cos(np.pi / 4)), rel=1e-12)
    # at the limit, some tendon touches a bound and none is violated
    q = np.stack([th, phi, 0 * th, 0 * th], -1)
    l = tendon_lengths_from_configuration(d, q)
    assert np.all(l <= d.tendon_length_max_m + 1e-15) and np.all(l >= d.tendon_length_min_m - 1e-15)
    assert np.allclose(np.max(l, axis=1), d.tendon_length_max_m, atol=1e-15)
    ws = geometric_workspace(d, n_phi=9)
    assert Limit.TENDON_MAX in ws.limit


def test_surface_area_matches_quadrature(design):
    # surface of revolution: area = 2 pi int rho(theta) |dp/dtheta| dtheta with the meridian of Eq. 1
    L, tm = design.backbone_length_m, design.bending_angle_max_rad
    rho = lambda t: L * (1 - np.cos(t)) / t  # noqa: E731
    dx = lambda t: L * (t * np.sin(t) - (1 - np.cos(t))) / t**2  # noqa: E731
    dz = lambda t: L * (t * np.cos(t) - np.sin(t)) / t**2  # noqa: E731
    exact = 2 * np.pi * quad(lambda t: rho(t) * np.hypot(dx(t), dz(t)), 1e-9, tm)[0]
    coarse = geometric_workspace(design, n_theta=31, n_phi=181).surface_area_m2
    fine = geometric_workspace(design, n_theta=121, n_phi=721).surface_area_m2
    assert abs(fine - exact) < abs(coarse - exact)
    assert fine == pytest.approx(exact, rel=1e-4)


def test_reach_radius_closed_form(design):
    ws = geometric_workspace(design)
    L, tm = design.backbone_length_m, design.bending_angle_max_rad
    assert ws.reach_radius_m == pytest.approx(L * (1 - np.cos(tm)) / tm, rel=1e-12)
    assert ws.orientation_cone_deg == pytest.approx((15.0, 15.0))


@pytest.mark.parametrize("ext", [".png", ".svg"])
def test_plot_formats(design, tmp_path, ext):
    out = plot_workspace(geometric_workspace(design, n_theta=11, n_phi=37), tmp_path / f"fig5{ext}")
    assert out.stat().st_size > 1000


def test_plot_3d_view_keeps_xy_to_scale_and_states_the_z_stretch(design, tmp_path, monkeypatch):
    """Fig. 5: the cap is ~1.5 mm high over ~34 mm, so an autoscaled 3-D box
    (matplotlib's default aspect 4:4:3) shows a tall dome. The box must be x:y:z = span_x : span_y
    : stretch * span_z with the round stretch factor printed in the title."""
    from cauto_opt.analysis.workspace_plot import workspace_figure, z_stretch

    ws = geometric_workspace(design, n_theta=11, n_phi=37)
    plot_workspace(ws, tmp_path / "fig5.png")  # writes the figure workspace_figure builds
    ax3d = next(a for a in workspace_figure(ws).axes if a.name == "3d")
    span = np.ptp(1e3 * ws.positions.reshape(-1, 3), axis=0)
    stretch = z_stretch(max(span[0], span[1]), span[2])
    assert stretch in (2, 5, 10)  # 0.3 * 34 mm / 1.5 mm = 6.8 -> 5 for the preset; never 1 for so flat a cap
    want = np.array([span[0], span[1], stretch * span[2]])
    got = np.asarray(ax3d.get_box_aspect(), float)
    assert got / got[0] == pytest.approx(want / want[0], rel=1e-6)
    assert f"z stretched {stretch}x" in ax3d.get_title()


def test_z_stretch_round_factors():
    assert z_stretch_of(10.0, 10.0) == 1  # tall enough: to scale
    assert z_stretch_of(100.0, 1.0) == 20  # 0.3 * 100 / 1 = 30 -> largest of 1, 2, 5, 10, 20, 50 not above it
    assert z_stretch_of(100.0, 0.0) == 1  # flat: nothing to stretch


def z_stretch_of(width, height):
    from cauto_opt.analysis.workspace_plot import z_stretch

    return z_stretch(width, height)


def test_bad_grid(design):
    with pytest.raises(InputError, match="n_phi"):
        geometric_workspace(design, n_phi=1)


def test_vertebra_border_matches_chord_closed_form(design):
    """Vertebra chain with equal joints bent by beta = theta/N toward tendon 1 (phi = 0): each chord
    between successive holes is ``h cos(beta/2) - 2 r sin(beta/2)`` (h = ell/N; holes h/2 either
    side of the joint), so l_1 = N (h cos(beta/2) - 2 r sin(beta/2)) = l_min gives the border in
    closed form: ``beta/2 = acos(l_min / (N rho)) - atan2(2 r, h)`` with ``rho = hypot(h, 2 r)``.
    The analysis bisects on the model's own FK (no closed form for this model)."""
    n = 8
    d = design.replace(backbone_model="vertebrae", vertebra_count=n, bending_angle_max_deg=40.0)
    h, r = d.backbone_length_m / n, d.tendon_radius_m
    half_beta = np.arccos(d.tendon_length_min_m / (n * np.hypot(h, 2 * r))) - np.arctan2(2 * r, h)
    theta = float(theta_max_per_direction(d, np.array([0.0]))[0])
    assert theta == pytest.approx(2 * n * half_beta, abs=1e-12)
    ws = geometric_workspace(d, n_theta=5, n_phi=9)
    assert ws.limit[0] is Limit.TENDON_MIN
    # the chain's chords are shorter than the arc: its border lies inside the arc's, by O(1/N^2)
    arc = float(theta_max_per_direction(d.replace(backbone_model="constant_curvature"), np.array([0.0]))[0])
    assert theta < arc and arc - theta < 0.01 * arc
