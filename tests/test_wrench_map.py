"""Tension-feasibility maps and wrench-feasible workspace metrics.

Independent checks: the feasible area fraction against a seeded Monte Carlo estimate from the
per-pose analysis at uniformly random points of the workspace disc; the per-direction boundary
against the per-pose verdict just inside and just outside it.
"""

import csv
import math

import numpy as np
import pytest

from cauto_opt.analysis.workspace import theta_max_per_direction
from cauto_opt.analysis.wrench import (
    LoadCase,
    wrench_feasibility,
    wrench_feasibility_batch,
    wrench_feasible_workspace,
    write_map_csv,
)
from cauto_opt.errors import InputError
from cauto_opt.model.design import STANDARD_GRAVITY_M_S2

HEAVY = LoadCase(payload_kg=5.0, wrench_box=(2.0, 2.0, 2.0, 0.2, 0.2, 0.1), name="heavy")


@pytest.fixture(scope="module")
def heavy_ws():
    from cauto_opt.model.design import PRESETS

    return wrench_feasible_workspace(PRESETS["larmbot"], HEAVY)


def test_grid_resolution_and_size(heavy_ws):
    m = heavy_ws.map
    assert np.degrees(np.diff(m.theta_rad)).max() <= 0.5 + 1e-12
    assert np.degrees(np.diff(m.phi_rad)).max() <= 2.0 + 1e-12
    assert m.theta_rad[0] == 0.0 and m.phi_rad[0] == 0.0
    assert m.n_poses >= 5000
    assert m.feasible.shape == (m.theta_rad.size, m.phi_rad.size)


def test_light_load_is_feasible_everywhere_with_a_long_stroke(design):
    """l_min = 110 mm: the stroke cannot bind, the geometric workspace is the bending-angle disc."""
    long = design.replace(tendon_length_min_m=0.110, spool_radius_m=0.020)
    ws = wrench_feasible_workspace(long, LoadCase(), math.radians(0.5), math.radians(2.0))
    assert ws.feasible_fraction == 1.0 and ws.center_feasible
    geo = theta_max_per_direction(long, ws.phi_rad)
    assert np.allclose(ws.theta_feasible_per_direction_rad, geo)
    assert ws.theta_max_all_directions_rad == pytest.approx(np.min(geo))


def test_light_load_boundary_is_set_by_the_stroke_at_the_equilibrium_elongation(design):
    """Review finding: the preset's geometric boundary (tendon at l_min at dl = 0) is not reachable
    once the backbone is compressed. Bounds by hand: every pose whose geometric limit at the largest
    possible compression dl_worst = -(n F_max + m g)/k_c is not exceeded is feasible; poses on the
    dl = 0 boundary in a tendon's direction are not (any compression overshortens that tendon)."""
    step = math.radians(0.5)
    ws = wrench_feasible_workspace(design, LoadCase(), step, math.radians(2.0))
    geo = ws.map.geometric_theta_max_rad
    weight = design.carried_mass_kg * STANDARD_GRAVITY_M_S2
    dl_worst = -(design.n_tendons * design.tension_max_N + weight) / design.axial_stiffness_N_per_m
    inner = theta_max_per_direction(design, ws.phi_rad, dl=dl_worst)
    per_dir = ws.theta_feasible_per_direction_rad
    assert np.all(per_dir >= inner - step - 1e-12), np.degrees(np.min(per_dir - inner))
    assert np.all(per_dir <= geo + 1e-15)
    toward_tendon = np.isin(np.round(np.degrees(ws.phi_rad), 9), [0.0, 90.0, 180.0, 270.0])
    assert toward_tendon.sum() == 4 and np.all(per_dir[toward_tendon] < geo[toward_tendon])
    assert 0.9 < ws.feasible_fraction < 1.0


def test_heavy_load_metrics_are_consistent(heavy_ws):
    ws = heavy_ws
    m = ws.map
    assert 0.0 < ws.feasible_fraction < 1.0
    assert 0.0 < ws.theta_max_all_directions_rad < np.min(m.geometric_theta_max_rad)
    assert ws.theta_max_all_directions_rad == pytest.approx(np.min(ws.theta_feasible_per_direction_rad))
    assert np.all(ws.theta_feasible_per_direction_rad <= m.geometric_theta_max_rad + 1e-15)
    assert np.array_equal(m.feasible, m.tension_margin_N >= 0)
    assert np.all(m.capacity_margin[~m.feasible & (m.capacity_margin >= 0)] >= 0)  # stroke-limited poses
    assert np.all(m.tension_max_N[m.feasible] <= 50.0 + 1e-9) and np.all(m.tension_min_N[m.feasible] >= 0.5 - 1e-9)


def test_per_direction_boundary_matches_point_verdicts(design, heavy_ws):
    ws = heavy_ws
    inner = ws.theta_feasible_per_direction_rad < ws.map.geometric_theta_max_rad - 1e-9
    idx = np.flatnonzero(inner)[::7]
    assert idx.size >= 3
    delta = math.radians(0.05)
    for j in idx:
        th, ph = ws.theta_feasible_per_direction_rad[j], ws.phi_rad[j]
        assert wrench_feasibility(design, th - delta, ph, HEAVY).feasible, (th, ph)
        assert not wrench_feasibility(design, th + delta, ph, HEAVY).feasible, (th, ph)


def test_feasible_fraction_matches_monte_carlo(design, heavy_ws, rng):
    """Uniform area samples in the (u_x, u_y) workspace disc, per-pose verdicts (independent of the grid)."""
    n = 4000
    phi = rng.uniform(0, 2 * np.pi, n)
    theta = theta_max_per_direction(design, phi) * np.sqrt(rng.uniform(0, 1, n))
    frac = float(np.mean(wrench_feasibility_batch(design, theta, phi, HEAVY).feasible))
    sigma = math.sqrt(frac * (1 - frac) / n)
    assert heavy_ws.feasible_fraction == pytest.approx(frac, abs=4 * sigma + 0.005), (frac, heavy_ws.feasible_fraction)


def test_two_load_cases_are_the_intersection(design):
    a, b = LoadCase(payload_kg=5.5, name="a"), LoadCase(payload_kg=0.0, wrench_box=(0, 0, 0, 1.3, 0, 0), name="b")
    step_t, step_p = math.radians(1.0), math.radians(6.0)
    wa = wrench_feasible_workspace(design, a, step_t, step_p)
    wb = wrench_feasible_workspace(design, b, step_t, step_p)
    wab = wrench_feasible_workspace(design, [a, b], step_t, step_p)
    assert np.array_equal(wab.map.feasible, wa.map.feasible & wb.map.feasible)
    assert np.allclose(wab.map.capacity_margin, np.minimum(wa.map.capacity_margin, wb.map.capacity_margin))
    assert wab.feasible_fraction <= min(wa.feasible_fraction, wb.feasible_fraction) + 1e-12


def test_csv_output(heavy_ws, tmp_path):
    map_csv, boundary_csv = write_map_csv(heavy_ws, tmp_path)
    with map_csv.open() as fh:
        rows = list(csv.DictReader(fh))
    m = heavy_ws.map
    assert len(rows) == m.n_poses
    feas = np.array([int(r["feasible"]) for r in rows]).reshape(m.feasible.shape)
    assert np.array_equal(feas.astype(bool), m.feasible)
    with boundary_csv.open() as fh:
        b = list(csv.DictReader(fh))
    assert len(b) == m.phi_rad.size
    assert float(b[0]["feasible_theta_max_deg"]) == pytest.approx(math.degrees(heavy_ws.theta_feasible_per_direction_rad[0]), rel=1e-8)


def test_plots_png_and_svg(heavy_ws, tmp_path):
    from cauto_opt.analysis.wrench.plots import MapQuantity, plot_wrench_maps

    paths = plot_wrench_maps(heavy_ws, tmp_path, title="test: ")
    assert len(paths) == 2 * len(MapQuantity)
    for p in paths:
        assert p.stat().st_size > 1000
    assert (tmp_path / "wrench_capacity_margin.svg").read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize("kw", [{"theta_step_rad": 0.0}, {"theta_step_rad": float("nan")}, {"phi_step_rad": -0.1}, {"loads": []}])
def test_bad_grid_input(design, kw):
    with pytest.raises(InputError):
        wrench_feasible_workspace(design, **kw)


def test_map_progress_counts_every_load_case_chunk_and_bisection(design):
    """`cauto-opt map` shows progress per load case and chunk of the grid, then the
    boundary bisection; the counter reaches its total (cases x chunks + bisection steps)."""
    import io

    from cauto_opt.analysis.wrench import maps
    from cauto_opt.progress import Progress

    stream = io.StringIO()
    prog = Progress("map", 0, enabled=True, stream=stream, interval_s=0.0)
    cases = [LoadCase(payload_kg=0.8, name="light"), LoadCase(payload_kg=3.0, wrench_box=(1.0, 1.0, 0.0, 0.0, 0.0, 0.0), name="heavy")]
    ws = wrench_feasible_workspace(design, cases, math.radians(1.0), math.radians(6.0), progress=prog)
    k = ws.map.n_poses + ws.map.phi_rad.size
    chunks = math.ceil(k / maps.MAP_CHUNK_POSES)
    assert prog.total == 2 * chunks + maps.BOUNDARY_BISECTIONS
    text = stream.getvalue()
    assert "light: poses 1-" in text and "heavy: poses 1-" in text, text
    assert f"poses {k - (k - 1) % maps.MAP_CHUNK_POSES}-{k} of {k}" in text, text
    assert text.rstrip().splitlines()[-1].startswith("map: ")
    assert prog.done >= 2 * chunks  # the grid is all counted; bisection steps stop early once settled
