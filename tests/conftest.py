"""Shared fixtures; matplotlib is forced headless."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cauto_opt.model.design import PRESETS  # noqa: E402


@pytest.fixture
def design():
    """The paper's prototype preset."""
    return PRESETS["larmbot"]


@pytest.fixture
def rng():
    """Seeded generator: failures are reproducible."""
    return np.random.default_rng(20261212)
