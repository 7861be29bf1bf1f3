"""Proof in the MuJoCo twin: shaped (auto = ZVD at the model's mode) vs unshaped plans at the full
servo limits, replayed side by side (cauto_opt.twin.shaping). Reference: the twin, an independent
physics engine; the unshaped replay of the same plan in the same twin is the baseline.

Targets of issue 11 checked here: residual sway after the stop <= 10 % of the unshaped plan's and
<= 1 mm; duration <= unshaped + one mode period (damped period of the model's mode); no tendon below
tension_min_N while moving on the point-to-point moves; with +-20 % error in stiffness and damping
(the twin's, the shaper keeps the nominal design) the sway stays <= 25 % of the unshaped plan's in
the same twin. Not met, and asserted as measured: the experiment path still has tendons below
tension_min_N for about 2 % of its moving time (passing the centre between loops), against 19 %
unshaped.
"""

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from cauto_opt.analysis.trajectory import experiment_path, plan_point_to_point, plan_waypoints, planning_space  # noqa: E402
from cauto_opt.analysis.trajectory.shaping import shaper_for  # noqa: E402
from cauto_opt.model.design import PRESETS  # noqa: E402
from cauto_opt.twin.shaping import commands_of, perturbed_twin_design, replay_plan  # noqa: E402

DESIGN = PRESETS["larmbot"]
RATE = 100.0


def _u(theta_deg, phi_deg):
    return math.radians(theta_deg) * np.array([math.cos(math.radians(phi_deg)), math.sin(math.radians(phi_deg))])


MOVES = {"0->12@0": (_u(0, 0), _u(12, 0)), "12@0->12@180": (_u(12, 0), _u(12, 180)), "10@90->0": (_u(10, 90), _u(0, 0))}


@pytest.fixture(scope="module")
def space():
    return planning_space(DESIGN)


def _replay(design, res):
    tr = res.trajectory
    return replay_plan(design, commands_of(DESIGN, tr.time_s, tr.servo_angles_rad))


@pytest.mark.slow
@pytest.mark.parametrize("move", list(MOVES))
def test_point_to_point_shaped_in_twin(space, move):
    a, b = MOVES[move]
    sh = shaper_for(space, "auto", b, rate_hz=RATE)
    plain = plan_point_to_point(space, a, b)
    shaped = plan_point_to_point(space, a, b, shaper=sh)
    assert plain.checks.ok and shaped.checks.ok, shaped.checks.violations
    r0, r1 = _replay(DESIGN, plain), _replay(DESIGN, shaped)
    assert r0.sway_mm > 2.0  # the unshaped move does excite the mode (measured 4.3-6.7 mm)
    assert r1.sway_mm <= 0.10 * r0.sway_mm and r1.sway_mm <= 1.0
    assert r1.stop_s <= r0.stop_s + 1.0 / (sh.mode_Hz * math.sqrt(1 - sh.damping_ratio**2)) + 1e-9
    assert r1.min_tension_moving_N >= DESIGN.tension_min_N
    assert r0.min_tension_moving_N < DESIGN.tension_min_N  # unshaped: tendons go slack


@pytest.mark.slow
def test_experiment_shaped_in_twin_and_robust(space):
    path = experiment_path(space)
    sh = shaper_for(space, "auto", path.points[-1], rate_hz=RATE)
    plain, shaped = plan_waypoints(space, path), plan_waypoints(space, path, shaper=sh)
    assert plain.checks.ok and shaped.checks.ok, shaped.checks.violations
    period = 1.0 / (sh.mode_Hz * math.sqrt(1 - sh.damping_ratio**2))
    for stiff, damp in ((1.0, 1.0), (0.8, 0.8), (1.2, 0.8), (0.8, 1.2)):
        d = perturbed_twin_design(DESIGN, stiff, damp)
        r0, r1 = _replay(d, plain), _replay(d, shaped)
        limit = 0.10 if (stiff, damp) == (1.0, 1.0) else 0.25
        assert r1.sway_mm <= limit * r0.sway_mm, (stiff, damp, r1.sway_mm, r0.sway_mm)
        if (stiff, damp) == (1.0, 1.0):
            assert r1.sway_mm <= 1.0
            assert r1.stop_s <= r0.stop_s + period + 1e-9
            # not met (documented): slack while moving is reduced, not removed
            assert r1.slack_fraction_moving < 0.25 * r0.slack_fraction_moving
