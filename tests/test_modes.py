"""Modes from the vertebra-chain model (cauto_opt.analysis.modes) against the MuJoCo twin's linearisation.

Reference: ``twin modes`` (cauto_opt.twin.modes: mj_fullM and central differences of MuJoCo's
generalised forces), an independent physics engine built from the same design. Tolerance: 0.5 % on
the natural frequency and 0.005 on the damping ratio of the first bending (both planes) and torsion
modes (measured agreement at the straight pose: below 1e-8 relative).
"""

import math

import numpy as np
import pytest

from cauto_opt.analysis.modes import DISK_RADIUS_FACTOR, DISK_THICKNESS_M, modes_at_pose, modes_at_servo_angles
from cauto_opt.model.design import PRESETS
from cauto_opt.model.statics import Load

pytest.importorskip("mujoco")

from cauto_opt.twin import mjcf  # noqa: E402
from cauto_opt.twin.modes import twin_modes  # noqa: E402

DESIGN = PRESETS["larmbot"]
FREQ_RTOL = 5e-3
ZETA_ATOL = 5e-3


def _compare(model_modes, tm):
    assert len(model_modes.modes) >= 3 and len(tm.modes) >= 3
    for a, b in zip(model_modes.modes[:3], tm.modes[:3], strict=True):
        assert a.kind == b.kind
        assert a.frequency_Hz == pytest.approx(b.frequency_Hz, rel=FREQ_RTOL), a.kind
        assert abs(a.damping_ratio - b.damping_ratio) < ZETA_ATOL, a.kind


def test_inertia_assumptions_are_the_twins():
    assert DISK_RADIUS_FACTOR == mjcf.DISK_RADIUS_FACTOR
    assert DISK_THICKNESS_M == mjcf.DISK_THICKNESS_M


def test_straight_servo_held_matches_twin():
    tm = twin_modes(DESIGN)  # servos hold the straight torso at 4 x tension_min_N
    mm = modes_at_servo_angles(DESIGN, tm.servo_angles_rad)
    assert np.all(mm.taut)
    _compare(mm, tm)
    # the servo-held tendons matter: without them the first bending mode is far lower (twin: 1.3 Hz)
    assert mm.first("bending").frequency_Hz > 3.0


@pytest.mark.parametrize(("theta_deg", "phi_deg", "payload_kg"), [(10.0, 30.0, 0.8), (8.0, 90.0, 1.5)])
def test_bent_pose_and_payload_match_twin(theta_deg, phi_deg, payload_kg):
    u = math.radians(theta_deg) * np.array([math.cos(math.radians(phi_deg)), math.sin(math.radians(phi_deg))])
    mm = modes_at_pose(DESIGN, u, payload_kg=payload_kg)
    angles = mm.servo_angles_rad
    tm = twin_modes(DESIGN, servo_angles_rad=angles, payload_kg=payload_kg)
    assert np.allclose(tm.equilibrium.tensions, mm.tensions_N, atol=0.05)
    _compare(mm, tm)


def test_payload_lowers_the_bending_mode():
    light = modes_at_servo_angles(DESIGN, twin_modes(DESIGN).servo_angles_rad, Load.from_design(DESIGN, 0.0))
    heavy = modes_at_servo_angles(DESIGN, twin_modes(DESIGN).servo_angles_rad, Load.from_design(DESIGN, 2.0))
    assert heavy.first("bending").frequency_Hz < 0.8 * light.first("bending").frequency_Hz
