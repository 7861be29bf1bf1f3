"""Phase timing of long commands (:class:`cauto_opt.progress.Phases`, :func:`cauto_opt.progress.notice`)
and where it is used: a study run's split by phase (stored with the run, shown in its report) and
the first compile's notice.

References: ``time.sleep`` durations bound each phase from below, and an outside
``time.perf_counter`` around the whole call bounds the wall time from above; the stored and
reported splits are compared with the run's own summary.
"""

from __future__ import annotations

import io
import json
import textwrap
import time

import pytest

from cauto_opt.progress import Phases, notice, split_total_s


def _leaves(split: dict) -> list[float]:
    out: list[float] = []
    for v in split.values():
        out += _leaves(v) if isinstance(v, dict) else [float(v)]
    return out


class _FakeStream(io.StringIO):
    """A non-terminal stream (a pipe or a CI log)."""

    def isatty(self) -> bool:
        return False


# ------------------------------------------------------------------------------------------ Phases


def test_nested_phases_add_up_to_the_wall_time():
    """The leaves of split() sum to elapsed_s() within 1 ms; each phase is at least what was slept
    in it; a phase of the same name adds up; time outside the phases (and an enclosing phase's time
    outside its nested ones) is under "other"."""
    ph = Phases(enabled=False)
    time.sleep(0.010)  # outside every phase
    with ph.phase("outer"):
        time.sleep(0.020)  # outer, not nested
        with ph.phase("inner"):
            time.sleep(0.030)
    with ph.phase("outer"):  # the same name again: adds to it
        time.sleep(0.010)
    with ph.phase("flat"):
        time.sleep(0.015)
    split = ph.split()
    elapsed = ph.elapsed_s()
    assert set(split) == {"outer", "flat", "other"}
    assert set(split["outer"]) == {"inner", "other"}
    assert abs(sum(_leaves(split)) - elapsed) < 1e-3
    assert split_total_s(split) == pytest.approx(sum(_leaves(split)), abs=1e-12)
    slack = 0.25  # a loaded machine oversleeps; the lower bounds are exact
    assert 0.030 <= split["outer"]["inner"] < 0.030 + slack
    assert 0.030 <= split["outer"]["other"] < 0.030 + slack  # 20 ms + 10 ms of the second "outer"
    assert 0.015 <= split["flat"] < 0.015 + slack
    assert 0.010 <= split["other"] < 0.010 + slack
    assert elapsed >= 0.085


def test_a_running_phase_counts_up_to_now():
    ph = Phases(enabled=False)
    with ph.phase("long"):
        time.sleep(0.02)
        inside = ph.split()
        assert inside["long"] >= 0.02
        assert abs(split_total_s(inside) - ph.elapsed_s()) < 1e-3


def test_shown_phases_write_one_line_per_phase_end_on_a_non_terminal():
    stream = _FakeStream()
    ph = Phases(enabled=True, stream=stream)
    with ph.phase("a", "first step"):
        with ph.phase("b", "nested step"):
            assert stream.getvalue() == ""  # nothing while running on a non-terminal
        with ph.phase("hidden", show=False):
            pass
    with ph.phase("c"):  # no label: its name
        pass
    lines = stream.getvalue().splitlines()
    assert len(lines) == 3, lines
    assert lines[0].startswith("first step: nested step: ") and lines[0].endswith(" s")
    assert lines[1].startswith("first step: ") and lines[1].endswith(" s")
    assert lines[2].startswith("c: ")
    assert "\r" not in stream.getvalue()  # no redraws off a terminal


def test_phases_not_enabled_write_nothing_and_still_time():
    stream = _FakeStream()
    ph = Phases(enabled=False, stream=stream)
    with ph.phase("a", "first step", total=3) as progress:
        for _ in range(3):
            progress.advance()
        time.sleep(0.005)
    assert stream.getvalue() == ""
    assert ph.split()["a"] >= 0.005


# ------------------------------------------------------------------------------------------ notice


def test_notice_writes_one_line_at_the_start_on_a_non_terminal(monkeypatch):
    monkeypatch.delenv("CAUTO_OPT_PROGRESS", raising=False)
    monkeypatch.setenv("CI", "true")  # CI logs get it too
    stream = _FakeStream()
    with notice("cauto-opt: compiling x (once, cached in /c)", stream=stream):
        assert stream.getvalue() == "cauto-opt: compiling x (once, cached in /c)\n"  # before the slow step
    assert stream.getvalue() == "cauto-opt: compiling x (once, cached in /c)\n"  # and nothing after


def test_notice_is_silenced_by_progress_0_unless_always(monkeypatch):
    monkeypatch.setenv("CAUTO_OPT_PROGRESS", "0")
    quiet = _FakeStream()
    with notice("a first compile", stream=quiet):
        pass
    assert quiet.getvalue() == ""
    loud = _FakeStream()
    with notice("a cache entry is rebuilt", stream=loud, always=True):
        pass
    assert loud.getvalue() == "a cache entry is rebuilt\n"


# ------------------------------------------------------------------------------------------ a study run

#: The fastest study of tests/test_study_run.py (a 2 x 2 grid of the closed-form workspace: 5 tasks).
_FAST_STUDY = """
[study]
name = "phases"
method = "grid"

[base]
preset = "larmbot"
bending_angle_max_deg = 40.0

[[variables]]
field = "tendon_radius_m"
lower = 0.020
upper = 0.045
points = 2

[[variables]]
field = "backbone_length_m"
lower = 0.1215
upper = 0.1365
points = 2

[[objectives]]
metric = "theta_all_directions_rad"

[evaluation]
n_theta = 9
n_phi = 72
"""


@pytest.fixture(scope="module")
def fast_run(tmp_path_factory):
    """A small study run with its report: (summary, outside wall time [s], results directory)."""
    from cauto_opt.report.build import report_run
    from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
    from cauto_opt.study.schema import load_study

    tmp = tmp_path_factory.mktemp("phases")
    f = tmp / "phases.toml"
    f.write_text(textwrap.dedent(_FAST_STUDY))
    study = load_study(f)
    t0 = time.perf_counter()
    summary = report_run(run_study(study, RunOptions(results_dir=tmp / "results", workers=1, progress=ProgressMode.NEVER)))
    outside = time.perf_counter() - t0
    return summary, outside, tmp / "results"


def test_study_run_is_split_by_phase(fast_run):
    summary, outside, _ = fast_run
    assert summary.n_computed == 5
    assert {"setup", "evaluations", "analysis", "report"} <= set(summary.phases_s)
    print("split by phase:", summary.phases_s)
    assert summary.phases_s["evaluations"] > 0.0 and sum(_leaves({"r": summary.phases_s["report"]})) > 0.0
    assert split_total_s(summary.phases_s) == pytest.approx(summary.elapsed_s, abs=1e-9)
    # the run's clock starts inside run_study and stops when the report's summary is written
    assert summary.elapsed_s <= outside
    assert summary.elapsed_s > 0.5 * outside


def test_summary_json_and_report_show_the_runs_split(fast_run):
    summary, _, _ = fast_run
    prov = json.loads((summary.directory / "summary.json").read_text())["provenance"]
    last = prov["runs"][-1]
    assert last["completed"] is True
    assert last["phases_s"] == summary.phases_s
    assert last["wall_s"] == pytest.approx(summary.elapsed_s, abs=1e-9)
    html = (summary.directory / "report.html").read_text()
    assert "split by phase" in html
    assert "evaluations " in html and "report " in html  # the phases by name, each with its seconds


def test_report_rebuild_keeps_the_stored_split(fast_run, capsys):
    """``cauto-opt study report`` rebuilds from the store: the run's split is the one stored when it
    ran (not the rebuild's own clock)."""
    from cauto_opt.cli.main import main
    from cauto_opt.study.storage import DATABASE_NAME, StudyStore

    summary, _, results = fast_run
    with StudyStore(summary.directory / DATABASE_NAME) as store:
        assert store.runs()[-1].phases_s == summary.phases_s
    assert main(["study", "report", "phases", "--results", str(results), "--json"]) == 0
    capsys.readouterr()
    last = json.loads((summary.directory / "summary.json").read_text())["provenance"]["runs"][-1]
    assert last["phases_s"] == summary.phases_s


def test_report_rebuild_keeps_the_runs_wall_time(fast_run, capsys):
    """After a rebuild the provenance's wall time of the run is still the sum of its split (what
    the first build showed and RunSummary.elapsed_s says)."""
    from cauto_opt.cli.main import main

    summary, _, results = fast_run
    assert main(["study", "report", "phases", "--results", str(results), "--json"]) == 0
    capsys.readouterr()
    last = json.loads((summary.directory / "summary.json").read_text())["provenance"]["runs"][-1]
    assert last["wall_s"] == pytest.approx(split_total_s(last["phases_s"]), abs=0.05)


# ------------------------------------------------------------------------------------------ first compile


def test_a_first_compile_says_so_on_stderr(tmp_path, monkeypatch, capsys):
    """An empty cache: compiling a tiny CasADi function writes ``compiling NAME (once, cached in
    DIR)`` on stderr; the second call (a cache hit, in a new process memo) writes nothing."""
    import casadi as ca

    from cauto_opt.model import compile_cache as cc

    if cc.find_compiler() is None:
        pytest.skip("no C compiler on this machine")
    cache = tmp_path / "cache"
    monkeypatch.setenv(cc.CACHE_ENV, str(cache))
    monkeypatch.delenv("CAUTO_OPT_PROGRESS", raising=False)
    x = ca.SX.sym("x", 2)
    fn = ca.Function("phases_tiny", [x], [x[0] * x[1] + 1.0])
    cc.clear_memo()
    try:
        capsys.readouterr()
        lib = cc.compile_functions([fn], opt_level=0)
        err = capsys.readouterr().err
        assert f"cauto-opt: compiling {lib.path.name} (once, cached in {cache})" in err
        cc.clear_memo()
        cc.compile_functions([fn], opt_level=0)
        assert "compiling" not in capsys.readouterr().err
    finally:
        cc.clear_memo()


# ------------------------------------------------------------------------------------------ trajectory and stream

#: What ``cauto-opt trajectory`` shows of its steps (without --pretension-n: inside the pretension search).
_TRAJECTORY_PHASES = ("loading the planner", "pretension search: servo command map at",
                      "pretension search: shaper design", "pretension search: planning the path",
                      "pretension search: inverse statics at every sample",
                      "pretension search: limit and closed-loop checks", "pretension search: tension forecast at",
                      "writing ")  # fmt: skip


@pytest.fixture
def short_path(tmp_path):
    p = tmp_path / "wp.csv"
    p.write_text("theta_deg,phi_deg\n0,0\n2,0\n")
    return p


def test_trajectory_shows_its_phases_on_stderr_and_json_on_stdout(short_path, tmp_path, monkeypatch, capsys):
    from cauto_opt.cli.main import main

    monkeypatch.setenv("CAUTO_OPT_PROGRESS", "1")
    out_csv = tmp_path / "out.csv"
    rc = main(["trajectory", "--path", str(short_path), "--shaping", "none", "--csv", str(out_csv), "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    data = json.loads(captured.out)  # stdout is the summary alone
    assert data["csv"] == str(out_csv) and out_csv.is_file()
    lines = captured.err.splitlines()
    for phase in _TRAJECTORY_PHASES:
        assert any(ln.startswith(phase) for ln in lines), (phase, captured.err)
    assert lines[-1].startswith("writing " + str(out_csv) + ": ")  # the last step
    assert any(ln.startswith("pretension search: ") and ln.endswith(" s") and ln.count(":") == 1 for ln in lines)
    # a given pretension: no search, the same steps
    rc = main(["trajectory", "--path", str(short_path), "--shaping", "none", "--pretension-n", "8", "--json"])
    captured = capsys.readouterr()
    assert rc == 0 and json.loads(captured.out)["tension_forecast"]["pretension_choice"] == "given (--pretension-n)"
    assert "pretension search" not in captured.err and "writing" not in captured.err  # no search, nothing written
    for phase in ("servo command map at 8 N", "shaper design", "planning the path", "tension forecast while moving"):
        assert any(ln.startswith(phase) for ln in captured.err.splitlines()), (phase, captured.err)


def test_trajectory_is_quiet_off_a_terminal(short_path, monkeypatch, capsys):
    from cauto_opt.cli.main import main

    monkeypatch.delenv("CAUTO_OPT_PROGRESS", raising=False)
    assert main(["trajectory", "--path", str(short_path), "--shaping", "none", "--pretension-n", "8", "--json"]) == 0
    captured = capsys.readouterr()
    json.loads(captured.out)
    assert captured.err == ""


def test_stream_shows_its_pre_planning_on_stderr(tmp_path, monkeypatch, capsys):
    from cauto_opt.cli.main import main

    monkeypatch.setenv("CAUTO_OPT_PROGRESS", "1")
    stick = tmp_path / "stick.csv"
    stick.write_text("time_s,x,y\n0,0,0\n0.3,0.5,0\n0.6,0,0\n")
    rc = main(["stream", "--port", "sim", "--sim", "python", "--joystick", str(stick), "--no-realtime",
               "--shaping", "none", "--json"])  # fmt: skip
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert json.loads(captured.out)["link_status"] == "completed"
    lines = captured.err.splitlines()
    for phase in ("loading the planner", "starting the simulated board", "servo command map", "shaper design",
                  "limit and closed-loop checks of what was sent"):
        assert any(ln.startswith(phase + ": ") or ln.startswith(phase + " ") for ln in lines), (phase, captured.err)
    # in the order they run, the checks after the stream
    order = [next(i for i, ln in enumerate(lines) if ln.startswith(p)) for p in
             ("loading the planner", "starting the simulated board", "servo command map", "shaper design", "limit and")]
    assert order == sorted(order)
