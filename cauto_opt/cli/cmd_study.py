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

from cauto_opt.cli.common import add_model_argument, apply_model_option, emit
from cauto_opt.errors import InputError
from cauto_opt.model.backbone import backbone_model_for, parse_model_spec
from cauto_opt.model.design import design_to_dict, load_design

_STUDY_SUFFIX = ".toml"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="design studies: optimise tendon radius and lengths against workspace size")
    ss = p.add_subparsers(dest="study_command", required=True, metavar="ACTION")

    r = ss.add_parser("run", help="run a study file; results go to RESULTS/NAME/ (resumes by default)")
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

    rp = ss.add_parser("report", help="rebuild RESULTS/NAME/report.html from stored results (no recomputation)")
    rp.add_argument("name", metavar="NAME", help="study name (or a study file, or a results directory)")
    rp.add_argument("--results", default="results", help="parent directory of NAME/ (default: results)")
    rp.add_argument("--json", action="store_true", help="print machine-readable JSON")
    rp.add_argument("--design", default=None, help="the --design the study was run with (selects NAME__DESIGN/)")
    add_model_argument(rp)
    rp.set_defaults(func=report_cmd)

    c = ss.add_parser("check", help="validate a study file and list its designs, without running it")
    c.add_argument("file", metavar="FILE")
    c.add_argument("--json", action="store_true", help="print machine-readable JSON")
    c.add_argument("--design", default=None, help=_DESIGN_HELP)
    add_model_argument(c)
    c.set_defaults(func=check_cmd)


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


def _load(file: str, design: str | None, model: str | None = None) -> Any:
    from cauto_opt.study.schema import load_study

    study = load_study(file)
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
    from cauto_opt.report.build import SUMMARY_NAME, build_report

    directory = _resolve_directory(args.name, args.results, args.design, args.model)
    out = build_report(directory)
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
            "backbone_model": backbone_model_for(study.base).spec,
        },
    )
    return 0
