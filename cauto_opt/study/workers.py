"""How a study's task is run: :func:`run_task` in any process (this one, a local worker, a Dask
worker), and the local worker processes' start-up (:func:`init_worker`) and task (:func:`run_worker_task`).

The runner (:mod:`cauto_opt.study.runner`) and the Optuna method's executors
(:mod:`cauto_opt.study.optuna_method`) both use them and sit above this module; so do the task's
steps beyond one design's evaluation (:mod:`cauto_opt.study.evaluate`): the worst case over the
uncertainty box (:mod:`cauto_opt.study.uncertainty`) and the gradient start
(:mod:`cauto_opt.study.gradient`).
"""

from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING, Any

from cauto_opt.study.evaluate import (
    NLP_OBJECTIVE_PROFILE,
    DesignResult,
    Evaluation,
    Task,
    TaskKind,
    _worker_name,
    evaluate_design,
)

if TYPE_CHECKING:
    from cauto_opt.study.schema import Study

__all__ = ["init_worker", "kernel_threads_per_worker", "run_task", "run_worker_task"]


def run_task(study: Any, task: Task) -> Evaluation:
    """Run one task (in any process: local pool or Dask worker) and return its evaluation."""
    t0 = time.perf_counter()
    if task.kind is TaskKind.START:
        from cauto_opt.study.gradient import optimise_from

        values, objective, message = optimise_from(study, task.inputs)
        result = evaluate_design(study, values)
        profiles = {**result.profiles, NLP_OBJECTIVE_PROFILE: [objective]}
        result = DesignResult(result.status, result.metrics, profiles, (result.message + " " + message).strip())
    else:
        values = dict(task.inputs)
        result = evaluate_design(study, values)
        if task.kind in (TaskKind.BASELINE, TaskKind.SAMPLE) and getattr(study, "worst_case", False):
            from cauto_opt.study.uncertainty import worst_case_result

            result = worst_case_result(study, values, result)
    return Evaluation(task=task, values=dict(values), result=result, elapsed_s=time.perf_counter() - t0, worker=_worker_name())


def _die_with_parent() -> None:
    """Worker initialiser: on Linux, ask for SIGKILL when the parent dies (``kill -9`` of the run)."""
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the pool's own shutdown applies
        pass


#: The study of a local worker process, set once by :func:`init_worker`.
_WORKER_STUDY: Study | None = None


#: Environment variable of the compiled wrench loops' thread count (:mod:`cauto_opt.analysis.wrench.kernel`).
_KERNEL_THREADS_ENV = "CAUTO_OPT_THREADS"


def init_worker(study: Study, kernel_threads: int) -> None:
    """Local worker initialiser: die with the parent, keep the study for every task of the run, and
    give the compiled analysis loops ``kernel_threads`` threads unless the user chose a number."""
    global _WORKER_STUDY
    _die_with_parent()
    os.environ.setdefault(_KERNEL_THREADS_ENV, str(kernel_threads))
    _WORKER_STUDY = study


def kernel_threads_per_worker(workers: int) -> int:
    """The CPUs this process may use shared among ``workers`` processes (at least one each): the
    workers already run designs in parallel, so threads beyond that only compete for the cores."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return max(1, cpus // workers)


def run_worker_task(task: Task) -> Evaluation:
    """Evaluate ``task`` with the study the worker was started with."""
    if _WORKER_STUDY is None:  # pragma: no cover - only reachable if the initialiser did not run
        raise RuntimeError("study worker started without its study")
    return run_task(_WORKER_STUDY, task)
