"""Trajectory invariants over a fresh random seed on every run.

The other trajectory tests use fixed seeds; this one draws a new seed each run (or takes
``CAUTO_OPT_SEED``), prints it, and names it in every failure message, so that a failure seen once
is reproduced with ``CAUTO_OPT_SEED=<seed> pytest tests/test_fuzz_trajectory.py``.
"""

from __future__ import annotations

import os
import secrets

import numpy as np
import pytest

from cauto_opt.analysis.ik.problem import BENDING_LIMIT_TOL_RAD
from cauto_opt.analysis.trajectory import (
    PassThrough,
    PlannerSettings,
    TrajectoryStatus,
    WaypointPath,
    plan_point_to_point,
    plan_waypoints,
    planning_space,
)
from cauto_opt.model.design import PRESETS

DESIGN = PRESETS["larmbot"]
SCALE = max(1, int(os.environ.get("CAUTO_OPT_FUZZ_SCALE", "1") or 1))


@pytest.fixture(scope="module")
def seed() -> int:
    s = int(os.environ.get("CAUTO_OPT_SEED") or secrets.randbits(32))
    print(f"\ntrajectory fuzz seed: {s} (rerun with CAUTO_OPT_SEED={s})")
    return s


@pytest.fixture(scope="module")
def space():
    return planning_space(DESIGN)


def _points(rng: np.random.Generator, sp, k: int) -> np.ndarray:
    phi = rng.uniform(0.0, 2.0 * np.pi, k)
    th = sp.radial_limit(phi) * np.sqrt(rng.uniform(0.0, 1.0, k))
    on = rng.uniform(size=k) < 0.15  # on the border, where the limits bind
    th[on] = sp.radial_limit(phi[on])
    return np.stack([th * np.cos(phi), th * np.sin(phi)], -1)


def _common(res, ctx: str) -> None:
    tr = res.trajectory
    assert np.all(np.isfinite(tr.position)) and np.all(np.isfinite(tr.velocity)), ctx
    assert res.checks.status is TrajectoryStatus.OK, (ctx, res.checks.violations)
    assert not any("inverse statics failed" in n for n in res.notes), (ctx, res.notes)
    assert tr.commanded_servo_angles_rad is not None and np.all(np.isfinite(tr.commanded_servo_angles_rad)), ctx
    assert float(np.max(np.hypot(tr.position[:, 0], tr.position[:, 1]))) <= DESIGN.bending_angle_max_rad + BENDING_LIMIT_TOL_RAD, ctx
    assert np.all(tr.space.violation(tr.position) <= BENDING_LIMIT_TOL_RAD), ctx


def test_random_seed_point_to_point(seed: int, space) -> None:
    rng = np.random.default_rng(seed)
    n = 25 * SCALE
    starts, targets = _points(rng, space, n), _points(rng, space, n)
    for i in range(n):
        s, t = starts[i], targets[i]
        ctx = f"seed {seed} pair #{i}: start={s.tolist()} target={t.tolist()}"
        res = plan_point_to_point(space, s, t, PlannerSettings(check_tensions=False))
        _common(res, ctx)
        tr = res.trajectory
        np.testing.assert_allclose(tr.position[0], s, atol=1e-12, err_msg=ctx)
        np.testing.assert_allclose(tr.position[-1], t, atol=1e-8, err_msg=ctx)
        np.testing.assert_allclose(tr.velocity[[0, -1]], 0.0, atol=1e-8, err_msg=ctx)


@pytest.mark.parametrize("mode", [PassThrough.BLEND, PassThrough.STOP])
def test_random_seed_waypoint_paths(seed: int, space, mode) -> None:
    rng = np.random.default_rng([seed, 1 if mode is PassThrough.BLEND else 2])
    for i in range(4 * SCALE):
        pts = _points(rng, space, int(rng.integers(3, 7)))
        ctx = f"seed {seed} {mode.name} path #{i}: {pts.tolist()}"
        res = plan_waypoints(space, WaypointPath(pts), PlannerSettings(pass_through=mode, check_tensions=False))
        _common(res, ctx)
        tr = res.trajectory
        np.testing.assert_allclose(tr.position[[0, -1]], pts[[0, -1]], atol=1e-8, err_msg=ctx)
        # every waypoint is passed: a sample lies within one sample step of it (it is reached
        # between samples); a skipped or cut corner is farther (the paths turn by degrees)
        step = float(np.max(np.hypot(*np.diff(tr.position, axis=0).T)))
        for p in pts:
            assert float(np.min(np.hypot(*(tr.position - p).T))) <= step, (ctx, p.tolist())
