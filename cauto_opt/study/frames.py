"""A study's stored evaluations as a pandas DataFrame (pandas is imported only when asked for)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cauto_opt.analysis.frames import require_pandas
from cauto_opt.errors import InputError
from cauto_opt.study.storage import DATABASE_NAME, StudyStore

__all__ = ["evaluations_frame"]

#: Columns that describe the evaluation itself; variables and metrics follow them.
BASE_COLUMNS = ("index", "kind", "status", "message", "elapsed_s", "key")


def evaluations_frame(directory: str | Path) -> Any:
    """Every stored evaluation of a study, one row per evaluated design.

    Parameters
    ----------
    directory : str or Path
        The study's results directory (``results/NAME/``, holding ``study.sqlite``), or the
        ``study.sqlite`` file itself.

    Returns
    -------
    pandas.DataFrame
        In task order: ``index`` (position in the study's task list), ``kind`` (``baseline``,
        ``sample``, ``start``, ``perturbed``), ``status`` (``ok``, ``invalid``, ``failed``),
        ``message`` (why a design is invalid or failed), ``elapsed_s``, ``key``, then one column
        per variable (the design field's value, SI) and one per metric (NaN where a design has
        none, e.g. one that failed). Metrics stored under a former name appear under the current
        one.

    Raises
    ------
    InputError
        If ``directory`` holds no ``study.sqlite``.
    """
    pd = require_pandas("evaluations_frame")
    path = Path(directory)
    db = path if path.suffix == ".sqlite" else path / DATABASE_NAME
    if not db.is_file():
        raise InputError("directory", str(directory),
                         f"a study results directory holding {DATABASE_NAME} (run `cauto-opt study run` first)")  # fmt: skip
    with StudyStore.open_existing(db) as store:
        evaluations = store.evaluations()
    variables: list[str] = []
    metrics: list[str] = []
    rows = []
    for ev in evaluations:
        row: dict[str, Any] = {"index": ev.task.index, "kind": ev.task.kind.value, "status": ev.result.status.value,
                               "message": ev.result.message, "elapsed_s": ev.elapsed_s, "key": ev.task.key}  # fmt: skip
        for name, value in ev.values.items():
            if name not in variables:
                variables.append(name)
            row[name] = value
        for name, value in ev.result.metrics.items():
            column = name if name not in variables and name not in BASE_COLUMNS else f"metric_{name}"
            if column not in metrics:
                metrics.append(column)
            row[column] = value
        rows.append(row)
    columns = [*BASE_COLUMNS, *variables, *metrics]
    return pd.DataFrame(rows, columns=columns)
