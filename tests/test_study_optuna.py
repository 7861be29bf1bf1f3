"""Method optuna: schema refusals, optimum vs closed form and brute force, Pareto set by brute-force
dominance, choices, constraints, resume, the dashboard's storage, determinism.

The problems are geometric (the closed-form workspace, milliseconds per design): with tendon radius
r and backbone length ell, the bending angle held in every direction is
min(ell - l_min, l_max - ell) / r (l_min = 120 mm, l_max = 138 mm: the preset's tendon length
limits), the closed form test_study_run checks against a dense brute force.
"""

import math
import os
import textwrap

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from cauto_opt.analysis.workspace import theta_max_per_direction  # noqa: E402
from cauto_opt.cli.main import main  # noqa: E402
from cauto_opt.errors import InputError  # noqa: E402
from cauto_opt.study import optuna_method  # noqa: E402
from cauto_opt.study.evaluate import Status, TaskKind  # noqa: E402
from cauto_opt.study.methods import analyse, violation  # noqa: E402
from cauto_opt.study.optuna_method import OPTUNA_DATABASE_NAME, optuna_storage_url  # noqa: E402
from cauto_opt.study.runner import ProgressMode, RunOptions, run_study  # noqa: E402
from cauto_opt.study.schema import load_study  # noqa: E402
from cauto_opt.study.storage import DATABASE_NAME, StudyStore  # noqa: E402

L_MIN, L_MAX = 0.120, 0.138  # the larmbot preset's tendon length limits [m]

ONE = """
[study]
name = "{name}"
method = "optuna"

[base]
preset = "larmbot"
bending_angle_max_deg = 40.0
tendon_radius_m = 0.020

[[variables]]
field = "backbone_length_m"
lower = 0.1215
upper = 0.1365
points = 4
{more}
[[objectives]]
metric = "theta_all_directions_rad"
{objectives}
[evaluation]
n_theta = 9
n_phi = 72

[optuna]
{optuna}
"""


def _file(tmp_path, name="opt", more="", objectives="", optuna_table="n_trials = 10", template=ONE):
    p = tmp_path / f"{name}.toml"
    p.write_text(textwrap.dedent(template.format(name=name, more=more, objectives=objectives, optuna=optuna_table)))
    return p


def _run(study, tmp_path, results="results", workers=1, fresh=False):
    return run_study(study, RunOptions(results_dir=tmp_path / results, workers=workers, fresh=fresh,
                                       progress=ProgressMode.NEVER, report=False))  # fmt: skip


def _stored(summary):
    with StudyStore(summary.directory / DATABASE_NAME) as s:
        return s.evaluations()


def _trials(summary, name):
    return optuna.load_study(study_name=name, storage=optuna_storage_url(summary.directory)).get_trials()


def _refusal(tmp_path, **kw):
    with pytest.raises(InputError) as e:
        load_study(_file(tmp_path, **kw))
    return e.value


# ------------------------------------------------------------------------------------------------
# Schema
# ------------------------------------------------------------------------------------------------
def test_schema_refusals_name_the_key_the_value_and_what_is_allowed(tmp_path):
    e = _refusal(tmp_path, optuna_table="seed = 3")
    assert e.field == "optuna.n_trials" and "the key is missing" in str(e)
    e = _refusal(tmp_path, optuna_table="n_trials = 0")
    assert e.field == "optuna.n_trials" and "[1, 20000]" in str(e) and "0" in str(e)
    e = _refusal(tmp_path, optuna_table='n_trials = 10\nsampler = "random"')
    assert e.field == "optuna.sampler" and "random" in str(e) and "tpe, nsga2, cmaes" in str(e)
    two = '[[objectives]]\nmetric = "tendon_stroke_m"\nsense = "minimize"\n'
    e = _refusal(tmp_path, objectives=two, optuna_table='n_trials = 10\nsampler = "cmaes"')
    assert e.field == "optuna.sampler" and "tpe or nsga2" in str(e) and "2 [[objectives]]" in str(e)
    choice = '[[variables]]\nfield = "tendon_radius_m"\nvalues = [0.02, 0.03]\n'
    e = _refusal(tmp_path, more=choice, optuna_table='n_trials = 10\nsampler = "cmaes"')
    assert e.field == "optuna.sampler" and "values = [...]" in str(e) and "tendon_radius_m" in str(e)
    e = _refusal(tmp_path, objectives=two, optuna_table="n_trials = 10\nn_startup_trials = 4")  # default nsga2
    assert e.field == "optuna.n_startup_trials" and "nsga2" in str(e)
    e = _refusal(tmp_path, optuna_table="n_trials = 10\npopulation_size = 8")  # default tpe
    assert e.field == "optuna.population_size" and "tpe" in str(e)
    e = _refusal(tmp_path, optuna_table="n_trials = 10\ntrials = 5")
    assert e.field == "optuna.trials" and "n_trials" in str(e)
    e = _refusal(tmp_path, optuna_table="n_trials = 10\nseed = -1")
    assert e.field == "optuna.seed"
    assert main(["study", "check", str(_file(tmp_path, optuna_table="n_trials = 100001"))]) == 2  # CLI: exit 2, no traceback
    st = load_study(_file(tmp_path, objectives=two, optuna_table="n_trials = 10"))
    assert st.optuna.sampler.value == "nsga2"  # default for several objectives
    assert load_study(_file(tmp_path, optuna_table="n_trials = 10")).optuna.sampler.value == "tpe"


# ------------------------------------------------------------------------------------------------
# Optimum
# ------------------------------------------------------------------------------------------------
def test_tpe_reaches_the_brute_force_optimum_within_tolerance(tmp_path):
    """One variable (ell), r = 20 mm: closed form min(ell - l_min, l_max - ell) / r, largest at
    ell = 129 mm (0.45 rad), checked here against a dense brute force of the workspace analysis;
    TPE (40 trials, seed 0) is within 0.5 deg of it, and beats the 4-point grid of the same file."""
    st = load_study(_file(tmp_path, optuna_table="n_trials = 40"))
    phi = np.linspace(0.0, 2.0 * np.pi, 721)
    ells = np.linspace(0.1215, 0.1365, 301)  # 0.05 mm steps, 129 mm among them
    brute = max(float(np.min(theta_max_per_direction(st.base.replace(backbone_length_m=float(x)), phi))) for x in ells)
    assert brute == pytest.approx((L_MAX - L_MIN) / 2 / 0.020, rel=1e-9)
    s = _run(st, tmp_path)
    evs = _stored(s)
    assert sum(e.task.kind is TaskKind.SAMPLE for e in evs) == 40 and s.n_computed == 41  # + the baseline
    best = analyse(st, evs).best
    got = best.result.metrics["theta_all_directions_rad"]
    assert got <= brute + 1e-12
    assert math.degrees(brute - got) < 0.5, best.values
    grid = [min(x - L_MIN, L_MAX - x) / 0.020 for x in st.variables[0].grid()]  # the file's 4 points
    assert got > max(grid)


def test_nsga2_pareto_set_is_the_non_dominated_stored_designs(tmp_path):
    two = '[[objectives]]\nmetric = "tendon_stroke_m"\nsense = "minimize"\n'
    radius = '[[variables]]\nfield = "tendon_radius_m"\nlower = 0.020\nupper = 0.045\n'
    st = load_study(_file(tmp_path, name="nsga", more=radius, objectives=two,
                          optuna_table="n_trials = 24\npopulation_size = 8"))  # fmt: skip
    s = _run(st, tmp_path)
    evs = _stored(s)
    samples = [e for e in evs if e.task.kind is TaskKind.SAMPLE and e.result.status is Status.OK]
    trials = _trials(s, "nsga")
    assert len(trials) == 24 and st.optuna.sampler.value == "nsga2"
    assert len(samples) == len({tuple(sorted(t.params.items())) for t in trials})  # a repeated child is stored once
    res = analyse(st, evs)
    # Brute force: pairwise domination (theta maximised, stroke minimised) over every stored design.
    vals = [(e.result.metrics["theta_all_directions_rad"], -e.result.metrics["tendon_stroke_m"]) for e in samples]
    front = {samples[i].task.key for i, a in enumerate(vals)
             if not any(b[0] >= a[0] and b[1] >= a[1] and b != a for b in vals)}  # fmt: skip
    assert {e.task.key for e in res.pareto} == front and len(front) >= 2
    assert {t.user_attrs["task_key"] for t in trials} == {e.task.key for e in samples}


def test_choice_variables_are_categorical(tmp_path):
    """Choices of r and ell: the sampler only asks for listed values; a repeated design is told its
    stored result (evaluated once); the best is the brute-force best of the designs tried."""
    more = '[[variables]]\nfield = "tendon_radius_m"\nvalues = [0.020, 0.030, 0.040]\n'
    text = _file(tmp_path, name="choice", more=more, optuna_table="n_trials = 16").read_text()
    text = text.replace("lower = 0.1215\nupper = 0.1365\npoints = 4", "values = [0.125, 0.129, 0.133]")
    (tmp_path / "choice.toml").write_text(text)
    st = load_study(tmp_path / "choice.toml")
    s = _run(st, tmp_path)
    trials = _trials(s, "choice")
    assert len(trials) == 16
    assert all(t.params["tendon_radius_m"] in (0.02, 0.03, 0.04) and t.params["backbone_length_m"] in (0.125, 0.129, 0.133)
               for t in trials)  # fmt: skip
    designs = {(t.params["tendon_radius_m"], t.params["backbone_length_m"]) for t in trials}
    evs = [e for e in _stored(s) if e.task.kind is TaskKind.SAMPLE]
    assert len(evs) == len(designs) < 16  # 9 designs at most: some trials were told a stored result
    assert s.n_computed == len(designs) + 1
    closed = {d: min(d[1] - L_MIN, L_MAX - d[1]) / d[0] for d in designs}
    best = analyse(st, _stored(s)).best
    assert best.result.metrics["theta_all_directions_rad"] == pytest.approx(max(closed.values()), rel=1e-9)
    for t in trials:  # every trial was told its design's value
        assert t.values[0] == pytest.approx(closed[(t.params["tendon_radius_m"], t.params["backbone_length_m"])], rel=1e-9)


def test_constraints_and_invalid_designs_make_trials_infeasible(tmp_path):
    """ell from 110 mm: below l_min the design is invalid (the validator refuses it); a constraint
    on the tendon stroke excludes some valid designs. Each trial's Optuna constraints are all <= 0
    exactly when the grid's rule (methods.violation) says feasible."""
    cons = '\n[[constraints]]\nmetric = "tendon_stroke_m"\nmax = 0.0165\n'
    text = _file(tmp_path, name="cons", objectives=cons, optuna_table="n_trials = 24").read_text()
    (tmp_path / "cons.toml").write_text(text.replace("lower = 0.1215", "lower = 0.110"))
    st = load_study(tmp_path / "cons.toml")
    s = _run(st, tmp_path)
    evs = {e.task.key: e for e in _stored(s)}
    trials = _trials(s, "cons")
    kinds = {"invalid": 0, "violated": 0, "feasible": 0}
    for t in trials:
        ev = evs[t.user_attrs["task_key"]]
        assert t.state is optuna.trial.TrialState.COMPLETE
        feasible = all(c <= 0.0 for c in t.constraints.values())
        assert feasible == (violation(st, ev) == 0.0)
        if ev.result.status is Status.INVALID:
            assert t.constraints["valid"] > 0 and "backbone_length_m" in t.user_attrs["message"]
            kinds["invalid"] += 1
        else:
            kinds["violated" if not feasible else "feasible"] += 1
    assert all(n > 0 for n in kinds.values()), kinds
    best = analyse(st, list(evs.values())).best
    assert best.result.status is Status.OK and best.result.metrics["tendon_stroke_m"] <= 0.0165


# ------------------------------------------------------------------------------------------------
# Store, resume, dashboard storage, determinism
# ------------------------------------------------------------------------------------------------
def _params(trials):
    return [tuple(sorted(t.params.items())) for t in trials]


def test_resume_evaluates_only_the_remaining_trials_and_asks_for_the_same_ones(tmp_path, monkeypatch):
    """A run stopped in the middle of its 7th trial (an evaluation raising, as a kill would leave
    it: that trial in flight) resumes with the rest only; the trials are those of an uninterrupted
    run; raising n_trials continues the finished study (n_trials is not part of its definition)."""
    f = _file(tmp_path, name="resume", optuna_table="n_trials = 12\nn_startup_trials = 4")
    real = optuna_method.run_task
    calls = []

    def stop_at_the_8th(study, task):
        calls.append(task.key)
        if len(calls) == 8:  # the baseline, 6 trials, then the 7th trial is in flight
            raise KeyboardInterrupt
        return real(study, task)

    monkeypatch.setattr(optuna_method, "run_task", stop_at_the_8th)
    with pytest.raises(KeyboardInterrupt):
        _run(load_study(f), tmp_path)
    monkeypatch.setattr(optuna_method, "run_task", real)
    db = tmp_path / "results" / "resume" / DATABASE_NAME
    with StudyStore(db) as s:
        assert s.count() == 7
    again = _run(load_study(f), tmp_path)
    assert (again.n_stored_before, again.n_computed) == (7, 6)
    trials = _trials(again, "resume")
    assert len(trials) == 12 and all(t.state is optuna.trial.TrialState.COMPLETE for t in trials)
    clean = _run(load_study(f), tmp_path, results="clean")
    assert _params(trials) == _params(_trials(clean, "resume"))
    f.write_text(f.read_text().replace("n_trials = 12", "n_trials = 15"))
    more = _run(load_study(f), tmp_path)
    assert (more.n_stored_before, more.n_computed) == (13, 3)
    assert len(_trials(more, "resume")) == 15
    assert _run(load_study(f), tmp_path).n_computed == 0  # done
    fresh = _run(load_study(f), tmp_path, fresh=True)
    assert (fresh.n_stored_before, fresh.n_computed) == (0, 16) and len(_trials(fresh, "resume")) == 15


def test_dashboard_storage_holds_the_trials_and_is_rebuilt_from_the_store(tmp_path):
    f = _file(tmp_path, name="dash", optuna_table="n_trials = 8")
    s = _run(load_study(f), tmp_path)
    path = s.directory / OPTUNA_DATABASE_NAME
    assert path.is_file()
    loaded = optuna.load_study(study_name="dash", storage=f"sqlite:///{path}")
    assert len(loaded.get_trials(states=(optuna.trial.TrialState.COMPLETE,))) == 8
    assert loaded.directions == [optuna.study.StudyDirection.MAXIMIZE]
    stored = {e.task.key: e for e in _stored(s)}
    for t in loaded.get_trials():
        assert t.values[0] == stored[t.user_attrs["task_key"]].result.metrics["theta_all_directions_rad"]
    # the Optuna file lost: made anew from study.sqlite (no evaluation repeated), then continued
    for p in s.directory.glob(OPTUNA_DATABASE_NAME + "*"):
        p.unlink()
    f.write_text(f.read_text().replace("n_trials = 8", "n_trials = 10"))
    again = _run(load_study(f), tmp_path)
    assert (again.n_stored_before, again.n_computed) == (9, 2)
    trials = _trials(again, "dash")
    assert len(trials) == 10 and {t.user_attrs["task_key"] for t in trials[:8]} == set(stored) - {
        e.task.key for e in stored.values() if e.task.kind is TaskKind.BASELINE}


def test_same_seed_same_trials_other_seed_other_trials(tmp_path):
    a = _run(load_study(_file(tmp_path, name="seeded", optuna_table="n_trials = 8\nseed = 7\nn_startup_trials = 3")), tmp_path, results="a")
    b = _run(load_study(_file(tmp_path, name="seeded", optuna_table="n_trials = 8\nseed = 7\nn_startup_trials = 3")), tmp_path, results="b")
    c = _run(load_study(_file(tmp_path, name="seeded", optuna_table="n_trials = 8\nseed = 8\nn_startup_trials = 3")), tmp_path, results="c")
    pa, pb, pc = (_params(_trials(x, "seeded")) for x in (a, b, c))
    assert pa == pb and pa != pc
    assert [e.task.key for e in _stored(a)] == [e.task.key for e in _stored(b)]


def test_local_processes_run_batches_of_the_worker_count(tmp_path):
    st = load_study(_file(tmp_path, name="pool", optuna_table="n_trials = 6"))
    s = _run(st, tmp_path, workers=2)
    assert s.executor == "local (2 processes)"
    evs = _stored(s)
    assert sum(e.task.kind is TaskKind.SAMPLE for e in evs) == 6
    assert all(e.worker.split(":")[-1] != str(os.getpid()) for e in evs)  # computed by the worker processes
    assert len(_trials(s, "pool")) == 6
    for e in evs:  # the workers' results are the closed form
        ell = e.values["backbone_length_m"]
        assert e.result.metrics["theta_all_directions_rad"] == pytest.approx(min(ell - L_MIN, L_MAX - ell) / 0.020, rel=1e-9)


def test_worst_case_box_ranks_trials_and_sensitivity_perturbs_every_design(tmp_path):
    """robust = worst_case with the tendon radius +-10 %: the closed form's worst corner is the
    largest radius, so every trial is told min(ell - l_min, l_max - ell) / (1.1 r) (the box_min:
    metric); with sensitivity, each stored design is then evaluated at r low and r high."""
    box = '[uncertainty]\nrobust = "worst_case"\nparameters = [{field = "tendon_radius_m", relative = 0.1}]\n'
    text = _file(tmp_path, name="box", optuna_table="n_trials = 6").read_text() + "\n" + box
    (tmp_path / "box.toml").write_text(text)
    st = load_study(tmp_path / "box.toml")
    s = _run(st, tmp_path)
    evs = _stored(s)
    stored = {e.task.key: e for e in evs}
    trials = _trials(s, "box")
    for t in trials:
        ell = t.params["backbone_length_m"]
        ev = stored[t.user_attrs["task_key"]]
        assert t.values[0] == ev.result.metrics["box_min:theta_all_directions_rad"]
        assert t.values[0] == pytest.approx(min(ell - L_MIN, L_MAX - ell) / (1.1 * 0.020), rel=1e-9)
        assert t.values[0] < ev.result.metrics["theta_all_directions_rad"]
    main_designs = [e for e in evs if e.task.kind in (TaskKind.BASELINE, TaskKind.SAMPLE)]
    perturbed = [e for e in evs if e.task.kind is TaskKind.PERTURBED]
    assert len(main_designs) == 7 and len(perturbed) == 2 * 7
    assert sorted({round(e.values["tendon_radius_m"], 12) for e in perturbed}) == [0.018, 0.022]
    from cauto_opt.study.uncertainty import sensitivity_table

    rows = sensitivity_table(st, analyse(st, evs))
    assert [r["side"] for r in rows] == ["nominal", "low", "high"] and all(r["optimum"] is not None for r in rows)


def test_dask_cluster_runs_the_trials(tmp_path):
    distributed = pytest.importorskip("distributed")
    st = load_study(_file(tmp_path, name="dasky", optuna_table="n_trials = 4"))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:  # fmt: skip
        s = run_study(st, RunOptions(results_dir=tmp_path / "r", scheduler=cluster.scheduler_address,
                                     progress=ProgressMode.NEVER, report=False))  # fmt: skip
    assert s.executor.startswith("dask tcp://127.0.0.1:")
    evs = _stored(s)
    assert sum(e.task.kind is TaskKind.SAMPLE for e in evs) == 4 and len(_trials(s, "dasky")) == 4
    assert all(e.worker.split(":")[-1] != str(os.getpid()) for e in evs)  # computed by the Dask workers


def test_sigkill_then_resume_asks_for_the_same_trials(tmp_path):
    """A `study run` killed with SIGKILL while its trials run: the next run computes exactly the
    designs not stored ((1 + n_trials) minus those stored at the kill) and the study has the trials
    of an uninterrupted run (same seed, serial)."""
    import signal
    import sqlite3
    import subprocess
    import sys
    import time
    from pathlib import Path

    f = _file(tmp_path, name="killed", optuna_table="n_trials = 30\nn_startup_trials = 5")
    results = tmp_path / "results"
    db = results / "killed" / DATABASE_NAME

    def count():
        try:
            con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
            try:
                return con.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]
            finally:
                con.close()
        except sqlite3.OperationalError:
            return 0

    cmd = [sys.executable, "-m", "cauto_opt", "study", "run", str(f), "--results", str(results), "--no-report", "--workers", "1"]
    proc = subprocess.Popen(cmd, cwd=Path(__file__).resolve().parents[1], env={**os.environ, "CI": "1"},
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    deadline = time.monotonic() + 120.0
    while count() < 6 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    at_kill = count()
    assert proc.returncode == -signal.SIGKILL and 6 <= at_kill < 31, "the run must be killed in the middle"
    again = _run(load_study(f), tmp_path)
    assert (again.n_stored_before, again.n_computed) == (at_kill, 31 - at_kill)
    clean = _run(load_study(f), tmp_path, results="clean")
    assert _params(_trials(again, "killed")) == _params(_trials(clean, "killed"))


def test_cmaes_tells_infeasible_designs_as_failed_trials(tmp_path):
    """CMA-ES takes no constraints: a design violating one (or invalid) is a failed trial; every
    trial's design is still stored, and the best is the closed-form best of the feasible ones."""
    pytest.importorskip("cmaes")
    cons = '\n[[constraints]]\nmetric = "theta_all_directions_rad"\nmax = 0.35\n'
    st = load_study(_file(tmp_path, name="cma", objectives=cons, optuna_table='n_trials = 12\nsampler = "cmaes"'))
    s = _run(st, tmp_path)
    stored = {e.task.key: e for e in _stored(s)}
    trials = _trials(s, "cma")
    assert len(trials) == 12
    states = {t.state for t in trials}
    assert states == {optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL}, states
    for t in trials:
        ev = stored[t.user_attrs["task_key"]]
        assert (t.state is optuna.trial.TrialState.FAIL) == (violation(st, ev) > 0.0) and not t.constraints
    ells = [stored[t.user_attrs["task_key"]].values["backbone_length_m"] for t in trials]
    closed = [min(x - L_MIN, L_MAX - x) / 0.020 for x in ells]
    best = analyse(st, list(stored.values())).best
    assert best.result.metrics["theta_all_directions_rad"] == pytest.approx(max(c for c in closed if c <= 0.35), rel=1e-9)


def test_cmaes_without_its_package_is_refused_before_any_evaluation(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "cmaes", None)  # as if not installed
    st = load_study(_file(tmp_path, name="nocma", optuna_table='n_trials = 4\nsampler = "cmaes"'))
    with pytest.raises(InputError) as e:
        _run(st, tmp_path)
    assert e.value.field == "optuna.sampler" and "pip install cmaes" in str(e.value)
    with StudyStore(tmp_path / "results" / "nocma" / DATABASE_NAME) as s:
        assert s.count() == 0


def test_bench_counts_the_trials_until_the_target_is_reached(tmp_path):
    """The bench's count: the first feasible trial (in trial order) whose first objective reaches
    the target, checked against the trials' closed-form values; None when none reaches it."""
    from cauto_opt.bench.bench_optuna import _first_reaching

    st = load_study(_file(tmp_path, name="reach", optuna_table="n_trials = 6"))
    s = _run(st, tmp_path)
    trials = sorted(_trials(s, "reach"), key=lambda t: t.number)
    closed = [min(t.params["backbone_length_m"] - L_MIN, L_MAX - t.params["backbone_length_m"]) / 0.020 for t in trials]
    target = sorted(closed)[-3]  # the third best: reached, but not necessarily by the first trial
    count, seconds, best = _first_reaching(s.directory, st, target - 1e-12)
    assert count == 1 + next(i for i, c in enumerate(closed) if c >= target - 1e-12)
    assert seconds > 0.0 and best == pytest.approx(max(closed), rel=1e-9)
    assert _first_reaching(s.directory, st, max(closed) + 1e-3)[:2] == (None, None)


def test_study_check_counts_the_trials(capsys):
    """``study check`` of an Optuna study names its trials (the fixed tasks come on top)."""
    import json as _json
    from pathlib import Path as _Path

    from cauto_opt.cli.main import main

    file = _Path(__file__).resolve().parents[1] / "studies" / "optimise_radius_lengths_optuna.toml"
    assert main(["study", "check", str(file), "--json"]) == 0
    out = _json.loads(capsys.readouterr().out)
    assert out["method"] == "optuna" and out["trials"] == 120 and "tasks" not in out and out["fixed_tasks"] >= 1


def test_report_draws_no_grid_heat_map_of_optuna_trials(tmp_path):
    """Optuna's trials lie anywhere in the bounds: the report's heat map 'over the design grid'
    would snap them onto the points grid, so there is none (the grid method keeps it)."""
    from types import SimpleNamespace

    from cauto_opt.report.figures import plot_grid_heatmap

    two = [SimpleNamespace(field="tendon_radius_m"), SimpleNamespace(field="tendon_length_min_m")]
    study = SimpleNamespace(variables=two, method=SimpleNamespace(value="optuna"))
    assert plot_grid_heatmap(study, None, tmp_path) is None
