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
from cauto_opt.model.backbone import backbone_model_for, parse_model_spec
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
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers", args.workers, "an integer >= 1")
    if not args.scheduler_timeout > 0.0:
        raise InputError("--scheduler-timeout", args.scheduler_timeout, "a number of seconds > 0")
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    options = RunOptions(
        results_dir=Path(args.results),
        scheduler=args.scheduler,
        workers=args.workers,
        fresh=args.fresh,
        progress=ProgressMode(args.progress),
        report=not args.no_report,
        scheduler_timeout_s=args.scheduler_timeout,
    )
    s = run_study(study, options, stream=sys.stderr)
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
    emit(args, {"report": str(out), "evaluations": summary["n_evaluations"], "feasible": summary["n_feasible"],
                "best": best.get("values")})  # fmt: skip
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
            "tasks": len(tasks),
            "poses_per_design": study.evaluation.n_poses,
            "objectives": [o.metric.value for o in study.objectives],
            "backbone_model": ("varied by the study's variables (baseline " + backbone_model_for(study.base).spec + ")"
                               if any(v.field in _MODEL_KEYS for v in study.variables) else backbone_model_for(study.base).spec),
        },
    )
    return 0


#: Name of the stored summary of a study (as written by the report builder).
_SUMMARY = "summary.json"


def _summary_of(directory: Path, what: str) -> dict[str, Any]:
    path = directory / _SUMMARY
    if not path.is_file():
        raise InputError(what, str(directory), f"a study results directory holding {_SUMMARY} (run the study, or `study report NAME`)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(what, str(path), f"a readable {_SUMMARY} ({e.__class__.__name__})") from None
    if not isinstance(data, dict) or "study" not in data:
        raise InputError(what, str(path), f"a {_SUMMARY} written by cauto-opt study")
    return data


def _study_dir(name: str, results: str, what: str) -> Path:
    direct = Path(name)
    if (direct / _SUMMARY).is_file():
        return direct
    if "/" in name or "\\" in name or name in ("", ".", ".."):
        raise InputError(what, name, f"a study name under --results or a results directory holding {_SUMMARY}")
    return Path(results) / name


def list_cmd(args: argparse.Namespace) -> int:
    root = Path(args.results)
    if not root.is_dir():
        raise InputError("--results", args.results, "an existing directory")
    rows = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir() and (p / _SUMMARY).is_file()):
        try:
            s = _summary_of(sub, "--results")
        except InputError:
            continue  # a damaged summary is not a study to list
        best = s.get("best") or {}
        rows.append({
            "name": sub.name,
            "study": s.get("study"),
            "method": s.get("method"),
            "designs": s.get("n_evaluations"),
            "feasible": s.get("n_feasible"),
            "best": best.get("values"),
            "date_utc": (s.get("provenance") or {}).get("report_built_utc"),
        })  # fmt: skip
    if args.json:
        emit(args, {"results": str(root), "studies": rows})
        return 0
    if not rows:
        print(f"no studies in {root}")
        return 0
    for r in rows:
        best = format_value(r["best"] or {})
        print(f"{r['name']:<40}  {r['method'] or '-':<8}  {r['designs']!s:>5} designs  best: {best}  {r['date_utc'] or ''}")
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


def compare_cmd(args: argparse.Namespace) -> int:
    if args.out and Path(args.out).suffix.lower() not in (".png", ".svg"):
        raise InputError("--out", args.out, "a .png or .svg file")
    da, db = _study_dir(args.a, args.results, "A"), _study_dir(args.b, args.results, "B")
    sa, sb = _summary_of(da, "A"), _summary_of(db, "B")
    table = []
    for role in ("best", "baseline"):
        ma, mb = _metrics(sa.get(role)), _metrics(sb.get(role))
        for key in sorted(set(ma) | set(mb)):
            a, b = ma.get(key), mb.get(key)
            va = a["value"] if a else None
            vb = b["value"] if b else None
            rel = (vb - va) / abs(va) if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and va != 0 else None
            table.append({"design": role, "metric": key, "label": (a or b)["label"], "unit": (a or b)["unit"], "a": (a or {}).get("display"),
                          "b": (b or {}).get("display"), "relative_difference": rel})  # fmt: skip
    # text and figure show each metric's display label and unit (the key's own unit may differ: *_rad shown in deg)
    data = {
        "a": {"name": da.name, "study": sa.get("study"), "best": (sa.get("best") or {}).get("values")},
        "b": {"name": db.name, "study": sb.get("study"), "best": (sb.get("best") or {}).get("values")},
        "metrics": table,
    }
    if args.out:
        data["figure"] = str(_compare_figure(table, da.name, db.name, Path(args.out)))
    if args.json:
        emit(args, data)
        return 0
    print(f"A = {da.name}   B = {db.name}")
    print(f"best A: {format_value(data['a']['best'] or {})}   best B: {format_value(data['b']['best'] or {})}")
    width = max((len(r["label"]) for r in table), default=6)
    for r in table:
        rel = "-" if r["relative_difference"] is None else f"{100 * r['relative_difference']:+.2f} %"
        fa = "-" if r["a"] is None else f"{r['a']:.6g}"
        fb = "-" if r["b"] is None else f"{r['b']:.6g}"
        print(f"{r['design']:<8}  {r['label']:<{width}}  {fa:>12}  {fb:>12}  {r['unit']:<8}  {rel}")
    if args.out:
        print(f"figure: {data['figure']}")
    return 0


def _compare_figure(table: list[dict[str, Any]], name_a: str, name_b: str, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cauto_opt.report.text import mpl_text, plain_matplotlib_text

    plain_matplotlib_text()
    rows = [r for r in table if r["design"] == "best" and r["relative_difference"] is not None]
    fig, ax = plt.subplots(figsize=(11, 0.35 * max(len(rows), 3) + 1.5))
    ax.barh([mpl_text(r["label"]) for r in rows], [100 * r["relative_difference"] for r in rows], color="tab:blue")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel(mpl_text(f"best design: B relative to A [%]   (A = {name_a}, B = {name_b})"))
    ax.set_title(mpl_text(f"{name_b} vs {name_a}"))
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
