"""Runner: optimum vs brute force, SIGKILL + resume, Dask vs local, infeasible designs recorded."""

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from cauto_opt.analysis.workspace import theta_max_per_direction
from cauto_opt.cli.main import main
from cauto_opt.study.evaluate import Status, TaskKind
from cauto_opt.study.methods import analyse, pareto_mask, tasks_for
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study
from cauto_opt.study.schema import load_study
from cauto_opt.study.storage import DATABASE_NAME, StudyStore

REPO = Path(__file__).resolve().parents[1]

GEOMETRIC = """
[study]
name = "{name}"
method = "{method}"

[base]
preset = "larmbot"
bending_angle_max_deg = 40.0

[[variables]]
field = "tendon_radius_m"
lower = 0.020
upper = 0.045
points = {points}

[[variables]]
field = "backbone_length_m"
lower = 0.1215
upper = 0.1365
points = {points}

[[objectives]]
metric = "theta_all_directions_rad"
{extra}
[evaluation]
n_theta = 9
n_phi = 72
"""

WRENCH = """
[study]
name = "{name}"
method = "pareto"

[base]
preset = "larmbot"

[[variables]]
field = "tendon_radius_m"
lower = 0.012
upper = 0.050
points = {points}

[[load_cases]]
name = "upright"

[[load_cases]]
name = "pushed"
wrench_box = [2.0, 2.0, 0.0, 0.2, 0.2, 0.0]

[[objectives]]
metric = "wrench_theta_all_directions_rad"

[[objectives]]
metric = "tension_limit_needed_N"
sense = "minimize"

[evaluation]
n_theta = 8
n_phi = 24
"""


def _study_file(tmp_path, template, **kw):
    p = tmp_path / f"{kw['name']}.toml"
    p.write_text(textwrap.dedent(template.format(**kw)))
    return p


def _options(tmp_path, **kw):
    return RunOptions(results_dir=tmp_path / "results", progress=ProgressMode.NEVER, report=False, **kw)


def _stored(directory):
    with StudyStore(directory / DATABASE_NAME) as s:
        return {e.task.key: e for e in s.evaluations()}


def test_gradient_optimum_agrees_with_brute_force(tmp_path):
    """CasADi NLP (discretised border) vs a dense brute-force grid of the closed-form workspace."""
    study = load_study(_study_file(tmp_path, GEOMETRIC, name="grad", method="gradient", points=2, extra=""))
    summary = run_study(study, _options(tmp_path, workers=1))
    res = analyse(study, list(_stored(summary.directory).values()))
    assert res.best is not None and res.best.task.kind is TaskKind.START
    best = res.best.result.metrics["theta_all_directions_rad"]
    # Brute force, independent of the study machinery: theta_max_per_direction on a dense grid.
    phi = np.linspace(0.0, 2.0 * np.pi, 721)
    brute = -1.0
    for r in np.linspace(0.020, 0.045, 51):
        for ell in np.linspace(0.1215, 0.1365, 61):
            d = study.base.replace(tendon_radius_m=float(r), backbone_length_m=float(ell))
            brute = max(brute, float(np.min(theta_max_per_direction(d, phi))))
    # Closed form for this problem: min(ell - l_min, l_max - ell) / r at ell = 129 mm, r = 20 mm.
    closed = 0.009 / 0.020
    assert brute == pytest.approx(closed, rel=1e-9)
    assert best == pytest.approx(brute, rel=1e-6), res.best.values
    assert res.best.values["tendon_radius_m"] == pytest.approx(0.020, abs=1e-7)
    assert res.best.values["backbone_length_m"] == pytest.approx(0.129, abs=1e-6)


def test_grid_best_and_pareto_agree_with_brute_force(tmp_path):
    study = load_study(
        _study_file(
            tmp_path, GEOMETRIC, name="gridp", method="pareto", points=4,
            extra='\n[[objectives]]\nmetric = "tendon_stroke_m"\nsense = "minimize"\n',
        )  # fmt: skip
    )
    summary = run_study(study, _options(tmp_path, workers=1))
    assert summary.n_computed == 1 + 16
    evs = list(_stored(summary.directory).values())
    res = analyse(study, evs)
    samples = [e for e in evs if e.task.kind is TaskKind.SAMPLE]
    # Brute force: best theta among samples; Pareto front by pairwise domination (O(n^2) loops).
    vals = [(e.result.metrics["theta_all_directions_rad"], -e.result.metrics["tendon_stroke_m"]) for e in samples]
    assert res.best.result.metrics["theta_all_directions_rad"] == max(v[0] for v in vals)
    front = set()
    for i, a in enumerate(vals):
        dominated = any(b[0] >= a[0] and b[1] >= a[1] and (b[0] > a[0] or b[1] > a[1]) for j, b in enumerate(vals) if j != i)
        if not dominated:
            front.add(samples[i].task.key)
    assert {e.task.key for e in res.pareto} == front
    assert np.array_equal(pareto_mask(np.array(vals)), np.array([s.task.key in front for s in samples]))


def test_invalid_designs_are_recorded_not_raised(tmp_path):
    text = GEOMETRIC.format(name="inv", method="grid", points=3, extra="")
    text = text.replace("lower = 0.1215", "lower = 0.110")  # ell below tendon_length_min_m = 0.120 -> invalid
    p = tmp_path / "inv.toml"
    p.write_text(textwrap.dedent(text))
    study = load_study(p)
    summary = run_study(study, _options(tmp_path, workers=1))
    evs = _stored(summary.directory)
    invalid = [e for e in evs.values() if e.result.status is Status.INVALID]
    assert len(invalid) == 3  # the three designs with ell = 110 mm
    assert all("backbone_length_m" in e.result.message for e in invalid)
    res = analyse(study, list(evs.values()))
    assert res.best is not None and res.best.result.status is Status.OK


def _count(db):
    if not db.exists():
        return 0
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
    try:
        return con.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]
    except sqlite3.OperationalError:
        return 0
    finally:
        con.close()


def test_sigkill_then_resume_computes_only_the_missing(tmp_path):
    f = _study_file(tmp_path, WRENCH, name="killme", points=40)
    results = tmp_path / "results"
    db = results / "killme" / DATABASE_NAME
    cmd = [sys.executable, "-m", "cauto_opt", "study", "run", str(f), "--results", str(results), "--no-report", "--json"]
    env = {**os.environ, "CI": "1"}
    proc = subprocess.Popen(cmd + ["--workers", "2"], cwd=REPO, env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    deadline = time.monotonic() + 90.0
    while _count(db) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    n_tasks = len(tasks_for(load_study(f)))
    at_kill = _count(db)
    assert 3 <= at_kill < n_tasks, "the run must be killed in the middle"
    before = _stored(results / "killme")
    out = subprocess.run(cmd + ["--workers", "1"], cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert info["stored_before"] == at_kill
    assert info["computed"] == n_tasks - at_kill
    after = _stored(results / "killme")
    assert set(after) == {t.key for t in tasks_for(load_study(f))}
    for k, e in before.items():  # what was stored before the kill is kept as it was
        assert after[k].result.metrics == e.result.metrics and after[k].elapsed_s == e.elapsed_s
    with StudyStore(db) as s:
        runs = s.runs()
    assert [r.finished_at is None for r in runs] == [True, False]  # the killed run is recorded as such
    # Same results as an uninterrupted run.
    ref = run_study(load_study(f), RunOptions(results_dir=tmp_path / "ref", workers=1, progress=ProgressMode.NEVER, report=False))
    clean = _stored(ref.directory)
    assert set(clean) == set(after)
    for k in clean:
        assert clean[k].result.status is after[k].result.status
        for m, v in clean[k].result.metrics.items():
            assert after[k].result.metrics[m] == pytest.approx(v, rel=1e-12, abs=1e-15), (k, m)


def test_second_run_computes_nothing_and_changed_file_is_refused(tmp_path):
    f = _study_file(tmp_path, GEOMETRIC, name="again", method="grid", points=2, extra="")
    first = run_study(load_study(f), _options(tmp_path, workers=1))
    second = run_study(load_study(f), _options(tmp_path, workers=1))
    assert (first.n_computed, second.n_computed, second.n_stored_before) == (5, 0, 5)
    f.write_text(f.read_text().replace("points = 2", "points = 3"))
    assert main(["study", "run", str(f), "--results", str(tmp_path / "results"), "--no-report"]) == 2
    assert main(["study", "run", str(f), "--results", str(tmp_path / "results"), "--no-report", "--fresh",
                 "--workers", "1", "--progress", "never"]) == 0  # fmt: skip
    assert len(_stored(tmp_path / "results" / "again")) == 1 + 9


def test_comment_title_and_description_edits_keep_the_stored_results(tmp_path):
    """The store is bound to the study's definition, not its text: a new comment, title or
    description resumes with nothing to compute; a changed base design is refused; a store bound to
    the old text hash (before definition hashes) still resumes."""
    from cauto_opt.study.storage import StudyStore

    f = _study_file(tmp_path, GEOMETRIC, name="edits", method="grid", points=2, extra="")
    first = run_study(load_study(f), _options(tmp_path, workers=1))
    text = f.read_text()
    f.write_text("# a note\n" + text.replace('name = "edits"', 'name = "edits"\ntitle = "T"\ndescription = "D"'))
    again = run_study(load_study(f), _options(tmp_path, workers=1))
    assert (first.n_computed, again.n_computed, again.n_stored_before) == (5, 0, 5)
    with StudyStore(first.directory / DATABASE_NAME) as s:  # as a store written before definition hashes
        s.set_meta("study_hash", load_study(f).source_hash)
    assert run_study(load_study(f), _options(tmp_path, workers=1)).n_computed == 0
    f.write_text(f.read_text().replace("bending_angle_max_deg = 40.0", "bending_angle_max_deg = 41.0"))
    assert main(["study", "run", str(f), "--results", str(tmp_path / "results"), "--no-report"]) == 2
    # the base design enters by its values: its name and free-text sources do not count
    import dataclasses

    st = load_study(f)
    noted = dataclasses.replace(st, base=st.base.replace(name="renamed", sources={"tendon_radius_m": "a note"}))
    assert noted.definition_hash == st.definition_hash
    assert dataclasses.replace(st, base=st.base.replace(tendon_radius_m=0.03)).definition_hash != st.definition_hash


def test_dask_cluster_equals_local(tmp_path):
    distributed = pytest.importorskip("distributed")
    f = _study_file(tmp_path, WRENCH, name="dasky", points=6)
    study = load_study(f)
    local = run_study(study, RunOptions(results_dir=tmp_path / "local", workers=1, progress=ProgressMode.NEVER, report=False))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:  # fmt: skip
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        code = main(["study", "run", str(f), "--results", str(tmp_path / "dask"), "--scheduler", cluster.scheduler_address,
                     "--no-report", "--progress", "never"])  # fmt: skip
        assert code == 0
    a, b = _stored(local.directory), _stored(tmp_path / "dask" / "dasky")
    assert set(a) == set(b) and len(a) == 7
    assert all(e.worker.split(":")[-1] != str(os.getpid()) for e in b.values())  # computed by the Dask workers
    with StudyStore(tmp_path / "dask" / "dasky" / DATABASE_NAME) as s:
        assert s.runs()[0].executor.startswith("dask tcp://127.0.0.1:")
    for k in a:
        assert a[k].values == b[k].values
        assert a[k].result.status is b[k].result.status
        for m, v in a[k].result.metrics.items():
            assert b[k].result.metrics[m] == pytest.approx(v, rel=1e-12, abs=1e-15) or (math.isinf(v) and v == b[k].result.metrics[m])


def test_local_processes_store_what_one_process_stores(tmp_path):
    """The local pool (the study sent once to each worker, tasks one by one) stores exactly the
    metrics and profiles of the same study evaluated in this process."""
    study = load_study(_study_file(tmp_path, WRENCH, name="pool", points=4))
    one = run_study(study, RunOptions(results_dir=tmp_path / "one", workers=1, progress=ProgressMode.NEVER, report=False))
    two = run_study(study, RunOptions(results_dir=tmp_path / "two", workers=2, progress=ProgressMode.NEVER, report=False))
    assert (one.executor, two.executor) == ("local (in process)", "local (2 processes)")
    a, b = _stored(one.directory), _stored(two.directory)
    assert set(a) == set(b) and len(a) == 5
    assert all(e.worker.split(":")[-1] != str(os.getpid()) for e in b.values())  # computed by the workers
    for k in a:
        got, want = b[k], a[k]
        assert (got.values, got.result.status, got.result.message) == (want.values, want.result.status, want.result.message), k
        assert got.result.metrics == want.result.metrics, k
        assert got.result.profiles == want.result.profiles, k


def test_bad_scheduler_address_is_an_input_error(tmp_path):
    f = _study_file(tmp_path, GEOMETRIC, name="nosched", method="grid", points=2, extra="")
    code = main(["study", "run", str(f), "--results", str(tmp_path / "r"), "--scheduler", "tcp://127.0.0.1:9",
                 "--scheduler-timeout", "2", "--no-report", "--progress", "never"])  # fmt: skip
    assert code == 2


class _FakeTTY:
    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_bar_on_a_terminal_quiet_in_ci(tmp_path, monkeypatch):
    from cauto_opt.study.runner import _progress

    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("CAUTO_OPT_PROGRESS", raising=False)
    tty = _FakeTTY()
    with _progress(3, "study x", ProgressMode.AUTO, tty) as bar:
        for _ in range(3):
            bar.advance()
    assert "study x: 3/3 (100 %)" in tty.text and "left" in tty.text  # the ETA while running
    monkeypatch.setenv("CI", "true")
    quiet = _FakeTTY()
    with _progress(3, "study x", ProgressMode.AUTO, quiet) as bar:
        for _ in range(3):
            bar.advance()
    assert quiet.text == ""
    forced = _FakeTTY()
    with _progress(1, "study x", ProgressMode.ALWAYS, forced) as bar:
        bar.advance()
    assert "1/1" in forced.text
    import io

    pipe = io.StringIO()  # not a terminal
    monkeypatch.delenv("CI", raising=False)
    with _progress(2, "study x", ProgressMode.AUTO, pipe) as bar:
        bar.advance()
        bar.advance()
    assert pipe.getvalue() == ""


def test_report_rebuilt_from_the_store_uses_the_design_the_study_ran_with(tmp_path):
    """--design / --model replace the base (and the name) of the study as run; the stored file text
    keeps them as comments only, so the store records them and a rebuilt report uses them."""
    import json

    from cauto_opt.report.build import build_report
    from cauto_opt.study.schema import study_as_stored
    from cauto_opt.study.storage import StudyStore

    f = _study_file(tmp_path, GEOMETRIC, name="asrun", method="grid", points=2, extra="")
    d = tmp_path / "wide.json"
    design = load_study(f).base.replace(name="wide", bending_angle_max_deg=35.0)
    from cauto_opt.model.design import design_to_dict

    d.write_text(json.dumps(design_to_dict(design)))
    assert main(["study", "run", str(f), "--results", str(tmp_path / "results"), "--design", str(d), "--no-report",
                 "--workers", "1", "--progress", "never"]) == 0  # fmt: skip
    (directory,) = [p for p in (tmp_path / "results").iterdir() if p.name.startswith("asrun__")]
    with StudyStore(directory / DATABASE_NAME) as s:
        st = study_as_stored(s.get_meta("study_text"), s.get_meta("study_name"), s.get_meta("base_design"))
    assert st.name == directory.name and st.base.bending_angle_max_deg == 35.0
    assert load_study(f).base.bending_angle_max_deg == 40.0  # the file's own base differs
    summary = json.loads((build_report(directory).parent / "summary.json").read_text())
    assert summary["study"] == directory.name


def test_the_cli_builds_the_report_after_the_run_on_the_runs_clock(tmp_path, capsys):
    """The study computes and stores; ``cauto-opt study run`` builds the report after it as the
    run's last phase (the study never imports the report). Reference: the run's record in the
    store, the summary.json the report wrote and the CLI's own JSON are one split."""
    f = _study_file(tmp_path, GEOMETRIC, name="after", method="grid", points=2, extra="")
    alone = run_study(load_study(f), _options(tmp_path / "alone", workers=1))
    assert alone.n_computed == 1 + 4 and "report" not in alone.phases_s
    assert not (alone.directory / "report.html").exists()  # run_study builds no report

    results = tmp_path / "cli"
    assert main(["study", "run", str(f), "--results", str(results), "--workers", "1", "--progress", "never", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    directory = results / "after"
    assert out["report"] == str(directory / "report.html") and (directory / "report.html").is_file()
    last = json.loads((directory / "summary.json").read_text())["provenance"]["runs"][-1]
    assert "report" in last["phases_s"] and last["completed"]
    with StudyStore(directory / DATABASE_NAME) as s:
        stored = s.runs()[-1]
    assert stored.phases_s == last["phases_s"]  # the store got the split with the report in it
    assert out["elapsed_s"] == pytest.approx(last["wall_s"])

    # resumed with the report: nothing recomputed, the report rebuilt; --no-report leaves it alone
    (directory / "report.html").unlink()
    assert main(["study", "run", str(f), "--results", str(results), "--workers", "1", "--progress", "never", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["computed"] == 0 and (directory / "report.html").is_file()
    (directory / "report.html").unlink()
    assert main(["study", "run", str(f), "--results", str(results), "--no-report", "--progress", "never", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["report"] is None and not (directory / "report.html").exists()
