"""Report: self-contained HTML, every referenced file exists, rebuilt from storage without evaluating."""

import csv
import json
import re
import textwrap
from pathlib import Path

import pytest

import cauto_opt.study.evaluate as evaluate_module
import cauto_opt.study.workers as workers_module
import cauto_opt.study.wrench_metrics as wrench_module
from cauto_opt.cli.main import main
from cauto_opt.errors import InputError
from cauto_opt.report.build import build_report, report_run
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
from cauto_opt.study.schema import load_study

STUDY = """
[study]
name = "rep"
title = "Report test"
method = "pareto"

[base]
preset = "larmbot"

[[variables]]
field = "tendon_radius_m"
lower = 0.014
upper = 0.044
points = 4

[[variables]]
field = "tendon_length_max_m"
lower = 0.134
upper = 0.142
points = 3

[[load_cases]]
name = "upright"

[[objectives]]
metric = "wrench_theta_all_directions_rad"

[[objectives]]
metric = "servo_torque_needed_Nm"
sense = "minimize"

[[constraints]]
metric = "servo_range_excess_rad"
max = 0.0

[evaluation]
n_theta = 8
n_phi = 24

[report]
extras = ["tendon_range", "experiment_trajectory"]
"""


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    f = tmp / "rep.toml"
    f.write_text(textwrap.dedent(STUDY))
    s = report_run(run_study(load_study(f), RunOptions(results_dir=tmp / "results", workers=1, progress=ProgressMode.NEVER)))
    return s.directory


def _references(html):
    """href and src of the page's elements (not the strings inside the inline plotly.js library)."""
    return re.findall(r'(?:href|src)="([^"]+)"', re.sub(r"<script\b[^>]*>.*?</script>", "", html, flags=re.S))


def test_every_referenced_file_exists_and_html_is_self_contained(built):
    html = (built / "report.html").read_text()
    refs = _references(html)
    files = [r for r in refs if not r.startswith("data:")]
    assert files, "the report links its figure and table files"
    for r in files:
        assert not re.match(r"^[a-z]+://", r), f"external resource {r}"
        assert (built / r).is_file(), f"report references missing file {r}"
    embedded = [r for r in refs if r.startswith("data:image/png;base64,")]
    summary = json.loads((built / "summary.json").read_text())
    assert len(embedded) == len(summary["figures"]) >= 5
    for fig in summary["figures"]:
        assert (built / fig).is_file() and (built / fig).with_suffix(".svg").is_file()
        assert fig in html  # each figure is linked from the report
    assert not re.search(r"<script[^>]*\bsrc=", html) and "<link" not in html  # scripts inline (plotly views)


def test_report_content(built):
    html = (built / "report.html").read_text()
    for section in ("Best design against the baseline", "Pareto front", "Provenance", "Study definition",
                    "tendon length range", "Experiment trajectory", "study file SHA-256", "git commit"):  # fmt: skip
        assert section in html, section
    summary = json.loads((built / "summary.json").read_text())
    assert summary["n_evaluations"] == 1 + 12
    assert summary["best"]["kind"] == "sample"
    assert set(summary["best"]["values"]) == {"tendon_radius_m", "tendon_length_max_m"}
    assert summary["baseline"]["values"] == {"tendon_radius_m": 0.034, "tendon_length_max_m": 0.138}
    with (built / "tables" / "designs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 13 and {"wrench_theta_all_directions_rad", "tension_limit_needed_N", "feasible"} <= set(rows[0])
    tr = [e for e in summary["extras"]]
    assert "tendon_range" in tr


def test_report_rebuild_does_not_evaluate(built, monkeypatch, capsys):
    def boom(*a, **k):
        raise AssertionError("the report must not evaluate designs")

    monkeypatch.setattr(evaluate_module, "evaluate_design", boom)
    monkeypatch.setattr(workers_module, "run_task", boom)
    monkeypatch.setattr(evaluate_module, "geometric_metrics", boom)
    monkeypatch.setattr(wrench_module, "wrench_metrics", boom)
    before = json.loads((built / "summary.json").read_text())
    (built / "report.html").unlink()
    monkeypatch.setenv("CAUTO_OPT_PROGRESS", "1")  # the CLI passes a real progress to the build
    assert main(["study", "report", str(built)]) == 0
    assert (built / "report.html").is_file()
    err = capsys.readouterr().err
    assert re.search(r"study report: (\d+)/\1 \(100 %\)", err), err
    after = json.loads((built / "summary.json").read_text())
    assert after["best"] == before["best"] and after["n_evaluations"] == before["n_evaluations"]


def test_report_of_unknown_study_is_an_input_error(tmp_path):
    assert main(["study", "report", "nope", "--results", str(tmp_path)]) == 2
    with pytest.raises(InputError):
        build_report(Path(tmp_path) / "nope")


# ------------------------------------------------------------------- display names and units


def _table_after(html, heading):
    """Rows (lists of cell texts) of the first table after ``heading``."""
    import html as _html

    part = html[html.index(heading):]
    table = part[part.index("<table>"):part.index("</table>")]
    rows = re.findall(r"<tr>(.*?)</tr>", table, flags=re.S)
    return [[_html.unescape(c) for c in re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", r, flags=re.S)] for r in rows]


def test_metric_table_shows_metricinfo_labels_units_and_display_values(built):
    """Each metric row: the MetricInfo label (not the SI key), its display unit, and the stored SI
    value times display_scale; the SI key only in the column that says so."""
    from cauto_opt.study.metrics import METRICS, Metric

    html = (built / "report.html").read_text()
    summary = json.loads((built / "summary.json").read_text())
    rows = _table_after(html, "Best design against the baseline")
    assert rows[0] == ["quantity", "unit", "baseline (prototype)", "best", "CSV column (SI units)"]
    by_key = {r[-1]: r for r in rows[1:]}
    shown = [m for m in Metric if m.value in summary["baseline"]["metrics"]]
    assert len(shown) >= 10
    units = {"mm^2": "mm²", "deg^2": "deg²"}
    for m in shown:
        info = METRICS[m]
        quantity, unit, base, best, key = by_key[m.value]
        assert quantity == info.label and "_" not in quantity, (m, quantity)
        assert unit == units.get(info.display_unit, info.display_unit), (m, unit)
        for cell, role in ((base, "baseline"), (best, "best")):
            want = info.display(summary[role]["metrics"][m.value])
            assert float(cell) == pytest.approx(want, rel=1e-5, abs=1e-9), (m, role, cell, want)
    # the variables: name and unit from the key's suffix, the stored SI value
    quantity, unit, base, _, key = by_key["tendon_radius_m"]
    assert (quantity, unit, float(base)) == ("tendon radius", "m", 0.034)


def test_objectives_and_gains_use_display_names(built):
    from cauto_opt.study.metrics import METRICS, Metric

    html = (built / "report.html").read_text()
    info = METRICS[Metric.WRENCH_THETA_ALL_DIRECTIONS]
    assert f"maximise {info.label} [deg]" in html
    assert f"<p>{info.label}: baseline " in html  # gain line in deg, under the label
    assert "pose grid per design (θ × φ)" in html


def test_selection_criterion_explains_a_tie_broken_by_the_second_objective():
    """The mass sweep's case: 0 kg and 0.5 kg tie exactly in the first objective; the smaller tension
    limit needed (0.5 kg) wins, and the report says so with both values (synthetic evaluations)."""
    import tomllib

    from cauto_opt.report.html import _selection_html
    from cauto_opt.study.evaluate import DesignResult, Evaluation, Status, Task, TaskKind
    from cauto_opt.study.methods import analyse
    from cauto_opt.study.schema import study_from_dict

    text = (Path(__file__).resolve().parents[1] / "studies" / "larmbot_paper.toml").read_text()
    study = study_from_dict(tomllib.loads(text), source_text=text)
    rows = [(TaskKind.BASELINE, 0.8, 0.974, 18.19), (TaskKind.SAMPLE, 0.0, 0.9768, 19.80),
            (TaskKind.SAMPLE, 0.5, 0.9768, 18.80), (TaskKind.SAMPLE, 1.0, 0.9688, 17.78)]  # fmt: skip
    evs = [Evaluation(Task(f"k{i}", i, kind, {"carried_mass_kg": m}), {"carried_mass_kg": m},
                      DesignResult(Status.OK, {"wrench_feasible_fraction": f, "tension_limit_needed_N": t}), 0.0, "test")
           for i, (kind, m, f, t) in enumerate(rows)]  # fmt: skip
    res = analyse(study, evs)
    assert res.best.values == {"carried_mass_kg": 0.5}
    out = _selection_html(study, res)
    assert "the largest wrench-feasible fraction" in out and "ranked by the smallest tension limit needed to hold the whole geometric workspace" in out
    assert "2 candidates tie exactly" in out
    assert "carried mass 0.5 kg: 18.8 N against carried mass 0 kg: 19.8 N" in out
    ranked = _table_after(out, "in that order")
    assert [r[1] for r in ranked[1:]] == ["carried mass 0.5 kg", "carried mass 0 kg", "carried mass 1 kg"]
    assert ranked[2][-1].startswith("ties with the best in the wrench-feasible fraction")
    assert ranked[3][-1].startswith("worse in the wrench-feasible fraction")


# ------------------------------------------------------------------- binding limits


def test_binding_limit_table_and_csv_name_the_stored_limits(built):
    """Per design, the table's limits and direction counts are those of the stored profiles
    (readable names), counts sum to the number of directions; the CSV has every direction."""
    from collections import Counter

    from cauto_opt.analysis.wrench.plots import binding_label
    from cauto_opt.study.storage import StudyStore

    html = (built / "report.html").read_text()
    summary = json.loads((built / "summary.json").read_text())
    assert "Which limit stops each direction" in html
    assert "figures/binding_limits.png" in summary["figures"]
    with StudyStore.open_existing(built / "study.sqlite") as store:
        evs = {e.task.key: e for e in store.evaluations()}
    for role in ("baseline", "best"):
        raw = evs[summary[role]["key"]].result.profiles["wrench_binding"][:-1]  # closed curve
        want = Counter(binding_label(b) for b in raw)
        heading = next(h for h in re.findall(r"<h3>([^<]*)</h3>", html) if h.startswith(role))
        rows = _table_after(html, f"<h3>{heading}</h3>")[1:]
        got = {r[0]: int(r[1].split(" of ")[0]) for r in rows}
        assert got == dict(want), role
        assert all(r[1].endswith(f" of {len(raw)}") for r in rows)
        assert not any("[" in r[0] or "_" in r[0] for r in rows)  # readable, not tension_max[1]
    with (built / "tables" / "binding_limits.csv").open() as fh:
        csv_rows = list(csv.DictReader(fh))
    n_phi = 24
    assert len(csv_rows) == 2 * n_phi
    assert all(r["binding_readable"] == binding_label(r["binding"]) for r in csv_rows)


def test_binding_label_readable_names():
    from cauto_opt.analysis.wrench.plots import binding_label

    assert binding_label("tension_max[1]") == "tension max, tendon 1"
    assert binding_label("bending_limit") == "bending limit"
    assert (binding_label("tendon_length_min[1]+tension_min[4]+tension_min[3]")
            == "tension min, tendons 3, 4 + tendon length min, tendon 1")  # fmt: skip
    assert binding_label("tendon_length_max[2]") == "tendon length max, tendon 2"
    assert binding_label("straight pose infeasible") == "straight pose infeasible"


def test_binding_summary_merges_a_run_across_phi_zero():
    import numpy as np

    from cauto_opt.analysis.wrench.plots import binding_summary

    phi = np.arange(8) * (2 * np.pi / 8)
    theta = np.radians([14, 13, 15, 15, 15, 12, 11, 10])
    labels = ["tension_max[1]", "tension_max[1]", "bending_limit", "bending_limit", "bending_limit",
              "tension_min[2]", "tension_max[1]", "tension_max[1]"]  # fmt: skip
    runs = {r.label: r for r in binding_summary(phi, theta, labels)}
    a = runs["tension max, tendon 1"]
    assert a.n_directions == 4 and a.phi_ranges_rad == ((phi[6], phi[1]),)  # 270..45 deg across 0
    assert (np.degrees(a.theta_min_rad), np.degrees(a.theta_max_rad)) == pytest.approx((10.0, 14.0))
    assert runs["bending limit"].phi_ranges_rad == ((phi[2], phi[4]),)
    assert [r.n_directions for r in binding_summary(phi, theta, labels)] == [4, 3, 1]


# ------------------------------------------------------------------- wrench map figures


@pytest.fixture(scope="module")
def small_ws():
    import math

    from cauto_opt.analysis.wrench.maps import wrench_feasible_workspace
    from cauto_opt.analysis.wrench.problem import LoadCase
    from cauto_opt.model.design import PRESETS

    cases = [LoadCase(payload_kg=0.8, name="0.8 kg"), LoadCase(payload_kg=5.0, name="5 kg")]
    return wrench_feasible_workspace(PRESETS["larmbot"], cases, math.radians(3.0), math.radians(30.0))


def _figures_drawn(monkeypatch):
    import matplotlib.pyplot as plt

    figs = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), real_close(fig)))
    return figs


def test_binding_polar_figure_files_and_legend(small_ws, tmp_path, monkeypatch):
    from cauto_opt.analysis.wrench.plots import binding_label, plot_binding_limits

    figs = _figures_drawn(monkeypatch)
    paths = plot_binding_limits(small_ws, tmp_path, title="larmbot: ")
    assert [p.name for p in paths] == ["wrench_binding.png", "wrench_binding.svg"]
    assert all(p.stat().st_size > 1000 for p in paths)
    legend = [t.get_text() for t in figs[0].legends[0].get_texts()]
    for raw in set(small_ws.binding_per_direction):
        assert f"stops at: {binding_label(raw)}" in legend
    assert "both load cases must hold" in figs[0].axes[0].get_title()
    import dataclasses

    assert plot_binding_limits(dataclasses.replace(small_ws, binding_per_direction=()), tmp_path) == []


def test_feasibility_map_is_two_colours_and_margin_ticks_go_below_zero(small_ws, tmp_path, monkeypatch):
    """The yes/no map has a two-entry legend and no continuous colourbar; a capacity margin that
    spans 0 gets colourbar ticks below 0 (margins shifted so that a third of the poses is negative)."""
    import dataclasses

    import numpy as np

    from cauto_opt.analysis.wrench.plots import plot_wrench_maps

    m = small_ws.map
    inside = m.capacity_margin[m.in_workspace]
    shift = float(np.quantile(inside, 1 / 3))
    ws = dataclasses.replace(small_ws, map=dataclasses.replace(m, capacity_margin=m.capacity_margin - shift))
    figs = _figures_drawn(monkeypatch)
    plot_wrench_maps(ws, tmp_path, title="t: ")
    feasible, margin = figs[0], figs[1]
    assert len(feasible.axes) == 1  # no colourbar axis
    labels = [t.get_text() for t in feasible.axes[0].get_legend().get_texts()]
    assert "feasible (every load case held)" in labels and "not feasible (some load case not held)" in labels
    cbar_ax = margin.axes[1]
    ticks = np.asarray(cbar_ax.get_yticks())
    lo, hi = float(np.min(inside - shift)), float(np.max(inside - shift))
    shown = ticks[(ticks >= lo) & (ticks <= hi)]
    assert np.any(shown < 0.0) and np.any(shown == 0.0) and np.any(shown > 0.0), shown
    assert "both load cases must hold" in margin.axes[0].get_title() and "θ" in margin.axes[0].get_title()


# ------------------------------------------------------------------- progress


def test_report_build_advances_a_progress_per_step(built):
    import io

    from cauto_opt.progress import Progress

    out = io.StringIO()
    p = Progress("study report", 0, enabled=True, stream=out, interval_s=0.0)
    build_report(built, progress=p)
    lines = out.getvalue().splitlines()
    assert p.total >= 6 and p.done == p.total
    notes = [re.search(r"\[(.*)\]$", ln).group(1) for ln in lines[:-1]]
    assert notes[0] == "sensitivity" and "binding limits" in notes and notes[-1] == "report.html"
    assert lines[-1].startswith(f"study report: {p.total}/{p.total} (100 %)")


def test_every_design_key_label_shows_its_whole_unit():
    """Each design key's displayed unit is its whole unit suffix (no unit fragment left in the name)."""
    from cauto_opt.model.design import design_key_fields
    from cauto_opt.report.labels import key_label

    expected = {"_Nm_per_rad": "N m/rad", "_N_per_m": "N/m", "_kg_m2": "kg m²", "_us": "µs", "_rad_s2": "rad/s²",
                "_rad_s3": "rad/s³", "_rad_s": "rad/s", "_deg": "deg", "_kg": "kg", "_m": "m", "_N": "N"}
    for f in design_key_fields():
        name, unit = key_label(f.name)
        suffix = next((s for s in sorted(expected, key=len, reverse=True) if f.name.endswith(s)), None)
        assert unit == (expected[suffix] if suffix else ""), (f.name, name, unit)
        for fragment in (" N per", " Nm per", " us", " kg"):
            assert not name.endswith(fragment), (f.name, name)
