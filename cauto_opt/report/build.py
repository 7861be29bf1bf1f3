"""Build ``results/NAME/``: report.html (self-contained, with interactive plotly views inline), figures (PNG, SVG), CSV tables, summary.json.

Everything is made from the study database alone (:class:`~cauto_opt.study.storage.StudyStore`):
``cauto-opt study report NAME`` rebuilds it without evaluating any design.
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import math
import os
import platform
import shutil
import subprocess
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cauto_opt.errors import InputError
from cauto_opt.progress import SILENT, Phases, Progress, split_total_s
from cauto_opt.report.figures import (
    best_phrase,
    is_load_sweep,
    plot_grid_heatmap,
    plot_pareto,
    plot_sensitivity,
    plot_sweep,
    plot_workspace_maps,
    role_name,
    sweep_curve,
)
from cauto_opt.report.html import render_html
from cauto_opt.study.evaluate import Evaluation
from cauto_opt.study.methods import StudyResults, analyse
from cauto_opt.study.metrics import METRICS, Metric
from cauto_opt.study.schema import Study, study_as_stored
from cauto_opt.study.storage import DATABASE_NAME, StudyStore

if TYPE_CHECKING:
    from cauto_opt.study.runner import RunSummary

__all__ = ["FIGURES_DIR", "REPORT_NAME", "SUMMARY_NAME", "TABLES_DIR", "build_report", "provenance", "report_run", "run_timing"]

REPORT_NAME = "report.html"
SUMMARY_NAME = "summary.json"
FIGURES_DIR = "figures"
TABLES_DIR = "tables"
_PACKAGES = ("cauto-opt", "numpy", "scipy", "casadi", "cvxpy", "clarabel", "ruckig", "mujoco", "matplotlib", "dask",
             "distributed")  # fmt: skip
_GIT_TIMEOUT_S = 5.0


def _git_commit() -> str:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=_GIT_TIMEOUT_S, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here, capture_output=True, text=True, timeout=_GIT_TIMEOUT_S, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)"
    return out + (" (with uncommitted changes)" if dirty else "")


def provenance(store: StudyStore, study: Study) -> dict[str, Any]:
    """Package versions, git commit, study-file hash, Python, and the timings of every run."""
    versions = {}
    for p in _PACKAGES:
        try:
            versions[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            versions[p] = "not installed"
    evs = store.evaluations()
    runs = [
        {
            "started_utc": _dt.datetime.fromtimestamp(r.started_at, _dt.UTC).isoformat(timespec="seconds"),
            # the run's own clock where it stored its split (the store's record starts after setup)
            "wall_s": None if r.finished_at is None else (split_total_s(r.phases_s) if r.phases_s else r.finished_at - r.started_at),
            "completed": r.finished_at is not None,
            "executor": r.executor,
            "n_tasks": r.n_tasks,
            "n_stored_before": r.n_stored_before,
            "n_computed": r.n_computed,
            "phases_s": r.phases_s,
        }
        for r in store.runs()
    ]
    return {
        "packages": versions,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "git_commit": _git_commit(),
        "study_file_sha256": study.source_hash,
        "runs": runs,
        "evaluation_cpu_s_total": sum(e.elapsed_s for e in evs),
        "report_built_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def _finite_json(obj: Any) -> Any:
    """JSON-ready copy: non-finite floats become None, other non-JSON values their ``str``."""
    if isinstance(obj, dict):
        return {str(k): _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return str(obj)


def _display_metrics(ev: Evaluation | None) -> dict[str, Any]:
    if ev is None:
        return {}
    out = {}
    for name, v in ev.result.metrics.items():
        try:
            info = METRICS[Metric(name)]
        except ValueError:
            continue
        out[name] = {"value": v, "display": info.display(v), "unit": info.display_unit, "label": info.label}
    return out


def _design_record(ev: Evaluation | None) -> dict[str, Any] | None:
    if ev is None:
        return None
    return {
        "key": ev.task.key,
        "kind": ev.task.kind.value,
        "values": dict(ev.values),
        "status": ev.result.status.value,
        "message": ev.result.message,
        "metrics": dict(ev.result.metrics),
        "metrics_display": _display_metrics(ev),
    }


def _gains(study: Study, res: StudyResults) -> dict[str, Any]:
    if res.best is None or res.baseline is None:
        return {}
    out = {}
    for o in study.objectives:
        b = float(res.best.result.metrics.get(o.metric.value, math.nan))
        a = float(res.baseline.result.metrics.get(o.metric.value, math.nan))
        rel = (b - a) / abs(a) if a not in (0.0,) and math.isfinite(a) else None
        out[o.metric.value] = {"baseline": a, "best": b, "difference": b - a, "relative": rel, "sense": o.sense.value}
    return out


def _write_tables(study: Study, res: StudyResults, directory: Path, binding: list[Any] | None = None) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    metric_names = sorted({k for e in res.evaluations for k in e.result.metrics})
    fields = [v.field for v in study.variables]
    header = ["index", "key", "kind", "status", "feasible", "violation", *fields, *metric_names, "message"]
    paths = []

    def rows(evs: list[tuple[Evaluation, bool, float]]) -> list[list[Any]]:
        out = []
        for e, f, v in evs:
            out.append(
                [e.task.index, e.task.key, e.task.kind.value, e.result.status.value, f, v if math.isfinite(v) else "inf"]
                + [e.values.get(k, "") for k in fields]
                + [e.result.metrics.get(k, "") for k in metric_names]
                + [e.result.message]
            )
        return out

    everything = list(zip(res.evaluations, res.feasible, res.violations, strict=True))
    front_keys = {e.task.key for e in res.pareto}
    for name, subset in (("designs.csv", everything), ("pareto.csv", [t for t in everything if t[0].task.key in front_keys])):
        p = directory / name
        with p.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(rows(subset))
        paths.append(p)
    p = directory / "best_vs_baseline.csv"
    with p.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["quantity", "unit", "baseline", "best"])
        for k in fields:
            w.writerow([k, "as named", res.baseline.values.get(k, "") if res.baseline else "", res.best.values.get(k, "") if res.best else ""])
        for k in metric_names:
            w.writerow([k, "SI (as named)", res.baseline.result.metrics.get(k, "") if res.baseline else "", res.best.result.metrics.get(k, "") if res.best else ""])
    paths.append(p)
    if binding:
        from cauto_opt.report.binding import binding_csv_rows

        p = directory / "binding_limits.csv"
        with p.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["design", "phi_deg", "theta_feasible_deg", "binding", "binding_readable"])
            w.writerows(binding_csv_rows(binding))
        paths.append(p)
    return paths


def run_timing(directory: str | Path) -> tuple[float | None, dict[str, Any] | None]:
    """The last run's wall time [s] and its split by phase as the report's ``summary.json`` shows
    them (None, None without a summary or a recorded split)."""
    try:
        runs = json.loads((Path(directory) / SUMMARY_NAME).read_text(encoding="utf-8"))["provenance"]["runs"]
    except (OSError, ValueError, KeyError, TypeError):
        return None, None
    if not runs:
        return None, None
    return runs[-1].get("wall_s"), runs[-1].get("phases_s")


def report_run(summary: RunSummary) -> RunSummary:
    """Build the report of the run that ``summary`` describes (:func:`cauto_opt.study.runner.run_study`)
    as the last phase of that run, on its clock; returns the summary with the report's phase in.

    The run's record in the store gets the whole split, report included, as the report's
    provenance shows it. A summary without its clock (not from :func:`run_study`) gets the report
    built without timing.
    """
    import dataclasses

    if summary.clock is None or summary.run_id is None:
        build_report(summary.directory)
        return summary
    with summary.clock.phase("report", "study report") as progress:
        build_report(summary.directory, progress=progress, timing=(summary.run_id, summary.clock))
    split = run_timing(summary.directory)[1]  # the split the report shows (taken when its summary was written)
    with StudyStore(summary.directory / DATABASE_NAME) as store:
        store.finish_run(summary.run_id, summary.n_computed, phases_s=split)
    return dataclasses.replace(summary, elapsed_s=split_total_s(split or {}), phases_s=split or {})


def build_report(directory: str | Path, progress: Progress = SILENT, timing: tuple[int, Phases] | None = None) -> Path:
    """(Re)build the report of the study stored in ``directory``; returns the path of report.html.

    ``progress`` is told the number of build steps (figures, sections, tables, the HTML) and
    advanced after each, with its name; it is closed at the end. ``timing``: the run that builds
    the report (its id in the store and its :class:`~cauto_opt.progress.Phases`): the provenance
    then shows that run's wall time up to the summary, split by phase, report included.
    """
    from cauto_opt.report.text import plain_matplotlib_text

    directory = Path(directory)
    _refuse_symlinks(directory)
    plain_matplotlib_text()  # design and load-case names in figures shown as typed ($ is not mathtext)
    with StudyStore.open_existing(directory / DATABASE_NAME) as store:
        text = store.get_meta("study_text") or ""
        study = study_as_stored(text, store.get_meta("study_name"), store.get_meta("base_design"), src=str(directory / DATABASE_NAME))
        evs = store.evaluations()
        res = analyse(study, evs)
        prov = provenance(store, study)
        artifacts = store.artifacts()
    fig_dir = directory / FIGURES_DIR
    if fig_dir.is_dir():  # the report owns this directory: no stale figures of an earlier build
        shutil.rmtree(fig_dir)
    figures: list[tuple[str, Path]] = []
    binding = _binding_data(study, res)
    binding_fig: list[tuple[str, Path]] = []
    sections: dict[str, list[tuple[str, Path]]] = {}
    from cauto_opt.report.uncertainty_section import uncertainty_summary
    from cauto_opt.study.uncertainty import worst_case_view

    uncertainty = uncertainty_summary(study, res, artifacts)
    uncertainty_fig: list[tuple[str, Path]] = []
    # with the worst case, the figures of the objectives show what the method ranks by
    fig_res = worst_case_view(study, res)
    wc = " (worst case over the uncertainty box)" if study.worst_case else ""

    def add(fig: tuple[str, Path] | None) -> None:
        if fig is not None:
            figures.append(fig)

    steps: list[tuple[str, Any]] = []
    sweep = is_load_sweep(study)  # a sweep over loads: metrics against the load, no best design, no Pareto front
    if res.evaluations:
        if sweep_curve(study):
            steps.append(("sweep", lambda: add(_sweep_figure(study, fig_res, fig_dir))))
        else:
            steps.append(("sensitivity", lambda: add(("Sensitivity to each " + ("swept load" if sweep else "design variable") + wc,
                                                      plot_sensitivity(study, fig_res, fig_dir)))))  # fmt: skip
        if len(study.objectives) >= 2 and not sweep:
            steps.append(("Pareto front", lambda: add(("Pareto front" + wc, plot_pareto(study, fig_res, fig_dir)))))
        steps.append(("design grid", lambda: add(_heatmap(study, fig_res, fig_dir, wc))))
        if binding:
            steps.append(("binding limits", lambda: binding_fig.append(_binding_figure(study, binding, fig_dir))))
        else:
            steps.append(("workspace maps", lambda: add((f"Workspace maps of the baseline and the {best_phrase(study)}",
                                                         plot_workspace_maps(res, fig_dir, study)))))  # fmt: skip
    from cauto_opt.report.extra_figures import extra_figure_steps
    from cauto_opt.report.twin_sections import section_figure_steps

    if uncertainty:
        from cauto_opt.report.uncertainty_section import plot_uncertainty

        def _uncertainty_figure() -> None:
            png = plot_uncertainty(study, uncertainty, fig_dir)
            if png is not None:
                uncertainty_fig.append(("How the first objective moves with the uncertain parameters", png))

        steps.append(("uncertainty", _uncertainty_figure))
    for note, draw in extra_figure_steps(study, res, artifacts, fig_dir):
        steps.append((note, lambda draw=draw: figures.extend(draw())))
    for note, draw in section_figure_steps(artifacts, fig_dir):
        steps.append((note, lambda draw=draw: sections.__setitem__(*draw())))
    closed_loop = _closed_loop_artifact(artifacts)
    if closed_loop is not None:  # drawn here from the series the extra wrote (closed_loop/ of the results directory)
        from cauto_opt.report.closed_loop_section import closed_loop_figures

        steps.append(("closed loop", lambda: sections.__setitem__(CLOSED_LOOP_SECTION, closed_loop_figures(closed_loop, directory, fig_dir))))
    if progress is not SILENT:
        progress.total = len(steps) + 2  # + tables, + HTML
    for note, step in steps:
        step()
        progress.advance(note=note)
    tables = _write_tables(study, res, directory / TABLES_DIR, binding)
    progress.advance(note="tables")
    summary = {
        "study": study.name,
        "title": study.title,
        "method": study.method.value,
        "objectives": [{"metric": o.metric.value, "sense": o.sense.value} for o in study.objectives],
        "constraints": [{"metric": c.metric.value, "min": c.min, "max": c.max} for c in study.constraints],
        "n_evaluations": len(res.evaluations),
        "n_feasible": int(sum(res.feasible)),
        # a sweep over a load has no best design: "best" is then the point the objectives rank first
        "load_sweep": sweep,
        "best": _design_record(res.best),
        "baseline": _design_record(res.baseline),
        "gain_over_baseline": _gains(study, res),
        "pareto_size": len(res.pareto),
        "figures": [str(p.relative_to(directory))
                    for _, p in binding_fig + uncertainty_fig + figures + [f for fs in sections.values() for f in fs]],
        "tables": [str(p.relative_to(directory)) for p in tables],
        "extras": sorted(artifacts),
        "provenance": prov,
    }
    if uncertainty is not None:
        summary["uncertainty"] = uncertainty
    if timing is not None and prov["runs"]:  # this run's clock, up to now (the report included)
        split = timing[1].split()
        prov["runs"][-1].update(phases_s=split, wall_s=split_total_s(split), completed=True)
    _write_atomic(directory / SUMMARY_NAME, json.dumps(_finite_json(summary), indent=2, allow_nan=False))
    binding_section = _binding_html(study, res, binding, binding_fig, directory)
    from cauto_opt.report.html import figure_html
    from cauto_opt.report.uncertainty_section import uncertainty_html

    uncertainty_section = uncertainty_html(study, uncertainty,
                                           lambda: "".join(figure_html(c, p, directory) for c, p in uncertainty_fig))  # fmt: skip
    from cauto_opt.report.interactive import anchored_html, interactive_html

    views = anchored_html(interactive_html(study, fig_res, artifacts), FIGURES_DIR)  # plotly views, each above its figure
    html = render_html(study, res, summary, figures, tables, artifacts, directory, section_figures=sections,
                       binding_html=binding_section, uncertainty_html=uncertainty_section, interactive=views)  # fmt: skip
    if closed_loop is not None:
        html = _with_closed_loop(html, closed_loop, sections.get(CLOSED_LOOP_SECTION, []), directory)
    out = directory / REPORT_NAME
    _write_atomic(out, html)
    progress.advance(note="report.html")
    progress.close()
    return out


#: Key of the closed-loop section's figures among the sections' figures.
CLOSED_LOOP_SECTION = "closed_loop"


def _closed_loop_artifact(artifacts: Any) -> Any:
    from cauto_opt.study.artifacts import ClosedLoopComparison

    return ClosedLoopComparison.stored(artifacts)


def _with_closed_loop(page: str, art: Any, figs: list[tuple[str, Path]], directory: Path) -> str:
    """``page`` with the closed-loop section after the experiment recording's section (the extras'
    last one present otherwise: before the interactive views or the tables)."""
    from cauto_opt.report.closed_loop_section import closed_loop_html
    from cauto_opt.report.html import figure_html

    sec = closed_loop_html(art, figs, lambda c, p: figure_html(c, p, directory)) + "\n"
    start = page.find('<h2 id="experiment-recording">')
    at = page.find("<h2", start + 1) if start >= 0 else -1
    if at < 0:
        at = min((i for i in (page.find("<h2>Interactive views</h2>"), page.find("<h2>Tables</h2>")) if i >= 0), default=len(page))
    return page[:at] + sec + page[at:]


def _sweep_figure(study: Study, res: StudyResults, fig_dir: Path) -> tuple[str, Path] | None:
    png = plot_sweep(study, res, fig_dir)
    return None if png is None else ("The study's metrics against the swept load (a load the torso carries, not a design choice)", png)


def _heatmap(study: Study, res: StudyResults, fig_dir: Path, note: str = "") -> tuple[str, Path] | None:
    heat = plot_grid_heatmap(study, res, fig_dir)
    return None if heat is None else ("Objective over the design grid" + note, heat)


def _binding_data(study: Study, res: StudyResults) -> list[Any]:
    """Binding limits per direction of the baseline and the best design (empty without wrench profiles)."""
    if not any("wrench_binding" in e.result.profiles for e in (res.baseline, res.best) if e is not None):
        return []
    from cauto_opt.report.binding import binding_data

    return binding_data(study, res)


def _binding_figure(study: Study, data: list[Any], fig_dir: Path) -> tuple[str, Path]:
    from cauto_opt.report.binding import plot_binding

    caption = f"Binding limit per direction of the baseline and the {best_phrase(study)} (which limit stops each direction)"
    return (caption, plot_binding(study, data, fig_dir))


def _binding_html(study: Study, res: StudyResults, data: list[Any], fig: list[tuple[str, Path]], directory: Path) -> str:
    if not data:
        return ""
    from cauto_opt.report.binding import binding_html
    from cauto_opt.report.html import figure_html
    from cauto_opt.report.labels import metric_label, metric_value_text

    m = Metric.SERVO_RANGE_EXCESS
    values = [(role, ev.result.metrics.get(m.value)) for role, ev in (("baseline", res.baseline), (role_name(study, "best"), res.best))
              if ev is not None and m.value in ev.result.metrics]  # fmt: skip
    note = ""
    if values:
        note = ("The servo range is not a separate limit of the wrench verdict (the tendon-length limits stand for the "
                f"stroke); the study checks it as the {metric_label(m)}: "
                + ", ".join(f"{r} {metric_value_text(m, v)}" for r, v in values) + ".")  # fmt: skip
    return binding_html(study, data, "".join(figure_html(c, p, directory) for c, p in fig), servo_note=note)


def _refuse_symlinks(directory: Path) -> None:
    """Refuse a study directory whose report outputs are symbolic links: the report would overwrite
    (or delete, for ``figures/``) whatever they point to."""
    for name in (REPORT_NAME, SUMMARY_NAME, FIGURES_DIR, TABLES_DIR, DATABASE_NAME):
        p = directory / name
        if p.is_symlink():
            raise InputError("NAME", str(directory), f"a study directory without symbolic links ({name} is a link to "
                             f"{os.readlink(p)!r}; remove it)")  # fmt: skip


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it over ``path`` (a reader
    never sees half a file, and a symbolic link at ``path`` is replaced, never followed)."""
    import tempfile

    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
