"""Report sections of the twin, shaped trajectories and calibration:
present, figures embedded, rebuilt from storage without running the twin or any analysis."""

import base64
import dataclasses
import json
import re
import shlex
import textwrap
from html import escape as html_escape

import pytest

pytest.importorskip("mujoco")

import cauto_opt.study.calibration_extra as calibration_module  # noqa: E402
import cauto_opt.study.twin_extra as twin_module  # noqa: E402
import cauto_opt.twin.replay as replay_module  # noqa: E402
from cauto_opt.cli.main import main  # noqa: E402
from cauto_opt.model.design import PRESETS, design_from_dict, design_to_dict  # noqa: E402
from cauto_opt.report.build import report_run  # noqa: E402
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study  # noqa: E402
from cauto_opt.study.schema import load_study  # noqa: E402

STUDY = """
[study]
name = "sections"
title = "Sections test"
method = "grid"

[base]
preset = "larmbot"

[[variables]]
field = "carried_mass_kg"
lower = 0.5
upper = 1.0
points = 2

[[load_cases]]
name = "upright"

[[objectives]]
metric = "wrench_feasible_fraction"

[evaluation]
n_theta = 6
n_phi = 12

[report]
extras = [{extras}]
"""


def _run(tmp, extras, design=None):
    f = tmp / "s.toml"
    f.write_text(textwrap.dedent(STUDY).replace("{extras}", ", ".join(f'"{e}"' for e in extras)))
    study = load_study(f)
    if design is not None:
        study = dataclasses.replace(study, base=design, name=study.name + "_cal")
    return report_run(run_study(study, RunOptions(results_dir=tmp / "results", workers=1, progress=ProgressMode.NEVER))).directory


@pytest.fixture(scope="module")
def twin_report(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("twin"), ["experiment_trajectory", "twin", "shaped_trajectories", "calibration"])


def _page(html):
    """The report without its inline scripts (the plotly.js library holds strings that look like references)."""
    return re.sub(r"<script\b[^>]*>.*?</script>", "", html, flags=re.S)


def _embedded(html):
    return re.findall(r'src="(data:image/(?:png|gif);base64,[^"]+)"', _page(html))


def test_twin_and_shaping_sections_present_and_self_contained(twin_report):
    html = (twin_report / "report.html").read_text()
    for text in ("Digital twin: the experiment path in MuJoCo", "First modes of the twin", "Error maps: project models against the twin",
                 "Animation of the replay", "Shaped trajectories in the twin", "residual sway after the stop",
                 "Calibrated design against the assumed one", "No calibrated design is involved"):  # fmt: skip
        assert text in html, text
    refs = re.findall(r'(?:href|src)="([^"]+)"', _page(html))
    assert not [r for r in refs if re.match(r"^[a-z]+://", r)], "external resources"
    for r in refs:
        if not r.startswith("data:"):
            assert (twin_report / r).is_file(), r
    summary = json.loads((twin_report / "summary.json").read_text())
    pngs = [r for r in refs if r.startswith("data:image/png;base64,")]
    assert len(pngs) == len(summary["figures"])
    for stem in ("twin_replay.png", "shaped_vs_unshaped.png", "twin_errors/tip_error.png", "twin_errors/orientation_error.png"):
        assert f"figures/{stem}" in summary["figures"], stem
    for uri in _embedded(html):
        assert len(base64.b64decode(uri.split(",", 1)[1])) > 1000
    assert {"twin", "shaped_trajectories", "calibration"} <= set(summary["extras"])
    # the animation is either embedded or explicitly skipped
    assert "data:image/gif;base64," in html or "not rendered on this machine" in html


def test_shaped_rows_are_the_stored_replays(twin_report):
    from cauto_opt.study.storage import DATABASE_NAME, StudyStore

    with StudyStore.open_existing(twin_report / DATABASE_NAME) as st:
        sh = st.artifacts()["shaped_trajectories"]
    assert sh["rows"]["auto"]["sway_mm"] < sh["rows"]["none"]["sway_mm"]
    # the shaper adds one period to the plan it shapes (which rests and slows down so that the
    # shaped command reaches every waypoint, hence longer than the unshaped plan)
    before = sh["shaper"]["plan_before_shaping_s"]
    assert sh["rows"]["none"]["stop_s"] <= before + 1e-9
    assert sh["rows"]["auto"]["stop_s"] <= before + sh["shaper"]["mode_period_s"] + 1e-9
    # the shaped plan is what `cauto-opt trajectory` plans by default: the pretension chosen per plan,
    # not below the static default, and the twin keeps every tendon taut while moving
    assert sh["pretension_N"] >= sh["default_pretension_N"] > 0
    assert sh["rows"]["auto"]["slack_fraction_moving"] == 0.0
    assert sh["rows"]["auto"]["min_tension_moving_N"] >= sh["tension_min_N"]


def _cli_plan(command, capsys):
    """``--report-json`` of a ``cauto-opt trajectory`` command line."""
    capsys.readouterr()
    assert main([*shlex.split(command)[1:], "--report-json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_report_shows_the_plans_the_command_makes(twin_report, capsys):
    """One story: the report's experiment trajectory and its twin replays are exactly what
    ``cauto-opt trajectory --path experiment`` plans by default, and the unshaped plan beside it is
    what its label's command plans (the CLI, run here, is the independent computation)."""
    from cauto_opt.study.storage import DATABASE_NAME, StudyStore

    with StudyStore.open_existing(twin_report / DATABASE_NAME) as st:
        art = st.artifacts()
    et, tw, sh = art["experiment_trajectory"], art["twin"], art["shaped_trajectories"]
    cli = _cli_plan("cauto-opt trajectory --path experiment", capsys)
    pre = cli["tension_forecast"]["pretension_N"]
    for k in ("duration_s", "max_bending_angle_deg", "samples", "max_bending_angular_acceleration_rad_s2"):
        assert et["summary"][k] == pytest.approx(cli[k], rel=1e-9, abs=1e-12), k
    assert et["command"] == tw["command"] == sh["commands"]["auto"] == "cauto-opt trajectory --path experiment"
    assert et["summary"]["tension_forecast"]["forecast_max_N"] == pytest.approx(cli["tension_forecast"]["forecast_max_N"], rel=1e-9)
    assert et["pretension_N"] == tw["pretension_N"] == sh["pretension_N"] == pytest.approx(pre, rel=1e-12)
    assert tw["summary"]["command_duration_s"] == pytest.approx(cli["duration_s"], abs=1e-9)  # the twin replays that plan
    un = et["unshaped"]
    assert un["command"] == tw["unshaped"]["command"] == sh["commands"]["none"]
    assert "--shaping none" in un["command"] and un["pretension_N"] == pytest.approx(pre, rel=1e-9)
    cli_u = _cli_plan(un["command"], capsys)
    for k in ("duration_s", "max_bending_angle_deg", "samples"):
        assert un["summary"][k] == pytest.approx(cli_u[k], rel=1e-9, abs=1e-12), k
    assert tw["unshaped"]["summary"]["command_duration_s"] == pytest.approx(cli_u["duration_s"], abs=1e-9)
    html = (twin_report / "report.html").read_text()
    assert html.count(html_escape(un["command"])) >= 3 and "unshaped, same pretension" in html


def test_rebuild_does_not_run_the_twin(twin_report, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("the report must not recompute the twin extras")

    for mod, name in ((twin_module, "twin_extras"), (twin_module, "_replay"), (twin_module, "_error_maps"),
                      (replay_module, "replay"), (calibration_module, "calibration_comparison")):  # fmt: skip
        monkeypatch.setattr(mod, name, boom)
    monkeypatch.setattr("cauto_opt.twin.error_maps.error_map", boom)
    monkeypatch.setattr("cauto_opt.twin.modes.twin_modes", boom)
    before = (twin_report / "report.html").read_text()
    (twin_report / "report.html").unlink()
    assert main(["study", "report", str(twin_report)]) == 0
    after = (twin_report / "report.html").read_text()
    assert "Digital twin: the experiment path in MuJoCo" in after and "Shaped trajectories in the twin" in after
    assert len(_embedded(after)) == len(_embedded(before))


def test_calibration_section_with_a_calibrated_design(tmp_path):
    d = design_to_dict(PRESETS["larmbot"])
    kb = d["bending_stiffness_Nm_per_rad"]
    d.update(name="larmbot-calibrated", bending_stiffness_Nm_per_rad=1.6 * kb)
    d["sources"] = dict(d.get("sources") or {}, bending_stiffness_Nm_per_rad="calibrated from log.csv (± 0.042)")
    out = _run(tmp_path, ["calibration"], design=design_from_dict(d))
    html = (out / "report.html").read_text()
    assert "Calibrated design against the assumed one" in html and "No calibrated design" not in html
    assert "bending_stiffness_Nm_per_rad" in html and "0.042" in html
    summary = json.loads((out / "summary.json").read_text())
    assert "figures/calibration_border.png" in summary["figures"]
    from cauto_opt.study.storage import DATABASE_NAME, StudyStore

    with StudyStore.open_existing(out / DATABASE_NAME) as st:
        cal = st.artifacts()["calibration"]
    assert [r["key"] for r in cal["rows"]] == ["bending_stiffness_Nm_per_rad"]
    assert cal["rows"][0]["assumed"] == pytest.approx(kb) and cal["rows"][0]["calibrated"] == pytest.approx(1.6 * kb)
    assert cal["border"]["assumed"]["feasible_fraction"] != cal["border"]["calibrated"]["feasible_fraction"] or \
        cal["border"]["assumed"]["theta_feasible_per_direction_rad"] != cal["border"]["calibrated"]["theta_feasible_per_direction_rad"]


def test_twin_replay_rows_name_the_moving_and_settling_slack_apart():
    """The twin section shows the replay's slack while moving and while settling, each named; a
    summary stored before they were split shows its one figure as the whole run's, settling included."""
    from cauto_opt.report.twin_sections import _slack_rows

    rows = _slack_rows({"move_end_s": 0.37, "slack_fraction_moving": [0.248, 0.0, 0.361, 0.0],
                        "slack_fraction_settling": [0.03, 0.0, 0.037, 0.0], "slack_fraction_whole_run": [0.065, 0.0, 0.087, 0.0]})  # fmt: skip
    assert len(rows) == 2
    assert "while moving" in rows[0][0] and "0.37 s" in rows[0][0] and rows[0][1] == "[0.248, 0.000, 0.361, 0.000]"
    assert "while settling" in rows[1][0] and rows[1][1] == "[0.030, 0.000, 0.037, 0.000]"
    old = _slack_rows({"slack_fraction": [0.065, 0.0, 0.087, 0.0]})
    assert len(old) == 1 and "whole run, settling included" in old[0][0]
