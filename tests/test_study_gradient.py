"""Gradient method with statics: the CasADi optimum agrees with a brute-force search on the analysis."""

import math
import textwrap

import numpy as np
import pytest

from cauto_opt.analysis.workspace import theta_max_per_direction
from cauto_opt.analysis.wrench import FeasibilitySettings, StrokeCheck
from cauto_opt.analysis.wrench.feasibility import wrench_feasibility_batch
from cauto_opt.errors import InputError
from cauto_opt.study.evaluate import NLP_OBJECTIVE_PROFILE, TaskKind
from cauto_opt.study.methods import analyse
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
from cauto_opt.study.schema import load_study
from cauto_opt.study.storage import DATABASE_NAME, StudyStore
from cauto_opt.study.wrench_metrics import wrench_load_case

DIRECTIONS = 8

STUDY = f"""
[study]
name = "gradw"
method = "gradient"

[base]
preset = "larmbot"
# high enough that the optimum is where the statics and the stroke borders cross (with 45 deg
# the stiff preset backbone reaches the angle limit over a range of radii: no unique optimum)
bending_angle_max_deg = 60.0
tendon_length_min_m = 0.1133
tendon_length_max_m = 0.1447

[[variables]]
field = "tendon_radius_m"
lower = 0.012
upper = 0.040

[[load_cases]]
name = "1.6 kg, base rolled 10 deg"
payload_kg = 1.6
base_roll_deg = 10.0

[[objectives]]
metric = "wrench_theta_all_directions_rad"

[evaluation]
n_theta = 6
n_phi = 8

[gradient]
starts = 2
directions = {DIRECTIONS}
"""

_BISECT = 20
_GOLDEN_ITER = 18
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def _theta_every_direction(study, radius):
    """Largest theta held at the border in each of the NLP's directions, by bisection on the analysis.

    The NLP (cauto_opt.study.gradient) checks the tendon lengths at dl = 0 (geometric border) and
    the tensions at the equilibrium; so does this brute force (geometric bound ``hi``, analysis with
    ``StrokeCheck.IGNORE``). The analysis' default also checks the lengths at the equilibrium
    elongation (stricter), which the stored metric uses (last assertion of the test).
    """
    d = study.base.replace(tendon_radius_m=float(radius))
    phi = 2.0 * np.pi * np.arange(DIRECTIONS) / DIRECTIONS
    hi = theta_max_per_direction(d, phi)
    lo = np.zeros_like(hi)
    lc = wrench_load_case(study.load_cases[0])
    settings = FeasibilitySettings(stroke=StrokeCheck.IGNORE)
    ok_hi = wrench_feasibility_batch(d, hi, phi, lc, settings).feasible
    lo = np.where(ok_hi, hi, lo)
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        ok = wrench_feasibility_batch(d, mid, phi, lc, settings).feasible
        lo = np.where(ok | ok_hi, np.where(ok_hi, lo, mid), lo)
        hi = np.where(ok | ok_hi, hi, mid)
    return float(np.min(lo))


def test_gradient_with_statics_agrees_with_brute_force(tmp_path):
    f = tmp_path / "gradw.toml"
    f.write_text(textwrap.dedent(STUDY))
    study = load_study(f)
    s = run_study(study, RunOptions(results_dir=tmp_path / "r", workers=1, progress=ProgressMode.NEVER, report=False))
    with StudyStore(s.directory / DATABASE_NAME) as st:
        evs = st.evaluations()
    starts = [e for e in evs if e.task.kind is TaskKind.START]
    assert len(starts) == 2 and all(e.result.message == "" for e in starts), [e.result.message for e in starts]
    r_opt = [e.values["tendon_radius_m"] for e in starts]
    assert r_opt[0] == pytest.approx(r_opt[1], abs=1e-6)  # both starts reach the same optimum
    theta_nlp = starts[0].result.profiles[NLP_OBJECTIVE_PROFILE][0]
    # Brute force on the analysis (an independent formulation: fixed point + certificate, not the
    # NLP): a coarse scan of the radius, then golden-section search around the best scan point.
    radii = np.linspace(0.012, 0.040, 8)
    vals = [_theta_every_direction(study, r) for r in radii]
    k = int(np.argmax(vals))
    a, b = radii[max(k - 1, 0)], radii[min(k + 1, len(radii) - 1)]
    c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    fc, fd = _theta_every_direction(study, c), _theta_every_direction(study, d)
    for _ in range(_GOLDEN_ITER):
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - _GOLDEN * (b - a)
            fc = _theta_every_direction(study, c)
        else:
            a, c, fc = c, d, fd
            d = a + _GOLDEN * (b - a)
            fd = _theta_every_direction(study, d)
    r_brute, theta_brute = (c, fc) if fc >= fd else (d, fd)
    print(f"NLP r = {r_opt[0]:.6f} m theta = {math.degrees(theta_nlp):.4f} deg; "
          f"brute force r = {r_brute:.6f} m theta = {math.degrees(theta_brute):.4f} deg")  # fmt: skip
    assert theta_nlp == pytest.approx(theta_brute, rel=5e-3)
    assert r_opt[0] == pytest.approx(r_brute, rel=5e-3)
    # The stored metric of the optimum comes from the common evaluation (pose grid), not from the NLP.
    res = analyse(study, evs)
    assert res.best.task.kind is TaskKind.START
    assert res.best.result.metrics["wrench_theta_all_directions_rad"] <= theta_nlp * (1 + 5e-3)


def test_gradient_refuses_what_it_cannot_model(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(textwrap.dedent(STUDY).replace('base_roll_deg = 10.0', 'wrench_box = [1.0, 0, 0, 0, 0, 0]'))
    with pytest.raises(InputError) as e:
        load_study(f)
    assert e.value.field == "load_cases[0].wrench_box"
    f.write_text(textwrap.dedent(STUDY).replace('field = "tendon_radius_m"', 'field = "spool_radius_m"'))
    with pytest.raises(InputError) as e:
        load_study(f)
    assert e.value.field == "variables[0].field"
