"""The batched exact path (every vertex of the wrench box at its own equilibrium, all poses x vertices
in one vectorised fixed point started from the nominal equilibrium's first-order prediction) against
the scalar reference: each pose and each vertex alone, the vertex wrench as the nominal load of a
single-wrench load case (its own fixed point from the straight shape and ``F_ref``, one pose at a
time, no prediction and no warm start).

Reference values: the same definitions evaluated by a second code path, pose by pose; agreement to
round-off of the fixed point (its tolerance is 1e-9 N on the tensions).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cauto_opt.analysis.wrench import LoadCase, wrench_feasibility, wrench_feasibility_batch
from cauto_opt.model.design import PRESETS

#: Agreement of margins [N] and [N m] between the batched path and the scalar reference.
MARGIN_TOL = 1e-7


def _scalar_reference(design, theta, phi, load):
    """Smallest tension and capacity margins over the box vertices, each vertex analysed on its own."""
    t, rho = math.inf, math.inf
    for w in load.deviations:
        single = LoadCase(payload_kg=load.payload_kg, wrench_vertices=(tuple(load.centre_wrench + w),))
        r = wrench_feasibility(design, theta, phi, single)
        t, rho = min(t, r.tension_margin_N), min(rho, r.capacity_margin)
    return t, rho


@pytest.mark.parametrize(
    ("seed", "payload_kg", "box"),
    [
        (21, 0.8, (2.0, 2.0, 2.0, 0.2, 0.2, 0.1)),
        (22, 5.0, (2.0, 0.0, 2.0, 0.2, 0.0, 0.1)),
        (23, 0.0, (5.0, 5.0, 0.0, 0.3, 0.0, 0.0)),
    ],
)
def test_batched_exact_path_equals_the_scalar_reference(seed, payload_kg, box):
    design = PRESETS["larmbot"]
    rng = np.random.default_rng(seed)
    k = 6
    # mostly near the bending limit, where the stroke binds and the fixed points differ most
    th = design.bending_angle_max_rad * np.sqrt(rng.uniform(0.3, 1.0, k))
    ph = rng.uniform(0.0, 2.0 * np.pi, k)
    load = LoadCase(payload_kg=payload_kg, wrench_box=box)
    batch = wrench_feasibility_batch(design, th, ph, load)
    for i in range(k):
        t_ref, rho_ref = _scalar_reference(design, float(th[i]), float(ph[i]), load)
        info = {"seed": seed, "theta_rad": float(th[i]), "phi_rad": float(ph[i]), "payload_kg": payload_kg, "box": box,
                "ours": (float(batch.tension_margin_N[i]), float(batch.capacity_margin[i])), "reference": (t_ref, rho_ref)}  # fmt: skip
        assert batch.tension_margin_N[i] == pytest.approx(t_ref, abs=MARGIN_TOL), info
        assert batch.capacity_margin[i] == pytest.approx(rho_ref, abs=MARGIN_TOL), info
        assert bool(batch.tension_margin_N[i] >= 0.0) == (t_ref >= 0.0), info
