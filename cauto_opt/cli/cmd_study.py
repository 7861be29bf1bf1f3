"""``cauto-opt study``: run a design study (``run FILE``), rebuild its report (``report NAME``), check a file."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import re
import sys
from pathlib import Path
from typing import Any

from cauto_opt.cli.common import add_model_argument, apply_model_option, emit, format_value
from cauto_opt.errors import InputError
from cauto_opt.model.backbone import parse_model_spec
from cauto_opt.model.bound import bind_model
from cauto_opt.model.design import design_to_dict, load_design

_STUDY_SUFFIX = ".toml"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="design studies: optimise tendon radius and lengths against workspace size",
                       description="Design studies from a TOML file: variables, load cases, objectives, constraints and "
                       "a method; results in SQLite (resumable) and an HTML report.",
                       epilog="Example: cauto-opt study run studies/larmbot_paper.toml && cauto-opt study list")
    ss = p.add_subparsers(dest="study_command", required=True, metavar="ACTION")

    r = ss.add_parser("run", help="run a study file; results go to RESULTS/NAME/ (resumes by default)",
                      description="Run a study file: evaluate its designs (locally or on a Dask scheduler), store every "
                      "result in RESULTS/NAME/study.sqlite as it is computed (an interrupted run resumes where it "
                      "stopped) and build RESULTS/NAME/report.html.",
                      epilog="Example: cauto-opt study run studies/radius_sweep.toml --workers 2")  # fmt: skip
    r.add_argument("file", metavar="FILE", help="study file, e.g. studies/larmbot_paper.toml")
    r.add_argument("--results", default="results", help="parent directory of NAME/ (default: results)")
    group = r.add_mutually_exclusive_group()
    group.add_argument("--resume", dest="fresh", action="store_false", help="compute only what is missing (default)")
    group.add_argument("--fresh", dest="fresh", action="store_true", help="delete stored results and recompute all")
    r.add_argument("--scheduler", default=None, metavar="ADDRESS", help="address of a running Dask scheduler, e.g. tcp://127.0.0.1:8786")
    r.add_argument("--scheduler-timeout", type=float, default=20.0, metavar="SECONDS",
                   help="how long to wait for the Dask scheduler (default: 20 s)")  # fmt: skip
    r.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count; 1 = in process)")
    r.add_argument("--progress", choices=["auto", "always", "never"], default="auto",
                   help="progress bar with ETA (auto: on a terminal, not when CI is set)")  # fmt: skip
    r.add_argument("--no-report", action="store_true", help="do not build the report after the run")
    r.add_argument("--json", action="store_true", help="print machine-readable JSON")
    r.add_argument("--design", default=None, help=_DESIGN_HELP)
    add_model_argument(r)
    r.set_defaults(func=run_cmd, fresh=False)

    rp = ss.add_parser("report", help="rebuild RESULTS/NAME/report.html from stored results (no recomputation)",
                       description="Rebuild the HTML report (and summary.json) of a study from its stored results, "
                       "without evaluating any design, e.g. after a run with --no-report.",
                       epilog="Example: cauto-opt study report radius_sweep --results results")  # fmt: skip
    rp.add_argument("name", metavar="NAME", help="study name (or a study file, or a results directory)")
    rp.add_argument("--results", default="results", help="parent directory of NAME/ (default: results)")
    rp.add_argument("--json", action="store_true", help="print machine-readable JSON")
    rp.add_argument("--design", default=None, help="the --design the study was run with (selects NAME__DESIGN/)")
    add_model_argument(rp)
    rp.set_defaults(func=report_cmd)

    c = ss.add_parser("check", help="validate a study file and list its designs, without running it",
                      description="Validate a study file (variables, load cases, objectives, constraints, method) "
                      "and list the designs a run would evaluate, without evaluating any.",
                      epilog="Example: cauto-opt study check studies/radius_sweep.toml --json")  # fmt: skip
    c.add_argument("file", metavar="FILE")
    c.add_argument("--json", action="store_true", help="print machine-readable JSON")
    c.add_argument("--design", default=None, help=_DESIGN_HELP)
    add_model_argument(c)
    c.set_defaults(func=check_cmd)

    ls = ss.add_parser("list", help="every study in a results directory: name, method, designs, best, date",
                       description="List every study stored under a results directory: its name, method, number of "
                       "designs, best design and date.",
                       epilog="Example: cauto-opt study list --results results")  # fmt: skip
    ls.add_argument("--results", default="results", help="directory holding the studies' NAME/ folders (default: results)")
    ls.add_argument("--json", action="store_true", help="print machine-readable JSON")
    ls.set_defaults(func=list_cmd)

    cp = ss.add_parser(
        "compare",
        help="two studies side by side: best (and baseline) designs and their metrics, one figure",
        description="Compare the stored results of two studies, e.g. the same study on two backbone models: the "
        "best (and baseline) design of each, their metrics and the relative differences B vs A.",
        epilog="Example: cauto-opt study compare larmbot_paper larmbot_paper__vertebrae-8 --out compare.png",
    )
    cp.add_argument("a", metavar="A", help="study name under --results, or a results directory")
    cp.add_argument("b", metavar="B", help="study name under --results, or a results directory")
    cp.add_argument("--results", default="results", help="parent directory of the studies (default: results)")
    cp.add_argument("--out", default=None, help="figure of the relative differences B vs A (.png or .svg)")
    cp.add_argument("--json", action="store_true", help="print machine-readable JSON")
    cp.set_defaults(func=compare_cmd)


_DESIGN_HELP = (
    "replace the study's [base] design by this preset or design file; results then go to RESULTS/NAME__DESIGN-HASH/ "
    "and the design is part of the stored study definition (resume stays safe)"
)


#: Longest part of a results directory name taken from a design's ``name``.
_DESIGN_SLUG_MAX = 40


def design_slug(name: str) -> str:
    """A design name as a results-directory part: lowercase letters, digits, '_', '-' only.

    A design ``name`` is free text (``x/../../outside``, ``a$b``); it never becomes a path as is.
    """
    slug = re.sub(r"[^a-z0-9_-]+", "-", str(name).lower()).strip("-_")[:_DESIGN_SLUG_MAX].strip("-_")
    return slug or "design"


def _override_name(study_name: str, design_name: str) -> str:
    design = load_design(design_name)
    data = json.dumps(design_to_dict(design), sort_keys=True)
    return f"{study_name}__{design_slug(design.name)}-{hashlib.sha256(data.encode()).hexdigest()[:8]}"


def _model_suffix(model: str) -> str:
    """``vertebrae:8`` -> ``__vertebrae-8`` (validated; a study name keeps to [a-z0-9_-])."""
    name, count = parse_model_spec(model, "--model")
    return f"__{name}" + ("" if count is None else f"-{count}")


#: Design keys that make up the backbone model (what ``--model`` sets).
_MODEL_KEYS = ("backbone_model", "vertebra_count")


def _load(file: str, design: str | None, model: str | None = None) -> Any:
    from cauto_opt.study.schema import load_study, metric_alias_notes

    study = load_study(file)
    for note in metric_alias_notes(study):
        print(f"cauto-opt study: note: {note}", file=sys.stderr)
    if design is not None:
        base = load_design(design)
        text = json.dumps(design_to_dict(base), sort_keys=True)
        study = dataclasses.replace(
            study,
            name=_override_name(study.name, design),
            base=base,
            source_text=study.source_text + f"\n# [base] replaced by --design {design}:\n# {text}\n",
        )
    if model is not None:
        varied = [v.field for v in study.variables if v.field in _MODEL_KEYS]
        if varied:
            raise InputError("--model", model, f"absent: the study varies {varied[0]} (its [[variables]] choose the model)")
        study = dataclasses.replace(
            study,
            name=study.name + _model_suffix(model),
            base=apply_model_option(study.base, model),
            source_text=study.source_text + f"\n# backbone model of [base] set by --model {model}\n",
        )
    return study


def run_cmd(args: argparse.Namespace) -> int:
    from cauto_opt.study.runner import ProgressMode, RunOptions, run_study

    study = _load(args.file, args.design, args.model)
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    options = RunOptions(  # checks the worker count and the scheduler timeout
        results_dir=Path(args.results),
        scheduler=args.scheduler,
        workers=args.workers,
        fresh=args.fresh,
        progress=ProgressMode(args.progress),
        report=not args.no_report,
        scheduler_timeout_s=args.scheduler_timeout,
    )
    s = run_study(study, options, stream=sys.stderr)
    if options.report:  # after the run, on its clock (the study layer never builds the report)
        from cauto_opt.report.build import report_run

        s = report_run(s)
    data = {
        "study": study.name,
        "directory": str(s.directory),
        "tasks": s.n_tasks,
        "stored_before": s.n_stored_before,
        "computed": s.n_computed,
        "elapsed_s": s.elapsed_s,
        "executor": s.executor,
        "report": None if args.no_report else str(s.directory / "report.html"),
    }
    emit(args, data)
    return 0


_SCHEDULER_PROTOCOLS = ("tcp", "tls")


def check_scheduler_address(address: str) -> str:
    """A Dask scheduler address ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` (checked before any work)."""
    allowed = "a Dask scheduler address tcp://HOST:PORT or tls://HOST:PORT, e.g. tcp://127.0.0.1:8786"
    m = re.fullmatch(r"(?:([a-z]+)://)?(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})", address.strip())
    if m is None or len(address) > 300:
        raise InputError("--scheduler", address, allowed)
    protocol, _host, port = m.groups()
    if protocol is not None and protocol not in _SCHEDULER_PROTOCOLS:
        raise InputError("--scheduler", address, allowed + f" (protocol {protocol!r} is not supported here)")
    if not 1 <= int(port) <= 65535:
        raise InputError("--scheduler", address, allowed + " (port in 1..65535)")
    return address


def _resolve_directory(name: str, results: str, design: str | None, model: str | None = None) -> Path:
    from cauto_opt.cli.common import check_path_text

    p = check_path_text("NAME", name)
    if p.suffix == _STUDY_SUFFIX and p.is_file():
        return Path(results) / _load(str(p), design, model).name
    if p.is_dir():
        return p
    base = name if design is None else _override_name(name, design)
    return Path(results) / (base if model is None else base + _model_suffix(model))


def report_cmd(args: argparse.Namespace) -> int:
    from cauto_opt.progress import Progress
    from cauto_opt.report.build import SUMMARY_NAME, build_report

    directory = _resolve_directory(args.name, args.results, args.design, args.model)
    out = build_report(directory, progress=Progress("study report", 0))
    summary = json.loads((directory / SUMMARY_NAME).read_text(encoding="utf-8"))
    best = summary.get("best") or {}
    # a sweep over a load (every variable a carried load) has no best design
    key = "first_ranked_sweep_point" if summary.get("load_sweep") else "best"
    emit(args, {"report": str(out), "evaluations": summary["n_evaluations"], "feasible": summary["n_feasible"],
                key: best.get("values")})  # fmt: skip
    return 0


def check_cmd(args: argparse.Namespace) -> int:
    from cauto_opt.study.methods import tasks_for

    study = _load(args.file, args.design, args.model)
    tasks = tasks_for(study)
    emit(
        args,
        {
            "study": study.name,
            "method": study.method.value,
            "variables": [v.field for v in study.variables],
            # optuna: the trials come on top of the fixed tasks (baseline, perturbed designs)
            **({"tasks": len(tasks)} if study.method.value != "optuna" else
               {"trials": study.optuna.n_trials, "fixed_tasks": len(tasks), "sampler": study.optuna.sampler.value}),
            "poses_per_design": study.evaluation.n_poses,
            "objectives": [o.metric.value for o in study.objectives],
            "backbone_model": ("varied by the study's variables (baseline " + bind_model(study.base).spec + ")"
                               if any(v.field in _MODEL_KEYS for v in study.variables) else bind_model(study.base).spec),
        },
    )
    return 0


#: Name of the stored summary of a study (as written by the report builder).
_SUMMARY = "summary.json"
#: Name of a study's store (:data:`cauto_opt.study.storage.DATABASE_NAME`; the import is deferred).
_STORE = "study.sqlite"
#: Design keys that are not values of the design (provenance text, the display name).
_NOT_DESIGN_VALUES = ("sources", "name")


def _summary_of(directory: Path, what: str) -> dict[str, Any]:
    """The study's summary: its summary.json, or (no report built, e.g. a run with ``--no-report``)
    the same parts read from its store (:func:`_store_summary`); ``"report"`` says which."""
    path = directory / _SUMMARY
    if not path.is_file():
        if (directory / _STORE).is_file():
            return _store_summary(directory, what)
        raise InputError(what, str(directory), f"a study results directory holding {_SUMMARY} or {_STORE} (run the study first)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(what, str(path), f"a readable {_SUMMARY} ({e.__class__.__name__})") from None
    if not isinstance(data, dict) or "study" not in data:
        raise InputError(what, str(path), f"a {_SUMMARY} written by cauto-opt study")
    return {**data, "report": True}


def _open_store(directory: Path, what: str) -> tuple[Any, list[Any], list[Any]]:
    """(study as run, its stored evaluations, its runs) from ``directory``'s store."""
    import sqlite3

    from cauto_opt.study.schema import study_as_stored
    from cauto_opt.study.storage import StudyStore

    path = directory / _STORE
    try:
        with StudyStore.open_existing(path) as store:
            text = store.get_meta("study_text")
            if not text:
                raise InputError(what, str(path), f"a {_STORE} written by cauto-opt study run (it holds no study)")
            study = study_as_stored(text, store.get_meta("study_name"), store.get_meta("base_design"), src=str(path))
            return study, store.evaluations(), store.runs()
    except sqlite3.DatabaseError as e:
        raise InputError(what, str(path), f"a readable {_STORE} ({e})") from None


def _evaluation_record(ev: Any) -> dict[str, Any] | None:
    """A stored design as summary.json records it: its values and metrics (SI and as displayed)."""
    if ev is None:
        return None
    from cauto_opt.study.metrics import METRICS, Metric

    shown = {}
    for name, v in ev.result.metrics.items():
        try:
            info = METRICS[Metric(name)]
        except ValueError:
            continue
        shown[name] = {"value": v, "display": info.display(v), "unit": info.display_unit, "label": info.label}
    return {"values": dict(ev.values), "status": ev.result.status.value, "metrics": dict(ev.result.metrics), "metrics_display": shown}


def _store_summary(directory: Path, what: str) -> dict[str, Any]:
    """What :func:`list_cmd` and :func:`compare_cmd` read of a summary, from the study's store: the
    best and baseline designs by the method's own analysis (as the report builder finds them)."""
    import datetime as dt

    from cauto_opt.study.methods import analyse

    study, evs, runs = _open_store(directory, what)
    res = analyse(study, evs)
    last = max((r.finished_at or r.started_at for r in runs), default=None)
    return {
        "study": study.name,
        "method": study.method.value,
        "n_evaluations": len(res.evaluations),
        "n_feasible": int(sum(res.feasible)),
        "best": _evaluation_record(res.best),
        "baseline": _evaluation_record(res.baseline),
        "provenance": {"last_run_utc": None if last is None else dt.datetime.fromtimestamp(last, dt.UTC).isoformat(timespec="seconds")},
        "report": False,
    }


def _study_dir(name: str, results: str, what: str) -> Path:
    direct = Path(name)
    if (direct / _SUMMARY).is_file() or (direct / _STORE).is_file():
        return direct
    if "/" in name or "\\" in name or name in ("", ".", ".."):
        raise InputError(what, name, f"a study name under --results or a results directory holding {_SUMMARY} or {_STORE}")
    return Path(results) / name


def list_cmd(args: argparse.Namespace) -> int:
    root = Path(args.results)
    if not root.is_dir():
        raise InputError("--results", args.results, "an existing directory")
    rows = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir() and ((p / _SUMMARY).is_file() or (p / _STORE).is_file())):
        try:
            s = _summary_of(sub, "--results")
        except InputError:
            continue  # a damaged summary or store is not a study to list
        best = s.get("best") or {}
        prov = s.get("provenance") or {}
        rows.append({
            "name": sub.name,
            "study": s.get("study"),
            "method": s.get("method"),
            "designs": s.get("n_evaluations"),
            "feasible": s.get("n_feasible"),
            "best": best.get("values"),
            "load_sweep": bool(s.get("load_sweep")),  # then "best" is the first-ranked sweep point, not a design
            "date_utc": prov.get("report_built_utc") or prov.get("last_run_utc"),
            "report": s["report"],
        })  # fmt: skip
    if args.json:
        emit(args, {"results": str(root), "studies": rows})
        return 0
    if not rows:
        print(f"no studies in {root}")
        return 0
    for r in rows:
        best = format_value(r["best"] or {})
        report = "" if r["report"] else "  no report (cauto-opt study report NAME builds it)"
        what = "load sweep, first-ranked point" if r["load_sweep"] else "best"
        print(f"{r['name']:<40}  {r['method'] or '-':<8}  {r['designs']!s:>5} designs  {what}: {best}  {r['date_utc'] or ''}{report}")
    return 0


def _metrics(entry: dict[str, Any] | None) -> dict[str, dict[str, Any]]:
    if not entry:
        return {}
    from cauto_opt.study.metrics import METRIC_ALIASES, METRICS, Metric, canonical_metric_name, canonical_metrics

    shown = {canonical_metric_name(k): v for k, v in (entry.get("metrics_display") or {}).items()}
    renamed = {m.value for m in METRIC_ALIASES.values()}
    out = {}
    for key, value in canonical_metrics(entry.get("metrics") or {}).items():  # a summary of an earlier version: former names
        d = shown.get(key) or {}
        label = METRICS[Metric(key)].label if key in renamed else d.get("label", key)  # not the former label
        out[key] = {"value": value, "display": d.get("display", value), "unit": d.get("unit", ""), "label": label}
    return out


def _relative(new: Any, ref: Any) -> float | None:
    """(new - ref) / |ref|, or None when either is not a number or ref is 0 or not finite."""
    import math

    if not (isinstance(new, (int, float)) and isinstance(ref, (int, float))) or isinstance(new, bool) or isinstance(ref, bool):
        return None
    if ref == 0 or not (math.isfinite(ref) and math.isfinite(new)):
        return None
    return (new - ref) / abs(ref)


def _base_design(directory: Path, what: str) -> dict[str, Any] | None:
    """The base design a study ran with (from its store), as a design file's keys; None without a store."""
    if not (directory / _STORE).is_file():
        return None
    study, _evs, _runs = _open_store(directory, what)
    return design_to_dict(study.base)


def _same(a: Any, b: Any) -> bool:
    import math

    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0) or (math.isnan(a) and math.isnan(b))
    return a == b


def base_differences(base_a: dict[str, Any], base_b: dict[str, Any]) -> list[dict[str, Any]]:
    """The design fields whose base values differ: field, value in A, value in B, unit (from the
    field's name: ``bending_angle_max_deg`` -> deg); provenance text and the design's name left out."""
    from cauto_opt.report.labels import key_label

    out = []
    for key in sorted(set(base_a) | set(base_b)):
        if key in _NOT_DESIGN_VALUES:
            continue
        a, b = base_a.get(key), base_b.get(key)
        if not _same(a, b):
            out.append({"field": key, "a": a, "b": b, "unit": key_label(key)[1]})
    return out


def compare_cmd(args: argparse.Namespace) -> int:
    if args.out and Path(args.out).suffix.lower() not in (".png", ".svg"):
        raise InputError("--out", args.out, "a .png or .svg file")
    da, db = _study_dir(args.a, args.results, "A"), _study_dir(args.b, args.results, "B")
    sa, sb = _summary_of(da, "A"), _summary_of(db, "B")
    base_a, base_b = _base_design(da, "A"), _base_design(db, "B")
    differences = None if base_a is None or base_b is None else base_differences(base_a, base_b)
    own_baseline = bool(differences)  # different starting designs: each best against its own baseline
    baselines = {"a": _metrics(sa.get("baseline")), "b": _metrics(sb.get("baseline"))}
    table = []
    for role in ("best", "baseline"):
        ma, mb = _metrics(sa.get(role)), _metrics(sb.get(role))
        for key in sorted(set(ma) | set(mb)):
            a, b = ma.get(key), mb.get(key)
            va = a["value"] if a else None
            vb = b["value"] if b else None
            row = {"design": role, "metric": key, "label": (a or b)["label"], "unit": (a or b)["unit"], "a": (a or {}).get("display"),
                   "b": (b or {}).get("display"), "relative_difference": _relative(vb, va)}  # fmt: skip
            if role == "best":  # the gain of each study's best over its own baseline
                for side, v in (("a", va), ("b", vb)):
                    row[f"gain_{side}"] = _relative(v, (baselines[side].get(key) or {}).get("value"))
            table.append(row)
    # text and figure show each metric's display label and unit (the key's own unit may differ: *_rad shown in deg)
    data = {
        "a": {"name": da.name, "study": sa.get("study"), "best": (sa.get("best") or {}).get("values"), "report": sa["report"]},
        "b": {"name": db.name, "study": sb.get("study"), "best": (sb.get("best") or {}).get("values"), "report": sb["report"]},
        "base_differences": differences,
        "gains": "each study's best against its own baseline (the base designs differ)" if own_baseline else "B relative to A",
        "metrics": table,
    }
    if args.out:
        data["figure"] = str(_compare_figure(table, da.name, db.name, Path(args.out), own_baseline))
    if args.json:
        emit(args, data)
        return 0
    print(f"A = {da.name}   B = {db.name}")
    if differences is None:
        missing = " and ".join(n for n, base in ((da.name, base_a), (db.name, base_b)) if base is None)
        print(f"base designs: not compared ({missing}: no {_STORE})")
    elif differences:
        print(f"base designs differ in {len(differences)} field(s):")
        fw = max(len(d["field"]) for d in differences)
        for d in differences:
            print(f"  {d['field']:<{fw}}  A: {format_value(d['a'], d['field'])}  B: {format_value(d['b'], d['field'])}  {d['unit']}".rstrip())
        print("gains: each study's best against its own baseline (B's values are not relative to A's: the bases differ)")
    else:
        print("base designs: the same (B relative to A)")
    print(f"best A: {format_value(data['a']['best'] or {})}   best B: {format_value(data['b']['best'] or {})}")
    width = max((len(r["label"]) for r in table), default=6)

    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:+.2f} %"

    if own_baseline:
        print(f"{'':<8}  {'':<{width}}  {'A':>12}  {'B':>12}  {'':<8}  {'A vs own baseline':>18}  {'B vs own baseline':>18}")
    for r in table:
        fa = "-" if r["a"] is None else f"{r['a']:.6g}"
        fb = "-" if r["b"] is None else f"{r['b']:.6g}"
        if own_baseline:
            gains = f"{pct(r.get('gain_a')):>18}  {pct(r.get('gain_b')):>18}" if r["design"] == "best" else ""
            print(f"{r['design']:<8}  {r['label']:<{width}}  {fa:>12}  {fb:>12}  {r['unit']:<8}  {gains}".rstrip())
        else:
            print(f"{r['design']:<8}  {r['label']:<{width}}  {fa:>12}  {fb:>12}  {r['unit']:<8}  {pct(r['relative_difference'])}")
    if args.out:
        print(f"figure: {data['figure']}")
    return 0


def _compare_figure(table: list[dict[str, Any]], name_a: str, name_b: str, out: Path, own_baseline: bool = False) -> Path:
    """Bars of the best designs: B relative to A, or (``own_baseline``: the bases differ) each study's
    gain over its own baseline, A's and B's side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from cauto_opt.report.text import mpl_text, plain_matplotlib_text

    plain_matplotlib_text()
    best = [r for r in table if r["design"] == "best"]
    if own_baseline:
        rows = [r for r in best if r.get("gain_a") is not None or r.get("gain_b") is not None]
    else:
        rows = [r for r in best if r["relative_difference"] is not None]
    fig, ax = plt.subplots(figsize=(11, 0.35 * max(len(rows), 3) * (2 if own_baseline else 1) + 1.5))
    labels = [mpl_text(r["label"]) for r in rows]
    if own_baseline:
        y = np.arange(len(rows))
        gain = lambda r, side: 100 * (r.get(f"gain_{side}") or 0.0)  # noqa: E731
        ax.barh(y - 0.2, [gain(r, "a") for r in rows], height=0.4, color="tab:blue", label=mpl_text(f"A = {name_a}"))
        ax.barh(y + 0.2, [gain(r, "b") for r in rows], height=0.4, color="tab:orange", label=mpl_text(f"B = {name_b}"))
        ax.set_yticks(y, labels)
        ax.legend(loc="best")
        ax.set_xlabel(mpl_text("best design relative to its own study's baseline [%]   (the base designs differ)"))
    else:
        ax.barh(labels, [100 * r["relative_difference"] for r in rows], color="tab:blue")
        ax.set_xlabel(mpl_text(f"best design: B relative to A [%]   (A = {name_a}, B = {name_b})"))
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_title(mpl_text(f"{name_b} vs {name_a}"))
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
