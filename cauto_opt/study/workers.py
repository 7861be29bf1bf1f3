"""The local worker processes of a study run: what each is started with and how it runs a task.

The runner (:mod:`cauto_opt.study.runner`) and the Optuna method's executors
(:mod:`cauto_opt.study.optuna_method`) start their process pools with :func:`init_worker` and
submit :func:`run_worker_task`; both sit above this module.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from cauto_opt.study.evaluate import Evaluation, Task, run_task

if TYPE_CHECKING:
    from cauto_opt.study.schema import Study

__all__ = ["init_worker", "kernel_threads_per_worker", "run_worker_task"]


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
