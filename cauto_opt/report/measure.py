"""Measurements the README quotes: run, reduce to JSON, store with where and when they were made.

``cauto-opt docs measure`` runs the measurements below and writes them to
``docs/measured/figures.json`` (one entry per measurement, each with its own ``meta``: date, git
commit, machine, load, command, wall time); ``cauto-opt bench --json --out docs/measured/bench.json``
writes the bench the same way. ``cauto-opt docs render`` then regenerates the marked blocks of
README.md from those two files (:mod:`cauto_opt.report.readme`); a test checks that the README
equals that rendering, so no measured figure is typed in by hand.

Most measurements run the documented commands themselves, as a user would (``python -m cauto_opt
...`` in a subprocess, JSON read back): the main job and the design studies (``study run --fresh``
into a scratch directory; their figures are read from the study's own ``summary.json`` and stored
artifacts, i.e. from the report the user gets), ``statics``, ``twin statics``, ``twin modes``,
``map``, ``feasible``, ``firmware build``. What has no command (the twin replays of the shaped
trajectories, the tension forecast against the twin) is computed here with the same library
calls the commands make (:func:`cauto_opt.analysis.trajectory_request.plan_request`).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cauto_opt.errors import CautoOptError, InputError
from cauto_opt.progress import SILENT, Progress
from cauto_opt.study.artifacts import (
    ExperimentTrajectory,
    PlannedTrajectory,
    ShapedTrajectories,
    TendonRange,
    TwinReplay,
    to_json,
)

__all__ = [
    "BENCH_FILE",
    "FIGURES_FILE",
    "MEASURED_DIR",
    "MEASUREMENTS",
    "MeasurementMeta",
    "measure",
    "measurement_meta",
    "read_json",
    "write_json",
]

#: Where the measured files live (relative to the repository root).
MEASURED_DIR = Path("docs") / "measured"
FIGURES_FILE = "figures.json"
BENCH_FILE = "bench.json"
#: Runs of each command the start-up measurement times (median).
STARTUP_RUNS = 15


# ------------------------------------------------------------------------------------ provenance


def _git_commit() -> str:
    from cauto_opt.report.build import _git_commit as commit

    return commit()


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _memory_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except (OSError, ValueError, IndexError):
        pass
    return None


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def machine_info() -> dict[str, Any]:
    """The machine a measurement ran on: CPU, cores usable, memory, OS, Python."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": _cpu_model(), "cpus": os.cpu_count(), "cpus_usable": usable, "memory_GiB": _memory_gib(),
            "platform": platform.platform(), "python": platform.python_version()}  # fmt: skip


@dataclass
class MeasurementMeta:
    """Where and when a measurement started; :meth:`finished` adds its wall time and the load after it."""

    command: str
    note: str | None = None
    started_utc: str = field(default_factory=lambda: _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
    git_commit: str = field(default_factory=_git_commit)
    machine: dict[str, Any] = field(default_factory=machine_info)
    load_average_start: list[float] | None = field(default_factory=_load)
    _t0: float = field(default_factory=time.perf_counter, repr=False)

    def finished(self) -> dict[str, Any]:
        """JSON-ready provenance, with ``wall_s`` and ``load_average_end`` (1, 5, 15 min)."""
        out = {k: v for k, v in dataclasses.asdict(self).items() if not k.startswith("_")}
        out["wall_s"] = time.perf_counter() - self._t0
        out["load_average_end"] = _load()
        return out


def measurement_meta(command: str, note: str | None = None) -> MeasurementMeta:
    """Start the provenance record of a measurement made by ``command``."""
    return MeasurementMeta(command=command, note=note)


# ------------------------------------------------------------------------------------ files


def _finite(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    try:  # numpy scalars
        return _finite(obj.item())
    except AttributeError:
        return str(obj)


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented JSON (non-finite numbers as null), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(_finite(data), indent=1, sort_keys=True) + "\n")
    tmp.replace(path)
    return path


def read_json(path: str | Path) -> dict[str, Any]:
    """A measured file, or ``{}`` when it does not exist."""
    path = Path(path)
    if not path.is_file():
        return {}
    return json.loads(path.read_text())


# ------------------------------------------------------------------------------------ running


@dataclass(frozen=True)
class Context:
    """Where a measurement runs: the studies' directory and a scratch directory for its outputs."""

    studies: Path
    work: Path


@dataclass
class CliRun:
    """One subprocess run of ``cauto-opt``: its JSON output, wall and CPU time (children) [s]."""

    output: Any
    wall_s: float
    cpu_s: float
    returncode: int = 0
    message: str = ""


def _cli(*args: str | Path, parse: bool = True, env: Mapping[str, str] | None = None, may_fail: bool = False) -> CliRun:
    """Run ``python -m cauto_opt ARGS`` as a user would; the JSON it prints (``parse``) and its times.

    A failing command raises, unless ``may_fail``: then its exit status and last line of stderr are returned.
    """
    argv = [sys.executable, "-m", "cauto_opt", *map(str, args)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, env={**os.environ, "CI": "1", **(env or {})}, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
        if may_fail:
            return CliRun(None, wall, 0.0, proc.returncode, tail[0])
        raise CautoOptError(f"measurement command failed (exit {proc.returncode}): {' '.join(argv[2:])}: {tail[0]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return CliRun(json.loads(proc.stdout) if parse else proc.stdout, wall, cpu)


def _study_file(ctx: Context, name: str) -> Path:
    f = ctx.studies / f"{name}.toml"
    if not f.is_file():
        raise InputError("--studies", str(ctx.studies), f"the directory holding {name}.toml (run from the repository root)")
    return f


def _study_figures(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The figures of a study's ``summary.json`` the README quotes (best, baseline, counts, CPU)."""
    def ev(e: Mapping[str, Any] | None) -> Any:
        return None if e is None else {"values": e.get("values"), "metrics": e.get("metrics"), "status": e.get("status")}

    prov = summary.get("provenance", {})
    return {
        "study": summary.get("study"), "method": summary.get("method"), "objectives": summary.get("objectives"),
        "constraints": summary.get("constraints"), "n_evaluations": summary.get("n_evaluations"),
        "n_feasible": summary.get("n_feasible"), "pareto_size": summary.get("pareto_size"),
        "best": ev(summary.get("best")), "baseline": ev(summary.get("baseline")),
        "evaluation_cpu_s_total": prov.get("evaluation_cpu_s_total"),
        "executor": (prov.get("runs") or [{}])[-1].get("executor"),
    }  # fmt: skip


def _run_study(ctx: Context, file: Path, *extra: str) -> tuple[dict[str, Any], dict[str, Any], CliRun]:
    """``cauto-opt study run FILE --fresh`` into the scratch directory: (summary, artifacts, run)."""
    from cauto_opt.study.storage import DATABASE_NAME, StudyStore

    run = _cli("study", "run", file, "--results", ctx.work / "results", "--fresh", "--progress", "never", "--json", *extra)
    directory = Path(run.output["directory"])
    summary = read_json(directory / "summary.json")
    with StudyStore.open_existing(directory / DATABASE_NAME) as st:
        artifacts = st.artifacts()
    return summary, artifacts, run


def _study_measurement(name: str) -> Callable[[Context], dict[str, Any]]:
    def run(ctx: Context) -> dict[str, Any]:
        summary, _, r = _run_study(ctx, _study_file(ctx, name))
        return {"command": f"cauto-opt study run studies/{name}.toml", "wall_s": r.wall_s, "cpu_s": r.cpu_s,
                "study": _study_figures(summary)}  # fmt: skip

    run.__doc__ = f"The ``{name}`` study as ``cauto-opt study run studies/{name}.toml`` runs it."
    return run


def _without(d: Mapping[str, Any] | None, *keys: str) -> Any:
    return None if d is None else {k: v for k, v in d.items() if k not in keys}


def _plan_figures(p: PlannedTrajectory) -> dict[str, Any]:
    return {"command": p.command, "shaping": p.shaping, "pretension_N": p.pretension_N, "summary": p.summary}


def measure_main_job(ctx: Context) -> dict[str, Any]:
    """The main job (``make run``): its study figures and the report's extras (tendon range, the
    experiment plans and their twin replays, the twin's modes and error maps, shaped vs unshaped)."""
    summary, arts, r = _run_study(ctx, _study_file(ctx, "larmbot_paper"))
    out: dict[str, Any] = {"command": "cauto-opt study run studies/larmbot_paper.toml", "wall_s": r.wall_s, "cpu_s": r.cpu_s,
                           "study": _study_figures(summary)}  # fmt: skip
    tr = TendonRange.stored(arts)
    if tr:
        out["tendon_range"] = {"workspace": to_json(tr.workspace), "per_tendon": to_json(tr.per_tendon),
                               "paper_tendon_range_mm": to_json(tr.paper_tendon_range_mm)}  # fmt: skip
    et = ExperimentTrajectory.stored(arts)
    if et:
        out["experiment_trajectory"] = {**_plan_figures(et), "default_error": et.default_error,
                                        "unshaped": _plan_figures(et.unshaped) if et.unshaped else None}  # fmt: skip
    tw = TwinReplay.stored(arts)
    if tw:
        em = tw.error_maps
        out["twin"] = {
            "command": tw.command, "pretension_N": tw.pretension_N, "vertebrae": tw.vertebrae,
            "summary": to_json(tw.summary), "plan_replay": to_json(tw.plan_replay), "unshaped": to_json(tw.unshaped),
            "modes": to_json(tw.modes), "timings": tw.timings,
            "error_maps": None if em is None else {"grid": to_json(em.grid), "summary": to_json(em.summary)},  # the map itself left out
        }  # fmt: skip
    sh = ShapedTrajectories.stored(arts)
    if sh:
        out["shaped_trajectories"] = {k: v for k, v in sh.to_json().items() if k != "series"}
    return out


def study_text_without_extras(text: str, where: str = "study file") -> str:
    """A study file's text with its report's ``extras = [...]`` list emptied (the list may span lines)."""
    out, n = re.subn(r"(?ms)^extras\s*=\s*\[.*?\]", "extras = []", text)
    if n != 1:
        raise CautoOptError(f"{where}: expected one 'extras = [...]' list in [report] to leave the extras out")
    return out


def measure_models(ctx: Context) -> dict[str, Any]:
    """The backbone models compared: the main job's designs on the 8-disk chain (report extras
    left out: the comparison is of the study's metrics), and ``cauto-opt statics`` of the preset on
    the single arc and the chain (tendon moments alone for N = 4..32; with the carried mass)."""
    src = _study_file(ctx, "larmbot_paper")
    text = study_text_without_extras(src.read_text(), str(src))
    f = ctx.work / "larmbot_paper.toml"
    f.write_text(text)
    summary, _, r = _run_study(ctx, f, "--model", "vertebrae:8")
    out: dict[str, Any] = {
        "chain_study": {"command": "cauto-opt study run studies/larmbot_paper.toml --model vertebrae:8 (report extras left out)",
                        "wall_s": r.wall_s, "cpu_s": r.cpu_s, "study": _study_figures(summary)},  # fmt: skip
    }
    tendon_only = {}
    for count in (4, 8, 16, 32):
        s = _cli("statics", "--tensions", "5,0.5,0.5,0.5", "--no-gravity", "--compare-models", "--model", f"vertebrae:{count}", "--json").output
        tendon_only[str(count)] = next(iter(s["differences"].values()))
    out["tendon_moments_only"] = {"command": "cauto-opt statics --tensions 5,0.5,0.5,0.5 --no-gravity --compare-models --model vertebrae:N --json",
                                  "differences": tendon_only}  # fmt: skip
    s = _cli("statics", "--tensions", "3,0.5,1.5,0.5", "--compare-models", "--json").output
    chain = next(v for k, v in s["models"].items() if k.startswith("vertebrae"))
    out["with_mass"] = {"command": "cauto-opt statics --tensions 3,0.5,1.5,0.5 --compare-models --json",
                        "difference": next(iter(s["differences"].values())),
                        "chain_joint_bending_deg": chain["joint_bending_deg"]}  # fmt: skip
    slack = {}
    for model in ("constant_curvature", "vertebrae:8"):
        slack[model] = _cli("statics", "--tensions", "0,0,0,0", "--model", model, "--json").output["relative_stiffness"]
    out["slack_upright_relative_stiffness"] = {"command": "cauto-opt statics --tensions 0,0,0,0 --model M --json", "values": slack}
    return out


def measure_twin_statics(ctx: Context) -> dict[str, Any]:
    """``cauto-opt twin statics`` against the models, and ``twin modes`` servo-held and slack."""
    def ts(*args: str) -> dict[str, Any]:
        s = _cli("twin", "statics", *args, "--json").output
        return {"args": " ".join(args), "models": {k: _without(v, "position_mm") for k, v in s["models"].items()},
                "vertebrae": s.get("vertebrae")}  # fmt: skip

    out = {
        "tendon_only": [ts("--tensions", "5,0.5,0.5,0.5", "--payload-kg", "0", "--no-gravity", "--vertebrae", str(n)) for n in (8, 16)],
        "with_mass": ts("--tensions", "3,0.5,1.5,0.5"),
        "out_of_plane": ts("--tensions", "5,3,0.5,0.5", "--payload-kg", "0", "--no-gravity"),
    }

    def modes(*args: str) -> dict[str, Any]:
        m = _cli("twin", "modes", *args, "--count", "4", "--json").output
        return {"args": " ".join(args), "tensions_N": m.get("tensions_N"),
                "modes": [_without(x, "joint_bending", "tip_direction") for x in m["modes"]]}  # fmt: skip

    out["modes_servo_held"] = modes()
    out["modes_slack"] = modes("--tensions", "0,0,0,0")
    return out


def _u(theta_deg: float, phi_deg: float) -> Any:
    import numpy as np

    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return t * np.array([math.cos(p), math.sin(p)])


#: Point-to-point moves of the shaped-trajectory table (theta, phi of start and end [deg]).
SHAPED_MOVES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "0 → 12° @ 0°": ((0, 0), (12, 0)),
    "0 → 12° @ 45°": ((0, 0), (12, 45)),
    "12° @ 0° → 12° @ 180°": ((12, 0), (12, 180)),
    "10° @ 90° → 0": ((10, 90), (0, 0)),
    "12° @ 225° → 12° @ 45°": ((12, 225), (12, 45)),
    "12° @ 300° → 12° @ 120°": ((12, 300), (12, 120)),
}
#: Twin stiffness and damping scales of the robustness corners.
CORNERS = ((0.8, 0.8), (1.2, 0.8), (0.8, 1.2), (1.2, 1.2))


def _replay_row(design: Any, tr: Any, twin_design: Any = None) -> dict[str, Any]:
    from cauto_opt.twin.shaping import commands_of, replay_plan

    pr = replay_plan(twin_design or design, commands_of(design, tr.time_s, tr.servo_angles_rad))
    return pr.row()


def measure_shaped_twin(ctx: Context) -> dict[str, Any]:
    """Shaped (the ``trajectory`` default) vs unshaped at the same pretension, replayed in the twin:
    the six point-to-point moves at the full servo limits and the experiment; the robustness corners."""
    import numpy as np

    from cauto_opt.analysis.trajectory import WaypointPath
    from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST, plan_request
    from cauto_opt.model.design import PRESETS
    from cauto_opt.twin.shaping import perturbed_twin_design

    design = PRESETS["larmbot"]
    rows = []
    for name, (a, b) in [*SHAPED_MOVES.items(), ("experiment (4 loops)", (None, None))]:
        path = None if b is None else WaypointPath(np.stack([_u(*a), _u(*b)]))
        row: dict[str, Any] = {"plan": name}
        try:
            shaped = plan_request(design, DEFAULT_REQUEST, path)
        except CautoOptError as e:
            row["error"] = str(e)
            rows.append(row)
            continue
        plain = plan_request(design, dataclasses.replace(DEFAULT_REQUEST, shaping="none", pretension_N=shaped.pretension_N), path)
        row.update(pretension_N=shaped.pretension_N, plans_ok={"none": plain.result.checks.ok, "auto": shaped.result.checks.ok},
                   none=_replay_row(design, plain.result.trajectory), auto=_replay_row(design, shaped.result.trajectory))  # fmt: skip
        corners = []
        for stiff, damp in CORNERS:
            twin = perturbed_twin_design(design, stiff, damp)
            c = {"stiffness_scale": stiff, "damping_scale": damp, "auto": _replay_row(design, shaped.result.trajectory, twin)}
            if b is None:
                c["none"] = _replay_row(design, plain.result.trajectory, twin)
            corners.append(c)
        row["corners"] = corners
        rows.append(row)
    return {"design": design.name, "rows": rows}


def measure_experiment(ctx: Context) -> dict[str, Any]:
    """What the pretension chosen per plan costs on the experiment: ``trajectory --path experiment``
    against the same with ``--pretension-n`` at the static default (CLI, timed), both replayed in the
    twin; the border at both pretensions; the tension forecast of the default plan against the twin."""
    import numpy as np

    from cauto_opt.analysis.trajectory import StaticsSettings, planning_space
    from cauto_opt.analysis.trajectory.tensions import forecast_tensions
    from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST, plan_request
    from cauto_opt.model.design import PRESETS
    from cauto_opt.twin.shaping import commands_of, replay_plan

    design = PRESETS["larmbot"]
    static = float(planning_space(design).commands.pretension_N)  # the static default, as trajectory tries first
    out: dict[str, Any] = {"static_default_pretension_N": static}
    runs = {"default": [], "static": ["--pretension-n", f"{static:.10g}"]}
    for key, extra in runs.items():
        r = _cli("trajectory", "--path", "experiment", *extra, "--report-json")
        out[key] = {"command": " ".join(["cauto-opt trajectory --path experiment", *extra]), "summary": r.output,
                    "wall_s": r.wall_s, "cpu_s": r.cpu_s}  # fmt: skip
    plans = {"default": plan_request(design, DEFAULT_REQUEST),
             "static": plan_request(design, dataclasses.replace(DEFAULT_REQUEST, pretension_N=static))}  # fmt: skip
    for key, plan in plans.items():
        tr = plan.result.trajectory
        pr = replay_plan(design, commands_of(design, tr.time_s, tr.servo_angles_rad))
        out[key]["twin"] = {**pr.row(), "tension_peak_N": pr.result.summary.get("tension_peak_N")}
        space = planning_space(design, StaticsSettings(pretension_N=plan.pretension_N))
        out[key]["radial_limit_deg"] = {f"{phi:g}": math.degrees(float(space.radial_limit(math.radians(phi)))) for phi in (0.0, 45.0)}
        if key == "default":
            fc = forecast_tensions(tr)
            res = pr.result
            t_fc = np.arange(fc.tensions_N.shape[0]) * fc.step_s
            twin = np.stack([np.interp(t_fc, res.column("time_s"), res.column(f"tension{i + 1}_N")) for i in range(design.n_tendons)], 1)
            err = fc.tensions_N - twin
            out["forecast_vs_twin_N"] = {"rms": float(np.sqrt(np.mean(err**2))), "max": float(np.max(np.abs(err))), "step_s": fc.step_s}
    r = _cli("trajectory", "--path", "experiment", "--shaping", "none", "--report-json", may_fail=True)
    out["unshaped_per_plan"] = {"command": "cauto-opt trajectory --path experiment --shaping none", "exit": r.returncode,
                                "message": r.message, "summary": r.output}  # fmt: skip
    out["servo_bound_rad_s2"] = design.servo_max_acceleration_rad_s2 * design.spool_radius_m / design.tendon_radius_m
    return out


def _map_margins(directory: Path) -> dict[str, list[float]]:
    import csv

    with (directory / "wrench_map.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    cols = rows[0].keys() if rows else []
    margin = next(c for c in cols if c.startswith("tension_margin_N"))
    feas = next(c for c in cols if c.startswith("feasible"))
    cap = next((c for c in cols if c.startswith("capacity_margin")), None)

    def f(v: str) -> float:
        try:
            return float(v)
        except ValueError:
            return math.nan

    return {"margin": [f(r[margin]) for r in rows], "feasible": [r[feas].strip().lower() in ("1", "true") for r in rows],
            "capacity": [f(r[cap]) for r in rows] if cap else [], "theta": [f(r.get("theta_deg", "nan")) for r in rows],
            "phi": [f(r.get("phi_deg", "nan")) for r in rows]}  # fmt: skip


#: Load cases of the approximation measurement: (payload [kg], wrench box).
APPROXIMATION_LOADS = ((0.8, "2,2,2,0.2,0.2,0.1"), (5.0, "2,2,2,0.2,0.2,0.1"), (0.0, "5,5,5,0.3,0.3,0.1"))


def measure_wrench_approximation(ctx: Context) -> dict[str, Any]:
    """``cauto-opt map`` exact against ``--approximate`` on the full default grid, one load case each."""
    import numpy as np

    cases = []
    for payload, box in APPROXIMATION_LOADS:
        maps = {}
        for key, extra in (("exact", []), ("approximate", ["--approximate"])):
            d = ctx.work / f"map_{payload:g}_{key}"
            _cli("map", "--payload-kg", f"{payload:g}", "--wrench-box", box, *extra, "--no-plots", "--out", d, "--json")
            maps[key] = _map_margins(d)
        e, a = maps["exact"], maps["approximate"]
        m_e, m_a = np.asarray(e["margin"]), np.asarray(a["margin"])
        ok = np.isfinite(m_e) & np.isfinite(m_a)
        err = m_a[ok] - m_e[ok]
        fe, fa = np.asarray(e["feasible"]), np.asarray(a["feasible"])
        cap_err = None
        if e["capacity"] and a["capacity"]:
            ce, ca = np.asarray(e["capacity"]), np.asarray(a["capacity"])
            okc = np.isfinite(ce) & np.isfinite(ca)
            cap_err = float(np.max(np.abs(ca[okc] - ce[okc]))) if okc.any() else None
        cases.append({"payload_kg": payload, "wrench_box": box, "poses": int(m_e.size), "margin_error_min_N": float(err.min()),
                      "margin_error_max_N": float(err.max()), "margin_error_median_abs_N": float(np.median(np.abs(err))),
                      "flipped": int(np.sum(fe != fa)), "flipped_to_infeasible": int(np.sum(fe & ~fa)),
                      "capacity_margin_error_max_Nm": cap_err})  # fmt: skip
    return {"command": "cauto-opt map --payload-kg M --wrench-box BOX [--approximate] --no-plots --out DIR", "cases": cases}


def measure_startup(ctx: Context) -> dict[str, Any]:
    """Start-up: whole-process wall time of short commands, median of :data:`STARTUP_RUNS` runs."""
    commands = {"design --json": ["design", "--json"], "fk --theta 10 --phi 30": ["fk", "--theta", "10", "--phi", "30"],
                "ik --theta 10 --phi 30": ["ik", "--theta", "10", "--phi", "30"],
                "feasible --theta 10 --phi 30": ["feasible", "--theta", "10", "--phi", "30"]}  # fmt: skip
    out = {}
    for name, args in commands.items():
        _cli(*args, parse=False)  # bytecode and compile caches warm
        times = sorted(_cli(*args, parse=False).wall_s for _ in range(STARTUP_RUNS))
        out[name] = times[len(times) // 2]
    return {"runs": STARTUP_RUNS, "median_wall_s": out}


def measure_firmware(ctx: Context) -> dict[str, Any]:
    """``cauto-opt firmware build``: flash and RAM of the servo-board firmware (needs gcc-avr)."""
    if shutil.which("avr-gcc") is None:
        return {"skipped": "avr-gcc not installed"}
    return {"command": "cauto-opt firmware build --json", "build": _cli("firmware", "build", "--out", ctx.work / "firmware", "--json").output}


#: Every measurement of ``cauto-opt docs measure``, by name.
MEASUREMENTS: dict[str, Callable[[Context], dict[str, Any]]] = {
    "main_job": measure_main_job,
    "radius_sweep": _study_measurement("radius_sweep"),
    "optimise_radius_lengths": _study_measurement("optimise_radius_lengths"),
    "twin_sway": _study_measurement("twin_sway"),
    "models": measure_models,
    "twin_statics": measure_twin_statics,
    "experiment": measure_experiment,
    "shaped_twin": measure_shaped_twin,
    "wrench_approximation": measure_wrench_approximation,
    "startup": measure_startup,
    "firmware": measure_firmware,
}


def measure(names: Sequence[str] | None = None, directory: str | Path = MEASURED_DIR, studies: str | Path = "studies",
            note: str | None = None, progress: Progress = SILENT) -> Path:
    """Run the named measurements (default: all) and store each in ``directory/figures.json``.

    Entries not run are kept as they were, so one measurement can be redone alone. Each entry gets
    its own ``meta`` (:class:`MeasurementMeta`).
    """
    names = list(MEASUREMENTS) if not names else list(dict.fromkeys(names))
    unknown = [n for n in names if n not in MEASUREMENTS]
    if unknown:
        raise InputError("--only", unknown[0], "one of " + ", ".join(MEASUREMENTS))
    path = Path(directory) / FIGURES_FILE
    figures = read_json(path)
    if progress is not SILENT:
        progress.total = len(names)
    with tempfile.TemporaryDirectory(prefix="cauto_opt_measure_") as tmp:
        for name in names:
            ctx = Context(studies=Path(studies), work=Path(tmp) / name)
            ctx.work.mkdir(parents=True)
            meta = measurement_meta(f"cauto-opt docs measure --only {name}", note=note)
            data = MEASUREMENTS[name](ctx)
            figures[name] = {"meta": meta.finished(), **data}
            write_json(path, figures)  # after each: a long run interrupted keeps what it measured
            progress.advance(note=name)
    progress.close()
    return path
