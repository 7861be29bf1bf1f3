"""The segmented backbone base: the vertebra chain and the Cosserat rod share its coordinates.

References: the coordinate definition of :mod:`cauto_opt.model.segmented` written out by hand
(``segment_k = totals / N + d_k``, the last takes ``totals / N - sum d_k``), and the compiled
chain statics' own test of which models it takes (``has_chain_structure``).
"""

from __future__ import annotations

import numpy as np
import pytest

from cauto_opt.model.cosserat import Cosserat
from cauto_opt.model.segmented import SegmentedBackbone
from cauto_opt.model.statics import has_chain_structure
from cauto_opt.model.vertebrae import Vertebrae

SHARED = ("layout", "spec", "joints", "joint_matrix", "joint_profile", "elastic_energy", "stiffness_scale", "coordinates_from_bending_coordinates")


def test_the_base_is_abstract() -> None:
    with pytest.raises(TypeError):
        SegmentedBackbone(n_tendons=4, vertebra_count=3)  # type: ignore[abstract]


@pytest.mark.parametrize("cls", [Vertebrae, Cosserat])
def test_both_models_use_the_shared_coordinate_handling(cls: type[SegmentedBackbone]) -> None:
    """No model writes the coordinate handling again: each takes it from the base."""
    assert issubclass(cls, SegmentedBackbone)
    own = [name for name in SHARED if name in vars(cls)]
    assert own == []


def test_only_the_chain_runs_the_compiled_chain_statics() -> None:
    """The chain statics need chords between disks: the chain is recognised, the rod is not
    (the base keeps its segment energy private so that sharing it does not make the rod a chain)."""
    assert has_chain_structure(Vertebrae(n_tendons=4, vertebra_count=5))
    assert not has_chain_structure(Cosserat(n_tendons=4, vertebra_count=5))


@pytest.mark.parametrize(("cls", "prefix"), [(Vertebrae, "d"), (Cosserat, "e")])
@pytest.mark.parametrize("n", [1, 2, 5])
def test_segments_are_totals_over_n_plus_deviations(cls: type[SegmentedBackbone], prefix: str, n: int) -> None:
    model = cls(n_tendons=3, vertebra_count=n)
    names = model.layout.names
    assert names[:4] == ("u_x", "u_y", "dl", "dphi")
    assert names[4:] == tuple(f"{prefix}{k}_{c}" for k in range(1, n) for c in ("ux", "uy", "dl", "dphi"))
    assert model.layout.units == ("rad", "rad", "m", "rad") * n
    rng = np.random.default_rng(700 + n)
    q = rng.normal(size=(6, model.nq))
    totals, dev = q[:, :4], q[:, 4:].reshape(6, n - 1, 4)
    expected = np.concatenate([totals[:, None, :] / n + dev, (totals / n - dev.sum(axis=1))[:, None, :]], axis=1)
    np.testing.assert_allclose(model.joint_profile(q), expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose((model.joint_matrix() @ q.T).T.reshape(6, n, 4), expected, rtol=0, atol=1e-14)
    # the uniform shape: every segment carries totals / N, and the totals read back
    uniform = model.coordinates_from_bending_coordinates(totals)
    np.testing.assert_array_equal(model.joint_profile(uniform), np.repeat(totals[:, None, :] / n, n, axis=1))
    np.testing.assert_array_equal(model.bending_coordinates_from_coordinates(uniform), totals)
