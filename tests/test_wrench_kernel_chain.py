"""The compiled wrench loop with many passive coordinates (the vertebra chain) against the numpy path
and LAPACK.

The chain's passive block (4 N - 2 coordinates) is solved by Gaussian elimination with partial
pivoting, factored once and reused for many right-hand sides; the reference for those solves is
LAPACK (``numpy.linalg.solve``) on matrices that need row interchanges. The loop as a whole is
compared with the numpy path (the same algorithm on whole arrays) as ``test_wrench_kernel.py`` does
for the arc.
"""

from __future__ import annotations

import numpy as np
import pytest

from cauto_opt.analysis.wrench import LoadCase
from cauto_opt.analysis.wrench.kernel import kernel_for
from cauto_opt.model.backbone import backbone_model_for
from cauto_opt.model.design import PRESETS
from tests.test_wrench_kernel import _assert_same, _both, _poses

CHAIN = PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=4)

pytestmark = pytest.mark.skipif(kernel_for(backbone_model_for(CHAIN)) is None, reason="no C compiler")


def test_passive_solves_equal_lapack_on_matrices_that_need_pivoting() -> None:
    kern = kernel_for(backbone_model_for(CHAIN))
    p = kern.model.nq - kern.model.layout.passive.start
    rng = np.random.default_rng(5)
    kq = rng.uniform(-1.0, 1.0, (200, p, p))  # no diagonal dominance: every column pivots somewhere
    r = rng.uniform(-1.0, 1.0, (200, p))
    direct, factored = kern.passive_solve(kq, r)
    ref = np.linalg.solve(kq, r[..., None])[..., 0]
    scale = np.max(np.abs(ref), axis=1, keepdims=True)
    assert np.max(np.abs(direct - ref) / scale) < 1e-9
    assert np.max(np.abs(factored - ref) / scale) < 1e-9
    assert np.array_equal(direct, factored)  # the same eliminations, the same numbers


@pytest.mark.parametrize(
    "load", [LoadCase(payload_kg=5.0, wrench_box=(2.0, 2.0, 2.0, 0.2, 0.2, 0.1)), LoadCase(payload_kg=0.8)], ids=["5 kg + box", "0.8 kg"]
)
def test_chain_kernel_equals_numpy_path(load: LoadCase) -> None:
    th, ph = _poses(CHAIN, 3, 24)
    ref, ours = _both(CHAIN, th, ph, load)
    _assert_same(ref, ours, f"vertebrae:4, {load}")
