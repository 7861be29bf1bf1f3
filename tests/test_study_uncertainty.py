"""Uncertainty box of a study: schema, worst case over the corners, sensitivity of the optimum, resume.

The reference values are independent computations: every design rebuilt by hand with the uncertain
parameters set (``Design.replace``) and analysed by the wrench analysis itself
(:func:`cauto_opt.study.wrench_metrics.wrench_metrics`), the worst case and the selections redone
by plain loops; the compression window at the optimum's border against its closed form.
"""

import itertools
import json
import math
import sqlite3
import textwrap

import pytest

from cauto_opt.errors import InputError
from cauto_opt.report.build import SUMMARY_NAME, build_report
from cauto_opt.report.uncertainty_section import plot_uncertainty, uncertainty_html, uncertainty_summary
from cauto_opt.study.evaluate import TaskKind
from cauto_opt.study.methods import analyse, tasks_for
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
from cauto_opt.study.schema import Robust, load_study
from cauto_opt.study.storage import DATABASE_NAME, StudyStore
from cauto_opt.study.uncertainty import UNCERTAINTY_ARTIFACT, border_limits, sensitivity_table
from cauto_opt.study.wrench_metrics import wrench_metrics

KC, KB = "axial_stiffness_N_per_m", "bending_stiffness_Nm_per_rad"
THETA = "wrench_theta_all_directions_rad"
FRACTION = "wrench_feasible_fraction"
FRACTION_MIN = 0.7

STUDY = """
[study]
name = "{name}"
method = "grid"

[base]
preset = "larmbot"
bending_angle_max_deg = 45.0
tendon_length_min_m = 0.112
tendon_length_max_m = 0.142

[[variables]]
field = "tendon_radius_m"
lower = 0.020
upper = 0.024
points = 3

[[load_cases]]
name = "upright"

[[objectives]]
metric = "wrench_theta_all_directions_rad"

[[constraints]]
metric = "wrench_feasible_fraction"
min = {fraction_min}

[uncertainty]
robust = "{robust}"
parameters = [{{field = "axial_stiffness_N_per_m", relative = 0.2}}, {{field = "bending_stiffness_Nm_per_rad", relative = 0.2}}]

[evaluation]
n_theta = 6
n_phi = 8
"""


def _file(tmp_path, name="unc", robust="worst_case", fraction_min=0.5, text=None):
    p = tmp_path / f"{name}.toml"
    p.write_text(text if text is not None else textwrap.dedent(STUDY.format(name=name, robust=robust, fraction_min=fraction_min)))
    return p


def _options(tmp_path, report=False):
    return RunOptions(results_dir=tmp_path / "results", workers=1, progress=ProgressMode.NEVER, report=report)


def _hand(study, radius, **params):
    """Wrench metrics of the design with ``radius`` and the parameters set by hand (the analysis itself)."""
    d = study.base.replace(tendon_radius_m=radius, **params)
    n = study.evaluation
    return wrench_metrics(d, study.load_cases, n.n_theta, n.n_phi, with_peak=False)[0]


# ---------------------------------------------------------------------------------------------
# schema
# ---------------------------------------------------------------------------------------------
def test_box_parses_with_corners_in_bit_order(tmp_path):
    s = load_study(_file(tmp_path))
    u = s.uncertainty
    assert u.robust is Robust.WORST_CASE and u.sensitivity and s.worst_case
    assert [p.field for p in u.parameters] == [KC, KB]
    kc, kb = s.base.axial_stiffness_N_per_m, s.base.bending_stiffness_Nm_per_rad
    assert u.parameters[0].bounds(s.base) == pytest.approx((0.8 * kc, 1.2 * kc), rel=1e-15)
    # corner j: parameter i high iff bit i of j
    expected = [(0.8 * kc, 0.8 * kb), (1.2 * kc, 0.8 * kb), (0.8 * kc, 1.2 * kb), (1.2 * kc, 1.2 * kb)]
    assert [(c[KC], c[KB]) for c in u.corners(s.base)] == [pytest.approx(x, rel=1e-15) for x in expected]
    # the method's tasks, then one perturbed task per design and single-parameter change
    tasks = tasks_for(s)
    main = [t for t in tasks if t.kind is not TaskKind.PERTURBED]
    perturbed = [t for t in tasks if t.kind is TaskKind.PERTURBED]
    assert len(main) == 1 + 3 and len(perturbed) == 4 * len(main) and len({t.key for t in tasks}) == len(tasks)
    assert all(t.index > max(m.index for m in main) for t in perturbed)
    absolute = _file(tmp_path, "abs", text=_file(tmp_path).read_text().replace(
        '{field = "axial_stiffness_N_per_m", relative = 0.2}', '{field = "axial_stiffness_N_per_m", lower = 30000.0, upper = 55000.0}'))  # fmt: skip
    assert load_study(absolute).uncertainty.parameters[0].bounds(s.base) == (30000.0, 55000.0)


_BOX = '[{field = "axial_stiffness_N_per_m", relative = 0.2}, {field = "bending_stiffness_Nm_per_rad", relative = 0.2}]'


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ('robust = "worst_case"', 'robust = "worst"', "uncertainty.robust"),
        ('robust = "worst_case"', 'robustness = "worst_case"', "uncertainty.robustness"),
        ('robust = "worst_case"', "sensitivity = 1", "uncertainty.sensitivity"),
        (_BOX, "[]", "uncertainty.parameters"),
        (_BOX, '{field = "axial_stiffness_N_per_m", relative = 0.2}', "uncertainty.parameters"),
        (_BOX, '[{field = "axial_stifness_N_per_m", relative = 0.2}]', "uncertainty.parameters[0].field"),
        (_BOX, '[{field = "tendon_radius_m", relative = 0.2}]', "uncertainty.parameters[0].field"),  # a study variable
        (_BOX, '[{field = "axial_stiffness_N_per_m", relativ = 0.2}]', "uncertainty.parameters[0].relativ"),
        (_BOX, '[{field = "axial_stiffness_N_per_m", relative = 1.5}]', "uncertainty.parameters[0].relative"),
        (_BOX, '[{field = "axial_stiffness_N_per_m", relative = 0.0}]', "uncertainty.parameters[0].relative"),
        (_BOX, '[{field = "axial_stiffness_N_per_m", relative = "20 %"}]', "uncertainty.parameters[0].relative"),
        (_BOX, '[{field = "axial_stiffness_N_per_m", relative = 0.2, lower = 1.0}]', "uncertainty.parameters[0].lower"),
        (_BOX, '[{field = "axial_stiffness_N_per_m", lower = 40000.0}]', "uncertainty.parameters[0].upper"),
        (_BOX, '[{field = "axial_stiffness_N_per_m", lower = 60000.0, upper = 40000.0}]', "uncertainty.parameters[0].upper"),
        (_BOX, '[{field = "axial_stiffness_N_per_m", lower = 55000.0, upper = 60000.0}]', "uncertainty.parameters[0].lower"),
        (_BOX, '[{field = "axial_stiffness_N_per_m", relative = 0.2}, {field = "axial_stiffness_N_per_m", relative = 0.1}]',
         "uncertainty.parameters.field"),
        # a corner below the base's tension_min_N = 0.5 N is not a design
        (_BOX, '[{field = "tension_max_N", lower = 0.1, upper = 60.0}]', "uncertainty.parameters"),
        (_BOX, "[" + ", ".join(f'{{field = "{f}", relative = 0.1}}' for f in (
            KC, KB, "tendon_stiffness_N_per_m", "torsional_stiffness_Nm_per_rad", "spool_radius_m", "tension_max_N",
            "carried_mass_kg")) + "]", "uncertainty.parameters"),  # seven parameters: more than 6
        ('method = "grid"', 'method = "gradient"', "study.method"),
    ],
)
def test_bad_box_is_refused_with_the_field_named(tmp_path, old, new, field):
    text = _file(tmp_path).read_text()
    assert old in text
    with pytest.raises(InputError) as e:
        load_study(_file(tmp_path, "bad", text=text.replace(old, new, 1)))
    assert e.value.field == field, str(e.value)


def test_definition_hash_follows_the_box(tmp_path):
    s = load_study(_file(tmp_path))
    text = _file(tmp_path).read_text()
    wider = load_study(_file(tmp_path, "w", text=text.replace('"axial_stiffness_N_per_m", relative = 0.2', '"axial_stiffness_N_per_m", relative = 0.25')))
    nominal = load_study(_file(tmp_path, "n", text=text.replace('robust = "worst_case"', 'robust = "nominal"')))
    start = text.index("[uncertainty]")
    without = load_study(_file(tmp_path, "o", text=text[:start] + text[text.index("[evaluation]"):]))
    commented = load_study(_file(tmp_path, "c", text="# the box is a guess\n" + text))
    hashes = {s.definition_hash, wider.definition_hash, nominal.definition_hash, without.definition_hash}
    assert len(hashes) == 4
    assert commented.definition_hash == s.definition_hash
    assert without.uncertainty is None and not without.worst_case


# ---------------------------------------------------------------------------------------------
# worst case, sensitivity, resume (one run of a 3-design study)
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def robust_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robust")
    # the feasible fraction must stay >= FRACTION_MIN: at the nominal every design keeps it, at the
    # corners with the stiffer backbone only some do
    study = load_study(_file(tmp, fraction_min=FRACTION_MIN))
    summary = run_study(study, _options(tmp))
    with StudyStore(summary.directory / DATABASE_NAME) as s:
        evs, artifacts = s.evaluations(), s.artifacts()
    return tmp, study, summary, evs, artifacts


def _by_hand(study):
    """Every design of the grid at the nominal and at every corner, by hand: {radius: [metrics...]}."""
    kc, kb = study.base.axial_stiffness_N_per_m, study.base.bending_stiffness_Nm_per_rad
    points = [{}] + [{KC: a * kc, KB: b * kb} for b, a in itertools.product((0.8, 1.2), (0.8, 1.2))]
    radii = list(study.variables[0].grid()) + [study.base.tendon_radius_m]
    return points, {r: [_hand(study, r, **p) for p in points] for r in radii}


def test_worst_case_is_the_worst_over_the_corners_evaluated_by_hand(robust_run):
    _tmp, study, _summary, evs, _art = robust_run
    res = analyse(study, evs)
    _points, hand = _by_hand(study)
    for e in res.evaluations:
        r = e.values["tendon_radius_m"]
        m = e.result.metrics
        print(r, [h[THETA] for h in hand[r]], [h[FRACTION] for h in hand[r]])
        assert m[THETA] == pytest.approx(hand[r][0][THETA], rel=1e-12)  # the nominal kept under its own name
        assert m["box_min:" + THETA] == pytest.approx(min(h[THETA] for h in hand[r]), rel=1e-12)
        assert m["box_max:" + THETA] == pytest.approx(max(h[THETA] for h in hand[r]), rel=1e-12)
        assert m["box_min:" + FRACTION] == pytest.approx(min(h[FRACTION] for h in hand[r]), rel=1e-12)
        assert e.result.profiles["box_points:" + THETA] == pytest.approx([h[THETA] for h in hand[r]], rel=1e-12)
    # the robust choice: the largest worst-case angle among designs whose fraction is >= FRACTION_MIN at every point
    ok = [r for r in study.variables[0].grid() if min(h[FRACTION] for h in hand[r]) >= FRACTION_MIN]
    assert ok and len(ok) < 3, "the worst case of the constraint must rule out some designs, not all"
    assert all(h[0][FRACTION] >= FRACTION_MIN for r, h in hand.items() if r in study.variables[0].grid())  # not the nominal
    assert [f for e, f in zip(res.evaluations, res.feasible, strict=True) if e.task.kind is TaskKind.SAMPLE] == \
        [r in ok for r in study.variables[0].grid()]  # fmt: skip
    robust = max(ok, key=lambda r: min(h[THETA] for h in hand[r]))
    assert res.best.values["tendon_radius_m"] == robust
    # the nominal choice is a different problem: the constraint and the objective at the nominal only
    nominal = max((r for r in study.variables[0].grid() if hand[r][0][FRACTION] >= FRACTION_MIN), key=lambda r: hand[r][0][THETA])
    assert analyse(study, evs, worst_case=False).best.values["tendon_radius_m"] == nominal


def test_sensitivity_and_box_tables_equal_independent_evaluations(robust_run):
    tmp, study, summary, evs, artifacts = robust_run
    res = analyse(study, evs)
    rows = sensitivity_table(study, res)
    assert [(r["parameter"], r["side"]) for r in rows] == [(None, "nominal"), (KC, "low"), (KC, "high"), (KB, "low"), (KB, "high")]
    grid = study.variables[0].grid()
    for row in rows[1:]:
        hand = {r: _hand(study, r, **{row["parameter"]: row["value"]}) for r in grid}
        feasible = [r for r in grid if hand[r][FRACTION] >= FRACTION_MIN]
        print(row["parameter"], row["side"], {r: (h[THETA], h[FRACTION]) for r, h in hand.items()})
        if not feasible:
            assert row["optimum"] is None
        else:
            best = max(feasible, key=lambda r: hand[r][THETA])  # first in grid order on ties, as the method
            assert row["optimum"]["values"]["tendon_radius_m"] == best
            assert row["optimum"]["objectives"][THETA] == pytest.approx(hand[best][THETA], rel=1e-12)
        for role in ("best", "baseline", "nominal_optimum"):
            r = row[role]["values"]["tendon_radius_m"]
            own = hand[r] if r in hand else _hand(study, r, **{row["parameter"]: row["value"]})
            assert row[role]["objectives"][THETA] == pytest.approx(own[THETA], rel=1e-12), role
            assert row[role]["feasible"] == (own[FRACTION] >= FRACTION_MIN)
    # the chosen designs at every corner of the box (artifact), against the designs rebuilt by hand
    _points, hand = _by_hand(study)
    box = artifacts[UNCERTAINTY_ARTIFACT]["box"]
    for role in ("best", "baseline", "nominal_optimum"):
        r = box[role]["values"]["tendon_radius_m"]
        got = [p["metrics"][THETA] for p in box[role]["points"]]
        assert got == pytest.approx([h[THETA] for h in hand[r]], rel=1e-12), role
    # what the report shows (and summary.json holds) carries the same numbers
    s = uncertainty_summary(study, res, artifacts)
    assert s["robust"] == "worst_case" and s["corners"] == 4 and s["artifact_current"]
    assert s["sensitivity"] == rows
    best_r = res.best.values["tendon_radius_m"]
    assert s["box"]["best"]["worst"]["objectives"][THETA] == pytest.approx(min(h[THETA] for h in hand[best_r]), rel=1e-12)
    assert s["box"]["best"]["worst"]["feasible_everywhere"] == (min(h[FRACTION] for h in hand[best_r]) >= FRACTION_MIN)
    html = uncertainty_html(study, s)
    assert "Uncertain parameters: how the optimum moves" in html and "corners" in html
    assert plot_uncertainty(study, s, tmp / "figures").is_file()


@pytest.mark.slow
def test_report_and_summary_json_show_the_box(robust_run):
    _tmp, study, summary, evs, artifacts = robust_run
    build_report(summary.directory)
    data = json.loads((summary.directory / SUMMARY_NAME).read_text())
    expected = uncertainty_summary(study, analyse(study, evs), artifacts)
    assert data["uncertainty"]["sensitivity"] == json.loads(json.dumps(expected["sensitivity"]))
    assert data["n_evaluations"] == 1 + 3  # the method's designs; the perturbed ones counted apart
    assert data["uncertainty"]["n_perturbed_evaluations"] == 4 * 4
    assert "figures/uncertainty.png" in data["figures"]
    report = (summary.directory / "report.html").read_text()
    assert "Uncertain parameters: how the optimum moves" in report and "(worst case)" in report


def test_resume_computes_only_what_is_missing(robust_run, tmp_path):
    _tmp, study, summary, evs, _art = robust_run
    import shutil

    copy = tmp_path / "results" / study.name
    shutil.copytree(summary.directory, copy)
    again = run_study(study, _options(tmp_path))
    assert (again.n_computed, again.n_stored_before) == (0, len(evs))
    # lose a sample and two perturbed tasks (as a killed run would), resume
    lost = [e.task.key for e in evs if e.task.kind is TaskKind.SAMPLE][:1] + [e.task.key for e in evs if e.task.kind is TaskKind.PERTURBED][:2]
    con = sqlite3.connect(copy / DATABASE_NAME)
    con.executemany("DELETE FROM evaluations WHERE key = ?", [(k,) for k in lost])
    con.commit()
    con.close()
    resumed = run_study(study, _options(tmp_path))
    assert (resumed.n_computed, resumed.n_stored_before) == (3, len(evs) - 3)
    with StudyStore(copy / DATABASE_NAME) as s:
        after = {e.task.key: e for e in s.evaluations()}
    before = {e.task.key: e for e in evs}
    assert set(after) == set(before)
    for k in lost:
        for m, v in before[k].result.metrics.items():
            assert after[k].result.metrics[m] == pytest.approx(v, rel=1e-12, abs=1e-15), (k, m)
    # a changed box is another study: refused without --fresh
    wider = load_study(_file(tmp_path, text=_file(tmp_path).read_text().replace("relative = 0.2}]", "relative = 0.3}]")))
    with pytest.raises(InputError, match="--fresh"):
        run_study(wider, _options(tmp_path))


def test_border_limits_show_the_knife_edge_against_the_closed_form(tmp_path):
    """At r = 22 mm, l in [112, 142] mm, ell = 129 mm the smallest wrench-feasible angle is the stroke
    cap (l_max - l_min) / (2 r) toward a tendon, where the compression window of the tendon-length
    limits closes at its midpoint (l_max + l_min) / 2 - ell = -2 mm (closed form of the arc model:
    l_i = ell + dl - theta r cos(phi - alpha_i))."""
    study = load_study(_file(tmp_path, robust="nominal"))
    from cauto_opt.study.evaluate import Evaluation, Task, evaluate_design

    values = {"tendon_radius_m": 0.022}
    ev = Evaluation(Task("k", 1, TaskKind.SAMPLE, values), values, evaluate_design(study, values), 0.0, "test")
    b = border_limits(study, ev)
    r, lmin, lmax, ell = 0.022, 0.112, 0.142, 0.129
    theta = math.radians(b["theta_deg"])
    assert theta == pytest.approx((lmax - lmin) / (2 * r), abs=2e-3)  # the bisection's resolution
    c = b["load_cases"][0]
    lo, hi = c["dl_window_mm"]
    cos = [math.cos(math.radians(b["phi_deg"]) - a) for a in study.base.tendon_angles_rad]
    assert lo == pytest.approx(1e3 * (lmin - ell + theta * r * max(cos)), abs=1e-9)
    assert hi == pytest.approx(1e3 * (lmax - ell + theta * r * min(cos)), abs=1e-9)
    assert 0.5 * (lo + hi) == pytest.approx(1e3 * ((lmax + lmin) / 2 - ell), abs=1e-9)  # -2 mm
    assert 0.0 <= hi - lo < 0.1  # the window all but closed: a knife edge
    assert lo - 1e-6 <= c["dl_mm"] <= hi + 1e-6  # the equilibrium holds every tendon in range
    assert c["axial_load_N"] == pytest.approx(-study.base.axial_stiffness_N_per_m * c["dl_mm"] * 1e-3, rel=1e-12)
    # just beyond the border (the study's binding profile) both stroke limits bind
    beyond = b["binding_beyond"].split("+")
    assert any(x.startswith("tendon_length_max") for x in beyond) and any(x.startswith("tendon_length_min") for x in beyond), beyond
