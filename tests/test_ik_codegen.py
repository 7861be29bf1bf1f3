"""Generated C code of the IK solver, compiled with the system C compiler."""

import math
import subprocess

import numpy as np
import pytest

from cauto_opt.analysis.ik import BendingTarget, Method, Objective, TargetKind, ik_solver
from cauto_opt.analysis.ik.codegen import c_compiler, driver_source, generate_c_code
from cauto_opt.analysis.ik.method import function_name
from cauto_opt.model.backbone import backbone_model_for
from tests.test_ik import random_cases

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler on this machine")


def _fmt(values):
    return " ".join(repr(float(v)) for v in np.ravel(values))


def test_generated_c_driver_matches_python(design, rng, tmp_path):
    """Compile generated solver + driver with the system compiler; outputs match CasADi within 1e-9."""
    kind, objective = TargetKind.BENDING, Objective.MIN_SUM_SQUARES
    model = backbone_model_for(design)
    source, _ = generate_c_code(kind, objective, model, tmp_path)
    driver = tmp_path / "driver.c"
    driver.write_text(driver_source(kind, objective, model))
    exe = tmp_path / "ik_driver"
    subprocess.run([c_compiler(), "-O2", "-I", str(tmp_path), str(driver), str(source), "-o", str(exe), "-lm"], check=True)
    solver = ik_solver(design, kind, objective, Method.SQP)
    lbx, ubx, lbg, ubg = solver.bounds
    cases = random_cases(design, rng, 4) + [(BendingTarget(math.radians(30.0), 0.0), random_cases(design, rng, 1)[0][1])]
    for target, load in cases:
        p = solver.parameters(target, load)
        x0 = solver.initial_guess(p)
        zx, zg = np.zeros(solver.layout.nx), np.zeros(solver.layout.ng)
        stdin = "\n".join(_fmt(v) for v in (x0, p, lbx, ubx, lbg, ubg, zx, zg)) + "\n"
        out = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, check=True).stdout.split("\n")
        c_x, c_g = np.array(out[0].split(), float), np.array(out[1].split(), float)
        py = solver._casadi_fn(x0, p, lbx, ubx, lbg, ubg, zx, zg)
        py_x, py_g = np.asarray(py[0]).ravel(), np.asarray(py[1]).ravel()
        assert np.max(np.abs(c_x - py_x)) < 1e-9, (target, c_x, py_x)
        assert np.max(np.abs(c_g - py_g)) < 1e-9, (target, c_g, py_g)
        r = solver.solve(target, load)
        if r.ok:  # the C solution is the IK solution
            assert np.max(np.abs(c_x[solver.layout.tension_slice] - r.tensions_N)) < 1e-9
            assert float(out[4]) < 1e-7 and float(out[5]) < 1e-10


def test_compiled_method_matches_in_process_sqp(design, rng):
    compiled = ik_solver(design, method=Method.COMPILED)
    sqp = ik_solver(design, method=Method.SQP)
    assert compiled._compiled.path.name.startswith(function_name(TargetKind.BENDING, Objective.MIN_SUM_SQUARES, backbone_model_for(design)))
    cases = random_cases(design, rng, 6)
    for target, load in cases:
        a, b = compiled.solve(target, load), sqp.solve(target, load)
        assert a.ok == b.ok
        assert np.max(np.abs(a.x - b.x)) < 1e-9, target
    targets = [t for t, _ in cases]
    batch = compiled.solve_batch(targets, cases[0][1])
    for i, t in enumerate(targets):
        r = sqp.solve(t, cases[0][1])
        assert np.max(np.abs(batch.tensions_N[i] - r.tensions_N)) < 1e-9
