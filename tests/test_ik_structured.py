"""Method.COMPILED on a model with shape coordinates: Newton on the KKT conditions with compiled
statics (cauto_opt.analysis.ik.structured) against the in-process SQP of the same NLP.

Reference: Method.SQP (CasADi sqpmethod, exact Hessian) on the same NLP, an independent algorithm;
both must reach the same KKT point (tensions, coordinates and multipliers within tolerance).
"""

import math

import numpy as np
import pytest

from cauto_opt.analysis.ik import BendingTarget, Method, Objective, TargetKind, ik_solver
from cauto_opt.analysis.ik.codegen import c_compiler
from cauto_opt.analysis.ik.structured import StructuredIK, supports
from cauto_opt.errors import InputError
from cauto_opt.model.backbone import backbone_model_for
from cauto_opt.model.design import PRESETS
from cauto_opt.model.statics import Load
from tests.test_ik import random_cases

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler on this machine")

#: Same KKT point from two algorithms, each converged to 1e-12 (SQP) / 1e-13 (Newton) [N, rad, m].
SAME_POINT_TOL = 1e-8


@pytest.fixture(scope="module")
def chain():
    """The preset on a short chain (N = 3: every term of the chain, a quick compile) with disk weights."""
    return PRESETS["larmbot"].replace(backbone_model="vertebrae", vertebra_count=3)


def _agree(a, b, case):
    assert a.ok and b.ok, (case, a.binding, b.binding)
    for name in ("tensions_N", "coordinates", "tendon_lengths_m", "servo_angles_rad"):
        diff = float(np.max(np.abs(getattr(a, name) - getattr(b, name))))
        assert diff <= SAME_POINT_TOL, (case, name, diff)


def test_supports_only_shape_models_and_bending_targets(chain):
    model = backbone_model_for(chain)
    assert supports(TargetKind.BENDING, Objective.MIN_SUM_SQUARES, model)
    assert supports(TargetKind.BENDING, Objective.PRETENSION, model)
    assert not supports(TargetKind.POSITION, Objective.MIN_SUM_SQUARES, model)
    assert not supports(TargetKind.BENDING, Objective.MIN_MAX_TENSION, model)
    assert not supports(TargetKind.BENDING, Objective.MIN_SUM_SQUARES, backbone_model_for(PRESETS["larmbot"]))
    # the Cosserat rod's tendons are not chords between disk holes: its statics do not run in the
    # chain's joint values, so an explicit Method.COMPILED is refused by name (the SQP solves it)
    rod = chain.replace(backbone_model="cosserat")
    assert not supports(TargetKind.BENDING, Objective.MIN_SUM_SQUARES, backbone_model_for(rod))
    with pytest.raises(InputError, match="vertebra chain"):
        ik_solver(rod, method=Method.COMPILED)


def test_compiled_matches_sqp_on_seeded_targets(chain, rng):
    compiled = ik_solver(chain, method=Method.COMPILED)
    sqp = ik_solver(chain, method=Method.SQP)
    assert isinstance(compiled._compiled, StructuredIK)
    cases = random_cases(chain, rng, 12)
    before = compiled._compiled.fallbacks
    for target, load in cases:
        a, b = compiled.solve(target, load), sqp.solve(target, load)
        _agree(a, b, (target, load))
        assert a.method is Method.COMPILED and a.stationarity <= 1e-9 and a.violation <= 1e-12
        # the multipliers are the NLP's: the same as the SQP's
        assert float(np.max(np.abs(a.lam_g - b.lam_g))) <= 1e-6 * max(1.0, float(np.max(np.abs(b.lam_g)))), target
        assert float(np.max(np.abs(a.lam_x - b.lam_x))) <= 1e-6 * max(1.0, float(np.max(np.abs(b.lam_x)))), target
    # the Newton path solved most targets itself (the rest went to the SQP, still correct)
    assert compiled._compiled.fallbacks - before <= len(cases) // 4, compiled._compiled.fallbacks - before


def test_warm_start_and_pretension(chain, rng):
    load = Load.from_design(chain)
    compiled = ik_solver(chain, method=Method.COMPILED)
    sqp = ik_solver(chain, method=Method.SQP)
    prev = compiled.solve(BendingTarget(math.radians(8.0), 1.0), load)
    before = compiled._compiled.fallbacks
    for k in range(1, 6):  # a servo loop: each target near the previous one, warm started
        target = BendingTarget(math.radians(8.0 + 0.2 * k), 1.0 + 0.01 * k)
        prev, ref = compiled.solve(target, load, warm_start=prev), sqp.solve(target, load)
        _agree(prev, ref, target)
    assert compiled._compiled.fallbacks == before
    pre_c = ik_solver(chain, TargetKind.BENDING, Objective.PRETENSION, Method.COMPILED)
    pre_s = ik_solver(chain, TargetKind.BENDING, Objective.PRETENSION, Method.SQP)
    for target, _ in random_cases(chain, rng, 4):
        _agree(pre_c.solve(target, load, pretension_N=2.0), pre_s.solve(target, load, pretension_N=2.0), target)


def test_other_active_sets_go_to_the_sqp(chain):
    """The straight target holds every tension at its minimum (not n - 2 of them): the SQP decides,
    and a target out of reach is refused as the SQP refuses it."""
    load = Load.from_design(chain)
    compiled = ik_solver(chain, method=Method.COMPILED)
    sqp = ik_solver(chain, method=Method.SQP)
    before = compiled._compiled.fallbacks
    a, b = compiled.solve(BendingTarget(0.0, 0.0), load), sqp.solve(BendingTarget(0.0, 0.0), load)
    assert a.ok == b.ok
    if a.ok:
        assert float(np.max(np.abs(a.tensions_N - b.tensions_N))) <= SAME_POINT_TOL
    far = BendingTarget(math.radians(40.0), 0.5)  # beyond the 15 deg bending limit
    assert not compiled.solve(far, load).ok and not sqp.solve(far, load).ok
    assert compiled._compiled.fallbacks > before


def test_batch_matches_single_solves(chain, rng):
    compiled = ik_solver(chain, method=Method.COMPILED)
    load = Load.from_design(chain)
    targets = [t for t, _ in random_cases(chain, rng, 6)]
    batch = compiled.solve_batch(targets, load)
    for i, t in enumerate(targets):
        single = compiled.solve(t, load)
        assert batch.ok[i] == single.ok
        assert float(np.max(np.abs(batch.tensions_N[i] - single.tensions_N))) <= SAME_POINT_TOL, t


def test_compiled_refuses_a_chain_problem_it_cannot_build(capsys):
    """An orientation target on the chain has no compiled path: a clear exit 2, not a compile of the SQP's C code."""
    from cauto_opt.cli.main import main

    assert main(["ik", "--imu-deg", "3,2", "--model", "vertebrae:4", "--method", "compiled"]) == 2
    err = capsys.readouterr().err
    assert "--method = 'compiled'" in err and "sqp or ipopt" in err and "Traceback" not in err
