"""A study's wrench metrics equal the pointwise ``feasible`` verdicts they summarise.

The study metrics (:func:`cauto_opt.study.wrench_metrics.wrench_metrics`) are recomputed here from
one scalar :func:`~cauto_opt.analysis.wrench.wrench_feasibility` call per grid pose and load case
(the verdict ``cauto-opt feasible`` prints), with the area weights in closed form: the feasible
fraction is the area-weighted share of feasible grid poses (each pose stands for its polar cell,
clipped to the bending limit), and each direction's feasible angle is where its run of feasible
poses from the straight one ends.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cauto_opt.analysis.wrench import wrench_feasibility
from cauto_opt.model.design import PRESETS
from cauto_opt.study.schema import LoadCase as StudyLoadCase
from cauto_opt.study.wrench_metrics import grid_steps, wrench_load_case, wrench_metrics


def _grid(design, n_theta, n_phi):
    theta_step, phi_step = grid_steps(design, n_theta, n_phi)
    n_t = max(2, math.ceil(design.bending_angle_max_rad / theta_step - 1e-12) + 1)
    n_p = max(1, math.ceil(2 * math.pi / phi_step - 1e-12))
    return np.linspace(0.0, design.bending_angle_max_rad, n_t), np.arange(n_p) * (2 * math.pi / n_p)


def _cell_weights(theta, n_phi):
    """Polar cells [theta -+ dtheta/2] x [phi -+ dphi/2] clipped to [0, theta_max], area 1/2 dphi (r_o^2 - r_i^2)."""
    half = 0.5 * (theta[1] - theta[0])
    inner = np.clip(theta - half, 0.0, theta[-1])
    outer = np.clip(theta + half, 0.0, theta[-1])
    return 0.5 * (2 * math.pi / n_phi) * (outer**2 - inner**2)


@pytest.mark.parametrize(
    ("cases", "n_theta", "n_phi"),
    [
        ((StudyLoadCase(name="heavy box", payload_kg=5.0, wrench_box=(2.0, 2.0, 2.0, 0.2, 0.2, 0.1)),), 11, 12),
        ((StudyLoadCase(name="upright", payload_kg=0.8), StudyLoadCase(name="push", payload_kg=3.0, wrench=(1.5, 0.0, 0.0, 0.0, 0.1, 0.0))), 9, 10),
    ],
)
def test_study_metrics_equal_the_pointwise_feasible_verdicts(cases, n_theta, n_phi):
    design = PRESETS["larmbot"]
    metrics, profiles = wrench_metrics(design, cases, n_theta, n_phi, with_peak=False)
    theta, phi = _grid(design, n_theta, n_phi)
    lcs = [wrench_load_case(c) for c in cases]
    feasible = np.array([[all(wrench_feasibility(design, float(t), float(p), lc).feasible for lc in lcs) for p in phi] for t in theta])
    w = _cell_weights(theta, phi.size)[:, None] * np.ones(phi.size)
    fraction = float(np.sum(w * feasible) / np.sum(w))
    info = {"cases": [c.name for c in cases], "grid": (theta.size, phi.size), "feasible": feasible.astype(int).tolist()}
    assert 0.0 < fraction < 1.0, info  # both verdicts occur: the check can fail
    assert metrics["wrench_feasible_fraction"] == pytest.approx(fraction, rel=1e-12), info
    # per direction: the reported angle ends the run of feasible poses from the straight one
    per_dir = np.asarray(profiles["wrench_theta_rad"][:-1])
    step = theta[1] - theta[0]
    for j, p in enumerate(phi):
        run = theta[np.cumprod(feasible[:, j]).astype(bool)]
        assert per_dir[j] >= (run[-1] if run.size else 0.0) - 1e-12, (j, info)
        if per_dir[j] < theta[-1]:
            beyond = per_dir[j] + step / 32.0  # bisection to step/64: just past it the verdict flips
            assert not all(wrench_feasibility(design, float(beyond), float(p), lc).feasible for lc in lcs), (j, per_dir[j], info)
            if per_dir[j] > 0.0:
                assert all(wrench_feasibility(design, float(per_dir[j]), float(p), lc).feasible for lc in lcs), (j, per_dir[j], info)
    assert metrics["wrench_theta_all_directions_rad"] == pytest.approx(float(np.min(per_dir)), abs=1e-15)
