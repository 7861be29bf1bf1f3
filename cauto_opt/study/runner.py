"""Run a study: compute the missing tasks (local processes or a Dask cluster), store each as it finishes.

The runner is resumable by construction: the task list is deterministic, every finished task is
committed to the study database at once (:class:`~cauto_opt.study.storage.StudyStore`), and a run
starts by skipping the tasks already stored. Killing a run at any moment loses at most the tasks in
flight; the next run computes exactly the rest. Method optuna asks for its designs while it runs
(:mod:`cauto_opt.study.optuna_method`) with the same executors and store.

Local worker processes are started fresh (``spawn``) and import the ``cauto_opt.study`` package,
hence this module: it imports the methods (scipy's quasi-random samplers) and the report extras
only where they are used, so that a worker takes from the study layer only what evaluating a design
needs. The runner computes and stores; it does not build the report (the study layer never imports
the report): the caller does that after the run, e.g. ``cauto-opt study run`` with
:func:`cauto_opt.report.build.report_run`, on the same clock. The study is sent to each worker
once, when it starts, rather than with every task, and the workers share the CPUs for the compiled analysis loops (``CAUTO_OPT_THREADS``, unless set): the
parallelism is over designs, and threads beyond the cores only compete for them.
"""

from __future__ import annotations

import concurrent.futures as cf
import enum
import json
import math
import multiprocessing
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from cauto_opt.errors import InputError
from cauto_opt.model.design import design_to_dict
from cauto_opt.progress import Phases, Progress, split_total_s
from cauto_opt.study.evaluate import Evaluation, Task
from cauto_opt.study.storage import DATABASE_NAME, RunLock, StudyStore
from cauto_opt.study.workers import init_worker, kernel_threads_per_worker, run_task, run_worker_task

if TYPE_CHECKING:
    from cauto_opt.study.schema import Study

__all__ = ["DEFAULT_RESULTS_DIR", "ProgressMode", "RunOptions", "RunSummary", "run_study", "study_directory"]

#: Where ``results/NAME/`` directories go by default (relative to the working directory).
DEFAULT_RESULTS_DIR = Path("results")
#: Default wait for a Dask scheduler to answer [s].
DASK_CONNECT_TIMEOUT_S = 20.0
#: Allowed waits for the Dask scheduler to answer [s].
SCHEDULER_TIMEOUT_RANGE_S = (0.1, 600.0)
#: Least time between two progress lines when stderr is not a terminal (ProgressMode.ALWAYS) [s].
_NON_TTY_INTERVAL_S = 10.0


class ProgressMode(enum.Enum):
    """When to draw the progress bar."""

    AUTO = "auto"  # on a terminal, not in CI (environment variable CI set)
    ALWAYS = "always"
    NEVER = "never"


@dataclass(frozen=True)
class RunOptions:
    """How to run a study.

    Attributes
    ----------
    results_dir : Path
        Parent of ``NAME/``.
    scheduler : str or None
        Address of an existing Dask scheduler (``tcp://host:port``); None runs local processes.
    workers : int or None
        Local worker processes (default: CPU count); 1 runs in this process.
    fresh : bool
        Delete stored results first instead of resuming.
    progress : ProgressMode
    report : bool
        Whether the caller builds the report after the run (``cauto-opt study run`` unless
        ``--no-report``, :func:`cauto_opt.report.build.report_run`); :func:`run_study` itself
        only computes and stores.
    scheduler_timeout_s : float
        How long to wait for the Dask scheduler to answer [s].
    """

    results_dir: Path = DEFAULT_RESULTS_DIR
    scheduler: str | None = None
    workers: int | None = None
    fresh: bool = False
    progress: ProgressMode = ProgressMode.AUTO
    report: bool = True
    scheduler_timeout_s: float = DASK_CONNECT_TIMEOUT_S

    def __post_init__(self) -> None:
        w = self.workers
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or w < 1):
            raise InputError("workers", w, "an integer >= 1 (or None: one per CPU)")
        lo, hi = SCHEDULER_TIMEOUT_RANGE_S
        t = self.scheduler_timeout_s
        if not (isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t) and lo <= t <= hi):
            raise InputError("scheduler_timeout_s", t, f"a number of seconds in [{lo:g}, {hi:g}]")


@dataclass(frozen=True)
class RunSummary:
    """What a run did.

    Attributes
    ----------
    directory : Path
        ``results/NAME/``.
    n_tasks : int
        Tasks of the study (method optuna: those stored before plus those expected of the run,
        counting every remaining trial as a new design).
    n_stored_before : int
        Tasks already stored when the run started (not recomputed).
    n_computed : int
        Tasks computed by this run.
    elapsed_s : float
        Whole wall time of the run, from the call of :func:`run_study` to the last artifact stored
        (to the report's summary written once :func:`cauto_opt.report.build.report_run` has built
        the report) [s]; the sum of ``phases_s``.
    executor : str
    phases_s : dict
        Its split by phase [s] (:meth:`cauto_opt.progress.Phases.split`): ``setup``,
        ``evaluations``, ``extras`` (by extra), ``analysis``, ``maps`` (by design),
        ``uncertainty``, ``report`` (once built), ``other``; the same numbers as the report's provenance.
    run_id : int or None
        The run's record in the store (None for a summary not made by :func:`run_study`).
    clock : Phases or None
        The run's clock, still running: the report built after the run is timed on it as one
        more phase of the same run.
    """

    directory: Path
    n_tasks: int
    n_stored_before: int
    n_computed: int
    elapsed_s: float
    executor: str
    phases_s: dict[str, Any] = field(default_factory=dict)
    run_id: int | None = None
    clock: Phases | None = field(default=None, repr=False, compare=False)


def study_directory(name: str, results_dir: Path = DEFAULT_RESULTS_DIR) -> Path:
    """``results_dir / name``, refused unless it is a direct child of ``results_dir`` (no ``..``,
    no separators, no symbolic link): results never land outside ``--results``."""
    allowed = "a study name that is one directory name inside --results (no '/', '..' or symbolic link)"
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\x00" in name or len(name) > 255:
        raise InputError("study.name", name, allowed)
    directory = Path(results_dir) / name
    if directory.is_symlink():
        raise InputError("study.name", name, allowed + f" ({directory} is a symbolic link)")
    return directory


def _shown(mode: ProgressMode) -> bool | None:
    """``enabled`` of :mod:`cauto_opt.progress` for ``mode`` (None, AUTO: on a terminal, not in CI)."""
    return {ProgressMode.ALWAYS: True, ProgressMode.NEVER: False}.get(mode)


def _progress(total: int, label: str, mode: ProgressMode, stream: TextIO) -> Progress:
    """The one progress counter (:mod:`cauto_opt.progress`) shown as ``mode`` says."""
    return Progress(label, total, enabled=_shown(mode), stream=stream, interval_s=_NON_TTY_INTERVAL_S)


def _run_in_process(study: Study, tasks: Sequence[Task]) -> Iterator[Evaluation]:
    for t in tasks:
        yield run_task(study, t)


def _run_local_pool(study: Study, tasks: Sequence[Task], workers: int) -> Iterator[Evaluation]:
    ctx = multiprocessing.get_context("spawn")
    init = (study, kernel_threads_per_worker(workers))
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker, initargs=init) as pool:
        futures = [pool.submit(run_worker_task, t) for t in tasks]
        try:
            for fut in cf.as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()


#: Longest wait for the TCP connection to the scheduler before Dask is asked at all [s].
SCHEDULER_PROBE_TIMEOUT_S = 3.0


def _probe_scheduler(address: str, timeout_s: float) -> None:
    """Open (and close) a TCP connection to ``HOST:PORT`` within a few seconds, or refuse the address."""
    import socket

    rest = address.split("://", 1)[-1]
    host, _, port = rest.rpartition(":")
    host = host.strip("[]")
    try:
        with socket.create_connection((host, int(port)), timeout=min(timeout_s, SCHEDULER_PROBE_TIMEOUT_S)):
            pass
    except (OSError, ValueError) as e:
        reason = getattr(e, "strerror", None) or str(e) or e.__class__.__name__
        raise InputError("--scheduler", address, f"the address of a running Dask scheduler (no answer: {reason})") from None


def _run_dask(study: Study, tasks: Sequence[Task], address: str, timeout_s: float) -> Iterator[Evaluation]:
    from distributed import Client, as_completed

    try:
        client = Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError) as e:
        raise InputError("--scheduler", address, f"the address of a running Dask scheduler ({e})") from None
    try:
        [shared] = client.scatter([study], broadcast=True)
        futures = [client.submit(run_task, shared, t, key=f"cauto-opt-{study.name}-{t.key}", pure=False) for t in tasks]
        for fut in as_completed(futures, loop=client.loop):
            yield fut.result()
    finally:
        client.close()


def _evaluations(study: Study, tasks: Sequence[Task], options: RunOptions) -> tuple[str, Iterator[Evaluation]]:
    if options.scheduler:
        return f"dask {options.scheduler}", _run_dask(study, tasks, options.scheduler, options.scheduler_timeout_s)
    workers = options.workers or os.cpu_count() or 1
    if workers < 1:
        raise InputError("--workers", workers, "an integer >= 1")
    workers = min(workers, max(1, len(tasks)))
    if workers == 1:
        return "local (in process)", _run_in_process(study, tasks)
    return f"local ({workers} processes)", _run_local_pool(study, tasks, workers)


def run_study(study: Study, options: RunOptions = RunOptions(), stream: TextIO = sys.stderr) -> RunSummary:
    """Compute every task of ``study`` not yet stored in ``results_dir/NAME/`` and the report's extras.

    The report is not built here: the caller builds it after the run when ``options.report`` says
    so (:func:`cauto_opt.report.build.report_run` takes the returned summary). Every phase of the
    run (the evaluations, each report extra, the analysis, the maps, the uncertainty box, then the
    report) is timed on one clock (:class:`cauto_opt.progress.Phases`) and
    shown while it runs as ``options.progress`` says; the split is stored with the run and shown in
    the report's provenance.

    Parameters
    ----------
    study : Study
    options : RunOptions
    stream : text stream
        Where the progress bar and the phases go.

    Returns
    -------
    RunSummary
    """
    phases = Phases(enabled=_shown(options.progress), stream=stream, interval_s=_NON_TTY_INTERVAL_S)
    directory = study_directory(study.name, options.results_dir)
    if options.scheduler:  # before anything is stored or deleted
        with phases.phase("setup", show=False):
            _probe_scheduler(options.scheduler, options.scheduler_timeout_s)
    with RunLock(directory):
        return _run_locked(study, options, directory, phases)


def _run_locked(study: Study, options: RunOptions, directory: Path, phases: Phases) -> RunSummary:
    with phases.phase("setup", "loading the study's analyses"):  # the imports are part of the wall time
        from cauto_opt.study.extras import compute_extras, wrench_maps
        from cauto_opt.study.methods import analyse, tasks_for
    with StudyStore(directory / DATABASE_NAME) as store:
        with phases.phase("setup", show=False):
            store.bind_study(study.definition_hash, study.source_text, options.fresh, legacy_hash=study.source_hash)
            store.bind_run_study(study.name, json.dumps(design_to_dict(study.base), sort_keys=True))
            plan = None
            if study.method.value == "optuna":  # its trials are asked for while it runs
                from cauto_opt.study.optuna_method import OptunaRun

                plan = OptunaRun(study, store, directory, options)
                n_tasks, n_before, n_todo, executor = plan.n_tasks, plan.n_stored_before, plan.n_todo, plan.executor
            else:
                tasks = tasks_for(study)
                done = store.stored_keys()
                todo = [t for t in tasks if t.key not in done]
                n_tasks, n_before, n_todo = len(tasks), len(tasks) - len(todo), len(todo)
                executor, stream_of_evals = _evaluations(study, todo, options)
            run_id = store.start_run(executor, n_tasks, n_before)
        n_computed = 0
        with phases.phase("evaluations", f"study {study.name}", total=n_todo) as progress:
            for ev in stream_of_evals if plan is None else plan.evaluations(progress):
                n_computed += store.put(ev)
                progress.advance()
        have = store.artifacts()
        with phases.phase("extras", "report extras", show=False):
            for name, value in compute_extras(study, have, phases, directory=directory).items():
                store.put_artifact(name, value)
        with phases.phase("analysis", "analysing the designs"):
            res = analyse(study, store.evaluations())
        with phases.phase("maps", "tension-feasibility maps", show=False):
            for name, value in wrench_maps(study, {"baseline": res.baseline, "best": res.best}, have, phases).items():
                store.put_artifact(name, value)
        if study.uncertainty is not None:
            from cauto_opt.study.uncertainty import uncertainty_artifact

            with phases.phase("uncertainty", "uncertainty box: the selection at every corner"):
                for name, value in uncertainty_artifact(study, res, have).items():
                    store.put_artifact(name, value)
        split = phases.split()
        store.finish_run(run_id, n_computed, phases_s=split)
    return RunSummary(directory, n_tasks, n_before, n_computed, split_total_s(split), executor, split, run_id, phases)

