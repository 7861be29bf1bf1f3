"""The pretension of a live stream, chosen from the worst stick motion the streaming planner admits
(cauto_opt.analysis.trajectory.stick_pretension, the trajectory planner's tension forecast), and its
proof in the co-simulation with a seeded random stick (the Python emulator as board, the twin as
plant): no slack tendon, tensions within their limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

RATE = 100.0


@pytest.fixture(scope="module")
def host():
    from cauto_opt.analysis.trajectory import planning_space
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    return d, planning_space(d)


def _shaper(space):
    from cauto_opt.analysis.trajectory.shaping import shaper_for

    return shaper_for(space, "auto", (0.0, 0.0), None, None, RATE)  # the stream's: ZVD at the straight pose


def test_worst_motion_reaches_the_limits_in_every_direction(host):
    """Every tendon direction and midway: full deflection (projected onto the border) and, on the long
    moves across, the speed fraction's velocity limit itself (Ruckig reaches it on a long move)."""
    from cauto_opt.analysis.trajectory import stream_targets
    from cauto_opt.analysis.trajectory.stick_pretension import worst_stick_targets

    d, space = host
    for sf in (0.5, 1.0):
        targets = worst_stick_targets(space, RATE, sf)
        far = targets[np.linalg.norm(targets, axis=1) > 0]
        phis = np.unique(np.round(np.degrees(np.arctan2(far[:, 1], far[:, 0])) % 360.0, 3) % 360.0)
        assert len(phis) == 2 * d.n_tendons
        res, stats = stream_targets(space, targets, RATE, sf, check_tensions=False)
        assert stats.projected > 0
        vel = np.abs(res.trajectory.velocity).max(axis=0)
        assert vel == pytest.approx(sf * np.asarray(space.max_velocity), rel=0.02)
        # it crosses the centre at speed
        pos, v = res.trajectory.position, np.linalg.norm(res.trajectory.velocity, axis=1)
        assert float(v[np.linalg.norm(pos, axis=1) < 0.01].max()) > 0.8 * sf * float(np.min(space.max_velocity))


def test_the_forecast_of_the_unshaped_held_move_at_8_N_goes_below_zero(host):
    """The forecast agrees with the twin (tests/test_closed_loop.py: slack at 8 N on this move)."""
    from cauto_opt.analysis.trajectory import stream_targets
    from cauto_opt.analysis.trajectory.tensions import forecast_tensions

    d, space = host
    assert space.commands.pretension_N == 8.0
    targets = np.array([[0.0, 0.0]] * 150 + [[0.08, 0.0]] * 300)
    fc = forecast_tensions(stream_targets(space, targets, RATE, 0.5, check_tensions=False)[0].trajectory)
    assert fc.min_N < 0.0


def random_stick(d, seed: int, until_s: float = 7.0) -> list[tuple[float, float, float]]:
    """Seeded targets: a new one every 0.15 .. 0.8 s, half of them full deflection (beyond the border,
    projected onto it), the others anywhere within half of it; back to the centre at ``until_s``."""
    rng = np.random.default_rng(seed)
    far = 2.0 * math.radians(d.bending_angle_max_deg)
    out, t = [(0.0, 0.0, 0.0)], 1.2
    while t < until_s:
        phi = rng.uniform(0.0, 2.0 * math.pi)
        r = far if rng.random() < 0.5 else rng.uniform(0.0, 0.5 * far)
        out.append((t, r * math.cos(phi), r * math.sin(phi)))
        t += rng.uniform(0.15, 0.8)
    out.append((until_s, 0.0, 0.0))
    return out


@pytest.fixture(scope="module")
def random_runs(host):
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension
    from cauto_opt.control.tilt import tuning_rule
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case

    d, space8 = host
    m = first_bending_mode(d)
    settings = tuning_rule(m.frequency_Hz, m.damping_ratio, RATE)
    taut = stream_pretension(d, RATE, 1.0, shaper_for=_shaper)
    targets = random_stick(d, seed=7)
    runs = {}
    for name, space in (("8 N", space8), ("chosen", taut.space)):
        for closed in (False, True):
            if name == "8 N" and closed:
                continue
            runs[name, closed] = run_case(d, DisturbedPlant(d), targets, 8.0, closed, settings, space=space, seed=3,
                                          shaper=_shaper(space), speed_fraction=1.0)  # fmt: skip
    return taut, runs


@pytest.mark.slow
def test_random_stick_keeps_every_tendon_taut_at_the_chosen_pretension(host, random_runs):
    """Full speed, seeded random stick, the twin of the host's design as plant: at the design's 8 N a
    tendon goes slack; at the pretension of the worst motion none does, and every tension stays within
    [tension_min_N, tension_max_N], open and closed loop, no limit violated."""
    d, _ = host
    taut, runs = random_runs
    for key, r in runs.items():
        print(key, "pretension", r.controller and round(float(taut.pretension_N), 3), "min", r.min_tension_N(),
              "max", r.max_tension_N(), "bending max", r.max_bending_deg(), r.limit_violations())  # fmt: skip
    assert taut.pretension_N > 8.0
    assert runs["8 N", False].min_tension_N() <= 0.0
    for closed in (False, True):
        r = runs["chosen", closed]
        assert r.link == "completed"
        assert d.tension_min_N < r.min_tension_N() and r.max_tension_N() < d.tension_max_N, closed
    # and no other limit: the closed loop's integrator holds during the fast moves (it pushed the
    # bending past the border when it integrated the mode's lag)
    assert runs["chosen", False].limit_violations() == [] and runs["chosen", True].limit_violations() == []
