"""Method ``optuna``: an Optuna sampler chooses the designs, the study's own evaluation computes them.

A study with ``method = "optuna"`` and an ``[optuna]`` table (``n_trials``, ``sampler = "tpe" |
"nsga2" | "cmaes"``, ``seed``, ``n_startup_trials``, ``population_size``;
:class:`~cauto_opt.study.schema.OptunaOptions`) is run by asking Optuna for designs (ask/tell):

- Variables: a continuous variable is ``suggest_float`` over ``[lower, upper]`` (its ``points`` is
  not used: the sampler picks any value of the range); a variable with ``values = [...]`` is
  ``suggest_categorical`` over its choices.
- Every trial's design is evaluated by :func:`~cauto_opt.study.workers.run_task` as a grid sample
  (:attr:`~cauto_opt.study.evaluate.TaskKind.SAMPLE`, key :func:`~cauto_opt.study.methods.task_key`
  of its variable values) and stored in ``study.sqlite`` like every other task, so ``study
  report``, ``study list`` and the report's best design, Pareto front and sensitivity work on
  them unchanged (:func:`~cauto_opt.study.methods.analyse`). A trial whose design is already stored
  (the sampler asked for it again) is told the stored result without a second evaluation.
- Objectives are told with their sense (Optuna's maximize / minimize directions), with
  ``robust = "worst_case"`` at their worst over the uncertainty box (``box_min:`` / ``box_max:``
  metrics, :func:`~cauto_opt.study.methods.objective_value`). Constraints are told as Optuna
  constraints (``Trial.set_constraint``: a value <= 0 is feasible; Optuna 5 replaced the samplers'
  ``constraints_func`` by it): one per ``[[constraints]]`` table, its violation
  (:meth:`~cauto_opt.study.schema.Constraint.violation`, worst over the box with the worst case),
  and ``valid``, 0 for a design that exists and was analysed. An invalid or failed design is
  recorded as the grid records it (status and message, infeasible) and told as infeasible, with
  every constraint at :data:`INFEASIBLE_CONSTRAINT` and, having no metrics, the worst objective
  values told so far (0 before any). CMA-ES takes no constraints: an infeasible design is told to
  it as a failed trial (it samples anew).
- The Optuna study lives in ``results/NAME/optuna.sqlite3`` (an Optuna RDB storage, study name
  NAME), so ``optuna-dashboard sqlite:///results/NAME/optuna.sqlite3`` shows the trials while the
  study runs: the sampler works on an in-memory copy of it (Optuna's RDB storage commits every
  trial attribute on its own), and each trial is copied to the file once it is told. ``study.sqlite``
  is the record: when the Optuna study does not match it (another study definition, a trial whose
  design is not stored, ``--fresh``, the file deleted), the Optuna study is made anew from the
  stored samples (each told again, in task order).
- Resume: the next run of a killed one starts from the trials in ``optuna.sqlite3`` and asks for
  more until the study has ``n_trials``. A trial in flight at the kill is not in the file; the
  sampler, seeded as before (below), asks for the same design again, and a design already stored
  is told from the store, not evaluated again. Raising ``n_trials`` in the file continues a
  finished study (the definition hash leaves it out).
- Parallel: the runner's executors, local processes or a Dask cluster, kept for the whole run;
  trials are asked for in batches of the worker count (Dask: its threads), each batch evaluated in
  parallel and told when all of it is in. A batch's later trials are asked for without the results
  of its earlier ones (TPE treats them as bad, its constant liar), so a parallel run's sequence of
  trials differs from a serial one's; with the same seed and worker count it is the same again.
- Determinism: the sampler is seeded anew before each batch from ``seed`` and the number of
  trials finished (:func:`batch_seed`), so a run with the same seed and serial local evaluation
  (``--workers 1``) asks for the same trials, also when it was killed and resumed.
- Sensitivity (``[uncertainty]`` with ``sensitivity``): once the trials are done, each stored
  design (baseline and samples) is evaluated with each uncertain parameter at its low and high
  value (:func:`~cauto_opt.study.methods.perturbed_tasks`), as for the grid.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.study.evaluate import Evaluation, Status, Task, TaskKind
from cauto_opt.study.methods import objective_value, perturbed_tasks, task_key, tasks_for
from cauto_opt.study.schema import OptunaSampler, Sense, Study, box_max_key, box_min_key
from cauto_opt.study.workers import init_worker, kernel_threads_per_worker, run_task, run_worker_task

if TYPE_CHECKING:
    from cauto_opt.progress import Progress
    from cauto_opt.study.runner import RunOptions
    from cauto_opt.study.storage import StudyStore

__all__ = [
    "INFEASIBLE_CONSTRAINT",
    "OPTUNA_DATABASE_NAME",
    "OptunaRun",
    "batch_seed",
    "dashboard_command",
    "optuna_storage_url",
    "trial_constraints",
    "trial_values",
]

#: The Optuna storage file in a study directory.
OPTUNA_DATABASE_NAME = "optuna.sqlite3"
#: Constraint value told for a design that is invalid or failed (finite: Optuna's storage and the
#: dashboard keep it as a number).
INFEASIBLE_CONSTRAINT = 1e9
#: Optuna study attribute holding the study definition's hash (which study its trials belong to).
_HASH_ATTR = "cauto_opt_definition_hash"
#: Trial attributes: the stored task's key, the design's status and message.
_KEY_ATTR = "task_key"
_STATUS_ATTR = "status"
_MESSAGE_ATTR = "message"
_MESSAGE_CHARS = 300
_VALID = "valid"
_SQLITE_COMPANIONS = ("-journal", "-wal", "-shm")
_SQLITE_TIMEOUT_S = 30.0


def _optuna() -> Any:
    """The optuna package, or the input error saying how to install it."""
    try:
        import optuna
    except ImportError:
        raise InputError("study.method", "optuna", "grid, pareto or gradient (method optuna needs the optuna package: "
                         "pip install 'cauto-opt[optuna]')") from None  # fmt: skip
    return optuna


def optuna_storage_url(directory: str | Path) -> str:
    """The Optuna RDB storage URL of a study directory's ``optuna.sqlite3`` (absolute path)."""
    return "sqlite:///" + str((Path(directory) / OPTUNA_DATABASE_NAME).resolve())


def dashboard_command(directory: str | Path) -> str:
    """The command that shows the study's trials, e.g. ``optuna-dashboard sqlite:///results/NAME/optuna.sqlite3``."""
    return f"optuna-dashboard sqlite:///{Path(directory) / OPTUNA_DATABASE_NAME}"


def batch_seed(seed: int, n_finished: int) -> int:
    """Seed of the sampler for the batch asked after ``n_finished`` finished trials."""
    return int(np.random.SeedSequence([seed, n_finished]).generate_state(1)[0])


def trial_values(study: Study, ev: Evaluation) -> list[float] | None:
    """The objective values told for ``ev`` (nominal, or the worst case over the box), None when
    the design has none (invalid, failed, or a metric missing)."""
    if ev.result.status is not Status.OK:
        return None
    vals = [objective_value(study, ev, o) for o in study.objectives]
    return vals if all(math.isfinite(v) for v in vals) else None


def trial_constraints(study: Study, ev: Evaluation) -> dict[str, float]:
    """Optuna constraints of ``ev`` (<= 0 feasible): ``valid`` and one violation per constraint,
    named ``INDEX:METRIC``; all :data:`INFEASIBLE_CONSTRAINT` for a design without metrics. Every
    value is <= 0 exactly when :func:`~cauto_opt.study.methods.violation` is 0."""
    ok = ev.result.status is Status.OK and trial_values(study, ev) is not None
    out = {_VALID: 0.0 if ok else INFEASIBLE_CONSTRAINT}
    m = ev.result.metrics
    for i, c in enumerate(study.constraints):
        keys = (box_min_key(c.metric), box_max_key(c.metric)) if study.worst_case else (c.metric.value,)
        v = max(c.violation(float(m.get(k, math.nan))) for k in keys) if ok else math.inf
        out[f"{i}:{c.metric.value}"] = min(v, INFEASIBLE_CONSTRAINT)
    return out


def _rdb_storage(directory: Path) -> Any:
    """The Optuna RDB storage of ``directory/optuna.sqlite3``, in SQLite's write-ahead-log mode with
    ``synchronous = NORMAL``: a commit survives a killed process (only a power loss may undo the last
    ones, and ``study.sqlite`` is the record) without a disk flush per trial attribute, and the
    dashboard reads while the run writes."""
    import sqlalchemy

    optuna = _optuna()
    storage = optuna.storages.RDBStorage(optuna_storage_url(directory), engine_kwargs={"connect_args": {"timeout": _SQLITE_TIMEOUT_S}})

    def _pragmas(con: Any, _record: Any) -> None:
        con.execute("PRAGMA journal_mode = WAL")
        con.execute("PRAGMA synchronous = NORMAL")

    sqlalchemy.event.listen(storage.engine, "connect", _pragmas)
    storage.engine.dispose()  # the connections made so far without them
    return storage


def _distributions(study: Study) -> dict[str, Any]:
    from optuna.distributions import CategoricalDistribution, FloatDistribution

    return {v.field: CategoricalDistribution(v.choices) if v.categorical else FloatDistribution(v.lower, v.upper)
            for v in study.variables}  # fmt: skip


def _sampler(study: Study, seed: int) -> Any:
    optuna = _optuna()
    o = study.optuna
    if o.sampler is OptunaSampler.NSGA2:
        kw = {} if o.population_size is None else {"population_size": o.population_size}
        return optuna.samplers.NSGAIISampler(seed=seed, **kw)
    kw = {} if o.n_startup_trials is None else {"n_startup_trials": o.n_startup_trials}
    if o.sampler is OptunaSampler.CMAES:
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False, **kw)
    return optuna.samplers.TPESampler(seed=seed, **kw)


def _sample_task(study: Study, params: dict[str, Any], number: int) -> Task:
    inputs = {v.field: params[v.field] for v in study.variables}
    return Task(task_key(TaskKind.SAMPLE, inputs), 1 + number, TaskKind.SAMPLE, inputs)


class _Executor:
    """The runner's executors for batches of tasks, opened once for the whole run: this process,
    local worker processes (the study sent once to each) or a Dask cluster (the study scattered once)."""

    def __init__(self, study: Study, options: RunOptions, n_tasks: int) -> None:
        self.study = study
        self.options = options
        self._pool: cf.ProcessPoolExecutor | None = None
        self._client: Any = None
        self._shared: Any = None
        if options.scheduler:
            self.workers = 0  # known once connected
            self.label = f"dask {options.scheduler}"
            return
        workers = options.workers or os.cpu_count() or 1
        if workers < 1:
            raise InputError("--workers", workers, "an integer >= 1")
        self.workers = max(1, min(workers, n_tasks))
        self.label = "local (in process)" if self.workers == 1 else f"local ({self.workers} processes)"

    def open(self) -> int:
        """Start the workers; returns the batch size (the worker count, Dask: its threads)."""
        if self.options.scheduler:
            from distributed import Client

            try:
                self._client = Client(self.options.scheduler, timeout=self.options.scheduler_timeout_s, set_as_default=False)
            except (OSError, TimeoutError) as e:
                raise InputError("--scheduler", self.options.scheduler, f"the address of a running Dask scheduler ({e})") from None
            [self._shared] = self._client.scatter([self.study], broadcast=True)
            self.workers = max(1, sum(self._client.nthreads().values()))
        elif self.workers > 1:
            ctx = multiprocessing.get_context("spawn")
            init = (self.study, kernel_threads_per_worker(self.workers))
            self._pool = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=init_worker, initargs=init)
        return self.workers

    def run(self, tasks: Sequence[Task]) -> Iterator[Evaluation]:
        """Evaluate ``tasks``, yielding each evaluation as it finishes."""
        if self._client is not None:
            from distributed import as_completed

            futures = [self._client.submit(run_task, self._shared, t, key=f"cauto-opt-{self.study.name}-{t.key}", pure=False)
                       for t in tasks]  # fmt: skip
            for fut in as_completed(futures, loop=self._client.loop):
                yield fut.result()
        elif self._pool is not None:
            futs = [self._pool.submit(run_worker_task, t) for t in tasks]
            try:
                for fut in cf.as_completed(futs):
                    yield fut.result()
            finally:
                for fut in futs:
                    fut.cancel()
        else:
            for t in tasks:
                yield run_task(self.study, t)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None


class OptunaRun:
    """One run of a study with ``method = "optuna"`` (used by :func:`~cauto_opt.study.runner.run_study`
    under its run lock, after the store is bound to the study).

    Opening it matches the Optuna study in ``optuna.sqlite3`` to the store (made anew from the
    stored samples when they differ), copies it to memory and counts what is left;
    :meth:`evaluations` then evaluates the baseline, the trials and the perturbed tasks, yielding
    every evaluation for the runner to store (a trial is told to Optuna once its design is
    stored, then copied to the file).

    Attributes
    ----------
    n_stored_before : int
        Evaluations stored when the run started.
    n_todo : int
        Evaluations (and repeated trials) expected of this run, counting every remaining trial as a
        new design: the progress total.
    n_tasks : int
        ``n_stored_before + n_todo``.
    executor : str
        Where the designs are evaluated (as the other methods' runs say it).
    """

    def __init__(self, study: Study, store: StudyStore, directory: Path, options: RunOptions) -> None:
        from cauto_opt.inputs import check_output_path

        optuna = _optuna()
        if study.optuna.sampler is OptunaSampler.CMAES:
            try:
                import cmaes  # noqa: F401  (Optuna's CMA-ES sampler imports it when it first samples)
            except ImportError:
                raise InputError("optuna.sampler", "cmaes", "tpe, or cmaes with the cmaes package Optuna's CMA-ES sampler "
                                 "needs installed (pip install cmaes)", f"study {study.name}") from None  # fmt: skip
        path = Path(directory) / OPTUNA_DATABASE_NAME
        for p in (path, *(path.with_name(path.name + s) for s in _SQLITE_COMPANIONS)):
            check_output_path("--results", p)
        self.study = study
        self.store = store
        self._verbosity = optuna.logging.get_verbosity()
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self._storage = _rdb_storage(directory)
        self._distributions = _distributions(study)
        self._worst: list[float | None] = [None] * len(study.objectives)
        self._known = {e.task.key: e for e in store.evaluations()}
        self.n_stored_before = len(self._known)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)  # set_metric_names
            self._rdb = self._matching_study(options.fresh)
        # The sampler works on an in-memory copy (Optuna's RDB storage costs several commits per
        # trial attribute); each finished trial is copied to the file, in order, as it is told.
        self._ostudy = optuna.create_study(directions=self._directions())
        trials = [t for t in self._rdb.get_trials(deepcopy=False) if t.state.is_finished()]
        for t in trials:
            self._ostudy.add_trial(t)
            if t.state is optuna.trial.TrialState.COMPLETE and t.user_attrs.get(_STATUS_ATTR) == Status.OK.value:
                self._note_values(t.values)  # the worst values told so far (placeholders of designs without metrics)
        n_trials = int(study.optuna.n_trials or 0)
        self._n_new = max(0, n_trials - len(trials))
        remaining = self._n_new
        base = [t for t in tasks_for(study) if t.key not in self._known]
        samples = [e.task for e in self._known.values() if e.task.kind is TaskKind.SAMPLE]
        k = 0 if study.uncertainty is None or not study.uncertainty.sensitivity else 2 * len(study.uncertainty.parameters)
        perturbed = [t for t in perturbed_tasks(study, samples, 0) if t.key not in self._known]
        self.n_todo = len(base) + remaining * (1 + k) + len(perturbed)
        self.n_tasks = self.n_stored_before + self.n_todo
        self._executor = _Executor(study, options, max(1, self.n_todo))
        self.executor = self._executor.label

    # the Optuna study ---------------------------------------------------------------------------
    def _directions(self) -> list[str]:
        return ["maximize" if o.sense is Sense.MAXIMIZE else "minimize" for o in self.study.objectives]

    def _matching_study(self, fresh: bool) -> Any:
        """The Optuna study of the store: the stored one if it matches, else made anew from the store."""
        optuna = _optuna()
        name = self.study.name
        if name in optuna.get_all_study_names(self._storage):
            old = optuna.load_study(study_name=name, storage=self._storage)
            directions = ["maximize" if d == optuna.study.StudyDirection.MAXIMIZE else "minimize" for d in old.directions]
            finished = [t for t in old.get_trials(deepcopy=False) if t.state.is_finished()]
            if (not fresh and old.user_attrs.get(_HASH_ATTR) == self.study.definition_hash and directions == self._directions()
                    and all(t.user_attrs.get(_KEY_ATTR) in self._known for t in finished)
                    and all(t.state.is_finished() for t in old.get_trials(deepcopy=False))):  # fmt: skip
                return old
            optuna.delete_study(study_name=name, storage=self._storage)
        new = optuna.create_study(storage=self._storage, study_name=name, directions=self._directions())
        new.set_user_attr(_HASH_ATTR, self.study.definition_hash)
        new.set_user_attr("title", self.study.title)
        new.set_metric_names([o.metric.value for o in self.study.objectives])
        for ev in sorted((e for e in self._known.values() if e.task.kind is TaskKind.SAMPLE), key=lambda e: e.task.index):
            new.add_trial(self._frozen_trial(ev))
        return new

    def _frozen_trial(self, ev: Evaluation) -> Any:
        """A finished trial telling the stored ``ev`` (to make the Optuna study anew from the store)."""
        optuna = _optuna()
        state, values, constraints, attrs = self._told(ev)
        trial = optuna.trial.create_trial(
            state=state, values=values, params={v.field: ev.values[v.field] for v in self.study.variables},
            distributions=self._distributions, user_attrs=attrs,
        )  # fmt: skip
        for k, c in constraints.items():
            trial.set_constraint(k, c)
        return trial

    def _note_values(self, values: Sequence[float] | None) -> None:
        for i, (v, o) in enumerate(zip(values or (), self.study.objectives, strict=False)):
            w = self._worst[i]
            self._worst[i] = v if w is None else (min(w, v) if o.sense is Sense.MAXIMIZE else max(w, v))

    def _told(self, ev: Evaluation) -> tuple[Any, list[float] | None, dict[str, float], dict[str, Any]]:
        """What a trial of design ``ev`` is told: state, values, constraints and user attributes."""
        optuna = _optuna()
        values = trial_values(self.study, ev)
        constraints = trial_constraints(self.study, ev)
        attrs = {_KEY_ATTR: ev.task.key, _STATUS_ATTR: ev.result.status.value}
        if ev.result.message:
            attrs[_MESSAGE_ATTR] = ev.result.message[:_MESSAGE_CHARS]
        if values is not None:
            self._note_values(values)
        if self.study.optuna.sampler is OptunaSampler.CMAES:  # no constraints: an infeasible design is a failed trial
            if values is None or any(c > 0.0 for c in constraints.values()):
                return optuna.trial.TrialState.FAIL, None, {}, attrs
            return optuna.trial.TrialState.COMPLETE, values, {}, attrs
        if values is None:
            values = [0.0 if w is None else w for w in self._worst]
        return optuna.trial.TrialState.COMPLETE, values, constraints, attrs

    def _tell(self, trial: Any, ev: Evaluation) -> None:
        state, values, constraints, attrs = self._told(ev)
        for k, v in attrs.items():
            trial.set_user_attr(k, v)
        for k, c in constraints.items():
            trial.set_constraint(k, c)
        self._rdb.add_trial(self._ostudy.tell(trial, values, state=state))

    # the run ------------------------------------------------------------------------------------
    def evaluations(self, progress: Progress) -> Iterator[Evaluation]:
        """Evaluate the baseline, the trials (asked for and told in batches) and the perturbed
        tasks; yield each new evaluation as it finishes (the caller stores it). ``progress`` is
        advanced per trial told from the store and its total set exactly before the perturbed tasks."""
        optuna = _optuna()
        executor = self._executor
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                batch = executor.open()
                yield from self._run_tasks(executor, [t for t in tasks_for(self.study) if t.kind is TaskKind.BASELINE])
                while self._n_new > 0:
                    n = min(batch, self._n_new)
                    self._reseed()
                    trials = [self._suggest(self._ostudy.ask()) for _ in range(n)]
                    self._n_new -= n
                    yield from self._batch(executor, trials, progress)
                main = [e.task for e in self._known.values() if e.task.kind in (TaskKind.BASELINE, TaskKind.SAMPLE)]
                first = 1 + max((e.task.index for e in self._known.values()), default=0)
                perturbed = [t for t in perturbed_tasks(self.study, main, first) if t.key not in self._known]
                progress.total = progress.done + len(perturbed)
                yield from self._run_tasks(executor, perturbed)
        finally:
            executor.close()
            optuna.logging.set_verbosity(self._verbosity)

    def _reseed(self) -> None:
        """A sampler seeded from the study's seed and the number of finished trials (:func:`batch_seed`)."""
        n_finished = sum(t.state.is_finished() for t in self._ostudy.get_trials(deepcopy=False))
        self._ostudy.sampler = _sampler(self.study, batch_seed(self.study.optuna.seed, n_finished))

    def _suggest(self, trial: Any) -> Any:
        """``trial`` with every variable suggested (a value already suggested is kept)."""
        for v in self.study.variables:
            if v.categorical:
                trial.suggest_categorical(v.field, list(v.choices))
            else:
                trial.suggest_float(v.field, v.lower, v.upper)
        return trial

    def _run_tasks(self, executor: _Executor, tasks: Sequence[Task]) -> Iterator[Evaluation]:
        for ev in executor.run([t for t in tasks if t.key not in self._known]):
            self._known[ev.task.key] = ev
            yield ev

    def _batch(self, executor: _Executor, trials: Sequence[Any], progress: Progress) -> Iterator[Evaluation]:
        """Evaluate the designs of ``trials`` not stored yet (each once), then tell every trial, in order."""
        tasks: dict[str, Task] = {}
        keys = []
        for trial in trials:
            task = _sample_task(self.study, trial.params, trial.number)
            keys.append(task.key)
            if task.key in self._known or task.key in tasks:
                progress.advance()  # a design asked for again: told the stored result
            else:
                tasks[task.key] = task
        yield from self._run_tasks(executor, list(tasks.values()))
        for trial, key in zip(trials, keys, strict=True):
            self._tell(trial, self._known[key])
