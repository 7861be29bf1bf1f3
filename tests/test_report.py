"""Report: self-contained HTML, every referenced file exists, rebuilt from storage without evaluating."""

import csv
import json
import re
import textwrap
from pathlib import Path

import pytest

import cauto_opt.study.evaluate as evaluate_module
import cauto_opt.study.wrench_metrics as wrench_module
from cauto_opt.cli.main import main
from cauto_opt.errors import InputError
from cauto_opt.report.build import build_report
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
metric = "peak_servo_torque_Nm"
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
    s = run_study(load_study(f), RunOptions(results_dir=tmp / "results", workers=1, progress=ProgressMode.NEVER))
    return s.directory


def _references(html):
    return re.findall(r'(?:href|src)="([^"]+)"', html)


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
    assert "<script" not in html and "<link" not in html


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
    assert len(rows) == 13 and {"wrench_theta_all_directions_rad", "peak_tension_N", "feasible"} <= set(rows[0])
    tr = [e for e in summary["extras"]]
    assert "tendon_range" in tr


def test_report_rebuild_does_not_evaluate(built, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("the report must not evaluate designs")

    monkeypatch.setattr(evaluate_module, "evaluate_design", boom)
    monkeypatch.setattr(evaluate_module, "run_task", boom)
    monkeypatch.setattr(evaluate_module, "geometric_metrics", boom)
    monkeypatch.setattr(wrench_module, "wrench_metrics", boom)
    before = json.loads((built / "summary.json").read_text())
    (built / "report.html").unlink()
    assert main(["study", "report", str(built)]) == 0
    assert (built / "report.html").is_file()
    after = json.loads((built / "summary.json").read_text())
    assert after["best"] == before["best"] and after["n_evaluations"] == before["n_evaluations"]


def test_report_of_unknown_study_is_an_input_error(tmp_path):
    assert main(["study", "report", "nope", "--results", str(tmp_path)]) == 2
    with pytest.raises(InputError):
        build_report(Path(tmp_path) / "nope")
