"""Report section "The paper's experiment from a recording" (extra ``experiment_recording``): a study
records the scripted experiment on the co-simulated board (Python emulator, the twin as plant), the
report shows the section with Table 3 and the five figures, the artifact round-trips through JSON, and
a store without it (or without its files) still renders."""

import base64
import json
import re
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

import cauto_opt.study.experiment_extra as experiment_module  # noqa: E402
from cauto_opt.report.build import build_report, report_run  # noqa: E402
from cauto_opt.report.experiment_section import EMPTY_CELL, experiment_html  # noqa: E402
from cauto_opt.report.twin_sections import sections_html  # noqa: E402
from cauto_opt.study.artifacts import ExperimentFigure, ExperimentRecording, to_json  # noqa: E402
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study  # noqa: E402
from cauto_opt.study.schema import Extra, load_study  # noqa: E402
from cauto_opt.study.storage import StudyStore  # noqa: E402

TITLE = "The paper's experiment from a recording"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"  # PNG file signature (PNG spec, section 5.2)

STUDY = """
[study]
name = "experiment_recording"
title = "Experiment recording test"
method = "grid"

[base]
preset = "larmbot"

[[variables]]
field = "carried_mass_kg"
lower = 0.5
upper = 1.0
points = 2

[[objectives]]
metric = "reach_radius_m"
sense = "maximize"

[evaluation]
n_theta = 6
n_phi = 12

[report]
extras = ["experiment_recording"]
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    # one loop of the scripted stick instead of the stream's four (REPETITIONS, the documented knob):
    # the same pipeline, a shorter recording
    tmp = tmp_path_factory.mktemp("exrec")
    f = tmp / "s.toml"
    f.write_text(textwrap.dedent(STUDY))
    mp = pytest.MonkeyPatch()
    mp.setattr(experiment_module, "REPETITIONS", 1)
    try:
        summary = report_run(run_study(load_study(f), RunOptions(results_dir=tmp / "results", workers=1, progress=ProgressMode.NEVER)))
    finally:
        mp.undo()
    return summary.directory


def _section(html: str) -> str:
    start = html.index(f"<h2 id=\"experiment-recording\">{TITLE.replace(chr(39), '&#x27;')}</h2>")
    end = html.find("<h2", start + 1)
    return html[start:] if end < 0 else html[start:end]


def _stored(run_dir: Path) -> dict:
    from cauto_opt.study.storage import DATABASE_NAME

    with StudyStore.open_existing(run_dir / DATABASE_NAME) as store:
        return store.artifacts()


def test_section_in_the_report_with_table3_and_five_figures(run_dir):
    html = (run_dir / "report.html").read_text(encoding="utf-8")
    sec = _section(html)
    # Table 3: the 8 columns of the experiment package's header, 5 quantities
    table = re.search(r'<table class="experiment-table3">(.*?)</table>', sec, re.S).group(1)
    assert len(re.findall(r"<th[ >]", table)) == 8
    assert len(re.findall(r"<tr>", table)) == 1 + 5
    # the paper's power bound "< 15" escaped; the model has no power (stored ""): an em dash
    assert "&lt; 15" in table and EMPTY_CELL in table
    imgs = re.findall(r'<img alt="[^"]*" src="data:image/png;base64,([^"]+)">', sec)
    assert len(imgs) == 5
    assert all(base64.b64decode(d)[:8] == PNG_MAGIC for d in imgs)
    assert len(re.findall(r"<figcaption>", sec)) == 5
    # which board ran is said
    assert "python emulator" in sec
    # after the twin's experiment-path section when both are present: SECTIONS order
    summary = json.loads((run_dir / "summary.json").read_text())
    assert "experiment_recording" in summary["extras"]
    assert sum(p.startswith("experiment/fig") for p in summary["figures"]) == 5
    # its own phase in the run's timing
    phases = summary["provenance"]["runs"][-1]["phases_s"]
    rec = phases["extras"]["experiment_recording"]
    assert set(rec) >= {"experiment_recording_stream", "experiment_recording_section"}


def test_recording_is_the_stream_record_format(run_dir):
    # the calibration log the stream's --record writes: the calibrate reader takes it
    from cauto_opt.calibration.log import read_log
    from cauto_opt.model.design import PRESETS

    log = read_log(PRESETS["larmbot"], run_dir / "experiment" / "recording.csv")
    art = ExperimentRecording.from_json(_stored(run_dir)["experiment_recording"])
    # one row per acknowledged line (the recorder's count), 1 s held first at 100 Hz
    assert len(log.time_s) == art.stream["record"]["rows"] > 100


def test_artifact_round_trips_through_json(run_dir):
    stored = _stored(run_dir)["experiment_recording"]
    art = ExperimentRecording.from_json(stored)
    assert to_json(art) == json.loads(json.dumps(stored))
    assert ExperimentRecording.from_json(json.loads(json.dumps(to_json(art)))) == art
    assert len(art.figures) == 5 and len(art.table_rows) == 5
    assert art.stream["sim"]["backend"] == "python"
    assert art.repetitions == 1


def test_store_without_the_artifact_renders(run_dir, tmp_path):
    from cauto_opt.study.storage import DATABASE_NAME

    assert TITLE not in sections_html({}, {}, lambda c, p: "")
    # the same store with the artifact removed: the report builds, without the section
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    with StudyStore.open_existing(copy / DATABASE_NAME) as store:
        store._con.execute("DELETE FROM artifacts WHERE name = ?", (Extra.EXPERIMENT_RECORDING.value,))
    html = build_report(copy).read_text(encoding="utf-8")
    assert "experiment-recording" not in html


def test_older_artifact_and_missing_figures():
    # an artifact without the optional fields (stream, repetitions, timings) loads with their defaults,
    # and a figure whose file is gone is named, not a crash
    data = {"title": TITLE, "board": "b", "paragraphs": ["a < b"], "table_header": ["q", "u"], "table_rows": [["x", ""]],
            "figures": [{"file": "experiment/fig08_bending_xy.png", "caption": "c"}], "files": {}, "summary": {}}
    art = ExperimentRecording.from_json(data)
    assert art.stream == {} and art.repetitions == 4 and art.timings is None
    assert art.figures == (ExperimentFigure("experiment/fig08_bending_xy.png", "c"),)
    html = experiment_html(art, [("c", Path("/nonexistent/fig08_bending_xy.png"))])
    assert "<p>a &lt; b</p>" in html and f"<td class=\"\">{EMPTY_CELL}</td>" in html
    assert "Figure not found: experiment/fig08_bending_xy.png" in html
