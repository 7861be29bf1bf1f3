"""The paper's experiment from a recording: its Figs. 8-12 and Table 3 beside the model and the twin.

:func:`analyse_recording` reads a recording (``cauto-opt stream --record``; a calibration log works
too) and returns an :class:`ExperimentResult`; :func:`write_outputs` writes Table 3 (Markdown, CSV),
a JSON summary and the figures; :func:`experiment_section` gives the report's section data.
"""

from cauto_opt.experiment.analysis import ExperimentResult, ExperimentSeries, Table3Row, analyse_log, analyse_recording
from cauto_opt.experiment.section import experiment_section
from cauto_opt.experiment.signals import DerivativeFilter
from cauto_opt.experiment.tables import table3_markdown, write_outputs

__all__ = ["DerivativeFilter", "ExperimentResult", "ExperimentSeries", "Table3Row", "analyse_log", "analyse_recording",
           "experiment_section", "table3_markdown", "write_outputs"]
