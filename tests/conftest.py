"""Shared fixtures; matplotlib is forced headless."""

import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cauto_opt.model.design import PRESETS  # noqa: E402


@pytest.fixture
def design():
    """The paper's prototype preset with weightless vertebra disks, rigid tendons and rigid servos.

    The closed forms these tests check (paper Eq. 5-7, hand margins) neglect the disks' weight and
    the tendons' stretch; both have their own tests (``preset`` fixture, ``test_backbone_models.py``).
    """
    return PRESETS["larmbot"].replace(vertebra_mass_kg=0.0, tendon_stiffness_N_per_m=math.inf, servo_stiffness_Nm_per_rad=math.inf)


@pytest.fixture
def preset():
    """The paper's prototype preset as shipped (vertebra disks with weight)."""
    return PRESETS["larmbot"]


@pytest.fixture
def rng():
    """Seeded generator: failures are reproducible."""
    return np.random.default_rng(20261212)
