"""Report section "Closed against open loop on the experiment path" (extra ``closed_loop``): a study runs
the experiment path closed and open loop on the co-simulated board (Python emulator, seeded, the
disturbed twin as plant) for a short version of the cases, the artifact round-trips through the study
store, the report shows the section with its figures self-contained, its numbers are the artifact's
and its verdicts follow from the stored figures and goals."""

import base64
import html as html_lib
import json
import math
import re
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

import cauto_opt.study.closed_loop_extra as closed_module  # noqa: E402
from cauto_opt.errors import InputError  # noqa: E402
from cauto_opt.report.build import build_report, report_run  # noqa: E402
from cauto_opt.report.closed_loop_section import HEADER, LIMITS_HEADER, SECTION_ID, hardest_case, verdicts  # noqa: E402
from cauto_opt.study.artifacts import ClosedLoopComparison, to_json  # noqa: E402
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study  # noqa: E402
from cauto_opt.study.schema import Extra, load_study  # noqa: E402
from cauto_opt.study.storage import DATABASE_NAME, StudyStore  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"  # PNG file signature (PNG spec, section 5.2)
CASES = ("nominal", "combined_step")

STUDY = """
[study]
name = "closed_loop"
title = "Closed loop test"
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
extras = ["closed_loop"]
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    # the short version through the module's documented knobs: two cases (the nominal plant, and all
    # three disturbances with the payload step), a 2.5 s final hold with the step 1 s into it, and a
    # given pretension instead of the stream's search (the same pipeline, shorter)
    tmp = tmp_path_factory.mktemp("closed")
    f = tmp / "s.toml"
    f.write_text(textwrap.dedent(STUDY))
    mp = pytest.MonkeyPatch()
    for name, value in (("CASE_NAMES", CASES), ("HOLD_S", 2.5), ("STEP_AFTER_S", 1.0), ("PRETENSION_N", 9.0)):
        mp.setattr(closed_module, name, value)
    try:
        summary = report_run(run_study(load_study(f), RunOptions(results_dir=tmp / "results", workers=1, progress=ProgressMode.NEVER)))
    finally:
        mp.undo()
    return summary.directory


def _stored(run_dir: Path) -> dict:
    with StudyStore.open_existing(run_dir / DATABASE_NAME) as store:
        return store.artifacts()[Extra.CLOSED_LOOP.value]


def _section(page: str) -> str:
    start = page.index(f'<h2 id="{SECTION_ID}">')
    end = page.find("<h2", start + 1)
    return page[start:] if end < 0 else page[start:end]


def _rows(sec: str, cls: str) -> list[list[str]]:
    table = re.search(rf'<table class="{cls}">(.*?)</table>', sec, re.S).group(1)
    return [[html_lib.unescape(c) for c in re.findall(r"<t[hd][^>]*>(.*?)</t[hd]>", tr)] for tr in re.findall(r"<tr>(.*?)</tr>", table)]


def test_artifact_round_trips_through_the_study_store(run_dir):
    stored = _stored(run_dir)
    art = ClosedLoopComparison.from_json(stored)
    assert to_json(art) == json.loads(json.dumps(stored))
    assert ClosedLoopComparison.from_json(json.loads(json.dumps(to_json(art)))) == art
    assert [c.name for c in art.cases] == list(CASES)
    assert art.backend == "python" and art.seed == closed_module.SEED and "Python emulator" in art.board
    assert art.pretension["pretension_N"] == 9.0
    # the controller's settings and the linear loop's margins are stored
    assert art.controller["settings"]["ki_per_s"] > 0 and art.controller["margins"]["gain_margin"] > 1.0
    step = art.cases[1]
    assert step.step_kg == closed_module.STEP_KG and step.step_time_s == pytest.approx(art.timeline["path_end_s"] + 1.0)
    assert step.closed_loop.max_error_after_step_deg is not None and art.cases[0].closed_loop.max_error_after_step_deg is None
    # its own phases in the run's timing
    summary = json.loads((run_dir / "summary.json").read_text())
    phases = summary["provenance"]["runs"][-1]["phases_s"]["extras"]["closed_loop"]
    assert set(phases) >= {"closed_loop_space", *(f"closed_loop_{c}" for c in CASES)}


def test_stored_figures_are_those_of_the_stored_series(run_dir):
    """The steady error, the tension extremes and the step's figures recomputed from the series file
    (independently of the extra's summary code: max over the steady window, min/max over the run)."""
    art = ClosedLoopComparison.from_json(_stored(run_dir))
    z = np.load(run_dir / art.series)
    tl = art.timeline
    for c in art.cases:
        for side, run in (("closed", c.closed_loop), ("open", c.open_loop)):
            t, e, tens = (z[f"{c.name}__{side}__{k}"] for k in ("t", "tilt_error_deg", "tension_N"))
            assert len(t) == len(e) == len(tens) and tens.shape[1] == 4
            w = (t >= tl["steady_from_s"]) & (t <= tl["steady_to_s"])
            assert float(e[w].max()) == pytest.approx(run.steady_error_max_deg, rel=1e-5, abs=1e-6)
            assert float(tens.min()) == pytest.approx(run.min_tension_N, rel=1e-5)
            assert float(tens.max()) == pytest.approx(run.max_tension_N, rel=1e-5)
            if c.step_time_s is not None:
                assert float(e[t >= c.step_time_s].max()) == pytest.approx(run.max_error_after_step_deg, rel=1e-5)
    # open loop the base's roll stays as tilt (5 deg and more), closed loop it is taken out
    assert art.cases[1].open_loop.steady_error_max_deg > 4.5 > art.cases[1].closed_loop.steady_error_max_deg


def test_section_renders_self_contained_with_its_figures(run_dir):
    page = (run_dir / "report.html").read_text(encoding="utf-8")
    sec = _section(page)
    imgs = re.findall(r'<img alt="[^"]*" src="data:image/png;base64,([^"]+)">', sec)
    assert len(imgs) == 2  # the small multiples of the tilt error, the hardest case's tensions
    assert all(base64.b64decode(d)[:8] == PNG_MAGIC and len(base64.b64decode(d)) > 10000 for d in imgs)
    refs = re.findall(r'(?:href|src)="([^"]+)"', sec)
    assert not [r for r in refs if re.match(r"^[a-z]+://", r)], "external resources"
    for r in refs:
        if not r.startswith("data:"):
            assert (run_dir / r).is_file(), r
    summary = json.loads((run_dir / "summary.json").read_text())
    assert {"figures/closed_loop_tilt_error.png", "figures/closed_loop_tensions.png"} <= set(summary["figures"])
    assert "closed_loop" in summary["extras"]
    # the goals are said, and the board that ran
    assert "within 0.2 deg" in sec and "within 1 s" in sec and "no slack tendon" in sec
    assert "Python emulator" in sec and f"sensor seed {closed_module.SEED}" in sec


def test_numbers_cells_are_the_artifacts_values(run_dir):
    art = ClosedLoopComparison.from_json(_stored(run_dir))
    sec = _section((run_dir / "report.html").read_text(encoding="utf-8"))
    rows = _rows(sec, "closed-loop-cases")
    assert tuple(rows[0]) == HEADER and len(rows) == 1 + 2 * len(art.cases)
    col = {h: i for i, h in enumerate(HEADER)}
    body = {(r[0], r[1]): r for r in rows[1:]}
    nominal = art.cases[0]
    cell = body[(nominal.label, "closed")][col["held tilt error, max [deg]"]]
    assert cell == f"{nominal.closed_loop.steady_error_max_deg:.3f}"
    step = art.cases[1]
    assert body[(step.label, "open")][col["after the step, max [deg]"]] == f"{step.open_loop.max_error_after_step_deg:.3f}"
    limits = _rows(sec, "closed-loop-limits")
    assert tuple(limits[0]) == LIMITS_HEADER
    lb = {(r[0], r[1]): r for r in limits[1:]}
    assert lb[(step.label, "closed")][LIMITS_HEADER.index("min tension [N]")] == f"{step.closed_loop.min_tension_N:.2f}"


def test_verdicts_follow_from_the_stored_figures(run_dir):
    """Each row's goals cell against the goals applied here to the stored figures: held tilt within
    0.2 deg, a step back within it in 1 s, every tension above 0 N, no limit violated."""
    art = ClosedLoopComparison.from_json(_stored(run_dir))
    rows = _rows(_section((run_dir / "report.html").read_text(encoding="utf-8")), "closed-loop-cases")
    goals = {(r[0], r[1]): r[-1] for r in rows[1:]}
    for c in art.cases:
        for side, run in (("closed", c.closed_loop), ("open", c.open_loop)):
            ok = run.steady_error_max_deg <= 0.2 and run.min_tension_N > 0.0 and not run.limit_violations
            if c.step_time_s is not None:
                ok = ok and run.recovery_s is not None and run.recovery_s <= 1.0
            assert (goals[(c.label, side)] == "met") == ok, (c.name, side)
    assert goals[(art.cases[1].label, "open")].startswith("missed: held tilt")


def _run(steady, min_t=1.0, max_t=10.0, recovery=None):
    from cauto_opt.study.artifacts import ClosedLoopRun

    return ClosedLoopRun(steady_error_max_deg=steady, steady_error_mean_deg=steady, min_tension_N=min_t, max_tension_N=max_t,
                         recovery_s=recovery)  # fmt: skip


def test_verdicts_and_hardest_case_on_a_made_up_artifact():
    """Without simulation: the goals applied to given figures, and the hardest case is the one nearest
    a tension limit (here 0.1 N above tension_min_N against 40 N below tension_max_N)."""
    from cauto_opt.study.artifacts import ClosedLoopCase, ClosedLoopRun

    goals = {"tilt_deg": 0.2, "step_s": 1.0, "tension_min_N": 0.5, "tension_max_N": 50.0}
    cases = (ClosedLoopCase("a", "a", {}, closed_loop=_run(0.1, min_t=0.6), open_loop=_run(5.0)),
             ClosedLoopCase("b", "b", {}, closed_loop=_run(0.19, recovery=1.2), open_loop=_run(0.3, min_t=-0.1),
                            step_time_s=3.0, step_kg=0.3))  # fmt: skip
    art = ClosedLoopComparison(board="", backend="python", seed=0, rate_hz=100.0, path="", timeline={}, goals=goals, pretension={},
                               controller={}, cases=cases, series="none.npz")  # fmt: skip
    v = verdicts(art)
    assert v["a"]["closed"].goals_met and v["a"]["open"].failed() == ["held tilt"]
    assert v["b"]["closed"].failed() == ["step rejection"]  # back after 1.2 s, not within 1 s
    assert v["b"]["open"].failed() == ["held tilt", "step rejection", "no slack"]
    bent = ClosedLoopCase("c", "c", {}, closed_loop=ClosedLoopRun(steady_error_max_deg=0.1, steady_error_mean_deg=0.1, min_tension_N=1.0,
                                                                  max_tension_N=10.0, limit_violations=("bending 15.45 deg above 15 deg",)),
                          open_loop=_run(5.0))  # fmt: skip
    v = verdicts(ClosedLoopComparison(**{**art.__dict__, "cases": (*cases, bent)}))
    assert v["c"]["closed"].failed() == ["limits"] and not v["c"]["closed"].goals_met  # a limit violated misses the goals
    assert hardest_case(art).name == "a"


def test_recovery_time_is_when_the_error_stays_within_the_goal():
    """A made-up series: above the goal until 1.0 s, dips under at 0.5 s and rises again (the dip does
    not count), within it from the first sample after 1.0 s."""
    t = np.arange(0.0, 3.0, 0.01)
    e = np.where(t <= 1.0, 0.5, 0.1)
    e[(t > 0.45) & (t < 0.55)] = 0.1
    assert closed_module._recovery_s(t, e, 0.0, 0.2) == pytest.approx(1.01)
    assert closed_module._recovery_s(t, np.full(t.shape, 0.1), 0.0, 0.2) == 0.0
    assert closed_module._recovery_s(t, np.full(t.shape, 0.5), 0.0, 0.2) is None


def test_bad_parameters_are_refused_naming_the_field(tmp_path):
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    with pytest.raises(InputError, match="closed_loop.cases"):
        closed_module.closed_loop_comparison(d, tmp_path, cases=("nominal", "typo"))
    with pytest.raises(InputError, match="closed_loop.step_after_s"):
        closed_module.closed_loop_comparison(d, tmp_path, hold_s=2.0, step_after_s=1.0)  # no room for the goal and the window


def test_missing_series_and_store_without_the_artifact_render(run_dir, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    art = ClosedLoopComparison.from_json(_stored(copy))
    (copy / art.series).unlink()
    page = build_report(copy).read_text(encoding="utf-8")
    sec = _section(page)
    assert "Series not found" in sec and "<img" not in sec
    assert not math.isnan(art.cases[0].closed_loop.steady_error_max_deg) and f"{art.cases[0].closed_loop.steady_error_max_deg:.3f}" in sec
    with StudyStore.open_existing(copy / DATABASE_NAME) as store:
        store._con.execute("DELETE FROM artifacts WHERE name = ?", (Extra.CLOSED_LOOP.value,))
    assert f'id="{SECTION_ID}"' not in build_report(copy).read_text(encoding="utf-8")


def test_open_runs_are_shared_only_where_the_commands_and_the_plant_are_the_same():
    """Open loop the sensor's loss and offset change nothing (the loop adds no correction): those cases
    reuse the all-three case's open run; a payload step (another plant) or the calibration routine
    (other commands) do not."""
    by = {c.name: c for c in closed_module.CASES}
    assert closed_module._shared(by["sensor_loss"], ["nominal", "combined"]) == "combined"
    assert closed_module._shared(by["bias"], ["combined", "sensor_loss"]) == "combined"
    assert closed_module._shared(by["bias"], ["nominal", "combined_step"]) is None
    assert closed_module._shared(by["bias_calibrated"], ["combined"]) is None
    assert closed_module._shared(by["combined_step"], ["combined"]) is None


def test_schedule_view_drops_the_routine_and_shifts_what_follows():
    """Made-up times: still phase to 1 s, a 9.2 s routine after it; the schedule's 1.5 s is the run's 10.7 s."""
    from cauto_opt.report.closed_loop_section import _schedule_view

    t = np.array([0.0, 0.5, 0.99, 1.0, 5.0, 10.19, 10.2, 10.7])
    ts, keep = _schedule_view(t, 9.2, 1.0)
    assert keep.tolist() == [True, True, True, False, False, False, True, True]
    assert ts == pytest.approx([0.0, 0.5, 0.99, 1.0, 1.5])
    assert _schedule_view(t, 0.0, 1.0)[0] is t
