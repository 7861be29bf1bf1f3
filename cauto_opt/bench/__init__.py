"""Side-by-side benchmarks: each hot path against the baseline a user would write, in the same run.

Modules ``cauto_opt/bench/bench_*.py`` define ``BENCHMARKS``, a dict ``name -> callable(quick: bool)
-> BenchResult``. :func:`run_benchmarks` discovers and runs them; ``cauto-opt bench --json`` prints
``{name: {ours_us, baseline_us, speedup, agree, n, baseline}}``.
"""

from __future__ import annotations

import importlib
import pkgutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from cauto_opt.errors import InputError
from cauto_opt.progress import SILENT, Progress

__all__ = ["BenchResult", "discover", "run_benchmarks", "time_per_item"]


@dataclass(frozen=True)
class BenchResult:
    """One benchmark: per-item times of ours and of the baseline, measured in the same run.

    Attributes
    ----------
    ours_us, baseline_us : float
        Median wall time per item [microseconds].
    agree : bool
        Whether both produced the same results (within the tolerance stated in ``baseline``).
    n : int
        Items per timed call.
    baseline : str
        What the baseline is.
    """

    ours_us: float
    baseline_us: float
    agree: bool
    n: int
    baseline: str

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["speedup"] = self.baseline_us / self.ours_us if self.ours_us > 0 else float("inf")
        return d


def time_per_item(fn: Callable[[], Any], n_items: int, repeat: int = 5, min_time_s: float = 0.0) -> float:
    """Median wall time of ``fn()`` over ``repeat`` calls, divided by ``n_items`` [microseconds]."""
    times = []
    start = time.perf_counter()
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    while time.perf_counter() - start < min_time_s:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return times[len(times) // 2] / n_items * 1e6


def discover() -> dict[str, Callable[[bool], BenchResult]]:
    """All benchmarks of all ``bench_*`` modules, by name."""
    import cauto_opt.bench as pkg

    out: dict[str, Callable[[bool], BenchResult]] = {}
    for m in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if m.name.startswith("bench_"):
            out.update(importlib.import_module(f"cauto_opt.bench.{m.name}").BENCHMARKS)
    return out


def run_benchmarks(quick: bool = False, select: str | None = None, progress: Progress = SILENT) -> dict[str, dict[str, Any]]:
    """Run every benchmark (or those whose name contains ``select``); name -> result dict.

    ``progress`` is told the number of selected benchmarks and advanced after each, with its name.
    An empty selection is an :class:`~cauto_opt.errors.InputError` naming the known benchmarks.
    """
    chosen = {name: fn for name, fn in discover().items() if select is None or select in name}
    if not chosen:
        raise InputError("--select", select, "text contained in a benchmark name: " + ", ".join(discover()))
    if progress is not SILENT:
        progress.total = len(chosen)
    out = {}
    for name, fn in chosen.items():
        out[name] = fn(quick).to_dict()
        progress.advance(note=name)
    progress.close()
    return out
