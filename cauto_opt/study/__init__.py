"""Design studies: study files, evaluation of designs, methods (grid, Pareto, gradient), resumable runner."""

from cauto_opt.study.frames import evaluations_frame
from cauto_opt.study.runner import RunOptions, RunSummary, run_study
from cauto_opt.study.schema import Study, load_study

__all__ = ["RunOptions", "RunSummary", "Study", "evaluations_frame", "load_study", "run_study"]
